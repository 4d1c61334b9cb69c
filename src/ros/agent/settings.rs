//! The agent's command line and its settings: exactly its ROS 2 parameters, in one
//! table ([`PARAMETERS`]).

use crate::model::{AgentSpec, Allocation, Choice, MethodParams, Relaxation, Split};
use crate::ros::DiscoveryRange;
use crate::scenario::Scenario;
use ros2_client::ParameterValue;
use std::path::PathBuf;

/// How the agent synchronises with the simulator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum AgentMode {
    /// Answer step `k` once every scenario agent's odometry of step `k` is in.
    Lockstep,
    /// Answer once every live agent's odometry is in, or after `gather_timeout`.
    Realtime,
}

/// Command line of `riskshare-agent`.
#[derive(Clone, Debug, clap::Args)]
pub struct AgentArgs {
    /// Scenario file (TOML).
    #[arg(long)]
    pub scenario: PathBuf,
    /// This agent's name in the scenario (e.g. agent_3).
    #[arg(long)]
    pub name: String,
    /// Number of agents of a generated scenario (as `riskshare-sim --agents`).
    #[arg(long)]
    pub agents: Option<usize>,
    /// Trial seed (as `riskshare-sim --seed`; default: the scenario's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Synchronisation with the simulator.
    #[arg(long, value_enum, default_value_t = AgentMode::Lockstep)]
    pub mode: AgentMode,
    /// Share rule: `gated` (pair-gated risk shares), `paper` (R_j / (R_i + R_j), the
    /// first edition) or `equal` (parameter `allocation`; default: the scenario's).
    #[arg(long, value_parser = crate::model::parse_choice::<Allocation>)]
    pub allocation: Option<Allocation>,
    /// Share gate l0 in m^2/s of the `gated` rule (parameter `share_gate`; default: the
    /// scenario's).
    #[arg(long)]
    pub share_gate: Option<f64>,
    /// CVaR confidence level (parameter `alpha`; default: the scenario's).
    #[arg(long)]
    pub alpha: Option<f64>,
    /// Loss offset c >= 0 (parameter `c`; default: the scenario's).
    #[arg(long)]
    pub c: Option<f64>,
    /// Own CBF gain (parameter `gamma`; default: the scenario's).
    #[arg(long)]
    pub gamma: Option<f64>,
    /// Sensing range in m, 0 = unlimited (parameter `sensing_range`).
    #[arg(long)]
    pub sensing_range: Option<f64>,
    /// How pairwise constraints are split: `relclip` (around the observed velocities,
    /// clipped), `world` (the first edition) or `relative`; parameter `split`; default:
    /// the scenario's.
    #[arg(long, value_parser = crate::model::parse_choice::<Split>)]
    pub split: Option<Split>,
    /// What an infeasible QP gives up: `staged` (rows inside the buffer last) or
    /// `uniform` (the first edition); parameter `relaxation`; default: the scenario's.
    #[arg(long, value_parser = crate::model::parse_choice::<Relaxation>)]
    pub relaxation: Option<Relaxation>,
    /// Seconds after which odometry is stale (parameter `stale_timeout`).
    #[arg(long, default_value_t = 0.5)]
    pub stale_timeout: f64,
    /// Realtime: seconds to wait for the rest of a step (parameter `gather_timeout`).
    #[arg(long, default_value_t = 0.005)]
    pub gather_timeout: f64,
    /// Exit (status 0) once the own odometry has been silent this many seconds after
    /// having arrived at least once: the simulator is gone. 0 = never.
    #[arg(long, default_value_t = DEFAULT_EXIT_AFTER_STALE_S)]
    pub exit_after_stale: f64,
    /// Where neighbours' specifications come from: their `spec` topics, the scenario
    /// file, or `auto` (topics up to 32 agents, the scenario above; see
    /// [`NeighbourSpecs`]).
    #[arg(long, value_enum, default_value_t = NeighbourSpecs::Auto)]
    pub neighbour_specs: NeighbourSpecs,
    /// Seconds after the first own odometry after which the first decision goes ahead
    /// with whoever has been seen (an open-ended crowd). Default: none, the first decision
    /// waits for a current odometry sample of every scenario agent and, with spec topics,
    /// every spec (docs/ros.md, "Discovery").
    #[arg(long, value_name = "S")]
    pub discovery_grace: Option<f64>,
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

/// Default of `--exit-after-stale` (s): long enough to ride out a simulator that pauses
/// (a debugger, a slow bag flush, a loaded machine), short enough that a launch whose
/// simulator died does not leave agents behind for long.
pub const DEFAULT_EXIT_AFTER_STALE_S: f64 = 10.0;

/// Where an agent takes its neighbours' specifications from (`--neighbour-specs`).
///
/// Subscribing to every neighbour's `spec` topic doubles the DDS readers of an agent
/// (one `odom` and one `spec` per agent), which RustDDS's limit on discovered readers
/// does not allow for large runs (see [`crate::ros::rustdds`]): with 50 agent processes
/// that is about 50 x 108 = 5400 readers, and the simulator then never sees every agent
/// subscribed. With the scenario's specifications an agent has about 59 readers, and 50
/// agents fit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum NeighbourSpecs {
    /// `topics` up to [`AUTO_SPEC_TOPICS_MAX_AGENTS`] agents, `scenario` above.
    Auto,
    /// Every neighbour's latched `spec` topic (a changed `gamma` is seen at once).
    Topics,
    /// The scenario file's specifications, which every process shares (a neighbour's
    /// `gamma` parameter change is not seen). The own `spec` is still published and
    /// read (the duplicate-name check).
    Scenario,
}

pub use crate::ros::rustdds::AUTO_SPEC_TOPICS_MAX_AGENTS;

impl NeighbourSpecs {
    /// Whether to subscribe to the neighbours' `spec` topics in a scenario of `n` agents.
    pub fn use_topics(self, n: usize) -> bool {
        match self {
            NeighbourSpecs::Auto => n <= AUTO_SPEC_TOPICS_MAX_AGENTS,
            NeighbourSpecs::Topics => true,
            NeighbourSpecs::Scenario => false,
        }
    }
}

/// The agent's tunable settings: exactly its ROS 2 parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct Settings {
    /// CVaR confidence level, in (0, 1).
    pub alpha: f64,
    /// Loss offset, >= 0.
    pub c: f64,
    /// Share rule.
    pub allocation: Allocation,
    /// Share gate l0 (m^2/s) of the `gated` rule, > 0.
    pub share_gate: f64,
    /// Sensing range (m); `None` = unlimited (parameter value 0).
    pub sensing_range: Option<f64>,
    /// Split rule.
    pub split: Split,
    /// Relaxation of an infeasible QP.
    pub relaxation: Relaxation,
    /// The agent's own specification: the scenario's, with the `gamma` parameter (own
    /// CBF gain, 1/s) applied. Checked by [`crate::validate::spec_within_limits`], the
    /// check every neighbour applies to the published spec, so that no value is accepted
    /// here that a neighbour would refuse (the two would then compute different pair
    /// gains `g_ij`, and the pair's rows would no longer sum to the pair's row).
    pub own_spec: AgentSpec,
    /// Odometry staleness limit (s), > 0.
    pub stale_timeout_s: f64,
    /// Realtime gathering window (s), >= 0.
    pub gather_timeout_s: f64,
}

/// One ROS 2 parameter of the agent: its name, its value in the settings, and how a new
/// value is written into them (checked by [`Settings::validate`] afterwards). Listing,
/// declaring and setting parameters all go through [`PARAMETERS`], so they cannot
/// disagree.
pub struct Param {
    /// The name `ros2 param list` shows.
    pub name: &'static str,
    /// Its value in `settings`.
    pub get: fn(&Settings) -> ParameterValue,
    /// Writes a new value (the type checked; ranges by [`Settings::validate`]).
    pub set: fn(&mut Settings, &ParameterValue) -> Result<(), String>,
}

fn number(name: &str, v: &ParameterValue) -> Result<f64, String> {
    match v {
        ParameterValue::Double(x) => Ok(*x),
        ParameterValue::Integer(i) => Ok(*i as f64),
        other => Err(format!("{name} must be a number, got {other:?}")),
    }
}

fn choice<C: Choice>(v: &ParameterValue) -> Result<C, String> {
    match v {
        ParameterValue::String(t) => C::parse(t),
        other => Err(format!(
            "{} must be a string ({}), got {other:?}",
            C::WHAT,
            C::names()
        )),
    }
}

/// Every parameter of the agent, in the order `ros2 param list` shows them.
pub const PARAMETERS: &[Param] = &[
    Param {
        name: "alpha",
        get: |s| ParameterValue::Double(s.alpha),
        set: |s, v| {
            s.alpha = number("alpha", v)?;
            Ok(())
        },
    },
    Param {
        name: "c",
        get: |s| ParameterValue::Double(s.c),
        set: |s, v| {
            s.c = number("c", v)?;
            Ok(())
        },
    },
    Param {
        name: "allocation",
        get: |s| ParameterValue::String(s.allocation.to_string()),
        set: |s, v| {
            s.allocation = choice(v)?;
            Ok(())
        },
    },
    Param {
        name: "share_gate",
        get: |s| ParameterValue::Double(s.share_gate),
        set: |s, v| {
            s.share_gate = number("share_gate", v)?;
            Ok(())
        },
    },
    Param {
        name: "sensing_range",
        get: |s| ParameterValue::Double(s.sensing_range.unwrap_or(0.0)),
        set: |s, v| {
            let r = number("sensing_range", v)?;
            s.sensing_range = (r != 0.0).then_some(r);
            Ok(())
        },
    },
    Param {
        name: "split",
        get: |s| ParameterValue::String(s.split.to_string()),
        set: |s, v| {
            s.split = choice(v)?;
            Ok(())
        },
    },
    Param {
        name: "relaxation",
        get: |s| ParameterValue::String(s.relaxation.to_string()),
        set: |s, v| {
            s.relaxation = choice(v)?;
            Ok(())
        },
    },
    Param {
        name: "gamma",
        get: |s| ParameterValue::Double(s.own_spec.gamma),
        set: |s, v| {
            s.own_spec.gamma = number("gamma", v)?;
            Ok(())
        },
    },
    Param {
        name: "stale_timeout",
        get: |s| ParameterValue::Double(s.stale_timeout_s),
        set: |s, v| {
            s.stale_timeout_s = number("stale_timeout", v)?;
            Ok(())
        },
    },
    Param {
        name: "gather_timeout",
        get: |s| ParameterValue::Double(s.gather_timeout_s),
        set: |s, v| {
            s.gather_timeout_s = number("gather_timeout", v)?;
            Ok(())
        },
    },
];

impl Settings {
    /// The method parameters these settings give.
    pub fn method(&self) -> Result<MethodParams, crate::model::SpecError> {
        crate::validate::method(
            &crate::validate::MethodInput {
                alpha: self.alpha,
                c: self.c,
                allocation: self.allocation,
                share_gate: self.share_gate,
                sensing_range: self.sensing_range,
                split: self.split,
                relaxation: self.relaxation,
            },
            &crate::validate::Limits::default(),
        )
    }

    /// The settings with parameter `name` set to `value`, or why not.
    pub fn with(&self, name: &str, value: &ParameterValue) -> Result<Settings, String> {
        let mut s = self.clone();
        if name == "use_sim_time" {
            // ros2-client's own; accepted, nothing of ours changes.
            return Ok(s);
        }
        let param = PARAMETERS
            .iter()
            .find(|p| p.name == name)
            .ok_or_else(|| format!("unknown parameter {name:?}"))?;
        (param.set)(&mut s, value)?;
        s.validate()?;
        Ok(s)
    }

    /// Checks every value's range; names the parameter otherwise.
    pub fn validate(&self) -> Result<(), String> {
        if let Some(r) = self.sensing_range
            && !(r.is_finite() && r > 0.0)
        {
            return Err(format!(
                "sensing_range must be > 0 (or 0 for unlimited), got {r}"
            ));
        }
        self.method().map_err(|e| e.to_string())?;
        let limits = crate::validate::Limits::default();
        crate::validate::spec_within_limits(&self.own_spec, &limits).map_err(|e| e.to_string())?;
        if !(self.stale_timeout_s.is_finite() && self.stale_timeout_s > 0.0) {
            return Err(format!(
                "stale_timeout must be > 0 s, got {}",
                self.stale_timeout_s
            ));
        }
        if !(self.gather_timeout_s.is_finite() && self.gather_timeout_s >= 0.0) {
            return Err(format!(
                "gather_timeout must be >= 0 s, got {}",
                self.gather_timeout_s
            ));
        }
        Ok(())
    }

    /// The parameter declarations of these settings.
    pub fn declarations(&self) -> Vec<(&'static str, ParameterValue)> {
        PARAMETERS.iter().map(|p| (p.name, (p.get)(self))).collect()
    }
}

/// Settings from the scenario and the command line.
pub fn initial_settings(scn: &Scenario, me: usize, args: &AgentArgs) -> Settings {
    Settings {
        alpha: args.alpha.unwrap_or(scn.method.alpha),
        c: args.c.unwrap_or(scn.method.c),
        allocation: args.allocation.unwrap_or(scn.method.allocation),
        share_gate: args.share_gate.unwrap_or(scn.method.share_gate),
        relaxation: args.relaxation.unwrap_or(scn.method.relaxation),
        sensing_range: match args.sensing_range {
            Some(0.0) => None,
            Some(r) => Some(r),
            None => scn.method.sensing_range,
        },
        split: args.split.unwrap_or(scn.method.split),
        own_spec: AgentSpec {
            gamma: args.gamma.unwrap_or(scn.agents[me].spec.gamma),
            ..scn.agents[me].spec.clone()
        },
        stale_timeout_s: args.stale_timeout,
        gather_timeout_s: args.gather_timeout,
    }
}
