//! The agent node: one process per agent (`riskshare-agent --scenario F --name agent_3`).
//!
//! It subscribes to every scenario agent's `odom` and `spec` (and, through the spinner,
//! `/clock` and its parameter services), builds the observation the in-process runner
//! would build (scenario order, ids = scenario index), calls
//! [`crate::controller::act_with`], and publishes `cmd_vel` and `risk`. It never
//! subscribes to another agent's `risk` or `cmd_vel`: the only things that pass between
//! agents are what the method says everyone observes (states and specifications).
//!
//! # When it answers
//! An odometry sample of step `k` (stamp `k dt`) of this agent opens step `k`. The agent
//! answers it exactly once, as soon as
//! - **lockstep**: every scenario agent's odometry of step `k` has arrived (the simulator
//!   publishes them all), so that the observation equals the in-process one;
//! - **realtime**: every *live* agent's odometry of step `k` has arrived (live: its
//!   previous sample is not stale), or `gather_timeout` has passed since its own sample,
//!   whichever comes first; then it decides with the newest sample of each agent.
//!
//! A newer own sample abandons an unanswered older step (the simulator gave up on it).
//!
//! # Specifications
//! A neighbour's specification is the one it publishes on `/<name>/spec` (latched);
//! until that arrives the scenario's is used, since the scenario is the knowledge every
//! process shares. The agent's own published specification is the scenario's, with the
//! `gamma` parameter applied.
//!
//! # Staleness
//! - **Own odometry stale** (no sample for `stale_timeout` s of wall time): the agent
//!   cannot know where it is, so it commands zero and reports `STATUS_STALE`, every
//!   `stale_timeout` until odometry resumes.
//! - **A neighbour's odometry stale** (its newest stamp older than ours by more than
//!   `stale_timeout` s of sim time): it is kept, never dropped, at its last observed
//!   position and velocity, and its noise covariance is raised by `u_max_j^2 I` (see
//!   [`stale_view`]). Dropping it would let us drive into where it was last seen, and
//!   extrapolating its last velocity would compound an unknown error. Raising its
//!   covariance is the one handle the method has on "we do not know what it does": the
//!   pair's CVaR term grows by about `2 k_alpha u_max_j |d|`, so the bound
//!   `b_ij = g h - 2 CVaR` tightens in proportion to the distance and we keep more
//!   clearance; the pair's loss, and so both agents' risks, rise with it. (Our share
//!   `w_ij` moves only as far as the neighbour's *other* pairs raise its risk more than
//!   ours: the method has no separate handle for "it does not cooperate".)
//!
//! # Duplicate names
//! The agent listens on its own `spec` topic; a specification there from another writer
//! with an earlier start stamp means another process already is this agent: this one
//! exits with an error. (The older one logs a warning and carries on.)

use crate::controller::{self, Workspace};
use crate::model::Observed;
use crate::model::{
    AgentObs, AgentSpec, Allocation, Choice, Decision, MethodParams, Relaxation, Split, Vec2,
};
use crate::msgs::{AgentSpecMsg, Odometry, ParameterEvent, RiskStateMsg, Time, TwistStamped};
use crate::ros::convert::{self, OdomState};
use crate::ros::{self, DiscoveryRange, RosContextConfig, TopicKind};
use crate::scenario::Scenario;
use crate::validate::{InputError, RejectCounter};
use anyhow::Context as _;
use ros2_client::{Gid, NodeOptions, ParameterValue, Publisher};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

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
/// (one `odom` and one `spec` per agent). RustDDS 0.15 keeps at most 4096 discovered
/// readers per participant (the resource limits of its SEDP subscription reader); past
/// that, announcements are dropped and some odometry readers are never matched. With 50
/// agent processes that is about 50 x 108 = 5400 readers: the simulator then never sees
/// every agent subscribed. With the scenario's specifications an agent has about 59
/// readers, and 50 agents fit.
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

/// Largest scenario for which `--neighbour-specs auto` subscribes to the spec topics.
pub const AUTO_SPEC_TOPICS_MAX_AGENTS: usize = 32;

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

/// The parameter names, as `ros2 param list` shows them.
pub const PARAMETERS: [&str; 10] = [
    "alpha",
    "c",
    "allocation",
    "share_gate",
    "sensing_range",
    "split",
    "relaxation",
    "gamma",
    "stale_timeout",
    "gather_timeout",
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
        let num = |v: &ParameterValue| match v {
            ParameterValue::Double(x) => Ok(*x),
            ParameterValue::Integer(i) => Ok(*i as f64),
            other => Err(format!("{name} must be a number, got {other:?}")),
        };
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
        match name {
            "alpha" => s.alpha = num(value)?,
            "c" => s.c = num(value)?,
            "gamma" => s.own_spec.gamma = num(value)?,
            "stale_timeout" => s.stale_timeout_s = num(value)?,
            "gather_timeout" => s.gather_timeout_s = num(value)?,
            "sensing_range" => {
                let r = num(value)?;
                s.sensing_range = (r != 0.0).then_some(r);
            }
            "share_gate" => s.share_gate = num(value)?,
            "allocation" => s.allocation = choice(value)?,
            "split" => s.split = choice(value)?,
            "relaxation" => s.relaxation = choice(value)?,
            "use_sim_time" => {}
            other => return Err(format!("unknown parameter {other:?}")),
        }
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
        vec![
            ("alpha", ParameterValue::Double(self.alpha)),
            ("c", ParameterValue::Double(self.c)),
            (
                "allocation",
                ParameterValue::String(self.allocation.to_string()),
            ),
            ("share_gate", ParameterValue::Double(self.share_gate)),
            (
                "sensing_range",
                ParameterValue::Double(self.sensing_range.unwrap_or(0.0)),
            ),
            ("split", ParameterValue::String(self.split.to_string())),
            (
                "relaxation",
                ParameterValue::String(self.relaxation.to_string()),
            ),
            ("gamma", ParameterValue::Double(self.own_spec.gamma)),
            (
                "stale_timeout",
                ParameterValue::Double(self.stale_timeout_s),
            ),
            (
                "gather_timeout",
                ParameterValue::Double(self.gather_timeout_s),
            ),
        ]
    }
}

/// A stale neighbour as the agent observes it: last observed position and velocity,
/// noise covariance raised by `u_max^2 I` (what an unobserved, bound-respecting velocity
/// could add). See the module docs for why.
pub fn stale_view(obs: &AgentObs) -> AgentObs {
    obs.stale()
}

#[derive(Clone, Copy, Debug)]
struct Sample {
    state: OdomState,
    received: Instant,
}

/// The agent's view of the world, and the decision rule, without any DDS: what the
/// node does with each message, testable on its own.
#[derive(Debug)]
pub struct AgentCore {
    scn: Scenario,
    me: usize,
    mode: AgentMode,
    settings: Settings,
    params: MethodParams,
    specs: Vec<AgentSpec>,
    /// The header stamp of the published spec in `specs[j]`, if one replaced the
    /// scenario's (own: the one this agent published last).
    spec_stamps: Vec<Option<u64>>,
    latest: Vec<Option<Sample>>,
    own_step_opened: Option<(u64, Instant)>,
    answered: Option<u64>,
    ws: Workspace,
    /// Which agents' published specifications have arrived (own: always).
    spec_seen: Vec<bool>,
    /// Whether the first decision waits for every neighbour's published spec.
    require_specs: bool,
    /// After this long since the first own sample, the first decision goes ahead with
    /// whoever has been seen (an open-ended crowd); `None`: wait for every agent.
    discovery_grace: Option<Duration>,
    first_own: Option<Instant>,
    /// Whether the first decision has been made (discovery is over for good).
    started: bool,
}

/// What the agent answers for one step.
#[derive(Clone, Debug, PartialEq)]
pub struct Answer {
    /// The stamp (ns) of the observation answered.
    pub stamp_nanos: u64,
    /// The decision.
    pub decision: Decision,
    /// Wall time spent in the decision (us).
    pub solve_time_us: f64,
}

impl AgentCore {
    /// The core of agent `name` of `scn` (already resolved for its trial).
    pub fn new(
        scn: Scenario,
        name: &str,
        mode: AgentMode,
        settings: Settings,
    ) -> anyhow::Result<Self> {
        let me = scn.agent_index(name).with_context(|| {
            let names: Vec<&str> = scn.agents.iter().map(|a| a.name.as_str()).collect();
            format!(
                "no agent {name:?} in scenario {:?} (agents: {})",
                scn.name,
                names.join(", ")
            )
        })?;
        settings.validate().map_err(|e| anyhow::anyhow!(e))?;
        let params = settings.method()?;
        let mut specs: Vec<AgentSpec> = scn.agents.iter().map(|a| a.spec.clone()).collect();
        specs[me] = settings.own_spec.clone();
        let n = scn.agents.len();
        Ok(Self {
            scn,
            me,
            mode,
            settings,
            params,
            specs,
            spec_stamps: vec![None; n],
            latest: vec![None; n],
            own_step_opened: None,
            answered: None,
            ws: Workspace::default(),
            spec_seen: (0..n).map(|j| j == me).collect(),
            require_specs: false,
            discovery_grace: None,
            first_own: None,
            started: false,
        })
    }

    /// What the first decision waits for (docs/ros.md, "Discovery"): besides a current
    /// odometry sample of every scenario agent, with `require_specs` every neighbour's
    /// published spec; with a `grace`, only until that long after the first own sample.
    pub fn set_discovery(&mut self, require_specs: bool, grace: Option<Duration>) {
        self.require_specs = require_specs;
        self.discovery_grace = grace;
    }

    /// Whether the agent may decide at stamp `k`: once it has decided, always; before
    /// that only once every scenario agent has a current (not stale) odometry sample and,
    /// if required, a published spec, or once the discovery grace is over. An agent must
    /// not command motion from an observation that leaves out a neighbour it was never
    /// shown.
    fn discovered(&self, k: u64, now: Instant) -> bool {
        self.started
            || (0..self.latest.len()).all(|j| {
                self.latest[j].is_some()
                    && !self.is_stale(j, k)
                    && (!self.require_specs || self.spec_seen[j])
            })
            || matches!(
                (self.discovery_grace, self.first_own),
                (Some(g), Some(t)) if now.saturating_duration_since(t) >= g
            )
    }

    /// This agent's scenario index.
    pub fn index(&self) -> usize {
        self.me
    }

    /// The scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scn
    }

    /// This agent's own specification (the scenario's, with the `gamma` setting).
    pub fn own_spec(&self) -> &AgentSpec {
        &self.specs[self.me]
    }

    /// The current settings.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// Applies new settings (from a parameter change).
    pub fn set_settings(&mut self, settings: Settings) -> anyhow::Result<()> {
        settings.validate().map_err(|e| anyhow::anyhow!(e))?;
        self.params = settings.method()?;
        self.specs[self.me] = settings.own_spec.clone();
        self.settings = settings;
        Ok(())
    }

    /// A neighbour's published specification (header stamp `stamp` ns) replaces the
    /// scenario's.
    pub fn on_spec(&mut self, idx: usize, spec: AgentSpec, stamp: u64) {
        if idx != self.me && idx < self.specs.len() {
            self.specs[idx] = spec;
            self.spec_stamps[idx] = Some(stamp);
            self.spec_seen[idx] = true;
        }
    }

    /// The header stamp (ns) for publishing the own spec at wall time `wall` (ns): never
    /// earlier than, nor equal to, the previous one, so that a stamp names one version
    /// of the spec. Recorded as the stamp of the own spec in use.
    pub fn own_spec_stamp(&mut self, wall: u64) -> u64 {
        let stamp = match self.spec_stamps[self.me] {
            Some(prev) if wall <= prev => prev + 1,
            _ => wall,
        };
        self.spec_stamps[self.me] = Some(stamp);
        stamp
    }

    /// Takes one odometry sample of agent `idx`; an older sample than the one held is
    /// ignored (DDS may reorder across writers, never within one).
    pub fn on_odom(&mut self, idx: usize, state: OdomState, now: Instant) {
        let Some(slot) = self.latest.get_mut(idx) else {
            return;
        };
        if slot.is_some_and(|s| s.state.stamp_nanos > state.stamp_nanos) {
            return;
        }
        *slot = Some(Sample {
            state,
            received: now,
        });
        if idx == self.me {
            self.first_own.get_or_insert(now);
        }
        if idx == self.me && self.answered.is_none_or(|a| state.stamp_nanos > a) {
            match self.own_step_opened {
                Some((k, _)) if k == state.stamp_nanos => {}
                _ => self.own_step_opened = Some((state.stamp_nanos, now)),
            }
        }
    }

    fn stale_after_nanos(&self) -> u64 {
        (self.settings.stale_timeout_s * 1e9) as u64
    }

    /// Whether agent `j`'s newest sample is stale relative to stamp `k` (sim time).
    fn is_stale(&self, j: usize, k: u64) -> bool {
        match self.latest[j] {
            Some(s) => k.saturating_sub(s.state.stamp_nanos) > self.stale_after_nanos(),
            None => true,
        }
    }

    /// The open step, if it can be answered now; `None` if nothing is open or it still
    /// waits for samples.
    pub fn ready(&self, now: Instant) -> Option<u64> {
        let (k, opened) = self.own_step_opened?;
        if !self.discovered(k, now) {
            return None;
        }
        let all_in = |only_live: bool| {
            (0..self.latest.len()).all(|j| match self.latest[j] {
                Some(s) if s.state.stamp_nanos >= k => true,
                _ => only_live && self.is_stale(j, k),
            })
        };
        match self.mode {
            AgentMode::Lockstep => all_in(false).then_some(k),
            AgentMode::Realtime => {
                let waited = now.duration_since(opened).as_secs_f64();
                (all_in(true) || waited >= self.settings.gather_timeout_s).then_some(k)
            }
        }
    }

    /// When the open step must be answered regardless (realtime), if one is open.
    pub fn deadline(&self) -> Option<Instant> {
        match (self.mode, self.own_step_opened) {
            (AgentMode::Realtime, Some((_, opened))) => {
                Some(opened + Duration::from_secs_f64(self.settings.gather_timeout_s))
            }
            _ => None,
        }
    }

    /// The observation of step `k`: everyone with a sample, scenario order, stale
    /// neighbours through [`stale_view`]; this agent's position in it; and what it holds
    /// besides the state at `k` and the scenario's specs (recorded with the decision).
    pub fn observation(&self, k: u64) -> (Vec<AgentObs>, usize, Observed) {
        let mut obs = Vec::with_capacity(self.latest.len());
        let mut me = 0;
        let mut noted = Observed::default();
        for (j, sample) in self.latest.iter().enumerate() {
            if let Some(stamp) = self.spec_stamps[j]
                && self.specs[j] != self.scn.agents[j].spec
            {
                noted.published_specs.push((j, stamp));
            }
            let Some(s) = sample else {
                noted.unobserved.push(j);
                continue;
            };
            let o = AgentObs {
                id: j,
                position: s.state.position,
                velocity: s.state.velocity,
                spec: self.specs[j].clone(),
            };
            let stale = j != self.me && self.is_stale(j, k);
            if s.state.stamp_nanos != k {
                noted.other_stamps.push((j, s.state.stamp_nanos, stale));
            }
            if j == self.me {
                me = obs.len();
                obs.push(o);
            } else if stale {
                obs.push(stale_view(&o));
            } else {
                obs.push(o);
            }
        }
        (obs, me, noted)
    }

    /// Answers the open step if it is ready (at most once per step).
    pub fn try_answer(&mut self, now: Instant) -> Option<Answer> {
        let k = self.ready(now)?;
        let (obs, me, observed) = self.observation(k);
        let t0 = Instant::now();
        let mut decision = controller::act_with(&self.scn, &self.params, &obs, me, &mut self.ws);
        decision.observed = observed;
        let solve_time_us = t0.elapsed().as_secs_f64() * 1e6;
        self.answered = Some(k);
        self.own_step_opened = None;
        self.started = true;
        Some(Answer {
            stamp_nanos: k,
            decision,
            solve_time_us,
        })
    }

    /// Whether this agent's own odometry is stale at wall time `now`: none yet for
    /// `stale_timeout` since `since`, or the newest is older than that.
    pub fn own_stale(&self, now: Instant, since: Instant) -> bool {
        let limit = Duration::from_secs_f64(self.settings.stale_timeout_s);
        match self.latest[self.me] {
            Some(s) => now.duration_since(s.received) > limit,
            None => now.duration_since(since) > limit,
        }
    }

    /// The stamp a `STATUS_STALE` report (zero command) must carry if one is due at
    /// `now`: the own odometry has gone silent for `stale_timeout`. Never before the first
    /// own sample: a report then could only be stamped 0, and a lockstep simulator would
    /// take it for this agent's answer to step 0 (seen with DDS Security, whose key
    /// exchange delays the first odometry past `stale_timeout`).
    pub fn stale_report_stamp(&self, now: Instant) -> Option<u64> {
        let limit = Duration::from_secs_f64(self.settings.stale_timeout_s);
        self.latest[self.me]
            .filter(|s| now.saturating_duration_since(s.received) > limit)
            .map(|s| s.state.stamp_nanos)
    }

    /// How long (wall time) the own odometry has been silent at `now`; `None` before the
    /// first sample (a simulator that has not started yet is not one that died).
    pub fn own_silence(&self, now: Instant) -> Option<Duration> {
        self.latest[self.me].map(|s| now.saturating_duration_since(s.received))
    }

    /// The newest own stamp (ns), 0 before any.
    pub fn own_stamp(&self) -> u64 {
        self.latest[self.me].map_or(0, |s| s.state.stamp_nanos)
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

/// Loads the scenario as the simulator does: file, `--agents`, trial resolution.
pub fn load_scenario(
    path: &std::path::Path,
    agents: Option<usize>,
    seed: Option<u64>,
) -> anyhow::Result<(Scenario, u64)> {
    let base = Scenario::from_file(path).map_err(|e| crate::cli::bad(e.to_string()))?;
    let base = match agents {
        Some(n) => base
            .with_agents(n)
            .map_err(|e| crate::cli::bad(e.to_string()))?,
        None => base,
    };
    let seed = seed.unwrap_or(base.seed);
    Ok((base.for_trial(seed), seed))
}

enum Event {
    Odom(usize, Box<Odometry>),
    Spec(usize, AgentSpecMsg, Gid),
    BadSample(String),
}

/// Resolves on SIGINT or SIGTERM.
async fn signal_received() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

/// Watches for SIGINT/SIGTERM on a runtime task: the returned future resolves on the
/// first signal. Should the process not have finished `grace` later (a stuck DDS
/// call), it exits with status 1 rather than ignore the request.
pub fn shutdown_signal_with_grace(grace: Duration) -> impl std::future::Future<Output = ()> {
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    tokio::spawn(async move {
        signal_received().await;
        let _ = tx.send(());
        tokio::time::sleep(grace).await;
        eprintln!("shutdown did not finish within {grace:?}; exiting");
        std::process::exit(1);
    });
    async move {
        let _ = rx.await;
    }
}

/// [`shutdown_signal_with_grace`] with 5 s of grace.
pub fn shutdown_signal() -> impl std::future::Future<Output = ()> {
    shutdown_signal_with_grace(Duration::from_secs(5))
}

fn wall_time() -> Time {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    Time::from_nanos(now.as_nanos() as u64)
}

/// Runs the agent node until SIGINT/SIGTERM (Ok) or a fatal error.
pub async fn run_agent(args: AgentArgs) -> anyhow::Result<()> {
    let (scn, _seed) = load_scenario(&args.scenario, args.agents, args.seed)?;
    let me = scn.agent_index(&args.name).ok_or_else(|| {
        let names: Vec<&str> = scn.agents.iter().map(|a| a.name.as_str()).collect();
        crate::cli::bad(format!(
            "no agent {:?} in scenario {:?} (agents: {})",
            args.name,
            scn.name,
            names.join(", ")
        ))
    })?;
    let names: Vec<String> = scn.agents.iter().map(|a| a.name.clone()).collect();
    for n in &names {
        ros::topic_ros_name(n, TopicKind::Odom)?;
    }
    let settings = initial_settings(&scn, me, &args);
    settings
        .validate()
        .map_err(|e| crate::cli::bad(format!("bad option: {e}")))?;
    if !(args.exit_after_stale.is_finite() && args.exit_after_stale >= 0.0) {
        anyhow::bail!(
            "bad option: --exit-after-stale must be >= 0 s (0 = never), got {}",
            args.exit_after_stale
        );
    }
    let exit_after_stale =
        (args.exit_after_stale > 0.0).then(|| Duration::from_secs_f64(args.exit_after_stale));
    let mut core = AgentCore::new(scn.clone(), &args.name, args.mode, settings.clone())?;
    let grace = match args.discovery_grace {
        None => None,
        Some(g) if g.is_finite() && g >= 0.0 => Some(Duration::from_secs_f64(g)),
        Some(g) => {
            return Err(crate::cli::bad(format!(
                "--discovery-grace must be >= 0 s, got {g}"
            )));
        }
    };
    // Lockstep does not wait for the specs: the simulator's step timeout would turn the
    // wait into a missed step (a zero command the in-process run never sees), e.g. under
    // DDS Security, whose key exchange delays the spec topics past it; until a spec
    // arrives the agent uses the scenario's, which every process of a lockstep run shares.
    let wait_for_specs =
        args.mode == AgentMode::Realtime && args.neighbour_specs.use_topics(names.len());
    core.set_discovery(wait_for_specs, grace);

    let mut cfg = RosContextConfig::from_env(args.discovery)?;
    if let Some(keystore) = &args.keystore {
        cfg.enclave = Some(ros::context::enclave_dir(keystore, &args.name)?);
    }
    let context = ros::make_context(&cfg, names.len() + 1)?;

    // Parameters: validated by `Settings::with`; accepted changes land in `pending`.
    let shared = Arc::new(Mutex::new(settings.clone()));
    let pending: Arc<Mutex<Option<Settings>>> = Arc::new(Mutex::new(None));
    let mut options = NodeOptions::new()
        .enable_rosout(true)
        .start_parameter_services(true);
    for (name, value) in settings.declarations() {
        options = options.declare_parameter(name, value);
    }
    let validator_view = Arc::clone(&shared);
    let action_view = Arc::clone(&shared);
    let action_pending = Arc::clone(&pending);
    options = options
        .parameter_validator(Box::new(move |name, value| {
            let cur = validator_view
                .lock()
                .map_err(|_| "settings lock poisoned".to_string())?;
            cur.with(name, value).map(|_| ())
        }))
        .parameter_set_action(Box::new(move |name, value| {
            let mut cur = action_view
                .lock()
                .map_err(|_| "settings lock poisoned".to_string())?;
            let next = cur.with(name, value)?;
            if next != *cur {
                *cur = next.clone();
                if let Ok(mut p) = action_pending.lock() {
                    *p = Some(next);
                }
            }
            Ok(())
        }));
    let mut node = context
        .new_node(ros::node_name(&args.name)?, options)
        .map_err(|e| anyhow::anyhow!("cannot create node {}: {e:?}", args.name))?;
    let spinner = ros::start_spinner(&mut node).await?;

    let (tx, mut rx) = mpsc::unbounded_channel::<Event>();
    let mut tasks = Vec::new();
    // Lockstep must not lose a sample; in realtime a lost one is superseded 1/rate s
    // later, and best effort spares the simulator an acknowledgement per agent per
    // agent per step (the ROS 2 sensor-data convention for odometry).
    let odom_qos = match args.mode {
        AgentMode::Lockstep => TopicKind::Odom.qos(),
        AgentMode::Realtime => TopicKind::Odom.qos().reliability_best_effort(),
    };
    let spec_topics = args.neighbour_specs.use_topics(names.len());
    if !spec_topics {
        tracing::info!(
            agents = names.len(),
            "neighbours' specifications from the scenario (--neighbour-specs)"
        );
    }
    for (j, n) in names.iter().enumerate() {
        let sub =
            ros::subscribe_retrying::<Odometry>(&mut node, n, TopicKind::Odom, odom_qos.clone())
                .await?;
        tasks.push(ros::forward(
            sub,
            tx.clone(),
            move |m, _| Event::Odom(j, Box::new(m)),
            Event::BadSample,
        ));
        if !spec_topics && j != me {
            continue;
        }
        let sub = ros::subscribe_retrying::<AgentSpecMsg>(
            &mut node,
            n,
            TopicKind::Spec,
            TopicKind::Spec.qos(),
        )
        .await?;
        tasks.push(ros::forward(
            sub,
            tx.clone(),
            move |m, info| Event::Spec(j, m, info.publisher_gid()),
            Event::BadSample,
        ));
    }
    drop(tx);

    let me_name = args.name.clone();
    let spec_pub: Publisher<AgentSpecMsg> =
        ros::create_publisher(&mut node, &me_name, TopicKind::Spec)?;
    let cmd_pub: Publisher<TwistStamped> =
        ros::create_publisher(&mut node, &me_name, TopicKind::CmdVel)?;
    let risk_pub: Publisher<RiskStateMsg> =
        ros::create_publisher(&mut node, &me_name, TopicKind::Risk)?;
    // The effective settings at start, as rclcpp announces declared parameters: one
    // `/parameter_events` message with every parameter in `new_parameters`, kept by a
    // transient-local writer so that a recorder that joins later still gets it (the
    // changes go out on the node's own volatile writer, as ros2-client publishes them).
    let start_events: Publisher<ParameterEvent> = {
        let topic = ros::create_topic(&node, "", TopicKind::ParameterEvents)?;
        let qos = TopicKind::ParameterEvents
            .qos()
            .durability(ros2_client::qos::Durability::TransientLocal);
        node.create_publisher(&topic, Some(qos))
            .map_err(|e| anyhow::anyhow!("cannot create the /parameter_events writer: {e:?}"))?
    };
    let start_event = ParameterEvent {
        stamp: wall_time(),
        node: format!("/{me_name}"),
        new_parameters: core
            .settings()
            .declarations()
            .iter()
            .map(|(name, value)| convert::parameter(name, value))
            .collect(),
        ..ParameterEvent::default()
    };
    if let Err(e) = start_events.publish(start_event) {
        tracing::warn!("cannot publish the start-up parameter event: {e:?}");
    }

    let started = wall_time();
    // Each publication of the own spec carries a stamp of its own (the first: the start
    // time, which also tells a duplicate process which of the two came first), so that
    // a decision can name the version it used.
    let publish_spec = |core: &mut AgentCore, wall: Time| -> anyhow::Result<()> {
        let stamp = core.own_spec_stamp(wall.to_nanos());
        spec_pub
            .publish(convert::spec_msg(&me_name, stamp, core.own_spec()))
            .map_err(|e| anyhow::anyhow!("cannot publish spec: {e:?}"))
    };
    publish_spec(&mut core, started)?;
    let own_spec_gid = spec_pub.gid();
    ros2_client::rosout!(
        node,
        ros2_client::log::LogLevel::Info,
        "agent {} (index {}) up in {:?} mode, {} agents, allocation {}",
        me_name,
        me,
        args.mode,
        names.len(),
        core.settings().allocation
    );
    tracing::info!(agent = %me_name, index = me, mode = ?args.mode, "agent up");

    let mut rejects = RejectCounter::new(REJECT_WARN_PERIOD);
    let mut last_stale_report: Option<Instant> = None;
    let shutdown = shutdown_signal();
    tokio::pin!(shutdown);
    let mut answers: u64 = 0;
    let outcome: anyhow::Result<()> = loop {
        let stale_every = Duration::from_secs_f64(core.settings().stale_timeout_s);
        let now = Instant::now();
        let tick = core
            .deadline()
            .unwrap_or(now + stale_every)
            .min(now + stale_every);
        tokio::select! {
            _ = &mut shutdown => break Ok(()),
            ev = rx.recv() => match ev {
                None => break Err(anyhow::anyhow!("all subscriptions closed")),
                Some(Event::Odom(j, msg)) => match convert::odom_state(&msg) {
                    Ok(st) => core.on_odom(j, st, Instant::now()),
                    // Refused and counted; the agent keeps its last good sample of j
                    // (and stops when its own goes stale).
                    Err(e) => warn_rejected(&node, &mut rejects, &format!("/{}/odom", names[j]), &e),
                },
                Some(Event::Spec(j, msg, gid)) => {
                    if j == me {
                        if gid != own_spec_gid {
                            let theirs = msg.header.stamp.to_nanos();
                            let mine = started.to_nanos();
                            if theirs < mine || (theirs == mine && gid < own_spec_gid) {
                                break Err(anyhow::anyhow!(
                                    "another process already runs agent {me_name:?} (its spec was \
                                     published first); refusing to run a duplicate"
                                ));
                            }
                            tracing::warn!("a second process claims to be {me_name}; it started later and should exit");
                        }
                    } else if msg.name != names[j] {
                        tracing::warn!("spec on {}'s topic names {:?}; ignored", names[j], msg.name);
                    } else {
                        match convert::spec_from_msg(&msg) {
                            Ok(spec) => core.on_spec(j, spec, msg.header.stamp.to_nanos()),
                            Err(e) => warn_rejected(&node, &mut rejects, &format!("/{}/spec", names[j]), &e),
                        }
                    }
                }
                Some(Event::BadSample(e)) => tracing::warn!("undecodable sample: {e}"),
            },
            _ = tokio::time::sleep_until(tokio::time::Instant::from_std(tick)) => {}
        }
        let next = pending.lock().ok().and_then(|mut p| p.take());
        if let Some(next) = next {
            let gamma_changed = next.own_spec != core.settings().own_spec;
            match core.set_settings(next) {
                Ok(()) => {
                    tracing::info!(settings = ?core.settings(), "parameters changed");
                    if gamma_changed && let Err(e) = publish_spec(&mut core, wall_time()) {
                        break Err(e);
                    }
                }
                Err(e) => tracing::warn!("parameter change refused: {e:#}"),
            }
        }
        let now = Instant::now();
        if let Some(ans) = core.try_answer(now) {
            // The command first: it is what the simulator waits for.
            if let Err(e) = cmd_pub.publish(convert::command(ans.stamp_nanos, ans.decision.command))
            {
                tracing::warn!("cannot publish cmd_vel: {e:?}");
            }
            let risk = convert::risk_state(
                &me_name,
                ans.stamp_nanos,
                &ans.decision,
                &names,
                ans.solve_time_us,
            );
            if let Err(e) = risk_pub.publish(risk) {
                tracing::warn!("cannot publish risk: {e:?}");
            }
            answers += 1;
            last_stale_report = None;
        } else if let Some(stamp) = core.stale_report_stamp(now)
            && last_stale_report.is_none_or(|t| now.duration_since(t) >= stale_every)
        {
            // Own odometry stale: stop, and say so.
            let stop = Decision::stop(Vec2::zeros(), core.settings().method().ok());
            let _ = risk_pub.publish(convert::risk_state(&me_name, stamp, &stop, &names, 0.0));
            let _ = cmd_pub.publish(convert::command(stamp, Vec2::zeros()));
            if last_stale_report.is_none() && answers > 0 {
                tracing::warn!("own odometry stale: commanding zero");
            }
            last_stale_report = Some(now);
            if let Some(limit) = exit_after_stale
                && core.own_silence(now).is_some_and(|q| q >= limit)
            {
                tracing::warn!(
                    agent = %me_name,
                    "no odometry for {:.1} s: the simulator is gone; exiting",
                    limit.as_secs_f64()
                );
                break Ok(());
            }
        }
    };
    tracing::info!(agent = %me_name, answers, "agent shutting down");
    ros::stop_tasks(tasks).await;
    // Endpoints before the node, the node before the participant.
    drop((cmd_pub, risk_pub, spec_pub, start_events));
    ros::close_node(node, spinner, context).await;
    outcome
}

/// At most one warning per topic per this period about refused messages.
pub const REJECT_WARN_PERIOD: Duration = Duration::from_secs(5);

/// Counts a refused message and, at most once per [`REJECT_WARN_PERIOD`] per topic,
/// says so on `/rosout` and stderr.
fn warn_rejected(
    node: &ros2_client::Node,
    rejects: &mut RejectCounter,
    topic: &str,
    e: &InputError,
) {
    if let Some(line) = rejects.reject(topic, e, Instant::now()) {
        ros2_client::rosout!(*node, ros2_client::log::LogLevel::Warn, "{}", line);
        tracing::warn!("{line}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::risk;

    fn scn() -> Scenario {
        let text = r#"
name = "t3"
dt = 0.1
duration_s = 10.0
[method]
alpha = 0.95
c = 1.0
[defaults]
radius = 0.4
gamma = 1.0
u_max = 1.0
noise_mean = [0.0, 0.0]
noise_cov = [[1e-4, 0.0], [0.0, 1e-4]]
goal_tolerance = 0.05
[swap]
agents = 3
circle_radius = 2.0
"#;
        Scenario::from_toml_str(text, "test").unwrap()
    }

    /// The core of agent `k` of `s` with the test settings.
    fn core_of(s: &Scenario, k: usize, mode: AgentMode) -> AgentCore {
        AgentCore::new(s.clone(), &s.agents[k].name, mode, settings(s)).unwrap()
    }

    fn settings(s: &Scenario) -> Settings {
        Settings {
            alpha: s.method.alpha,
            c: s.method.c,
            allocation: s.method.allocation,
            share_gate: s.method.share_gate,
            sensing_range: None,
            split: s.method.split,
            relaxation: s.method.relaxation,
            own_spec: s.agents[0].spec.clone(),
            stale_timeout_s: 0.5,
            gather_timeout_s: 0.005,
        }
    }

    fn st(k: u64, dt: f64, p: Vec2) -> OdomState {
        OdomState {
            stamp_nanos: crate::world::stamp_nanos(k, dt),
            position: p,
            velocity: Vec2::zeros(),
        }
    }

    #[test]
    fn lockstep_answers_once_all_agents_of_the_step_are_in_and_equals_the_in_process_decision() {
        let s = scn();
        let world = crate::world::World::new(&s, 1);
        let obs = world.observation();
        let mut core = core_of(&s, 1, AgentMode::Lockstep);
        let t = Instant::now();
        core.on_odom(1, st(0, s.dt, obs[1].position), t);
        assert!(
            core.try_answer(t).is_none(),
            "answered before the others' odometry"
        );
        core.on_odom(0, st(0, s.dt, obs[0].position), t);
        assert!(
            core.try_answer(t + Duration::from_secs(5)).is_none(),
            "lockstep must not time out"
        );
        core.on_odom(2, st(0, s.dt, obs[2].position), t);
        let ans = core.try_answer(t).expect("all in");
        let expected = controller::act(&s, &s.method, &obs, 1);
        assert_eq!(ans.decision, expected);
        assert_eq!(ans.stamp_nanos, 0);
        assert!(core.try_answer(t).is_none(), "a step is answered only once");
    }

    #[test]
    fn a_newer_own_sample_abandons_the_unanswered_step() {
        let s = scn();
        let mut core = core_of(&s, 0, AgentMode::Lockstep);
        let t = Instant::now();
        core.on_odom(0, st(0, s.dt, Vec2::new(1.0, 0.0)), t);
        core.on_odom(0, st(1, s.dt, Vec2::new(1.0, 0.0)), t);
        core.on_odom(1, st(1, s.dt, Vec2::new(-1.0, 1.0)), t);
        core.on_odom(2, st(1, s.dt, Vec2::new(-1.0, -1.0)), t);
        let ans = core.try_answer(t).expect("step 1 complete");
        assert_eq!(ans.stamp_nanos, crate::world::stamp_nanos(1, s.dt));
    }

    #[test]
    fn realtime_answers_after_the_gather_timeout_without_a_missing_neighbour() {
        let s = scn();
        let mut core = core_of(&s, 0, AgentMode::Realtime);
        let t = Instant::now();
        for j in 0..3 {
            core.on_odom(j, st(0, s.dt, Vec2::new(j as f64, 0.0)), t);
        }
        assert!(
            core.try_answer(t).is_some(),
            "all live agents in: answer at once"
        );
        core.on_odom(0, st(1, s.dt, Vec2::new(0.0, 0.0)), t);
        core.on_odom(1, st(1, s.dt, Vec2::new(1.0, 0.0)), t);
        assert!(
            core.try_answer(t).is_none(),
            "agent 2 is live and not yet in"
        );
        let ans = core
            .try_answer(t + Duration::from_millis(10))
            .expect("gather timeout passed");
        assert_eq!(
            ans.decision.neighbours.len(),
            2,
            "agent 2 kept with its last sample"
        );
    }

    /// Realtime step 0 used to be answered after the gather timeout with whoever had been
    /// heard from (agent_k saw only agents 0..k-1). Before its first decision an agent now
    /// waits for a current odometry sample of every agent (and, with spec topics, every
    /// spec), or for the discovery grace of an open-ended crowd.
    #[test]
    fn realtime_step_0_waits_for_every_neighbour_and_its_spec_or_the_grace() {
        let s = scn();
        let make = |grace: Option<Duration>| {
            let mut core = core_of(&s, 0, AgentMode::Realtime);
            core.set_discovery(true, grace);
            core
        };
        let t = Instant::now();
        let late = t + Duration::from_secs(1);
        let mut core = make(None);
        for j in 0..2 {
            core.on_odom(j, st(0, s.dt, Vec2::new(j as f64, 0.0)), t);
        }
        core.on_spec(1, s.agents[1].spec.clone(), 0);
        assert!(
            core.try_answer(late).is_none(),
            "agent 2 never seen: no decision, however long the gather timeout has passed"
        );
        core.on_odom(2, st(0, s.dt, Vec2::new(2.0, 0.0)), late);
        assert!(core.try_answer(late).is_none(), "agent 2's spec not yet in");
        core.on_spec(2, s.agents[2].spec.clone(), 0);
        let ans = core.try_answer(late).expect("everyone seen");
        assert_eq!(ans.decision.neighbours.len(), 2);
        // An open-ended crowd: after the grace, go ahead with whoever was seen.
        let mut open = make(Some(Duration::from_millis(500)));
        open.on_odom(0, st(0, s.dt, Vec2::zeros()), t);
        open.on_odom(1, st(0, s.dt, Vec2::new(1.0, 0.0)), t);
        assert!(open.try_answer(t + Duration::from_millis(100)).is_none());
        assert!(open.try_answer(t + Duration::from_millis(600)).is_some());
    }

    #[test]
    fn own_odometry_goes_stale_after_the_timeout() {
        let s = scn();
        let mut core = core_of(&s, 0, AgentMode::Realtime);
        let t = Instant::now();
        assert!(!core.own_stale(t, t));
        assert!(
            core.own_stale(t + Duration::from_millis(600), t),
            "never received"
        );
        core.on_odom(
            0,
            st(0, s.dt, Vec2::zeros()),
            t + Duration::from_millis(600),
        );
        assert!(!core.own_stale(t + Duration::from_millis(700), t));
        assert!(core.own_stale(t + Duration::from_millis(1200), t));
    }

    #[test]
    fn odometry_older_than_the_held_sample_is_ignored_for_neighbours_and_self() {
        let s = scn();
        let mut core = core_of(&s, 0, AgentMode::Lockstep);
        let t = Instant::now();
        for j in 0..3 {
            core.on_odom(j, st(5, s.dt, Vec2::new(j as f64, 0.0)), t);
        }
        let ans = core.try_answer(t).expect("step 5 complete");
        assert_eq!(ans.stamp_nanos, crate::world::stamp_nanos(5, s.dt));
        // Sim time jumps back: a neighbour's and our own step-3 samples arrive.
        core.on_odom(1, st(3, s.dt, Vec2::new(9.0, 9.0)), t);
        core.on_odom(0, st(3, s.dt, Vec2::new(7.0, 7.0)), t);
        assert!(
            core.try_answer(t).is_none(),
            "an older own sample must not open a step"
        );
        assert_eq!(core.own_stamp(), crate::world::stamp_nanos(5, s.dt));
        let (obs, _, _) = core.observation(crate::world::stamp_nanos(5, s.dt));
        assert_eq!(
            obs[0].position,
            Vec2::new(0.0, 0.0),
            "own position rolled back"
        );
        assert_eq!(
            obs[1].position,
            Vec2::new(1.0, 0.0),
            "neighbour rolled back"
        );
        // A repeat of the answered step does not make it answer twice either.
        core.on_odom(0, st(5, s.dt, Vec2::new(0.0, 0.0)), t);
        assert!(core.try_answer(t).is_none(), "step 5 answered twice");
        // Time moving forward again is taken.
        for j in 0..3 {
            core.on_odom(j, st(6, s.dt, Vec2::new(j as f64, 1.0)), t);
        }
        assert_eq!(
            core.try_answer(t).map(|a| a.stamp_nanos),
            Some(crate::world::stamp_nanos(6, s.dt))
        );
    }

    #[test]
    fn no_stale_report_before_the_first_own_odometry_then_one_with_its_stamp() {
        let s = scn();
        let mut core = core_of(&s, 0, AgentMode::Lockstep);
        let t = Instant::now();
        assert_eq!(
            core.stale_report_stamp(t + Duration::from_secs(5)),
            None,
            "a report stamped 0 would answer step 0 of a lockstep run"
        );
        core.on_odom(0, st(7, s.dt, Vec2::zeros()), t);
        assert_eq!(
            core.stale_report_stamp(t + Duration::from_millis(100)),
            None
        );
        assert_eq!(
            core.stale_report_stamp(t + Duration::from_secs(1)),
            Some(crate::world::stamp_nanos(7, s.dt))
        );
    }

    #[test]
    fn own_silence_counts_only_after_the_first_sample() {
        let s = scn();
        let mut core = core_of(&s, 0, AgentMode::Realtime);
        let t = Instant::now();
        assert_eq!(
            core.own_silence(t + Duration::from_secs(60)),
            None,
            "a simulator that never started is not one that died"
        );
        core.on_odom(1, st(0, s.dt, Vec2::zeros()), t);
        assert_eq!(
            core.own_silence(t),
            None,
            "a neighbour's sample is not ours"
        );
        core.on_odom(0, st(0, s.dt, Vec2::zeros()), t);
        assert_eq!(
            core.own_silence(t + Duration::from_secs(3)),
            Some(Duration::from_secs(3))
        );
    }

    #[test]
    fn a_stale_neighbour_is_kept_where_last_seen_with_a_tighter_bound_and_higher_risk() {
        let s = scn();
        let mut core = core_of(&s, 0, AgentMode::Realtime);
        let t = Instant::now();
        let p0 = Vec2::new(0.0, 0.0);
        let p1 = Vec2::new(1.5, 0.0);
        core.on_odom(1, st(0, s.dt, p1), t);
        core.on_odom(2, st(0, s.dt, Vec2::new(-10.0, 10.0)), t);
        // 10 steps later (1 s > stale_timeout) only agents 0 and 2 are fresh.
        core.on_odom(0, st(10, s.dt, p0), t);
        core.on_odom(2, st(10, s.dt, Vec2::new(-10.0, 10.0)), t);
        let k = crate::world::stamp_nanos(10, s.dt);
        let (obs, me, _) = core.observation(k);
        assert_eq!(obs.len(), 3, "the stale neighbour is not dropped");
        assert_eq!(obs[1].position, p1, "kept at its last observed position");
        assert_eq!(obs[2].spec, s.agents[2].spec, "fresh neighbours untouched");
        let params = core.settings().method().unwrap();
        let mut fresh = obs.clone();
        fresh[1].spec = s.agents[1].spec.clone();
        let t_fresh = risk::pair_terms(&fresh[me], &fresh[1], &params);
        let t_stale = risk::pair_terms(&obs[me], &obs[1], &params);
        assert!(
            t_stale.bound < t_fresh.bound,
            "bound not tighter: {} >= {}",
            t_stale.bound,
            t_fresh.bound
        );
        assert!(t_stale.loss > t_fresh.loss, "risk not higher");
        // and the decision keeps more distance from it than from a fresh one
        let d_stale = controller::decide(&obs, me, Vec2::new(1.0, 0.0), &params);
        let d_fresh = controller::decide(&fresh, me, Vec2::new(1.0, 0.0), &params);
        assert!(
            d_stale.command.x < d_fresh.command.x,
            "{:?} vs {:?}",
            d_stale.command,
            d_fresh.command
        );
    }

    #[test]
    fn neighbour_specs_auto_switches_to_the_scenario_above_the_limit() {
        assert!(NeighbourSpecs::Auto.use_topics(6));
        assert!(NeighbourSpecs::Auto.use_topics(AUTO_SPEC_TOPICS_MAX_AGENTS));
        assert!(!NeighbourSpecs::Auto.use_topics(AUTO_SPEC_TOPICS_MAX_AGENTS + 1));
        assert!(NeighbourSpecs::Topics.use_topics(100));
        assert!(!NeighbourSpecs::Scenario.use_topics(2));
    }

    #[test]
    fn parameters_are_validated_by_name() {
        let s = scn();
        let base = settings(&s);
        assert_eq!(
            base.with("alpha", &ParameterValue::Double(0.99))
                .unwrap()
                .alpha,
            0.99
        );
        assert!(base.with("alpha", &ParameterValue::Double(1.5)).is_err());
        assert!(base.with("c", &ParameterValue::Double(-1.0)).is_err());
        assert!(base.with("gamma", &ParameterValue::Double(0.0)).is_err());
        // What a neighbour would refuse in the published spec is refused here too (the
        // pair would otherwise use two different gains), and so is a `c` no scenario may
        // have.
        let err = base
            .with("gamma", &ParameterValue::Double(1e9))
            .unwrap_err();
        assert!(err.contains("gamma"), "{err}");
        let err = base.with("c", &ParameterValue::Double(1e300)).unwrap_err();
        assert!(err.contains("c must be at most"), "{err}");
        assert!(
            base.with("share_gate", &ParameterValue::Double(0.0))
                .is_err()
        );
        assert_eq!(
            base.with("relaxation", &ParameterValue::String("uniform".into()))
                .unwrap()
                .relaxation,
            Relaxation::Uniform
        );
        let err = base
            .with("allocation", &ParameterValue::String("risk".into()))
            .unwrap_err();
        assert!(err.contains("gated") && err.contains("paper"), "{err}");
        assert!(
            base.with("allocation", &ParameterValue::String("both".into()))
                .is_err()
        );
        assert_eq!(
            base.with("allocation", &ParameterValue::String("equal".into()))
                .unwrap()
                .allocation,
            Allocation::Equal
        );
        assert_eq!(
            base.with("sensing_range", &ParameterValue::Double(0.0))
                .unwrap()
                .sensing_range,
            None
        );
        assert_eq!(
            base.with("sensing_range", &ParameterValue::Integer(3))
                .unwrap()
                .sensing_range,
            Some(3.0)
        );
        let err = base
            .with("alpha", &ParameterValue::String("x".into()))
            .unwrap_err();
        assert!(err.contains("alpha"), "{err}");
        assert!(base.with("nonsense", &ParameterValue::Double(1.0)).is_err());
        let declared: Vec<&str> = base.declarations().iter().map(|(n, _)| *n).collect();
        assert_eq!(declared, PARAMETERS.to_vec());
    }

    #[test]
    fn the_gamma_parameter_changes_the_own_spec_only() {
        let s = scn();
        let mut core = core_of(&s, 0, AgentMode::Lockstep);
        let next = core
            .settings()
            .with("gamma", &ParameterValue::Double(2.0))
            .unwrap();
        core.set_settings(next).unwrap();
        assert_eq!(core.own_spec().gamma, 2.0);
        let (obs, _, _) = {
            let t = Instant::now();
            for j in 0..3 {
                core.on_odom(j, st(0, s.dt, Vec2::new(j as f64, 0.0)), t);
            }
            core.observation(0)
        };
        assert_eq!(obs[0].spec.gamma, 2.0);
        assert_eq!(obs[1].spec.gamma, 1.0);
    }

    #[test]
    fn unknown_agent_name_is_refused_with_the_scenario_names() {
        let s = scn();
        let err =
            AgentCore::new(s.clone(), "agent_9", AgentMode::Lockstep, settings(&s)).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("agent_9") && msg.contains(&s.agents[0].name),
            "{msg}"
        );
    }
}
