//! MCAP bags in rosbag2's format: what every run records, and what reports, replays and
//! risk maps are computed from.
//!
//! # Layout
//! A bag is one `.mcap` file (no `metadata.yaml` directory around it): `ros2 bag info
//! BAG.mcap` / `ros2 bag play BAG.mcap` (add `-s mcap` on Humble), Foxglove, the `mcap`
//! CLI and `rosbags.rosbag2.Reader` all open the file directly, and the file alone is the
//! whole record: it carries its scenario, seed and controller in a `riskshare` metadata
//! record. The rosbag2 conventions it follows:
//! - header profile `ros2`; one schema per message type, encoding `ros2msg`, named like
//!   `nav_msgs/msg/Odometry`, holding the full definition text with dependencies
//!   ([`schemas`]);
//! - channels with message encoding `cdr` (little-endian, header `00 01 00 00`, see
//!   [`cdr`]) and metadata `offered_qos_profiles` (rosbag2's YAML with all nine keys);
//! - a `rosbag2` metadata record with key `serialized_metadata` (rosbag2's bag metadata,
//!   version 8: storage `mcap`, serialization `cdr`, per-topic counts, `ros_distro`),
//!   written when the bag is finished, like rosbag2 does on close;
//! - chunked (zstd), with message indexes, chunk indexes, statistics and summary offsets.
//!
//! Topics, all in sim time (nanoseconds): `/clock`, and for every agent `/<agent>/odom`
//! (`nav_msgs/Odometry`), `/<agent>/cmd_vel` (`geometry_msgs/TwistStamped`; for a double
//! integrator `/<agent>/cmd_accel`, `geometry_msgs/AccelStamped`), `/<agent>/spec`
//! (`riskshare_msgs/AgentSpec`), `/<agent>/risk` (`riskshare_msgs/RiskState`).
//! In-process bags log every message at its own stamp. Live bags (the simulator node's,
//! [`BagOptions::live`]) hold what each agent published as it arrived (log time = the
//! sim time of arrival), every node's `/parameter_events`, and the simulator's own view:
//! `/<agent>/cmd_vel_applied` (`cmd_accel_applied` for a double integrator) and
//! `/diagnostics`.

pub mod add_markers;
pub mod cdr;
pub mod check;
pub mod convert;
pub mod reader;
pub mod replay;
pub mod rosbag2;
pub mod schemas;
pub mod writer;

pub use reader::{BagMessage, BagReader, BagRecord};

pub use replay::{RecoveredTrial, Trace, read_trace, trial_from_bag};
pub use schemas::MsgType;
pub use writer::{BagOptions, BagWriter, RunInfo, record_trial, trial_bag_path};

use std::path::PathBuf;

/// Name of the MCAP metadata record that makes a bag self-contained.
pub const RISKSHARE_METADATA: &str = "riskshare";
/// Name of rosbag2's own metadata record.
pub const ROSBAG2_METADATA: &str = "rosbag2";

/// Everything that can go wrong writing or reading a bag.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// The file could not be opened, created, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The bag.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file does not start with the MCAP magic bytes.
    #[error("{path}: not an MCAP file (it does not start with the MCAP magic bytes)")]
    NotMcap {
        /// The file.
        path: PathBuf,
    },
    /// The file ends in the middle of a record or chunk (e.g. the recorder was killed).
    #[error(
        "{path}: truncated MCAP file: it ends inside a record after {messages_read} complete \
         messages (last log time {last_log_time_ns:?} ns); the rest is lost"
    )]
    Truncated {
        /// The bag.
        path: PathBuf,
        /// How many messages were read before the cut.
        messages_read: u64,
        /// The log time of the last complete message, if any.
        last_log_time_ns: Option<u64>,
    },
    /// The file is MCAP but malformed (bad CRC, bad record, ...).
    #[error("{path}: invalid MCAP data: {source}")]
    Mcap {
        /// The bag.
        path: PathBuf,
        /// What the MCAP library found.
        source: mcap::McapError,
    },
    /// A message on a channel whose schema riskshare cannot decode.
    #[error(
        "{path}: topic {topic} has schema {schema:?} (encoding {encoding:?}), which riskshare \
         does not know (known: Odometry, TwistStamped, AccelStamped, Clock, AgentSpec, \
         RiskState, ParameterEvent, DiagnosticArray, MarkerArray as ros2msg)"
    )]
    UnknownSchema {
        /// The bag.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The schema name.
        schema: String,
        /// The schema encoding.
        encoding: String,
    },
    /// A message refers to a channel the file never defined.
    #[error("{path}: message on channel {channel} which was never defined")]
    UnknownChannel {
        /// The bag.
        path: PathBuf,
        /// The channel id.
        channel: u16,
    },
    /// A message's bytes do not decode as its schema's type.
    #[error("{path}: message {sequence} on {topic}: {source}")]
    Decode {
        /// The bag.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The message's sequence number.
        sequence: u32,
        /// The decoding error.
        source: cdr::CdrError,
    },
    /// The bag's contents are inconsistent with what riskshare writes.
    #[error("{path}: {what}")]
    Content {
        /// The bag.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// The writer was used wrongly (an agent index out of range, a finished bag, ...).
    #[error("bag writer: {0}")]
    Usage(String),
}
