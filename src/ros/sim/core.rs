//! The simulator node's logic without DDS ([`SimCore`]): message handling, the commands
//! applied at each step, misses, clamping, diagnostics and the live recording, tested
//! on its own.

use crate::bag::BagWriter;
use crate::model::{AgentObs, AgentSpec, Decision, Vec2};
use crate::msgs::{
    AccelStamped, AgentSpecMsg, DiagnosticArray, DiagnosticStatus, KeyValue, MarkerArray,
    ParameterEvent, RiskStateMsg, Time, TwistStamped,
};
use crate::qp::Bounds;
use crate::ros::convert;
use crate::runner::{StepRecord, StepSink};
use crate::topics::MessageKind;
use ros2_client::Gid;
use serde::Serialize;
use std::io::Write;
use std::time::{Duration, Instant};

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
    /// The step (its index, 0 for the initial state) whose publication ended that
    /// interval; `None` for a run of fewer than two steps.
    #[serde(default)]
    pub max_step_interval_step: Option<u64>,
    /// `cmd_vel` / `cmd_accel` and `risk` samples ignored for their stamp: newer than the
    /// current step (a clock running ahead) or older than the one already held (out of
    /// order).
    pub rejected_stamps: u64,
    /// `cmd_vel` / `cmd_accel` samples refused for their content (non-finite command).
    pub rejected_commands: u64,
    /// Commands outside the agent's box, applied clamped into it (a double integrator's
    /// held command is clamped again into each later step's box).
    pub clamped_commands: u64,
    /// Realtime: how many applied commands answered the current step (index 0), the
    /// one before (1), two before (2), or older (3): a late command is held and applied
    /// one step later rather than lost.
    pub applied_command_age_steps: Vec<u64>,
    /// Realtime: agent-steps integrated with a zero command (none yet, expired after
    /// `--cmd-timeout`, or aged out: see `aged_out`), among discovered agents.
    pub zero_commands: u64,
    /// Realtime: agent-steps whose held command answered a state more than
    /// `--max-command-age` steps before the current one, integrated as zero instead
    /// (also counted in `zero_commands`).
    #[serde(default)]
    pub aged_out: u64,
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

/// What the node hands the core.
#[derive(Debug)]
pub enum Event {
    /// A `cmd_vel` of (single-integrator) agent `.0`, received at `.2`.
    Cmd(usize, TwistStamped, Instant),
    /// A `cmd_accel` of (double-integrator) agent `.0`, received at `.2`.
    Accel(usize, AccelStamped, Instant),
    /// A `RiskState` of agent `.0`.
    Risk(usize, Box<RiskStateMsg>),
    /// A spec on agent `.0`'s topic, from the writer `.2`.
    Spec(usize, AgentSpecMsg, Gid),
    /// A `/parameter_events` message, and whether it came through the transient-local
    /// reader (the agents' start-up events) or the volatile one (changes).
    Param(Box<ParameterEvent>, bool),
    /// A sample that could not be decoded.
    Bad(String),
}

/// A message received from an agent (or any node's `/parameter_events`), kept for the
/// bag until the step it arrived in is written.
#[derive(Debug)]
enum Received {
    Cmd(usize, TwistStamped),
    Accel(usize, AccelStamped),
    Risk(usize, Box<RiskStateMsg>),
    Spec(usize, AgentSpecMsg),
    Param(Box<ParameterEvent>),
}

#[derive(Clone, Debug, Default)]
pub(crate) struct AgentLink {
    pub(crate) spec_gid: Option<Gid>,
    cmd: Option<(u64, Vec2, Instant)>,
    /// Whether the held command was clamped into the box.
    cmd_clamped: bool,
    /// The newest accepted `RiskState`, decoded: its stamp and the decision it carries.
    risk: Option<(u64, Decision)>,
    consecutive_misses: u32,
    max_consecutive_misses: u32,
    max_command_gap: Duration,
    /// Realtime: the stamp and age (steps) of the held command zeroed at the last tick
    /// for answering a state older than the command-age limit.
    aged_out: Option<(u64, u64)>,
}

impl AgentLink {
    /// The decision of the agent's `RiskState` answering the step stamped `k`, if it
    /// has arrived.
    fn risk_of(&self, k: u64) -> Option<&Decision> {
        self.risk.as_ref().filter(|r| r.0 == k).map(|r| &r.1)
    }
}

/// Whether a sample stamped `stamp` may replace the one held (`held`, its stamp) while
/// the simulator is at step stamp `current`: never from the future (a sender whose clock
/// runs ahead would otherwise shadow every genuine sample until time caught up), never
/// older than what is held (reordering, a replay, a sim-time jump backwards).
pub fn stamp_acceptable(stamp: u64, held: Option<u64>, current: u64) -> bool {
    stamp <= current && held.is_none_or(|h| stamp >= h)
}

/// What the simulator does with each step's record besides the metrics: the live bag
/// (with what arrived during the step and the simulator's own view) and the state dump.
pub(crate) struct SimSink<'a> {
    pub(crate) sim: &'a mut SimCore,
    pub(crate) bag: Option<&'a mut BagWriter>,
    pub(crate) dump: Option<&'a mut std::io::BufWriter<std::fs::File>>,
    pub(crate) commands: &'a [Vec2],
    pub(crate) diagnostics: &'a DiagnosticArray,
    /// The step's markers, if the bag records them.
    pub(crate) markers: Option<&'a MarkerArray>,
}

impl StepSink for SimSink<'_> {
    fn on_step(&mut self, rec: &StepRecord<'_>) -> anyhow::Result<()> {
        if let Some(b) = self.bag.as_deref_mut() {
            self.sim
                .write_step(b, rec, self.commands, self.diagnostics, self.markers)?;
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

fn note_miss(link: &mut AgentLink) {
    link.consecutive_misses += 1;
    link.max_consecutive_misses = link.max_consecutive_misses.max(link.consecutive_misses);
}

/// The simulator without any DDS: what it makes of every message it receives (stamp
/// checks, clamping, refusals), which command it applies at each step (lockstep: the
/// answer to the step or zero; realtime: the newest held one until it expires), the
/// misses it counts, its diagnostics and what it records. The node
/// ([`super::node`]) only moves messages between DDS and this.
#[derive(Debug)]
pub struct SimCore {
    pub(crate) names: Vec<String>,
    /// Whether each agent is a double integrator (commands on `cmd_accel`).
    accel: Vec<bool>,
    /// Each agent's command box at the current step: commands are applied clamped into
    /// it. Fixed (`|u_k| <= u_max`) for a single integrator; for a double integrator
    /// [`crate::qp::command_box`] of its state, set by [`SimCore::set_boxes`].
    boxes: Vec<Bounds>,
    /// Refused and clamped commands, with rate-limited warnings.
    pub(crate) rejects: crate::validate::RejectCounter,
    pub(crate) links: Vec<AgentLink>,
    /// Stamp (ns) of the step published last (0 before step 0).
    current_stamp: u64,
    rejected_stamps: u64,
    /// Whether received messages are kept for a bag.
    recording: bool,
    /// Received since the last step was written: (sim stamp at arrival, message).
    received: Vec<(u64, Received)>,
    /// The length of a step (ns), for the age of a held command.
    step_nanos: f64,
    latencies: Vec<f64>,
    misses: u64,
    applied_age: [u64; AGE_BUCKETS],
    expired: u64,
    aged_out: u64,
    missing_risk: u64,
}

/// When a realtime simulator stops applying an agent's held command (and integrates
/// zero instead).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CommandLimits {
    /// Wall time since the command was received (`--cmd-timeout`).
    pub timeout: Duration,
    /// Steps between the state the command answers (its stamp) and the current one
    /// (`--max-command-age`).
    pub max_age_steps: u64,
}

/// What the simulator applies at one step.
#[derive(Clone, Debug, PartialEq)]
pub struct Applied {
    /// The command integrated for each agent.
    pub commands: Vec<Vec2>,
    /// The stamp of the command applied to each agent (`None`: zero, for lack of one).
    pub answered: Vec<Option<u64>>,
}

/// Lockstep agents that missed this many steps in a row are not waited for until they
/// answer again.
pub const LOCKSTEP_GIVE_UP: u32 = 3;

impl SimCore {
    /// The core for agents `names` with specifications `specs` (their dynamics and
    /// command bounds), steps of `dt_s`; `recording`: keep what arrives for a bag. A
    /// double integrator's box is `|u_k| <= a_max` until [`SimCore::set_boxes`].
    pub fn new(names: Vec<String>, specs: &[AgentSpec], dt_s: f64, recording: bool) -> Self {
        let n = names.len();
        Self {
            names,
            accel: specs.iter().map(|s| s.dynamics.is_double()).collect(),
            boxes: specs
                .iter()
                .map(|s| match s.dynamics {
                    crate::model::Dynamics::Single => Bounds::symmetric(s.u_max),
                    crate::model::Dynamics::Double { a_max, .. } => Bounds::symmetric(a_max),
                })
                .collect(),
            rejects: crate::validate::RejectCounter::new(crate::ros::agent::REJECT_WARN_PERIOD),
            links: vec![AgentLink::default(); n],
            current_stamp: 0,
            rejected_stamps: 0,
            recording,
            received: Vec::new(),
            step_nanos: dt_s * 1e9,
            latencies: Vec::new(),
            misses: 0,
            applied_age: [0; AGE_BUCKETS],
            expired: 0,
            aged_out: 0,
            missing_risk: 0,
        }
    }

    /// Whether agent `j` is a double integrator (its commands are accelerations on
    /// `cmd_accel`).
    pub fn is_accel(&self, j: usize) -> bool {
        self.accel.get(j).copied().unwrap_or(false)
    }

    /// The command box of every agent at the step about to be published, from what the
    /// agents observe of themselves at it ([`crate::qp::command_box`], the box
    /// the agents' own decisions are clamped into): a double integrator's depends on its
    /// velocity. Call before [`SimCore::begin_step`].
    pub fn set_boxes(&mut self, obs: &[AgentObs]) {
        for (j, o) in obs.iter().enumerate() {
            if let Some(b) = self.boxes.get_mut(j) {
                *b = crate::qp::command_box(o);
            }
        }
    }

    /// A double integrator's held command clamped into this step's box (a command held
    /// from an earlier step may lie outside it); counted as a clamp when it moves.
    fn in_box(&mut self, j: usize, u: Vec2) -> Vec2 {
        if !self.is_accel(j) {
            return u;
        }
        let c = self.boxes[j].clamp(u);
        if c != u {
            self.links[j].cmd_clamped = true;
            let topic = MessageKind::CmdAccel.topic(&self.names[j]);
            self.rejects
                .record(&topic, crate::validate::Reason::Clamped);
        }
        c
    }

    /// The step stamped `k` (ns) is being published: from now on a sample stamped
    /// later than `k` is from the future.
    pub fn begin_step(&mut self, k: u64) {
        self.current_stamp = k;
    }

    /// Whether agent `j` has been discovered (its spec received).
    pub fn discovered(&self, j: usize) -> bool {
        self.links[j].spec_gid.is_some()
    }

    /// The agents a lockstep step waits for: all but those that missed
    /// [`LOCKSTEP_GIVE_UP`] steps in a row.
    pub fn live(&self) -> Vec<usize> {
        (0..self.names.len())
            .filter(|&j| self.links[j].consecutive_misses < LOCKSTEP_GIVE_UP)
            .collect()
    }

    /// Whether every agent of `live` has answered step `k` (command and `RiskState`).
    pub fn answered_all(&self, live: &[usize], k: u64) -> bool {
        live.iter().all(|&j| {
            self.links[j].cmd.is_some_and(|c| c.0 == k) && self.links[j].risk_of(k).is_some()
        })
    }

    /// Lockstep: each agent's answer to step `k` (published at `t_pub`), or zero and a
    /// counted miss.
    pub fn apply_lockstep(&mut self, k: u64, t_pub: Instant) -> Applied {
        let n = self.names.len();
        let mut out = Applied {
            commands: vec![Vec2::zeros(); n],
            answered: vec![None; n],
        };
        for j in 0..n {
            match self.links[j].cmd {
                Some((s, u, at)) if s == k => {
                    out.commands[j] = self.in_box(j, u);
                    out.answered[j] = Some(s);
                    self.latencies
                        .push(at.saturating_duration_since(t_pub).as_secs_f64() * 1e6);
                    self.links[j].consecutive_misses = 0;
                }
                _ => {
                    self.misses += 1;
                    note_miss(&mut self.links[j]);
                    tracing::warn!(agent = %self.names[j], stamp = k, "no command in time: zero");
                }
            }
        }
        out
    }

    /// Realtime, at the tick of step `k` (published at `t_pub`; now `now`): each agent's
    /// newest command unless it was received more than `limits.timeout` ago or answers
    /// a state more than `limits.max_age_steps` steps before `k` (then zero). A
    /// discovered agent that has not answered `k` counts a miss.
    pub fn apply_realtime(
        &mut self,
        k: u64,
        t_pub: Instant,
        now: Instant,
        limits: CommandLimits,
    ) -> Applied {
        let n = self.names.len();
        let mut out = Applied {
            commands: vec![Vec2::zeros(); n],
            answered: vec![None; n],
        };
        for j in 0..n {
            self.links[j].aged_out = None;
            if let Some((s, u, at)) = self.links[j].cmd {
                let age = (k.saturating_sub(s) as f64 / self.step_nanos).round() as u64;
                if now.saturating_duration_since(at) > limits.timeout {
                    self.expired += 1;
                } else if age > limits.max_age_steps {
                    self.expired += 1;
                    self.aged_out += 1;
                    self.links[j].aged_out = Some((s, age));
                } else {
                    out.commands[j] = self.in_box(j, u);
                    out.answered[j] = Some(s);
                    let bucket = usize::try_from(age).unwrap_or(usize::MAX);
                    self.applied_age[bucket.min(AGE_BUCKETS - 1)] += 1;
                }
                if s == k {
                    self.latencies
                        .push(at.saturating_duration_since(t_pub).as_secs_f64() * 1e6);
                    self.links[j].consecutive_misses = 0;
                    if self.links[j].risk_of(k).is_none() {
                        self.missing_risk += 1;
                    }
                } else if self.discovered(j) {
                    self.misses += 1;
                    note_miss(&mut self.links[j]);
                }
            } else if self.discovered(j) {
                self.misses += 1;
                self.expired += 1;
                note_miss(&mut self.links[j]);
            }
        }
        out
    }

    /// The run's statistics so far.
    pub fn stats(&mut self, mode: &str, steps: u64, wall_s: f64) -> SimStats {
        let n = self.names.len();
        // Clamped commands were applied (inside the box); the rest was refused.
        let clamped_commands: u64 = self
            .rejects
            .counts()
            .filter(|(_, r, _)| *r == crate::validate::Reason::Clamped)
            .map(|(_, _, n)| n)
            .sum();
        SimStats {
            mode: mode.to_string(),
            agents: n,
            steps,
            wall_s,
            steps_per_s: if wall_s > 0.0 {
                steps as f64 / wall_s
            } else {
                0.0
            },
            misses: self.misses,
            late_fraction: if steps > 0 && n > 0 {
                self.misses as f64 / (steps as f64 * n as f64)
            } else {
                0.0
            },
            max_consecutive_misses: self
                .links
                .iter()
                .map(|l| l.max_consecutive_misses)
                .max()
                .unwrap_or(0),
            max_command_gap_ms: self
                .links
                .iter()
                .map(|l| l.max_command_gap.as_secs_f64() * 1e3)
                .fold(0.0, f64::max),
            max_step_interval_ms: 0.0,
            max_step_interval_step: None,
            rejected_stamps: self.rejected_stamps,
            rejected_commands: self.rejects.total() - clamped_commands,
            clamped_commands,
            applied_command_age_steps: self.applied_age.to_vec(),
            zero_commands: self.expired,
            aged_out: self.aged_out,
            missing_risk: self.missing_risk,
            latency_us: latency_stats(&mut self.latencies),
            interrupted: false,
        }
    }

    /// Takes one message from an agent (or a `/parameter_events` sample).
    pub fn handle(&mut self, ev: Event) {
        // Every command is recorded as it arrived, whatever is made of it (one of the
        // wrong kind for the agent's dynamics has no channel in the bag: it is only
        // refused and counted).
        if self.recording {
            match &ev {
                Event::Cmd(j, msg, _) if !self.is_accel(*j) => self
                    .received
                    .push((self.current_stamp, Received::Cmd(*j, msg.clone()))),
                Event::Accel(j, msg, _) if self.is_accel(*j) => self
                    .received
                    .push((self.current_stamp, Received::Accel(*j, msg.clone()))),
                _ => {}
            }
        }
        match ev {
            Event::Cmd(j, msg, at) => {
                let checked = if self.is_accel(j) {
                    Err(crate::validate::InputError::Malformed(format!(
                        "{} is a double integrator: its commands are accelerations on \
                         cmd_accel",
                        self.names[j]
                    )))
                } else {
                    // A single integrator's box is symmetric: `hi.x` is its u_max.
                    crate::validate::command(&msg, self.boxes[j].hi.x)
                        .map(|c| (c.velocity, c.clamped))
                };
                self.take_command(j, msg.header.stamp.to_nanos(), checked, at);
            }
            Event::Accel(j, msg, at) => {
                let checked = if self.is_accel(j) {
                    crate::validate::accel_command(&msg, &self.boxes[j])
                        .map(|c| (c.acceleration, c.clamped))
                } else {
                    Err(crate::validate::InputError::Malformed(format!(
                        "{} is a single integrator: its commands are velocities on cmd_vel",
                        self.names[j]
                    )))
                };
                self.take_command(j, msg.header.stamp.to_nanos(), checked, at);
            }
            Event::Risk(j, msg) => {
                // Only a well-formed RiskState is recorded and scored (a malformed one is
                // refused and counted, like a malformed command).
                let names = &self.names;
                let decision = match convert::decision_from_risk(&msg, |n| {
                    names.iter().position(|m| m == n)
                }) {
                    Ok(d) => d,
                    Err(e) => {
                        let topic = format!("/{}/risk", self.names[j]);
                        let err = crate::validate::InputError::Malformed(format!("{e:#}"));
                        if let Some(line) = self.rejects.reject(&topic, &err, Instant::now()) {
                            tracing::warn!("{line}");
                        }
                        return;
                    }
                };
                if self.recording {
                    self.received
                        .push((self.current_stamp, Received::Risk(j, msg.clone())));
                }
                let stamp = msg.header.stamp.to_nanos();
                let held = self.links[j].risk.as_ref().map(|r| r.0);
                if stamp_acceptable(stamp, held, self.current_stamp) {
                    self.links[j].risk = Some((stamp, decision));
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

    /// Holds agent `j`'s command stamped `stamp` (received at `at`), as checked (the
    /// command inside the box and whether it was clamped into it), if its stamp may
    /// replace the held one; counts and reports what is refused or clamped, on the
    /// topic the command came from.
    fn take_command(
        &mut self,
        j: usize,
        stamp: u64,
        checked: Result<(Vec2, bool), crate::validate::InputError>,
        at: Instant,
    ) {
        let topic = MessageKind::commands(self.is_accel(j))
            .0
            .topic(&self.names[j]);
        let (u, clamped) = match checked {
            Ok(c) => c,
            Err(e) => {
                if let Some(line) = self.rejects.reject(&topic, &e, Instant::now()) {
                    tracing::warn!("{line}");
                }
                return;
            }
        };
        if clamped {
            // Outside the agent's box (a faulty or hostile publisher): applied clamped
            // into the box, counted, reported at a limited rate.
            self.rejects
                .record(&topic, crate::validate::Reason::Clamped);
            if self.rejects.should_warn(&topic, Instant::now()) {
                tracing::warn!("{topic} outside its box ({:?}): clamped", self.boxes[j]);
            }
        }
        let link = &mut self.links[j];
        let held = link.cmd.map(|(s, _, _)| s);
        if stamp_acceptable(stamp, held, self.current_stamp) {
            if let Some((_, _, prev)) = link.cmd {
                link.max_command_gap = link.max_command_gap.max(at.saturating_duration_since(prev));
            }
            link.cmd = Some((stamp, u, at));
            link.cmd_clamped = clamped;
        } else {
            self.rejected_stamps += 1;
            tracing::warn!(
                agent = %self.names[j],
                stamp,
                held = ?held,
                current = self.current_stamp,
                "{topic} with a stamp from the future or older than the held one: ignored"
            );
        }
    }

    /// The simulator's account of step `k`: per agent, whether it answered in time, the
    /// stamp of the command applied (`answered`), whether that was clamped, and whether
    /// its `RiskState` for `k` was there to be scored.
    pub fn diagnostics(
        &self,
        k: u64,
        commands: &[Vec2],
        answered: &[Option<u64>],
    ) -> DiagnosticArray {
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
                    // A deliberate stop, not a missing agent.
                    None => match link.aged_out {
                        Some((s, age)) => (
                            DiagnosticStatus::WARN,
                            format!(
                                "the held command (stamped {s} ns) answers a state {age} steps \
                                 old, past --max-command-age: zero"
                            ),
                        ),
                        None => (DiagnosticStatus::ERROR, "no command: zero".to_string()),
                    },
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
                        kv("aged_out", link.aged_out.is_some().to_string()),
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

    /// Writes one step into the live recording: `/clock` and the odometry published,
    /// every message received since the last step (at the stamp current when it
    /// arrived), then, unless it is the terminal record, the commands applied and the
    /// diagnostics; then the step's markers, if given.
    pub fn write_step(
        &mut self,
        bag: &mut BagWriter,
        rec: &StepRecord<'_>,
        commands: &[Vec2],
        diagnostics: &DiagnosticArray,
        markers: Option<&MarkerArray>,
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
                Received::Accel(j, m) => bag.write_accel_msg(j, at, &m),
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
        if let Some(m) = markers {
            bag.write_markers(k, m).map_err(e)?;
        }
        bag.end_step().map_err(e)
    }

    /// The decision of agent `j` at stamp `k` with the command actually applied.
    pub fn decision(&self, j: usize, k: u64, applied: Vec2) -> Decision {
        match self.links[j].risk_of(k) {
            Some(d) => Decision {
                command: applied,
                ..d.clone()
            },
            None => Decision::missing(applied),
        }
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

    const DT: f64 = 0.1;
    const STEP: u64 = 100_000_000;

    fn spec(dynamics: crate::model::Dynamics) -> AgentSpec {
        AgentSpec {
            radius: 0.5,
            gamma: 1.0,
            u_max: 1.0,
            noise_mean: Vec2::zeros(),
            noise_cov: crate::model::Mat2::zeros(),
            dynamics,
        }
    }

    fn core() -> SimCore {
        let si = spec(Default::default());
        SimCore::new(vec!["a".into(), "b".into()], &[si.clone(), si], DT, true)
    }

    fn cmd(j: usize, stamp: u64, u: Vec2, at: Instant) -> Event {
        Event::Cmd(j, convert::command(stamp, u), at)
    }

    /// Realtime limits: `timeout_ms` of wall time, `max_age_steps` steps.
    fn limits(timeout_ms: u64, max_age_steps: u64) -> CommandLimits {
        CommandLimits {
            timeout: Duration::from_millis(timeout_ms),
            max_age_steps,
        }
    }

    fn risk(name: &str, stamp: u64) -> Event {
        let names = vec!["a".to_string(), "b".to_string()];
        let d = Decision::stop(Vec2::zeros(), Some(crate::model::MethodParams::default()));
        let j = names.iter().position(|n| n == name).unwrap_or(0);
        Event::Risk(
            j,
            Box::new(convert::risk_state(name, stamp, &d, &names, 3.0)),
        )
    }

    fn level(d: &DiagnosticArray, j: usize) -> (u8, Option<&str>, Option<&str>) {
        let st = &d.status[j];
        (st.level, st.value("clamped"), st.value("risk"))
    }

    #[test]
    fn a_command_outside_the_box_is_applied_clamped_counted_and_reported() {
        let mut c = core();
        let t = Instant::now();
        c.begin_step(0);
        c.handle(cmd(0, 0, Vec2::new(3.0, 0.0), t));
        c.handle(cmd(1, 0, Vec2::new(0.5, 0.0), t));
        c.handle(risk("a", 0));
        c.handle(risk("b", 0));
        assert!(c.answered_all(&c.live(), 0));
        let applied = c.apply_lockstep(0, t);
        assert_eq!(
            applied.commands,
            vec![Vec2::new(1.0, 0.0), Vec2::new(0.5, 0.0)]
        );
        let d = c.diagnostics(0, &applied.commands, &applied.answered);
        assert_eq!(
            level(&d, 0),
            (DiagnosticStatus::WARN, Some("true"), Some("scored"))
        );
        assert_eq!(
            level(&d, 1),
            (DiagnosticStatus::OK, Some("false"), Some("scored"))
        );
        assert_eq!(c.stats("lockstep", 1, 1.0).clamped_commands, 1);
    }

    #[test]
    fn a_lockstep_agent_that_misses_gets_zero_and_is_not_waited_for_after_three_misses() {
        let mut c = core();
        let t = Instant::now();
        for step in 0..LOCKSTEP_GIVE_UP as u64 {
            let k = step * STEP;
            c.begin_step(k);
            c.handle(cmd(0, k, Vec2::new(0.2, 0.0), t));
            c.handle(risk("a", k));
            assert_eq!(c.live(), vec![0, 1], "still waited for at step {step}");
            assert!(!c.answered_all(&c.live(), k));
            let applied = c.apply_lockstep(k, t);
            assert_eq!(applied.commands[1], Vec2::zeros());
            assert_eq!(applied.answered[1], None);
            let d = c.diagnostics(k, &applied.commands, &applied.answered);
            assert_eq!(level(&d, 1).0, DiagnosticStatus::ERROR);
        }
        assert_eq!(c.live(), vec![0], "b missed three steps in a row");
        // Once it answers again it is waited for again.
        let k = 3 * STEP;
        c.begin_step(k);
        c.handle(cmd(1, k, Vec2::new(0.1, 0.0), t));
        c.apply_lockstep(k, t);
        assert_eq!(c.live(), vec![0, 1]);
        let stats = c.stats("lockstep", 4, 1.0);
        assert_eq!((stats.misses, stats.max_consecutive_misses), (4, 3));
    }

    /// A command that answers a state more than `max_age_steps` steps old is zeroed even
    /// when it arrived just now (it certifies nothing for the current state), and
    /// counted as aged out; one that answers a state exactly that old is applied.
    #[test]
    fn realtime_zeroes_a_fresh_command_that_answers_a_state_older_than_the_age_limit() {
        let mut c = core();
        let t0 = Instant::now();
        c.begin_step(0);
        c.begin_step(STEP);
        c.begin_step(2 * STEP);
        // Received at t0 (fresh), stamped with step 0.
        c.handle(cmd(0, 0, Vec2::new(0.4, 0.0), t0));
        let at_age_2 = c.apply_realtime(2 * STEP, t0, t0, limits(500, 2));
        assert_eq!(at_age_2.commands[0], Vec2::new(0.4, 0.0));
        assert_eq!(at_age_2.answered[0], Some(0));
        c.begin_step(3 * STEP);
        let at_age_3 = c.apply_realtime(3 * STEP, t0, t0, limits(500, 2));
        assert_eq!(at_age_3.commands[0], Vec2::zeros());
        assert_eq!(at_age_3.answered[0], None);
        // /diagnostics tells a deliberate stop from a missing agent.
        let d = c.diagnostics(3 * STEP, &at_age_3.commands, &at_age_3.answered);
        assert_eq!(d.status[0].level, DiagnosticStatus::WARN);
        assert_eq!(d.status[0].value("aged_out"), Some("true"));
        assert!(
            d.status[0].message.contains("3 steps old"),
            "{}",
            d.status[0].message
        );
        // A wider limit applies it again.
        let wider = c.apply_realtime(3 * STEP, t0, t0, limits(500, 3));
        assert_eq!(wider.commands[0], Vec2::new(0.4, 0.0));
        let stats = c.stats("realtime", 3, 1.0);
        assert_eq!(stats.aged_out, 1);
        assert_eq!(stats.zero_commands, 1);
        assert_eq!(stats.applied_command_age_steps, vec![0, 0, 1, 1]);
    }

    #[test]
    fn realtime_holds_a_late_command_then_zeroes_it_once_expired() {
        let mut c = core();
        let t0 = Instant::now();
        c.handle(Event::Spec(
            1,
            convert::spec_msg(
                "b",
                0,
                &crate::model::AgentSpec {
                    radius: 0.5,
                    gamma: 1.0,
                    u_max: 1.0,
                    noise_mean: Vec2::zeros(),
                    noise_cov: crate::model::Mat2::zeros(),
                    dynamics: Default::default(),
                },
            ),
            Gid::from([0u8; 16]),
        ));
        assert!(c.discovered(1) && !c.discovered(0));
        c.begin_step(0);
        c.handle(cmd(1, 0, Vec2::new(0.4, 0.0), t0));
        // Step 1: nothing new from b; its step-0 command is held, one step old.
        c.begin_step(STEP);
        let applied = c.apply_realtime(STEP, t0, t0 + Duration::from_millis(100), limits(500, 2));
        assert_eq!(applied.commands[1], Vec2::new(0.4, 0.0));
        assert_eq!(applied.answered[1], Some(0));
        let d = c.diagnostics(STEP, &applied.commands, &applied.answered);
        assert_eq!(d.status[1].level, DiagnosticStatus::WARN);
        assert_eq!(d.status[1].value("command_stamp_ns"), Some("0"));
        // Much later: expired, zero; a never-discovered agent is not counted as missing.
        let late = t0 + Duration::from_secs(2);
        let applied = c.apply_realtime(2 * STEP, t0, late, limits(500, 2));
        assert_eq!(applied.commands[1], Vec2::zeros());
        let stats = c.stats("realtime", 3, 1.0);
        assert_eq!(stats.applied_command_age_steps, vec![0, 1, 0, 0]);
        assert_eq!(stats.zero_commands, 1);
        assert_eq!(
            stats.misses, 2,
            "b, discovered, missed steps 1 and 2; a is not counted"
        );
    }

    #[test]
    fn what_arrives_is_recorded_as_sent_and_malformed_risk_states_are_refused() {
        let mut c = core();
        c.begin_step(5 * STEP);
        c.handle(risk("a", 5 * STEP));
        let mut bad = risk("b", 5 * STEP);
        if let Event::Risk(_, m) = &mut bad {
            m.neighbour_ids.push("nobody".into());
        }
        c.handle(bad);
        c.handle(Event::Param(
            Box::new(ParameterEvent {
                node: "/a".into(),
                new_parameters: vec![convert::parameter(
                    "alpha",
                    &ros2_client::ParameterValue::Double(0.9),
                )],
                ..ParameterEvent::default()
            }),
            false,
        ));
        assert_eq!(
            c.received.len(),
            1,
            "only the well-formed RiskState is kept"
        );
        match &c.received[0] {
            (at, Received::Risk(0, m)) => {
                assert_eq!(*at, 5 * STEP);
                assert_eq!(m.solve_time_us, 3.0, "recorded as the agent sent it");
            }
            _ => panic!("not the RiskState"),
        }
        assert_eq!(
            c.rejects
                .count("/b/risk", crate::validate::Reason::Malformed),
            1
        );
        // The start-up event comes through the transient-local reader.
        c.handle(Event::Param(Box::default(), true));
        assert_eq!(c.received.len(), 2);
    }

    #[test]
    fn a_command_from_the_future_is_ignored_and_counted() {
        let mut c = core();
        let t = Instant::now();
        c.begin_step(STEP);
        c.handle(cmd(0, 2 * STEP, Vec2::new(0.3, 0.0), t));
        let applied = c.apply_lockstep(STEP, t);
        assert_eq!(applied.commands[0], Vec2::zeros());
        assert_eq!(c.stats("lockstep", 1, 1.0).rejected_stamps, 1);
    }

    fn di_core() -> SimCore {
        let di = spec(crate::model::Dynamics::Double {
            a_max: 4.0,
            gamma2: 1.0,
            dt: DT,
        });
        SimCore::new(
            vec!["a".into(), "b".into()],
            &[di, spec(Default::default())],
            DT,
            true,
        )
    }

    fn obs(velocity: Vec2) -> Vec<AgentObs> {
        let di = spec(crate::model::Dynamics::Double {
            a_max: 4.0,
            gamma2: 1.0,
            dt: DT,
        });
        vec![
            AgentObs {
                id: 0,
                position: Vec2::zeros(),
                velocity,
                spec: di,
            },
            AgentObs {
                id: 1,
                position: Vec2::new(5.0, 0.0),
                velocity: Vec2::zeros(),
                spec: spec(Default::default()),
            },
        ]
    }

    fn accel(j: usize, stamp: u64, u: Vec2, at: Instant) -> Event {
        Event::Accel(j, convert::accel_command(stamp, u), at)
    }

    #[test]
    fn a_double_integrators_acceleration_is_applied_exactly_inside_its_box_and_clamped_outside() {
        let mut c = di_core();
        let t = Instant::now();
        // v_x = 0.9 with v_max 1, dt 0.1: u_x <= (1 - 0.9) / 0.1 = 1, well inside a_max 4.
        c.set_boxes(&obs(Vec2::new(0.9, 0.0)));
        c.begin_step(0);
        let inside = Vec2::new(0.1 + 0.2, -3.5);
        c.handle(accel(0, 0, inside, t));
        c.handle(cmd(1, 0, Vec2::new(0.5, 0.0), t));
        c.handle(risk("a", 0));
        c.handle(risk("b", 0));
        assert!(c.answered_all(&c.live(), 0));
        let applied = c.apply_lockstep(0, t);
        assert_eq!(applied.commands[0], inside, "applied bit for bit");
        assert_eq!(c.stats("lockstep", 1, 1.0).clamped_commands, 0);
        // Next step: 3 m/s^2 along x would exceed the next step's velocity bound.
        c.set_boxes(&obs(Vec2::new(0.9, 0.0)));
        c.begin_step(STEP);
        c.handle(accel(0, STEP, Vec2::new(3.0, -9.0), t));
        let applied = c.apply_lockstep(STEP, t);
        let hi = (1.0 - 0.9) / DT;
        assert_eq!(applied.commands[0], Vec2::new(hi, -4.0));
        let d = c.diagnostics(STEP, &applied.commands, &applied.answered);
        assert_eq!(level(&d, 0).1, Some("true"));
        assert_eq!(c.stats("lockstep", 2, 1.0).clamped_commands, 1);
        assert_eq!(
            c.rejects
                .count("/a/cmd_accel", crate::validate::Reason::Clamped),
            1
        );
    }

    #[test]
    fn a_held_acceleration_is_clamped_into_the_box_of_the_step_it_is_applied_at() {
        let mut c = di_core();
        let t0 = Instant::now();
        c.set_boxes(&obs(Vec2::zeros()));
        c.begin_step(0);
        c.handle(accel(0, 0, Vec2::new(4.0, 0.0), t0));
        // By the next tick the agent is at 0.8 m/s: 4 m/s^2 for 0.1 s would exceed 1 m/s.
        c.set_boxes(&obs(Vec2::new(0.8, 0.0)));
        c.begin_step(STEP);
        let applied = c.apply_realtime(STEP, t0, t0, limits(1000, 2));
        assert_eq!(applied.answered[0], Some(0));
        assert!((applied.commands[0].x - 2.0).abs() < 1e-12, "{applied:?}");
        let d = c.diagnostics(STEP, &applied.commands, &applied.answered);
        assert_eq!(level(&d, 0).1, Some("true"), "reported as clamped");
    }

    #[test]
    fn a_command_of_the_wrong_kind_for_the_agents_dynamics_is_refused() {
        let mut c = di_core();
        let t = Instant::now();
        c.begin_step(0);
        c.handle(cmd(0, 0, Vec2::new(0.5, 0.0), t));
        c.handle(accel(1, 0, Vec2::new(0.5, 0.0), t));
        assert!(
            c.received.is_empty(),
            "a command of the wrong kind is not recorded"
        );
        let applied = c.apply_lockstep(0, t);
        assert_eq!(applied.answered, vec![None, None]);
        assert_eq!(
            c.rejects
                .count("/a/cmd_accel", crate::validate::Reason::Malformed),
            1
        );
        assert_eq!(
            c.rejects
                .count("/b/cmd_vel", crate::validate::Reason::Malformed),
            1
        );
        let e = {
            let mut bad = c;
            bad.begin_step(STEP);
            bad.handle(Event::Accel(
                0,
                convert::accel_command(STEP, Vec2::new(f64::NAN, 0.0)),
                t,
            ));
            bad.rejects
                .count("/a/cmd_accel", crate::validate::Reason::NonFinite)
        };
        assert_eq!(e, 1, "a non-finite acceleration is refused");
    }
}
