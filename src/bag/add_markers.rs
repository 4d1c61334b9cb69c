//! `riskshare markers BAG --out BAG2`: a copy of a bag recorded without
//! `/riskshare/markers` (an older bag, `--markers off`) with the marker topic added.
//!
//! Every message of `BAG` is copied unchanged (topic, schema text, channel metadata, log
//! and publish time, sequence number, bytes) and in the same order; the `riskshare`
//! metadata record is copied, the `rosbag2` one rewritten with the added topic's count.
//! Each step's `MarkerArray` is drawn by [`crate::markers`] from the states and
//! decisions the bag holds ([`super::read_trace`], the same decisions `riskshare report`
//! scores) and written after the step's last message, with log time = publish time =
//! the step's stamp: where and as a recording with markers on writes it.

use super::{MsgType, RISKSHARE_METADATA, ROSBAG2_METADATA, cdr, read_trace};
use crate::cli::bad;
use crate::markers::{MarkerScene, decided_views};
use crate::msgs::MarkerArray;
use crate::runner::ControllerKind;
use crate::topics::MessageKind;
use anyhow::Context as _;
use clap::ValueEnum as _;
use std::collections::BTreeMap;
use std::io::{BufWriter, IsTerminal};
use std::path::{Path, PathBuf};

/// Command line of `riskshare markers`.
#[derive(Clone, Debug, clap::Args)]
pub struct MarkersArgs {
    /// The bag without markers.
    pub bag: PathBuf,
    /// The new bag (must not exist).
    #[arg(long)]
    pub out: PathBuf,
}

/// What [`add_markers`] wrote.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AddedMarkers {
    /// Messages copied from the input.
    pub copied: u64,
    /// Marker arrays added (one per recorded step).
    pub markers: u64,
}

/// `riskshare markers`: [`add_markers`] with a progress bar on a terminal and a
/// one-line account on stderr.
pub fn cli_markers(args: &MarkersArgs) -> anyhow::Result<()> {
    let done = add_markers(&args.bag, &args.out, std::io::stderr().is_terminal())?;
    eprintln!(
        "{}: {} messages copied, {} marker arrays added on {}",
        args.out.display(),
        done.copied,
        done.markers,
        MessageKind::Markers.topic("")
    );
    Ok(())
}

/// Writes `output`: `input` with `/riskshare/markers` added (see the module). Refused,
/// before anything is written, when `output` exists, `input` is truncated or unfinished,
/// or already has markers; `output` is removed again if writing it fails.
pub fn add_markers(input: &Path, output: &Path, progress: bool) -> anyhow::Result<AddedMarkers> {
    if output.exists() {
        return Err(bad(format!(
            "{} exists; riskshare markers writes a new bag and overwrites nothing",
            output.display()
        )));
    }
    let bytes = std::fs::read(input).map_err(|e| bad(format!("{}: {e}", input.display())))?;
    let summary = mcap::Summary::read(&bytes)
        .map_err(|e| bad(format!("{}: not a readable MCAP bag: {e}", input.display())))?
        .ok_or_else(|| {
            bad(format!(
                "{}: the bag has no summary (truncated or unfinished); markers are added to \
                 finished bags only",
                input.display()
            ))
        })?;
    let marker_topic = MessageKind::Markers.topic("");
    if summary.channels.values().any(|c| c.topic == marker_topic) {
        return Err(bad(format!(
            "{}: the bag already has {marker_topic}",
            input.display()
        )));
    }
    let trace = read_trace(input).map_err(|e| bad(e.to_string()))?;
    if let Some(why) = &trace.truncated {
        return Err(bad(format!("{}: {why}", input.display())));
    }
    let kind = ControllerKind::from_str(&trace.run.controller, true).map_err(|_| {
        bad(format!(
            "{}: unknown controller {:?} in the riskshare metadata",
            input.display(),
            trace.run.controller
        ))
    })?;
    let scene = MarkerScene::for_mission(
        &trace.scenario,
        trace.names.clone(),
        kind.params(&trace.scenario),
    );
    let total = summary
        .stats
        .as_ref()
        .map_or(0, |s| s.message_count + trace.steps.len() as u64);
    let file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(output)
        .with_context(|| format!("creating {}", output.display()))?;
    let result = copy_with_markers(
        &bytes,
        &summary,
        &trace.steps,
        &scene,
        file,
        progress.then_some(total),
    );
    if result.is_err() {
        let _ = std::fs::remove_file(output);
    }
    result.with_context(|| format!("writing {}", output.display()))
}

struct OutChannel {
    topic: String,
    ty: String,
    qos: String,
    count: u64,
}

fn copy_with_markers(
    bytes: &[u8],
    summary: &mcap::Summary,
    steps: &[super::replay::TraceStep],
    scene: &MarkerScene,
    file: std::fs::File,
    progress: Option<u64>,
) -> anyhow::Result<AddedMarkers> {
    let bar = progress.map(|n| {
        let b = indicatif::ProgressBar::new(n);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "adding markers [{bar:40}] {pos}/{len} messages, {eta} left",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .library(concat!("riskshare-", env!("CARGO_PKG_VERSION")))
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .chunk_size(Some(256 * 1024))
        .disable_seeking(true)
        .create(BufWriter::new(file))?;
    // The metadata records of the input: `riskshare` is copied before any message (the
    // reader needs it first), `rosbag2` is rewritten at the end.
    let mut distro = "jazzy".to_string();
    for index in &summary.metadata_indexes {
        let m = mcap::read::metadata(bytes, index)?;
        if m.name == ROSBAG2_METADATA {
            if let Some(d) = m.metadata.get("ROS_DISTRO") {
                distro.clone_from(d);
            }
        } else if m.name == RISKSHARE_METADATA {
            w.write_metadata(&m)?;
        }
    }
    let mut schemas: BTreeMap<u16, u16> = BTreeMap::new();
    let mut channels: BTreeMap<u16, u16> = BTreeMap::new();
    let mut out: BTreeMap<u16, OutChannel> = BTreeMap::new();
    // The marker channel, added after the input's own (registered lazily, in file order).
    let mut marker_channel: Option<u16> = None;
    let mut marker_sequence = 0u32;
    let mut array = MarkerArray::default();
    let mut data = Vec::new();
    let mut next_step = 0usize;
    let mut copied = 0u64;
    let mut bounds: Option<(u64, u64)> = None;
    let mut note = |t: u64| {
        bounds = Some(bounds.map_or((t, t), |(a, b)| (a.min(t), b.max(t))));
    };
    let mut write_markers_until = |w: &mut mcap::Writer<BufWriter<std::fs::File>>,
                                   out: &mut BTreeMap<u16, OutChannel>,
                                   limit: Option<u64>,
                                   note: &mut dyn FnMut(u64)|
     -> anyhow::Result<()> {
        while let Some(step) = steps.get(next_step) {
            if limit.is_some_and(|t| step.stamp_nanos >= t) {
                break;
            }
            let ch = match marker_channel {
                Some(c) => c,
                None => {
                    let ty = MsgType::MarkerArray;
                    let schema = w.add_schema(ty.name(), "ros2msg", ty.schema_text().as_bytes())?;
                    let qos = super::writer::offered_qos(MessageKind::Markers);
                    let mut meta = BTreeMap::new();
                    meta.insert("offered_qos_profiles".to_string(), qos.clone());
                    let topic = MessageKind::Markers.topic("");
                    let c = w.add_channel(schema, &topic, "cdr", &meta)?;
                    out.insert(
                        c,
                        OutChannel {
                            topic,
                            ty: ty.name().to_string(),
                            qos,
                            count: 0,
                        },
                    );
                    marker_channel = Some(c);
                    c
                }
            };
            let views = decided_views(&step.states, &step.decisions, &step.decided);
            scene.build_into(step.stamp_nanos, &views, &mut array);
            cdr::encode_marker_array_into(&array, &mut data);
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: marker_sequence,
                    log_time: step.stamp_nanos,
                    publish_time: step.stamp_nanos,
                },
                &data,
            )?;
            marker_sequence = marker_sequence.wrapping_add(1);
            if let Some(c) = out.get_mut(&ch) {
                c.count += 1;
            }
            note(step.stamp_nanos);
            next_step += 1;
        }
        Ok(())
    };
    for msg in mcap::MessageStream::new(bytes)? {
        let msg = msg?;
        // The markers of every step before this message's log time come first: a step's
        // markers follow its last message.
        write_markers_until(&mut w, &mut out, Some(msg.log_time), &mut note)?;
        let in_channel = msg.channel.id;
        let ch = match channels.get(&in_channel) {
            Some(&c) => c,
            None => {
                let schema_id = match &msg.channel.schema {
                    Some(s) => match schemas.get(&s.id) {
                        Some(&id) => id,
                        None => {
                            let id = w.add_schema(&s.name, &s.encoding, &s.data)?;
                            schemas.insert(s.id, id);
                            id
                        }
                    },
                    None => 0,
                };
                let c = w.add_channel(
                    schema_id,
                    &msg.channel.topic,
                    &msg.channel.message_encoding,
                    &msg.channel.metadata,
                )?;
                channels.insert(in_channel, c);
                out.insert(
                    c,
                    OutChannel {
                        topic: msg.channel.topic.clone(),
                        ty: msg
                            .channel
                            .schema
                            .as_ref()
                            .map(|s| s.name.clone())
                            .unwrap_or_default(),
                        qos: msg
                            .channel
                            .metadata
                            .get("offered_qos_profiles")
                            .cloned()
                            .unwrap_or_default(),
                        count: 0,
                    },
                );
                c
            }
        };
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: msg.sequence,
                log_time: msg.log_time,
                publish_time: msg.publish_time,
            },
            &msg.data,
        )?;
        if let Some(c) = out.get_mut(&ch) {
            c.count += 1;
        }
        note(msg.log_time);
        copied += 1;
        if let Some(b) = &bar {
            b.inc(1);
        }
    }
    write_markers_until(&mut w, &mut out, None, &mut note)?;
    let markers = out
        .values()
        .filter(|c| c.topic == MessageKind::Markers.topic(""))
        .map(|c| c.count)
        .sum();
    let (start, end) = bounds.unwrap_or((0, 0));
    let list: Vec<super::rosbag2::ChannelSummary<'_>> = out
        .values()
        .map(|c| super::rosbag2::ChannelSummary {
            topic: &c.topic,
            ty: &c.ty,
            qos: &c.qos,
            count: c.count,
        })
        .collect();
    let mut meta = BTreeMap::new();
    meta.insert(
        "serialized_metadata".to_string(),
        super::rosbag2::metadata_yaml(start, end, &list, &distro),
    );
    meta.insert("ROS_DISTRO".to_string(), distro.clone());
    w.write_metadata(&mcap::records::Metadata {
        name: ROSBAG2_METADATA.into(),
        metadata: meta,
    })?;
    w.finish()?;
    let file = w
        .into_inner()
        .into_inner()
        .map_err(|e| anyhow::anyhow!("flushing: {}", e.error()))?;
    file.sync_all()?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    Ok(AddedMarkers { copied, markers })
}
