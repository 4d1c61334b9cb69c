//! `riskshare replay BAG`: republishes a recorded bag onto DDS with its recorded timing,
//! like `ros2 bag play --clock`.
//!
//! - **Timing**: the message with log time `t` is published `(t - t0) / rate` seconds of
//!   wall time after the start of the pass (`t0`: the first log time of the bag), in file
//!   order. `--loop` starts the next pass when one ends.
//! - **`/clock`**: the player owns it. At every new log time it publishes `/clock` =
//!   that log time (sim time) before the messages stamped with it, so a subscriber sees
//!   one clock whichever `--topics` are chosen. The bag's own `/clock` channel (in
//!   riskshare bags: one message per step, equal to its log time) is therefore not
//!   republished; `--no-clock` turns the player's clock off.
//! - **QoS**: each topic is offered with the QoS its channel's `offered_qos_profiles`
//!   metadata records (rosbag2's YAML, numeric or named policies; several recorded
//!   publishers are combined as rosbag2 does: reliable / transient local only if all of
//!   them were). Without usable metadata, the nodes' QoS for that kind of topic
//!   ([`MessageKind::qos`]) is used.
//! - **Discovery** stays on this host by default, as for the nodes
//!   ([`crate::ros::context`]). Volatile topics reach only subscribers that are matched
//!   when a message is published: `--wait-for TOPIC` holds the start until that topic
//!   has a subscriber, `--delay S` waits a fixed time. DDS matches each side on its
//!   own, and `--wait-for` sees the player's side: a reliable subscriber recovers what
//!   it missed while its own side of the match completed, a best-effort one (any
//!   `/clock` reader) can lose the first samples.
//!
//! Messages are decoded with [`crate::bag::BagReader`] and published as the typed
//! [`crate::msgs`] mirrors, whose CDR is the recorded bytes (f64 survive exactly). A
//! channel whose schema riskshare does not know is skipped with a warning.

use crate::bag::{BagError, BagMessage, BagReader, MsgType};
use crate::msgs::{
    AccelStamped, AgentSpecMsg, Clock, DiagnosticArray, MarkerArray, Odometry, ParameterEvent,
    RiskStateMsg, Time, TwistStamped,
};
use crate::ros::agent::shutdown_signal;
use crate::ros::{self, DdsKind, DiscoveryRange, MessageKind, RosContextConfig};
use anyhow::{Context as _, bail};
use indicatif::{ProgressBar, ProgressStyle};
use ros2_client::qos::{Durability, History, Liveliness, QosProfile, Reliability, WhenFull};
use ros2_client::{MessageTypeName, Name, Node, NodeOptions, Publisher};
use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Command line of `riskshare replay`.
#[derive(Clone, Debug, clap::Args)]
pub struct ReplayArgs {
    /// The bag (an MCAP file written by riskshare, or any rosbag2 MCAP bag of the same
    /// message types).
    pub bag: PathBuf,
    /// Playback speed: log-time differences are divided by this (2 = twice as fast).
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// Start again from the beginning at the end of the bag, until Ctrl-C.
    #[arg(long = "loop")]
    pub looped: bool,
    /// Only these topics (default: every topic of the bag).
    #[arg(long, num_args = 1.., value_name = "TOPIC")]
    pub topics: Vec<String>,
    /// Do not publish `/clock`.
    #[arg(long)]
    pub no_clock: bool,
    /// Before playing, wait until each of these topics has a subscriber that has matched
    /// the replay's publisher too (a reliable one once it has acknowledged, a best-effort
    /// one from its match), so that it gets the first message.
    #[arg(long, num_args = 1.., value_name = "TOPIC")]
    pub wait_for: Vec<String>,
    /// Seconds `--wait-for` waits at most before giving up with an error.
    #[arg(long, default_value_t = 30.0)]
    pub wait_timeout: f64,
    /// Seconds to wait after creating the publishers, before the first message.
    #[arg(long, default_value_t = 0.0)]
    pub delay: f64,
    /// DDS discovery range (default: loopback, or ROS_AUTOMATIC_DISCOVERY_RANGE).
    #[arg(long, value_enum)]
    pub discovery: Option<DiscoveryRange>,
}

/// One topic of a bag, from a scan of its messages.
#[derive(Clone, Debug, PartialEq)]
pub struct TopicInfo {
    /// The schema (type) name, e.g. `nav_msgs/msg/Odometry`.
    pub schema_name: String,
    /// The type, if riskshare can decode it.
    pub ty: Option<MsgType>,
    /// The channel's `offered_qos_profiles` YAML, if any.
    pub offered_qos_profiles: Option<String>,
    /// Number of messages.
    pub count: u64,
}

/// What a bag holds: its topics, message count and time span.
#[derive(Clone, Debug, PartialEq)]
pub struct BagIndex {
    /// Every topic with at least one message.
    pub topics: BTreeMap<String, TopicInfo>,
    /// Number of messages.
    pub messages: u64,
    /// First and last log time (ns), if there is any message.
    pub span_ns: Option<(u64, u64)>,
    /// Why the bag ends early, if it is truncated (the index covers what was read).
    pub truncated: Option<String>,
}

/// Reads every message of the bag (undecoded) and indexes its topics. A truncated bag
/// is indexed up to the cut (see [`BagIndex::truncated`]); any other error fails.
pub fn scan(path: &Path) -> Result<BagIndex, BagError> {
    let mut reader = BagReader::open(path)?;
    let mut index = BagIndex {
        topics: BTreeMap::new(),
        messages: 0,
        span_ns: None,
        truncated: None,
    };
    while let Some(next) = reader.next_raw() {
        let raw = match next {
            Ok(raw) => raw,
            Err(e @ BagError::Truncated { .. }) => {
                index.truncated = Some(e.to_string());
                break;
            }
            Err(e) => return Err(e),
        };
        index.messages += 1;
        index.span_ns = Some(match index.span_ns {
            None => (raw.log_time, raw.log_time),
            Some((a, b)) => (a.min(raw.log_time), b.max(raw.log_time)),
        });
        let known = raw.schema_encoding == "ros2msg" && raw.message_encoding == "cdr";
        let entry = index.topics.entry(raw.topic).or_insert_with(|| TopicInfo {
            ty: MsgType::from_name(&raw.schema_name).filter(|_| known),
            schema_name: raw.schema_name,
            offered_qos_profiles: raw.offered_qos_profiles,
            count: 0,
        });
        entry.count += 1;
    }
    Ok(index)
}

/// The publication delay of a message with log time `log_ns` in a pass that started at
/// log time `t0_ns`, played at `rate` (log-time differences divided by `rate`). A log
/// time before `t0_ns` (out-of-order file) plays at once.
pub fn playback_offset(log_ns: u64, t0_ns: u64, rate: f64) -> Duration {
    let dt_s = log_ns.saturating_sub(t0_ns) as f64 * 1e-9 / rate;
    Duration::try_from_secs_f64(dt_s).unwrap_or(Duration::MAX)
}

/// One policy of a recorded profile, as rmw's enum value or its name.
/// A policy value as text: a number (`1`) or a name (`reliable`), lowercased.
fn policy(value: &serde_yaml_ng::Value) -> String {
    match value {
        serde_yaml_ng::Value::Number(n) => n.to_string(),
        serde_yaml_ng::Value::String(t) => t.trim().to_ascii_lowercase(),
        serde_yaml_ng::Value::Bool(b) => b.to_string(),
        other => format!("{other:?}"),
    }
}

/// A recorded duration: `None` for infinite or unspecified (rmw's 0/0 default and its
/// `9223372036 s 854775807 ns` "infinite").
fn recorded_duration(sec: Option<u64>, nsec: Option<u64>) -> Option<Duration> {
    let (sec, nsec) = (sec.unwrap_or(0), nsec.unwrap_or(0));
    if (sec == 0 && nsec == 0) || sec >= 9_223_372_036 {
        None
    } else {
        Some(Duration::new(sec, 0) + Duration::from_nanos(nsec))
    }
}

type RawProfile = BTreeMap<String, serde_yaml_ng::Value>;

fn profile_qos(p: &RawProfile) -> Result<QosProfile, String> {
    let get = |k: &str| p.get(k).map(policy);
    let reliability = match get("reliability").as_deref() {
        Some("1" | "reliable") => Reliability::Reliable {
            when_full: WhenFull::Wait(Duration::from_millis(100)),
        },
        Some("2" | "best_effort") => Reliability::BestEffort,
        // rmw's system default is reliable for publishers.
        Some("0" | "system_default") | None => Reliability::Reliable {
            when_full: WhenFull::Wait(Duration::from_millis(100)),
        },
        Some(other) => return Err(format!("unknown reliability {other:?}")),
    };
    let durability = match get("durability").as_deref() {
        Some("1" | "transient_local") => Durability::TransientLocal,
        Some("2" | "volatile" | "0" | "system_default") | None => Durability::Volatile,
        Some(other) => return Err(format!("unknown durability {other:?}")),
    };
    let depth = match get("depth") {
        Some(d) => d
            .parse::<usize>()
            .map_err(|_| format!("depth {d:?} is not a non-negative integer"))?,
        None => 1,
    };
    let history = match get("history").as_deref() {
        Some("2" | "keep_all") => History::KeepAll,
        Some("1" | "keep_last" | "0" | "system_default") | None => History::KeepLast {
            depth: depth.max(1),
        },
        Some(other) => return Err(format!("unknown history {other:?}")),
    };
    let liveliness = match get("liveliness").as_deref() {
        Some("3" | "manual_by_topic") => Liveliness::ManualByTopic,
        Some("1" | "automatic" | "0" | "system_default") | None => Liveliness::Automatic,
        Some(other) => return Err(format!("unsupported liveliness {other:?}")),
    };
    let dur = |k: &str| -> Result<Option<Duration>, String> {
        let part = |unit: &str| match p.get(k).and_then(|d| d.get(unit)) {
            None => Ok(None),
            Some(v) => v
                .as_u64()
                .map(Some)
                .ok_or_else(|| format!("{k}.{unit} = {v:?} is not an integer")),
        };
        Ok(recorded_duration(part("sec")?, part("nsec")?))
    };
    Ok(QosProfile {
        reliability,
        durability,
        history,
        deadline: dur("deadline")?,
        lifespan: dur("lifespan")?,
        liveliness,
        liveliness_lease: dur("liveliness_lease_duration")?,
    })
}

/// The QoS to offer for a channel whose recorded publishers offered `yaml` (rosbag2's
/// `offered_qos_profiles`). Several profiles are combined like rosbag2's player does:
/// reliable only if every recorded publisher was, transient local only if every one
/// was, the largest history. `Ok(None)` for an empty list.
pub fn recorded_qos(yaml: &str) -> Result<Option<QosProfile>, String> {
    let profiles = crate::bag::rosbag2::parse_offered_qos(yaml)?
        .iter()
        .map(profile_qos)
        .collect::<Result<Vec<_>, _>>()?;
    let Some(first) = profiles.first() else {
        return Ok(None);
    };
    let mut q = first.clone();
    for p in &profiles[1..] {
        if p.reliability == Reliability::BestEffort {
            q.reliability = Reliability::BestEffort;
        }
        if p.durability == Durability::Volatile {
            q.durability = Durability::Volatile;
        }
        q.history = match (q.history, p.history) {
            (History::KeepAll, _) | (_, History::KeepAll) => History::KeepAll,
            (History::KeepLast { depth: a }, History::KeepLast { depth: b }) => {
                History::KeepLast { depth: a.max(b) }
            }
        };
    }
    Ok(Some(q))
}

/// The nodes' QoS for a riskshare topic name (`/clock`, `/<agent>/odom`, ...).
pub fn node_qos_for(topic: &str) -> Option<QosProfile> {
    MessageKind::of_topic(topic).map(DdsKind::dds_qos)
}

/// The QoS to offer on `topic`: the recorded one, else the nodes' one, else reliable
/// keep-last-1.
fn qos_for(topic: &str, info: &TopicInfo) -> QosProfile {
    if let Some(yaml) = &info.offered_qos_profiles {
        match recorded_qos(yaml) {
            Ok(Some(q)) => return q,
            Ok(None) => {}
            Err(e) => tracing::warn!(topic, "unusable offered_qos_profiles ({e}); using defaults"),
        }
    }
    node_qos_for(topic).unwrap_or_else(ros::reliable_qos)
}

enum AnyPublisher {
    Clock(Publisher<Clock>),
    Odometry(Publisher<Odometry>),
    TwistStamped(Publisher<TwistStamped>),
    AccelStamped(Publisher<AccelStamped>),
    AgentSpec(Publisher<AgentSpecMsg>),
    RiskState(Publisher<RiskStateMsg>),
    ParameterEvent(Publisher<ParameterEvent>),
    DiagnosticArray(Publisher<DiagnosticArray>),
    MarkerArray(Publisher<MarkerArray>),
}

impl AnyPublisher {
    fn create(node: &mut Node, topic: &str, ty: MsgType, qos: QosProfile) -> anyhow::Result<Self> {
        let name = Name::parse(topic)
            .map_err(|e| anyhow::anyhow!("topic {topic:?} is not a valid ROS 2 name: {e:?}"))?;
        let (pkg, type_name) = ros_type(ty);
        let t = node
            .create_topic(&name, MessageTypeName::new(pkg, type_name), &qos)
            .map_err(|e| anyhow::anyhow!("cannot create topic {topic}: {e:?}"))?;
        let q = Some(qos);
        let err = |e| anyhow::anyhow!("cannot create the publisher of {topic}: {e:?}");
        Ok(match ty {
            MsgType::Clock => AnyPublisher::Clock(node.create_publisher(&t, q).map_err(err)?),
            MsgType::Odometry => AnyPublisher::Odometry(node.create_publisher(&t, q).map_err(err)?),
            MsgType::TwistStamped => {
                AnyPublisher::TwistStamped(node.create_publisher(&t, q).map_err(err)?)
            }
            MsgType::AccelStamped => {
                AnyPublisher::AccelStamped(node.create_publisher(&t, q).map_err(err)?)
            }
            MsgType::AgentSpec => {
                AnyPublisher::AgentSpec(node.create_publisher(&t, q).map_err(err)?)
            }
            MsgType::RiskState => {
                AnyPublisher::RiskState(node.create_publisher(&t, q).map_err(err)?)
            }
            MsgType::ParameterEvent => {
                AnyPublisher::ParameterEvent(node.create_publisher(&t, q).map_err(err)?)
            }
            MsgType::DiagnosticArray => {
                AnyPublisher::DiagnosticArray(node.create_publisher(&t, q).map_err(err)?)
            }
            MsgType::MarkerArray => {
                AnyPublisher::MarkerArray(node.create_publisher(&t, q).map_err(err)?)
            }
        })
    }

    fn publish(&self, msg: BagMessage) -> Result<(), String> {
        fn e<E: std::fmt::Debug>(e: E) -> String {
            format!("{e:?}")
        }
        match (self, msg) {
            (AnyPublisher::Clock(p), BagMessage::Clock(m)) => p.publish(m).map_err(e),
            (AnyPublisher::Odometry(p), BagMessage::Odometry(m)) => p.publish(*m).map_err(e),
            (AnyPublisher::TwistStamped(p), BagMessage::TwistStamped(m)) => p.publish(m).map_err(e),
            (AnyPublisher::AccelStamped(p), BagMessage::AccelStamped(m)) => p.publish(m).map_err(e),
            (AnyPublisher::AgentSpec(p), BagMessage::AgentSpec(m)) => p.publish(m).map_err(e),
            (AnyPublisher::RiskState(p), BagMessage::RiskState(m)) => p.publish(*m).map_err(e),
            (AnyPublisher::ParameterEvent(p), BagMessage::ParameterEvent(m)) => {
                p.publish(*m).map_err(e)
            }
            (AnyPublisher::DiagnosticArray(p), BagMessage::DiagnosticArray(m)) => {
                p.publish(*m).map_err(e)
            }
            (AnyPublisher::MarkerArray(p), BagMessage::MarkerArray(m)) => p.publish(*m).map_err(e),
            _ => Err("the message's type differs from the topic's first message".into()),
        }
    }

    /// Subscribers that have matched this publisher too (a reliable one once it has
    /// acknowledged, a best-effort one from its match): those that get what is
    /// published now.
    fn subscription_count(&self) -> usize {
        match self {
            AnyPublisher::Clock(p) => p.confirmed_subscription_count(),
            AnyPublisher::Odometry(p) => p.confirmed_subscription_count(),
            AnyPublisher::TwistStamped(p) => p.confirmed_subscription_count(),
            AnyPublisher::AccelStamped(p) => p.confirmed_subscription_count(),
            AnyPublisher::AgentSpec(p) => p.confirmed_subscription_count(),
            AnyPublisher::RiskState(p) => p.confirmed_subscription_count(),
            AnyPublisher::ParameterEvent(p) => p.confirmed_subscription_count(),
            AnyPublisher::DiagnosticArray(p) => p.confirmed_subscription_count(),
            AnyPublisher::MarkerArray(p) => p.confirmed_subscription_count(),
        }
    }
}

/// `("nav_msgs", "Odometry")` for `nav_msgs/msg/Odometry`.
fn ros_type(ty: MsgType) -> (&'static str, &'static str) {
    let name = ty.name();
    let pkg = name.split('/').next().unwrap_or(name);
    let leaf = name.rsplit('/').next().unwrap_or(name);
    (pkg, leaf)
}

/// What a replay did.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct ReplayStats {
    /// Messages published from the bag (all passes).
    pub messages: u64,
    /// `/clock` messages published by the player.
    pub clock_messages: u64,
    /// Complete passes through the bag.
    pub passes: u64,
    /// Whether Ctrl-C / SIGTERM stopped it.
    pub interrupted: bool,
    /// Wall time of the playback (s).
    pub wall_s: f64,
}

/// The topics to play: every decodable topic of the bag, or the `--topics` selection
/// (each must be in the bag); the bag's `/clock` is left to the player's own clock.
fn selection(args: &ReplayArgs, index: &BagIndex) -> anyhow::Result<Vec<(String, MsgType)>> {
    let path = args.bag.display();
    for t in &args.topics {
        if !index.topics.contains_key(t) {
            let have: Vec<&str> = index.topics.keys().map(String::as_str).collect();
            bail!(
                "--topics: {t:?} is not a topic of {path} (its topics: {})",
                have.join(", ")
            );
        }
    }
    let mut out = Vec::new();
    for (topic, info) in &index.topics {
        if !args.topics.is_empty() && !args.topics.contains(topic) {
            continue;
        }
        if topic == "/clock" && !args.no_clock {
            continue;
        }
        match info.ty {
            Some(ty) => out.push((topic.clone(), ty)),
            None => tracing::warn!(
                topic,
                schema = info.schema_name,
                "riskshare cannot decode this type; the topic is skipped"
            ),
        }
    }
    let clock_source = !args.no_clock && index.topics.contains_key("/clock");
    if out.is_empty() && !clock_source {
        bail!("nothing to play: no selected topic of {path} has a type riskshare decodes");
    }
    Ok(out)
}

fn bar(total: u64, bag: &Path) -> ProgressBar {
    let b = if std::io::stderr().is_terminal() {
        ProgressBar::new(total)
    } else {
        ProgressBar::hidden()
    };
    b.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} msgs, {elapsed} ({eta} left)")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    b.set_message(format!(
        "replay {}",
        bag.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    ));
    b
}

/// Plays the bag (see the module docs) until its end (or, with `--loop`, until
/// SIGINT/SIGTERM). Errors on a missing, non-MCAP or undecodable bag before any DDS.
pub async fn replay(args: &ReplayArgs) -> anyhow::Result<ReplayStats> {
    if !(args.rate.is_finite() && args.rate > 0.0) {
        bail!("--rate must be a positive number, got {}", args.rate);
    }
    for (what, v) in [
        ("--delay", args.delay),
        ("--wait-timeout", args.wait_timeout),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            bail!("{what} must be >= 0 s, got {v}");
        }
    }
    let path = &args.bag;
    let index = scan(path).with_context(|| format!("cannot replay {}", path.display()))?;
    if let Some(why) = &index.truncated {
        tracing::warn!("{why}; replaying what could be read");
    }
    let selected = selection(args, &index)?;
    for t in &args.wait_for {
        let played = selected.iter().any(|(s, _)| s == t);
        let players_clock = t == "/clock" && !args.no_clock;
        if !played && !players_clock {
            bail!("--wait-for: {t:?} is not among the topics to play");
        }
    }
    let per_pass: u64 = selected.iter().map(|(t, _)| index.topics[t].count).sum();

    let cfg = RosContextConfig::from_env(args.discovery)?;
    let context = ros::make_context(&cfg, 2)?;
    let mut node = context
        .new_node(ros::node_name("riskshare_replay")?, NodeOptions::new())
        .map_err(|e| anyhow::anyhow!("cannot create node riskshare_replay: {e:?}"))?;
    let spinner = ros::spawn_spinner(&mut node)?;
    let mut publishers: BTreeMap<String, AnyPublisher> = BTreeMap::new();
    for (topic, ty) in &selected {
        let qos = qos_for(topic, &index.topics[topic]);
        tracing::debug!(topic, ?qos, "publisher");
        publishers.insert(
            topic.clone(),
            AnyPublisher::create(&mut node, topic, *ty, qos)?,
        );
    }
    let clock = if args.no_clock {
        None
    } else {
        Some(AnyPublisher::create(
            &mut node,
            "/clock",
            MsgType::Clock,
            MessageKind::Clock.dds_qos(),
        )?)
    };

    let outcome = play(
        args,
        &Dds {
            publishers: &publishers,
            clock: clock.as_ref(),
        },
        &index,
        per_pass,
    )
    .await;
    drop(publishers);
    drop(clock);
    ros::close_node(node, spinner, context).await;
    outcome
}

/// The DDS endpoints a replay publishes on.
struct Dds<'a> {
    publishers: &'a BTreeMap<String, AnyPublisher>,
    clock: Option<&'a AnyPublisher>,
}

/// Waits for `--wait-for` and `--delay`, then plays the passes.
async fn play(
    args: &ReplayArgs,
    dds: &Dds<'_>,
    index: &BagIndex,
    per_pass: u64,
) -> anyhow::Result<ReplayStats> {
    let path = &args.bag;
    let (publishers, clock) = (dds.publishers, dds.clock);
    let shutdown = shutdown_signal();
    tokio::pin!(shutdown);
    let mut stats = ReplayStats::default();

    // Hold the start until the named topics have subscribers.
    let deadline = Instant::now() + Duration::from_secs_f64(args.wait_timeout);
    loop {
        let missing: Vec<&str> = args
            .wait_for
            .iter()
            .filter(|t| {
                let p = if *t == "/clock" {
                    clock
                } else {
                    publishers.get(*t)
                };
                p.is_none_or(|p| p.subscription_count() == 0)
            })
            .map(String::as_str)
            .collect();
        if missing.is_empty() {
            break;
        }
        if Instant::now() >= deadline {
            bail!(
                "--wait-for: no subscriber within {} s on {}",
                args.wait_timeout,
                missing.join(", ")
            );
        }
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_millis(20)) => {}
            _ = &mut shutdown => {
                stats.interrupted = true;
                return Ok(stats);
            }
        }
    }
    tokio::select! {
        _ = tokio::time::sleep(Duration::from_secs_f64(args.delay)) => {}
        _ = &mut shutdown => {
            stats.interrupted = true;
            return Ok(stats);
        }
    }

    let progress = bar(per_pass, path);
    let started = Instant::now();
    // The bag's /clock is read (not republished) so that the player's clock ticks at
    // every recorded step whichever topics are played.
    let mut topics: Vec<String> = publishers.keys().cloned().collect();
    if clock.is_some() && index.topics.contains_key("/clock") {
        topics.push("/clock".into());
    }
    'passes: loop {
        progress.set_position(0);
        let mut reader = BagReader::open(path)
            .with_context(|| format!("cannot replay {}", path.display()))?
            .with_topics(topics.iter().cloned());
        let pass_start = Instant::now();
        let mut t0: Option<u64> = None;
        let mut last_clock: Option<u64> = None;
        while let Some(next) = reader.next_raw() {
            let raw = match next {
                Ok(raw) => raw,
                Err(BagError::Truncated { .. }) => break,
                Err(e) => return Err(e).context("reading the bag during replay"),
            };
            let t_first = *t0.get_or_insert(raw.log_time);
            let due = pass_start + playback_offset(raw.log_time, t_first, args.rate);
            if due > Instant::now() {
                tokio::select! {
                    _ = tokio::time::sleep_until(due.into()) => {}
                    _ = &mut shutdown => {
                        stats.interrupted = true;
                        break 'passes;
                    }
                }
            }
            if let Some(c) = clock
                && last_clock.is_none_or(|t| raw.log_time > t)
            {
                c.publish(BagMessage::Clock(Clock {
                    clock: Time::from_nanos(raw.log_time),
                }))
                .map_err(|e| anyhow::anyhow!("cannot publish /clock: {e}"))?;
                last_clock = Some(raw.log_time);
                stats.clock_messages += 1;
            }
            let topic = raw.topic.clone();
            let Some(publisher) = publishers.get(&topic) else {
                continue;
            };
            let sequence = raw.sequence;
            let msg = reader.decode(raw)?.message;
            publisher
                .publish(msg)
                .map_err(|e| anyhow::anyhow!("cannot publish {topic} (message {sequence}): {e}"))?;
            stats.messages += 1;
            progress.inc(1);
        }
        stats.passes += 1;
        if !args.looped {
            break;
        }
        // A pass whose messages all share one log time would loop without pause.
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_millis(1)) => {}
            _ = &mut shutdown => {
                stats.interrupted = true;
                break;
            }
        }
    }
    progress.finish_and_clear();
    stats.wall_s = started.elapsed().as_secs_f64();
    // Reliable writers: give retransmissions of the last samples a moment before the
    // writers go away (ros2-client does not expose wait_for_acknowledgments).
    if !stats.interrupted {
        tokio::time::sleep(Duration::from_millis(300)).await;
    }
    Ok(stats)
}

/// `riskshare replay`: plays the bag, then prints one line of statistics on stderr.
pub fn cli_replay(args: &ReplayArgs) -> anyhow::Result<()> {
    if !args.bag.exists() {
        bail!("bag {} does not exist", args.bag.display());
    }
    ros::init_tracing();
    let runtime = ros::runtime(2)?;
    let stats = runtime.block_on(replay(args))?;
    eprintln!(
        "riskshare replay: {} messages and {} /clock in {:.2} s ({} pass{}){}",
        stats.messages,
        stats.clock_messages,
        stats.wall_s,
        stats.passes,
        if stats.passes == 1 { "" } else { "es" },
        if stats.interrupted {
            ", interrupted"
        } else {
            ""
        }
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const RECORDED: &str = "- history: 1\n  depth: 1\n  reliability: 1\n  durability: 1\n  \
        deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    \
        nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 9223372036\n    \
        nsec: 854775807\n  avoid_ros_namespace_conventions: false";

    #[test]
    fn recorded_numeric_profile_gives_the_offered_policies() {
        let q = recorded_qos(RECORDED).unwrap().unwrap();
        assert!(matches!(q.reliability, Reliability::Reliable { .. }));
        assert_eq!(q.durability, Durability::TransientLocal);
        assert_eq!(q.history, History::KeepLast { depth: 1 });
        assert_eq!(q.deadline, None, "9223372036 s is rmw's infinite");
        assert_eq!(q.liveliness, Liveliness::Automatic);
    }

    #[test]
    fn named_policies_and_finite_durations_are_read() {
        let y = "- history: keep_last\n  depth: 7\n  reliability: best_effort\n  \
                 durability: volatile\n  deadline:\n    sec: 1\n    nsec: 500000000\n  \
                 liveliness: automatic";
        let q = recorded_qos(y).unwrap().unwrap();
        assert_eq!(q.reliability, Reliability::BestEffort);
        assert_eq!(q.durability, Durability::Volatile);
        assert_eq!(q.history, History::KeepLast { depth: 7 });
        assert_eq!(q.deadline, Some(Duration::from_millis(1500)));
    }

    #[test]
    fn several_publishers_combine_to_the_weakest_offer() {
        let best_effort = RECORDED
            .replace("reliability: 1", "reliability: 2")
            .replace("durability: 1", "durability: 2")
            .replace("depth: 1", "depth: 10");
        let q = recorded_qos(&format!("{RECORDED}\n{best_effort}"))
            .unwrap()
            .unwrap();
        assert_eq!(q.reliability, Reliability::BestEffort);
        assert_eq!(q.durability, Durability::Volatile);
        assert_eq!(q.history, History::KeepLast { depth: 10 });
    }

    #[test]
    fn empty_list_is_no_profile_and_garbage_is_an_error() {
        assert_eq!(recorded_qos("[]").unwrap(), None);
        assert_eq!(recorded_qos("").unwrap(), None);
        assert!(recorded_qos("- reliability: sometimes").is_err());
        assert!(recorded_qos("history 1").is_err());
        assert!(recorded_qos("- deadline:\n    sec: soon").is_err());
    }

    #[test]
    fn the_bag_writers_profiles_match_the_nodes_qos() {
        // What BagWriter records for each topic is what the nodes offer.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("b.mcap");
        let scn = crate::scenario::Scenario::from_file(Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/scenarios/swap6.toml"
        )))
        .unwrap()
        .with_agents(2)
        .unwrap();
        crate::bag::record_trial(
            &path,
            &scn,
            crate::runner::ControllerKind::Risk,
            1,
            crate::bag::BagOptions::default(),
        )
        .unwrap();
        let index = scan(&path).unwrap();
        assert_eq!(index.truncated, None);
        assert!(index.topics.contains_key("/agent_1/spec"));
        for (topic, info) in &index.topics {
            let recorded = recorded_qos(info.offered_qos_profiles.as_deref().unwrap())
                .unwrap()
                .unwrap();
            let node = node_qos_for(topic).unwrap();
            assert_eq!(
                recorded.reliability == Reliability::BestEffort,
                node.reliability == Reliability::BestEffort,
                "{topic}"
            );
            assert_eq!(recorded.durability, node.durability, "{topic}");
            assert_eq!(recorded.history, node.history, "{topic}");
        }
    }

    #[test]
    fn playback_offset_divides_log_time_by_the_rate() {
        assert_eq!(
            playback_offset(3_000_000_000, 1_000_000_000, 2.0),
            Duration::from_secs(1)
        );
        assert_eq!(playback_offset(5, 10, 1.0), Duration::ZERO);
        assert_eq!(
            playback_offset(100_000_000, 0, 1000.0),
            Duration::from_micros(100)
        );
    }
}
