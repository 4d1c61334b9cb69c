//! The swap with N = 6 ... 100 agents for every controller, with and without a sensing
//! range: completion, violations, deadlocks (no completion within the step limit) and
//! wall time per step.

use super::charts::{Axes, Series, line_chart};
use super::{Ctx, Job, fmt_opt, mean, run_jobs};
use crate::runner::ControllerKind;
use anyhow::Result;
use serde::Serialize;

/// The sensing range of the "with range" rows (m): about four pairwise margins.
pub const SENSING_RANGE_M: f64 = 3.0;

/// One row of the scale table.
#[derive(Clone, Debug, Serialize)]
pub struct ScaleRow {
    /// Number of agents.
    pub agents: usize,
    /// Controller.
    pub controller: String,
    /// Sensing range (m), if any.
    pub sensing_range_m: Option<f64>,
    /// Seeds run.
    pub seeds: usize,
    /// Runs that completed.
    pub completed: usize,
    /// Runs that did not complete within the step limit.
    pub deadlocks: usize,
    /// Violating states, summed over seeds.
    pub violations: u64,
    /// Smallest margin (m).
    pub min_margin_m: f64,
    /// Steps with a relaxed QP, summed over seeds.
    pub relaxed_steps: u64,
    /// Mean completion (s) over completed runs.
    pub mean_completion_s: Option<f64>,
    /// Mean intervention (s).
    pub mean_intervention_s: Option<f64>,
    /// Wall time per step, all agents' decisions in one thread (ms).
    pub wall_ms_per_step: Option<f64>,
    /// Wall time per agent decision (us).
    pub us_per_decision: Option<f64>,
}

/// Runs the scale study.
pub fn run(ctx: &Ctx) -> Result<()> {
    let base = ctx.scenario("swap6.toml")?;
    let sizes: &[usize] = if ctx.quick {
        &[6, 12]
    } else {
        &[6, 12, 24, 50, 100]
    };
    let seeds: u64 = if ctx.quick { 1 } else { 3 };
    let centralized_max = if ctx.quick { 12 } else { 50 };
    let variants: Vec<(ControllerKind, Option<f64>)> = vec![
        (ControllerKind::Risk, None),
        (ControllerKind::Risk, Some(SENSING_RANGE_M)),
        (ControllerKind::Equal, None),
        (ControllerKind::Centralized, None),
        (ControllerKind::Orca, None),
        (ControllerKind::Orca, Some(SENSING_RANGE_M)),
    ];
    let mut jobs = Vec::new();
    for &n in sizes {
        let mut scn = base.with_agents(n).map_err(|e| anyhow::anyhow!("{e}"))?;
        // A larger circle needs a longer limit: 120 s per 5 m of radius.
        let radius = scn.agents[0].start.norm().max(5.0);
        scn.max_steps = ((120.0 * radius / 5.0) / scn.dt).ceil() as u64;
        for &(kind, range) in &variants {
            if kind == ControllerKind::Centralized && n > centralized_max {
                continue;
            }
            let mut s = scn.clone();
            s.method = s.method.with_sensing_range(range);
            for seed in 1..=seeds {
                jobs.push(Job {
                    label: format!(
                        "{n}|{}|{}",
                        kind.name(),
                        range.map(|r| r.to_string()).unwrap_or_default()
                    ),
                    scenario: s.clone(),
                    kind,
                    seed,
                    options: Default::default(),
                });
            }
        }
    }
    // Largest jobs first, so that the two cores finish together.
    jobs.sort_by_key(|j| std::cmp::Reverse(j.scenario.agents.len()));
    let results = run_jobs(jobs, "scale")?;
    let mut rows = Vec::new();
    for &n in sizes {
        for &(kind, range) in &variants {
            let label = format!(
                "{n}|{}|{}",
                kind.name(),
                range.map(|r| r.to_string()).unwrap_or_default()
            );
            let mine: Vec<_> = results.iter().filter(|r| r.label == label).collect();
            if mine.is_empty() {
                continue;
            }
            let steps: u64 = mine.iter().map(|r| r.summary.steps).sum();
            let wall: f64 = mine.iter().map(|r| r.wall_s).sum();
            let per_step = (steps > 0).then(|| 1e3 * wall / steps as f64);
            rows.push(ScaleRow {
                agents: n,
                controller: kind.name().into(),
                sensing_range_m: range,
                seeds: mine.len(),
                completed: mine
                    .iter()
                    .filter(|r| r.summary.completion_time_s.is_some())
                    .count(),
                deadlocks: mine
                    .iter()
                    .filter(|r| r.summary.completion_time_s.is_none())
                    .count(),
                violations: mine.iter().map(|r| r.summary.violations).sum(),
                min_margin_m: mine
                    .iter()
                    .map(|r| r.summary.min_margin_m)
                    .fold(f64::INFINITY, f64::min),
                relaxed_steps: mine.iter().map(|r| r.summary.relaxed_steps).sum(),
                mean_completion_s: mean(mine.iter().filter_map(|r| r.summary.completion_time_s)),
                mean_intervention_s: mean(mine.iter().map(|r| r.summary.intervention_s)),
                wall_ms_per_step: per_step,
                us_per_decision: per_step.map(|ms| 1e3 * ms / n as f64),
            });
        }
    }
    ctx.write_json("scale.json", &rows)?;
    let mut md = String::from("# Scale: the swap with N agents\n\n");
    md.push_str(&format!(
        "{} N agents on a circle (2 m of arc apart, at least 5 m radius), each to its antipode; {seeds} seed(s) per row; step limit 120 s per 5 m of radius; a deadlock is a run that did not complete within it. \"range\" rows observe only agents within {SENSING_RANGE_M} m. The centralized QP is run up to N = {centralized_max} (one Clarabel QP over 2N variables and N(N-1)/2 rows per step). Wall time is one thread deciding for every agent in turn. With a range, agents interact (count risk, keep a row) only within half of it (method.md, second edition, section 3).\n\n",
        ctx.preamble("scale")
    ));
    md.push_str("| N | controller | range (m) | completed | deadlocks | violations | relaxed steps | min margin (m) | mean completion (s) | mean intervention (s) | ms / step | us / decision |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in &rows {
        md.push_str(&format!(
            "| {} | {} | {} | {}/{} | {} | {} | {} | {:.3} | {} | {} | {} | {} |\n",
            r.agents,
            r.controller,
            r.sensing_range_m
                .map(|v| format!("{v}"))
                .unwrap_or_else(|| "-".into()),
            r.completed,
            r.seeds,
            r.deadlocks,
            r.violations,
            r.relaxed_steps,
            r.min_margin_m,
            fmt_opt(r.mean_completion_s, 1),
            fmt_opt(r.mean_intervention_s, 1),
            fmt_opt(r.wall_ms_per_step, 3),
            fmt_opt(r.us_per_decision, 2)
        ));
    }
    let series = |f: &dyn Fn(&ScaleRow) -> Option<f64>| -> Vec<Series> {
        variants
            .iter()
            .map(|&(kind, range)| {
                let name = format!(
                    "{}{}",
                    kind.name(),
                    if range.is_some() { " + range" } else { "" }
                );
                let pts = rows
                    .iter()
                    .filter(|r| r.controller == kind.name() && r.sensing_range_m == range)
                    .filter_map(|r| f(r).map(|y| (r.agents as f64, y)))
                    .collect();
                (name, pts)
            })
            .collect()
    };
    line_chart(
        &ctx.path("scale_completion.png")?,
        &Axes {
            title: "Mean completion time (completed runs)".into(),
            x_label: "agents N".into(),
            y_label: "completion (s)".into(),
            log_x: true,
            log_y: false,
        },
        &series(&|r| r.mean_completion_s),
    )?;
    line_chart(
        &ctx.path("scale_decision_time.png")?,
        &Axes {
            title: "Wall time per agent decision".into(),
            x_label: "agents N".into(),
            y_label: "us per decision".into(),
            log_x: true,
            log_y: true,
        },
        &series(&|r| r.us_per_decision),
    )?;
    md.push_str(
        "\n![completion](scale_completion.png)\n\n![decision time](scale_decision_time.png)\n",
    );
    ctx.write("scale.md", &md)
}
