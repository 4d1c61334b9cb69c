//! The `riskshare report` and `riskshare riskmap` subcommands: clap arguments and the
//! functions the CLI calls.

use super::plots;
use super::riskmap::{Extent, MapStyle, Probe, RiskGrid, render};
use super::{Report, relative, summary_json};
use crate::bag::read_trace;
use crate::model::{AgentObs, MethodParams};
use crate::snapshot::Snapshot;
use anyhow::{Context, Result, bail};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// `riskshare report BAG... --out DIR`: metrics and figures from bags alone.
#[derive(clap::Args, Debug, Clone)]
pub struct ReportArgs {
    /// Bags (.mcap) to report on: one run, many trials, or several controllers.
    #[arg(required = true)]
    pub bags: Vec<PathBuf>,
    /// Directory for summary.json, the PNG figures, one HTML replay per bag and report.md
    /// (created if missing).
    #[arg(long)]
    pub out: PathBuf,
}

/// `riskshare riskmap (SNAPSHOT.json | BAG --at T) --out MAP.png`: the risk map.
#[derive(clap::Args, Debug, Clone)]
pub struct RiskmapArgs {
    /// A snapshot (the JSON `riskshare step` reads) or a bag (.mcap, with --at).
    pub input: PathBuf,
    /// Sim time (s) of the bag's step to map (the step at or before it).
    #[arg(long)]
    pub at: Option<f64>,
    /// Output PNG.
    #[arg(long)]
    pub out: PathBuf,
    /// Grid cells per side.
    #[arg(long, default_value_t = 400)]
    pub resolution: usize,
    /// Area to map (m): XMIN XMAX YMIN YMAX; default: a square around the agents.
    #[arg(long, num_args = 4, value_names = ["XMIN", "XMAX", "YMIN", "YMAX"], allow_negative_numbers = true)]
    pub extent: Option<Vec<f64>>,
    /// Radius (m) of the static point agent; default: the smallest agent radius.
    #[arg(long)]
    pub point_radius: Option<f64>,
    /// CBF gain (1/s) of the point agent; default: the largest agent gain.
    #[arg(long)]
    pub point_gamma: Option<f64>,
    /// Velocity lines show the distance covered in this many seconds.
    #[arg(long, default_value_t = 1.0)]
    pub velocity_scale: f64,
    /// Width of the map in pixels.
    #[arg(long, default_value_t = 800)]
    pub width: u32,
}

/// Runs `riskshare report`: writes `summary.json`, `distance.png`, `shares.png` (if
/// any bag has shares), `deviation.png`, `trajectories.png`, one HTML replay per bag
/// (`riskshare view`, named after the bag) and `report.md` to `--out`, and prints the
/// summary JSON on stdout.
pub fn cli_report(args: &ReportArgs) -> Result<()> {
    let report = Report::read(&args.bags)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let summaries = report.summaries();
    let json = summary_json(&summaries)?;
    let summary_path = args.out.join("summary.json");
    std::fs::write(&summary_path, format!("{json}\n"))
        .with_context(|| format!("writing {}", summary_path.display()))?;
    let distance = args.out.join("distance.png");
    plots::distance_figure(&report.traces, &distance)?;
    let shares = args.out.join("shares.png");
    let has_shares = plots::share_figure(&report.traces, &shares)?;
    let deviation = args.out.join("deviation.png");
    plots::deviation_figure(&report.traces, &deviation)?;
    let trajectories = args.out.join("trajectories.png");
    plots::trajectory_figure(&report.traces[0], &trajectories)?;
    let checks: Vec<crate::bag::check::DecisionCheck> = report
        .traces
        .iter()
        .map(crate::bag::check::check_decisions)
        .collect();
    let mut md = report_markdown(&report, &summaries, &args.out, has_shares);
    let _ = writeln!(
        md,
        "\n## Recorded decisions recomputed from the bag\n\nEvery decision recomputed from the state recorded at its stamp, the scenario's specifications and the method its `RiskState` names (a realtime run, message loss or a changed `gamma` decide from inputs the bag does not hold; those decisions count as inconsistent):\n"
    );
    for (t, c) in report.traces.iter().zip(&checks) {
        let _ = writeln!(md, "- `{}`: {}", t.path.display(), c.summary());
        eprintln!("riskshare: {}: {}", t.path.display(), c.summary());
    }
    let views = write_views(&report, &args.out)?;
    let _ = writeln!(
        md,
        "\n## Replays\n\nOne self-contained HTML page per bag (`riskshare view`; open it in a browser, offline):\n"
    );
    for (t, v) in report.traces.iter().zip(&views) {
        let _ = writeln!(md, "- [{v}]({v}): `{}`", t.path.display());
    }
    let md_path = args.out.join("report.md");
    std::fs::write(&md_path, md).with_context(|| format!("writing {}", md_path.display()))?;
    for t in &report.traces {
        if let Some(why) = &t.truncated {
            eprintln!("riskshare: warning: {why}; the report uses the steps before the cut");
        }
    }
    println!("{json}");
    Ok(())
}

/// Writes one `riskshare view` page per bag into `dir`, named after the bag (`NAME.html`,
/// or `NAME_K.html` when two bags share a name); returns the file names.
fn write_views(report: &Report, dir: &Path) -> Result<Vec<String>> {
    let mut names: Vec<String> = Vec::new();
    for (k, t) in report.traces.iter().enumerate() {
        let stem = t
            .path
            .file_stem()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_else(|| format!("bag{k}"));
        let mut name = format!("{stem}.html");
        if names.contains(&name) {
            name = format!("{stem}_{k}.html");
        }
        super::view::write_view(t, &super::view::ViewOptions::default(), &dir.join(&name))?;
        names.push(name);
    }
    Ok(names)
}

fn report_markdown(
    report: &Report,
    summaries: &[crate::metrics::RunSummary],
    dir: &Path,
    has_shares: bool,
) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# riskshare report\n");
    let _ = writeln!(md, "Computed from {} bag(s) alone:\n", report.traces.len());
    for t in &report.traces {
        let _ = writeln!(
            md,
            "- `{}`: {} / {} / seed {}, {} steps{}",
            t.path.display(),
            t.run.scenario,
            t.run.controller,
            t.run.seed,
            t.steps.len(),
            if t.truncated.is_some() {
                " (truncated: steps before the cut)"
            } else {
                ""
            }
        );
    }
    let _ = writeln!(
        md,
        "\nSummary (same format as `riskshare run`): [summary.json](summary.json)\n"
    );
    let _ = writeln!(
        md,
        "| scenario | controller | trials | violations | min distance (m) | min margin (m) | \
         completed | mean completion (s) | mean deviation (m/s) | intervention (s) | \
         relaxed steps (any / all rows) | share jumps | max \\|w_ij + w_ji - 1\\| | loosening |"
    );
    let _ = writeln!(
        md,
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for s in summaries {
        let n = s.trials.len().max(1) as f64;
        let done: Vec<f64> = s
            .trials
            .iter()
            .filter_map(|t| t.completion_time_s)
            .collect();
        let mean_done = if done.is_empty() {
            "-".to_string()
        } else {
            format!("{:.2}", done.iter().sum::<f64>() / done.len() as f64)
        };
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {:.3} | {:.3} | {}/{} | {} | {:.4} | {:.2} | {} / {} | {} | {:.1e} | {} |",
            s.scenario,
            s.controller,
            s.trials.len(),
            s.trials.iter().map(|t| t.violations).sum::<u64>(),
            s.trials
                .iter()
                .map(|t| t.min_distance_m)
                .fold(f64::INFINITY, f64::min),
            s.trials
                .iter()
                .map(|t| t.min_margin_m)
                .fold(f64::INFINITY, f64::min),
            done.len(),
            s.trials.len(),
            mean_done,
            s.trials.iter().map(|t| t.mean_deviation).sum::<f64>() / n,
            s.trials.iter().map(|t| t.intervention_s).sum::<f64>() / n,
            s.trials.iter().map(|t| t.relaxed_steps).sum::<u64>(),
            s.trials.iter().map(|t| t.relaxed_all_steps).sum::<u64>(),
            s.trials.iter().map(|t| t.share_jumps).sum::<u64>(),
            s.trials
                .iter()
                .map(|t| t.share_disagreement_max)
                .fold(0.0, f64::max),
            s.trials.iter().map(|t| t.share_loosening).sum::<u64>(),
        );
    }
    let link = |name: &str| relative(&dir.join(name), dir);
    let _ = writeln!(md, "\n## Pairwise distance against the margin\n");
    let _ = writeln!(md, "![distance]({})\n", link("distance.png"));
    if has_shares {
        let _ = writeln!(md, "## Responsibility shares\n");
        let _ = writeln!(
            md,
            "w_ij is agent i's share of the pair's constraint; w_ji = 1 - w_ij.\n"
        );
        let _ = writeln!(md, "![shares]({})\n", link("shares.png"));
    }
    let _ = writeln!(md, "## Control deviation\n");
    let _ = writeln!(
        md,
        "Mean over agents (and trials) of |u - ubar|; the band spans min to max.\n"
    );
    let _ = writeln!(md, "![deviation]({})\n", link("deviation.png"));
    let _ = writeln!(md, "## Trajectories\n");
    let _ = writeln!(
        md,
        "First bag, at the start, a third, two thirds and the end of the run.\n"
    );
    let _ = writeln!(md, "![trajectories]({})", link("trajectories.png"));
    md
}

fn is_mcap(path: &Path) -> Result<bool> {
    use std::io::Read;
    let mut f = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut magic = [0u8; 8];
    let mut got = 0;
    while got < 8 {
        let n = f
            .read(&mut magic[got..])
            .with_context(|| format!("reading {}", path.display()))?;
        if n == 0 {
            break;
        }
        got += n;
    }
    Ok(got == 8 && magic == mcap::MAGIC)
}

/// The agents, their labels and the method parameters of a riskmap input.
fn riskmap_input(args: &RiskmapArgs) -> Result<(Vec<AgentObs>, Vec<String>, MethodParams, String)> {
    if is_mcap(&args.input)? {
        let Some(at) = args.at else {
            bail!(
                "{}: a bag needs --at T (the sim time to map, s)",
                args.input.display()
            );
        };
        if !at.is_finite() {
            bail!("--at must be finite, got {at}");
        }
        let trace = read_trace(&args.input)?;
        let step = trace
            .step_at(at)
            .with_context(|| format!("{}: the bag has no steps", args.input.display()))?;
        let agents = crate::world::observe(&step.states, &trace.scenario);
        let title = format!(
            "Risk map: {} / {} / seed {}, t = {:.2} s",
            trace.run.scenario, trace.run.controller, trace.run.seed, step.time_s
        );
        Ok((agents, trace.names.clone(), trace.scenario.method, title))
    } else {
        if args.at.is_some() {
            bail!(
                "--at applies to bags; {} is a snapshot",
                args.input.display()
            );
        }
        let text = std::fs::read_to_string(&args.input)
            .with_context(|| format!("reading {}", args.input.display()))?;
        let snap = Snapshot::from_json(&text)
            .map_err(|e| anyhow::anyhow!("{}: {e}", args.input.display()))?;
        let r = snap
            .resolve()
            .map_err(|e| anyhow::anyhow!("{}: {e}", args.input.display()))?;
        let title = format!("Risk map: {}", args.input.display());
        Ok((r.agents, r.ids, r.params, title))
    }
}

/// Runs `riskshare riskmap`: computes the grid and writes the PNG.
pub fn cli_riskmap(args: &RiskmapArgs) -> Result<()> {
    if !(2..=4000).contains(&args.resolution) {
        bail!("--resolution must lie in 2..=4000, got {}", args.resolution);
    }
    if !(args.velocity_scale.is_finite() && args.velocity_scale >= 0.0) {
        bail!(
            "--velocity-scale must be finite and >= 0, got {}",
            args.velocity_scale
        );
    }
    if !(100..=8000).contains(&args.width) {
        bail!("--width must lie in 100..=8000 pixels, got {}", args.width);
    }
    let (agents, labels, params, title) = riskmap_input(args)?;
    let extent = match &args.extent {
        Some(v) => {
            let e = Extent {
                x_min: v[0],
                x_max: v[1],
                y_min: v[2],
                y_max: v[3],
            };
            e.validate().map_err(|e| anyhow::anyhow!("--extent: {e}"))?;
            e
        }
        None => Extent::around(&agents, args.velocity_scale),
    };
    let mut probe = Probe::default_for(&agents);
    if let Some(r) = args.point_radius {
        if !(r.is_finite() && r >= 0.0) {
            bail!("--point-radius must be finite and >= 0, got {r}");
        }
        probe.radius = r;
    }
    if let Some(g) = args.point_gamma {
        if !(g.is_finite() && g > 0.0) {
            bail!("--point-gamma must be finite and > 0, got {g}");
        }
        probe.gamma = g;
    }
    let grid = RiskGrid::compute(&agents, &params, probe, extent, args.resolution);
    let style = MapStyle {
        width_px: args.width,
        velocity_scale_s: args.velocity_scale,
        title,
        labels,
    };
    render(&grid, &agents, &style, &args.out)
}
