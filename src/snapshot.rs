//! The `riskshare step` contract: one decision for every agent of a snapshot, JSON in
//! and out. Per-agent `gamma`, `radius`, `u_max`, `noise_mean`, `noise_cov` override
//! `params`; `noise_mean` defaults to zero everywhere.
//!
//! Double integrators: `"dynamics": "double_integrator"` (in `params` or per agent) with
//! `a_max` (m/s^2), `v_max` (m/s, else `u_max`), `gamma1` (else `gamma`), `gamma2`
//! (default 1) and `dt` (s), each in `params` or per agent. Such an agent's `nominal`
//! and `command` are accelerations (m/s^2); its `velocity` is its velocity state.

use crate::controller;
use crate::model::{
    AgentObs, AgentSpec, Allocation, Dynamics, DynamicsKind, Mat2, MethodParams, QpStatus, Vec2,
};
use crate::validate::{self, Limits};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashSet};

/// A snapshot that cannot be used; names the field.
#[derive(Debug, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct SnapshotError {
    /// The offending field (e.g. `agents[2].radius`).
    pub field: String,
    /// What is wrong.
    pub reason: String,
}

fn err(field: impl Into<String>, reason: impl Into<String>) -> SnapshotError {
    SnapshotError {
        field: field.into(),
        reason: reason.into(),
    }
}

/// Shared parameters of a snapshot.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SnapshotParams {
    /// Default CBF gain.
    pub gamma: f64,
    /// Default radius (m).
    pub radius: f64,
    /// CVaR confidence level in (0, 1).
    pub alpha: f64,
    /// Loss offset.
    pub c: f64,
    /// Default noise mean (m/s).
    #[serde(default)]
    pub noise_mean: Option<[f64; 2]>,
    /// Default noise covariance.
    pub noise_cov: [[f64; 2]; 2],
    /// Default velocity bound (m/s).
    pub u_max: f64,
    /// Share rule: `gated` (default), `paper` or `equal` (see [`Allocation`]).
    #[serde(default)]
    pub allocation: Allocation,
    /// Share gate l0 (m^2/s) of the `gated` rule (default 0.1).
    #[serde(default = "default_gate")]
    pub share_gate: f64,
    /// Optional sensing range (m): observe within it, interact within half of it.
    #[serde(default)]
    pub sensing_range: Option<f64>,
    /// `relclip` (default), `world` or `relative`: see [`crate::model::Split`].
    #[serde(default)]
    pub split: crate::model::Split,
    /// `staged` (default) or `uniform`: see [`crate::model::Relaxation`].
    #[serde(default)]
    pub relaxation: crate::model::Relaxation,
    /// `single_integrator` (default) or `double_integrator`.
    #[serde(default)]
    pub dynamics: Option<DynamicsKind>,
    /// Double integrators: acceleration bound (m/s^2) per axis.
    #[serde(default)]
    pub a_max: Option<f64>,
    /// Double integrators: velocity bound (m/s) per axis (else `u_max`).
    #[serde(default)]
    pub v_max: Option<f64>,
    /// Double integrators: first-order gain (1/s) (else `gamma`).
    #[serde(default)]
    pub gamma1: Option<f64>,
    /// Double integrators: second-order gain (1/s) (default 1).
    #[serde(default)]
    pub gamma2: Option<f64>,
    /// Double integrators: control period (s).
    #[serde(default)]
    pub dt: Option<f64>,
}

fn default_gate() -> f64 {
    crate::model::DEFAULT_SHARE_GATE
}

/// One agent of a snapshot.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SnapshotAgent {
    /// Agent id (unique).
    pub id: String,
    /// Position (m).
    pub position: [f64; 2],
    /// Velocity (m/s).
    pub velocity: [f64; 2],
    /// Nominal command: a velocity (m/s), or an acceleration (m/s^2) for a double
    /// integrator.
    pub nominal: [f64; 2],
    /// Overrides `params.gamma`.
    #[serde(default)]
    pub gamma: Option<f64>,
    /// Overrides `params.radius`.
    #[serde(default)]
    pub radius: Option<f64>,
    /// Overrides `params.u_max`.
    #[serde(default)]
    pub u_max: Option<f64>,
    /// Overrides `params.noise_mean`.
    #[serde(default)]
    pub noise_mean: Option<[f64; 2]>,
    /// Overrides `params.noise_cov`.
    #[serde(default)]
    pub noise_cov: Option<[[f64; 2]; 2]>,
    /// Overrides `params`: `single_integrator` (default) or `double_integrator`.
    #[serde(default)]
    pub dynamics: Option<DynamicsKind>,
    /// Overrides `params`: Double integrators: acceleration bound (m/s^2) per axis.
    #[serde(default)]
    pub a_max: Option<f64>,
    /// Overrides `params`: Double integrators: velocity bound (m/s) per axis (else `u_max`).
    #[serde(default)]
    pub v_max: Option<f64>,
    /// Overrides `params`: Double integrators: first-order gain (1/s) (else `gamma`).
    #[serde(default)]
    pub gamma1: Option<f64>,
    /// Overrides `params`: Double integrators: second-order gain (1/s) (default 1).
    #[serde(default)]
    pub gamma2: Option<f64>,
    /// Overrides `params`: Double integrators: control period (s).
    #[serde(default)]
    pub dt: Option<f64>,
}

/// A snapshot: parameters and agents.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Snapshot {
    /// Shared parameters.
    pub params: SnapshotParams,
    /// The agents, in output order.
    pub agents: Vec<SnapshotAgent>,
}

/// One agent's answer.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct StepAnswer {
    /// Agent id.
    pub id: String,
    /// Its aggregated risk (absent for the centralized QP).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub risk: Option<f64>,
    /// Its share towards each other agent, by id (absent for the centralized QP).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub shares: Option<BTreeMap<String, f64>>,
    /// The chosen command: a velocity (m/s), or an acceleration (m/s^2) for a double
    /// integrator.
    pub command: [f64; 2],
    /// `optimal`, `relaxed` (rows inside the buffer kept) or `relaxed_all`.
    pub status: QpStatus,
}

/// The output document.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct StepOutput {
    /// One answer per input agent, input order.
    pub agents: Vec<StepAnswer>,
}

/// A validated snapshot: observations, nominals, parameters.
#[derive(Clone, Debug)]
pub struct Resolved {
    /// Ids, input order.
    pub ids: Vec<String>,
    /// What every agent observes (everyone), input order.
    pub agents: Vec<AgentObs>,
    /// Nominal velocities.
    pub nominals: Vec<Vec2>,
    /// Method parameters.
    pub params: MethodParams,
}

/// A finite vector no longer than `limit` (see [`crate::validate::Limits`]: beyond
/// them the pairwise terms of the method overflow).
fn bounded2(v: [f64; 2], field: &str, limit: f64) -> Result<Vec2, SnapshotError> {
    if !v.iter().all(|x| x.is_finite()) {
        return Err(err(field, "must be finite"));
    }
    let v = Vec2::new(v[0], v[1]);
    if v.norm() > limit {
        return Err(err(
            field,
            format!("magnitude {:e} is beyond the limit {limit:e}", v.norm()),
        ));
    }
    Ok(v)
}

impl Snapshot {
    /// Parses snapshot JSON; errors name the field.
    pub fn from_json(text: &str) -> Result<Snapshot, SnapshotError> {
        serde_json::from_str(text).map_err(|e| {
            err(
                format!("json (line {}, column {})", e.line(), e.column()),
                e.to_string(),
            )
        })
    }

    /// Validates every number (finite, and within [`crate::validate::Limits`], so that no
    /// pairwise term overflows) and builds the observations.
    pub fn resolve(&self) -> Result<Resolved, SnapshotError> {
        let p = &self.params;
        let limits = Limits::default();

        let params = validate::method(
            &validate::MethodInput {
                alpha: p.alpha,
                c: p.c,
                allocation: p.allocation,
                share_gate: p.share_gate,
                sensing_range: p.sensing_range,
                split: p.split,
                relaxation: p.relaxation,
            },
            &limits,
        )
        .map_err(|e| err(format!("params.{}", e.field), e.reason))?;
        if self.agents.is_empty() {
            return Err(err("agents", "needs at least one agent"));
        }
        let mut seen = HashSet::new();
        let mut out = Resolved {
            ids: Vec::new(),
            agents: Vec::new(),
            nominals: Vec::new(),
            params,
        };
        for (k, a) in self.agents.iter().enumerate() {
            let f = |name: &str| format!("agents[{k}].{name}");
            if !seen.insert(a.id.clone()) {
                return Err(err(f("id"), format!("duplicate id `{}`", a.id)));
            }
            let mean = a.noise_mean.or(p.noise_mean).unwrap_or([0.0; 2]);
            let cov = a.noise_cov.unwrap_or(p.noise_cov);
            let double = a.dynamics.or(p.dynamics) == Some(DynamicsKind::DoubleIntegrator);
            let (gamma, u_max, dynamics) = if double {
                let need = |own: Option<f64>, shared: Option<f64>, key: &str| {
                    own.or(shared).ok_or_else(|| {
                        err(
                            f(key),
                            format!("a double integrator needs `{key}` (per agent or in params)"),
                        )
                    })
                };
                (
                    a.gamma1.or(a.gamma).or(p.gamma1).unwrap_or(p.gamma),
                    a.v_max.or(a.u_max).or(p.v_max).unwrap_or(p.u_max),
                    Dynamics::Double {
                        a_max: need(a.a_max, p.a_max, "a_max")?,
                        gamma2: a.gamma2.or(p.gamma2).unwrap_or(1.0),
                        dt: need(a.dt, p.dt, "dt")?,
                    },
                )
            } else {
                let own = [
                    ("a_max", a.a_max),
                    ("v_max", a.v_max),
                    ("gamma1", a.gamma1),
                    ("gamma2", a.gamma2),
                    ("dt", a.dt),
                ];
                if let Some((key, _)) = own.iter().find(|(_, v)| v.is_some()) {
                    return Err(err(
                        f(key),
                        "is for double integrators only (set \"dynamics\": \"double_integrator\")",
                    ));
                }
                (
                    a.gamma.unwrap_or(p.gamma),
                    a.u_max.unwrap_or(p.u_max),
                    Dynamics::Single,
                )
            };
            let spec = AgentSpec {
                radius: a.radius.unwrap_or(p.radius),
                gamma,
                u_max,
                noise_mean: Vec2::new(mean[0], mean[1]),
                noise_cov: Mat2::new(cov[0][0], cov[0][1], cov[1][0], cov[1][1]),
                dynamics,
            };
            if let Err(e) = validate::spec_within_limits(&spec, &limits) {
                let key = e.field();
                let field = if match key {
                    "radius" => a.radius.is_some(),
                    "gamma" if double => a.gamma1.or(a.gamma).is_some(),
                    "gamma" => a.gamma.is_some(),
                    "u_max" if double => a.v_max.or(a.u_max).is_some(),
                    "u_max" => a.u_max.is_some(),
                    "a_max" => a.a_max.is_some(),
                    "gamma2" => a.gamma2.is_some(),
                    "dt" => a.dt.is_some(),
                    "noise_mean" => a.noise_mean.is_some(),
                    _ => a.noise_cov.is_some(),
                } {
                    f(key)
                } else {
                    format!("params.{key}")
                };
                return Err(err(field, e.to_string()));
            }
            out.ids.push(a.id.clone());
            out.agents.push(AgentObs {
                id: k,
                position: bounded2(a.position, &f("position"), limits.max_position_m)?,
                velocity: bounded2(a.velocity, &f("velocity"), limits.max_speed_mps)?,
                spec,
            });
            out.nominals
                .push(bounded2(a.nominal, &f("nominal"), limits.max_speed_mps)?);
        }
        Ok(out)
    }
}

/// Decides for every agent of a snapshot (decentralized, or one centralized QP).
pub fn step(snapshot: &Snapshot, centralized: bool) -> Result<StepOutput, SnapshotError> {
    let r = snapshot.resolve()?;
    let answers = if centralized {
        controller::centralized_decide(&r.agents, &r.nominals, &[], &r.params)
            .into_iter()
            .enumerate()
            .map(|(k, d)| StepAnswer {
                id: r.ids[k].clone(),
                risk: None,
                shares: None,
                command: [d.command.x, d.command.y],
                status: d.status,
            })
            .collect()
    } else {
        (0..r.agents.len())
            .map(|k| {
                let d = controller::decide(&r.agents, k, r.nominals[k], &r.params);
                StepAnswer {
                    id: r.ids[k].clone(),
                    risk: Some(d.risk),
                    shares: Some(
                        d.neighbours
                            .iter()
                            .map(|n| (r.ids[n.id].clone(), n.share))
                            .collect(),
                    ),
                    command: [d.command.x, d.command.y],
                    status: d.status,
                }
            })
            .collect()
    };
    Ok(StepOutput { agents: answers })
}
