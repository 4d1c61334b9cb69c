//! [`BagWriter`]: records a run as an MCAP bag in rosbag2's format (see [`crate::bag`]).

use super::convert;
use super::schemas::MsgType;
use super::{BagError, RISKSHARE_METADATA, ROSBAG2_METADATA, cdr};
use crate::markers::MarkerScene;
use crate::model::{AgentSpec, Decision, Vec2};
use crate::msgs::{
    AccelStamped, AgentSpecMsg, Clock, DiagnosticArray, MarkerArray, ParameterEvent, RiskStateMsg,
    Time, TwistStamped,
};
use crate::runner::{ControllerKind, StepRecord, StepSink};
use crate::scenario::Scenario;
use crate::topics::MessageKind;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// The version of the `riskshare` metadata record and of the message layout it goes with
/// (3: `RiskState` with bounds, allowances, the method of every decision and what it
/// observed besides the state at its stamp; live recordings with the agents' messages
/// as published and the simulator's own topics. 4: `AgentSpec` with the dynamics and
/// a double integrator's bounds, and a double integrator's commands as
/// `geometry_msgs/AccelStamped` on `/<agent>/cmd_accel` and `/<agent>/cmd_accel_applied`).
pub const BAG_FORMAT: &str = "4";

/// What a bag records about the run besides its messages: enough to recompute the
/// run's metrics from the bag alone. Stored in the `riskshare` metadata record.
#[derive(Clone, Debug, PartialEq)]
pub struct RunInfo {
    /// The scenario's name.
    pub scenario: String,
    /// The scenario file's full TOML text.
    pub scenario_toml: String,
    /// The `--agents N` override applied to the scenario, if any.
    pub agents_override: Option<usize>,
    /// The trial's seed.
    pub seed: u64,
    /// The controller (`risk`, `equal` or `centralized`).
    pub controller: String,
}

impl RunInfo {
    /// The run of trial `seed` of `scn` (the scenario as loaded, `--agents` applied, not
    /// yet randomised for the trial) with controller `kind`.
    pub fn for_trial(scn: &Scenario, kind: ControllerKind, seed: u64) -> RunInfo {
        RunInfo {
            scenario: scn.name.clone(),
            scenario_toml: scn.source.clone(),
            agents_override: scn.is_generated().then_some(scn.agents.len()),
            seed,
            controller: kind.name().to_string(),
        }
    }

    /// Rebuilds the trial's scenario (randomisation resolved) from the recorded text.
    pub fn trial_scenario(&self) -> Result<Scenario, String> {
        let base = Scenario::from_toml_str(&self.scenario_toml, "the bag's scenario")
            .map_err(|e| e.to_string())?;
        let base = match self.agents_override {
            Some(n) => base.with_agents(n).map_err(|e| e.to_string())?,
            None => base,
        };
        Ok(base.for_trial(self.seed))
    }

    /// The key/value map of the `riskshare` metadata record.
    pub fn to_metadata(&self, agents: &[String]) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        m.insert("format".into(), BAG_FORMAT.into());
        m.insert("riskshare_version".into(), env!("CARGO_PKG_VERSION").into());
        m.insert("scenario".into(), self.scenario.clone());
        m.insert("scenario_toml".into(), self.scenario_toml.clone());
        m.insert(
            "agents_override".into(),
            self.agents_override
                .map(|n| n.to_string())
                .unwrap_or_default(),
        );
        m.insert("seed".into(), self.seed.to_string());
        m.insert("controller".into(), self.controller.clone());
        m.insert("agents".into(), agents.join(","));
        m
    }

    /// Reads the `riskshare` metadata record back: the run and the agent names.
    pub fn from_metadata(m: &BTreeMap<String, String>) -> Result<(RunInfo, Vec<String>), String> {
        let get = |k: &str| {
            m.get(k)
                .ok_or_else(|| format!("riskshare metadata has no key {k:?}"))
        };
        let format = get("format")?;
        if format != BAG_FORMAT {
            return Err(format!(
                "riskshare metadata format {format:?} is not supported ({BAG_FORMAT} is; \
                 format 3 bags predate the AgentSpec with dynamics, format 1 the second \
                 edition's RiskState: they are read by the riskshare of their time)"
            ));
        }
        let seed = get("seed")?;
        let seed = seed
            .parse()
            .map_err(|e| format!("riskshare metadata seed {seed:?}: {e}"))?;
        let over = get("agents_override")?;
        let agents_override = if over.is_empty() {
            None
        } else {
            Some(
                over.parse()
                    .map_err(|e| format!("riskshare metadata agents_override {over:?}: {e}"))?,
            )
        };
        let agents = get("agents")?;
        let agents = if agents.is_empty() {
            Vec::new()
        } else {
            agents.split(',').map(str::to_string).collect()
        };
        Ok((
            RunInfo {
                scenario: get("scenario")?.clone(),
                scenario_toml: get("scenario_toml")?.clone(),
                agents_override,
                seed,
                controller: get("controller")?.clone(),
            },
            agents,
        ))
    }
}

/// How the bag is chunked and compressed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BagOptions {
    /// Close a chunk (and flush it to the OS) at the end of the first step after this
    /// many bytes of message data. Bounds memory and what a SIGKILL can lose.
    pub chunk_bytes: usize,
    /// Compress chunks with zstd (single-threaded, so deterministic). Every reader we
    /// target (rosbag2, Foxglove, mcap, rosbags) reads zstd chunks.
    pub zstd: bool,
    /// A recording of a live run (the simulator node): the agents' specs are written as
    /// they arrive (not the scenario's at stamp 0), and the simulator's own topics are
    /// added: `/<agent>/cmd_vel_applied` (`cmd_accel_applied` for a double integrator),
    /// `/diagnostics` and `/parameter_events`.
    pub live: bool,
    /// Record `/riskshare/markers` (`visualization_msgs/MarkerArray`, [`crate::markers`]):
    /// the scene of every step for RViz and Foxglove. On by default; `--markers off`.
    pub markers: bool,
}

impl Default for BagOptions {
    fn default() -> Self {
        Self {
            chunk_bytes: 256 * 1024,
            zstd: true,
            live: false,
            markers: true,
        }
    }
}

impl BagOptions {
    /// The options of a live recording (see [`BagOptions::live`]).
    pub fn live() -> Self {
        Self {
            live: true,
            ..Self::default()
        }
    }
}

/// The `offered_qos_profiles` of a channel of `kind`: the QoS its publishers offer
/// ([`MessageKind::qos`]).
pub(crate) fn offered_qos(kind: MessageKind) -> String {
    let q = kind.qos();
    super::rosbag2::offered_qos_yaml(&super::rosbag2::OfferedQos::new(
        q.depth,
        !q.reliable,
        q.transient_local,
    ))
}

#[derive(Clone, Copy, Debug)]
struct AgentChannels {
    odom: u16,
    /// `cmd_vel`, or `cmd_accel` for a double integrator (`accel`).
    cmd: u16,
    /// Whether the agent is a double integrator: its commands are `AccelStamped`.
    accel: bool,
    spec: u16,
    risk: u16,
    /// Live recordings only: the command the simulator applied.
    applied: Option<u16>,
}

struct ChannelInfo {
    topic: String,
    ty: MsgType,
    qos: String,
    sequence: u32,
    count: u64,
}

/// Records one run as an MCAP bag in rosbag2's format.
///
/// Construction writes the header, the schemas, the channels, the `riskshare` metadata
/// record and every agent's spec at stamp 0. Then the caller writes steps (or single
/// messages), and [`BagWriter::finish`] writes the `rosbag2` metadata record, the
/// summary and the footer. Dropping an unfinished writer finishes it (errors are then
/// only logged). Nothing in the file depends on the wall clock or the file name, so the
/// same run gives the same bytes.
pub struct BagWriter {
    path: PathBuf,
    inner: Option<mcap::Writer<BufWriter<File>>>,
    names: Vec<String>,
    agents: Vec<AgentChannels>,
    clock: u16,
    /// Live recordings only: `/diagnostics` and `/parameter_events`.
    diagnostics: Option<u16>,
    parameter_events: Option<u16>,
    /// `/riskshare/markers`, unless [`BagOptions::markers`] is off.
    markers: Option<u16>,
    /// The scene [`StepSink::on_step`] draws the markers of each step from, and the
    /// array it reuses.
    scene: Option<(MarkerScene, MarkerArray)>,
    /// The serialized markers of the step, its allocation reused from step to step.
    marker_cdr: Vec<u8>,
    channels: BTreeMap<u16, ChannelInfo>,
    options: BagOptions,
    bytes_since_flush: usize,
    time_bounds: Option<(u64, u64)>,
    finished: bool,
}

impl BagWriter {
    /// Creates (truncates) the bag at `path` for the agents `(name, spec)` in scenario
    /// order, and writes everything that precedes the first step. A double integrator's
    /// commands go on `/<agent>/cmd_accel` (and `cmd_accel_applied`), a single
    /// integrator's on `/<agent>/cmd_vel` (and `cmd_vel_applied`).
    pub fn create(
        path: &Path,
        run: &RunInfo,
        agents: &[(String, AgentSpec)],
        options: BagOptions,
    ) -> Result<Self, BagError> {
        let mut names: Vec<String> = Vec::with_capacity(agents.len());
        for (name, _) in agents {
            let valid = !name.is_empty()
                && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
                && !name.starts_with(|c: char| c.is_ascii_digit());
            if !valid {
                return Err(BagError::Usage(format!(
                    "agent name {name:?} is not a valid ROS 2 name token \
                     (letters, digits, '_', not starting with a digit)"
                )));
            }
            if names.contains(name) {
                return Err(BagError::Usage(format!("duplicate agent name {name:?}")));
            }
            names.push(name.clone());
        }
        let io = |source| BagError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = File::create(path).map_err(io)?;
        let write_options = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("riskshare-", env!("CARGO_PKG_VERSION")))
            .compression(if options.zstd {
                Some(mcap::Compression::Zstd)
            } else {
                None
            })
            .compression_threads(0)
            // Chunks are closed by `end_step`, never in the middle of a step.
            .chunk_size(None)
            // Build each chunk in memory and write it whole: a seeking writer would leave
            // a placeholder chunk header on disk that a killed recorder never patches.
            .disable_seeking(true);
        let mut writer = BagWriter {
            path: path.to_path_buf(),
            inner: None,
            names,
            agents: Vec::new(),
            clock: 0,
            diagnostics: None,
            parameter_events: None,
            markers: None,
            scene: None,
            marker_cdr: Vec::new(),
            channels: BTreeMap::new(),
            options,
            bytes_since_flush: 0,
            time_bounds: None,
            finished: false,
        };
        let mut mcap = write_options
            .create(BufWriter::new(file))
            .map_err(|e| writer.mcap_err(e))?;
        // The run's metadata first: a metadata record closes the open chunk, and a chunk
        // holding only schemas and channels has no message index, which @mcap/core's
        // indexed reader (Foxglove's) refuses ("Chunks without message indexes are not
        // currently supported") for every bag whose first message is at its start time.
        mcap.write_metadata(&mcap::records::Metadata {
            name: RISKSHARE_METADATA.into(),
            metadata: run.to_metadata(&writer.names),
        })
        .map_err(|e| writer.mcap_err(e))?;
        let mut schema_ids = BTreeMap::new();
        for ty in MsgType::ALL {
            let id = mcap
                .add_schema(ty.name(), "ros2msg", ty.schema_text().as_bytes())
                .map_err(|e| writer.mcap_err(e))?;
            schema_ids.insert(ty, id);
        }
        let add = |w: &mut BagWriter,
                   mcap: &mut mcap::Writer<BufWriter<File>>,
                   kind: MessageKind,
                   agent: &str|
         -> Result<u16, BagError> {
            let (topic, ty, qos) = (kind.topic(agent), kind.msg_type(), offered_qos(kind));
            let mut meta = BTreeMap::new();
            meta.insert("offered_qos_profiles".to_string(), qos.clone());
            let id = mcap
                .add_channel(schema_ids[&ty], &topic, "cdr", &meta)
                .map_err(|e| w.mcap_err(e))?;
            w.channels.insert(
                id,
                ChannelInfo {
                    topic,
                    ty,
                    qos,
                    sequence: 0,
                    count: 0,
                },
            );
            Ok(id)
        };
        writer.clock = add(&mut writer, &mut mcap, MessageKind::Clock, "")?;
        for (name, agent_spec) in agents {
            let accel = agent_spec.dynamics.is_double();
            let (cmd_kind, applied_kind) = MessageKind::commands(accel);
            let spec = add(&mut writer, &mut mcap, MessageKind::Spec, name)?;
            let odom = add(&mut writer, &mut mcap, MessageKind::Odom, name)?;
            let cmd = add(&mut writer, &mut mcap, cmd_kind, name)?;
            let risk = add(&mut writer, &mut mcap, MessageKind::Risk, name)?;
            let applied = if options.live {
                Some(add(&mut writer, &mut mcap, applied_kind, name)?)
            } else {
                None
            };
            writer.agents.push(AgentChannels {
                odom,
                cmd,
                accel,
                spec,
                risk,
                applied,
            });
        }
        if options.live {
            writer.diagnostics = Some(add(&mut writer, &mut mcap, MessageKind::Diagnostics, "")?);
            writer.parameter_events = Some(add(
                &mut writer,
                &mut mcap,
                MessageKind::ParameterEvents,
                "",
            )?);
        }
        if options.markers {
            writer.markers = Some(add(&mut writer, &mut mcap, MessageKind::Markers, "")?);
        }
        writer.inner = Some(mcap);
        // A live recording writes the specs the agents publish, as they arrive.
        for (k, (name, spec)) in agents.iter().enumerate().filter(|_| !options.live) {
            let msg = convert::spec_msg(name, 0, spec);
            let ch = writer.agents[k].spec;
            writer.write_on(ch, 0, &msg)?;
        }
        Ok(writer)
    }

    /// Creates the bag of trial `seed` of `scn` (as loaded, `--agents` applied) run with
    /// `kind`: the agents and their specs are those of the randomised trial. With
    /// [`BagOptions::markers`], every step recorded through [`StepSink::on_step`] also
    /// gets its markers, drawn from the trial's scene ([`MarkerScene::for_mission`]).
    pub fn for_trial(
        path: &Path,
        scn: &Scenario,
        kind: ControllerKind,
        seed: u64,
        options: BagOptions,
    ) -> Result<Self, BagError> {
        let trial = scn.for_trial(seed);
        let agents: Vec<(String, AgentSpec)> = trial
            .agents
            .iter()
            .map(|a| (a.name.clone(), a.spec.clone()))
            .collect();
        let mut writer =
            Self::create(path, &RunInfo::for_trial(scn, kind, seed), &agents, options)?;
        if options.markers {
            let names = agents.iter().map(|a| a.0.clone()).collect();
            writer.scene = Some((
                MarkerScene::for_mission(&trial, names, kind.params(&trial)),
                MarkerArray::default(),
            ));
        }
        Ok(writer)
    }

    fn mcap_err(&self, source: mcap::McapError) -> BagError {
        match source {
            mcap::McapError::Io(source) => BagError::Io {
                path: self.path.clone(),
                source,
            },
            source => BagError::Mcap {
                path: self.path.clone(),
                source,
            },
        }
    }

    /// The bag's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The agent names, in scenario order.
    pub fn agent_names(&self) -> &[String] {
        &self.names
    }

    fn agent(&self, agent: usize) -> Result<AgentChannels, BagError> {
        self.agents.get(agent).copied().ok_or_else(|| {
            BagError::Usage(format!(
                "agent index {agent} out of range ({} agents)",
                self.agents.len()
            ))
        })
    }

    /// Serializes `msg` and writes it on channel `channel` at `stamp_nanos`.
    fn write_on<T: Serialize>(
        &mut self,
        channel: u16,
        stamp_nanos: u64,
        msg: &T,
    ) -> Result<(), BagError> {
        let data = cdr::encode(msg).map_err(|e| BagError::Usage(e.to_string()))?;
        self.write_raw(channel, stamp_nanos, &data)
    }

    fn write_raw(&mut self, channel: u16, stamp_nanos: u64, data: &[u8]) -> Result<(), BagError> {
        if self.finished {
            return Err(BagError::Usage(format!(
                "{}: write after finish",
                self.path.display()
            )));
        }
        let info = self
            .channels
            .get_mut(&channel)
            .ok_or_else(|| BagError::Usage(format!("unknown channel {channel}")))?;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: info.sequence,
            log_time: stamp_nanos,
            publish_time: stamp_nanos,
        };
        info.sequence = info.sequence.wrapping_add(1);
        info.count += 1;
        self.time_bounds = Some(match self.time_bounds {
            None => (stamp_nanos, stamp_nanos),
            Some((a, b)) => (a.min(stamp_nanos), b.max(stamp_nanos)),
        });
        self.bytes_since_flush += data.len();
        let result = match self.inner.as_mut() {
            Some(w) => w.write_to_known_channel(&header, data),
            None => return Err(BagError::Usage("bag writer is not open".into())),
        };
        result.map_err(|e| self.mcap_err(e))
    }

    /// Writes `/clock` at `stamp_nanos`.
    pub fn write_clock(&mut self, stamp_nanos: u64) -> Result<(), BagError> {
        let msg = Clock {
            clock: Time::from_nanos(stamp_nanos),
        };
        self.write_on(self.clock, stamp_nanos, &msg)
    }

    /// Writes agent `agent`'s odometry (position m, velocity m/s) at `stamp_nanos`.
    pub fn write_odometry(
        &mut self,
        agent: usize,
        stamp_nanos: u64,
        position: Vec2,
        velocity: Vec2,
    ) -> Result<(), BagError> {
        let ch = self.agent(agent)?;
        let msg = convert::odometry(&self.names[agent], stamp_nanos, position, velocity);
        self.write_on(ch.odom, stamp_nanos, &msg)
    }

    /// Writes agent `agent`'s decision answering the observation stamped `stamp_nanos`:
    /// its `cmd_vel` (`cmd_accel` for a double integrator) and its `risk` state
    /// (`solve_time_us` as measured; 0 in-process).
    pub fn write_decision(
        &mut self,
        agent: usize,
        stamp_nanos: u64,
        decision: &Decision,
        solve_time_us: f64,
    ) -> Result<(), BagError> {
        let ch = self.agent(agent)?;
        if ch.accel {
            let cmd = convert::accel_command(stamp_nanos, decision.command);
            self.write_on(ch.cmd, stamp_nanos, &cmd)?;
        } else {
            let cmd = convert::command(stamp_nanos, decision.command);
            self.write_on(ch.cmd, stamp_nanos, &cmd)?;
        }
        let risk = convert::risk_state(
            &self.names[agent],
            stamp_nanos,
            decision,
            &self.names,
            solve_time_us,
        );
        self.write_on(ch.risk, stamp_nanos, &risk)
    }

    /// Writes a `RiskState` as an agent published it, at log time `log_nanos` (when the
    /// recorder received it).
    pub fn write_risk_msg(
        &mut self,
        agent: usize,
        log_nanos: u64,
        msg: &RiskStateMsg,
    ) -> Result<(), BagError> {
        let ch = self.agent(agent)?;
        self.write_on(ch.risk, log_nanos, msg)
    }

    /// The command channel of `agent`, if its commands are of the kind asked for
    /// (`accel`: `AccelStamped`), else a usage error naming both.
    fn cmd_channel(&self, agent: usize, accel: bool) -> Result<u16, BagError> {
        let ch = self.agent(agent)?;
        if ch.accel != accel {
            let kind = |a| MessageKind::commands(a).0.base_name();
            return Err(BagError::Usage(format!(
                "agent {} commands on {}, not {}",
                self.names[agent],
                kind(ch.accel),
                kind(accel)
            )));
        }
        Ok(ch.cmd)
    }

    /// Writes a `cmd_vel` as a single-integrator agent published it, at log time
    /// `log_nanos`.
    pub fn write_cmd_msg(
        &mut self,
        agent: usize,
        log_nanos: u64,
        msg: &TwistStamped,
    ) -> Result<(), BagError> {
        let ch = self.cmd_channel(agent, false)?;
        self.write_on(ch, log_nanos, msg)
    }

    /// Writes a `cmd_accel` as a double-integrator agent published it, at log time
    /// `log_nanos`.
    pub fn write_accel_msg(
        &mut self,
        agent: usize,
        log_nanos: u64,
        msg: &AccelStamped,
    ) -> Result<(), BagError> {
        let ch = self.cmd_channel(agent, true)?;
        self.write_on(ch, log_nanos, msg)
    }

    /// Writes a spec as an agent published it, at log time `log_nanos`.
    pub fn write_spec_msg(
        &mut self,
        agent: usize,
        log_nanos: u64,
        msg: &AgentSpecMsg,
    ) -> Result<(), BagError> {
        let ch = self.agent(agent)?;
        self.write_on(ch.spec, log_nanos, msg)
    }

    fn live_channel(&self, ch: Option<u16>, what: &str) -> Result<u16, BagError> {
        ch.ok_or_else(|| {
            BagError::Usage(format!("{what} needs a live recording (BagOptions::live)"))
        })
    }

    /// Live recordings: the command the simulator applied to `agent` at step
    /// `stamp_nanos` (`cmd_vel_applied`; `cmd_accel_applied` for a double integrator).
    pub fn write_applied(
        &mut self,
        agent: usize,
        stamp_nanos: u64,
        applied: Vec2,
    ) -> Result<(), BagError> {
        let agent = self.agent(agent)?;
        let ch = self.live_channel(agent.applied, "the applied command")?;
        if agent.accel {
            self.write_on(
                ch,
                stamp_nanos,
                &convert::accel_command(stamp_nanos, applied),
            )
        } else {
            self.write_on(ch, stamp_nanos, &convert::command(stamp_nanos, applied))
        }
    }

    /// Live recordings: the simulator's `/diagnostics` of step `stamp_nanos`.
    pub fn write_diagnostics(
        &mut self,
        stamp_nanos: u64,
        msg: &DiagnosticArray,
    ) -> Result<(), BagError> {
        let ch = self.live_channel(self.diagnostics, "/diagnostics")?;
        self.write_on(ch, stamp_nanos, msg)
    }

    /// The markers of the step `stamp_nanos` (`/riskshare/markers`); a usage error when
    /// the bag records none ([`BagOptions::markers`] off).
    pub fn write_markers(&mut self, stamp_nanos: u64, msg: &MarkerArray) -> Result<(), BagError> {
        let ch = self.markers.ok_or_else(|| {
            BagError::Usage(
                "the markers need BagOptions::markers (the bag has no marker topic)".into(),
            )
        })?;
        let mut data = std::mem::take(&mut self.marker_cdr);
        cdr::encode_marker_array_into(msg, &mut data);
        let written = self.write_raw(ch, stamp_nanos, &data);
        self.marker_cdr = data;
        written
    }

    /// Live recordings: a `/parameter_events` message, at log time `log_nanos`.
    pub fn write_parameter_event(
        &mut self,
        log_nanos: u64,
        msg: &ParameterEvent,
    ) -> Result<(), BagError> {
        let ch = self.live_channel(self.parameter_events, "/parameter_events")?;
        self.write_on(ch, log_nanos, msg)
    }

    /// Writes one whole step: `/clock`, every agent's odometry, then (unless
    /// `decisions` is empty, as on the final record) every agent's command and risk,
    /// all stamped `stamp_nanos`; then ends the step (see [`BagWriter::end_step`]).
    pub fn write_step(
        &mut self,
        stamp_nanos: u64,
        states: impl IntoIterator<Item = (Vec2, Vec2)>,
        decisions: &[Decision],
    ) -> Result<(), BagError> {
        self.write_step_messages(stamp_nanos, states, decisions)?;
        self.end_step()
    }

    /// [`BagWriter::write_step`] without ending the step.
    fn write_step_messages(
        &mut self,
        stamp_nanos: u64,
        states: impl IntoIterator<Item = (Vec2, Vec2)>,
        decisions: &[Decision],
    ) -> Result<(), BagError> {
        self.write_clock(stamp_nanos)?;
        let mut count = 0;
        for (k, (p, v)) in states.into_iter().enumerate() {
            self.write_odometry(k, stamp_nanos, p, v)?;
            count += 1;
        }
        if count != self.names.len() {
            return Err(BagError::Usage(format!(
                "step at {stamp_nanos} ns has {count} states for {} agents",
                self.names.len()
            )));
        }
        if !decisions.is_empty() {
            if decisions.len() != self.names.len() {
                return Err(BagError::Usage(format!(
                    "step at {stamp_nanos} ns has {} decisions for {} agents",
                    decisions.len(),
                    self.names.len()
                )));
            }
            for (k, d) in decisions.iter().enumerate() {
                self.write_decision(k, stamp_nanos, d, 0.0)?;
            }
        }
        Ok(())
    }

    /// Marks a step boundary: once enough data has accumulated, closes the chunk and
    /// flushes it to the OS, so that a killed recorder leaves whole, readable chunks.
    pub fn end_step(&mut self) -> Result<(), BagError> {
        if self.bytes_since_flush >= self.options.chunk_bytes {
            self.flush()?;
        }
        Ok(())
    }

    /// Closes the current chunk and flushes everything written so far to the OS.
    pub fn flush(&mut self) -> Result<(), BagError> {
        self.bytes_since_flush = 0;
        let result = match self.inner.as_mut() {
            Some(w) => w.flush(),
            None => return Ok(()),
        };
        result.map_err(|e| self.mcap_err(e))
    }

    /// rosbag2's bag metadata (version 8) as YAML, for the `rosbag2` metadata record.
    fn rosbag2_metadata_yaml(&self) -> String {
        let (start, end) = self.time_bounds.unwrap_or((0, 0));
        let channels: Vec<super::rosbag2::ChannelSummary<'_>> = self
            .channels
            .values()
            .map(|c| super::rosbag2::ChannelSummary {
                topic: &c.topic,
                ty: c.ty.name(),
                qos: &c.qos,
                count: c.count,
            })
            .collect();
        super::rosbag2::metadata_yaml(start, end, &channels, "jazzy")
    }

    /// Finishes the bag: the `rosbag2` metadata record, the summary (schemas, channels,
    /// statistics, chunk and metadata indexes, summary offsets), the footer, then flushes
    /// and syncs the file. Safe to call more than once (later calls do nothing), and what
    /// a SIGINT/SIGTERM handler should make the recording loop call.
    pub fn finish(&mut self) -> Result<(), BagError> {
        if self.finished {
            return Ok(());
        }
        self.finished = true;
        let yaml = self.rosbag2_metadata_yaml();
        let Some(mut w) = self.inner.take() else {
            return Ok(());
        };
        let mut meta = BTreeMap::new();
        meta.insert("serialized_metadata".to_string(), yaml);
        meta.insert("ROS_DISTRO".to_string(), "jazzy".to_string());
        w.write_metadata(&mcap::records::Metadata {
            name: ROSBAG2_METADATA.into(),
            metadata: meta,
        })
        .map_err(|e| self.mcap_err(e))?;
        w.finish().map_err(|e| self.mcap_err(e))?;
        let buf = w.into_inner();
        let file = buf.into_inner().map_err(|e| BagError::Io {
            path: self.path.clone(),
            source: e.into_error(),
        })?;
        file.sync_all().map_err(|source| BagError::Io {
            path: self.path.clone(),
            source,
        })
    }
}

impl StepSink for BagWriter {
    /// Records one step of the in-process runner (see [`BagWriter::write_step`]), its
    /// markers last when the writer has a scene ([`BagWriter::for_trial`]).
    fn on_step(&mut self, rec: &StepRecord<'_>) -> anyhow::Result<()> {
        self.write_step_messages(
            rec.stamp_nanos,
            rec.states.iter().map(|s| (s.position, s.velocity)),
            rec.decisions,
        )?;
        if let Some((scene, mut array)) = self.scene.take() {
            let views = crate::markers::record_views(rec.states, rec.decisions);
            scene.build_into(rec.stamp_nanos, &views, &mut array);
            let written = self.write_markers(rec.stamp_nanos, &array);
            self.scene = Some((scene, array));
            written?;
        }
        self.end_step()?;
        Ok(())
    }
}

/// Runs trial `seed` of `scn` in-process with `kind`, recording it to the bag `path`;
/// returns the live summary. This is `riskshare run ... --out BAG.mcap`.
pub fn record_trial(
    path: &Path,
    scn: &Scenario,
    kind: ControllerKind,
    seed: u64,
    options: BagOptions,
) -> anyhow::Result<crate::metrics::TrialSummary> {
    let mut bag = BagWriter::for_trial(path, scn, kind, seed, options)?;
    let summary = crate::runner::run_trial(scn, kind, seed, &mut bag)?;
    bag.finish()?;
    Ok(summary)
}

/// Where `riskshare run --out OUT --trials K` puts the bag of seed `seed`: `OUT` itself
/// for one trial; for several, `OUT` is a directory and the bag is
/// `OUT/<scenario>_<controller>_seed<seed>.mcap`.
pub fn trial_bag_path(
    out: &Path,
    trials: u64,
    scenario: &str,
    kind: ControllerKind,
    seed: u64,
) -> PathBuf {
    if trials <= 1 {
        out.to_path_buf()
    } else {
        out.join(format!("{scenario}_{}_seed{seed}.mcap", kind.name()))
    }
}

impl Drop for BagWriter {
    fn drop(&mut self) {
        if let Err(e) = self.finish() {
            tracing::error!("could not finish bag: {e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_topic_offers_the_nodes_qos() {
        let q = |kind| {
            super::super::rosbag2::parse_offered_qos(&offered_qos(kind))
                .expect("yaml")
                .remove(0)
        };
        let spec = q(MessageKind::Spec);
        assert_eq!(spec["durability"].as_u64(), Some(1));
        assert_eq!(spec["reliability"].as_u64(), Some(1));
        assert_eq!(q(MessageKind::Clock)["reliability"].as_u64(), Some(2));
        let events = q(MessageKind::ParameterEvents);
        assert_eq!(
            (events["depth"].as_u64(), events["durability"].as_u64()),
            (Some(1000), Some(2))
        );
    }

    #[test]
    fn run_info_round_trips_through_metadata() {
        let run = RunInfo {
            scenario: "swap6".into(),
            scenario_toml: "name = \"swap6\"\n".into(),
            agents_override: Some(4),
            seed: 42,
            controller: "risk".into(),
        };
        let names = vec!["a".to_string(), "b".to_string()];
        let m = run.to_metadata(&names);
        assert_eq!(RunInfo::from_metadata(&m), Ok((run, names)));
        let mut old = m.clone();
        old.insert("format".into(), "3".into());
        let e = RunInfo::from_metadata(&old).expect_err("format 3");
        assert!(e.contains("\"3\"") && e.contains("AgentSpec"), "{e}");
        let mut bad = m.clone();
        bad.insert("seed".into(), "x".into());
        assert!(
            RunInfo::from_metadata(&bad)
                .expect_err("bad seed")
                .contains("seed")
        );
    }
}
