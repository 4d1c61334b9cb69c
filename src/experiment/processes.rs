//! `riskshare experiment paper --processes`: the six-agent swap of the paper study again,
//! with one `riskshare-agent` process per agent and the `riskshare-sim` simulator in
//! lockstep over DDS (via `launch_scripts/launch.sh`), for the decentralized controllers
//! (risk-aware and equal shares) and the same seeds as the in-process table. Lockstep
//! reproduces `riskshare run` exactly, so every trial summary must equal the in-process
//! one bit for bit; the page says whether it does, and the command fails if not.
//!
//! The centralized QP and ORCA are not per-agent policies over DDS (one solves for
//! everyone at once; ORCA has no agent node), so their rows stay in-process only.
//!
//! **Network.** Each launch runs inside a private network namespace with only loopback
//! (`unshare -n`) when this process is root and not already isolated (it says so on
//! stderr); when the host has no interface but `lo`, the launch runs as it is; otherwise
//! it runs with the nodes' default loopback-only discovery.

use super::paper::{PaperResults, SwapRow, swap_rows};
use super::{Ctx, JobResult, progress};
use crate::metrics::{RunSummary, TrialSummary};
use crate::runner::{ControllerKind, NullSink, run_trial};
use crate::scenario::Scenario;
use anyhow::{Context, Result, bail};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

/// The controllers that run as one process per agent.
pub const DDS_CONTROLLERS: [ControllerKind; 2] = [ControllerKind::Risk, ControllerKind::Equal];

/// How the launches are kept on this host.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Isolation {
    /// This process already sees no network interface but `lo`.
    AlreadyIsolated,
    /// Every launch in its own `unshare -n` namespace (root).
    Unshare,
    /// No namespace: the nodes' loopback-only discovery (the default) keeps DDS local.
    LoopbackDiscovery,
}

impl Isolation {
    /// A sentence for the page and stderr.
    pub fn describe(self) -> &'static str {
        match self {
            Isolation::AlreadyIsolated => {
                "inside a network namespace with only loopback (as found at start)"
            }
            Isolation::Unshare => {
                "each launch inside its own private network namespace (`unshare -n`, only loopback)"
            }
            Isolation::LoopbackDiscovery => {
                "on the host network with loopback-only DDS discovery (not root: no namespace)"
            }
        }
    }
}

/// The network interfaces of this process's namespace (`/proc/self/net/dev` follows
/// the process's namespace; `/sys/class/net` shows the one sysfs was mounted in).
fn interfaces() -> Vec<String> {
    std::fs::read_to_string("/proc/self/net/dev")
        .map(|text| {
            text.lines()
                .filter_map(|l| l.split_once(':').map(|(name, _)| name.trim().to_string()))
                .filter(|name| !name.is_empty() && !name.contains('|'))
                .collect()
        })
        .unwrap_or_default()
}

/// Whether the effective user is root (from `/proc/self/status`).
fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("Uid:"))
                .and_then(|l| l.split_whitespace().nth(2).map(|euid| euid == "0"))
        })
        .unwrap_or(false)
}

/// Decides how to isolate the launches (see the module docs).
pub fn isolation() -> Isolation {
    let ifaces = interfaces();
    if !ifaces.is_empty() && ifaces.iter().all(|i| i == "lo") {
        return Isolation::AlreadyIsolated;
    }
    let unshare_works = is_root()
        && Command::new("unshare")
            .args(["-n", "true"])
            .status()
            .is_ok_and(|s| s.success());
    if unshare_works {
        Isolation::Unshare
    } else {
        Isolation::LoopbackDiscovery
    }
}

/// The launch script: `$RISKSHARE_LAUNCH`, else `launch_scripts/launch.sh` beside the
/// scenario directory, in the working directory, or in the source tree this was built
/// from.
fn launch_script(ctx: &Ctx) -> Result<PathBuf> {
    let mut candidates: Vec<PathBuf> = Vec::new();
    if let Some(p) = std::env::var_os("RISKSHARE_LAUNCH") {
        candidates.push(PathBuf::from(p));
    }
    if let Some(parent) = ctx.scenarios.parent() {
        candidates.push(parent.join("launch_scripts/launch.sh"));
    }
    candidates.push(PathBuf::from("launch_scripts/launch.sh"));
    candidates.push(Path::new(env!("CARGO_MANIFEST_DIR")).join("launch_scripts/launch.sh"));
    candidates
        .iter()
        .find(|p| p.is_file())
        .cloned()
        .with_context(|| {
            format!(
                "--processes needs launch_scripts/launch.sh (looked at {}; or set RISKSHARE_LAUNCH)",
                candidates
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })
}

/// The directory of `riskshare-sim` and `riskshare-agent`: the current executable's.
fn binaries() -> Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot find the current executable")?;
    let dir = exe
        .parent()
        .context("the current executable has no directory")?
        .to_path_buf();
    for b in ["riskshare-sim", "riskshare-agent"] {
        if !dir.join(b).is_file() {
            bail!(
                "--processes needs {b} next to {} (build all binaries: cargo build --release)",
                exe.display()
            );
        }
    }
    Ok(dir)
}

/// One lockstep launch: the simulator's summary of trial `seed` with `kind`.
fn launch(
    script: &Path,
    bin: &Path,
    scenario: &Path,
    kind: ControllerKind,
    seed: u64,
    iso: Isolation,
    first_edition: bool,
) -> Result<TrialSummary> {
    let mut cmd = match iso {
        Isolation::Unshare => {
            let mut c = Command::new("unshare");
            c.args(["-n", "sh", "-c", "ip link set lo up && exec \"$@\"", "sh"]);
            c.arg(script);
            c
        }
        Isolation::AlreadyIsolated | Isolation::LoopbackDiscovery => Command::new(script),
    };
    cmd.arg(scenario)
        .args(["--mode", "lockstep", "--controller", kind.name()])
        .args(["--seed", &seed.to_string()]);
    if first_edition {
        // `--controller equal` already sets the agents' allocation.
        if kind != ControllerKind::Equal {
            cmd.args(["--allocation", "paper"]);
        }
        cmd.args(["--split", "world", "--relaxation", "uniform"]);
    }
    cmd
        // A comparison run must not trade exactness for liveness: a missed step (the
        // simulator's default timeout is 2 s) would be a zero command that the in-process
        // run never sees, so wait for every agent as long as it takes a loaded machine.
        .args(["--", "--step-timeout", "60"])
        .env("RISKSHARE_BIN", bin);
    let what = format!("DDS launch of {} with seed {seed}", kind.name());
    let out = cmd
        .output()
        .with_context(|| format!("cannot start the {what}"))?;
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        let tail: Vec<&str> = stderr.lines().rev().take(15).collect();
        bail!(
            "{what} failed ({}):\n{}",
            out.status,
            tail.into_iter().rev().collect::<Vec<_>>().join("\n")
        );
    }
    let summary: RunSummary = serde_json::from_slice(&out.stdout)
        .with_context(|| format!("the {what} did not print one RunSummary JSON"))?;
    match summary.trials.as_slice() {
        [t] => Ok(t.clone()),
        other => bail!("the {what} reported {} trials, not 1", other.len()),
    }
}

/// One trial run both ways.
#[derive(Clone, Debug, Serialize)]
pub struct ProcessTrial {
    /// Controller.
    pub controller: String,
    /// Seed.
    pub seed: u64,
    /// Whether the two summaries are equal in every field (exact f64).
    pub equal: bool,
    /// The simulator's summary of the DDS run.
    pub dds: TrialSummary,
    /// `riskshare run`'s summary of the same trial.
    pub in_process: TrialSummary,
    /// Wall time of the launch (s): discovery, stepping and shutdown of every process.
    pub wall_s: f64,
}

/// What `paper_processes.json` holds.
#[derive(Clone, Debug, Serialize)]
pub struct ProcessesResults {
    /// Every DDS trial summary equals the in-process one, and so does every table row.
    pub all_equal: bool,
    /// The table rows computed from the DDS runs.
    pub rows: Vec<SwapRow>,
    /// Whether each DDS row equals the paper table's in-process row.
    pub rows_equal: bool,
    /// Every trial, both ways.
    pub trials: Vec<ProcessTrial>,
    /// Controllers reported in-process only.
    pub in_process_only: Vec<String>,
    /// How the DDS traffic was kept on this host.
    pub isolation: Isolation,
    /// Seeds of the statistics.
    pub seeds: Vec<u64>,
    /// The seed of the figure run (first columns of the table).
    pub swap_seed: u64,
    /// Wall time of all launches (s).
    pub wall_s: f64,
}

/// Runs the swap over DDS for [`DDS_CONTROLLERS`] and the seeds of the in-process table
/// (1..=10, `--quick` 1..=2, and `results.swap_seed`), compares with the in-process
/// trials and `results`' rows, and writes `paper_processes.md` and `.json`. Fails (after
/// writing them) when any summary differs.
pub fn compare(ctx: &Ctx, swap: &Scenario, results: &PaperResults) -> Result<()> {
    let scenario_file = ctx.scenarios.join("swap6.toml");
    let on_disk = ctx.scenario("swap6.toml")?;
    if on_disk.name != swap.name || on_disk.agents.len() != swap.agents.len() {
        bail!(
            "--processes launches {} ({} agents), which is not the swap scenario of the table",
            scenario_file.display(),
            on_disk.agents.len()
        );
    }
    let script = launch_script(ctx)?;
    let bin = binaries()?;
    let n_seeds: u64 = if ctx.quick { 2 } else { 10 };
    let seeds: Vec<u64> = (1..=n_seeds).collect();
    let mut to_run = seeds.clone();
    if !to_run.contains(&results.swap_seed) {
        to_run.push(results.swap_seed);
    }
    let iso = isolation();
    eprintln!(
        "riskshare experiment paper --processes: {} lockstep launches, {}",
        DDS_CONTROLLERS.len() * to_run.len(),
        iso.describe()
    );

    let bar = progress(
        (DDS_CONTROLLERS.len() * to_run.len()) as u64,
        "swap6 over DDS",
    );
    let started = Instant::now();
    let mut trials = Vec::new();
    for kind in DDS_CONTROLLERS {
        for &seed in &to_run {
            let t = Instant::now();
            let dds = launch(
                &script,
                &bin,
                &scenario_file,
                kind,
                seed,
                iso,
                ctx.first_edition,
            )?;
            let wall_s = t.elapsed().as_secs_f64();
            let in_process = run_trial(swap, kind, seed, &mut NullSink)
                .with_context(|| format!("in-process {} seed {seed}", kind.name()))?;
            trials.push(ProcessTrial {
                controller: kind.name().into(),
                seed,
                equal: dds == in_process,
                dds,
                in_process,
                wall_s,
            });
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let wall_s = started.elapsed().as_secs_f64();

    let kind_of = |name: &str| DDS_CONTROLLERS.into_iter().find(|k| k.name() == name);
    let figure_runs: Vec<(ControllerKind, TrialSummary)> = DDS_CONTROLLERS
        .into_iter()
        .filter_map(|k| {
            trials
                .iter()
                .find(|t| t.controller == k.name() && t.seed == results.swap_seed)
                .map(|t| (k, t.dds.clone()))
        })
        .collect();
    let stats: Vec<JobResult> = trials
        .iter()
        .filter(|t| seeds.contains(&t.seed))
        .filter_map(|t| {
            Some(JobResult {
                label: "swap6".into(),
                kind: kind_of(&t.controller)?,
                seed: t.seed,
                summary: t.dds.clone(),
                wall_s: t.wall_s,
            })
        })
        .collect();
    let rows = swap_rows(&figure_runs, &stats);
    let rows_equal = rows.len() == DDS_CONTROLLERS.len()
        && rows.iter().all(|row| {
            results
                .swap
                .iter()
                .any(|r| r.controller == row.controller && r == row)
        });
    let all_equal = rows_equal && trials.iter().all(|t| t.equal);
    let in_process_only: Vec<String> = results
        .swap
        .iter()
        .map(|r| r.controller.clone())
        .filter(|c| kind_of(c).is_none())
        .collect();
    let out = ProcessesResults {
        all_equal,
        rows,
        rows_equal,
        trials,
        in_process_only,
        isolation: iso,
        seeds,
        swap_seed: results.swap_seed,
        wall_s,
    };
    ctx.write_json("paper_processes.json", &out)?;
    ctx.write("paper_processes.md", &markdown(&out, results))?;
    if !out.all_equal {
        bail!(
            "the DDS runs differ from the in-process ones (see {})",
            ctx.out.join("paper_processes.md").display()
        );
    }
    Ok(())
}

/// The page: the DDS table, the equality line, and which rows are in-process only.
pub fn markdown(r: &ProcessesResults, paper: &PaperResults) -> String {
    let yes = |b: bool| if b { "yes" } else { "**NO**" };
    let n_equal = r.trials.iter().filter(|t| t.equal).count();
    let mut md = String::from("# The six-agent swap over DDS: one process per agent\n\n");
    md.push_str(&format!(
        "Regenerate with `riskshare experiment paper --processes` (this page) beside `paper.md`. \
         Every trial ran as `launch_scripts/launch.sh scenarios/swap6.toml --mode lockstep`: \
         `riskshare-sim` and one `riskshare-agent` process per agent over ROS 2 (RustDDS), \
         {}. Seed {} for the first columns; statistics over seeds {}-{}.\n\n",
        r.isolation.describe(),
        r.swap_seed,
        r.seeds.first().copied().unwrap_or(0),
        r.seeds.last().copied().unwrap_or(0),
    ));
    md.push_str(&format!(
        "**Every DDS trial summary equals the in-process one exactly: {}** ({n_equal} of {} \
         trials; every table row equals paper.md's: {}).\n\n",
        yes(r.all_equal),
        r.trials.len(),
        yes(r.rows_equal)
    ));
    md.push_str("| controller | completion (s) | mean deviation (m/s) | max deviation (m/s) | intervention (s) | min distance (m) | violations | relaxed steps | completed / seeds | mean completion (s) | mean intervention (s) |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
    for row in &r.rows {
        md.push_str(&super::paper::swap_table_row(
            row,
            &format!("{} (DDS)", row.controller),
        ));
    }
    for row in paper.swap.iter().filter(|s| {
        r.rows.iter().any(|d| d.controller == s.controller)
            || r.in_process_only.contains(&s.controller)
    }) {
        let label = if r.in_process_only.contains(&row.controller) {
            format!("{} (in-process only)", row.controller)
        } else {
            format!("{} (in-process)", row.controller)
        };
        md.push_str(&super::paper::swap_table_row(row, &label));
    }
    if !r.in_process_only.is_empty() {
        md.push_str(&format!(
            "\n{} run in-process only: they are not per-agent policies over DDS (the centralized \
             QP solves for every agent at once; ORCA has no agent node).\n",
            r.in_process_only
                .iter()
                .map(|c| format!("`{c}`"))
                .collect::<Vec<_>>()
                .join(" and ")
        ));
    }
    if !paper.swap_soft.is_empty() {
        md.push_str(
            "\nThe softer-barrier table of paper.md (gamma = 0.5) is in-process only here.\n",
        );
    }
    let walls: Vec<f64> = r.trials.iter().map(|t| t.wall_s).collect();
    let mean_wall = walls.iter().sum::<f64>() / walls.len().max(1) as f64;
    let max_wall = walls.iter().copied().fold(0.0, f64::max);
    md.push_str(&format!(
        "\nWall time: {:.1} s for {} launches (mean {:.2} s, max {:.2} s per launch: \
         discovery of 7 processes, lockstep stepping, shutdown).\n",
        r.wall_s,
        r.trials.len(),
        mean_wall,
        max_wall
    ));
    let differing: Vec<String> = r
        .trials
        .iter()
        .filter(|t| !t.equal)
        .map(|t| format!("{} seed {}", t.controller, t.seed))
        .collect();
    if !differing.is_empty() {
        md.push_str(&format!(
            "\nTrials whose DDS summary differs from the in-process one: {} (both summaries are in \
             `paper_processes.json`).\n",
            differing.join(", ")
        ));
    }
    md
}
