//! Sensitivity of the six-agent swap to `c`, `gamma` and the right-hand deadlock rule:
//! the evidence behind the defaults.

use super::charts::{Axes, line_chart};
use super::{Ctx, Job, JobResult, fmt_opt, mean, run_jobs};
use crate::runner::ControllerKind;
use crate::scenario::{RightHand, Scenario};
use anyhow::Result;
use serde::Serialize;

/// One row of a sensitivity table.
#[derive(Clone, Debug, Serialize)]
pub struct SensRow {
    /// What varied, e.g. `c=0.1 gamma=1`.
    pub setting: String,
    /// Controller.
    pub controller: String,
    /// Runs.
    pub seeds: usize,
    /// Completed runs.
    pub completed: usize,
    /// Mean completion (s) over completed runs.
    pub mean_completion_s: Option<f64>,
    /// Mean intervention (s).
    pub mean_intervention_s: Option<f64>,
    /// Violating states summed.
    pub violations: u64,
}

fn rows_of(results: &[JobResult], settings: &[String], kinds: &[ControllerKind]) -> Vec<SensRow> {
    let mut rows = Vec::new();
    for s in settings {
        for &kind in kinds {
            let mine: Vec<_> = results
                .iter()
                .filter(|r| &r.label == s && r.kind == kind)
                .collect();
            if mine.is_empty() {
                continue;
            }
            rows.push(SensRow {
                setting: s.clone(),
                controller: kind.name().into(),
                seeds: mine.len(),
                completed: mine
                    .iter()
                    .filter(|r| r.summary.completion_time_s.is_some())
                    .count(),
                mean_completion_s: mean(mine.iter().filter_map(|r| r.summary.completion_time_s)),
                mean_intervention_s: mean(mine.iter().map(|r| r.summary.intervention_s)),
                violations: mine.iter().map(|r| r.summary.violations).sum(),
            });
        }
    }
    rows
}

fn table(rows: &[SensRow]) -> String {
    let mut md = String::from(
        "| setting | controller | completed | mean completion (s) | mean intervention (s) | violations |\n|---|---|---|---|---|---|\n",
    );
    for r in rows {
        md.push_str(&format!(
            "| {} | {} | {}/{} | {} | {} | {} |\n",
            r.setting,
            r.controller,
            r.completed,
            r.seeds,
            fmt_opt(r.mean_completion_s, 1),
            fmt_opt(r.mean_intervention_s, 1),
            r.violations
        ));
    }
    md
}

/// Runs the sensitivity study.
pub fn run(ctx: &Ctx) -> Result<()> {
    let base = ctx.scenario("swap6.toml")?;
    let seeds: u64 = if ctx.quick { 1 } else { 3 };
    let cs: &[f64] = if ctx.quick {
        &[0.1, 50.0]
    } else {
        &[0.0, 0.1, 1.0, 10.0, 50.0]
    };
    let gammas: &[f64] = if ctx.quick {
        &[1.0]
    } else {
        &[0.5, 1.0, 2.0, 4.0]
    };
    let kinds = [ControllerKind::Risk, ControllerKind::Equal];
    let mut jobs = Vec::new();
    let mut settings = Vec::new();
    let with = |c: f64, gamma: f64| -> Result<Scenario> {
        let mut s = base.clone();
        s.method = s
            .method
            .with_alpha_c(s.method.alpha, c)
            .map_err(|e| anyhow::anyhow!(e))?;
        for a in s.agents.iter_mut() {
            a.spec.gamma = gamma;
        }
        Ok(s)
    };
    for &gamma in gammas {
        for &c in cs {
            let label = format!("c={c} gamma={gamma}");
            let s = with(c, gamma)?;
            for &kind in &kinds {
                // Equal shares do not depend on c: run them once per gamma.
                if kind == ControllerKind::Equal && c != cs[0] {
                    continue;
                }
                for seed in 1..=seeds {
                    jobs.push(Job {
                        label: label.clone(),
                        scenario: s.clone(),
                        kind,
                        seed,
                        options: Default::default(),
                    });
                }
            }
            settings.push(label);
        }
    }
    let rules: Vec<(RightHand, f64)> = if ctx.quick {
        vec![(RightHand::Always, 0.3), (RightHand::Blocked, 1.0)]
    } else {
        vec![
            (RightHand::Always, 0.3),
            (RightHand::Always, 0.6),
            (RightHand::Blocked, 0.3),
            (RightHand::Blocked, 0.6),
            (RightHand::Blocked, 1.0),
        ]
    };
    let mut rule_settings = Vec::new();
    let rule_kinds = [
        ControllerKind::Risk,
        ControllerKind::Equal,
        ControllerKind::Centralized,
    ];
    for &(rule, bias) in &rules {
        let label = format!("{rule:?} bias={bias}").to_lowercase();
        let mut s = base.clone();
        s.nominal.right_hand = rule;
        s.nominal.right_hand_bias = bias;
        for &kind in &rule_kinds {
            for seed in 1..=seeds {
                jobs.push(Job {
                    label: label.clone(),
                    scenario: s.clone(),
                    kind,
                    seed,
                    options: Default::default(),
                });
            }
        }
        rule_settings.push(label);
    }
    let results = run_jobs(jobs, "sensitivity")?;
    let cg = rows_of(&results, &settings, &kinds);
    let rr = rows_of(&results, &rule_settings, &rule_kinds);
    ctx.write_json(
        "sensitivity.json",
        &serde_json::json!({"c_gamma": cg, "right_hand": rr}),
    )?;
    let mut md = String::from("# Sensitivity of the six-agent swap\n\n");
    md.push_str(&format!(
        "{} {seeds} seed(s) per setting; defaults otherwise (swap6.toml: c = {}, gamma = {}, right-hand rule {:?} with bias {}). Equal shares do not depend on c, so they are run once per gamma.\n\n## c and gamma\n\n",
        ctx.preamble("sensitivity"), base.method.c, base.agents[0].spec.gamma, base.nominal.right_hand, base.nominal.right_hand_bias
    ));
    md.push_str(&table(&cg));
    md.push_str(
        "\n![completion against c](sensitivity_c.png)\n\n## The right-hand deadlock rule\n\n",
    );
    md.push_str(&table(&rr));
    let series: Vec<(String, Vec<(f64, f64)>)> = gammas
        .iter()
        .map(|&g| {
            let pts = cs
                .iter()
                .filter_map(|&c| {
                    cg.iter()
                        .find(|r| r.controller == "risk" && r.setting == format!("c={c} gamma={g}"))
                        .and_then(|r| r.mean_completion_s)
                        .map(|t| (c.max(0.01), t))
                })
                .collect();
            (format!("risk, gamma = {g}"), pts)
        })
        .collect();
    line_chart(
        &ctx.path("sensitivity_c.png")?,
        &Axes {
            title: "Risk-aware completion against c (c = 0 drawn at 0.01)".into(),
            x_label: "c".into(),
            y_label: "mean completion (s)".into(),
            log_x: true,
            log_y: false,
        },
        &series,
    )?;
    ctx.write("sensitivity.md", &md)
}
