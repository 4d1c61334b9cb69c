//! The nodes across simulated hosts (issue 15): `launch_scripts/multihost.sh` puts the
//! simulator and the agents in network namespaces of their own on one bridge, inside a
//! private outer namespace that each run creates for itself, with delay, jitter, loss
//! and a cut link where asked. Needs root: skipped loudly otherwise, unless
//! `RISKSHARE_REQUIRE_MULTIHOST=1` (tests/run.sh sets it), which makes it a failure.

use riskshare::metrics::RunSummary;
use riskshare::ros::sim::StateLine;
use riskshare::runner::{self, ControllerKind, StepRecord, StepSink};
use riskshare::scenario::Scenario;
use std::path::Path;
use std::process::{Command, Output};
use std::time::Duration;

mod support;
use support::{bin_dir, output_within, root, serial};

const SWAP6: &str = "scenarios/swap6.toml";

/// Whether this machine can run the script (root); says loudly why not, and fails when
/// `RISKSHARE_REQUIRE_MULTIHOST` is set.
fn available() -> bool {
    let root_user = Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false);
    if root_user {
        return true;
    }
    assert!(
        std::env::var_os("RISKSHARE_REQUIRE_MULTIHOST").is_none(),
        "RISKSHARE_REQUIRE_MULTIHOST is set, but multihost.sh needs root"
    );
    eprintln!("\n*** SKIPPED: launch_scripts/multihost.sh needs root (network namespaces) ***\n");
    false
}

/// Runs multihost.sh with `args`; returns its output after asserting success.
fn multihost(args: &[&str]) -> Output {
    // A lockstep run equals the in-process one only if no step's answer times out (the
    // simulator then applies a zero command); on a loaded machine the default 2 s can
    // pass, so the tests wait up to 60 s, as `experiment processes` does.
    let mut args = args.to_vec();
    if !args.contains(&"realtime") {
        if !args.contains(&"--") {
            args.push("--");
        }
        args.extend(["--step-timeout", "60"]);
    }
    let args = &args[..];
    let out = output_within(
        Command::new(root().join("launch_scripts/multihost.sh"))
            .args(args)
            .env("RISKSHARE_BIN", bin_dir())
            .current_dir(root()),
        Duration::from_secs(240),
    )
    .expect("multihost.sh did not end within 240 s");
    assert!(
        out.status.success(),
        "multihost.sh {args:?} failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
            .lines()
            .filter(|l| !l.contains("rustdds"))
            .collect::<Vec<_>>()
            .join("\n")
    );
    out
}

fn summary(out: &Output) -> RunSummary {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "stdout is not one RunSummary JSON ({e}): {:?}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

fn states(path: &Path) -> Vec<StateLine> {
    std::fs::read_to_string(path)
        .expect("state dump")
        .lines()
        .map(|l| serde_json::from_str(l).expect("state line"))
        .collect()
}

struct Capture(Vec<StateLine>);
impl StepSink for Capture {
    fn on_step(&mut self, rec: &StepRecord<'_>) -> anyhow::Result<()> {
        self.0.push(StateLine::of(rec));
        Ok(())
    }
}

/// Asserts that `got` (a swap6 run across hosts) has the in-process run's summary.
fn assert_equals_in_process(got: &RunSummary, what: &str) {
    let scn = Scenario::from_file(&root().join(SWAP6)).expect("scenario");
    let expected = runner::run_trial(
        &scn,
        ControllerKind::Risk,
        scn.seed,
        &mut Capture(Vec::new()),
    )
    .expect("in-process");
    assert_eq!(got.trials, vec![expected], "{what} differs from in-process");
}

/// Per namespace: (loopback, outside, group, subnet) datagram counts of `--traffic`.
fn traffic(path: &Path) -> Vec<(String, [u64; 4])> {
    std::fs::read_to_string(path)
        .expect("traffic file")
        .lines()
        .map(|l| {
            let w: Vec<&str> = l.split_whitespace().collect();
            assert_eq!(w.len(), 9, "traffic line {l:?}");
            let n = |i: usize| w[i].parse::<u64>().expect("count");
            (w[0].to_string(), [n(2), n(4), n(6), n(8)])
        })
        .collect()
}

#[test]
fn lockstep_swap6_on_three_hosts_equals_the_in_process_run_bit_for_bit_and_stays_on_the_bridge() {
    if !available() {
        return;
    }
    let _serial = serial();
    let dir = tempfile::tempdir().expect("temp dir");
    let dump = dir.path().join("states.jsonl");
    let counts = dir.path().join("traffic.txt");
    let out = multihost(&[
        SWAP6,
        "--hosts",
        "3",
        "--traffic",
        counts.to_str().expect("path"),
        "--",
        "--dump-states",
        dump.to_str().expect("path"),
    ]);
    let got = summary(&out);
    let scn = Scenario::from_file(&root().join(SWAP6)).expect("scenario");
    let mut cap = Capture(Vec::new());
    let expected =
        runner::run_trial(&scn, ControllerKind::Risk, scn.seed, &mut cap).expect("in-process");
    assert_eq!(
        got.trials,
        vec![expected],
        "summary differs from in-process"
    );
    let lines = states(&dump);
    assert_eq!(lines.len(), cap.0.len(), "number of recorded steps");
    for (g, w) in lines.iter().zip(&cap.0) {
        assert_eq!((g.step, g.stamp_nanos), (w.step, w.stamp_nanos));
        assert_eq!(g.bits, w.bits, "states differ at step {}", w.step);
    }
    // Every namespace sent its DDS traffic to the subnet and the SPDP group only.
    let t = traffic(&counts);
    assert_eq!(
        t.len(),
        4,
        "the simulator's and 3 agent hosts' counts: {t:?}"
    );
    for (ns, [lo, outside, group, subnet]) in &t {
        assert_eq!(*lo, 0, "{ns} sent {lo} datagrams to loopback addresses");
        assert_eq!(
            *outside, 0,
            "{ns} sent {outside} datagrams outside the bridge"
        );
        assert!(
            *group > 0 && *subnet > 0,
            "{ns}: the counters saw no DDS traffic at all ({group} group, {subnet} subnet)"
        );
    }
}

#[test]
fn lockstep_swap6_on_three_hosts_without_multicast_equals_the_in_process_run() {
    if !available() {
        return;
    }
    let _serial = serial();
    let dir = tempfile::tempdir().expect("temp dir");
    let counts = dir.path().join("traffic.txt");
    // Multicast dropped on every host; the processes run with --discovery off and every
    // host as --peers (vendored RustDDS, seventh and eighth changes).
    let got = summary(&multihost(&[
        SWAP6,
        "--hosts",
        "3",
        "--unicast-only",
        "--traffic",
        counts.to_str().expect("path"),
        "--",
        "--discovery-timeout",
        "60",
    ]));
    assert_equals_in_process(&got, "run without multicast");
    let t = traffic(&counts);
    assert_eq!(t.len(), 4, "{t:?}");
    for (ns, [lo, _, group, subnet]) in &t {
        assert_eq!(*lo, 0, "{ns} sent {lo} datagrams to loopback addresses");
        assert_eq!(
            *group, 0,
            "{ns} sent {group} datagrams to the multicast group"
        );
        assert!(*subnet > 0, "{ns}: the counters saw no unicast DDS traffic");
    }
}

/// Runs realtime swap6 on 3 hosts at 20 Hz with `impair` (multihost.sh options) and
/// checks that it completes: every agent at its goal, no violation.
fn realtime_completes_without_violations(impair: &[&str]) -> RunSummary {
    let mut args = vec![SWAP6, "--hosts", "3", "--mode", "realtime", "--rate", "20"];
    args.extend_from_slice(impair);
    let got = summary(&multihost(&args));
    let t = &got.trials[0];
    assert_eq!(t.violations, 0, "{impair:?}: {t:?}");
    assert_eq!(
        t.arrived_at_end, 6,
        "{impair:?}: not every agent arrived: {t:?}"
    );
    got
}

#[test]
fn realtime_swap6_on_three_hosts_with_2_ms_delay_and_1_ms_jitter_has_no_violation() {
    if !available() {
        return;
    }
    let _serial = serial();
    realtime_completes_without_violations(&["--delay-ms", "2", "--jitter-ms", "1"]);
}

#[test]
fn realtime_swap6_on_three_hosts_with_5_percent_loss_has_no_violation() {
    if !available() {
        return;
    }
    let _serial = serial();
    realtime_completes_without_violations(&["--loss", "5"]);
}

#[test]
fn an_agent_host_cut_off_mid_run_is_avoided_as_a_stopped_body_and_rejoins() {
    if !available() {
        return;
    }
    let _serial = serial();
    let dir = tempfile::tempdir().expect("temp dir");
    let dump = dir.path().join("states.jsonl");
    // Host 1 holds agent_0 and agent_3 (round robin); cut 2.5 s into the run for 2.5 s.
    realtime_completes_without_violations(&[
        "--delay-ms",
        "2",
        "--cut",
        "1,2.5,2.5",
        "--",
        "--dump-states",
        dump.to_str().expect("path"),
    ]);
    let lines = states(&dump);
    let speed = |l: &StateLine, i: usize| l.velocities[i][0].hypot(l.velocities[i][1]);
    // Every agent ended at its goal (checked above): far from the final position is
    // far from the goal.
    let end = lines.last().expect("states").positions.clone();
    let away = |l: &StateLine, i: usize| {
        (l.positions[i][0] - end[i][0]).hypot(l.positions[i][1] - end[i][1]) > 0.5
    };
    // Steps at which both cut agents stood still (the simulator zeroes a command that
    // stopped coming) while far from their goals.
    let stopped: Vec<usize> = (0..lines.len())
        .filter(|&k| {
            [0, 3]
                .iter()
                .all(|&i| speed(&lines[k], i) < 0.05 && away(&lines[k], i))
        })
        .collect();
    assert!(
        stopped.len() >= 20,
        "agents 0 and 3 stood still away from their goals for only {} steps",
        stopped.len()
    );
    let (first, last) = (stopped[0], *stopped.last().expect("stopped"));
    // Meanwhile the others kept moving (avoiding them) ...
    let moving = (first..=last)
        .filter(|&k| [1, 2, 4, 5].iter().any(|&i| speed(&lines[k], i) > 0.2))
        .count();
    assert!(
        moving * 2 > last - first + 1,
        "the connected agents stood still too ({moving} of {} steps moving)",
        last - first + 1
    );
    // ... and afterwards the cut agents moved again (they rejoined).
    assert!(
        lines[last + 1..]
            .iter()
            .any(|l| speed(l, 0) > 0.5 && speed(l, 3) > 0.5),
        "agents 0 and 3 never moved again after the cut"
    );
}

#[cfg(feature = "security")]
#[test]
fn a_secured_lockstep_swap6_on_three_hosts_equals_the_in_process_run() {
    if !available() {
        return;
    }
    let _serial = serial();
    let dir = tempfile::tempdir().expect("temp dir");
    let ks = dir.path().join("keystore");
    let mk = Command::new(root().join("launch_scripts/make_keystore.sh"))
        .arg(&ks)
        .arg(SWAP6)
        .env("RISKSHARE_BIN", bin_dir())
        .current_dir(root())
        .output()
        .expect("run make_keystore.sh");
    assert!(
        mk.status.success(),
        "make_keystore.sh: {}",
        String::from_utf8_lossy(&mk.stderr)
    );
    let got = summary(&multihost(&[
        SWAP6,
        "--hosts",
        "3",
        "--keystore",
        ks.to_str().expect("path"),
        "--",
        "--discovery-timeout",
        "60",
    ]));
    assert_equals_in_process(&got, "secured run");
}
