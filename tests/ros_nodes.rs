//! The ROS 2 nodes over real DDS, every test inside a private network namespace with
//! only loopback (`unshare -n`), so no discovery traffic can leave the machine.
//! Skipped, loudly, only where unshare is not permitted (CI runs as root).

use riskshare::metrics::RunSummary;
use riskshare::ros::sim::StateLine;
use riskshare::runner::{self, ControllerKind, StepRecord, StepSink};
use riskshare::scenario::Scenario;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn bin_dir() -> PathBuf {
    Path::new(env!("CARGO_BIN_EXE_riskshare-sim"))
        .parent()
        .expect("binary directory")
        .to_path_buf()
}

/// Whether we may create a network namespace; prints why not otherwise.
fn netns_available() -> bool {
    let ok = Command::new("unshare")
        .args(["-n", "true"])
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !ok {
        eprintln!(
            "\n*** SKIPPED: `unshare -n` is not permitted here; DDS tests need a private network \
             namespace (run as root) ***\n"
        );
    }
    ok
}

/// Runs `script` (bash) inside a fresh network namespace with only `lo` up.
fn in_netns(script: &str) -> Output {
    Command::new("unshare")
        .args(["-n", "bash", "-c"])
        .arg(format!("ip link set lo up || exit 97\n{script}"))
        .env("RISKSHARE_BIN", bin_dir())
        .current_dir(root())
        .output()
        .expect("run unshare")
}

struct Capture(Vec<StateLine>);
impl StepSink for Capture {
    fn on_step(&mut self, rec: &StepRecord<'_>) -> anyhow::Result<()> {
        self.0.push(StateLine::of(rec));
        Ok(())
    }
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("riskshare-ros-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir.join(name)
}

fn lockstep_run_equals_in_process(controller: &str, kind: ControllerKind, max_steps: Option<u64>) {
    let dump = tmp(&format!("states-{controller}.jsonl"));
    let graph = tmp(&format!("graph-{controller}.json"));
    let extra = match max_steps {
        Some(m) => format!(" --max-steps {m}"),
        None => String::new(),
    };
    let bag = tmp(&format!("run-{controller}.mcap"));
    let out = in_netns(&format!(
        "launch_scripts/launch.sh scenarios/swap6.toml --mode lockstep --controller {controller} \
         --out {} -- --dump-states {} --graph-dump {}{extra}",
        bag.display(),
        dump.display(),
        graph.display()
    ));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "launch.sh failed: {}\n{stderr}",
        out.status
    );
    let summary: RunSummary = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "stdout is not one RunSummary JSON ({e}): {:?}",
            String::from_utf8_lossy(&out.stdout)
        )
    });

    let mut scn = Scenario::from_file(&root().join("scenarios/swap6.toml")).expect("scenario");
    if let Some(m) = max_steps {
        scn.max_steps = m;
    }
    let mut cap = Capture(Vec::new());
    let expected = runner::run_trial(&scn, kind, scn.seed, &mut cap).expect("in-process run");

    let lines: Vec<StateLine> = std::fs::read_to_string(&dump)
        .expect("state dump")
        .lines()
        .map(|l| serde_json::from_str(l).expect("state line"))
        .collect();
    assert_eq!(lines.len(), cap.0.len(), "number of recorded steps");
    for (got, want) in lines.iter().zip(&cap.0) {
        assert_eq!(got.step, want.step);
        assert_eq!(got.stamp_nanos, want.stamp_nanos);
        assert_eq!(got.bits, want.bits, "states differ at step {}", want.step);
    }
    assert_eq!(summary.controller, controller);
    assert_eq!(
        summary.trials,
        vec![expected],
        "DDS summary differs from the in-process one"
    );
    assert_eq!(summary.trials[0].violations, 0);

    // The bag the simulator recorded scores the same as the live run.
    let report_dir = tmp(&format!("report-{controller}"));
    let rep = Command::new(bin_dir().join("riskshare"))
        .arg("report")
        .arg("--out")
        .arg(&report_dir)
        .arg(&bag)
        .output()
        .expect("riskshare report");
    assert!(
        rep.status.success(),
        "{}",
        String::from_utf8_lossy(&rep.stderr)
    );
    let from_bag: RunSummary = serde_json::from_slice(&rep.stdout).expect("report summary");
    assert_eq!(
        from_bag.trials, summary.trials,
        "bag summary differs from the live one"
    );

    // No coordination messages: every agent's process subscribes only to odometry,
    // specifications, /clock and its own parameter services (plus ROS discovery).
    let graph: std::collections::BTreeMap<String, Vec<(String, String)>> =
        serde_json::from_str(&std::fs::read_to_string(&graph).expect("graph dump"))
            .expect("graph json");
    assert_eq!(
        graph.len(),
        scn.agents.len(),
        "every agent's subscriptions observed"
    );
    for (agent, topics) in &graph {
        for (topic, ty) in topics {
            let allowed = (topic.starts_with("rt/")
                && topic.ends_with("/odom")
                && ty == "nav_msgs::msg::dds_::Odometry_")
                || (topic.starts_with("rt/")
                    && topic.ends_with("/spec")
                    && ty == "riskshare_msgs::msg::dds_::AgentSpec_")
                || topic == "rt/clock"
                || (topic.starts_with(&format!("rq/{agent}/"))
                    && ty.starts_with("rcl_interfaces::srv::dds_::"))
                || topic == "ros_discovery_info"
                || topic == "rt/parameter_events";
            assert!(allowed, "{agent} subscribes to {topic} ({ty})");
            assert!(
                !topic.ends_with("/risk") && !topic.ends_with("/cmd_vel"),
                "{agent} reads {topic}"
            );
        }
        for other in &scn.agents {
            let odom = format!("rt/{}/odom", other.name);
            assert!(
                topics.iter().any(|(t, _)| *t == odom),
                "{agent} does not observe {odom}"
            );
        }
    }
}

#[test]
fn lockstep_swap6_over_dds_reproduces_the_in_process_run_exactly() {
    if !netns_available() {
        return;
    }
    lockstep_run_equals_in_process("risk", ControllerKind::Risk, None);
}

#[test]
fn lockstep_with_equal_shares_reproduces_the_in_process_equal_run() {
    if !netns_available() {
        return;
    }
    lockstep_run_equals_in_process("equal", ControllerKind::Equal, None);
}

#[test]
fn a_second_agent_with_the_same_name_exits_with_a_clear_error() {
    if !netns_available() {
        return;
    }
    let agent = bin_dir().join("riskshare-agent");
    let a = agent.display();
    let out = in_netns(&format!(
        "{a} --scenario scenarios/swap6.toml --name agent_0 2>/dev/null & first=$!; sleep 1.5; \
         timeout 20 {a} --scenario scenarios/swap6.toml --name agent_0; rc=$?; \
         if kill -0 $first 2>/dev/null; then echo FIRST_ALIVE; fi; kill -TERM $first; wait $first; exit $rc"
    ));
    let stderr = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(1),
        "duplicate should fail with 1\n{stderr}"
    );
    assert!(
        stderr.contains("already runs agent \"agent_0\""),
        "{stderr}"
    );
    assert!(
        stdout.contains("FIRST_ALIVE"),
        "the first agent must keep running"
    );
}

#[test]
fn unknown_agent_name_is_refused_before_any_dds() {
    let out = Command::new(bin_dir().join("riskshare-agent"))
        .args(["--scenario", "scenarios/swap6.toml", "--name", "agent_99"])
        .current_dir(root())
        .output()
        .expect("run agent");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("agent_99") && stderr.contains("agent_0"),
        "{stderr}"
    );
}

#[test]
fn list_agents_prints_the_scenario_names_only() {
    let out = Command::new(bin_dir().join("riskshare-sim"))
        .args([
            "--scenario",
            "scenarios/swap6.toml",
            "--list-agents",
            "--agents",
            "3",
        ])
        .current_dir(root())
        .output()
        .expect("run sim");
    assert!(out.status.success());
    assert_eq!(
        String::from_utf8_lossy(&out.stdout),
        "agent_0\nagent_1\nagent_2\n"
    );
}

#[test]
fn simulator_fails_clearly_when_agents_never_appear() {
    if !netns_available() {
        return;
    }
    let out = in_netns(
        "\"$RISKSHARE_BIN/riskshare-sim\" --scenario scenarios/swap6.toml --agents 2 --discovery-timeout 1",
    );
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("agents not discovered") && stderr.contains("agent_0, agent_1"),
        "{stderr}"
    );
    assert!(out.stdout.is_empty(), "no summary on failure");
}

#[test]
fn loopback_discovery_sends_nothing_on_a_non_loopback_interface() {
    if !netns_available() {
        return;
    }
    // Inside the private namespace, a veth pair (both ends in the namespace) plays the
    // LAN: a run with the default (loopback) discovery must not transmit a single
    // packet on it. IPv6 is off on it so that the kernel's own autoconfiguration
    // traffic does not count.
    let out = in_netns(
        r#"ip link add v0 type veth peer name v1 || exit 98
sysctl -qw net.ipv6.conf.v0.disable_ipv6=1 net.ipv6.conf.v1.disable_ipv6=1
ip addr add 192.0.2.1/24 dev v0 && ip link set v1 up && ip link set v0 up
tx() { ip -s -j link show v0 | python3 -c 'import json,sys; print(json.load(sys.stdin)[0]["stats64"]["tx"]["packets"])'; }
before=$(tx)
launch_scripts/launch.sh scenarios/swap6.toml --agents 2 -- --max-steps 50 >/dev/null 2>&1 || exit 99
echo "tx $before $(tx)""#,
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    if out.status.code() == Some(98) {
        eprintln!("\n*** SKIPPED: cannot create a veth pair here ***\n");
        return;
    }
    assert!(
        out.status.success(),
        "run failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let counts: Vec<u64> = stdout
        .split_whitespace()
        .skip(1)
        .map(|t| t.parse().expect("packet count"))
        .collect();
    assert_eq!(counts.len(), 2, "{stdout:?}");
    assert_eq!(
        counts[1] - counts[0],
        0,
        "packets sent on the non-loopback interface"
    );
}
