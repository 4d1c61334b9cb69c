//! Message loss: violations and completion of the six-agent swap when each agent loses
//! each observation with probability p (it then decides from the last one it received).

use super::{Ctx, Job, fmt_opt, mean, run_jobs};
use crate::runner::{ControllerKind, RunOptions};
use anyhow::Result;
use serde::Serialize;

/// One row of the loss table.
#[derive(Clone, Debug, Serialize)]
pub struct LossRow {
    /// Loss probability.
    pub loss: f64,
    /// Controller.
    pub controller: String,
    /// Runs.
    pub seeds: usize,
    /// Completed runs.
    pub completed: usize,
    /// Violating states, summed.
    pub violations: u64,
    /// Smallest margin (m).
    pub min_margin_m: f64,
    /// Mean completion (s) of completed runs.
    pub mean_completion_s: Option<f64>,
}

/// Runs the loss study.
pub fn run(ctx: &Ctx) -> Result<()> {
    let scn = ctx.scenario("swap6.toml")?;
    let seeds: u64 = if ctx.quick { 2 } else { 10 };
    let losses = [0.0, 0.01, 0.05, 0.2];
    let kinds = [
        ControllerKind::Risk,
        ControllerKind::Equal,
        ControllerKind::Orca,
    ];
    let mut jobs = Vec::new();
    for &p in &losses {
        for &kind in &kinds {
            for seed in 1..=seeds {
                jobs.push(Job {
                    label: format!("{p}"),
                    scenario: scn.clone(),
                    kind,
                    seed,
                    options: RunOptions {
                        observation_loss: p,
                    },
                });
            }
        }
    }
    let results = run_jobs(jobs, "message loss")?;
    let mut rows = Vec::new();
    for &p in &losses {
        for &kind in &kinds {
            let mine: Vec<_> = results
                .iter()
                .filter(|r| r.label == format!("{p}") && r.kind == kind)
                .collect();
            rows.push(LossRow {
                loss: p,
                controller: kind.name().into(),
                seeds: mine.len(),
                completed: mine
                    .iter()
                    .filter(|r| r.summary.completion_time_s.is_some())
                    .count(),
                violations: mine.iter().map(|r| r.summary.violations).sum(),
                min_margin_m: mine
                    .iter()
                    .map(|r| r.summary.min_margin_m)
                    .fold(f64::INFINITY, f64::min),
                mean_completion_s: mean(mine.iter().filter_map(|r| r.summary.completion_time_s)),
            });
        }
    }
    ctx.write_json("loss.json", &rows)?;
    let mut md = String::from("# Message loss\n\n");
    md.push_str(&format!(
        "{} Six-agent swap, {seeds} seeds per row: every agent loses each observation (of itself or of another agent) independently with probability p at every step and decides from the last one it received (`riskshare run --observation-loss p`). The DDS counterpart (netem loss on loopback) is in the test suite.\n\n",
        ctx.preamble("loss")
    ));
    md.push_str("| p | controller | completed | violations | min margin (m) | mean completion (s) |\n|---|---|---|---|---|---|\n");
    for r in &rows {
        md.push_str(&format!(
            "| {} | {} | {}/{} | {} | {:.3} | {} |\n",
            r.loss,
            r.controller,
            r.completed,
            r.seeds,
            r.violations,
            r.min_margin_m,
            fmt_opt(r.mean_completion_s, 1)
        ));
    }
    ctx.write("loss.md", &md)
}
