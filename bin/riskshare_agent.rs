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
    // One worker thread, and the node's loop spawned onto it: the sample forwarders and
    // the decision loop then share a thread (no cross-thread wake-up per sample), while
    // the runtime stays a multi-thread one (ros2-client's spawned tasks need that).
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("riskshare-agent: cannot start the async runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    let outcome = runtime.block_on(async {
        match tokio::spawn(riskshare::ros::agent::run_agent(cli.args)).await {
            Ok(result) => result,
            Err(e) => Err(anyhow::anyhow!("agent task failed: {e}")),
        }
    });
    riskshare::cli::report("riskshare-agent", outcome)
}
