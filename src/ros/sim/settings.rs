//! The simulator's command line and its checks, before any DDS.

use crate::cli::bad;
use crate::ros::DiscoveryRange;
use crate::runner::ControllerKind;
use crate::scenario::Scenario;
use anyhow::Context as _;
use serde::Serialize;
use std::path::PathBuf;

/// Stepping mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SimMode {
    /// Wait for every live agent's command of each step.
    Lockstep,
    /// Step at a wall-clock rate.
    Realtime,
}

/// Decentralized controllers the agents can run (the centralized one needs no nodes).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SimController {
    /// Risk-aware shares.
    Risk,
    /// Equal shares.
    Equal,
}

impl From<SimController> for ControllerKind {
    fn from(c: SimController) -> Self {
        match c {
            SimController::Risk => ControllerKind::Risk,
            SimController::Equal => ControllerKind::Equal,
        }
    }
}

/// Command line of `riskshare-sim`.
#[derive(Clone, Debug, clap::Args)]
pub struct SimArgs {
    /// Scenario file (TOML).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Stepping mode.
    #[arg(long, value_enum, default_value_t = SimMode::Lockstep)]
    pub mode: SimMode,
    /// Realtime steps per wall-clock second (default: 1/dt, i.e. real time).
    #[arg(long)]
    pub rate: Option<f64>,
    /// Trial seed (default: the scenario's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// The controller the agents run (labels the summary; pass the same to the agents).
    #[arg(long, value_enum, default_value_t = SimController::Risk)]
    pub controller: SimController,
    /// Record a bag here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Publish `/riskshare/markers` (`visualization_msgs/MarkerArray`, frame `map`) every
    /// step and record it in the bag (`off`: neither).
    #[arg(long, value_enum, default_value = "on")]
    pub markers: crate::cli::Switch,
    /// Number of agents of a generated scenario.
    #[arg(long)]
    pub agents: Option<usize>,
    /// Print the scenario's agent names, one a line, and exit (no DDS).
    #[arg(long)]
    pub list_agents: bool,
    /// Override the scenario's step limit.
    #[arg(long)]
    pub max_steps: Option<u64>,
    /// Write every step's states as JSON lines (exact f64 bit patterns included).
    #[arg(long)]
    pub dump_states: Option<PathBuf>,
    /// Write run statistics (steps/s, misses, latency) as JSON.
    #[arg(long)]
    pub stats: Option<PathBuf>,
    /// Write, per agent, the topics its process subscribes to (as discovered) as JSON.
    #[arg(long)]
    pub graph_dump: Option<PathBuf>,
    /// Lockstep: seconds to wait for a step's commands.
    #[arg(long, default_value_t = 2.0)]
    pub step_timeout: f64,
    /// Realtime: seconds after which a held command is zeroed.
    #[arg(long, default_value_t = 0.5)]
    pub cmd_timeout: f64,
    /// Realtime: the oldest state, in steps before the current one, whose answer is
    /// still applied. A command certifies its agent's rows for the state it answers
    /// (its stamp); one that answers an older state is zeroed instead. For a single
    /// integrator under the `relclip` (default) or `world` split, stopping keeps its own
    /// row of every pair outside the noise buffer (both leave it a non-negative
    /// allowance; `relative` does not); a double integrator's zero is zero
    /// acceleration. With the default, commands one and two steps late are applied.
    #[arg(long, default_value_t = 2)]
    pub max_command_age: u64,
    /// Seconds to wait for the agents before step 0.
    #[arg(long, default_value_t = 30.0)]
    pub discovery_timeout: f64,
    /// Agents to wait for before step 0: `all`, `none`, or a comma-separated list.
    #[arg(long, default_value = "all")]
    pub wait_agents: String,
    /// Subscribers beyond the agents to wait for on every odometry topic before step 0:
    /// start `ros2 bag record`, Foxglove or an rclpy tool first and give their number,
    /// so that a lockstep run (which can be over in a fraction of a second) does not
    /// begin before they listen. A subscriber counts once it has matched the
    /// simulator's writer too: a reliable one once it has acknowledged, a best-effort one
    /// (which never answers) from its match.
    #[arg(long, default_value_t = 0)]
    pub wait_subscribers: usize,
    /// DDS discovery range (default: loopback, or ROS_AUTOMATIC_DISCOVERY_RANGE).
    #[arg(long, value_enum)]
    pub discovery: Option<DiscoveryRange>,
    /// Static DDS peers for networks without multicast: hosts (addresses or names,
    /// `,`- or `;`-separated) that also get SPDP by unicast; replaces
    /// `ROS_STATIC_PEERS`. Needs `--discovery subnet` or `off` (docs/ros.md, "Across hosts").
    #[arg(long, value_name = "HOST,...")]
    pub peers: Option<String>,
    /// DDS Security keystore (`launch_scripts/make_keystore.sh`); this node uses
    /// `KEYSTORE/enclaves/<node name>`. Off by default; needs `--features security`.
    #[arg(long)]
    pub keystore: Option<PathBuf>,
}

/// The `--wait-agents` selection as scenario indices.
pub fn wait_set(scn: &Scenario, spec: &str) -> anyhow::Result<Vec<usize>> {
    match spec.trim() {
        "all" => Ok((0..scn.agents.len()).collect()),
        "none" | "" => Ok(Vec::new()),
        list => list
            .split(',')
            .map(|n| {
                let n = n.trim();
                scn.agent_index(n).with_context(|| {
                    format!("--wait-agents: no agent {n:?} in scenario {:?}", scn.name)
                })
            })
            .collect(),
    }
}

impl SimArgs {
    /// Checks the options that do not need the scenario: timeouts and the rate (`rate`:
    /// the resolved one, `--rate` or 1/dt). A bad value is a [`crate::cli::BadInput`].
    pub fn check_timing(&self, rate: f64) -> anyhow::Result<()> {
        if !(self.step_timeout.is_finite() && self.step_timeout > 0.0) {
            return Err(bad(format!(
                "--step-timeout must be > 0 s, got {}",
                self.step_timeout
            )));
        }
        if !(self.cmd_timeout.is_finite() && self.cmd_timeout > 0.0) {
            return Err(bad(format!(
                "--cmd-timeout must be > 0 s, got {}",
                self.cmd_timeout
            )));
        }
        if !(rate.is_finite() && rate > 0.0) {
            return Err(bad(format!("--rate must be > 0 Hz, got {rate}")));
        }
        Ok(())
    }
}
