//! Recomputing every recorded decision of a bag from the bag alone: the state recorded at
//! the decision's stamp (every agent's odometry), the specifications of the bag's
//! scenario, and what the decision's own `RiskState` names: its method, its nominal
//! velocity, and what it observed besides that state (samples of other stamps, stale
//! neighbours, published specifications, agents not yet heard from).
//!
//! A decision is *consistent* when the recomputation gives it back exactly: the same
//! command (bit for bit), status, risk and shares. Every decision an agent published is
//! checked, whether or not it reached the simulator in time: in-process runs with or
//! without message loss, lockstep and realtime DDS runs, parameter changes and published
//! specs included. Decisions without a method (ORCA) or stale reports (a zero command
//! for lack of own odometry) cannot be recomputed and are counted apart.

use super::replay::Trace;
use crate::controller::{self, Solver, Workspace};
use crate::model::{AgentObs, Decision, Observed, QpStatus, Vec2};
use crate::qp::HalfPlane;
use crate::world::observe;
use std::collections::HashMap;

/// What recomputing a bag's decisions found.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DecisionCheck {
    /// Decisions recomputed.
    pub checked: u64,
    /// Of those, the ones given back exactly.
    pub consistent: u64,
    /// Decisions that name no method (ORCA, a lost record) or are stale: not recomputed.
    pub not_recomputable: u64,
    /// The first inconsistent decision: (step, agent, what differed).
    pub first_mismatch: Option<(u64, usize, String)>,
}

impl DecisionCheck {
    /// `consistent N of M` (and the rest), for reports.
    pub fn summary(&self) -> String {
        let mut s = format!(
            "decisions consistent: {} of {}",
            self.consistent, self.checked
        );
        if self.not_recomputable > 0 {
            s.push_str(&format!(
                " ({} without a method or stale, not recomputed)",
                self.not_recomputable
            ));
        }
        if let Some((step, agent, why)) = &self.first_mismatch {
            s.push_str(&format!(
                "; first mismatch at step {step}, agent {agent}: {why}"
            ));
        }
        s
    }

    fn note(&mut self, step: u64, agent: usize, recorded: &Decision, again: &Decision) {
        self.checked += 1;
        match difference(recorded, again) {
            None => self.consistent += 1,
            Some(why) => {
                self.first_mismatch.get_or_insert((step, agent, why));
            }
        }
    }
}

/// What differs between a recorded decision and its recomputation, if anything. Shares
/// and risks are compared exactly, like the command: the recomputation runs the same
/// code on the same numbers.
fn difference(recorded: &Decision, again: &Decision) -> Option<String> {
    let bits = |v: Vec2| (v.x.to_bits(), v.y.to_bits());
    if bits(recorded.command) != bits(again.command) {
        return Some(format!(
            "command ({}, {}) recomputed as ({}, {})",
            recorded.command.x, recorded.command.y, again.command.x, again.command.y
        ));
    }
    if recorded.status != again.status {
        return Some(format!(
            "status {:?} recomputed as {:?}",
            recorded.status, again.status
        ));
    }
    if recorded.risk.to_bits() != again.risk.to_bits() {
        return Some(format!(
            "risk {} recomputed as {}",
            recorded.risk, again.risk
        ));
    }
    if recorded.neighbours != again.neighbours {
        return Some("neighbours or shares differ".into());
    }
    None
}

/// The observation a published decision names: the bag's state at `stamp` (or at the
/// other stamps it lists), the scenario's specs (or the published ones it lists),
/// without the agents it did not observe; and the agent's position in it.
fn observation_of(
    trace: &Trace,
    by_stamp: &HashMap<u64, usize>,
    agent: usize,
    stamp: u64,
    seen: &Observed,
) -> Result<(Vec<AgentObs>, usize), String> {
    let scn = &trace.scenario;
    let states_at = |t: u64| {
        by_stamp
            .get(&t)
            .map(|&i| &trace.steps[i].states)
            .ok_or_else(|| format!("no recorded state at {t} ns"))
    };
    let now = states_at(stamp)?;
    let mut obs = Vec::with_capacity(now.len());
    let mut me = None;
    for (j, a) in scn.agents.iter().enumerate() {
        if seen.unobserved.contains(&j) {
            continue;
        }
        let (state, stale) = match seen.other_stamps.iter().find(|e| e.0 == j) {
            Some(&(_, t, stale)) => (states_at(t)?[j], stale),
            None => (now[j], false),
        };
        let spec = match seen.published_specs.iter().find(|e| e.0 == j) {
            Some(&(_, t)) => trace
                .specs
                .iter()
                .rev()
                .find(|s| s.agent == j && s.stamp_nanos == t)
                .map(|s| s.spec.clone())
                .ok_or_else(|| format!("{}'s spec stamped {t} ns is not recorded", a.name))?,
            None => a.spec.clone(),
        };
        let o = AgentObs {
            id: j,
            position: state.position,
            velocity: state.velocity,
            spec,
        };
        if j == agent {
            me = Some(obs.len());
        }
        obs.push(if stale { o.stale() } else { o });
    }
    let me = me.ok_or_else(|| "the deciding agent is listed as unobserved".to_string())?;
    Ok((obs, me))
}

/// Recomputes every decision of `trace` (see the module docs).
pub fn check_decisions(trace: &Trace) -> DecisionCheck {
    let mut out = DecisionCheck::default();
    let scn = &trace.scenario;
    let mut ws = Workspace::default();
    if trace.run.controller == "centralized" {
        for step in &trace.steps {
            if step.decisions.is_empty() || step.states.len() != scn.agents.len() {
                continue;
            }
            let obs = observe(&step.states, scn);
            let complete = step.decided.len() == scn.agents.len();
            let method = step.decisions.first().and_then(|d| d.method);
            match (complete, method) {
                (true, Some(m)) => {
                    let nominals: Vec<Vec2> = step.decisions.iter().map(|d| d.nominal).collect();
                    let own: Vec<_> = obs
                        .iter()
                        .map(|a| controller::lane_rows(scn, a, &m))
                        .collect();
                    let again = controller::centralized_decide(&obs, &nominals, &own, &m);
                    for (k, d) in step.decisions.iter().enumerate() {
                        out.note(step.step, step.decided[k], d, &again[k]);
                    }
                }
                _ => out.not_recomputable += step.decisions.len() as u64,
            }
        }
        return out;
    }
    let by_stamp: HashMap<u64, usize> = trace
        .steps
        .iter()
        .enumerate()
        .map(|(i, s)| (s.stamp_nanos, i))
        .collect();
    let step_of = |stamp: u64| by_stamp.get(&stamp).map_or(0, |&i| trace.steps[i].step);
    for p in &trace.published {
        let d = &p.decision;
        let Some(method) = d.method.filter(|_| !matches!(d.status, QpStatus::Stale)) else {
            out.not_recomputable += 1;
            continue;
        };
        match observation_of(trace, &by_stamp, p.agent, p.stamp_nanos, &d.observed) {
            Ok((obs, me)) => {
                let road = controller::lane_rows(scn, &obs[me], &method);
                let own: &[HalfPlane] = road.as_ref().map_or(&[], |r| &r[..]);
                let again = controller::decide_with(
                    &obs,
                    me,
                    (d.nominal, own),
                    &method,
                    Solver::Exact,
                    &mut ws,
                );
                out.note(step_of(p.stamp_nanos), p.agent, d, &again);
            }
            Err(why) => {
                out.checked += 1;
                out.first_mismatch
                    .get_or_insert((step_of(p.stamp_nanos), p.agent, why));
            }
        }
    }
    out
}
