//! `riskshare`: the command-line front end (in-process runs, single decisions, and the
//! tools that work on recorded runs).

use anyhow::Context;
use clap::{Parser, Subcommand};
use riskshare::bag::{self, BagOptions};
use riskshare::cli::bad;
use riskshare::metrics::RunSummary;
use riskshare::model::{Allocation, MethodParams, Relaxation, Split, parse_choice};
use riskshare::runner::{self, ControllerKind, JsonLinesSink, NullSink, StepSink, Tee};
use riskshare::scenario::Scenario;
use riskshare::snapshot::{self, Snapshot};
use std::io::{IsTerminal, Read};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Risk-aware decentralized safe control with dynamic responsibility allocation.
///
/// Every agent evaluates a CVaR-based, CBF-inspired risk for itself and every neighbour,
/// splits each pairwise safety constraint by responsibility shares (the paper's
/// R_j/(R_i+R_j), gated by the pair's own loss so that no share is 0 or 1), and solves a
/// small QP for its velocity. See README.md for the method and defaults.
#[derive(Parser, Debug)]
#[command(name = "riskshare", version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// One decision for every agent of a snapshot: JSON in (file or `-` for stdin), JSON out.
    ///
    /// Input: {"params": {gamma, radius, alpha, c, noise_mean?, noise_cov, u_max,
    /// allocation? (gated|paper|equal), share_gate?, split? (relclip|world|relative),
    /// relaxation? (staged|uniform), sensing_range?}, "agents": [{id, position, velocity,
    /// nominal, gamma?, radius?, u_max?, noise_mean?, noise_cov?}]}. Output, in input
    /// order: {"agents": [{id, risk, shares, command, status}]}, status
    /// optimal|relaxed|relaxed_all. Bad input: one line on stderr naming the field, exit
    /// status 2.
    Step {
        /// Snapshot JSON file, or `-` for standard input.
        snapshot: PathBuf,
        /// Solve one centralized QP over all agents instead (risk and shares omitted).
        #[arg(long)]
        centralized: bool,
    },
    /// Run a scenario in-process (no DDS) and print a JSON summary on stdout.
    Run {
        /// Scenario TOML file (see scenarios/).
        scenario: PathBuf,
        /// Controller: risk-aware shares, equal shares, or one centralized QP.
        #[arg(long, value_enum, default_value_t = ControllerKind::Risk)]
        controller: ControllerKind,
        /// Seed of the first trial (trial k uses seed + k); default: the scenario's.
        #[arg(long)]
        seed: Option<u64>,
        /// Number of trials.
        #[arg(long, default_value_t = 1)]
        trials: u64,
        /// Number of agents (generated scenarios only: a [swap] or [crowd] section).
        #[arg(long)]
        agents: Option<usize>,
        /// Write every step of the first trial as JSON lines to this file.
        #[arg(long, value_name = "FILE")]
        trace: Option<PathBuf>,
        /// Probability that each agent loses each observation at a step (message-loss
        /// model: it then decides from the last observation it received).
        #[arg(long, value_name = "P", default_value_t = 0.0)]
        observation_loss: f64,
        /// Record an MCAP bag in rosbag2's format: this file for one trial, or a
        /// directory holding one `<scenario>_<controller>_seed<S>.mcap` per trial.
        #[arg(long, value_name = "BAG")]
        out: Option<PathBuf>,
        /// Record `/riskshare/markers` (RViz / Foxglove markers, frame `map`) in the bag.
        #[arg(long, value_enum, default_value = "on")]
        markers: riskshare::cli::Switch,
        #[command(flatten)]
        method: MethodOverrides,
    },
    /// Metrics (the `run` summary JSON) and figures (PNG + report.md) from bags alone.
    Report(riskshare::report::ReportArgs),
    /// The CBF-inspired risk map of a snapshot or of a bag at a time (PNG).
    Riskmap(riskshare::report::RiskmapArgs),
    /// A one-file HTML replay of a bag (no network): agents, shares, risk plots, a slider.
    View(riskshare::report::ViewArgs),
    /// The paper's experiments and the studies past them: tables and figures in a directory.
    Experiment(riskshare::experiment::ExperimentArgs),
    /// Add /riskshare/markers (RViz / Foxglove markers) to a bag recorded without them:
    /// every other record copied unchanged into a new bag.
    Markers(riskshare::bag::add_markers::MarkersArgs),
    /// Republish a bag onto ROS 2 (DDS) with its recorded timing and /clock.
    Replay(riskshare::ros::replay::ReplayArgs),
}

/// Overrides of the scenario's `[method]` for the risk-aware controllers.
#[derive(clap::Args, Debug, Clone, Copy)]
struct MethodOverrides {
    /// Share rule: `gated` (pair-gated risk shares, the default), `paper` (R_j/(R_i+R_j),
    /// the first edition) or `equal`; default: the scenario's `method.allocation`.
    /// `--controller equal` always uses `equal`.
    #[arg(long, value_parser = parse_choice::<Allocation>)]
    allocation: Option<Allocation>,
    /// The gate l0 (m^2/s) of the `gated` rule: a pair whose loss reaches it gets the
    /// paper's share; default: the scenario's `method.share_gate` (0.1).
    #[arg(long, value_name = "L0")]
    share_gate: Option<f64>,
    /// How each pairwise constraint is split between its agents: `relclip` (around the
    /// observed velocities, clipped so that stopping stays feasible; the default),
    /// `world` (the first edition) or `relative`; default: the scenario's `method.split`.
    #[arg(long, value_parser = parse_choice::<Split>)]
    split: Option<Split>,
    /// What an infeasible QP gives up: `staged` (rows of pairs inside their buffer last;
    /// the default) or `uniform` (every row alike, the first edition); default: the
    /// scenario's `method.relaxation`.
    #[arg(long, value_parser = parse_choice::<Relaxation>)]
    relaxation: Option<Relaxation>,
}

impl MethodOverrides {
    /// The scenario's method with these overrides applied.
    fn apply(self, method: MethodParams) -> anyhow::Result<MethodParams> {
        let mut m = method;
        if let Some(a) = self.allocation {
            m = m.with_allocation(a);
        }
        if let Some(s) = self.split {
            m = m.with_split(s);
        }
        if let Some(r) = self.relaxation {
            m = m.with_relaxation(r);
        }
        if let Some(g) = self.share_gate {
            m = m
                .with_share_gate(g)
                .map_err(|e| bad(format!("--share-gate: {e}")))?;
        }
        Ok(m)
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    riskshare::cli::report("riskshare", dispatch(cli))
}

fn dispatch(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Step {
            snapshot,
            centralized,
        } => cmd_step(&snapshot, centralized),
        Command::Run {
            scenario,
            controller,
            seed,
            trials,
            agents,
            trace,
            out,
            markers,
            observation_loss,
            method,
        } => cmd_run(
            &scenario,
            RunOutputs {
                kind: controller,
                seed,
                trials,
                agents,
                trace,
                out,
                markers: markers.is_on(),
                method,
                options: runner::RunOptions { observation_loss },
            },
        ),
        Command::Report(args) => riskshare::report::cli_report(&args),
        Command::Riskmap(args) => riskshare::report::cli_riskmap(&args),
        Command::View(args) => riskshare::report::cli_view(&args),
        Command::Experiment(args) => riskshare::experiment::cli_experiment(&args),
        Command::Markers(args) => riskshare::bag::add_markers::cli_markers(&args),
        Command::Replay(args) => riskshare::ros::replay::cli_replay(&args),
    }
}

fn cmd_step(path: &Path, centralized: bool) -> anyhow::Result<()> {
    let mut text = String::new();
    if path.as_os_str() == "-" {
        std::io::stdin()
            .read_to_string(&mut text)
            .map_err(|e| bad(format!("stdin: {e}")))?;
    } else {
        text =
            std::fs::read_to_string(path).map_err(|e| bad(format!("{}: {e}", path.display())))?;
    }
    let snap = Snapshot::from_json(&text).map_err(|e| bad(format!("{}: {e}", path.display())))?;
    let out =
        snapshot::step(&snap, centralized).map_err(|e| bad(format!("{}: {e}", path.display())))?;
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}

/// Loads a scenario, applying `--agents`; errors are bad input.
fn load_scenario(path: &Path, agents: Option<usize>) -> anyhow::Result<Scenario> {
    let scn = Scenario::from_file(path).map_err(|e| bad(e.to_string()))?;
    match agents {
        Some(n) => scn.with_agents(n).map_err(|e| bad(e.to_string())),
        None => Ok(scn),
    }
}

/// What `riskshare run` runs and where it writes.
struct RunOutputs {
    kind: ControllerKind,
    seed: Option<u64>,
    trials: u64,
    agents: Option<usize>,
    trace: Option<PathBuf>,
    out: Option<PathBuf>,
    markers: bool,
    method: MethodOverrides,
    options: runner::RunOptions,
}

fn cmd_run(path: &Path, o: RunOutputs) -> anyhow::Result<()> {
    let RunOutputs {
        kind,
        seed,
        trials,
        agents,
        trace,
        out,
        markers,
        method,
        options,
    } = o;
    let mut scn = load_scenario(path, agents)?;
    scn.method = method.apply(scn.method)?;
    if !(0.0..1.0).contains(&options.observation_loss) {
        return Err(bad(format!(
            "--observation-loss must lie in [0, 1), got {}",
            options.observation_loss
        )));
    }
    if let Some(dir) = out.as_ref().filter(|_| trials > 1) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut trace_sink = match trace.as_ref() {
        Some(p) => Some(JsonLinesSink::new(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
        ))),
        None => None,
    };
    if trials == 0 {
        return Err(bad("--trials must be at least 1"));
    }
    let first = seed.unwrap_or(scn.seed);
    let bar = if trials > 1 && std::io::stderr().is_terminal() {
        let b = indicatif::ProgressBar::new(trials);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{msg} [{bar:40}] {pos}/{len} trials, {eta} left",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b.set_message(format!("{} / {}", scn.name, kind.name()));
        Some(b)
    } else {
        None
    };
    let mut summary = RunSummary {
        scenario: scn.name.clone(),
        controller: kind.name().into(),
        trials: Vec::new(),
    };
    for k in 0..trials {
        let s = first.wrapping_add(k);
        let sink: &mut dyn StepSink = match (&mut trace_sink, k) {
            (Some(t), 0) => t,
            _ => &mut NullSink,
        };
        let trial = match &out {
            Some(out) => {
                let bag = bag::trial_bag_path(out, trials, &scn.name, kind, s);
                let opts = BagOptions {
                    markers,
                    ..BagOptions::default()
                };
                let mut writer = bag::BagWriter::for_trial(&bag, &scn, kind, s, opts)
                    .with_context(|| format!("creating {}", bag.display()))?;
                let mut both = Tee(&mut writer, sink);
                let t = runner::run_trial_with(&scn, kind, s, options, &mut both);
                writer
                    .finish()
                    .with_context(|| format!("finishing {}", bag.display()))?;
                t
            }
            None => runner::run_trial_with(&scn, kind, s, options, sink),
        }
        .with_context(|| format!("trial with seed {s}"))?;
        summary.trials.push(trial);
        if let Some(b) = &bar {
            b.inc(1);
        }
    }
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    println!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}
