//! The swap with N = 6 ... 100 agents for every controller, with and without a sensing
//! range, and 200 with the range; the crowd (`crowd.toml`) with 200 and 1,000 agents for
//! riskshare and ORCA over the same neighbour lists: completion, violations, deadlocks
//! (no completion within the step limit) and wall time per step, against N.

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
    /// `swap` or `crowd`.
    pub scenario: String,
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
        &[6, 12, 24, 50, 100, 200]
    };
    // Beyond this only the rows with a sensing range run (the others are quadratic).
    let full_max = 100;
    let crowd = ctx.scenario("crowd.toml")?;
    let crowd_sizes: &[usize] = if ctx.quick { &[100] } else { &[200, 1000] };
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
            if (kind == ControllerKind::Centralized && n > centralized_max)
                || (range.is_none() && n > full_max)
            {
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
    let crowd_variants = [ControllerKind::Risk, ControllerKind::Orca];
    for &n in crowd_sizes {
        let scn = crowd.with_agents(n).map_err(|e| anyhow::anyhow!("{e}"))?;
        for kind in crowd_variants {
            // Each seed is a different crowd (its starts and goals are drawn per trial).
            for seed in 1..=seeds {
                jobs.push(Job {
                    label: format!("crowd|{n}|{}", kind.name()),
                    scenario: scn.clone(),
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
    let mut cases: Vec<(String, usize, ControllerKind, Option<f64>, String)> = Vec::new();
    for &n in sizes {
        for &(kind, range) in &variants {
            let label = format!(
                "{n}|{}|{}",
                kind.name(),
                range.map(|r| r.to_string()).unwrap_or_default()
            );
            cases.push(("swap".into(), n, kind, range, label));
        }
    }
    for &n in crowd_sizes {
        for kind in crowd_variants {
            let label = format!("crowd|{n}|{}", kind.name());
            cases.push(("crowd".into(), n, kind, crowd.method.sensing_range, label));
        }
    }
    for (scenario, n, kind, range, label) in cases {
        {
            let mine: Vec<_> = results.iter().filter(|r| r.label == label).collect();
            if mine.is_empty() {
                continue;
            }
            let steps: u64 = mine.iter().map(|r| r.summary.steps).sum();
            let wall: f64 = mine.iter().map(|r| r.wall_s).sum();
            let per_step = (steps > 0).then(|| 1e3 * wall / steps as f64);
            rows.push(ScaleRow {
                scenario,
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
    let mut md = String::from("# Scale: the swap and the crowd with N agents\n\n");
    md.push_str(&format!(
        "{} N agents on a circle (2 m of arc apart, at least 5 m radius), each to its antipode; {seeds} seed(s) per row; step limit 120 s per 5 m of radius; a deadlock is a run that did not complete within it. \"range\" rows observe only agents within {SENSING_RANGE_M} m. The centralized QP is run up to N = {centralized_max} (one Clarabel QP over 2N variables and N(N-1)/2 rows per step). Wall time is one thread deciding for every agent in turn. With a range, agents interact (count risk, keep a row) only within half of it (method.md, second edition, section 3), and the in-process runner finds each agent's neighbours on one uniform grid per step (the same lists for ORCA); at N = 200 only the rows with a range run. The crowd (`scenarios/crowd.toml`, `--agents N`): random starts and goals (2 m apart) in a square sized for 0.05 agents per m^2, drawn anew for each seed, 3 m range, the detour rule in the nominal (method.md section 7), {seeds} seed(s).\n\n",
        ctx.preamble("scale")
    ));
    md.push_str("| scenario | N | controller | range (m) | completed | deadlocks | violations | relaxed steps | min margin (m) | mean completion (s) | mean intervention (s) | ms / step | us / decision |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in &rows {
        md.push_str(&format!(
            "| {} | {} | {} | {} | {}/{} | {} | {} | {} | {:.3} | {} | {} | {} | {} |\n",
            r.scenario,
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
                    .filter(|r| {
                        r.scenario == "swap"
                            && r.controller == kind.name()
                            && r.sensing_range_m == range
                    })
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
    // The cost of a world step against N, with lines through the first point of the
    // ranged swap for N and N^2 (linear and quadratic growth).
    let mut cost: Vec<Series> = series(&|r| r.wall_ms_per_step);
    for kind in crowd_variants {
        cost.push((
            format!("{} (crowd)", kind.name()),
            rows.iter()
                .filter(|r| r.scenario == "crowd" && r.controller == kind.name())
                .filter_map(|r| r.wall_ms_per_step.map(|y| (r.agents as f64, y)))
                .collect(),
        ));
    }
    let anchor = rows
        .iter()
        .find(|r| r.scenario == "swap" && r.controller == "risk" && r.sensing_range_m.is_some())
        .and_then(|r| r.wall_ms_per_step.map(|y| (r.agents as f64, y)));
    if let Some((n0, y0)) = anchor {
        let ns: Vec<f64> = rows.iter().map(|r| r.agents as f64).collect();
        let top = ns.iter().copied().fold(n0, f64::max);
        for (name, power) in [("~ N", 1), ("~ N^2", 2)] {
            let line = [n0, top]
                .iter()
                .map(|&n| (n, y0 * (n / n0).powi(power)))
                .collect();
            cost.push((name.into(), line));
        }
    }
    line_chart(
        &ctx.path("scale_step_cost.png")?,
        &Axes {
            title: "Wall time per world step (every agent's decision, one thread)".into(),
            x_label: "agents N".into(),
            y_label: "ms per step".into(),
            log_x: true,
            log_y: true,
        },
        &cost,
    )?;
    md.push_str(
        "\n![completion](scale_completion.png)\n\n![decision time](scale_decision_time.png)\n\n![cost of a world step against N](scale_step_cost.png)\n",
    );
    ctx.write("scale.md", &md)
}
