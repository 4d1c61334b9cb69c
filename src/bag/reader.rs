//! [`BagReader`]: streams the messages of a bag, decoded into the [`crate::msgs`] types.
//!
//! The reader goes through the file front to back, chunk by chunk, and never needs the
//! summary section, so it reads a bag whose recorder was killed as far as the last
//! complete chunk and then reports [`BagError::Truncated`] with what it read. Every
//! chunk's CRC is checked before any of its messages is handed out, and memory stays
//! bounded by one chunk.

use super::schemas::MsgType;
use super::writer::RunInfo;
use super::{BagError, RISKSHARE_METADATA, cdr};
use crate::msgs::{
    AccelStamped, AgentSpecMsg, Clock, DiagnosticArray, MarkerArray, Odometry, ParameterEvent,
    RiskStateMsg, TwistStamped,
};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// A decoded message of one of the types riskshare records.
#[derive(Clone, Debug, PartialEq)]
pub enum BagMessage {
    /// `rosgraph_msgs/Clock`.
    Clock(Clock),
    /// `nav_msgs/Odometry` (boxed: two covariance matrices make it large).
    Odometry(Box<Odometry>),
    /// `geometry_msgs/TwistStamped`.
    TwistStamped(TwistStamped),
    /// `geometry_msgs/AccelStamped` (a double integrator's command).
    AccelStamped(AccelStamped),
    /// `riskshare_msgs/AgentSpec`.
    AgentSpec(AgentSpecMsg),
    /// `riskshare_msgs/RiskState` (boxed: the largest message).
    RiskState(Box<RiskStateMsg>),
    /// `rcl_interfaces/ParameterEvent`.
    ParameterEvent(Box<ParameterEvent>),
    /// `diagnostic_msgs/DiagnosticArray`.
    DiagnosticArray(Box<DiagnosticArray>),
    /// `visualization_msgs/MarkerArray` (`/riskshare/markers`).
    MarkerArray(Box<MarkerArray>),
}

/// One message of a bag, as raw CDR bytes with its channel's description.
#[derive(Clone, Debug, PartialEq)]
pub struct RawRecord {
    /// The topic.
    pub topic: String,
    /// The schema (type) name, e.g. `nav_msgs/msg/Odometry`.
    pub schema_name: String,
    /// The schema encoding (`ros2msg` for rosbag2 bags).
    pub schema_encoding: String,
    /// The channel's message encoding (`cdr`).
    pub message_encoding: String,
    /// The channel's `offered_qos_profiles` YAML, if any.
    pub offered_qos_profiles: Option<String>,
    /// Log time (ns; sim time in riskshare bags).
    pub log_time: u64,
    /// Publish time (ns).
    pub publish_time: u64,
    /// Per-channel sequence number.
    pub sequence: u32,
    /// The serialized message, encapsulation header included.
    pub data: Vec<u8>,
}

/// One decoded message of a bag.
#[derive(Clone, Debug, PartialEq)]
pub struct BagRecord {
    /// The topic.
    pub topic: String,
    /// The message type.
    pub ty: MsgType,
    /// Log time (ns; sim time in riskshare bags).
    pub log_time: u64,
    /// Publish time (ns).
    pub publish_time: u64,
    /// Per-channel sequence number.
    pub sequence: u32,
    /// The message.
    pub message: BagMessage,
}

#[derive(Clone, Debug)]
struct ChannelDef {
    topic: String,
    schema_id: u16,
    message_encoding: String,
    metadata: BTreeMap<String, String>,
}

/// Streams the messages of an MCAP bag, in file order.
pub struct BagReader {
    path: PathBuf,
    file: File,
    lin: LinearReader,
    schemas: HashMap<u16, (String, String)>,
    channels: HashMap<u16, ChannelDef>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    topics: Option<BTreeSet<String>>,
    pending: Option<RawRecord>,
    messages_read: u64,
    last_log_time: Option<u64>,
    done: bool,
}

impl BagReader {
    /// Opens a bag and reads up to its first message, so that the metadata records that
    /// precede the messages (riskshare's [`RunInfo`]) are available at once.
    pub fn open(path: &Path) -> Result<Self, BagError> {
        let io = |source| BagError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut file = File::open(path).map_err(io)?;
        let mut magic = [0u8; 8];
        let mut got = 0;
        while got < magic.len() {
            match file.read(&mut magic[got..]).map_err(io)? {
                0 => break,
                n => got += n,
            }
        }
        if got < magic.len() || magic != mcap::MAGIC {
            return Err(BagError::NotMcap {
                path: path.to_path_buf(),
            });
        }
        file.seek(SeekFrom::Start(0)).map_err(io)?;
        let lin = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_prevalidate_chunk_crcs(true)
                // A record longer than this is corruption, not data riskshare writes.
                .with_record_length_limit(256 * 1024 * 1024),
        );
        let mut reader = BagReader {
            path: path.to_path_buf(),
            file,
            lin,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            metadata: Vec::new(),
            topics: None,
            pending: None,
            messages_read: 0,
            last_log_time: None,
            done: false,
        };
        reader.pending = reader.read_next_raw()?;
        Ok(reader)
    }

    /// Only hand out messages on these topics (the others are skipped undecoded).
    pub fn with_topics<I: IntoIterator<Item = String>>(mut self, topics: I) -> Self {
        self.topics = Some(topics.into_iter().collect());
        self
    }

    /// The bag's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The metadata records read so far, in file order.
    pub fn metadata(&self) -> &[(String, BTreeMap<String, String>)] {
        &self.metadata
    }

    /// The run this bag records (its `riskshare` metadata record) and its agent names.
    pub fn run_info(&self) -> Result<(RunInfo, Vec<String>), BagError> {
        let record = self
            .metadata
            .iter()
            .find(|(name, _)| name == RISKSHARE_METADATA)
            .ok_or_else(|| BagError::Content {
                path: self.path.clone(),
                what: "no riskshare metadata record: this bag was not written by riskshare".into(),
            })?;
        RunInfo::from_metadata(&record.1).map_err(|what| BagError::Content {
            path: self.path.clone(),
            what,
        })
    }

    /// How many messages have been handed out.
    pub fn messages_read(&self) -> u64 {
        self.messages_read
    }

    fn mcap_err(&self, source: mcap::McapError) -> BagError {
        match source {
            mcap::McapError::UnexpectedEof => BagError::Truncated {
                path: self.path.clone(),
                messages_read: self.messages_read,
                last_log_time_ns: self.last_log_time,
            },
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

    /// Reads records until the next message (or the end), remembering schemas, channels
    /// and metadata on the way.
    fn read_next_raw(&mut self) -> Result<Option<RawRecord>, BagError> {
        if self.done {
            return Ok(None);
        }
        loop {
            let event = match self.lin.next_event() {
                None => {
                    self.done = true;
                    return Ok(None);
                }
                Some(Err(e)) => {
                    self.done = true;
                    return Err(self.mcap_err(e));
                }
                Some(Ok(event)) => event,
            };
            match event {
                LinearReadEvent::ReadRequest(n) => {
                    let buf = self.lin.insert(n);
                    let read = match self.file.read(buf) {
                        Ok(read) => read,
                        Err(source) => {
                            self.done = true;
                            return Err(BagError::Io {
                                path: self.path.clone(),
                                source,
                            });
                        }
                    };
                    self.lin.notify_read(read);
                }
                LinearReadEvent::Record { opcode, data } => {
                    let record = match mcap::parse_record(opcode, data) {
                        Ok(r) => r,
                        Err(e) => {
                            self.done = true;
                            let path = self.path.clone();
                            return Err(BagError::Mcap { path, source: e });
                        }
                    };
                    match record {
                        mcap::records::Record::Schema { header, .. } => {
                            self.schemas
                                .insert(header.id, (header.name, header.encoding));
                        }
                        mcap::records::Record::Channel(c) => {
                            self.channels.insert(
                                c.id,
                                ChannelDef {
                                    topic: c.topic,
                                    schema_id: c.schema_id,
                                    message_encoding: c.message_encoding,
                                    metadata: c.metadata,
                                },
                            );
                        }
                        mcap::records::Record::Metadata(m) => {
                            self.metadata.push((m.name, m.metadata));
                        }
                        mcap::records::Record::Message { header, data } => {
                            let Some(ch) = self.channels.get(&header.channel_id) else {
                                self.done = true;
                                return Err(BagError::UnknownChannel {
                                    path: self.path.clone(),
                                    channel: header.channel_id,
                                });
                            };
                            let (schema_name, schema_encoding) =
                                self.schemas.get(&ch.schema_id).cloned().unwrap_or_default();
                            return Ok(Some(RawRecord {
                                topic: ch.topic.clone(),
                                schema_name,
                                schema_encoding,
                                message_encoding: ch.message_encoding.clone(),
                                offered_qos_profiles: ch
                                    .metadata
                                    .get("offered_qos_profiles")
                                    .cloned(),
                                log_time: header.log_time,
                                publish_time: header.publish_time,
                                sequence: header.sequence,
                                data: data.into_owned(),
                            }));
                        }
                        // Summary, indexes, data end, footer: not needed for streaming.
                        _ => {}
                    }
                }
            }
        }
    }

    /// The next message on a selected topic, undecoded.
    pub fn next_raw(&mut self) -> Option<Result<RawRecord, BagError>> {
        loop {
            let next = match self.pending.take() {
                Some(r) => Ok(Some(r)),
                None => self.read_next_raw(),
            };
            match next {
                Ok(None) => return None,
                Err(e) => return Some(Err(e)),
                Ok(Some(r)) => {
                    if let Some(t) = &self.topics
                        && !t.contains(&r.topic)
                    {
                        continue;
                    }
                    self.messages_read += 1;
                    self.last_log_time = Some(r.log_time);
                    return Some(Ok(r));
                }
            }
        }
    }

    /// Decodes a raw record by its schema.
    pub fn decode(&self, raw: RawRecord) -> Result<BagRecord, BagError> {
        let ty = match MsgType::from_name(&raw.schema_name) {
            Some(ty) if raw.schema_encoding == "ros2msg" && raw.message_encoding == "cdr" => ty,
            _ => {
                return Err(BagError::UnknownSchema {
                    path: self.path.clone(),
                    topic: raw.topic,
                    schema: raw.schema_name,
                    encoding: format!("{} / {}", raw.schema_encoding, raw.message_encoding),
                });
            }
        };
        let decode_err = |source| BagError::Decode {
            path: self.path.clone(),
            topic: raw.topic.clone(),
            sequence: raw.sequence,
            source,
        };
        let message = match ty {
            MsgType::Clock => BagMessage::Clock(cdr::decode(&raw.data).map_err(decode_err)?),
            MsgType::Odometry => {
                BagMessage::Odometry(Box::new(cdr::decode(&raw.data).map_err(decode_err)?))
            }
            MsgType::TwistStamped => {
                BagMessage::TwistStamped(cdr::decode(&raw.data).map_err(decode_err)?)
            }
            MsgType::AccelStamped => {
                BagMessage::AccelStamped(cdr::decode(&raw.data).map_err(decode_err)?)
            }
            MsgType::AgentSpec => {
                BagMessage::AgentSpec(cdr::decode(&raw.data).map_err(decode_err)?)
            }
            MsgType::RiskState => {
                BagMessage::RiskState(Box::new(cdr::decode(&raw.data).map_err(decode_err)?))
            }
            MsgType::ParameterEvent => {
                BagMessage::ParameterEvent(Box::new(cdr::decode(&raw.data).map_err(decode_err)?))
            }
            MsgType::DiagnosticArray => {
                BagMessage::DiagnosticArray(Box::new(cdr::decode(&raw.data).map_err(decode_err)?))
            }
            MsgType::MarkerArray => {
                BagMessage::MarkerArray(Box::new(cdr::decode(&raw.data).map_err(decode_err)?))
            }
        };
        Ok(BagRecord {
            topic: raw.topic,
            ty,
            log_time: raw.log_time,
            publish_time: raw.publish_time,
            sequence: raw.sequence,
            message,
        })
    }
}

impl Iterator for BagReader {
    type Item = Result<BagRecord, BagError>;

    /// The next decoded message; after an error, the iteration ends.
    fn next(&mut self) -> Option<Self::Item> {
        let raw = match self.next_raw()? {
            Ok(raw) => raw,
            Err(e) => return Some(Err(e)),
        };
        let result = self.decode(raw);
        if result.is_err() {
            self.done = true;
            self.pending = None;
        }
        Some(result)
    }
}

/// Totals from a finished bag's summary section.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BagStats {
    /// Number of messages.
    pub message_count: u64,
    /// Earliest log time (ns).
    pub start_ns: u64,
    /// Latest log time (ns).
    pub end_ns: u64,
}

/// Reads the statistics of a finished bag from its summary section (without reading
/// the messages). `Ok(None)` for a bag with no summary or statistics (e.g. truncated).
pub fn bag_stats(path: &Path) -> Result<Option<BagStats>, BagError> {
    let io = |source| BagError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut file = File::open(path).map_err(io)?;
    let len = file.seek(SeekFrom::End(0)).map_err(io)?;
    // Footer record: opcode (1) + length (8) + summary_start, summary_offset_start (8 + 8)
    // + crc (4), then the end magic (8).
    const TAIL: u64 = 1 + 8 + 8 + 8 + 4 + 8;
    if len < TAIL + 8 {
        return Ok(None);
    }
    file.seek(SeekFrom::Start(len - TAIL)).map_err(io)?;
    let mut tail = [0u8; TAIL as usize];
    file.read_exact(&mut tail).map_err(io)?;
    if &tail[29..] != mcap::MAGIC || tail[0] != mcap::records::op::FOOTER {
        return Ok(None);
    }
    let mut start = [0u8; 8];
    start.copy_from_slice(&tail[9..17]);
    let summary_start = u64::from_le_bytes(start);
    if summary_start == 0 || summary_start >= len - TAIL {
        return Ok(None);
    }
    file.seek(SeekFrom::Start(summary_start)).map_err(io)?;
    let mut summary = vec![0u8; (len - TAIL - summary_start) as usize];
    file.read_exact(&mut summary).map_err(io)?;
    for record in mcap::read::LinearReader::sans_magic(&summary) {
        match record {
            Ok(mcap::records::Record::Statistics(s)) => {
                return Ok(Some(BagStats {
                    message_count: s.message_count,
                    start_ns: s.message_start_time,
                    end_ns: s.message_end_time,
                }));
            }
            Ok(_) => {}
            Err(source) => {
                return Err(BagError::Mcap {
                    path: path.to_path_buf(),
                    source,
                });
            }
        }
    }
    Ok(None)
}
