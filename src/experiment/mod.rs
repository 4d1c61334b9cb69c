//! `riskshare experiment`: the paper's experiments and the studies past them, each one
//! command that writes tables (markdown + JSON) and figures (PNG) into a directory.
//!
//! * `paper`: the ramp-merge safety study (50 trials at confidence 0.999) and the
//!   six-agent swap against the equal-share, centralized and ORCA controllers, with the
//!   paper's numbers beside ours. Every figure is drawn from recorded bags.
//! * `scale`: the swap with N = 6 ... 100 agents for every controller, with and without a
//!   sensing range: completion, violations, deadlocks, wall time per step.
//! * `calibration`: the empirical rate at which the realized barrier condition fails on
//!   tight constraints, against `alpha`, beside the bound `1 - alpha` and the Gaussian
//!   prediction `1 - Phi(k_alpha)`.
//! * `sensitivity`: completion and intervention against `c`, `gamma` and the right-hand
//!   rule, to justify the defaults.
//! * `loss`: violations and completion under message loss.
//! * `rules`: every share rule against every split, the first edition, the centralized QP
//!   and ORCA, from 6 to 100 agents and on the ramp merge.
//!
//! `--first-edition` runs any study with the first edition's method for the
//! decentralized controllers (the paper's shares, the world split, the uniform
//! relaxation), so that its numbers can be kept beside the second edition's.

pub mod calibration;
pub mod charts;
pub mod loss;
pub mod paper;
pub mod processes;
pub mod rules;
pub mod scale;
pub mod sensitivity;

use crate::metrics::TrialSummary;
use crate::runner::{ControllerKind, NullSink, RunOptions, run_trial_with};
use crate::scenario::Scenario;
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// Which study to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Study {
    /// The paper's experiments (ramp merge, six-agent swap) beside the paper's numbers.
    Paper,
    /// N = 6 ... 200 agents of the swap, every controller, with and without a sensing range, and the crowd of 200 and 1,000 (riskshare and ORCA).
    Scale,
    /// Empirical failure rate of tight barrier conditions against alpha.
    Calibration,
    /// Completion and intervention against c, gamma and the right-hand rule.
    Sensitivity,
    /// Violations and completion against the observation-loss probability.
    Loss,
    /// Every share rule against every split, beside the first edition, the centralized
    /// QP and ORCA, from 6 to 100 agents and on the ramp merge.
    Rules,
    /// All six, in that order.
    All,
}

/// `riskshare experiment` options.
#[derive(Clone, Debug, clap::Args)]
pub struct ExperimentArgs {
    /// The study.
    #[arg(value_enum)]
    pub study: Study,
    /// Output directory (created; existing files are overwritten).
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    /// Directory holding swap6.toml and ramp_merge.toml.
    #[arg(long, default_value = "scenarios")]
    pub scenarios: PathBuf,
    /// Fewer seeds and sizes: a smoke run of every code path (for tests).
    #[arg(long)]
    pub quick: bool,
    /// Paper study only: also run the six-agent swap with one agent process per agent
    /// over DDS (lockstep) and check that its table equals the in-process one.
    #[arg(long)]
    pub processes: bool,
    /// Run the study with the first edition's method for the decentralized controllers
    /// (allocation `paper`, split `world`, relaxation `uniform`) instead of the scenario's.
    #[arg(long)]
    pub first_edition: bool,
}

/// Shared context of a study.
pub struct Ctx {
    /// Output directory.
    pub out: PathBuf,
    /// Scenario directory.
    pub scenarios: PathBuf,
    /// Smoke-run mode.
    pub quick: bool,
    /// Paper study: run the DDS comparison too.
    pub processes: bool,
    /// Every scenario with the first edition's method.
    pub first_edition: bool,
}

impl Ctx {
    /// Loads `name` from the scenario directory.
    pub fn scenario(&self, name: &str) -> Result<Scenario> {
        let path = self.scenarios.join(name);
        let mut scn = Scenario::from_file(&path).map_err(|e| anyhow::anyhow!("{e}"))?;
        if self.first_edition {
            scn.method = scn
                .method
                .with_allocation(crate::model::Allocation::Paper)
                .with_split(crate::model::Split::World)
                .with_relaxation(crate::model::Relaxation::Uniform);
        }
        Ok(scn)
    }

    /// The command that regenerates `study`'s page, and which method its decentralized
    /// controllers ran: the opening of every page.
    pub fn preamble(&self, study: &str) -> String {
        if self.first_edition {
            format!(
                "Regenerate with `riskshare experiment {study} --first-edition --out docs/results/first_edition`. \
                 **First edition**: the decentralized controllers run the paper's shares `R_j / (R_i + R_j)` \
                 (`risk`; `equal`: 1/2), the world-frame split and the uniform relaxation, as before the method's \
                 second edition (the second edition's page is `../{study}.md`)."
            )
        } else {
            format!(
                "Regenerate with `riskshare experiment {study} --out docs/results`. The decentralized controllers \
                 run the scenario's method, the second edition's defaults: `risk` = gated shares (gate \
                 `method.share_gate`), the clipped relative split `relclip` and the staged relaxation; `equal` = \
                 the same with shares 1/2. The first edition's numbers are in `first_edition/{study}.md`."
            )
        }
    }

    /// A path inside the output directory (its parent created).
    pub fn path(&self, rel: &str) -> Result<PathBuf> {
        let p = self.out.join(rel);
        if let Some(parent) = p.parent() {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("creating {}", parent.display()))?;
        }
        Ok(p)
    }

    /// Writes `text` to `rel` in the output directory.
    pub fn write(&self, rel: &str, text: &str) -> Result<()> {
        let p = self.path(rel)?;
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))
    }

    /// Writes `value` as pretty JSON to `rel`.
    pub fn write_json<T: serde::Serialize>(&self, rel: &str, value: &T) -> Result<()> {
        self.write(rel, &(serde_json::to_string_pretty(value)? + "\n"))
    }
}

/// A progress bar on stderr when it is a terminal (hidden otherwise).
pub fn progress(len: u64, what: &str) -> ProgressBar {
    let bar = if std::io::stderr().is_terminal() {
        ProgressBar::new(len)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{msg:24} [{bar:40}] {pos}/{len} runs, {elapsed} ({eta} left)",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_message(what.to_string());
    bar
}

/// One in-process trial to run.
#[derive(Clone)]
pub struct Job {
    /// A label for tables.
    pub label: String,
    /// The scenario (already modified).
    pub scenario: Scenario,
    /// The controller.
    pub kind: ControllerKind,
    /// The seed.
    pub seed: u64,
    /// Runner options (message loss).
    pub options: RunOptions,
}

/// A finished job: its summary and wall time (s).
#[derive(Clone, Debug)]
pub struct JobResult {
    /// The job's label.
    pub label: String,
    /// The controller.
    pub kind: ControllerKind,
    /// The seed.
    pub seed: u64,
    /// Its summary.
    pub summary: TrialSummary,
    /// Wall time of the whole run (s).
    pub wall_s: f64,
}

/// Runs `jobs` on all cores, with a progress bar; results in job order.
pub fn run_jobs(jobs: Vec<Job>, what: &str) -> Result<Vec<JobResult>> {
    let bar = progress(jobs.len() as u64, what);
    let out: Result<Vec<JobResult>> = jobs
        .into_par_iter()
        .map(|job| {
            let start = std::time::Instant::now();
            let summary = run_trial_with(
                &job.scenario,
                job.kind,
                job.seed,
                job.options,
                &mut NullSink,
            )
            .with_context(|| format!("{} / {} / seed {}", job.label, job.kind.name(), job.seed))?;
            bar.inc(1);
            Ok(JobResult {
                label: job.label,
                kind: job.kind,
                seed: job.seed,
                summary,
                wall_s: start.elapsed().as_secs_f64(),
            })
        })
        .collect();
    bar.finish_and_clear();
    out
}

/// Mean of the values, or `None` when empty.
pub fn mean(values: impl IntoIterator<Item = f64>) -> Option<f64> {
    let (mut s, mut n) = (0.0, 0usize);
    for v in values {
        s += v;
        n += 1;
    }
    (n > 0).then(|| s / n as f64)
}

/// `x` with `digits` decimals, or `-` for `None`.
pub fn fmt_opt(x: Option<f64>, digits: usize) -> String {
    match x {
        Some(v) => format!("{v:.digits$}"),
        None => "-".into(),
    }
}

/// Runs the chosen study (or all) into `args.out`.
pub fn cli_experiment(args: &ExperimentArgs) -> Result<()> {
    let ctx = Ctx {
        out: args.out.clone(),
        scenarios: args.scenarios.clone(),
        quick: args.quick,
        processes: args.processes,
        first_edition: args.first_edition,
    };
    std::fs::create_dir_all(&ctx.out).with_context(|| format!("creating {}", ctx.out.display()))?;
    let started = std::time::Instant::now();
    let studies: &[Study] = match args.study {
        Study::All => &[
            Study::Paper,
            Study::Scale,
            Study::Calibration,
            Study::Sensitivity,
            Study::Loss,
            Study::Rules,
        ],
        Study::Paper => &[Study::Paper],
        Study::Scale => &[Study::Scale],
        Study::Calibration => &[Study::Calibration],
        Study::Sensitivity => &[Study::Sensitivity],
        Study::Loss => &[Study::Loss],
        Study::Rules => &[Study::Rules],
    };
    for study in studies {
        if ctx.first_edition && *study == Study::Rules && args.study == Study::All {
            // The rules study runs both editions itself; its page is the one above.
            continue;
        }
        let t = std::time::Instant::now();
        match study {
            Study::Paper => paper::run(&ctx)?,
            Study::Scale => scale::run(&ctx)?,
            Study::Calibration => calibration::run(&ctx)?,
            Study::Sensitivity => sensitivity::run(&ctx)?,
            Study::Loss => loss::run(&ctx)?,
            Study::Rules => rules::run(&ctx)?,
            Study::All => {}
        }
        eprintln!(
            "riskshare experiment: {study:?} done in {:.1} s",
            t.elapsed().as_secs_f64()
        );
    }
    write_index(&ctx, args.study, started.elapsed().as_secs_f64())?;
    Ok(())
}

fn write_index(ctx: &Ctx, study: Study, elapsed_s: f64) -> Result<()> {
    let mut md = String::from("# riskshare results\n\n");
    for (file, what) in [
        (
            "paper.md",
            "the paper's experiments beside the paper's numbers",
        ),
        (
            "paper_processes.md",
            "the six-agent swap over DDS, one process per agent (`--processes`)",
        ),
        (
            "scale.md",
            "N = 6 ... 200 agents, every controller, sensing range; the 1,000-agent crowd",
        ),
        (
            "calibration.md",
            "tight-constraint failure rate against alpha",
        ),
        ("sensitivity.md", "c, gamma and the right-hand rule"),
        ("loss.md", "violations and completion under message loss"),
        (
            "rules.md",
            "every share rule and split, the first edition, centralized and ORCA, N = 6 ... 100 and the ramp",
        ),
    ] {
        if ctx.out.join(file).exists() {
            md.push_str(&format!("- [{file}]({file}): {what}\n"));
        }
    }
    let edition = if ctx.first_edition {
        "These pages are the **first edition** of the method (the paper's shares, the world split, the uniform relaxation) on today's code; the second edition's are in the directory above. "
    } else {
        ""
    };
    md.push_str(&format!(
        "\n{edition}Regenerate everything with `riskshare experiment all --processes --out docs/results` (drop `--processes` to skip the DDS page), and the first edition's pages with `riskshare experiment all --first-edition --out docs/results/first_edition`. The last command that wrote here was `riskshare experiment {}{}`, {elapsed_s:.0} s of wall time.\n",
        format!("{study:?}").to_lowercase(),
        if ctx.first_edition { " --first-edition" } else { "" }
    ));
    ctx.write("README.md", &md)
}

/// The relative path of `p` inside `base`, for markdown links.
pub fn rel(base: &Path, p: &Path) -> String {
    p.strip_prefix(base).unwrap_or(p).display().to_string()
}
