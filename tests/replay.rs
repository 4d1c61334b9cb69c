//! `riskshare replay`: a recorded run, republished over DDS, reaches a subscriber
//! message for message with the recorded payloads; `--topics` filters; bad bags fail
//! clearly. The DDS tests re-run themselves inside a private network namespace.

mod support;

use futures::StreamExt;
use riskshare::bag::{BagMessage, BagReader, cdr};
use riskshare::msgs::{Clock, Odometry};
use riskshare::ros::DdsKind;
use riskshare::ros::{self, DiscoveryRange, MessageKind, RosContextConfig};
use ros2_client::qos::{History, QosProfile};
use ros2_client::{Name, NodeOptions, Subscription};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use support::{bin_dir, inside, rerun_in_netns, root};

/// Records `riskshare run scenarios/swap6.toml --out BAG` and returns the bag.
fn record(dir: &Path) -> PathBuf {
    let bag = dir.join("swap6.mcap");
    let out = Command::new(bin_dir().join("riskshare"))
        .arg("run")
        .arg(root().join("scenarios/swap6.toml"))
        .arg("--out")
        .arg(&bag)
        .output()
        .expect("riskshare run");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    bag
}

/// Every message on `topic` in the bag, in file order, with its raw CDR bytes.
fn recorded_odometry(bag: &Path, topic: &str) -> Vec<(Odometry, Vec<u8>)> {
    let mut reader = BagReader::open(bag)
        .expect("bag")
        .with_topics([topic.to_string()]);
    let mut out = Vec::new();
    while let Some(raw) = reader.next_raw() {
        let raw = raw.expect("raw message");
        let bytes = raw.data.clone();
        match reader.decode(raw).expect("decodes").message {
            BagMessage::Odometry(o) => out.push((*o, bytes)),
            other => panic!("{topic} holds {other:?}"),
        }
    }
    out
}

/// A subscriber that keeps everything it receives (reliable, deep history, so a fast
/// replay loses nothing on this side).
struct Collector<M> {
    got: Arc<Mutex<Vec<M>>>,
    task: tokio::task::JoinHandle<()>,
}

fn collect<M>(sub: Subscription<M>) -> Collector<M>
where
    M: serde::de::DeserializeOwned + Send + Sync + 'static,
{
    let got = Arc::new(Mutex::new(Vec::new()));
    let sink = got.clone();
    let task = tokio::spawn(async move {
        let stream = sub.async_stream();
        futures::pin_mut!(stream);
        while let Some(item) = stream.next().await {
            if let Ok((m, _)) = item {
                sink.lock().expect("lock").push(m);
            }
        }
    });
    Collector { got, task }
}

impl<M: Clone> Collector<M> {
    fn snapshot(&self) -> Vec<M> {
        self.got.lock().expect("lock").clone()
    }
}

fn deep(q: QosProfile) -> QosProfile {
    q.history(History::KeepLast { depth: 100_000 })
}

/// Subscribes to `/clock` on `node`, starts `riskshare replay BAG ARGS`, and returns
/// the player and the `/clock` subscription once that subscription has matched the
/// player's `/clock` writer (this side of the match; see [`replay_and_receive`]). The
/// readers a test creates after this are matched on this side as soon as they are made
/// (the player's writers were all announced before its clock writer), so they lose
/// nothing to a late match of their own.
async fn start_player(
    node: &mut ros2_client::Node,
    bag: &Path,
    args: &[&str],
) -> (tokio::process::Child, Subscription<Clock>) {
    let clock_topic = node
        .create_topic(
            &Name::new("/", "clock").expect("name"),
            MessageKind::Clock.type_name(),
            &MessageKind::Clock.dds_qos(),
        )
        .expect("clock topic");
    let clock_sub = node
        .create_subscription::<Clock>(&clock_topic, Some(deep(MessageKind::Clock.dds_qos())))
        .expect("clock subscription");
    let mut player = tokio::process::Command::new(bin_dir().join("riskshare"));
    player
        .arg("replay")
        .arg(bag)
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .kill_on_drop(true);
    let player = player.spawn().expect("replay runs");
    let matched =
        tokio::time::timeout(Duration::from_secs(30), clock_sub.wait_for_publisher(node)).await;
    if matched.is_err() {
        let out = player.wait_with_output().await.expect("replay output");
        panic!(
            "the player's /clock writer was not matched within 30 s; the player said: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    (player, clock_sub)
}

/// Subscribes to `/clock`, starts `riskshare replay` with `replay_args`, waits until its
/// `/clock` reader has matched the player's `/clock` writer, then subscribes to `topics`
/// (odometry), waits until `topics[0]` has `want` messages (or 10 s after the player
/// exited), and returns what each odometry subscriber and the clock received.
///
/// The order matters for the best-effort `/clock`. DDS matches each side on its own:
/// the player's `--wait-for /clock` sees the test's reader once the player has
/// discovered it, which can be before the test's reader has discovered the player's
/// writer, and a reader drops data from a writer it has not matched (RustDDS
/// `Reader::process_received_data`: no writer proxy, sample ignored). A reliable topic
/// recovers such samples through heartbeats while the player is still there; a
/// best-effort one loses them, and a 100x
/// replay can be over before the reader's side catches up (CI saw "no /clock
/// received"). The player starts only once the odometry readers exist (its
/// `--wait-for` names their topic), and they are created only after the `/clock`
/// reader has matched the player, so both sides of `/clock` are matched before its
/// first sample.
async fn replay_and_receive(
    bag: &Path,
    topics: &[&str],
    replay_args: &[&str],
    want: usize,
) -> (Vec<Vec<Odometry>>, Vec<Clock>) {
    let cfg = RosContextConfig {
        domain_id: 0,
        discovery: DiscoveryRange::Loopback,
        enclave: None,
        multicast_fan_out: false,
        peers: Vec::new(),
    };
    let context = ros::make_context(&cfg, 2).expect("context");
    let mut node = context
        .new_node(
            ros::node_name("replay_test").expect("name"),
            NodeOptions::new(),
        )
        .expect("node");
    let _spinner = ros::spawn_spinner(&mut node).expect("spinner");
    let (player, clock_sub) = start_player(&mut node, bag, replay_args).await;
    let clock = collect(clock_sub);
    let mut collectors = Vec::new();
    for t in topics {
        let name = Name::parse(t).expect("topic name");
        let topic = node
            .create_topic(
                &name,
                MessageKind::Odom.type_name(),
                &MessageKind::Odom.dds_qos(),
            )
            .expect("topic");
        let sub = node
            .create_subscription::<Odometry>(&topic, Some(deep(MessageKind::Odom.dds_qos())))
            .expect("subscription");
        collectors.push(collect(sub));
    }
    let out = tokio::time::timeout(Duration::from_secs(60), player.wait_with_output())
        .await
        .expect("replay finishes")
        .expect("replay runs");
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "replay failed: {said}");
    // Waiting for subscribers is normal: it logs no error (ros2-client logged one per
    // poll for a publisher without a match, vendor/README.md).
    assert!(
        !said.contains("ERROR"),
        "a clean replay logged errors: {said}"
    );
    let until = Instant::now() + Duration::from_secs(10);
    while collectors[0].snapshot().len() < want && Instant::now() < until {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // Anything still in flight on the other topics.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let got: Vec<Vec<Odometry>> = collectors.iter().map(Collector::snapshot).collect();
    let clocks = clock.snapshot();
    for c in collectors.into_iter().map(|c| c.task).chain([clock.task]) {
        c.abort();
        let _ = c.await;
    }
    drop(node);
    drop(context);
    (got, clocks)
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime")
}

#[test]
fn replay_delivers_every_odometry_message_in_order_with_the_recorded_payload() {
    if !inside() {
        rerun_in_netns("replay_delivers_every_odometry_message_in_order_with_the_recorded_payload");
        return;
    }
    let dir = tempfile::tempdir().expect("tmp");
    let bag = record(dir.path());
    let want = recorded_odometry(&bag, "/agent_0/odom");
    assert!(want.len() > 100, "a whole run: {} messages", want.len());
    let (got, clocks) = runtime().block_on(replay_and_receive(
        &bag,
        &["/agent_0/odom"],
        // The test's /clock reader is waited for too: it asserts that clocks arrive, and
        // a replay at 100x can end before a reader the player matches late sees any
        // (the other side of that match: `replay_and_receive`).
        &["--rate", "100", "--wait-for", "/agent_0/odom", "/clock"],
        want.len(),
    ));
    let got = &got[0];
    assert_eq!(got.len(), want.len(), "every /agent_0/odom message arrives");
    for (k, (g, (w, bytes))) in got.iter().zip(&want).enumerate() {
        assert_eq!(g, w, "message {k} differs");
        assert_eq!(
            &cdr::encode(g).expect("encode"),
            bytes,
            "message {k}: received payload is not the recorded CDR"
        );
    }
    // The player's clock: recorded sim times, never going back.
    assert!(!clocks.is_empty(), "no /clock received");
    let stamps: Vec<u64> = clocks.iter().map(|c| c.clock.to_nanos()).collect();
    assert!(stamps.windows(2).all(|w| w[0] <= w[1]), "{stamps:?}");
    let last = want.last().expect("messages").0.header.stamp.to_nanos();
    assert!(stamps.iter().all(|&s| s <= last));
}

#[test]
fn topics_option_plays_only_the_chosen_topics() {
    if !inside() {
        rerun_in_netns("topics_option_plays_only_the_chosen_topics");
        return;
    }
    let dir = tempfile::tempdir().expect("tmp");
    let bag = record(dir.path());
    let want = recorded_odometry(&bag, "/agent_1/odom");
    let (got, _) = runtime().block_on(replay_and_receive(
        &bag,
        &["/agent_1/odom", "/agent_0/odom"],
        &[
            "--rate",
            "200",
            "--topics",
            "/agent_1/odom",
            "--wait-for",
            "/agent_1/odom",
        ],
        want.len(),
    ));
    assert_eq!(
        got[0],
        want.into_iter().map(|w| w.0).collect::<Vec<_>>(),
        "the chosen topic is played whole"
    );
    assert!(
        got[1].is_empty(),
        "{} messages on a topic that was not chosen",
        got[1].len()
    );
}

fn replay_fails(args: &[&str]) -> String {
    let out = Command::new(bin_dir().join("riskshare"))
        .arg("replay")
        .args(args)
        .output()
        .expect("riskshare replay");
    assert!(!out.status.success(), "replay {args:?} succeeded");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn missing_garbage_or_unknown_topic_bags_fail_before_any_dds() {
    let dir = tempfile::tempdir().expect("tmp");
    let missing = dir.path().join("nope.mcap");
    let err = replay_fails(&[missing.to_str().expect("utf8")]);
    assert!(
        err.contains("nope.mcap") && err.contains("does not exist"),
        "{err}"
    );

    let garbage = dir.path().join("garbage.mcap");
    std::fs::write(&garbage, b"this is not a bag at all").expect("write");
    let err = replay_fails(&[garbage.to_str().expect("utf8")]);
    assert!(err.contains("not an MCAP file"), "{err}");

    // These fail in the bag checks that come before the DDS participant.
    let bag = record(dir.path());
    let b = bag.to_str().expect("utf8");
    let err = replay_fails(&[b, "--topics", "/agent_9/odom"]);
    assert!(
        err.contains("/agent_9/odom") && err.contains("/agent_0/odom"),
        "names the missing topic and the bag's topics: {err}"
    );
    let err = replay_fails(&[b, "--rate", "0"]);
    assert!(err.contains("--rate"), "{err}");
}

#[test]
fn replay_delivers_a_double_integrators_accel_stamped_commands_with_the_recorded_payload() {
    if !inside() {
        rerun_in_netns(
            "replay_delivers_a_double_integrators_accel_stamped_commands_with_the_recorded_payload",
        );
        return;
    }
    use riskshare::msgs::AccelStamped;
    let dir = tempfile::tempdir().expect("tmp");
    let bag = dir.path().join("ramp_merge.mcap");
    let out = Command::new(bin_dir().join("riskshare"))
        .arg("run")
        .arg(root().join("scenarios/ramp_merge.toml"))
        .arg("--out")
        .arg(&bag)
        .output()
        .expect("riskshare run");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let topic = "/V1/cmd_accel";
    let mut reader = BagReader::open(&bag)
        .expect("bag")
        .with_topics([topic.to_string()]);
    let mut want = Vec::new();
    while let Some(raw) = reader.next_raw() {
        let raw = raw.expect("raw message");
        let bytes = raw.data.clone();
        match reader.decode(raw).expect("decodes").message {
            BagMessage::AccelStamped(m) => want.push((m, bytes)),
            other => panic!("{topic} holds {other:?}"),
        }
    }
    assert!(want.len() > 100, "a whole run: {} messages", want.len());
    let got = runtime().block_on(async {
        let cfg = RosContextConfig {
            domain_id: 0,
            discovery: DiscoveryRange::Loopback,
            enclave: None,
            multicast_fan_out: false,
            peers: Vec::new(),
        };
        let context = ros::make_context(&cfg, 2).expect("context");
        let mut node = context
            .new_node(
                ros::node_name("replay_accel_test").expect("name"),
                NodeOptions::new(),
            )
            .expect("node");
        let _spinner = ros::spawn_spinner(&mut node).expect("spinner");
        let kind = MessageKind::CmdAccel;
        let t = node
            .create_topic(
                &Name::parse(topic).expect("topic name"),
                kind.type_name(),
                &kind.dds_qos(),
            )
            .expect("topic");
        // The reader is made once the player is matched on this side (`start_player`):
        // a reliable reader matched late can miss the samples the player sent before,
        // if the player has gone away by then.
        let (player, _clock) = start_player(
            &mut node,
            &bag,
            &["--rate", "100", "--topics", topic, "--wait-for", topic],
        )
        .await;
        let sub = node
            .create_subscription::<AccelStamped>(&t, Some(deep(kind.dds_qos())))
            .expect("subscription");
        let collector = collect(sub);
        let out = tokio::time::timeout(Duration::from_secs(60), player.wait_with_output())
            .await
            .expect("replay finishes")
            .expect("replay runs");
        assert!(
            out.status.success(),
            "replay failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let until = Instant::now() + Duration::from_secs(10);
        while collector.snapshot().len() < want.len() && Instant::now() < until {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let got = collector.snapshot();
        collector.task.abort();
        let _ = collector.task.await;
        drop(node);
        drop(context);
        got
    });
    assert_eq!(got.len(), want.len(), "every {topic} message arrives");
    for (k, (g, (w, bytes))) in got.iter().zip(&want).enumerate() {
        assert_eq!(g, w, "message {k} differs");
        assert_eq!(
            &cdr::encode(g).expect("encode"),
            bytes,
            "message {k}: received payload is not the recorded CDR"
        );
    }
}
