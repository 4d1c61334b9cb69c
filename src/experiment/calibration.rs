//! Calibration of the confidence level: does the chance bound hold?
//!
//! With the constraint `2 d.(u_i - u_j) + g h >= 2 CVaR_alpha(-Y)` satisfied at a step,
//! the realized barrier condition `2 d.(v_i - v_j) + g h >= 0` (with the realized
//! velocities `v = u + eps`) fails only when `-Y` exceeds the slack plus its CVaR. For a
//! tight constraint (zero slack) and Gaussian noise that has probability
//! `1 - Phi(k_alpha)`, below the `1 - alpha` a chance constraint would promise (CVaR is
//! above VaR). This study counts, over many steps of a noisy swap, how often the realized
//! condition fails on tight constraints and on all constraints in the interaction zone.

use super::charts::{Axes, line_chart};
use super::{Ctx, progress};
use crate::model::{AgentObs, Decision, QpStatus};
use crate::risk::pair_terms;
use crate::runner::{ControllerKind, StepRecord, StepSink, run_trial};
use crate::scenario::Scenario;
use crate::world::AgentState;
use anyhow::Result;
use rayon::prelude::*;
use serde::Serialize;
use statrs::distribution::{ContinuousCDF, Normal};

/// Counts of one run (or a sum of runs).
#[derive(Clone, Copy, Debug, Default, Serialize, PartialEq)]
pub struct Counts {
    /// Pair-steps whose summed constraint was tight (slack within 1e-6 m/s).
    pub tight: u64,
    /// Of those, how many realized conditions failed.
    pub tight_failed: u64,
    /// Pair-steps in the interaction zone (`|d| < 2 r_ij`).
    pub zone: u64,
    /// Of those, how many realized conditions failed.
    pub zone_failed: u64,
    /// Recorded states with a margin violated.
    pub violating_states: u64,
    /// Recorded states.
    pub states: u64,
}

impl std::ops::AddAssign for Counts {
    fn add_assign(&mut self, o: Counts) {
        self.tight += o.tight;
        self.tight_failed += o.tight_failed;
        self.zone += o.zone;
        self.zone_failed += o.zone_failed;
        self.violating_states += o.violating_states;
        self.states += o.states;
    }
}

/// A sink that compares each step's constraints with the next step's realized velocities.
pub struct CalibrationSink {
    scenario: Scenario,
    prev: Option<(Vec<AgentState>, Vec<Decision>)>,
    /// The counts so far.
    pub counts: Counts,
}

impl CalibrationSink {
    /// A sink for runs of `scn`.
    pub fn new(scn: &Scenario) -> Self {
        Self {
            scenario: scn.clone(),
            prev: None,
            counts: Counts::default(),
        }
    }
}

impl StepSink for CalibrationSink {
    fn on_step(&mut self, rec: &StepRecord<'_>) -> Result<()> {
        let n = rec.states.len();
        self.counts.states += 1;
        let violated = (0..n).any(|a| {
            (a + 1..n).any(|b| {
                let r = self.scenario.agents[a].spec.radius + self.scenario.agents[b].spec.radius;
                (rec.states[a].position - rec.states[b].position).norm() < r
            })
        });
        self.counts.violating_states += u64::from(violated);
        if let Some((states, decisions)) = &self.prev {
            let obs = |i: usize| AgentObs {
                id: i,
                position: states[i].position,
                velocity: states[i].velocity,
                spec: self.scenario.agents[i].spec.clone(),
            };
            for a in 0..n {
                for b in a + 1..n {
                    if decisions[a].status != QpStatus::Optimal
                        || decisions[b].status != QpStatus::Optimal
                    {
                        continue;
                    }
                    let t = pair_terms(&obs(a), &obs(b), &self.scenario.method);
                    let dist = t.d.norm();
                    let r =
                        self.scenario.agents[a].spec.radius + self.scenario.agents[b].spec.radius;
                    if dist == 0.0 || dist >= 2.0 * r {
                        continue;
                    }
                    // Slack of -2 d^T (u_a - u_b) <= b, normalized by |2 d| (m/s).
                    let du = decisions[a].command - decisions[b].command;
                    let slack = (t.bound + 2.0 * t.d.dot(&du)) / (2.0 * dist);
                    let realized = rec.states[a].velocity - rec.states[b].velocity;
                    let failed = 2.0 * t.d.dot(&realized) + t.gain * t.h < 0.0;
                    self.counts.zone += 1;
                    self.counts.zone_failed += u64::from(failed);
                    if slack.abs() <= 1e-6 {
                        self.counts.tight += 1;
                        self.counts.tight_failed += u64::from(failed);
                    }
                }
            }
        }
        self.prev =
            (!rec.decisions.is_empty()).then(|| (rec.states.to_vec(), rec.decisions.to_vec()));
        Ok(())
    }
}

/// One row of the calibration table.
#[derive(Clone, Debug, Serialize)]
pub struct CalibrationRow {
    /// Controller.
    pub controller: String,
    /// Confidence level.
    pub alpha: f64,
    /// The chance-constraint bound `1 - alpha`.
    pub bound: f64,
    /// The Gaussian prediction for a tight constraint, `1 - Phi(k_alpha)`.
    pub predicted_tight: f64,
    /// Counts over all seeds.
    pub counts: Counts,
    /// `tight_failed / tight`.
    pub tight_rate: Option<f64>,
    /// Wilson 95% interval of the tight rate.
    pub tight_interval: Option<(f64, f64)>,
    /// `zone_failed / zone`.
    pub zone_rate: Option<f64>,
}

/// The Wilson score interval (95%) of `k` successes in `n`.
pub fn wilson(k: u64, n: u64) -> Option<(f64, f64)> {
    if n == 0 {
        return None;
    }
    let (k, n, z) = (k as f64, n as f64, 1.959964);
    let p = k / n;
    let den = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / den;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / den;
    Some(((centre - half).max(0.0), (centre + half).min(1.0)))
}

/// Runs the calibration study.
pub fn run(ctx: &Ctx) -> Result<()> {
    let mut scn = ctx
        .scenario("swap6.toml")?
        .with_agents(12)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    // Noise large enough to matter: sigma 0.1 m/s per axis.
    for a in scn.agents.iter_mut() {
        a.spec.noise_cov = crate::model::Mat2::identity() * 0.01;
    }
    let alphas: &[f64] = if ctx.quick {
        &[0.5, 0.95]
    } else {
        &[0.5, 0.7, 0.8, 0.9, 0.95, 0.99, 0.999]
    };
    let seeds: u64 = if ctx.quick { 1 } else { 8 };
    let kinds = [ControllerKind::Risk, ControllerKind::Centralized];
    let mut jobs = Vec::new();
    for &kind in &kinds {
        for &alpha in alphas {
            for seed in 1..=seeds {
                jobs.push((kind, alpha, seed));
            }
        }
    }
    let bar = progress(jobs.len() as u64, "calibration");
    let results: Vec<(ControllerKind, f64, Counts)> = jobs
        .into_par_iter()
        .map(|(kind, alpha, seed)| {
            let mut s = scn.clone();
            s.method = s
                .method
                .with_alpha_c(alpha, s.method.c)
                .map_err(|e| anyhow::anyhow!(e))?;
            let mut sink = CalibrationSink::new(&s);
            run_trial(&s, kind, seed, &mut sink)?;
            bar.inc(1);
            Ok((kind, alpha, sink.counts))
        })
        .collect::<Result<_>>()?;
    bar.finish_and_clear();
    let n01 = Normal::standard();
    let mut rows = Vec::new();
    for &kind in &kinds {
        for &alpha in alphas {
            let mut c = Counts::default();
            for r in results.iter().filter(|r| r.0 == kind && r.1 == alpha) {
                c += r.2;
            }
            let k = crate::risk::cvar_factor(alpha);
            rows.push(CalibrationRow {
                controller: kind.name().into(),
                alpha,
                bound: 1.0 - alpha,
                predicted_tight: 1.0 - n01.cdf(k),
                counts: c,
                tight_rate: (c.tight > 0).then(|| c.tight_failed as f64 / c.tight as f64),
                tight_interval: wilson(c.tight_failed, c.tight),
                zone_rate: (c.zone > 0).then(|| c.zone_failed as f64 / c.zone as f64),
            });
        }
    }
    ctx.write_json("calibration.json", &rows)?;
    let mut md = String::from("# Calibration of the confidence level\n\n");
    md.push_str(&format!(
        "{} Twelve-agent swap, velocity noise sigma 0.1 m/s per axis, {seeds} seed(s) per alpha. For every pair closer than twice its margin and every step, the constraint of that step is compared with the realized velocities of the next: the realized barrier condition `2 d.(v_i - v_j) + g h >= 0` fails or holds. *Tight* pair-steps are those whose summed constraint had zero slack (within 1e-6 m/s): for them the Gaussian model predicts a failure rate of exactly `1 - Phi(k_alpha)`, below the chance bound `1 - alpha`.\n\n",
        ctx.preamble("calibration")
    ));
    md.push_str("| controller | alpha | bound 1-alpha | predicted (tight) | tight pair-steps | failed | rate (95% interval) | zone pair-steps | zone rate | states with a violation |\n|---|---|---|---|---|---|---|---|---|---|\n");
    for r in &rows {
        let c = &r.counts;
        md.push_str(&format!(
            "| {} | {} | {:.4} | {:.5} | {} | {} | {} | {} | {} | {}/{} |\n",
            r.controller,
            r.alpha,
            r.bound,
            r.predicted_tight,
            c.tight,
            c.tight_failed,
            match (r.tight_rate, r.tight_interval) {
                (Some(p), Some((lo, hi))) => format!("{p:.5} ({lo:.5}-{hi:.5})"),
                _ => "-".into(),
            },
            c.zone,
            r.zone_rate
                .map(|v| format!("{v:.5}"))
                .unwrap_or_else(|| "-".into()),
            c.violating_states,
            c.states
        ));
    }
    let held: Vec<String> = rows
        .iter()
        .filter_map(|r| r.tight_interval.map(|(lo, _)| (r, lo)))
        .filter(|(r, lo)| *lo > r.bound)
        .map(|(r, _)| format!("{} at alpha {}", r.controller, r.alpha))
        .collect();
    md.push_str(&if held.is_empty() {
        "\nThe chance bound held: no tight failure rate's 95% interval lies above `1 - alpha`.\n"
            .to_string()
    } else {
        format!(
            "\nThe chance bound was exceeded (interval above `1 - alpha`) for: {}.\n",
            held.join(", ")
        )
    });
    let mut series = Vec::new();
    for &kind in &kinds {
        series.push((
            format!("{} (tight, measured)", kind.name()),
            rows.iter()
                .filter(|r| r.controller == kind.name())
                .filter_map(|r| r.tight_rate.map(|p| (1.0 - r.alpha, p)))
                .collect(),
        ));
    }
    series.push((
        "bound 1 - alpha".into(),
        rows.iter()
            .filter(|r| r.controller == "risk")
            .map(|r| (1.0 - r.alpha, r.bound))
            .collect(),
    ));
    series.push((
        "Gaussian prediction 1 - Phi(k_alpha)".into(),
        rows.iter()
            .filter(|r| r.controller == "risk")
            .map(|r| (1.0 - r.alpha, r.predicted_tight))
            .collect(),
    ));
    line_chart(
        &ctx.path("calibration.png")?,
        &Axes {
            title: "Failure rate of tight barrier conditions".into(),
            x_label: "1 - alpha".into(),
            y_label: "rate".into(),
            log_x: true,
            log_y: true,
        },
        &series,
    )?;
    md.push_str("\n![calibration](calibration.png)\n");
    ctx.write("calibration.md", &md)
}
