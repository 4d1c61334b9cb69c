//! The paper's experiments: the ramp-merge safety study and the six-agent position swap
//! against the equal-share, centralized and ORCA controllers. Figures come from the
//! recorded bags (`bags/`), so each can be traced back to its run.

use super::{Ctx, Job, JobResult, fmt_opt, mean, progress, run_jobs};
use crate::bag::{BagOptions, Trace, read_trace, record_trial};
use crate::metrics::TrialSummary;
use crate::model::AgentObs;
use crate::report::plots::{
    deviation_figure, distance_figure, pair_share_figure, share_figure, trajectory_figure,
};
use crate::report::riskmap::{Extent, MapStyle, Probe, RiskGrid, render};
use crate::runner::ControllerKind;
use crate::scenario::Scenario;
use anyhow::{Context, Result};
use rayon::prelude::*;
use serde::Serialize;
use std::path::PathBuf;

/// The four controllers of the swap comparison, in table order.
pub const SWAP_CONTROLLERS: [ControllerKind; 4] = [
    ControllerKind::Risk,
    ControllerKind::Equal,
    ControllerKind::Centralized,
    ControllerKind::Orca,
];

/// One row of the swap table.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct SwapRow {
    /// Controller.
    pub controller: String,
    /// The seed-`seed` run (the one with figures).
    pub run: TrialSummary,
    /// Runs (seeds) in the multi-seed statistics.
    pub seeds: usize,
    /// How many of them completed.
    pub completed: usize,
    /// Mean completion time over the completed runs (s).
    pub mean_completion_s: Option<f64>,
    /// Mean intervention duration (s).
    pub mean_intervention_s: Option<f64>,
    /// Mean of the mean deviations.
    pub mean_deviation: Option<f64>,
    /// Violations summed over seeds.
    pub violations: u64,
    /// Smallest margin over seeds (m).
    pub min_margin_m: f64,
}

/// The ramp-merge results of one controller.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct RampRow {
    /// Controller.
    pub controller: String,
    /// Trials.
    pub trials: usize,
    /// Trials with at least one violation.
    pub trials_with_violation: usize,
    /// Recorded states with a violation, summed.
    pub violations: u64,
    /// Smallest centre distance over all trials (m).
    pub min_distance_m: f64,
    /// Mean completion time (s) over completed trials.
    pub mean_completion_s: Option<f64>,
    /// Mean of the mean deviations (m/s, or m/s^2 for double integrators).
    pub mean_deviation: Option<f64>,
    /// Trials with a relaxed step (either stage).
    pub trials_relaxed: usize,
    /// Trials with a stage-2 step (every row softened).
    pub trials_relaxed_all: usize,
    /// Recorded states with a vehicle off the road, summed (`None`: no road edges).
    pub off_road: Option<u64>,
    /// The largest distance of a vehicle's centre from its lane's centreline (m).
    pub max_lateral_m: Option<f64>,
    /// Trials in which some share moved by 0.2 or more.
    pub trials_shares_moved: usize,
}

/// Everything the paper study measured (written as `paper.json`).
#[derive(Clone, Debug, Serialize)]
pub struct PaperResults {
    /// Ramp merge in the paper's dynamics (double integrators), one row per controller
    /// (the paper: risk only).
    pub ramp: Vec<RampRow>,
    /// The trial whose shares are drawn like the paper's Fig. 2 (`ramp_pair_shares.png`).
    pub ramp_share_trial: u64,
    /// The same ramp merge with single integrators (`ramp_merge_si.toml`).
    pub ramp_si: Vec<RampRow>,
    /// Six-agent swap, one row per controller.
    pub swap: Vec<SwapRow>,
    /// The seed of the swap runs with figures.
    pub swap_seed: u64,
    /// The same swap statistics with a softer barrier (every gain `gamma = 0.5`).
    pub swap_soft: Vec<SwapRow>,
}

/// The softer barrier gain of the second swap table.
pub const SOFT_GAMMA: f64 = 0.5;

fn ramp_row(kind: ControllerKind, trials: &[TrialSummary]) -> RampRow {
    RampRow {
        controller: kind.name().into(),
        trials: trials.len(),
        trials_with_violation: trials.iter().filter(|t| t.violations > 0).count(),
        violations: trials.iter().map(|t| t.violations).sum(),
        min_distance_m: trials
            .iter()
            .map(|t| t.min_distance_m)
            .fold(f64::INFINITY, f64::min),
        mean_completion_s: mean(trials.iter().filter_map(|t| t.completion_time_s)),
        mean_deviation: mean(trials.iter().map(|t| t.mean_deviation)),
        trials_relaxed: trials.iter().filter(|t| t.relaxed_steps > 0).count(),
        trials_relaxed_all: trials.iter().filter(|t| t.relaxed_all_steps > 0).count(),
        off_road: trials
            .iter()
            .filter_map(|t| t.off_road)
            .reduce(|a, b| a + b),
        max_lateral_m: trials
            .iter()
            .filter_map(|t| t.max_lateral_deviation_m)
            .reduce(f64::max),
        trials_shares_moved: trials
            .iter()
            .filter(|t| t.share_swing >= SHARES_MOVED)
            .count(),
    }
}

/// A share that swings by this much over a trial has "moved" (the bar).
pub const SHARES_MOVED: f64 = 0.2;

/// The other controllers of the ramp tables, run in-process.
const RAMP_OTHERS: [ControllerKind; 3] = [
    ControllerKind::Equal,
    ControllerKind::Centralized,
    ControllerKind::Orca,
];

/// Every controller of the single-integrator ramp table.
const SI_KINDS: [ControllerKind; 4] = [
    ControllerKind::Risk,
    ControllerKind::Equal,
    ControllerKind::Centralized,
    ControllerKind::Orca,
];

/// Ramp table rows: `trials` seeds of each of `kinds` on `scn`, in-process.
fn ramp_rows_of(
    scn: &Scenario,
    label: &str,
    trials: u64,
    kinds: &[ControllerKind],
) -> Result<Vec<RampRow>> {
    let jobs: Vec<Job> = kinds
        .iter()
        .flat_map(|&kind| (1..=trials).map(move |seed| (kind, seed)))
        .map(|(kind, seed)| Job {
            label: label.into(),
            scenario: scn.clone(),
            kind,
            seed,
            options: Default::default(),
        })
        .collect();
    let results = run_jobs(jobs, label)?;
    Ok(kinds
        .iter()
        .map(|&kind| {
            let t: Vec<TrialSummary> = results
                .iter()
                .filter(|r| r.kind == kind)
                .map(|r| r.summary.clone())
                .collect();
            ramp_row(kind, &t)
        })
        .collect())
}

/// The swap table rows from the figure runs and the multi-seed runs.
pub fn swap_rows(
    figure_runs: &[(ControllerKind, TrialSummary)],
    stats: &[JobResult],
) -> Vec<SwapRow> {
    figure_runs
        .iter()
        .map(|(kind, run)| {
            let mine: Vec<&TrialSummary> = stats
                .iter()
                .filter(|r| r.kind == *kind)
                .map(|r| &r.summary)
                .collect();
            SwapRow {
                controller: kind.name().into(),
                run: run.clone(),
                seeds: mine.len(),
                completed: mine
                    .iter()
                    .filter(|t| t.completion_time_s.is_some())
                    .count(),
                mean_completion_s: mean(mine.iter().filter_map(|t| t.completion_time_s)),
                mean_intervention_s: mean(mine.iter().map(|t| t.intervention_s)),
                mean_deviation: mean(mine.iter().map(|t| t.mean_deviation)),
                violations: mine.iter().map(|t| t.violations).sum(),
                min_margin_m: mine
                    .iter()
                    .map(|t| t.min_margin_m)
                    .fold(f64::INFINITY, f64::min),
            }
        })
        .collect()
}

/// Records `kind` on `scn` with `seed` into `bags/<name>.mcap`.
fn record(
    ctx: &Ctx,
    name: &str,
    scn: &Scenario,
    kind: ControllerKind,
    seed: u64,
) -> Result<(PathBuf, TrialSummary)> {
    let path = ctx.path(&format!("bags/{name}.mcap"))?;
    let summary = record_trial(&path, scn, kind, seed, BagOptions::default())
        .with_context(|| format!("recording {}", path.display()))?;
    Ok((path, summary))
}

fn traces(paths: &[PathBuf]) -> Result<Vec<Trace>> {
    paths
        .par_iter()
        .map(|p| read_trace(p).map_err(|e| anyhow::anyhow!("{}: {e}", p.display())))
        .collect()
}

/// The observation at step `k` of a trace (for risk maps).
fn observation_at(t: &Trace, k: usize) -> Vec<AgentObs> {
    crate::world::observe(&t.steps[k].states, &t.scenario)
}

/// The step where the riskiest agent's risk peaks: the boxed-in moment.
fn peak_risk_step(t: &Trace) -> Option<(usize, usize)> {
    let mut best: Option<(f64, usize, usize)> = None;
    for (k, s) in t.steps.iter().enumerate() {
        for (i, d) in s.decisions.iter().enumerate() {
            if best.is_none_or(|b| d.risk > b.0) {
                best = Some((d.risk, k, i));
            }
        }
    }
    best.map(|(_, k, i)| (k, i))
}

fn riskmap(ctx: &Ctx, t: &Trace, k: usize, rel: &str, title: &str) -> Result<()> {
    let agents = observation_at(t, k);
    let extent = Extent::around(&agents, 1.0);
    let grid = RiskGrid::compute(
        &agents,
        &t.scenario.method,
        Probe::default_for(&agents),
        extent,
        300,
    );
    let style = MapStyle {
        width_px: 700,
        velocity_scale_s: 1.0,
        title: title.into(),
        labels: t.names.clone(),
    };
    render(&grid, &agents, &style, &ctx.path(rel)?)
}

/// Runs the paper study into `ctx.out`.
pub fn run(ctx: &Ctx) -> Result<()> {
    let ramp = ctx.scenario("ramp_merge.toml")?;
    let swap = ctx.scenario("swap6.toml")?;
    let ramp_trials: u64 = if ctx.quick { 5 } else { 50 };
    let swap_seeds: u64 = if ctx.quick { 2 } else { 10 };

    // Ramp merge: the risk-aware trials recorded (the distance figure is drawn from
    // them), the other controllers in-process for the table.
    let bar = progress(ramp_trials, "ramp merge (bags)");
    let recorded: Vec<(PathBuf, TrialSummary)> = (1..=ramp_trials)
        .into_par_iter()
        .map(|seed| {
            let r = record(
                ctx,
                &format!("ramp_merge_risk_seed{seed}"),
                &ramp,
                ControllerKind::Risk,
                seed,
            );
            bar.inc(1);
            r
        })
        .collect::<Result<_>>()?;
    bar.finish_and_clear();
    let mut ramp_rows = vec![ramp_row(
        ControllerKind::Risk,
        &recorded.iter().map(|r| r.1.clone()).collect::<Vec<_>>(),
    )];
    let others = ramp_rows_of(&ramp, "ramp merge (others)", ramp_trials, &RAMP_OTHERS)?;
    ramp_rows.extend(others);
    let ramp_si = ramp_rows_of(
        &ctx.scenario("ramp_merge_si.toml")?,
        "ramp merge, single integrators",
        ramp_trials,
        &SI_KINDS,
    )?;
    let ramp_traces = traces(&recorded.iter().map(|r| r.0.clone()).collect::<Vec<_>>())?;
    distance_figure(&ramp_traces, &ctx.path("ramp_distance.png")?)?;
    share_figure(&ramp_traces[..1], &ctx.path("ramp_shares.png")?)?;
    // The paper's Fig. 2: the trial whose shares swing the most, both views of each pair.
    let (share_index, _) = recorded
        .iter()
        .enumerate()
        .map(|(k, r)| (k, r.1.share_swing))
        .fold(
            (0, f64::NEG_INFINITY),
            |best, x| if x.1 > best.1 { x } else { best },
        );
    let ramp_share_trial = recorded.get(share_index).map_or(1, |r| r.1.seed);
    if let Some(t) = ramp_traces.get(share_index) {
        pair_share_figure(t, &ctx.path("ramp_pair_shares.png")?)?;
    }
    trajectory_figure(&ramp_traces[0], &ctx.path("ramp_trajectories.png")?)?;

    // Six-agent swap: one recorded run per controller (figures), and several seeds
    // in-process (statistics).
    let seed = swap.seed;
    let figure_runs: Vec<(ControllerKind, PathBuf, TrialSummary)> = SWAP_CONTROLLERS
        .par_iter()
        .map(|&kind| {
            record(ctx, &format!("swap6_{}", kind.name()), &swap, kind, seed)
                .map(|(p, s)| (kind, p, s))
        })
        .collect::<Result<_>>()?;
    let swap_traces = traces(&figure_runs.iter().map(|r| r.1.clone()).collect::<Vec<_>>())?;
    let by_kind = |k: ControllerKind| {
        figure_runs
            .iter()
            .position(|r| r.0 == k)
            .map(|i| swap_traces[i].clone())
    };
    let (risk_t, equal_t, central_t) = match (
        by_kind(ControllerKind::Risk),
        by_kind(ControllerKind::Equal),
        by_kind(ControllerKind::Centralized),
    ) {
        (Some(a), Some(b), Some(c)) => (a, b, c),
        _ => anyhow::bail!("swap runs missing"),
    };
    deviation_figure(
        &[risk_t.clone(), central_t.clone()],
        &ctx.path("swap_deviation_vs_centralized.png")?,
    )?;
    deviation_figure(
        &[risk_t.clone(), equal_t.clone()],
        &ctx.path("swap_deviation_vs_equal.png")?,
    )?;
    deviation_figure(&swap_traces, &ctx.path("swap_deviation_all.png")?)?;
    share_figure(std::slice::from_ref(&risk_t), &ctx.path("swap_shares.png")?)?;
    for (kind, t) in figure_runs.iter().map(|r| r.0).zip(&swap_traces) {
        trajectory_figure(
            t,
            &ctx.path(&format!("swap_trajectories_{}.png", kind.name()))?,
        )?;
    }
    let mut riskmaps = Vec::new();
    if let Some((k, who)) = peak_risk_step(&risk_t) {
        let time = risk_t.steps[k].time_s;
        let name = risk_t.names.get(who).cloned().unwrap_or_default();
        riskmap(
            ctx,
            &risk_t,
            k,
            "swap_riskmap_risk_peak.png",
            &format!("risk-aware, t = {time:.1} s: {name} at its highest risk"),
        )?;
        riskmaps.push((
            "swap_riskmap_risk_peak.png".to_string(),
            format!(
                "risk-aware at t = {time:.1} s, when {name}'s risk peaks (the boxed-in moment)"
            ),
        ));
        if let Some(ke) = equal_t.steps.iter().position(|s| s.time_s >= time - 1e-9) {
            riskmap(
                ctx,
                &equal_t,
                ke,
                "swap_riskmap_equal_same_time.png",
                &format!("equal shares, t = {time:.1} s"),
            )?;
            riskmaps.push((
                "swap_riskmap_equal_same_time.png".to_string(),
                format!("equal shares at the same time, t = {time:.1} s"),
            ));
        }
        let later = (k + (2.0 / swap.dt) as usize).min(risk_t.steps.len() - 1);
        let tl = risk_t.steps[later].time_s;
        riskmap(
            ctx,
            &risk_t,
            later,
            "swap_riskmap_risk_later.png",
            &format!("risk-aware, t = {tl:.1} s"),
        )?;
        riskmaps.push((
            "swap_riskmap_risk_later.png".to_string(),
            format!("risk-aware two seconds later, t = {tl:.1} s"),
        ));
    }
    let jobs: Vec<Job> = SWAP_CONTROLLERS
        .iter()
        .flat_map(|&kind| (1..=swap_seeds).map(move |s| (kind, s)))
        .map(|(kind, s)| Job {
            label: "swap6".into(),
            scenario: swap.clone(),
            kind,
            seed: s,
            options: Default::default(),
        })
        .collect();
    let stats = run_jobs(jobs, "swap6 (seeds)")?;
    let rows = swap_rows(
        &figure_runs
            .iter()
            .map(|r| (r.0, r.2.clone()))
            .collect::<Vec<_>>(),
        &stats,
    );
    // The same comparison with a softer barrier: earlier intervention, where the paper's
    // "riskiest agents wait" story plays out differently (see paper.md).
    let mut soft = swap.clone();
    for a in soft.agents.iter_mut() {
        a.spec.gamma = SOFT_GAMMA;
    }
    let jobs: Vec<Job> = SWAP_CONTROLLERS
        .iter()
        .flat_map(|&kind| (1..=swap_seeds).map(move |s| (kind, s)))
        .map(|(kind, s)| Job {
            label: "swap6_soft".into(),
            scenario: soft.clone(),
            kind,
            seed: s,
            options: Default::default(),
        })
        .collect();
    let soft_stats = run_jobs(jobs, "swap6 gamma 0.5 (seeds)")?;
    let soft_first: Vec<(ControllerKind, TrialSummary)> = SWAP_CONTROLLERS
        .iter()
        .filter_map(|&k| {
            soft_stats
                .iter()
                .find(|r| r.kind == k && r.seed == 1)
                .map(|r| (k, r.summary.clone()))
        })
        .collect();
    let results = PaperResults {
        ramp: ramp_rows,
        ramp_share_trial,
        ramp_si,
        swap: rows,
        swap_seed: seed,
        swap_soft: swap_rows(&soft_first, &soft_stats),
    };
    ctx.write_json("paper.json", &results)?;
    ctx.write(
        "paper.md",
        &paper_markdown(
            &ctx.preamble("paper"),
            &results,
            &riskmaps,
            swap_seeds,
            ramp_trials,
        ),
    )?;
    if ctx.processes {
        super::processes::compare(ctx, &swap, &results)?;
    }
    Ok(())
}

/// One ramp table (`unit`: of the deviation).
fn ramp_table(rows: &[RampRow], unit: &str) -> String {
    let mut md = format!(
        "| controller | trials | trials with a violation | violating states | min distance (m) | mean completion (s) | mean deviation ({unit}) | relaxed (stage 2) | shares moved | max lateral (m) | off-road states |\n|---|---|---|---|---|---|---|---|---|---|---|\n"
    );
    for row in rows {
        md.push_str(&format!(
            "| {} | {} | {} | {} | {:.2} | {} | {} | {} ({}) | {} | {} | {} |\n",
            row.controller,
            row.trials,
            row.trials_with_violation,
            row.violations,
            row.min_distance_m,
            fmt_opt(row.mean_completion_s, 2),
            fmt_opt(row.mean_deviation, 3),
            row.trials_relaxed,
            row.trials_relaxed_all,
            row.trials_shares_moved,
            fmt_opt(row.max_lateral_m, 2),
            row.off_road.map_or("-".into(), |n| n.to_string()),
        ));
    }
    md
}

fn pct(a: f64, b: f64) -> String {
    format!("{:+.0}%", 100.0 * (a - b) / b)
}

/// The markdown page: our tables, the paper's numbers beside them, and why they differ.
pub fn paper_markdown(
    preamble: &str,
    r: &PaperResults,
    riskmaps: &[(String, String)],
    seeds: u64,
    ramp_trials: u64,
) -> String {
    let mut md = String::from("# The paper's experiments, reproduced\n\n");
    md.push_str(&format!("{preamble} Every number and figure below comes from that command; the bags it records are under `bags/`.\n\n"));
    md.push_str(&format!("## Ramp merge in the paper's dynamics: safety at confidence 0.999 ({ramp_trials} randomised trials, R_safe = 5 m)\n\n"));
    md.push_str("Double integrators (`scenarios/ramp_merge.toml`: `x' = v + eps`, `v' = u`, the command an acceleration, a_max 4 m/s^2, gamma1 0.5, gamma2 2, share gate 10 m^2/s, road edges: the QP keeps each centre within 1.5 m of its lane's centreline, off the road beyond 2 m). ORCA is compared through its velocity: its new velocity becomes the acceleration that reaches it in one step, clipped to the box; it knows no road edges.\n\n");
    md.push_str(&ramp_table(&r.ramp, "m/s^2"));
    md.push_str(&format!("\nThe paper: every pairwise distance of its 50 trials stayed above 5 m. Ours: see the risk row; all {} pairwise distances of the risk-aware trials are in the figure. \"shares moved\": trials in which some share swung by {SHARES_MOVED} or more; relaxed: trials with a relaxed step (stage 2: every row softened, the road rows last).\n\n", 3 * ramp_trials));
    md.push_str(&format!("![pairwise distance, all trials](ramp_distance.png)\n\nThe shares of trial {} (the trial whose shares swing the most), each pair seen by both of its agents, like the paper's Fig. 2:\n\n![shares of each pair](ramp_pair_shares.png)\n\n![shares, trial 1](ramp_shares.png)\n\n![trajectories, trial 1](ramp_trajectories.png)\n\n", r.ramp_share_trial));
    md.push_str("### The same ramp merge with single integrators\n\n`scenarios/ramp_merge_si.toml` (the first round's model: the command a velocity, straight 12-degree ramp, no road edges):\n\n");
    md.push_str(&ramp_table(&r.ramp_si, "m/s"));
    md.push('\n');

    md.push_str(&format!(
        "## Six-agent position swap (seed {} for the figures; statistics over seeds 1-{seeds})\n\n",
        r.swap_seed
    ));
    md.push_str("| controller | completion (s) | mean deviation (m/s) | max deviation (m/s) | intervention (s) | min distance (m) | violations | relaxed steps | completed / seeds | mean completion (s) | mean intervention (s) |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
    for row in &r.swap {
        md.push_str(&swap_table_row(row, &row.controller));
    }
    let get = |name: &str| r.swap.iter().find(|s| s.controller == name);
    md.push_str("\n### Beside the paper\n\n| claim | the paper | riskshare (seed run) | riskshare (mean over seeds) |\n|---|---|---|---|\n");
    if let (Some(risk), Some(eq), Some(cen)) = (get("risk"), get("equal"), get("centralized")) {
        let c = |row: &SwapRow| row.run.completion_time_s;
        md.push_str(&format!(
            "| completion, risk-aware vs centralized | 402 s vs 617 s (-35%) | {} s vs {} s ({}) | {} s vs {} s ({}) |\n",
            fmt_opt(c(risk), 1), fmt_opt(c(cen), 1),
            match (c(risk), c(cen)) { (Some(a), Some(b)) => pct(a, b), _ => "-".into() },
            fmt_opt(risk.mean_completion_s, 1), fmt_opt(cen.mean_completion_s, 1),
            match (risk.mean_completion_s, cen.mean_completion_s) { (Some(a), Some(b)) => pct(a, b), _ => "-".into() },
        ));
        md.push_str(&format!(
            "| intervention duration, risk-aware vs centralized | about 44% shorter | {:.1} s vs {:.1} s ({}) | {} s vs {} s ({}) |\n",
            risk.run.intervention_s, cen.run.intervention_s, pct(risk.run.intervention_s, cen.run.intervention_s.max(1e-9)),
            fmt_opt(risk.mean_intervention_s, 1), fmt_opt(cen.mean_intervention_s, 1),
            match (risk.mean_intervention_s, cen.mean_intervention_s) { (Some(a), Some(b)) if b > 0.0 => pct(a, b), _ => "-".into() },
        ));
        md.push_str(&format!(
            "| completion, risk-aware vs equal shares | 4.7% faster | {} s vs {} s ({}) | {} s vs {} s ({}) |\n",
            fmt_opt(c(risk), 1), fmt_opt(c(eq), 1),
            match (c(risk), c(eq)) { (Some(a), Some(b)) => pct(a, b), _ => "-".into() },
            fmt_opt(risk.mean_completion_s, 1), fmt_opt(eq.mean_completion_s, 1),
            match (risk.mean_completion_s, eq.mean_completion_s) { (Some(a), Some(b)) => pct(a, b), _ => "-".into() },
        ));
    }
    md.push_str("\n**Why the numbers differ.** The paper gives neither its time step, its speed bound, its noise, its `c` nor its deadlock rule, and its times (402 s, 617 s) are on another scale than ours (seconds of sim time at 1 m/s on a 5 m circle), so only the signs of the differences can be compared. ");
    md.push_str(&swap_findings(r));
    md.push_str("\n\n");
    md.push_str("![deviation, risk-aware vs centralized](swap_deviation_vs_centralized.png)\n\n![deviation, risk-aware vs equal](swap_deviation_vs_equal.png)\n\n![deviation, all controllers](swap_deviation_all.png)\n\n![shares, risk-aware](swap_shares.png)\n\n");
    for kind in SWAP_CONTROLLERS {
        md.push_str(&format!(
            "![trajectories, {0}](swap_trajectories_{0}.png)\n\n",
            kind.name()
        ));
    }
    md.push_str(&format!(
        "### The same swap with a softer barrier (gamma = {SOFT_GAMMA} for every agent; statistics over seeds 1-{seeds})\n\n"
    ));
    md.push_str("| controller | completed / seeds | mean completion (s) | mean intervention (s) | mean deviation (m/s) | violations | min margin (m) |\n|---|---|---|---|---|---|---|\n");
    for row in &r.swap_soft {
        md.push_str(&format!(
            "| {} | {}/{} | {} | {} | {} | {} | {:.3} |\n",
            row.controller,
            row.completed,
            row.seeds,
            fmt_opt(row.mean_completion_s, 1),
            fmt_opt(row.mean_intervention_s, 1),
            fmt_opt(row.mean_deviation, 3),
            row.violations,
            row.min_margin_m
        ));
    }
    let soft = PaperResults {
        ramp: Vec::new(),
        ramp_share_trial: r.ramp_share_trial,
        ramp_si: Vec::new(),
        swap: r.swap_soft.clone(),
        swap_seed: r.swap_seed,
        swap_soft: Vec::new(),
    };
    md.push_str(&format!(
        "\nWith the softer barrier: {}\n\n",
        swap_findings(&soft)
    ));
    let soft_row = |n: &str| r.swap_soft.iter().find(|x| x.controller == n);
    if let (Some(rk), Some(eq)) = (soft_row("risk"), soft_row("equal"))
        && (rk.completed > eq.completed
            || (rk.completed == eq.completed && rk.mean_completion_s < eq.mean_completion_s))
    {
        md.push_str("The softer barrier intervenes earlier (the constraint binds at larger distances), which is where the risk-aware split's early, uneven allocation pays off against equal shares, as in the paper; the stiffer default (gamma = 1, method.md's reference set-up) leaves less room for it.\n\n");
    }
    if !riskmaps.is_empty() {
        md.push_str("### Risk maps at the moments the paper discusses\n\n");
        for (file, what) in riskmaps {
            md.push_str(&format!("{what}:\n\n![{what}]({file})\n\n"));
        }
    }
    md
}

/// Sentences that state what the swap table shows (derived from the numbers, so they
/// stay true when the numbers change).
pub fn swap_findings(r: &PaperResults) -> String {
    let mut out = String::new();
    let done: Vec<&SwapRow> = r
        .swap
        .iter()
        .filter(|s| s.mean_completion_s.is_some())
        .collect();
    if let Some(fastest) = done.iter().min_by(|a, b| {
        a.mean_completion_s
            .partial_cmp(&b.mean_completion_s)
            .unwrap_or(std::cmp::Ordering::Equal)
    }) {
        out.push_str(&format!(
            "Over the seeds, the fastest controller here is `{}` (mean completion {} s). ",
            fastest.controller,
            fmt_opt(fastest.mean_completion_s, 1)
        ));
    }
    let get = |n: &str| r.swap.iter().find(|s| s.controller == n);
    if let (Some(risk), Some(eq)) = (get("risk"), get("equal"))
        && let (Some(a), Some(b)) = (risk.mean_completion_s, eq.mean_completion_s)
    {
        out.push_str(&format!(
            "The risk-aware split is {} than equal shares by {:.1}% on average{}. ",
            if a < b { "faster" } else { "slower" },
            100.0 * (a - b).abs() / b,
            if a < b { ", the paper's direction" } else { ", against the paper's direction: the boxed-in agents get the smallest shares and wait, as the paper describes (see the risk maps and the share figure), but here the wait costs more than it saves" }
        ));
    }
    if let (Some(risk), Some(cen)) = (get("risk"), get("centralized"))
        && let (Some(a), Some(b)) = (risk.mean_completion_s, cen.mean_completion_s)
    {
        out.push_str(&format!(
            "Against the centralized QP it is {} by {:.1}%{}. ",
            if a < b { "faster" } else { "slower" },
            100.0 * (a - b).abs() / b,
            if a < b { " (the paper's direction)" } else { ": one QP over every pair coordinates a symmetric jam better than any split can, the opposite of the paper's 402 s vs 617 s" }
        ));
    }
    let stuck: Vec<String> = r
        .swap
        .iter()
        .filter(|s| s.completed < s.seeds)
        .map(|s| {
            format!(
                "`{}` ({} of {} seeds)",
                s.controller,
                s.seeds - s.completed,
                s.seeds
            )
        })
        .collect();
    if !stuck.is_empty() {
        out.push_str(&format!(
            "Deadlocked within the step limit: {}. ",
            stuck.join(", ")
        ));
    }
    let viol: Vec<&str> = r
        .swap
        .iter()
        .filter(|s| s.violations > 0)
        .map(|s| s.controller.as_str())
        .collect();
    if viol.is_empty() {
        out.push_str("No controller violated a margin in any seed. ");
    } else {
        out.push_str(&format!("Margins were violated by: {}. ", viol.join(", ")));
    }
    if let (Some(orca), Some(risk)) = (
        r.ramp.iter().find(|x| x.controller == "orca"),
        r.ramp.iter().find(|x| x.controller == "risk"),
    ) {
        out.push_str(&format!(
            "On the ramp merge, ORCA (same nominal velocities, blind to the noise) violated the 5 m margin in {} of {} trials, the risk-aware controller in {} of {}.",
            orca.trials_with_violation, orca.trials, risk.trials_with_violation, risk.trials
        ));
    }
    out.push_str(" The sensitivity study shows how strongly these comparisons depend on `c` and on the deadlock rule.");
    out
}

/// One row of the swap table (paper.md's columns), labelled `label`.
pub fn swap_table_row(row: &SwapRow, label: &str) -> String {
    let t = &row.run;
    format!(
        "| {label} | {} | {:.3} | {:.3} | {:.1} | {:.3} | {} | {} | {}/{} | {} | {} |\n",
        fmt_opt(t.completion_time_s, 1),
        t.mean_deviation,
        t.max_deviation,
        t.intervention_s,
        t.min_distance_m,
        t.violations,
        t.relaxed_steps,
        row.completed,
        row.seeds,
        fmt_opt(row.mean_completion_s, 1),
        fmt_opt(row.mean_intervention_s, 1)
    )
}
