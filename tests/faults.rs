//! Faults over real DDS: a killed and restarted agent, a killed simulator, message loss
//! on loopback, and clock anomalies. Every run happens inside a private network
//! namespace with only loopback (`unshare -n`), and every run also checks its bag: every
//! step the simulator integrated is in it, and every decision it holds recomputes.
//!
//! Skipped, loudly, only where unshare is not permitted (CI runs as root).

use riskshare::bag::{Trace, read_trace};
use riskshare::metrics::RunSummary;
use riskshare::model::{QpStatus, Vec2};
use riskshare::msgs::{Odometry, RiskStateMsg, TwistStamped};
use riskshare::ros::DdsKind;
use riskshare::ros::sim::SimStats;
use riskshare::ros::{self, MessageKind, RosContextConfig, convert};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The scenario of every run here.
const SWAP6: &str = "scenarios/swap6.toml";

mod support;
use support::{bin_dir, in_netns, netns_available, run_inside, serial};

fn bin(name: &str) -> PathBuf {
    bin_dir().join(name)
}

/// Children killed (SIGKILL, by PID) and reaped when dropped, so that a failing
/// assertion leaves nothing running.
struct Children(Vec<Child>);
impl Drop for Children {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> T {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}\n{text}", path.display()))
}

/// Item 5: the bag holds every step the simulator integrated, consecutively stamped
/// (read_trace checks that each step's stamp is `step * dt`), plus the final state.
fn assert_bag_has_every_step(trace: &Trace, stats: &SimStats, dt: f64) {
    assert!(
        trace.truncated.is_none(),
        "bag of a finished run is truncated: {:?}",
        trace.truncated
    );
    assert_eq!(
        trace.steps.len() as u64,
        stats.steps + 1,
        "bag steps vs the simulator's integrated steps (+ the final state)"
    );
    let last = trace.steps.last().expect("steps");
    assert_eq!(
        last.stamp_nanos,
        riskshare::world::stamp_nanos(stats.steps, dt),
        "last stamp in the bag"
    );
}

/// The longest run of consecutive steps in which agent `j` was recorded `Stale`:
/// (first step, length).
fn longest_stale_run(trace: &Trace, j: usize) -> (usize, usize) {
    let mut best = (0, 0);
    let mut start = None;
    for (s, step) in trace.steps.iter().enumerate() {
        let stale = step
            .decided
            .iter()
            .position(|&i| i == j)
            .is_some_and(|p| step.decisions[p].status == QpStatus::Stale);
        match (stale, start) {
            (true, None) => start = Some(s),
            (false, Some(s0)) => {
                if s - s0 > best.1 {
                    best = (s0, s - s0);
                }
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s0) = start
        && trace.steps.len() - s0 > best.1
    {
        best = (s0, trace.steps.len() - s0);
    }
    best
}

#[test]
fn a_killed_agent_stays_a_stopped_body_the_others_avoid_it_and_it_rejoins_after_restart() {
    let _serial = serial();
    if !netns_available() {
        return;
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path().display();
    // Realtime at 5x real time (50 Hz, dt 0.1 s). agent_2 is killed 1 s of wall time
    // (about step 50, on its way to the centre) after the start and restarted 3 s later.
    let out = in_netns(&format!(
        r#"set -u
B="$RISKSHARE_BIN"
"$B/riskshare-sim" --scenario {SWAP6} --mode realtime --rate 50 --cmd-timeout 0.1 \
  --out {d}/run.mcap --stats {d}/stats.json > {d}/summary.json 2> {d}/sim.log &
sim=$!
declare -A P
for i in 0 1 2 3 4 5; do
  "$B/riskshare-agent" --scenario {SWAP6} --name agent_$i --mode realtime 2> {d}/agent_$i.log &
  P[$i]=$!
done
for t in $(seq 300); do grep -q "starting" {d}/sim.log && break; sleep 0.05; done
sleep 1.0
kill -KILL ${{P[2]}}; wait ${{P[2]}} 2>/dev/null
sleep 3.0
"$B/riskshare-agent" --scenario {SWAP6} --name agent_2 --mode realtime 2> {d}/agent_2b.log &
P[2]=$!
( sleep 60 & s=$!; trap 'kill $s; exit 0' TERM; wait $s; kill -TERM $sim ) >/dev/null 2>&1 & guard=$!
wait $sim; rc=$?
kill $guard 2>/dev/null
for i in 0 1 2 3 4 5; do kill -TERM ${{P[$i]}} 2>/dev/null; done
wait
exit $rc"#
    ));
    let sim_log = std::fs::read_to_string(dir.path().join("sim.log")).unwrap_or_default();
    assert!(
        out.status.success(),
        "run failed: {}\n{}\n{sim_log}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: RunSummary = read_json(&dir.path().join("summary.json"));
    let stats: SimStats = read_json(&dir.path().join("stats.json"));
    let trial = &summary.trials[0];
    eprintln!(
        "killed agent: steps {}, completion {:?} s, min margin {:.3} m, violations {}, \
         misses {}, longest miss run {} steps",
        trial.steps,
        trial.completion_time_s,
        trial.min_margin_m,
        trial.violations,
        stats.misses,
        stats.max_consecutive_misses
    );
    assert_eq!(trial.violations, 0, "the others must keep avoiding it");
    assert!(
        trial.completion_time_s.is_some(),
        "the restarted agent rejoins and the run completes: {trial:?}"
    );
    assert!(
        stats.max_consecutive_misses >= 100,
        "3 s at 50 Hz without agent_2 should be >= 100 missed steps: {stats:?}"
    );

    let trace = read_trace(&dir.path().join("run.mcap")).expect("bag");
    assert_bag_has_every_step(&trace, &stats, trace.scenario.dt);
    // The bag records the dead agent as a stopped body: status Stale, zero command
    // (after the last command it sent expired), yet still moved by the noise.
    let (first, len) = longest_stale_run(&trace, 2);
    assert!(len >= 100, "agent_2 recorded stale for only {len} steps");
    let run = &trace.steps[first..first + len];
    let expired = 10; // 0.1 s of cmd timeout at 50 Hz is 5 steps
    for step in &run[expired..] {
        let p = step.decided.iter().position(|&i| i == 2).expect("recorded");
        assert_eq!(
            step.decisions[p].command,
            Vec2::zeros(),
            "dead agent commanded non-zero at step {}",
            step.step
        );
    }
    let p0 = run[expired].states[2].position;
    let p1 = run[len - 1].states[2].position;
    let drift = (p1 - p0).norm();
    assert!(
        drift > 0.0 && drift < 0.1,
        "a stopped body moves only by its noise: drifted {drift} m"
    );
    assert!(
        !std::fs::read_to_string(dir.path().join("agent_2b.log"))
            .unwrap_or_default()
            .contains("already runs agent"),
        "the restarted agent must not take its dead predecessor for a duplicate"
    );
}

async fn killed_simulator_inside() {
    let dir = tempfile::tempdir().expect("temp dir");
    let bag = dir.path().join("run.mcap");
    let log = |name: &str| std::fs::File::create(dir.path().join(name)).expect("log file");
    let sim = Command::new(bin("riskshare-sim"))
        .args(["--scenario", SWAP6, "--mode", "realtime", "--rate", "50"])
        .arg("--out")
        .arg(&bag)
        .stdout(Stdio::null())
        .stderr(log("sim.log"))
        .spawn()
        .expect("start sim");
    let mut children = Children(vec![sim]);
    for i in 0..6 {
        let name = format!("agent_{i}");
        children.0.push(
            Command::new(bin("riskshare-agent"))
                .args(["--scenario", SWAP6, "--name", &name, "--mode", "realtime"])
                .args(["--stale-timeout", "0.3", "--exit-after-stale", "1.5"])
                .stderr(log(&format!("{name}.log")))
                .spawn()
                .expect("start agent"),
        );
    }

    let cfg = RosContextConfig::from_vars(None, None, None, None).expect("config");
    let context = ros::make_context(&cfg, 8).expect("context");
    let mut node = context
        .new_node(
            ros::node_name("fault_listener").expect("name"),
            ros2_client::NodeOptions::new().enable_rosout(false),
        )
        .expect("node");
    let topic = |kind| ros::create_topic(&node, "agent_0", kind).expect("topic");
    let (risk_t, cmd_t) = (topic(MessageKind::Risk), topic(MessageKind::CmdVel));
    let risk_sub = node
        .create_subscription::<RiskStateMsg>(&risk_t, Some(MessageKind::Risk.dds_qos()))
        .expect("risk subscription");
    let cmd_sub = node
        .create_subscription::<TwistStamped>(&cmd_t, Some(MessageKind::CmdVel.dds_qos()))
        .expect("cmd_vel subscription");

    // Let the run go for about 100 steps (2 s of wall time at 50 Hz), then SIGKILL the
    // simulator.
    let deadline = Instant::now() + Duration::from_secs(40);
    let mut last_live_stamp = 0u64;
    let cut = riskshare::world::stamp_nanos(100, 0.1);
    while last_live_stamp < cut {
        assert!(Instant::now() < deadline, "the run never reached step 100");
        while let Ok(Some((m, _))) = risk_sub.take() {
            if m.status != RiskStateMsg::STATUS_STALE {
                last_live_stamp = last_live_stamp.max(m.header.stamp.to_nanos());
            }
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    children.0[0].kill().expect("SIGKILL the simulator");
    let _ = children.0[0].wait();
    let killed_at = Instant::now();

    // The agents: odometry stale -> zero command with status STALE -> exit 0.
    let mut stale_risk = false;
    let mut last_cmd: Option<Vec2> = None;
    let mut exited = [None; 6];
    while exited.iter().any(Option::is_none) && killed_at.elapsed() < Duration::from_secs(15) {
        while let Ok(Some((m, _))) = risk_sub.take() {
            if m.status == RiskStateMsg::STATUS_STALE {
                stale_risk = true;
            } else {
                last_live_stamp = last_live_stamp.max(m.header.stamp.to_nanos());
            }
        }
        while let Ok(Some((m, _))) = cmd_sub.take() {
            // f64::MAX: no box, so the command is read as sent (finite, or refused).
            last_cmd = Some(
                riskshare::validate::command(&m, f64::MAX)
                    .expect("finite command")
                    .velocity,
            );
        }
        for (i, slot) in exited.iter_mut().enumerate() {
            if slot.is_none()
                && let Ok(Some(status)) = children.0[i + 1].try_wait()
            {
                *slot = Some((status, killed_at.elapsed()));
            }
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    for (i, e) in exited.iter().enumerate() {
        let log =
            std::fs::read_to_string(dir.path().join(format!("agent_{i}.log"))).unwrap_or_default();
        let (status, after) = e.unwrap_or_else(|| panic!("agent_{i} still running\n{log}"));
        eprintln!(
            "agent_{i} exited with {status} {:.2} s after the kill",
            after.as_secs_f64()
        );
        assert!(status.success(), "agent_{i}: {status}\n{log}");
        assert!(
            after >= Duration::from_secs_f64(1.0),
            "agent_{i} left before its odometry was stale for --exit-after-stale"
        );
        assert!(log.contains("the simulator is gone"), "agent_{i}: {log}");
    }
    assert!(
        stale_risk,
        "agent_0 never reported STATUS_STALE after the kill"
    );
    assert_eq!(
        last_cmd,
        Some(Vec2::zeros()),
        "agent_0's last command is not zero"
    );

    // The bag: readable up to the last chunk written before the kill.
    let trace = read_trace(&bag).expect("a killed recorder's bag stays readable");
    let n = trace.steps.len();
    eprintln!(
        "killed simulator: bag has {n} steps (agents answered up to step {}), truncated: {:?}",
        last_live_stamp / 100_000_000,
        trace.truncated
    );
    assert!(n >= 40, "only {n} steps recovered (a chunk is ~40 steps)");
    let last = trace.steps.last().expect("steps").stamp_nanos;
    assert!(
        last <= last_live_stamp,
        "bag has a step ({last} ns) later than any the agents answered ({last_live_stamp} ns)"
    );
    let summary = trace.summary();
    assert_eq!(summary.violations, 0);
    drop(node);
}

#[test]
fn a_killed_simulator_leaves_a_readable_bag_and_its_agents_stop_then_exit_cleanly() {
    let _serial = serial();
    run_inside(
        "a_killed_simulator_leaves_a_readable_bag_and_its_agents_stop_then_exit_cleanly",
        killed_simulator_inside,
    );
}

/// One message-loss run: what the table shows.
#[derive(Debug)]
struct LossRow {
    p: f64,
    method: String,
    measured: Option<f64>,
    summary: riskshare::metrics::TrialSummary,
    stats: SimStats,
}

/// How loss is injected on `lo`: netem where the kernel has it, else an iptables
/// `statistic` rule (this development machine's kernel has no sch_netem). The script
/// prints `METHOD name` first and, at the end, `COUNTED total dropped` (iptables only).
fn loss_script(p: f64) -> (String, String) {
    let pct = p * 100.0;
    let setup = format!(
        r#"if [ "{p}" = "0" ]; then echo "METHOD none"; ipt=""
elif tc qdisc add dev lo root netem loss {pct}% 2>/dev/null; then echo "METHOD netem"; ipt=""
else
  ipt=""
  for c in iptables-legacy iptables; do
    if command -v $c >/dev/null && $c -A INPUT -i lo -p udp 2>/dev/null; then ipt=$c; break; fi
  done
  [ -n "$ipt" ] || exit 96
  $ipt -A INPUT -i lo -p udp -m statistic --mode random --probability {p} -j DROP || exit 96
  echo "METHOD $ipt-statistic"
fi"#
    );
    let count = r#"if [ -n "$ipt" ]; then
  $ipt -L INPUT -v -x -n | awk 'NR==3{t=$1} NR==4{d=$1} END{print "COUNTED", t, d}'
fi"#
    .to_string();
    (setup, count)
}

/// One run at loss `p`: `None` when loss cannot be injected here, `Err((p, why))` when a
/// run above 5% did not get going.
fn loss_run(p: f64, dir: &Path) -> Option<Result<LossRow, (f64, String)>> {
    let (setup, count) = loss_script(p);
    let tag = format!("{:02}", (p * 100.0).round() as u32);
    let bag = dir.join(format!("loss{tag}.mcap"));
    let stats = dir.join(format!("loss{tag}.json"));
    let out = in_netns(&format!(
        r#"{setup}
( sleep 90 & s=$!; trap 'kill $s; exit 0' TERM; wait $s; kill -TERM $$ ) >/dev/null 2>&1 & guard=$!
launch_scripts/launch.sh {SWAP6} --mode realtime --rate 50 --out {} -- --stats {} \
   --discovery-timeout 60 > {}/summary{tag}.json 2> {}/loss{tag}.log
rc=$?
kill $guard 2>/dev/null
{count}
exit $rc"#,
        bag.display(),
        stats.display(),
        dir.display(),
        dir.display()
    ));
    let stdout = String::from_utf8_lossy(&out.stdout);
    if out.status.code() == Some(96) {
        eprintln!("\n*** SKIPPED: neither netem nor iptables can inject loss here ***\n");
        return None;
    }
    let log = std::fs::read_to_string(dir.join(format!("loss{tag}.log"))).unwrap_or_default();
    if !out.status.success() && p > 0.05 {
        // Reported, not required (safety is asked up to 5% loss): at 20% loss RustDDS's
        // discovery sometimes does not complete within the timeout.
        let why = log
            .lines()
            .rev()
            .find(|l| l.contains("riskshare-sim: error"))
            .unwrap_or("run failed")
            .to_string();
        eprintln!("p = {p}: {why}");
        return Some(Err((p, why)));
    }
    assert!(
        out.status.success(),
        "p = {p}: run failed: {}\n{stdout}\n{log}",
        out.status
    );
    let method = stdout
        .lines()
        .find_map(|l| l.strip_prefix("METHOD "))
        .unwrap_or("?")
        .to_string();
    let measured = stdout.lines().find_map(|l| {
        let mut it = l.strip_prefix("COUNTED ")?.split_whitespace();
        let total: f64 = it.next()?.parse().ok()?;
        let dropped: f64 = it.next()?.parse().ok()?;
        (total > 0.0).then(|| dropped / total)
    });
    let summary: RunSummary = read_json(&dir.join(format!("summary{tag}.json")));
    let stats: SimStats = read_json(&stats);
    let trace = read_trace(&bag).expect("bag");
    assert_bag_has_every_step(&trace, &stats, trace.scenario.dt);
    // Decisions made from lost or late samples name the samples they used, so the bag
    // alone gives every one back.
    let check = riskshare::bag::check::check_decisions(&trace);
    eprintln!("p = {p}: {}", check.summary());
    assert!(check.checked > 0, "p = {p}: {}", check.summary());
    assert_eq!(
        check.consistent,
        check.checked,
        "p = {p}: {}",
        check.summary()
    );
    Some(Ok(LossRow {
        p,
        method,
        measured,
        summary: summary.trials.into_iter().next().expect("one trial"),
        stats,
    }))
}

#[test]
fn message_loss_on_loopback_keeps_the_swap_safe_at_five_percent() {
    let _serial = serial();
    if !netns_available() {
        return;
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let mut rows = Vec::new();
    let mut failed = Vec::new();
    for p in [0.0, 0.01, 0.05, 0.20] {
        match loss_run(p, dir.path()) {
            Some(Ok(r)) => rows.push(r),
            Some(Err(f)) => failed.push(f),
            None => return,
        }
    }
    eprintln!(
        "\nswap6 over DDS, realtime 50 Hz (5x real time), UDP loss on lo\n\
         | p | injected by | measured loss | steps | completion (s) | violations | min margin (m) | late fraction | longest miss run | max cmd gap (ms) |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    for r in &rows {
        eprintln!(
            "| {:.0}% | {} | {} | {} | {} | {} | {:.3} | {:.3} | {} | {:.0} |",
            r.p * 100.0,
            r.method,
            r.measured
                .map_or("-".to_string(), |m| format!("{:.1}%", m * 100.0)),
            r.summary.steps,
            r.summary
                .completion_time_s
                .map_or("not completed".to_string(), |c| format!("{c:.1}")),
            r.summary.violations,
            r.summary.min_margin_m,
            r.stats.late_fraction,
            r.stats.max_consecutive_misses,
            r.stats.max_command_gap_ms
        );
    }
    for (p, why) in &failed {
        eprintln!(
            "| {:.0}% | - | - | - | {why} | - | - | - | - | - |",
            p * 100.0
        );
    }
    for r in rows.iter().filter(|r| r.p <= 0.05) {
        assert_eq!(r.summary.violations, 0, "violation at p = {}", r.p);
        assert!(
            r.summary.completion_time_s.is_some(),
            "not completed at p = {}",
            r.p
        );
    }
    if let Some(r) = rows.iter().find(|r| r.p == 0.05)
        && let Some(m) = r.measured
    {
        assert!(
            (0.03..0.07).contains(&m),
            "the injected loss was {m}, not about 5%"
        );
    }
}

async fn clock_anomalies_inside() {
    let dir = tempfile::tempdir().expect("temp dir");
    let stats_path = dir.path().join("stats.json");
    // No agent processes: this test plays agent_0 itself.
    let sim = Command::new(bin("riskshare-sim"))
        .args(["--scenario", SWAP6, "--agents", "2", "--mode", "realtime"])
        .args([
            "--rate",
            "50",
            "--wait-agents",
            "none",
            "--max-steps",
            "100000",
        ])
        .arg("--stats")
        .arg(&stats_path)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.path().join("sim.log")).expect("log"))
        .spawn()
        .expect("start sim");
    let mut children = Children(vec![sim]);

    let cfg = RosContextConfig::from_vars(None, None, None, None).expect("config");
    let context = ros::make_context(&cfg, 2).expect("context");
    let mut node = context
        .new_node(
            ros::node_name("clock_tester").expect("name"),
            ros2_client::NodeOptions::new().enable_rosout(false),
        )
        .expect("node");
    // The spinner keeps the node's view of the graph (matched readers) current.
    let _spinner = ros::spawn_spinner(&mut node).expect("spinner");
    let topic = |kind| ros::create_topic(&node, "agent_0", kind).expect("topic");
    let (odom_t, cmd_t) = (topic(MessageKind::Odom), topic(MessageKind::CmdVel));
    let odom_sub = node
        .create_subscription::<Odometry>(&odom_t, Some(MessageKind::Odom.dds_qos()))
        .expect("odom subscription");
    let cmd_pub = node
        .create_publisher::<TwistStamped>(&cmd_t, Some(MessageKind::CmdVel.dds_qos()))
        .expect("cmd_vel publisher");

    let mut latest: Option<(u64, Vec2)> = None;
    let deadline = Instant::now() + Duration::from_secs(30);
    while latest.is_none() || cmd_pub.get_subscription_count(&node) == 0 {
        assert!(Instant::now() < deadline, "no odometry from the simulator");
        while let Ok(Some((m, _))) = odom_sub.take() {
            let s = convert::odom_state(&m).expect("odometry");
            latest = Some((s.stamp_nanos, s.position));
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    // For 0.6 s, answer every odometry with `stamp_of(k)` and `u`; returns the position
    // before and after.
    async fn phase(
        odom_sub: &ros2_client::Subscription<Odometry>,
        cmd_pub: &ros2_client::Publisher<TwistStamped>,
        latest: &mut Option<(u64, Vec2)>,
        stamp_of: impl Fn(u64) -> u64,
        u: Vec2,
    ) -> (Vec2, Vec2) {
        let start = latest.expect("odometry").1;
        let until = Instant::now() + Duration::from_millis(600);
        while Instant::now() < until {
            while let Ok(Some((m, _))) = odom_sub.take() {
                let s = convert::odom_state(&m).expect("odometry");
                *latest = Some((s.stamp_nanos, s.position));
                cmd_pub
                    .publish(convert::command(stamp_of(s.stamp_nanos), u))
                    .expect("publish");
            }
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        (start, latest.expect("odometry").1)
    }
    // 1. Stamped 60 s ahead of the simulator: never applied.
    let (a, b) = phase(
        &odom_sub,
        &cmd_pub,
        &mut latest,
        |k| k + 60_000_000_000,
        Vec2::new(1.0, 0.0),
    )
    .await;
    assert!(
        (b - a).norm() < 0.05,
        "a command from the future moved the agent {} m",
        (b - a).norm()
    );
    // 2. Genuine commands (the stamp of the odometry answered) still are, i.e. the
    //    future-stamped ones did not shadow them.
    let (a, b) = phase(&odom_sub, &cmd_pub, &mut latest, |k| k, Vec2::new(0.5, 0.0)).await;
    assert!(
        b.x - a.x > 0.5,
        "a genuine command after future-stamped ones was not applied: moved {} m",
        b.x - a.x
    );
    // 3. Sim time jumps backwards: commands stamped 0, older than the one held.
    let (a, b) = phase(
        &odom_sub,
        &cmd_pub,
        &mut latest,
        |_| 0,
        Vec2::new(-1.0, 0.0),
    )
    .await;
    assert!(
        b.x - a.x > -0.05,
        "a command older than the held one was applied: moved {} m",
        b.x - a.x
    );
    // 4. A hostile 1e6 m/s command with a genuine stamp: applied clamped into the box
    //    (u_max 1 m/s per axis, dt 0.1 s): 0.6 s at 50 steps/s is at most 30 steps of
    //    at most sqrt(2) * 0.1 m each.
    let (a, b) = phase(
        &odom_sub,
        &cmd_pub,
        &mut latest,
        |k| k,
        Vec2::new(1e6, -1e6),
    )
    .await;
    assert!(
        (b - a).norm() < 30.0 * 0.1 * 2f64.sqrt() + 0.5,
        "an out-of-box command moved the agent {} m",
        (b - a).norm()
    );
    let sim_pid = children.0[0].id().to_string();
    let _ = Command::new("kill").args(["-INT", &sim_pid]).status();
    let waited = Instant::now();
    while children.0[0].try_wait().ok().flatten().is_none() {
        assert!(
            waited.elapsed() < Duration::from_secs(10),
            "sim did not stop"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let stats: SimStats = read_json(&stats_path);
    eprintln!(
        "clock anomalies: {} cmd_vel stamps rejected; {} out-of-box commands clamped",
        stats.rejected_stamps, stats.clamped_commands
    );
    assert!(stats.rejected_stamps > 0, "{stats:?}");
    assert!(stats.clamped_commands > 0, "{stats:?}");
    drop(cmd_pub);
    drop(node);
}

#[test]
fn commands_stamped_in_the_future_or_the_past_are_ignored_by_the_simulator() {
    let _serial = serial();
    run_inside(
        "commands_stamped_in_the_future_or_the_past_are_ignored_by_the_simulator",
        clock_anomalies_inside,
    );
}

/// Item 4: 50 agent processes and the simulator in realtime at 20 Hz (2x real time for
/// dt = 0.1 s) on this machine, 200 steps: no violation, every step in the bag, and the
/// numbers docs/failures.md reports.
#[test]
fn fifty_agent_processes_in_realtime_at_20_hz_stay_safe() {
    let _serial = serial();
    if !netns_available() {
        return;
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path().display();
    // More than 12 RustDDS participants need multicast on loopback (docs/ros.md); it
    // stays inside this namespace.
    //
    // The agents run the scenario's method, the second edition's defaults (gated
    // shares, `relclip` split, staged relaxation). Under this load (2 cores for 51
    // processes) most commands reach the simulator 1-3 steps after the state they
    // answer; without the simulator's command-age limit (`--max-command-age`, default
    // 2: an older answer is zeroed) 4 of 9 runs violated the margin, with it 0 of 17
    // (docs/failures.md, "Load"). The test keeps that default: it is what makes the
    // node stack safe under load, not a setting tuned for the test.
    let out = in_netns(&format!(
        r#"ip link set lo multicast on || exit 98
( sleep 150 & s=$!; trap 'kill $s; exit 0' TERM; wait $s; kill -TERM $$ ) >/dev/null 2>&1 & guard=$!
t0=$(date +%s%N)
launch_scripts/launch.sh {SWAP6} --agents 50 --mode realtime --rate 20 --out {d}/run.mcap -- \
  --max-steps 200 --stats {d}/stats.json --discovery-timeout 90 > {d}/summary.json 2> {d}/run.log
rc=$?
echo "WALL_MS $(( ($(date +%s%N) - t0) / 1000000 ))"
kill $guard 2>/dev/null
exit $rc"#
    ));
    let log = std::fs::read_to_string(dir.path().join("run.log")).unwrap_or_default();
    // Every error a node reported (any case; RustDDS's own "Cannot remove" at teardown
    // left out) and what launch.sh said, so that a failure names its cause.
    let tail: Vec<&str> = log
        .lines()
        .filter(|l| {
            let lower = l.to_lowercase();
            (lower.contains("error") && !l.contains("Cannot remove")) || l.contains("launch.sh")
        })
        .take(40)
        .collect();
    assert!(
        out.status.success(),
        "50-agent run failed: {}\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        tail.join("\n")
    );
    let summary: RunSummary = read_json(&dir.path().join("summary.json"));
    let stats: SimStats = read_json(&dir.path().join("stats.json"));
    let trial = &summary.trials[0];
    let applied: u64 = stats.applied_command_age_steps.iter().sum();
    eprintln!(
        "\n50 agents, realtime 20 Hz, {} steps in {:.1} s ({}):\n\
         late fraction {:.3} (commands not stamped with the current step at its tick), \
         applied by age in steps {:?} of {applied}, zero commands {}, \
         longest miss run {} steps, max command gap {:.0} ms, max step interval {:.0} ms, \
         latency p50 {:.1} ms p99 {:.1} ms (on-time ones), aged out {}, min margin {:.3} m, \
         violations {}",
        stats.steps,
        stats.wall_s,
        String::from_utf8_lossy(&out.stdout).trim(),
        stats.late_fraction,
        stats.applied_command_age_steps,
        stats.zero_commands,
        stats.max_consecutive_misses,
        stats.max_command_gap_ms,
        stats.max_step_interval_ms,
        stats.latency_us.p50 / 1e3,
        stats.latency_us.p99 / 1e3,
        stats.aged_out,
        trial.min_margin_m,
        trial.violations
    );
    assert_eq!(stats.agents, 50);
    assert_eq!(
        stats.applied_command_age_steps.get(3),
        Some(&0),
        "a command answering a state more than 2 steps old was applied: {:?}",
        stats.applied_command_age_steps
    );
    assert_eq!(trial.violations, 0, "violation under load");
    let trace = read_trace(&dir.path().join("run.mcap")).expect("bag");
    assert_bag_has_every_step(&trace, &stats, trace.scenario.dt);
}
