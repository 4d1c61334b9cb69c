//! `riskshare-agent`: one agent of a scenario as a ROS 2 node (see `riskshare::ros::agent`).

use clap::Parser;
use std::process::ExitCode;

/// One riskshare agent as a ROS 2 node: subscribes to every agent's odometry and
/// specification, publishes its own velocity command, risk state and specification.
#[derive(Parser, Debug)]
#[command(name = "riskshare-agent", version)]
struct Cli {
    #[command(flatten)]
    args: riskshare::ros::agent::AgentArgs,
}

fn main() -> ExitCode {
    riskshare::ros::init_tracing();
    let cli = Cli::parse();
    let outcome = riskshare::ros::agent::run_agent_blocking(cli.args);
    riskshare::cli::report("riskshare-agent", outcome)
}
