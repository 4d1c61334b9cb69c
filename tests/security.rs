//! DDS Security over real DDS (authentication, access control, encryption), with the
//! `security` feature only
//! (`cargo test --release --features security --test security`). Keystores come from
//! `launch_scripts/make_keystore.sh`; every run happens inside a private network
//! namespace with only loopback.
#![cfg(feature = "security")]

use riskshare::bag::read_trace;
use riskshare::metrics::RunSummary;
use riskshare::model::Vec2;
use riskshare::msgs::{Odometry, TwistStamped};
use riskshare::ros::DdsKind;
use riskshare::ros::{self, MessageKind, RosContextConfig, convert};
use riskshare::runner::{self, ControllerKind, StepSink};
use riskshare::scenario::Scenario;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const SWAP6: &str = "scenarios/swap6.toml";

mod support;
use support::{bin_dir, output_within, root, run_inside, serial};

struct Children(Vec<Child>);
impl Drop for Children {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Makes a keystore for `args` (scenario and options) in `dir`.
fn make_keystore(dir: &Path, args: &[&str]) {
    let out = Command::new(root().join("launch_scripts/make_keystore.sh"))
        .arg(dir)
        .args(args)
        .env("RISKSHARE_BIN", bin_dir())
        .current_dir(root())
        .output()
        .expect("run make_keystore.sh");
    assert!(
        out.status.success(),
        "make_keystore.sh failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

struct Nothing;
impl StepSink for Nothing {
    fn on_step(&mut self, _: &runner::StepRecord<'_>) -> anyhow::Result<()> {
        Ok(())
    }
}

async fn secured_swap_inside() {
    let dir = tempfile::tempdir().expect("temp dir");
    let ks = dir.path().join("keystore");
    make_keystore(&ks, &[SWAP6]);
    let bag = dir.path().join("run.mcap");
    let stats = dir.path().join("stats.json");
    let out = output_within(
        Command::new(root().join("launch_scripts/launch.sh"))
            .args([SWAP6, "--mode", "lockstep", "--keystore"])
            .arg(&ks)
            .arg("--out")
            .arg(&bag)
            .args([
                "--",
                "--discovery-timeout",
                "60",
                "--step-timeout",
                "60",
                "--stats",
            ])
            .arg(&stats)
            .env("RISKSHARE_BIN", bin_dir())
            .current_dir(root()),
        Duration::from_secs(300),
    )
    .expect(
        "the secured run did not end within 300 s (a wedged DDS process: see \
         tests/support output_within)",
    );
    assert!(
        out.status.success(),
        "secured run failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
            .lines()
            .filter(|l| l.contains("error") && !l.contains("EndpointCryptoHandle"))
            .take(20)
            .collect::<Vec<_>>()
            .join("\n")
    );
    let summary: RunSummary = serde_json::from_slice(&out.stdout).expect("summary");
    let scn = Scenario::from_file(&root().join(SWAP6)).expect("scenario");
    let expected =
        runner::run_trial(&scn, ControllerKind::Risk, scn.seed, &mut Nothing).expect("run");
    assert_eq!(
        summary.trials,
        vec![expected],
        "the secured lockstep run must equal the in-process one"
    );
    let trace = read_trace(&bag).expect("bag");
    assert!(trace.truncated.is_none());
    assert_eq!(trace.steps.len() as u64, summary.trials[0].steps + 1);
}

#[test]
fn a_secured_swap_run_completes_and_equals_the_in_process_run() {
    let _serial = serial();
    run_inside(
        "a_secured_swap_run_completes_and_equals_the_in_process_run",
        secured_swap_inside,
    );
}

/// A participant of this test process: unsecured (`enclave` None) or with an enclave.
struct Participant {
    odom: ros2_client::Subscription<Odometry>,
    cmd: Option<ros2_client::Publisher<TwistStamped>>,
    cmd_error: Option<String>,
    _node: ros2_client::Node,
    _context: ros2_client::Context,
}

fn participant(name: &str, enclave: Option<PathBuf>) -> Participant {
    let mut cfg = RosContextConfig::from_vars(None, None, None, None).expect("config");
    cfg.enclave = enclave;
    let context = ros::make_context(&cfg, 4).expect("context");
    let mut node = context
        .new_node(
            ros::node_name(name).expect("name"),
            ros2_client::NodeOptions::new().enable_rosout(false),
        )
        .expect("node");
    let odom_t = ros::create_topic(&node, "agent_0", MessageKind::Odom).expect("topic");
    let odom = node
        .create_subscription::<Odometry>(&odom_t, Some(MessageKind::Odom.dds_qos()))
        .expect("odom subscription");
    // RustDDS's access control may refuse the topic or the writer locally already.
    let cmd_t =
        ros::create_topic(&node, "agent_0", MessageKind::CmdVel).map_err(|e| format!("{e:#}"));
    let (cmd, cmd_error) = match cmd_t.and_then(|t| {
        node.create_publisher::<TwistStamped>(&t, Some(MessageKind::CmdVel.dds_qos()))
            .map_err(|e| format!("writer: {e:?}"))
    }) {
        Ok(p) => (Some(p), None),
        Err(e) => (None, Some(e)),
    };
    Participant {
        odom,
        cmd,
        cmd_error,
        _node: node,
        _context: context,
    }
}

/// For `secs`, publishes `u` on /agent_0/cmd_vel, stamped with the newest odometry
/// stamp that `p` or `watch` has read (a command the simulator would apply if it took
/// the sender's commands at all), and reads /agent_0/odom; returns the odometry
/// positions `p` received.
async fn attempt(p: &Participant, watch: &Participant, secs: f64, u: Vec2) -> Vec<(u64, Vec2)> {
    let mut seen = Vec::new();
    let mut newest = 0;
    let until = Instant::now() + Duration::from_secs_f64(secs);
    while Instant::now() < until {
        while let Ok(Some((m, _))) = watch.odom.take() {
            newest = newest.max(convert::odom_state(&m).expect("odometry").stamp_nanos);
        }
        while let Ok(Some((m, _))) = p.odom.take() {
            let s = convert::odom_state(&m).expect("odometry");
            newest = newest.max(s.stamp_nanos);
            seen.push((s.stamp_nanos, s.position));
        }
        // Stamped with the newest state anyone here has seen, as a genuine answer would
        // be: the simulator applies no command more than two steps older than the
        // current one, and an attacker who knows the time must still be refused.
        if let Some(cmd) = &p.cmd {
            let _ = cmd.publish(convert::command(newest, u));
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    seen
}

/// Waits (up to 30 s) for `p`'s first odometry of agent_0 and returns its position:
/// secured discovery (authentication, then matching) can take seconds on a loaded
/// machine.
async fn first_odometry(p: &Participant, who: &str, sim_log: impl Fn() -> String) -> Vec2 {
    let deadline = Instant::now() + Duration::from_secs(30);
    while Instant::now() < deadline {
        if let Ok(Some((m, _))) = p.odom.take() {
            return convert::odom_state(&m).expect("odometry").position;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    panic!(
        "{who} read no odometry within 30 s; simulator log:\n{}",
        sim_log()
    )
}

async fn hostile_inside() {
    let dir = tempfile::tempdir().expect("temp dir");
    let ks = dir.path().join("keystore");
    let foreign = dir.path().join("foreign");
    make_keystore(&ks, &[SWAP6, "--agents", "2"]);
    // The same names and layout, signed by another CA.
    make_keystore(&foreign, &[SWAP6, "--agents", "2"]);
    let sim = Command::new(bin_dir().join("riskshare-sim"))
        .args(["--scenario", SWAP6, "--agents", "2", "--mode", "realtime"])
        .args([
            "--rate",
            "50",
            "--wait-agents",
            "none",
            "--max-steps",
            "100000",
        ])
        .arg("--keystore")
        .arg(&ks)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.path().join("sim.log")).expect("log"))
        .spawn()
        .expect("start sim");
    let _children = Children(vec![sim]);
    let scn = Scenario::from_file(&root().join(SWAP6))
        .expect("scenario")
        .with_agents(2)
        .expect("2 agents");
    let start = scn.for_trial(scn.seed).agents[0].start;
    let sim_log = || std::fs::read_to_string(dir.path().join("sim.log")).unwrap_or_default();
    // The test's own clock: a participant with agent_1's valid certificate that only
    // reads agent_0's odometry, so that every attempt below carries a current stamp.
    let watch = participant("watch", Some(ks.join("enclaves/agent_1")));
    first_odometry(&watch, "the watching participant", sim_log).await;

    // 1. No certificate at all.
    let plain = participant("intruder", None);
    let seen = attempt(&plain, &watch, 3.0, Vec2::new(1.0, 0.0)).await;
    assert!(
        seen.is_empty(),
        "an unauthenticated participant read odometry"
    );
    // 2. A certificate (CN=agent_0, even) from another CA.
    let fake = participant("agent_0", Some(foreign.join("enclaves/agent_0")));
    let seen = attempt(&fake, &watch, 3.0, Vec2::new(1.0, 0.0)).await;
    assert!(seen.is_empty(), "a foreign-CA participant read odometry");
    drop((plain, fake));
    // 3. agent_1's valid certificate, on agent_0's cmd_vel.
    let other = participant("agent_1", Some(ks.join("enclaves/agent_1")));
    eprintln!(
        "agent_1's certificate, publisher on /agent_0/cmd_vel: {}",
        other
            .cmd_error
            .as_deref()
            .map_or("created (the simulator must still refuse it)".into(), |e| {
                format!("refused locally: {e}")
            })
    );
    let seen_by_1 = attempt(&other, &watch, 3.0, Vec2::new(1.0, 0.0)).await;
    // agent_1 may read odometry (its permissions allow rt/*/odom): where agent_0 is.
    let before = seen_by_1.last().map(|s| s.1);
    drop(other);
    // 4. Positive control: agent_0's own certificate moves agent_0, so the attempts
    //    above were heard by a simulator that does apply commands.
    let own = participant("agent_0", Some(ks.join("enclaves/agent_0")));
    assert!(
        own.cmd.is_some(),
        "agent_0 may publish its own cmd_vel: {:?}",
        own.cmd_error
    );
    // Its first odometry before its commands.
    let first = first_odometry(&own, "agent_0's own participant", sim_log).await;
    // Commands for up to 30 s, until agent_0 has moved: odometry reaching `own` shows
    // that path matched, not yet the secured match of `own`'s cmd_vel writer with the
    // simulator's reader, which can take seconds on a loaded machine.
    let mut last = first;
    let deadline = Instant::now() + Duration::from_secs(30);
    while last.x - first.x <= 0.5 && Instant::now() < deadline {
        let seen = attempt(&own, &watch, 1.0, Vec2::new(1.0, 0.0)).await;
        last = seen.last().map_or(last, |s| s.1);
    }
    eprintln!(
        "agent_0 start {start:?}; seen by agent_1 at {before:?}; at the positive control's start \
         {first:?}, end {last:?}"
    );
    // Where agent_0 was after attempts 1-3: as agent_1 saw it last, else at the positive
    // control's first sample.
    let after_attempts = before.unwrap_or(first);
    assert!(
        (after_attempts - start).norm() < 0.1,
        "agent_0 moved {} m before anyone allowed to command it did",
        (after_attempts - start).norm()
    );
    assert!(
        last.x - first.x > 0.5,
        "the positive control did not move agent_0 within 30 s: the test proves nothing"
    );
    drop(own);
}

#[test]
fn without_a_valid_certificate_or_with_another_agents_nobody_reads_odometry_or_steers_an_agent() {
    let _serial = serial();
    run_inside(
        "without_a_valid_certificate_or_with_another_agents_nobody_reads_odometry_or_steers_an_agent",
        hostile_inside,
    );
}
