//! The ROS 2 nodes over real DDS, every test inside a private network namespace with
//! only loopback (`unshare -n`), so no discovery traffic can leave the machine.
//! Skipped, loudly, only where unshare is not permitted (CI runs as root).

use riskshare::metrics::RunSummary;
use riskshare::ros::sim::StateLine;
use riskshare::runner::{self, ControllerKind, StepRecord, StepSink};
use riskshare::scenario::Scenario;
use std::path::{Path, PathBuf};
use std::process::Command;

mod support;
use support::{bin_dir, in_netns, netns_available, root};

struct Capture(Vec<StateLine>);
impl StepSink for Capture {
    fn on_step(&mut self, rec: &StepRecord<'_>) -> anyhow::Result<()> {
        self.0.push(StateLine::of(rec));
        Ok(())
    }
}

/// The simulator's state dump (`--dump-states`) equals the in-process states `want`, step
/// for step and bit for bit, and has as many steps.
fn assert_states_equal(dump: &Path, want: &[StateLine]) {
    let lines: Vec<StateLine> = std::fs::read_to_string(dump)
        .expect("state dump")
        .lines()
        .map(|l| serde_json::from_str(l).expect("state line"))
        .collect();
    for (got, want) in lines.iter().zip(want) {
        assert_eq!(got.step, want.step);
        assert_eq!(got.stamp_nanos, want.stamp_nanos);
        assert_eq!(got.bits, want.bits, "states differ at step {}", want.step);
    }
    assert_eq!(lines.len(), want.len(), "number of recorded steps");
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("riskshare-ros-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir.join(name)
}

fn lockstep_run_equals_in_process(controller: &str, kind: ControllerKind, max_steps: Option<u64>) {
    lockstep_scenario_equals_in_process(
        &root().join("scenarios/swap6.toml"),
        controller,
        kind,
        max_steps,
    );
}

fn lockstep_scenario_equals_in_process(
    scenario: &Path,
    controller: &str,
    kind: ControllerKind,
    max_steps: Option<u64>,
) {
    lockstep_trial_equals_in_process(scenario, controller, kind, max_steps, None);
}

/// Trial `seed` (the scenario's own seed if `None`) of `scenario`, run by the simulator
/// and one agent process per agent in lockstep over DDS, equals the in-process run bit
/// for bit (every state of every step), and so do its summary and its bag's.
fn lockstep_trial_equals_in_process(
    scenario: &Path,
    controller: &str,
    kind: ControllerKind,
    max_steps: Option<u64>,
    seed: Option<u64>,
) {
    let tag = format!(
        "{controller}-{}-{}",
        scenario
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("scn"),
        seed.map_or_else(|| "default".to_string(), |s| s.to_string())
    );
    let dump = tmp(&format!("states-{tag}.jsonl"));
    let graph = tmp(&format!("graph-{tag}.json"));
    let extra = match max_steps {
        Some(m) => format!(" --max-steps {m}"),
        None => String::new(),
    };
    let seed_arg = seed.map_or_else(String::new, |s| format!(" --seed {s}"));
    let bag = tmp(&format!("run-{tag}.mcap"));
    let out = in_netns(&format!(
        "launch_scripts/launch.sh {} --mode lockstep --controller {controller}{seed_arg} \
         --out {} -- --step-timeout 60 --dump-states {} --graph-dump {}{extra}",
        scenario.display(),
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

    let mut scn = Scenario::from_file(scenario).expect("scenario");
    if let Some(m) = max_steps {
        scn.max_steps = m;
    }
    let mut cap = Capture(Vec::new());
    let expected =
        runner::run_trial(&scn, kind, seed.unwrap_or(scn.seed), &mut cap).expect("in-process run");

    assert_states_equal(&dump, &cap.0);
    assert_eq!(summary.controller, controller);
    assert_eq!(
        summary.trials,
        vec![expected],
        "DDS summary differs from the in-process one"
    );
    assert_eq!(summary.trials[0].violations, 0);

    // The bag the simulator recorded scores the same as the live run.
    let report_dir = tmp(&format!("report-{tag}"));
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
    // Every decision the simulator recorded is given back by recomputing it from the
    // bag alone (the state at its stamp, the specs, the method its RiskState names).
    let rep_err = String::from_utf8_lossy(&rep.stderr);
    let counts: Vec<u64> = rep_err
        .split("decisions consistent: ")
        .nth(1)
        .and_then(|rest| rest.lines().next())
        .map(|l| {
            l.split(" of ")
                .filter_map(|w| w.split_whitespace().next()?.parse().ok())
                .collect()
        })
        .unwrap_or_default();
    assert!(
        counts.len() == 2 && counts[0] == counts[1] && counts[0] > 0,
        "report: {rep_err}"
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
                !topic.ends_with("/risk")
                    && !topic.ends_with("/cmd_vel")
                    && !topic.ends_with("/cmd_accel"),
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

/// The simulator of a lockstep run waits for a slow agent: agent_3 is stopped (SIGSTOP)
/// for 1.2 s, longer than the agents' `stale_timeout` (0.5 s) and well inside the
/// simulator's step timeout (5 s here, 2 s by default). The others, having answered, hear
/// no odometry all that time; the run must still equal the in-process one state for state
/// (a zero command they sent for their own silence used to replace their answers). The
/// stopped agent must come back: RustDDS 0.15.1 ended its event loop on the EINTR that
/// `epoll_wait` returns after SIGSTOP and SIGCONT, and the agent never heard from the
/// simulator again (vendor/README.md, tenth change).
#[test]
fn a_lockstep_run_waiting_for_a_stalled_agent_longer_than_the_stale_timeout_equals_the_in_process_run()
 {
    if !netns_available() {
        return;
    }
    let (dump, stats) = (tmp("stall-states.jsonl"), tmp("stall-stats.json"));
    let (log, summary) = (tmp("stall-sim.log"), tmp("stall-summary.json"));
    let out = in_netns(&format!(
        r#"B="$RISKSHARE_BIN"; S=scenarios/swap6.toml
RUST_LOG=info "$B/riskshare-sim" --scenario $S --mode lockstep --step-timeout 5 --dump-states {dump} --stats {stats} > {summary} 2> {log} &
sim=$!
agents=()
for n in $("$B/riskshare-sim" --scenario $S --list-agents); do
  "$B/riskshare-agent" --scenario $S --name "$n" --mode lockstep 2>/dev/null &
  agents+=($!)
done
# Stop agent_3 as the stepping starts (the whole run takes well under a second).
for _ in $(seq 3000); do grep -q "all agents discovered" {log} 2>/dev/null && break; sleep 0.01; done
kill -STOP ${{agents[3]}}; sleep 1.2; kill -CONT ${{agents[3]}}
wait $sim; rc=$?
for p in "${{agents[@]}}"; do wait $p; done
exit $rc"#,
        dump = dump.display(),
        stats = stats.display(),
        summary = summary.display(),
        log = log.display(),
    ));
    assert!(
        out.status.success(),
        "the stalled run failed: {}\n{}",
        out.status,
        std::fs::read_to_string(&log).unwrap_or_default()
    );
    let stats: riskshare::ros::sim::SimStats =
        serde_json::from_slice(&std::fs::read(&stats).expect("stats")).expect("stats json");
    assert!(
        stats.max_step_interval_ms >= 1000.0,
        "the simulator never waited for the stopped agent (longest step {} ms): the stop \
         came after the run",
        stats.max_step_interval_ms
    );
    // The stats name the step that ended the wait: one after the first, within the run.
    assert!(
        matches!(stats.max_step_interval_step, Some(s) if s >= 1 && s < stats.steps),
        "the longest step's index {:?} is not a step of the run's {}",
        stats.max_step_interval_step,
        stats.steps
    );
    assert_eq!(stats.misses, 0, "a 1.2 s wait is inside the step timeout");
    let scn = Scenario::from_file(&root().join("scenarios/swap6.toml")).expect("scenario");
    let mut cap = Capture(Vec::new());
    let expected = runner::run_trial(&scn, ControllerKind::Risk, scn.seed, &mut cap).expect("run");
    assert_states_equal(&dump, &cap.0);
    let summary: RunSummary =
        serde_json::from_slice(&std::fs::read(&summary).expect("summary")).expect("summary json");
    assert_eq!(summary.trials, vec![expected]);
}

#[test]
fn lockstep_with_equal_shares_reproduces_the_in_process_equal_run() {
    if !netns_available() {
        return;
    }
    lockstep_run_equals_in_process("equal", ControllerKind::Equal, None);
}

#[test]
fn lockstep_double_integrator_ramp_merge_over_dds_reproduces_the_in_process_run_exactly() {
    if !netns_available() {
        return;
    }
    // Every vehicle a double integrator: accelerations on /<agent>/cmd_accel
    // (AccelStamped), clamped by the simulator into the box of the step they answer.
    let ramp = root().join("scenarios/ramp_merge.toml");
    let scn = Scenario::from_file(&ramp).expect("ramp_merge");
    assert!(scn.agents.iter().all(|a| a.spec.dynamics.is_double()));
    for seed in [1, 4] {
        lockstep_trial_equals_in_process(&ramp, "risk", ControllerKind::Risk, None, Some(seed));
    }
    // The simulator's bag records the agents' accelerations and what it applied.
    let bag = tmp("run-risk-ramp_merge-4.mcap");
    let mut types = std::collections::BTreeMap::new();
    for rec in riskshare::bag::BagReader::open(&bag).expect("bag") {
        let rec = rec.expect("message");
        types.insert(rec.topic, rec.ty);
    }
    for a in &scn.agents {
        for topic in ["cmd_accel", "cmd_accel_applied"] {
            assert_eq!(
                types.get(&format!("/{}/{topic}", a.name)),
                Some(&riskshare::bag::MsgType::AccelStamped),
                "{} {topic}: {types:?}",
                a.name
            );
        }
        assert!(!types.contains_key(&format!("/{}/cmd_vel", a.name)));
    }
    // And the live bag opens in rosbags and mcap-ros2-support with those types.
    if let Some(py) = support::python() {
        let view = support::check_bag(&py, &bag);
        for a in &scn.agents {
            for topic in ["cmd_accel", "cmd_accel_applied"] {
                assert_eq!(
                    view["types"][format!("/{}/{topic}", a.name)].as_str(),
                    Some("geometry_msgs/msg/AccelStamped"),
                    "{view}"
                );
            }
        }
    }
}

#[test]
fn agents_over_dds_follow_the_scenarios_first_edition_method_exactly() {
    if !netns_available() {
        return;
    }
    // The agents take `method.allocation`, `split` and `relaxation` from the scenario
    // file, as `riskshare run` does: here the first edition (paper / world / uniform).
    let text = std::fs::read_to_string(root().join("scenarios/swap6.toml")).expect("swap6");
    assert!(
        text.contains("[method]\n"),
        "swap6.toml has a [method] table"
    );
    let first = tmp("swap6_first_edition.toml");
    let edited: String = text
        .lines()
        .filter(|l| {
            !l.starts_with("allocation") && !l.starts_with("split") && !l.starts_with("relaxation")
        })
        .collect::<Vec<_>>()
        .join("\n")
        .replacen(
            "[method]\n",
            "[method]\nallocation = \"paper\"\nsplit = \"world\"\nrelaxation = \"uniform\"\n",
            1,
        );
    std::fs::write(&first, edited).expect("write scenario");
    let scn = Scenario::from_file(&first).expect("scenario");
    assert_eq!(
        (
            scn.method.allocation,
            scn.method.split,
            scn.method.relaxation
        ),
        (
            riskshare::model::Allocation::Paper,
            riskshare::model::Split::World,
            riskshare::model::Relaxation::Uniform
        )
    );
    lockstep_scenario_equals_in_process(&first, "risk", ControllerKind::Risk, None);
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
    // traffic does not count. With `lo` as Linux leaves it (no MULTICAST flag), then
    // with the flag, in lockstep and in realtime, where the simulator sends its
    // odometry by loopback multicast: the namespace's multicast packet counter shows
    // realtime sending at least one more per odometry sample (3 agents x its steps,
    // from its --stats) than lockstep.
    let out = in_netns(
        r#"ip link add v0 type veth peer name v1 || exit 98
sysctl -qw net.ipv6.conf.v0.disable_ipv6=1 net.ipv6.conf.v1.disable_ipv6=1
ip addr add 192.0.2.1/24 dev v0 && ip link set v1 up && ip link set v0 up
tx() { ip -s -j link show v0 | python3 -c 'import json,sys; print(json.load(sys.stdin)[0]["stats64"]["tx"]["packets"])'; }
mcast() { awk '/^IpExt:/ { if (!h) { for (i = 1; i <= NF; i++) k[i] = $i; h = 1 } else { for (i = 1; i <= NF; i++) if (k[i] == "OutMcastPkts") print $i } }' /proc/net/netstat; }
run() {
  local label="$1"; shift
  local t0 m0; t0=$(tx); m0=$(mcast)
  launch_scripts/launch.sh scenarios/swap6.toml --agents 3 "$@" --stats /tmp/riskshare-fanout-$$.json \
    >/dev/null 2>/tmp/riskshare-fanout-$$.log || { tail -5 /tmp/riskshare-fanout-$$.log >&2; exit 99; }
  local steps; steps=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["steps"])' /tmp/riskshare-fanout-$$.json)
  echo "$label $(( $(tx) - t0 )) $(( $(mcast) - m0 )) $(grep -c 'sent once by loopback multicast' /tmp/riskshare-fanout-$$.log) $steps"
}
run plain -- --max-steps 50
ip link set lo multicast on
run lockstep -- --max-steps 200
run realtime --mode realtime --rate 50 -- --max-steps 200
rm -f /tmp/riskshare-fanout-$$.log /tmp/riskshare-fanout-$$.json"#,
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
    // label -> [packets on v0, multicast packets sent, fan-out log lines, steps]
    let row = |label: &str| -> Vec<u64> {
        let line = stdout
            .lines()
            .find(|l| l.split_whitespace().next() == Some(label))
            .unwrap_or_else(|| panic!("no {label} row in {stdout:?}"));
        line.split_whitespace()
            .skip(1)
            .map(|v| v.parse().expect("count"))
            .collect()
    };
    let (plain, lock, rt) = (row("plain"), row("lockstep"), row("realtime"));
    for (run, r) in [("plain lo", &plain), ("lockstep", &lock), ("realtime", &rt)] {
        assert_eq!(
            r[0], 0,
            "packets sent on the non-loopback interface ({run}): {stdout}"
        );
    }
    assert_eq!(
        (plain[2], lock[2], rt[2]),
        (0, 0, 1),
        "fan-out reported: {stdout}"
    );
    let extra = rt[1].saturating_sub(lock[1]);
    assert!(rt[3] >= 50, "realtime run too short: {stdout}");
    assert!(
        extra >= 3 * rt[3],
        "realtime odometry did not go by loopback multicast: {extra} more multicast packets \
         than lockstep for 3 agents x {} steps ({stdout})",
        rt[3]
    );
}

#[test]
fn launch_pins_one_cpu_per_process_round_robin_and_leaves_no_process_behind() {
    if !netns_available() {
        return;
    }
    // Every process launch.sh starts carries a marker in its environment; scanning
    // /proc for it finds them (never by name). During a run with --pin-cpus each must
    // be allowed exactly one CPU, the simulator the first allowed one, the agents round
    // robin after it; after launch.sh returns, with or without pinning, none may be
    // left.
    let out = in_netns(
        r#"mark="riskshare-launch-test-$$"
ours() { for e in /proc/[0-9]*/environ; do tr '\0' '\n' < "$e" 2>/dev/null | grep -qx "RISKSHARE_MARK=$mark" && { p=${e#/proc/}; echo "${p%/environ}"; }; done; }
allowed="$(sed -n 's/^Cpus_allowed_list:[[:space:]]*//p' /proc/self/status)"
echo "allowed $allowed"
RISKSHARE_MARK=$mark launch_scripts/launch.sh scenarios/swap6.toml --agents 3 --mode realtime --rate 50   --pin-cpus -- --max-steps 150 >/dev/null 2>/dev/null &
lp=$!
sleep 1.5
for p in $(ours); do
  [[ $p == $lp ]] && continue
  echo "proc $(tr '\0' ' ' < /proc/$p/cmdline | awk '{print $1}' | xargs basename) $(sed -n 's/^Cpus_allowed_list:[[:space:]]*//p' /proc/$p/status)"
done
wait $lp || exit 99
echo "left_pinned $(ours | wc -l)"
RISKSHARE_MARK=$mark launch_scripts/launch.sh scenarios/swap6.toml --agents 3 -- --max-steps 50 >/dev/null 2>&1 || exit 99
echo "left_unpinned $(ours | wc -l)""#,
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "run failed: {}\n{stdout}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let value = |key: &str| -> Vec<String> {
        stdout
            .lines()
            .filter_map(|l| l.strip_prefix(&format!("{key} ")))
            .map(str::to_string)
            .collect()
    };
    let allowed = &value("allowed")[0];
    let cpus: Vec<String> = allowed
        .split(',')
        .flat_map(|r| match r.split_once('-') {
            Some((a, b)) => {
                let (a, b): (u32, u32) = (a.parse().expect("cpu"), b.parse().expect("cpu"));
                (a..=b).map(|c| c.to_string()).collect::<Vec<_>>()
            }
            None => vec![r.to_string()],
        })
        .collect();
    let procs = value("proc");
    let sims: Vec<&String> = procs
        .iter()
        .filter(|p| p.starts_with("riskshare-sim "))
        .collect();
    let mut agents: Vec<String> = procs
        .iter()
        .filter(|p| p.starts_with("riskshare-agent "))
        .map(|p| p["riskshare-agent ".len()..].to_string())
        .collect();
    assert_eq!(sims.len(), 1, "{stdout}");
    assert_eq!(agents.len(), 3, "{stdout}");
    assert_eq!(
        sims[0].as_str(),
        format!("riskshare-sim {}", cpus[0]),
        "{stdout}"
    );
    // The agents are on CPUs 1, 2, 3 modulo the count (the order /proc lists them in
    // need not be the start order, so compare as multisets).
    let mut want: Vec<String> = (1..=3).map(|i| cpus[i % cpus.len()].clone()).collect();
    agents.sort();
    want.sort();
    assert_eq!(agents, want, "{stdout}");
    assert_eq!(value("left_pinned"), vec!["0"], "{stdout}");
    assert_eq!(value("left_unpinned"), vec!["0"], "{stdout}");
}
