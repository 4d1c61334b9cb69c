//! The simulator node (`riskshare-sim`): steps [`crate::world::World`], publishes every
//! agent's odometry and `/clock`, applies the agents' `cmd_vel`, and scores the run with
//! the same [`MetricsAccumulator`] as the in-process runner.
//!
//! - **lockstep**: publish the state of step `k` (stamp `k dt`), wait for the `cmd_vel`
//!   and `risk` stamped `k` from every live agent (timeout: zero command, a counted
//!   miss; an agent that misses 3 steps in a row is not waited for until it answers
//!   again), integrate, repeat until [`World::done`]. The states equal the in-process
//!   run's at every step, because every agent decides from the same observation with the
//!   same function, and f64 survive CDR unchanged.
//! - **realtime**: one step per `1/rate` s of wall time; the newest command of each
//!   agent is held, and zeroed once older than `cmd_timeout`.
//!
//! Before step 0 it waits until every required agent is discovered (its `spec`
//! received, and its readers and writers matched), or fails with the missing names.
//! At the end it prints the `RunSummary` JSON (as `riskshare run`) on stdout.
//!
//! Besides odometry and `/clock` it publishes its own view of every step:
//! `/<agent>/cmd_vel_applied` (the command integrated) and `/diagnostics` (answered,
//! held, missed, clamped, risk scored). With `--out` it records a live bag: those, and
//! every message the agents published as it arrived (specs, commands, `RiskState`s,
//! `/parameter_events`), so that `riskshare report` recomputes the summary and every
//! decision from the bag alone.

use crate::bag::BagWriter;
use crate::cli::bad;
use crate::episode::Episode;
use crate::metrics::RunSummary;
use crate::model::{Decision, Vec2};
use crate::msgs::{
    AgentSpecMsg, Clock, DiagnosticArray, DiagnosticStatus, KeyValue, Odometry, ParameterEvent,
    RiskStateMsg, Time, TwistStamped,
};
use crate::ros::agent::{load_scenario, shutdown_signal};
use crate::ros::convert;
use crate::ros::{self, DiscoveryRange, RosContextConfig, TopicKind};
use crate::runner::{ControllerKind, StepRecord, StepSink};
use crate::scenario::Scenario;
use crate::world::World;
use anyhow::{Context as _, bail};
use ros2_client::{Gid, Node, NodeOptions, Publisher};
use serde::Serialize;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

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
    /// Seconds to wait for the agents before step 0.
    #[arg(long, default_value_t = 30.0)]
    pub discovery_timeout: f64,
    /// Agents to wait for before step 0: `all`, `none`, or a comma-separated list.
    #[arg(long, default_value = "all")]
    pub wait_agents: String,
    /// DDS discovery range (default: loopback, or ROS_AUTOMATIC_DISCOVERY_RANGE).
    #[arg(long, value_enum)]
    pub discovery: Option<DiscoveryRange>,
    /// DDS Security keystore (`launch_scripts/make_keystore.sh`); this node uses
    /// `KEYSTORE/enclaves/<node name>`. Off by default; needs `--features security`.
    #[arg(long)]
    pub keystore: Option<PathBuf>,
}

/// Run statistics (`--stats`).
#[derive(Clone, Debug, Default, Serialize, serde::Deserialize)]
pub struct SimStats {
    /// `lockstep` or `realtime`.
    pub mode: String,
    /// Number of agents.
    pub agents: usize,
    /// Steps integrated.
    pub steps: u64,
    /// Wall time from step 0 to the end (s).
    pub wall_s: f64,
    /// Steps per wall-clock second.
    pub steps_per_s: f64,
    /// Commands that did not arrive in time (agent-steps).
    pub misses: u64,
    /// `misses / (steps * agents)`: the fraction of agent-steps whose command did not
    /// arrive in time (lockstep: within `--step-timeout`; realtime: before the tick).
    pub late_fraction: f64,
    /// The longest run of consecutive steps one agent missed (steps).
    pub max_consecutive_misses: u32,
    /// The largest wall-clock gap between two consecutive commands of one agent (ms).
    pub max_command_gap_ms: f64,
    /// The largest wall-clock interval between two consecutive step publications (ms):
    /// in realtime, how far the simulator itself fell behind its rate.
    pub max_step_interval_ms: f64,
    /// `cmd_vel` and `risk` samples ignored for their stamp: newer than the current step
    /// (a clock running ahead) or older than the one already held (out of order).
    pub rejected_stamps: u64,
    /// `cmd_vel` samples refused for their content (non-finite velocity).
    pub rejected_commands: u64,
    /// `cmd_vel` samples outside the agent's box, applied clamped into it.
    pub clamped_commands: u64,
    /// Realtime: how many applied commands answered the current step (index 0), the
    /// one before (1), two before (2), or older (3): a late command is held and applied
    /// one step later rather than lost.
    pub applied_command_age_steps: Vec<u64>,
    /// Realtime: agent-steps integrated with a zero command (none yet, or expired after
    /// `--cmd-timeout`), among discovered agents.
    pub zero_commands: u64,
    /// Agent-steps whose command answered the step but whose `RiskState` of that stamp
    /// had not arrived when the step was integrated (recorded without diagnostics).
    /// Always 0 in lockstep, which waits for both; in realtime the simulator reads the
    /// answers best effort, and this counts what that lost or delayed.
    pub missing_risk: u64,
    /// State-to-command latency: odometry published -> command of that stamp received.
    pub latency_us: LatencyStats,
    /// Whether the run was cut short by a signal.
    pub interrupted: bool,
}

/// Latency percentiles (microseconds).
#[derive(Clone, Debug, Default, Serialize, serde::Deserialize)]
pub struct LatencyStats {
    /// Number of samples.
    pub count: usize,
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Maximum.
    pub max: f64,
}

/// Percentiles of `samples` (nearest rank).
pub fn latency_stats(samples: &mut [f64]) -> LatencyStats {
    if samples.is_empty() {
        return LatencyStats::default();
    }
    samples.sort_by(f64::total_cmp);
    let rank = |q: f64| {
        let i = ((q * samples.len() as f64).ceil() as usize).clamp(1, samples.len()) - 1;
        samples[i]
    };
    LatencyStats {
        count: samples.len(),
        p50: rank(0.5),
        p99: rank(0.99),
        max: samples[samples.len() - 1],
    }
}

/// One line of `--dump-states`.
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct StateLine {
    /// Step index.
    pub step: u64,
    /// Stamp (ns).
    pub stamp_nanos: u64,
    /// Positions (m), scenario order.
    pub positions: Vec<[f64; 2]>,
    /// Velocities (m/s), scenario order.
    pub velocities: Vec<[f64; 2]>,
    /// `f64::to_bits` of x, y, vx, vy per agent: the exact values.
    pub bits: Vec<[u64; 4]>,
}

impl StateLine {
    /// The line of one record.
    pub fn of(rec: &StepRecord<'_>) -> Self {
        Self {
            step: rec.step,
            stamp_nanos: rec.stamp_nanos,
            positions: rec
                .states
                .iter()
                .map(|s| [s.position.x, s.position.y])
                .collect(),
            velocities: rec
                .states
                .iter()
                .map(|s| [s.velocity.x, s.velocity.y])
                .collect(),
            bits: rec
                .states
                .iter()
                .map(|s| {
                    [
                        s.position.x.to_bits(),
                        s.position.y.to_bits(),
                        s.velocity.x.to_bits(),
                        s.velocity.y.to_bits(),
                    ]
                })
                .collect(),
        }
    }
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

enum Event {
    Cmd(usize, TwistStamped, Instant),
    Risk(usize, Box<RiskStateMsg>),
    Spec(usize, AgentSpecMsg, Gid),
    /// A `/parameter_events` message, and whether it came through the transient-local
    /// reader (the agents' start-up events) or the volatile one (changes).
    Param(Box<ParameterEvent>, bool),
    Bad(String),
}

/// A message received from an agent (or any node's `/parameter_events`), kept for the
/// bag until the step it arrived in is written.
enum Received {
    Cmd(usize, TwistStamped),
    Risk(usize, Box<RiskStateMsg>),
    Spec(usize, AgentSpecMsg),
    Param(Box<ParameterEvent>),
}

#[derive(Clone, Debug, Default)]
struct AgentLink {
    spec_gid: Option<Gid>,
    cmd: Option<(u64, Vec2, Instant)>,
    /// Whether the held command was clamped into the box.
    cmd_clamped: bool,
    risk: Option<RiskStateMsg>,
    consecutive_misses: u32,
    max_consecutive_misses: u32,
    max_command_gap: Duration,
}

impl AgentLink {
    /// The agent's `RiskState` answering the step stamped `k`, if it has arrived.
    fn risk_of(&self, k: u64) -> Option<&RiskStateMsg> {
        self.risk
            .as_ref()
            .filter(|r| r.header.stamp.to_nanos() == k)
    }
}

/// Whether a sample stamped `stamp` may replace the one held (`held`, its stamp) while
/// the simulator is at step stamp `current`: never from the future (a sender whose clock
/// runs ahead would otherwise shadow every genuine sample until time caught up), never
/// older than what is held (reordering, a replay, a sim-time jump backwards).
pub fn stamp_acceptable(stamp: u64, held: Option<u64>, current: u64) -> bool {
    stamp <= current && held.is_none_or(|h| stamp >= h)
}

// Field order is drop order: endpoints, then the node, then the participant.
struct Dds {
    odom: Vec<Publisher<Odometry>>,
    clock: Publisher<Clock>,
    applied: Vec<Publisher<TwistStamped>>,
    diagnostics: Publisher<DiagnosticArray>,
    node: Node,
    context: ros2_client::Context,
}

struct Sim {
    names: Vec<String>,
    /// Each agent's velocity bound: commands are applied clamped into its box.
    u_max: Vec<f64>,
    /// Refused and clamped commands, with rate-limited warnings.
    rejects: crate::validate::RejectCounter,
    links: Vec<AgentLink>,
    /// Stamp (ns) of the step published last (0 before step 0).
    current_stamp: u64,
    rejected_stamps: u64,
    rx: mpsc::UnboundedReceiver<Event>,
    dds: Dds,
    /// Whether received messages are kept for a bag.
    recording: bool,
    /// Received since the last step was written: (sim stamp at arrival, message).
    received: Vec<(u64, Received)>,
}

impl Sim {
    fn handle(&mut self, ev: Event) {
        // Every command is recorded as it arrived, whatever is made of it.
        if let Event::Cmd(j, msg, _) = &ev
            && self.recording
        {
            self.received
                .push((self.current_stamp, Received::Cmd(*j, msg.clone())));
        }
        match ev {
            Event::Cmd(j, msg, at) => match crate::validate::command(&msg, self.u_max[j]) {
                Ok(checked) => {
                    let (stamp, u) = (msg.header.stamp.to_nanos(), checked.velocity);
                    if checked.clamped {
                        // Outside the agent's box (a faulty or hostile publisher): applied
                        // clamped into the box, counted, reported at a limited rate.
                        let topic = format!("/{}/cmd_vel", self.names[j]);
                        self.rejects
                            .record(&topic, crate::validate::Reason::Clamped);
                        if self.rejects.should_warn(&topic, Instant::now()) {
                            tracing::warn!(
                                "cmd_vel of {} outside its box (u_max {}): clamped",
                                self.names[j],
                                self.u_max[j]
                            );
                        }
                    }
                    let link = &mut self.links[j];
                    let held = link.cmd.map(|(s, _, _)| s);
                    if stamp_acceptable(stamp, held, self.current_stamp) {
                        if let Some((_, _, prev)) = link.cmd {
                            link.max_command_gap =
                                link.max_command_gap.max(at.saturating_duration_since(prev));
                        }
                        link.cmd = Some((stamp, u, at));
                        link.cmd_clamped = checked.clamped;
                    } else {
                        self.rejected_stamps += 1;
                        tracing::warn!(
                            agent = %self.names[j],
                            stamp,
                            held = ?held,
                            current = self.current_stamp,
                            "cmd_vel with a stamp from the future or older than the held one: ignored"
                        );
                    }
                }
                Err(e) => {
                    let topic = format!("/{}/cmd_vel", self.names[j]);
                    if let Some(line) = self.rejects.reject(&topic, &e, Instant::now()) {
                        tracing::warn!("{line}");
                    }
                }
            },
            Event::Risk(j, msg) => {
                // Only a well-formed RiskState is recorded and scored (a malformed one is
                // refused and counted, like a malformed command).
                let names = &self.names;
                if let Err(e) =
                    convert::decision_from_risk(&msg, |n| names.iter().position(|m| m == n))
                {
                    let topic = format!("/{}/risk", self.names[j]);
                    let err = crate::validate::InputError::Malformed(format!("{e:#}"));
                    if let Some(line) = self.rejects.reject(&topic, &err, Instant::now()) {
                        tracing::warn!("{line}");
                    }
                    return;
                }
                if self.recording {
                    self.received
                        .push((self.current_stamp, Received::Risk(j, msg.clone())));
                }
                let stamp = msg.header.stamp.to_nanos();
                let held = self.links[j]
                    .risk
                    .as_ref()
                    .map(|r| r.header.stamp.to_nanos());
                if stamp_acceptable(stamp, held, self.current_stamp) {
                    self.links[j].risk = Some(*msg);
                } else {
                    self.rejected_stamps += 1;
                }
            }
            Event::Spec(j, msg, gid) => {
                if msg.name != self.names[j] {
                    tracing::warn!(
                        "spec on {}'s topic names {:?}; ignored",
                        self.names[j],
                        msg.name
                    );
                } else if let Err(e) = convert::spec_from_msg(&msg) {
                    tracing::warn!("{e:#}");
                } else {
                    if self.recording {
                        self.received
                            .push((self.current_stamp, Received::Spec(j, msg)));
                    }
                    if self.links[j].spec_gid.is_none() {
                        tracing::info!(agent = %self.names[j], "agent discovered");
                        self.links[j].spec_gid = Some(gid);
                    }
                }
            }
            Event::Param(ev, durable) => {
                // The agents' start-up events (every parameter as `new_parameters`) come
                // through the transient-local reader; the volatile one, which may see
                // them too, keeps only the changes.
                if self.recording && (durable || ev.new_parameters.is_empty()) {
                    self.received
                        .push((self.current_stamp, Received::Param(ev)));
                }
            }
            Event::Bad(e) => tracing::warn!("undecodable sample: {e}"),
        }
    }

    /// Receives events until `deadline` or until `done(self)` holds; `false` if the
    /// deadline came first. `done` is checked after every batch of events and, when
    /// `poll` is given, at least that often without any (a condition on DDS matching,
    /// which changes without an event reaching us), and once more at the deadline.
    async fn pump_until(
        &mut self,
        deadline: Instant,
        poll: Option<Duration>,
        done: impl Fn(&Sim) -> bool,
    ) -> anyhow::Result<bool> {
        loop {
            if done(self) {
                return Ok(true);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(false);
            }
            let wake = poll.map_or(deadline, |p| deadline.min(now + p));
            match tokio::time::timeout(wake - now, self.rx.recv()).await {
                Ok(Some(ev)) => self.handle(ev),
                Ok(None) => bail!("all subscriptions closed"),
                // Checked again at the top of the loop (the deadline included).
                Err(_) => continue,
            }
            while let Ok(ev) = self.rx.try_recv() {
                self.handle(ev);
            }
        }
    }

    fn publish_state(&self, world: &World) -> anyhow::Result<()> {
        let stamp = world.stamp_nanos();
        for (j, s) in world.states().iter().enumerate() {
            self.dds.odom[j]
                .publish(convert::odometry(
                    &self.names[j],
                    stamp,
                    s.position,
                    s.velocity,
                ))
                .map_err(|e| {
                    anyhow::anyhow!("cannot publish odometry of {}: {e:?}", self.names[j])
                })?;
        }
        // `/clock` after the odometry: no agent needs it to answer, so it must not
        // delay the samples they wait for.
        self.dds
            .clock
            .publish(Clock {
                clock: Time::from_nanos(stamp),
            })
            .map_err(|e| anyhow::anyhow!("cannot publish /clock: {e:?}"))?;
        Ok(())
    }

    /// The simulator's account of step `k`: per agent, whether it answered in time, the
    /// stamp of the command applied (`answered`), whether that was clamped, and whether
    /// its `RiskState` for `k` was there to be scored.
    fn diagnostics(&self, k: u64, commands: &[Vec2], answered: &[Option<u64>]) -> DiagnosticArray {
        let status = (0..self.names.len())
            .map(|j| {
                let link = &self.links[j];
                let clamped = answered[j].is_some() && link.cmd_clamped;
                let (level, mut message) = match answered[j] {
                    Some(s) if s == k => (DiagnosticStatus::OK, "answered".to_string()),
                    Some(s) => (
                        DiagnosticStatus::WARN,
                        format!("held the command stamped {s} ns"),
                    ),
                    None => (DiagnosticStatus::ERROR, "no command: zero".to_string()),
                };
                if clamped {
                    message.push_str("; clamped into the box");
                }
                let kv = |key: &str, value: String| KeyValue {
                    key: key.to_string(),
                    value,
                };
                DiagnosticStatus {
                    level: if clamped {
                        level.max(DiagnosticStatus::WARN)
                    } else {
                        level
                    },
                    name: format!("riskshare_sim: {}", self.names[j]),
                    message,
                    hardware_id: self.names[j].clone(),
                    values: vec![
                        kv(
                            "command_stamp_ns",
                            answered[j].map_or_else(String::new, |s| s.to_string()),
                        ),
                        kv("applied_x", format!("{:?}", commands[j].x)),
                        kv("applied_y", format!("{:?}", commands[j].y)),
                        kv("clamped", clamped.to_string()),
                        kv(
                            "risk",
                            if link.risk_of(k).is_some() {
                                "scored"
                            } else {
                                "missing"
                            }
                            .into(),
                        ),
                        kv("consecutive_misses", link.consecutive_misses.to_string()),
                    ],
                }
            })
            .collect();
        DiagnosticArray {
            header: crate::msgs::Header {
                stamp: Time::from_nanos(k),
                frame_id: String::new(),
            },
            status,
        }
    }

    /// Publishes the simulator's own view of step `k` (applied commands, diagnostics);
    /// a failure is logged, never fatal: nobody needs these to carry on.
    fn publish_view(&self, k: u64, commands: &[Vec2], diagnostics: &DiagnosticArray) {
        for (j, p) in self.dds.applied.iter().enumerate() {
            if let Err(e) = p.publish(convert::command(k, commands[j])) {
                tracing::warn!(
                    "cannot publish the applied command of {}: {e:?}",
                    self.names[j]
                );
            }
        }
        if let Err(e) = self.dds.diagnostics.publish(diagnostics.clone()) {
            tracing::warn!("cannot publish /diagnostics: {e:?}");
        }
    }

    /// Writes one step into the live recording: `/clock` and the odometry published,
    /// every message received since the last step (at the stamp current when it
    /// arrived), then, unless it is the terminal record, the commands applied and the
    /// diagnostics.
    fn write_step(
        &mut self,
        bag: &mut BagWriter,
        rec: &StepRecord<'_>,
        commands: &[Vec2],
        diagnostics: &DiagnosticArray,
    ) -> anyhow::Result<()> {
        let k = rec.stamp_nanos;
        let e = |e: crate::bag::BagError| anyhow::anyhow!("cannot write the bag: {e}");
        bag.write_clock(k).map_err(e)?;
        for (j, st) in rec.states.iter().enumerate() {
            bag.write_odometry(j, k, st.position, st.velocity)
                .map_err(e)?;
        }
        for (at, r) in self.received.drain(..) {
            match r {
                Received::Cmd(j, m) => bag.write_cmd_msg(j, at, &m),
                Received::Risk(j, m) => bag.write_risk_msg(j, at, &m),
                Received::Spec(j, m) => bag.write_spec_msg(j, at, &m),
                Received::Param(m) => bag.write_parameter_event(at, &m),
            }
            .map_err(e)?;
        }
        if !rec.decisions.is_empty() {
            for (j, u) in commands.iter().enumerate() {
                bag.write_applied(j, k, *u).map_err(e)?;
            }
            bag.write_diagnostics(k, diagnostics).map_err(e)?;
        }
        bag.end_step().map_err(e)
    }

    /// The decision of agent `j` at stamp `k` with the command actually applied.
    fn decision(&self, j: usize, k: u64, applied: Vec2, scn: &Scenario) -> Decision {
        let index_of = |n: &str| scn.agent_index(n);
        match self.links[j].risk_of(k) {
            Some(r) => match convert::decision_from_risk(r, index_of) {
                Ok(mut d) => {
                    d.command = applied;
                    d
                }
                Err(e) => {
                    tracing::warn!("{e:#}");
                    Decision::missing(applied)
                }
            },
            None => Decision::missing(applied),
        }
    }
}

/// What the simulator does with each step's record besides the metrics: the live bag
/// (with what arrived during the step and the simulator's own view) and the state dump.
struct SimSink<'a> {
    sim: &'a mut Sim,
    bag: Option<&'a mut BagWriter>,
    dump: Option<&'a mut std::io::BufWriter<std::fs::File>>,
    commands: &'a [Vec2],
    diagnostics: &'a DiagnosticArray,
}

impl StepSink for SimSink<'_> {
    fn on_step(&mut self, rec: &StepRecord<'_>) -> anyhow::Result<()> {
        if let Some(b) = self.bag.as_deref_mut() {
            self.sim
                .write_step(b, rec, self.commands, self.diagnostics)?;
        }
        if let Some(d) = self.dump.as_deref_mut() {
            serde_json::to_writer(&mut *d, &StateLine::of(rec))?;
            d.write_all(b"\n")?;
        }
        Ok(())
    }
}

/// Buckets of [`SimStats::applied_command_age_steps`].
const AGE_BUCKETS: usize = 4;

/// How often discovery re-checks the DDS matching counts while no sample arrives. Not
/// faster: every check reads RustDDS's discovery database (`publisher_count` clones its
/// discovered writers under the database lock), which secure discovery also needs.
const DISCOVERY_POLL: Duration = Duration::from_millis(250);

fn note_miss(link: &mut AgentLink) {
    link.consecutive_misses += 1;
    link.max_consecutive_misses = link.max_consecutive_misses.max(link.consecutive_misses);
}

/// Runs the simulator. `bag` (a live recording, [`crate::bag::BagOptions::live`])
/// receives every step: the simulator's own odometry, `/clock`, applied commands and
/// diagnostics, and every message the agents published as it arrived; it is finished
/// at the end, also on SIGINT/SIGTERM. Returns the summary that was printed.
pub async fn run_sim(args: SimArgs, mut bag: Option<BagWriter>) -> anyhow::Result<RunSummary> {
    let (mut scn, seed) = load_scenario(&args.scenario, args.agents, args.seed)?;
    if let Some(m) = args.max_steps {
        scn.max_steps = m;
    }
    let names: Vec<String> = scn.agents.iter().map(|a| a.name.clone()).collect();
    for n in &names {
        ros::topic_ros_name(n, TopicKind::Odom)?;
    }
    let waited = wait_set(&scn, &args.wait_agents).map_err(|e| bad(format!("{e:#}")))?;
    if args.mode == SimMode::Lockstep && waited.len() != names.len() {
        return Err(bad(
            "lockstep needs every agent: --wait-agents must be `all`",
        ));
    }
    if !(args.step_timeout.is_finite() && args.step_timeout > 0.0) {
        return Err(bad(format!(
            "--step-timeout must be > 0 s, got {}",
            args.step_timeout
        )));
    }
    if !(args.cmd_timeout.is_finite() && args.cmd_timeout > 0.0) {
        return Err(bad(format!(
            "--cmd-timeout must be > 0 s, got {}",
            args.cmd_timeout
        )));
    }
    let rate = args.rate.unwrap_or(1.0 / scn.dt);
    if !(rate.is_finite() && rate > 0.0) {
        return Err(bad(format!("--rate must be > 0 Hz, got {rate}")));
    }
    let mut dump = match &args.dump_states {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("cannot create {}", p.display()))?,
        )),
        None => None,
    };

    let mut cfg = RosContextConfig::from_env(args.discovery)?;
    // Realtime only: its odometry is best effort, and one multicast datagram per sample
    // takes the N² unicast copies off the step's critical path. Lockstep keeps
    // reliable unicast: with many agents, a shared multicast socket per participant
    // overflows at lockstep rates and every loss then waits for a repair.
    cfg.multicast_fan_out = args.mode == SimMode::Realtime;
    if let Some(keystore) = &args.keystore {
        cfg.enclave = Some(ros::context::enclave_dir(keystore, "riskshare_sim")?);
    }
    let context = ros::make_context(&cfg, names.len() + 1)?;
    let mut node = context
        .new_node(
            ros::node_name("riskshare_sim")?,
            NodeOptions::new()
                .enable_rosout(true)
                .start_parameter_services(true),
        )
        .map_err(|e| anyhow::anyhow!("cannot create node riskshare_sim: {e:?}"))?;
    let spinner = ros::start_spinner(&mut node).await?;

    // The agents' answers: reliable in lockstep (every one is waited for). In realtime
    // a command is held until the next one, so a lost one is superseded a period
    // later; a best-effort reader (compatible with the agents' reliable writers) spares
    // each agent's answer an ACKNACK round on the step's critical path. Risk records
    // that did not arrive are counted (`SimStats::missing_risk`).
    let answer_qos = |kind: TopicKind| match args.mode {
        SimMode::Lockstep => kind.qos(),
        SimMode::Realtime => kind.qos().reliability_best_effort(),
    };
    let (tx, rx) = mpsc::unbounded_channel::<Event>();
    let mut tasks = Vec::new();
    let mut odom = Vec::with_capacity(names.len());
    for (j, n) in names.iter().enumerate() {
        odom.push(ros::create_publisher::<Odometry>(
            &mut node,
            n,
            TopicKind::Odom,
        )?);
        let sub = ros::subscribe_retrying::<TwistStamped>(
            &mut node,
            n,
            TopicKind::CmdVel,
            answer_qos(TopicKind::CmdVel),
        )
        .await?;
        tasks.push(ros::forward(
            sub,
            tx.clone(),
            move |m, _| Event::Cmd(j, m, Instant::now()),
            Event::Bad,
        ));
        let sub = ros::subscribe_retrying::<RiskStateMsg>(
            &mut node,
            n,
            TopicKind::Risk,
            answer_qos(TopicKind::Risk),
        )
        .await?;
        tasks.push(ros::forward(
            sub,
            tx.clone(),
            move |m, _| Event::Risk(j, Box::new(m)),
            Event::Bad,
        ));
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
            Event::Bad,
        ));
    }
    // Every node's parameter events, for the bag: the agents' start-up events (their
    // effective settings) through a transient-local reader, which gets them however
    // late this reader matched, and the changes through a volatile one.
    for durable in [false, true] {
        let qos = if durable {
            TopicKind::ParameterEvents
                .qos()
                .durability(ros2_client::qos::Durability::TransientLocal)
        } else {
            TopicKind::ParameterEvents.qos()
        };
        let sub = ros::subscribe_retrying::<ParameterEvent>(
            &mut node,
            "",
            TopicKind::ParameterEvents,
            qos,
        )
        .await?;
        tasks.push(ros::forward(
            sub,
            tx.clone(),
            move |m, _| Event::Param(Box::new(m), durable),
            Event::Bad,
        ));
    }
    drop(tx);
    let clock = ros::create_publisher::<Clock>(&mut node, "", TopicKind::Clock)?;
    let applied_pubs = names
        .iter()
        .map(|n| ros::create_publisher::<TwistStamped>(&mut node, n, TopicKind::AppliedCmd))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let diagnostics_pub =
        ros::create_publisher::<DiagnosticArray>(&mut node, "", TopicKind::Diagnostics)?;

    let mut sim = Sim {
        names: names.clone(),
        u_max: scn.agents.iter().map(|a| a.spec.u_max).collect(),
        rejects: crate::validate::RejectCounter::new(crate::ros::agent::REJECT_WARN_PERIOD),
        links: vec![AgentLink::default(); names.len()],
        current_stamp: 0,
        rejected_stamps: 0,
        rx,
        dds: Dds {
            node,
            context,
            odom,
            clock,
            applied: applied_pubs,
            diagnostics: diagnostics_pub,
        },
        recording: bag.is_some(),
        received: Vec::new(),
    };

    let shutdown = shutdown_signal();
    tokio::pin!(shutdown);

    // Discovery: every waited-for agent's spec, and its odometry readers matched with
    // our writers (else step 0 could be published before anyone listens).
    let n_wait = waited.len();
    let deadline = Instant::now() + Duration::from_secs_f64(args.discovery_timeout);
    tracing::info!(
        agents = names.len(),
        waiting_for = n_wait,
        "waiting for agents"
    );
    let discovered = tokio::select! {
        r = sim.pump_until(deadline, Some(DISCOVERY_POLL), |s| {
            waited.iter().all(|&j| s.links[j].spec_gid.is_some())
                && s.dds.odom.iter().all(|p| p.get_subscription_count(&s.dds.node) >= n_wait)
                && waited.iter().all(|&j| {
                    s.dds.node.publisher_count(&ros::topic_name(&s.names[j], TopicKind::CmdVel)) >= 1
                        && s.dds.node.publisher_count(&ros::topic_name(&s.names[j], TopicKind::Risk)) >= 1
                })
        }) => r?,
        _ = &mut shutdown => {
            tracing::warn!("interrupted while waiting for agents");
            return Ok(RunSummary { scenario: scn.name.clone(), controller: ControllerKind::from(args.controller).name().into(), trials: vec![] });
        }
    };
    if !discovered {
        let missing: Vec<&str> = waited
            .iter()
            .filter(|&&j| sim.links[j].spec_gid.is_none())
            .map(|&j| names[j].as_str())
            .collect();
        if missing.is_empty() {
            let counts: Vec<usize> = sim
                .dds
                .odom
                .iter()
                .map(|p| p.get_subscription_count(&sim.dds.node))
                .collect();
            let lagging: Vec<&str> = counts
                .iter()
                .zip(&names)
                .filter(|(c, _)| **c < n_wait)
                .map(|(_, n)| n.as_str())
                .collect();
            let writers_missing: Vec<String> = waited
                .iter()
                .flat_map(|&j| [(j, TopicKind::CmdVel), (j, TopicKind::Risk)])
                .filter(|&(j, kind)| {
                    sim.dds
                        .node
                        .publisher_count(&ros::topic_name(&names[j], kind))
                        == 0
                })
                .map(|(j, kind)| ros::topic_name(&names[j], kind))
                .collect();
            bail!(
                "every agent published its spec, but discovery did not complete within {} s: \
                 odometry readers matched per topic min {}, max {}, needed {n_wait} (lagging: \
                 {}); agent writers not discovered: {}",
                args.discovery_timeout,
                counts.iter().min().copied().unwrap_or(0),
                counts.iter().max().copied().unwrap_or(0),
                if lagging.is_empty() {
                    "none".to_string()
                } else {
                    lagging.join(", ")
                },
                if writers_missing.is_empty() {
                    "none".to_string()
                } else {
                    writers_missing.join(", ")
                }
            );
        }
        bail!(
            "agents not discovered within {} s (no spec received): {}",
            args.discovery_timeout,
            missing.join(", ")
        );
    }
    tracing::info!("all agents discovered; starting");

    let mut episode = Episode::new(&scn, seed);
    let mut latencies: Vec<f64> = Vec::new();
    let mut misses: u64 = 0;
    let mut interrupted = false;
    let step_timeout = Duration::from_secs_f64(args.step_timeout);
    let period = Duration::from_secs_f64(1.0 / rate);
    let cmd_timeout = Duration::from_secs_f64(args.cmd_timeout);
    let t_start = Instant::now();
    let mut next_tick = t_start;
    let mut last_pub: Option<Instant> = None;
    let mut applied_age = [0u64; AGE_BUCKETS];
    let mut expired: u64 = 0;
    let mut missing_risk: u64 = 0;
    let step_nanos = scn.dt * 1e9;
    let mut max_step_interval = Duration::ZERO;
    let n = names.len();
    while !episode.is_over() {
        let k = episode.world().stamp_nanos();
        let mut commands: Vec<Vec2> = vec![Vec2::zeros(); n];
        // The stamp of the command applied to each agent (None: zero, for lack of one).
        let mut answered: Vec<Option<u64>> = vec![None; n];
        {
            sim.current_stamp = k;
            sim.publish_state(episode.world())?;
            let t_pub = Instant::now();
            if let Some(prev) = last_pub {
                max_step_interval = max_step_interval.max(t_pub - prev);
            }
            last_pub = Some(t_pub);
            match args.mode {
                SimMode::Lockstep => {
                    let live: Vec<usize> = (0..n)
                        .filter(|&j| sim.links[j].consecutive_misses < 3)
                        .collect();
                    let got = tokio::select! {
                        r = sim.pump_until(t_pub + step_timeout, None, |s| {
                            live.iter().all(|&j| {
                                s.links[j].cmd.is_some_and(|c| c.0 == k)
                                    && s.links[j].risk_of(k).is_some()
                            })
                        }) => Some(r?),
                        _ = &mut shutdown => None,
                    };
                    if got.is_none() {
                        interrupted = true;
                        break;
                    }
                    // A short grace for the diagnostics of agents that did answer.
                    for (j, command) in commands.iter_mut().enumerate() {
                        match sim.links[j].cmd {
                            Some((s, u, at)) if s == k => {
                                *command = u;
                                answered[j] = Some(s);
                                latencies
                                    .push(at.saturating_duration_since(t_pub).as_secs_f64() * 1e6);
                                sim.links[j].consecutive_misses = 0;
                            }
                            _ => {
                                misses += 1;
                                note_miss(&mut sim.links[j]);
                                tracing::warn!(agent = %names[j], step = episode.world().step_index(), "no command in time: zero");
                            }
                        }
                    }
                }
                SimMode::Realtime => {
                    next_tick += period;
                    let tick = next_tick;
                    let got = tokio::select! {
                        r = sim.pump_until(tick, None, |_| false) => Some(r?),
                        _ = &mut shutdown => None,
                    };
                    if got.is_none() {
                        interrupted = true;
                        break;
                    }
                    let now = Instant::now();
                    for (j, command) in commands.iter_mut().enumerate() {
                        if let Some((s, u, at)) = sim.links[j].cmd {
                            if now.duration_since(at) <= cmd_timeout {
                                *command = u;
                                answered[j] = Some(s);
                                let age =
                                    (k.saturating_sub(s) as f64 / step_nanos).round() as usize;
                                applied_age[age.min(AGE_BUCKETS - 1)] += 1;
                            } else {
                                expired += 1;
                            }
                            if s == k {
                                latencies
                                    .push(at.saturating_duration_since(t_pub).as_secs_f64() * 1e6);
                                sim.links[j].consecutive_misses = 0;
                                if sim.links[j].risk_of(k).is_none() {
                                    missing_risk += 1;
                                }
                            } else if sim.links[j].spec_gid.is_some() {
                                misses += 1;
                                note_miss(&mut sim.links[j]);
                            }
                        } else if sim.links[j].spec_gid.is_some() {
                            misses += 1;
                            expired += 1;
                            note_miss(&mut sim.links[j]);
                        }
                    }
                }
            }
        }
        let decisions: Vec<Decision> = (0..n)
            .map(|j| sim.decision(j, k, commands[j], &scn))
            .collect();
        let diagnostics = sim.diagnostics(k, &commands, &answered);
        sim.publish_view(k, &commands, &diagnostics);
        let mut sink = SimSink {
            sim: &mut sim,
            bag: bag.as_mut(),
            dump: dump.as_mut(),
            commands: &commands,
            diagnostics: &diagnostics,
        };
        episode.apply(&decisions, &commands, &mut sink)?;
    }
    let steps = episode.world().step_index();
    let trial = if interrupted {
        episode.abandon()
    } else {
        let mut sink = SimSink {
            sim: &mut sim,
            bag: bag.as_mut(),
            dump: dump.as_mut(),
            commands: &[],
            diagnostics: &DiagnosticArray::default(),
        };
        episode.finish(&mut sink)?
    };
    let wall_s = t_start.elapsed().as_secs_f64();
    if let Some(mut d) = dump.take() {
        d.flush()?;
    }
    if let Some(mut b) = bag.take() {
        b.finish()
            .map_err(|e| anyhow::anyhow!("cannot finish the bag: {e}"))?;
    }
    // Clamped commands were applied (inside the box); the rest of the counter was refused.
    let clamped_commands: u64 = sim
        .rejects
        .counts()
        .filter(|(_, r, _)| *r == crate::validate::Reason::Clamped)
        .map(|(_, _, n)| n)
        .sum();
    let stats = SimStats {
        mode: format!("{:?}", args.mode).to_lowercase(),
        agents: n,
        steps,
        wall_s,
        steps_per_s: if wall_s > 0.0 {
            steps as f64 / wall_s
        } else {
            0.0
        },
        misses,
        late_fraction: if steps > 0 && n > 0 {
            misses as f64 / (steps as f64 * n as f64)
        } else {
            0.0
        },
        max_consecutive_misses: sim
            .links
            .iter()
            .map(|l| l.max_consecutive_misses)
            .max()
            .unwrap_or(0),
        max_command_gap_ms: sim
            .links
            .iter()
            .map(|l| l.max_command_gap.as_secs_f64() * 1e3)
            .fold(0.0, f64::max),
        max_step_interval_ms: max_step_interval.as_secs_f64() * 1e3,
        rejected_stamps: sim.rejected_stamps,
        rejected_commands: sim.rejects.total() - clamped_commands,
        clamped_commands,
        applied_command_age_steps: applied_age.to_vec(),
        zero_commands: expired,
        missing_risk,
        latency_us: latency_stats(&mut latencies),
        interrupted,
    };
    tracing::info!(
        steps,
        wall_s,
        steps_per_s = stats.steps_per_s,
        misses,
        p50_us = stats.latency_us.p50,
        p99_us = stats.latency_us.p99,
        "run finished"
    );
    if let Some(p) = &args.stats {
        std::fs::write(p, serde_json::to_string_pretty(&stats)?)
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    if let Some(p) = &args.graph_dump {
        let graph = subscriptions_by_agent(&sim);
        std::fs::write(p, serde_json::to_string_pretty(&graph)?)
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    let summary = RunSummary {
        scenario: scn.name.clone(),
        controller: ControllerKind::from(args.controller).name().into(),
        trials: vec![trial],
    };
    ros::stop_tasks(tasks).await;
    let Dds {
        odom,
        clock,
        applied,
        diagnostics,
        node,
        context,
    } = sim.dds;
    drop((odom, clock, applied, diagnostics));
    ros::close_node(node, spinner, context).await;
    Ok(summary)
}

/// Per agent: the (topic, type) of every reader discovered in the DDS participant that
/// published that agent's `spec`, i.e. what the agent's process subscribes to.
fn subscriptions_by_agent(sim: &Sim) -> BTreeMap<String, Vec<(String, String)>> {
    let readers = sim.dds.node_context_readers();
    let mut out = BTreeMap::new();
    for (j, link) in sim.links.iter().enumerate() {
        let Some(gid) = link.spec_gid else { continue };
        let prefix = &gid.as_bytes()[..12];
        let mut topics: Vec<(String, String)> = readers
            .iter()
            .filter(|(g, _, _)| &g.as_bytes()[..12] == prefix)
            .map(|(_, t, ty)| (t.clone(), ty.clone()))
            .collect();
        topics.sort();
        topics.dedup();
        out.insert(sim.names[j].clone(), topics);
    }
    out
}

impl Dds {
    /// Every discovered remote reader: (its GID, DDS topic name, DDS type name).
    fn node_context_readers(&self) -> Vec<(Gid, String, String)> {
        self.context
            .domain_participant()
            .discovered_readers()
            .iter()
            .map(|r| {
                (
                    Gid::from(r.reader_proxy.remote_reader_guid),
                    r.subscription_topic_data.topic_name().clone(),
                    r.subscription_topic_data.type_name().clone(),
                )
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_command_from_the_future_is_refused_even_with_nothing_held() {
        assert!(!stamp_acceptable(200, None, 100));
        assert!(!stamp_acceptable(u64::MAX, Some(50), 100));
    }

    #[test]
    fn a_command_older_than_the_held_one_is_refused_and_an_equal_or_newer_one_taken() {
        assert!(
            !stamp_acceptable(40, Some(50), 100),
            "sim time went backwards"
        );
        assert!(
            stamp_acceptable(50, Some(50), 100),
            "a repeat of the same stamp"
        );
        assert!(stamp_acceptable(100, Some(50), 100), "the current step");
        assert!(stamp_acceptable(0, None, 0), "before step 0");
    }

    #[test]
    fn latency_percentiles_are_nearest_rank() {
        let mut v: Vec<f64> = (1..=100).map(f64::from).rev().collect();
        let s = latency_stats(&mut v);
        assert_eq!((s.count, s.p50, s.p99, s.max), (100, 50.0, 99.0, 100.0));
        assert_eq!(latency_stats(&mut []).count, 0);
    }
}
