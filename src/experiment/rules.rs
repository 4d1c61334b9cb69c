//! Every share rule against every split (method.md, second edition), with the first
//! edition, the centralized QP and ORCA beside them, on the swap from 6 to 100 agents
//! (with and without a sensing range) and on the ramp merge: completion, violations,
//! relaxed steps by stage, intervention, share jumps and share agreement. The page also
//! states, from the numbers, whether the second edition's targets are met.

use super::charts::{Axes, Series, line_chart};
use super::scale::SENSING_RANGE_M;
use super::{Ctx, Job, JobResult, fmt_opt, mean, run_jobs};
use crate::model::{Allocation, MethodParams, Relaxation, Split};
use crate::runner::{ControllerKind, StepRecord, StepSink, run_trial};
use crate::scenario::Scenario;
use anyhow::Result;
use serde::Serialize;

/// A controller of the rules table: a kind and, for the decentralized ones, the rule,
/// split and relaxation it runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Variant {
    /// The controller kind.
    pub kind: ControllerKind,
    /// `(rule, split, relaxation)` for the decentralized QPs.
    pub method: Option<(Allocation, Split, Relaxation)>,
}

impl Variant {
    /// The second edition's default: gated shares, clipped relative split, staged
    /// relaxation.
    pub const DEFAULT: Variant = Variant {
        kind: ControllerKind::Risk,
        method: Some((Allocation::Gated, Split::RelClip, Relaxation::Staged)),
    };
    /// The first edition: the paper's shares, the world split, the uniform relaxation.
    pub const FIRST_EDITION: Variant = Variant {
        kind: ControllerKind::Risk,
        method: Some((Allocation::Paper, Split::World, Relaxation::Uniform)),
    };

    /// A decentralized variant with the staged relaxation.
    pub fn staged(rule: Allocation, split: Split) -> Variant {
        Variant {
            kind: ControllerKind::Risk,
            method: Some((rule, split, Relaxation::Staged)),
        }
    }

    /// The table label: `gated / relclip`, `first edition`, `centralized`, `orca`.
    pub fn label(&self) -> String {
        match self.method {
            _ if *self == Variant::FIRST_EDITION => "first edition".into(),
            Some((rule, split, Relaxation::Staged)) => format!("{rule} / {split}"),
            Some((rule, split, relaxation)) => format!("{rule} / {split} / {relaxation}"),
            None => self.kind.name().into(),
        }
    }

    /// `scn` with this variant's method.
    pub fn apply(&self, scn: &Scenario) -> Scenario {
        let mut s = scn.clone();
        if let Some((rule, split, relaxation)) = self.method {
            s.method = s
                .method
                .with_allocation(rule)
                .with_split(split)
                .with_relaxation(relaxation);
        }
        s
    }
}

/// Every variant of the table, in table order.
pub fn variants() -> Vec<Variant> {
    let mut v = Vec::new();
    for split in [Split::RelClip, Split::World, Split::Relative] {
        for rule in [Allocation::Gated, Allocation::Paper, Allocation::Equal] {
            v.push(Variant::staged(rule, split));
        }
    }
    v.push(Variant::FIRST_EDITION);
    v.push(Variant {
        kind: ControllerKind::Centralized,
        method: None,
    });
    v.push(Variant {
        kind: ControllerKind::Orca,
        method: None,
    });
    v
}

/// One row of the rules table: one case, one variant, over its seeds.
#[derive(Clone, Debug, Serialize)]
pub struct RulesRow {
    /// The case (`swap, N = 24, r_s = 3 m`, `ramp merge`).
    pub case: String,
    /// Agents in the case.
    pub agents: usize,
    /// Sensing range (m), if any.
    pub sensing_range_m: Option<f64>,
    /// The variant's label.
    pub controller: String,
    /// Seeds (trials) run.
    pub seeds: usize,
    /// Runs in which every agent arrived.
    pub completed: usize,
    /// Mean completion over completed runs (s).
    pub mean_completion_s: Option<f64>,
    /// Violating states, summed over seeds.
    pub violations: u64,
    /// Smallest safety margin (m).
    pub min_margin_m: f64,
    /// Steps with a relaxed QP (either stage), summed.
    pub relaxed_steps: u64,
    /// Steps on which some agent softened every row, summed.
    pub relaxed_all_steps: u64,
    /// Mean intervention time (s).
    pub mean_intervention_s: Option<f64>,
    /// Share jumps (steps with a share change above 0.5), summed.
    pub share_jumps: u64,
    /// Pair observations checked for agreement, summed.
    pub share_pairs: u64,
    /// Largest `|w_ij + w_ji - 1|`.
    pub share_disagreement_max: f64,
    /// Pair observations whose allowances exceeded the pair's bound, summed.
    pub share_loosening: u64,
}

fn row(case: &str, scn: &Scenario, v: &Variant, mine: &[&JobResult]) -> RulesRow {
    let sum = |f: fn(&JobResult) -> u64| mine.iter().map(|r| f(r)).sum();
    RulesRow {
        case: case.into(),
        agents: scn.agents.len(),
        sensing_range_m: scn.method.sensing_range,
        controller: v.label(),
        seeds: mine.len(),
        completed: mine
            .iter()
            .filter(|r| r.summary.completion_time_s.is_some())
            .count(),
        mean_completion_s: mean(mine.iter().filter_map(|r| r.summary.completion_time_s)),
        violations: sum(|r| r.summary.violations),
        min_margin_m: mine
            .iter()
            .map(|r| r.summary.min_margin_m)
            .fold(f64::INFINITY, f64::min),
        relaxed_steps: sum(|r| r.summary.relaxed_steps),
        relaxed_all_steps: sum(|r| r.summary.relaxed_all_steps),
        mean_intervention_s: mean(mine.iter().map(|r| r.summary.intervention_s)),
        share_jumps: sum(|r| r.summary.share_jumps),
        share_pairs: sum(|r| r.summary.share_pairs),
        share_disagreement_max: mine
            .iter()
            .map(|r| r.summary.share_disagreement_max)
            .fold(0.0, f64::max),
        share_loosening: sum(|r| r.summary.share_loosening),
    }
}

fn table(rows: &[RulesRow]) -> String {
    let mut md = String::from(
        "| case | controller | completed | mean completion (s) | violations | min margin (m) | relaxed steps (any / all rows) | mean intervention (s) | share jumps | max \\|w_ij + w_ji - 1\\| | loosening |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        md.push_str(&format!(
            "| {} | {} | {}/{} | {} | {} | {:.3} | {} / {} | {} | {} | {:.1e} | {} |\n",
            r.case,
            r.controller,
            r.completed,
            r.seeds,
            fmt_opt(r.mean_completion_s, 1),
            r.violations,
            r.min_margin_m,
            r.relaxed_steps,
            r.relaxed_all_steps,
            fmt_opt(r.mean_intervention_s, 1),
            r.share_jumps,
            r.share_disagreement_max,
            r.share_loosening,
        ));
    }
    md
}

/// The case run with 40 seeds for the tail of the completion times.
const TAIL_CASE: &str = "swap, N = 12 (40 seeds)";

/// The variants run on [`TAIL_CASE`].
fn tail_variants() -> [Variant; 5] {
    [
        Variant::DEFAULT,
        Variant::staged(Allocation::Equal, Split::RelClip),
        Variant::staged(Allocation::Paper, Split::RelClip),
        Variant::FIRST_EDITION,
        Variant {
            kind: ControllerKind::Centralized,
            method: None,
        },
    ]
}

/// The cases of the study: (label, scenario, seeds).
fn cases(ctx: &Ctx) -> Result<Vec<(String, Scenario, u64)>> {
    let q = ctx.quick;
    let swap = ctx.scenario("swap6.toml")?;
    let mut out = Vec::new();
    let sizes: &[(usize, u64)] = if q {
        &[(6, 2), (12, 1)]
    } else {
        &[(6, 10), (12, 10), (24, 10), (50, 3), (100, 3)]
    };
    // The tail: N = 12 is where the ring in the centre deadlocks most often, so it gets
    // four times the seeds for the main controllers (see `TAIL_CASE`).
    if !q {
        let scn = swap.with_agents(12).map_err(|e| anyhow::anyhow!("{e}"))?;
        out.push((TAIL_CASE.into(), scn, 40));
    }
    for &(n, seeds) in sizes {
        let mut scn = swap.with_agents(n).map_err(|e| anyhow::anyhow!("{e}"))?;
        // A larger circle needs a longer limit: 120 s per 5 m of radius (as in scale).
        let radius = scn.agents[0].start.norm().max(5.0);
        scn.max_steps = ((120.0 * radius / 5.0) / scn.dt).ceil() as u64;
        out.push((format!("swap, N = {n}"), scn.clone(), seeds));
        if n >= 50 || q {
            let mut ranged = scn;
            ranged.method = ranged.method.with_sensing_range(Some(SENSING_RANGE_M));
            out.push((
                format!("swap, N = {n}, r_s = {SENSING_RANGE_M} m"),
                ranged,
                seeds,
            ));
        }
    }
    // The splits matter for single integrators only (pairs of double integrators always
    // split in the world frame), so the rules study keeps the single-integrator ramp.
    out.push((
        "ramp merge".into(),
        ctx.scenario("ramp_merge_si.toml")?,
        if q { 3 } else { 50 },
    ));
    Ok(out)
}

/// Records one agent's share towards each neighbour over time.
struct Shares {
    agent: usize,
    series: std::collections::BTreeMap<usize, Vec<(f64, f64)>>,
}

impl StepSink for Shares {
    fn on_step(&mut self, rec: &StepRecord<'_>) -> anyhow::Result<()> {
        if let Some(d) = rec.decisions.get(self.agent) {
            for n in &d.neighbours {
                self.series
                    .entry(n.id)
                    .or_default()
                    .push((rec.time_s, n.share));
            }
        }
        Ok(())
    }
}

/// The shares of agent 0 in the six-agent swap under `rule` (relclip split).
fn share_chart(ctx: &Ctx, swap: &Scenario, rule: Allocation, file: &str) -> Result<()> {
    let scn = Variant::staged(rule, Split::RelClip).apply(swap);
    let mut sink = Shares {
        agent: 0,
        series: Default::default(),
    };
    let summary = run_trial(&scn, ControllerKind::Risk, scn.seed, &mut sink)?;
    let series: Vec<Series> = sink
        .series
        .into_iter()
        .map(|(id, pts)| (format!("towards {}", scn.agents[id].name), pts))
        .collect();
    line_chart(
        &ctx.path(file)?,
        &Axes {
            title: format!(
                "{}'s shares in the six-agent swap, rule {rule} (seed {}; {} share jumps)",
                scn.agents[0].name, scn.seed, summary.share_jumps
            ),
            x_label: "time (s)".into(),
            y_label: "share w_0j".into(),
            log_x: false,
            log_y: false,
        },
        &series,
    )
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

/// The ramp merge's mean speed against time (first trial) under the default, the first
/// edition and the centralized QP: where the world-frame split brakes the traffic.
fn ramp_speed_chart(ctx: &Ctx, ramp: &Scenario) -> Result<()> {
    let mut series: Vec<Series> = Vec::new();
    for v in [
        Variant {
            kind: ControllerKind::Centralized,
            method: None,
        },
        Variant::FIRST_EDITION,
        Variant::DEFAULT,
    ] {
        let s = v.apply(ramp);
        let mut sink = MeanSpeed(Vec::new());
        run_trial(&s, v.kind, s.seed, &mut sink)?;
        series.push((v.label(), sink.0));
    }
    line_chart(
        &ctx.path("rules_ramp_speed.png")?,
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

/// The second edition's targets (zero violations, completion, smooth shares), judged
/// from the rows.
fn verdicts(rows: &[RulesRow]) -> String {
    let find = |case: &str, v: &Variant| {
        rows.iter()
            .find(|r| r.case == case && r.controller == v.label())
    };
    let mut md = String::from("## The second edition's targets, judged from the table\n\n");
    let default = Variant::DEFAULT;
    let equal = Variant::staged(Allocation::Equal, Split::RelClip);
    let paper = Variant::staged(Allocation::Paper, Split::RelClip);
    let central = Variant {
        kind: ControllerKind::Centralized,
        method: None,
    };
    let safe: Vec<&RulesRow> = rows
        .iter()
        .filter(|r| r.controller == default.label())
        .collect();
    let unsafe_or_stuck: Vec<String> = safe
        .iter()
        .filter(|r| r.violations > 0 || r.completed < r.seeds)
        .map(|r| {
            format!(
                "{} ({}/{} completed, {} violations)",
                r.case, r.completed, r.seeds, r.violations
            )
        })
        .collect();
    md.push_str(&format!(
        "- **Safety and completion with the defaults** ({}): {}\n",
        default.label(),
        if unsafe_or_stuck.is_empty() {
            format!(
                "met: zero violations and every run completed in all {} cases ({} runs).",
                safe.len(),
                safe.iter().map(|r| r.seeds).sum::<usize>()
            )
        } else {
            format!("**not met** in {}.", unsafe_or_stuck.join("; "))
        }
    ));
    let cmp = |case: &str| -> Option<(f64, f64)> {
        Some((
            find(case, &default)?.mean_completion_s?,
            find(case, &equal)?.mean_completion_s?,
        ))
    };
    for (case, want) in [
        ("swap, N = 6", "within 5% of"),
        ("swap, N = 12", "faster than"),
        ("swap, N = 24", "faster than"),
    ] {
        if let Some((d, e)) = cmp(case) {
            let ok = if want == "faster than" {
                d < e
            } else {
                d <= 1.05 * e
            };
            md.push_str(&format!(
                "- **{case}: the default {want} equal shares (same split)**: {} ({d:.1} s against {e:.1} s, {:+.1}%).\n",
                if ok { "met" } else { "**not met**" },
                100.0 * (d - e) / e
            ));
        }
    }
    if let (Some(d), Some(c)) = (
        find("swap, N = 24", &default).and_then(|r| r.mean_completion_s),
        find("swap, N = 24", &central).and_then(|r| r.mean_completion_s),
    ) {
        md.push_str(&format!(
            "- **swap, N = 24: within 1.6x of the centralized QP**: {} ({d:.1} s against {c:.1} s, {:.2}x).\n",
            if d <= 1.6 * c { "met" } else { "**not met**" },
            d / c
        ));
    }
    if let (Some(g), Some(p)) = (find("swap, N = 6", &default), find("swap, N = 6", &paper)) {
        let ok = g.share_jumps * 10 <= p.share_jumps && p.share_jumps > 0;
        md.push_str(&format!(
            "- **Share jumps in the six-agent swap at least 10x fewer than with `paper`**: {} ({} against {}, over {} seeds).\n",
            if ok { "met" } else { "**not met**" },
            g.share_jumps,
            p.share_jumps,
            g.seeds
        ));
    }
    let worst = rows
        .iter()
        .filter(|r| r.controller != "centralized" && r.controller != "orca")
        .map(|r| r.share_disagreement_max)
        .fold(0.0, f64::max);
    md.push_str(&format!(
        "- **Agreement** (method.md, second edition, section 6): the largest `|w_ij + w_ji - 1|` over every pair observation of every decentralized run is {worst:.1e}; {} pair observations loosened their pair's constraint.\n",
        rows.iter().map(|r| r.share_loosening).sum::<u64>()
    ));
    md
}

/// Runs the rules study.
pub fn run(ctx: &Ctx) -> Result<()> {
    let cases = cases(ctx)?;
    let variants = variants();
    let mut jobs = Vec::new();
    for (label, scn, seeds) in &cases {
        for v in &variants {
            // The centralized QP sees everyone: a sensing range changes nothing for it.
            if v.kind == ControllerKind::Centralized && scn.method.sensing_range.is_some() {
                continue;
            }
            if label == TAIL_CASE && !tail_variants().contains(v) {
                continue;
            }
            let s = v.apply(scn);
            for k in 0..*seeds {
                jobs.push(Job {
                    label: format!("{label}|{}", v.label()),
                    scenario: s.clone(),
                    kind: v.kind,
                    seed: scn.seed + k,
                    options: Default::default(),
                });
            }
        }
    }
    // Largest jobs first, so that the cores finish together.
    jobs.sort_by_key(|j| std::cmp::Reverse(j.scenario.agents.len()));
    let results = run_jobs(jobs, "rules")?;
    let mut rows = Vec::new();
    for (label, scn, _) in &cases {
        for v in &variants {
            let key = format!("{label}|{}", v.label());
            let mine: Vec<&JobResult> = results.iter().filter(|r| r.label == key).collect();
            if !mine.is_empty() {
                rows.push(row(label, scn, v, &mine));
            }
        }
    }
    ctx.write_json("rules.json", &rows)?;

    let swap = ctx.scenario("swap6.toml")?;
    share_chart(ctx, &swap, Allocation::Gated, "rules_shares_gated.png")?;
    share_chart(ctx, &swap, Allocation::Paper, "rules_shares_paper.png")?;
    ramp_speed_chart(ctx, &ctx.scenario("ramp_merge_si.toml")?)?;
    let curve = |v: &Variant| -> Series {
        (
            v.label(),
            rows.iter()
                .filter(|r| {
                    r.controller == v.label()
                        && r.sensing_range_m.is_none()
                        && r.case.starts_with("swap")
                })
                .filter_map(|r| r.mean_completion_s.map(|c| (r.agents as f64, c)))
                .collect(),
        )
    };
    let shown = [
        Variant::DEFAULT,
        Variant::staged(Allocation::Equal, Split::RelClip),
        Variant::staged(Allocation::Paper, Split::RelClip),
        Variant::FIRST_EDITION,
        Variant {
            kind: ControllerKind::Centralized,
            method: None,
        },
        Variant {
            kind: ControllerKind::Orca,
            method: None,
        },
    ];
    line_chart(
        &ctx.path("rules_completion.png")?,
        &Axes {
            title: "Swap, full observation: mean completion time of the completed runs".into(),
            x_label: "agents N".into(),
            y_label: "completion (s)".into(),
            log_x: true,
            log_y: false,
        },
        &shown.iter().map(curve).collect::<Vec<_>>(),
    )?;

    let defaults = MethodParams::default();
    let mut md = String::from("# Share rules and splits: the second edition against the first\n\n");
    md.push_str(&format!(
        "Regenerate with `riskshare experiment rules --out docs/results` (one case: `riskshare run scenarios/swap6.toml --agents N --allocation RULE --split SPLIT`). \
         Rules (method.md, second edition): `gated` (the default; `w_ij = 1/2 + (lambda/2)(R_j - R_i)/(R_i + R_j)`, `lambda = min(1, L_ij / l0)`, gate `l0` = the scenario's `method.share_gate`, {} m^2/s by default), \
         `paper` (`R_j / (R_i + R_j)`) and `equal` (1/2); splits `relclip` (the default), `world` and `relative`. Every decentralized row uses the staged relaxation \
         except `first edition` (paper / world with the uniform relaxation, exactly the method before its second edition). \
         Swap: N agents on a circle (2 m of arc apart, at least 5 m radius), each to its antipode, step limit 120 s per 5 m of radius; `r_s` rows observe within {SENSING_RANGE_M} m and interact within half of it. \
         Ramp merge: `scenarios/ramp_merge_si.toml` (single integrators: the splits act on single-integrator pairs only), randomised per trial. Seeds: the scenario's seed and the ones after it. \
         Relaxed steps: steps on which some agent relaxed (any stage) / had to soften every row. Share jumps: steps on which some agent's share towards a neighbour changed by more than 0.5 while the pair stayed neighbours. \
         Agreement: `|w_ij + w_ji - 1|` over every pair and step at which both agents decided with each other as neighbours; loosening: pair observations whose two allowances summed to more than the pair's `b_ij`.\n\n",
        defaults.share_gate
    ));
    md.push_str(&verdicts(&rows));
    md.push('\n');
    md.push_str(&table(&rows));
    md.push_str(
        "\n![completion against N](rules_completion.png)\n\n\
         ![shares of agent_0 under the gated rule](rules_shares_gated.png)\n\n\
         ![shares of agent_0 under the paper's rule](rules_shares_paper.png)\n\n\
         ![ramp merge mean speed](rules_ramp_speed.png)\n",
    );
    ctx.write("rules.md", &md)
}
