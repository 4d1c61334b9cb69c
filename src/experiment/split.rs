//! The split rule: method.md's world-frame split (`-2 d^T u_i <= w b`) against the
//! opt-in split around the observed velocities ([`crate::model::Split::Relative`]), on
//! the ramp merge, the six-agent swap and a crowded swap, with the centralized QP as
//! the reference both decentralized rules approximate.

use super::charts::{Axes, Series, line_chart};
use super::{Ctx, Job, JobResult, fmt_opt, mean, run_jobs};
use crate::model::Split;
use crate::runner::{ControllerKind, StepRecord, StepSink, run_trial};
use crate::scenario::Scenario;
use anyhow::Result;
use serde::Serialize;

/// One row of the split table.
#[derive(Clone, Debug, Serialize)]
pub struct SplitRow {
    /// Scenario (and agent count).
    pub scenario: String,
    /// `world`, `relative`, or `-` (centralized: no split).
    pub split: String,
    /// Controller.
    pub controller: String,
    /// Trials.
    pub trials: usize,
    /// Trials in which every agent arrived.
    pub completed: usize,
    /// Mean completion (s) over completed trials.
    pub mean_completion_s: Option<f64>,
    /// Mean over trials of the mean deviation from the nominal velocity (m/s).
    pub mean_deviation: Option<f64>,
    /// Mean intervention time (s).
    pub mean_intervention_s: Option<f64>,
    /// Violating states summed over trials.
    pub violations: u64,
    /// Smallest centre distance over all trials (m).
    pub min_distance_m: f64,
    /// Smallest safety margin (distance minus radii) over all trials (m).
    pub min_margin_m: f64,
    /// Steps on which some agent relaxed its (infeasible) QP, summed over trials.
    pub relaxed_steps: u64,
}

fn row(scenario: &str, split: &str, kind: ControllerKind, mine: &[&JobResult]) -> SplitRow {
    let s = |f: fn(&JobResult) -> f64| mine.iter().map(|r| f(r)).collect::<Vec<_>>();
    SplitRow {
        scenario: scenario.into(),
        split: split.into(),
        controller: kind.name().into(),
        trials: mine.len(),
        completed: mine
            .iter()
            .filter(|r| r.summary.completion_time_s.is_some())
            .count(),
        mean_completion_s: mean(mine.iter().filter_map(|r| r.summary.completion_time_s)),
        mean_deviation: mean(s(|r| r.summary.mean_deviation)),
        mean_intervention_s: mean(s(|r| r.summary.intervention_s)),
        violations: mine.iter().map(|r| r.summary.violations).sum(),
        min_distance_m: s(|r| r.summary.min_distance_m)
            .into_iter()
            .fold(f64::INFINITY, f64::min),
        min_margin_m: s(|r| r.summary.min_margin_m)
            .into_iter()
            .fold(f64::INFINITY, f64::min),
        relaxed_steps: mine.iter().map(|r| r.summary.relaxed_steps).sum(),
    }
}

fn table(rows: &[SplitRow]) -> String {
    let mut md = String::from(
        "| scenario | split | controller | completed | mean completion (s) | mean deviation (m/s) | mean intervention (s) | violations | min distance (m) | min margin (m) | relaxed steps |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        md.push_str(&format!(
            "| {} | {} | {} | {}/{} | {} | {} | {} | {} | {:.3} | {:.3} | {} |\n",
            r.scenario,
            r.split,
            r.controller,
            r.completed,
            r.trials,
            fmt_opt(r.mean_completion_s, 2),
            fmt_opt(r.mean_deviation, 3),
            fmt_opt(r.mean_intervention_s, 1),
            r.violations,
            r.min_distance_m,
            r.min_margin_m,
            r.relaxed_steps
        ));
    }
    md
}

/// Records the mean speed of all agents at every step.
struct MeanSpeed(Vec<(f64, f64)>);

impl StepSink for MeanSpeed {
    fn on_step(&mut self, rec: &StepRecord<'_>) -> anyhow::Result<()> {
        let n = rec.states.len().max(1) as f64;
        let v: f64 = rec.states.iter().map(|s| s.velocity.norm()).sum::<f64>() / n;
        self.0.push((rec.time_s, v));
        Ok(())
    }
}

/// The ramp merge's mean speed against time for the first trial, under each split and
/// the centralized QP: where the world-frame split brakes the traffic.
fn ramp_speed_chart(ctx: &Ctx, ramp: &Scenario) -> Result<()> {
    let mut series: Vec<Series> = Vec::new();
    // Centralized first, so the relative split (which follows it) is drawn on top.
    for (name, kind, split) in [
        ("centralized", ControllerKind::Centralized, Split::World),
        (
            "risk-aware, world split (method.md)",
            ControllerKind::Risk,
            Split::World,
        ),
        (
            "risk-aware, relative split",
            ControllerKind::Risk,
            Split::Relative,
        ),
    ] {
        let mut s = ramp.clone();
        s.method = s.method.clone().with_split(split);
        let mut sink = MeanSpeed(Vec::new());
        run_trial(&s, kind, s.seed, &mut sink)?;
        series.push((name.into(), sink.0));
    }
    line_chart(
        &ctx.path("split_ramp_speed.png")?,
        &Axes {
            title: format!(
                "Ramp merge (seed {}): mean speed of the three vehicles",
                ramp.seed
            ),
            x_label: "time (s)".into(),
            y_label: "mean speed (m/s)".into(),
            log_x: false,
            log_y: false,
        },
        &series,
    )
}

/// Runs the split study.
pub fn run(ctx: &Ctx) -> Result<()> {
    let q = ctx.quick;
    let ramp = ctx.scenario("ramp_merge.toml")?;
    ramp_speed_chart(ctx, &ramp)?;
    let swap = ctx.scenario("swap6.toml")?;
    let crowded = swap
        .with_agents(if q { 12 } else { 24 })
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    // (label, scenario, trials)
    let cases: Vec<(String, Scenario, u64)> = vec![
        ("ramp_merge".into(), ramp, if q { 2 } else { 50 }),
        ("swap6".into(), swap, if q { 2 } else { 10 }),
        (
            format!("swap, {} agents", crowded.agents.len()),
            crowded,
            if q { 1 } else { 3 },
        ),
    ];
    let decentralized = [ControllerKind::Risk, ControllerKind::Equal];
    let splits = [Split::World, Split::Relative];
    let mut jobs = Vec::new();
    for (label, scn, trials) in &cases {
        for &split in &splits {
            let mut s = scn.clone();
            s.method = s.method.clone().with_split(split);
            for &kind in &decentralized {
                for k in 0..*trials {
                    jobs.push(Job {
                        label: format!("{label}|{split}"),
                        scenario: s.clone(),
                        kind,
                        seed: scn.seed + k,
                        options: Default::default(),
                    });
                }
            }
        }
        for k in 0..*trials {
            jobs.push(Job {
                label: format!("{label}|-"),
                scenario: scn.clone(),
                kind: ControllerKind::Centralized,
                seed: scn.seed + k,
                options: Default::default(),
            });
        }
    }
    let results = run_jobs(jobs, "split")?;
    let mut rows = Vec::new();
    for (label, _, _) in &cases {
        for split in ["world", "relative", "-"] {
            for kind in [
                ControllerKind::Risk,
                ControllerKind::Equal,
                ControllerKind::Centralized,
            ] {
                let key = format!("{label}|{split}");
                let mine: Vec<&JobResult> = results
                    .iter()
                    .filter(|r| r.label == key && r.kind == kind)
                    .collect();
                if !mine.is_empty() {
                    rows.push(row(label, split, kind, &mine));
                }
            }
        }
    }
    ctx.write_json("split.json", &rows)?;
    let mut md = String::from("# The split rule: world frame against observed velocities\n\n");
    md.push_str(
        "Regenerate with `riskshare experiment split --out docs/results` (`riskshare run ... --split relative` runs one case). \
         `world` is method.md's rule, each agent's row `-2 d_ij^T u_i <= w_ij b_ij`; `relative` splits the same pairwise \
         constraint around the observed velocities, `-2 d_ij^T (u_i - v_i) <= w_ij (b_ij + 2 d_ij^T (v_i - v_j))`. \
         For either rule the two rows of a pair sum to the centralized row (tests/properties.rs), so the paper's \
         Theorem 1 holds for both; they differ in what each agent's half asks of it. Seeds: the scenario's seed and the \
         ones after it; every other parameter as in the scenario files.\n\n",
    );
    md.push_str(&table(&rows));
    md.push_str("\n![ramp merge mean speed under each split](split_ramp_speed.png)\n");
    ctx.write("split.md", &md)
}
