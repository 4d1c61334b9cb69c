//! `riskshare-sim`: the simulator node (see `riskshare::ros::sim`).

use clap::Parser;
use riskshare::ros::sim::{SimArgs, run_sim_blocking};
use std::process::ExitCode;

/// The riskshare simulator as a ROS 2 node: integrates the dynamics, publishes every
/// agent's odometry and /clock, applies the agents' commands; prints the run's JSON
/// summary on stdout.
#[derive(Parser, Debug)]
#[command(name = "riskshare-sim", version)]
struct Cli {
    #[command(flatten)]
    args: SimArgs,
}

fn list_agents(args: &SimArgs) -> anyhow::Result<()> {
    let (scn, _) = riskshare::ros::agent::load_scenario(&args.scenario, args.agents, args.seed)?;
    for a in &scn.agents {
        println!("{}", a.name);
    }
    Ok(())
}

fn run(args: SimArgs) -> anyhow::Result<()> {
    if args.list_agents {
        return list_agents(&args);
    }
    // A live recording: the agents' messages as they arrived, and the simulator's own
    // view; finished when the run ends, also on SIGINT/SIGTERM.
    let bag: Option<riskshare::bag::BagWriter> = match &args.out {
        Some(path) => {
            let base = riskshare::scenario::Scenario::from_file(&args.scenario)
                .map_err(|e| riskshare::cli::bad(e.to_string()))?;
            let base = match args.agents {
                Some(n) => base
                    .with_agents(n)
                    .map_err(|e| riskshare::cli::bad(e.to_string()))?,
                None => base,
            };
            let seed = args.seed.unwrap_or(base.seed);
            let kind = riskshare::runner::ControllerKind::from(args.controller);
            let writer = riskshare::bag::BagWriter::for_trial(
                path,
                &base,
                kind,
                seed,
                riskshare::bag::BagOptions {
                    markers: args.markers.is_on(),
                    ..riskshare::bag::BagOptions::live()
                },
            )
            .map_err(|e| anyhow::anyhow!("cannot create bag {}: {e}", path.display()))?;
            Some(writer)
        }
        None => None,
    };
    let summary = run_sim_blocking(args, bag)?;
    println!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}

fn main() -> ExitCode {
    riskshare::ros::init_tracing();
    let cli = Cli::parse();
    riskshare::cli::report("riskshare-sim", run(cli.args))
}
