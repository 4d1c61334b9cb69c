//! Bags recorded by the simulator node over DDS:
//! - `launch_scripts/swap6.sh --out` and `riskshare run scenarios/swap6.toml --out` of
//!   the same seed hold the same odometry and the same `/riskshare/markers`, and both
//!   bags pass the two Python readers;
//! - a simulator stopped by SIGINT or SIGTERM mid-run leaves a finished bag that both
//!   Python readers open, holding every step the simulator integrated.
//!
//! Every DDS process runs inside a private network namespace (only loopback).

mod support;

use riskshare::bag::reader::bag_stats;
use riskshare::bag::{BagMessage, BagReader, read_trace, trial_from_bag};
use riskshare::metrics::RunSummary;
use std::path::Path;
use std::process::Command;
use support::{bin_dir, check_bag, in_netns, netns_available, python, root};

/// `(topic, log time, decoded message, raw CDR)` of every odometry message, file order.
type OdomRecord = (String, u64, BagMessage, Vec<u8>);

fn odometry(bag: &Path) -> Vec<OdomRecord> {
    messages_on(bag, "/odom")
}

/// [`odometry`] for every topic ending in `suffix`.
fn messages_on(bag: &Path, suffix: &str) -> Vec<OdomRecord> {
    let mut reader = BagReader::open(bag).expect("bag opens");
    let mut out = Vec::new();
    while let Some(raw) = reader.next_raw() {
        let raw = raw.expect("message");
        if !raw.topic.ends_with(suffix) {
            continue;
        }
        let (topic, log, data) = (raw.topic.clone(), raw.log_time, raw.data.clone());
        let msg = reader.decode(raw).expect("decodes").message;
        out.push((topic, log, msg, data));
    }
    out
}

#[test]
fn swap6_over_dds_and_in_process_record_the_same_odometry() {
    if !netns_available() {
        return;
    }
    let dir = tempfile::tempdir().expect("tmp");
    let dds_bag = dir.path().join("dds.mcap");
    let run_bag = dir.path().join("run.mcap");
    let out = in_netns(&format!(
        "launch_scripts/swap6.sh --seed 3 --out {} -- --step-timeout 60",
        dds_bag.display()
    ));
    assert!(
        out.status.success(),
        "swap6.sh failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let live: RunSummary = serde_json::from_slice(&out.stdout).expect("summary JSON");
    let run = Command::new(bin_dir().join("riskshare"))
        .arg("run")
        .arg(root().join("scenarios/swap6.toml"))
        .args(["--seed", "3", "--out"])
        .arg(&run_bag)
        .output()
        .expect("riskshare run");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let in_process: RunSummary = serde_json::from_slice(&run.stdout).expect("summary JSON");
    assert_eq!(live.trials, in_process.trials, "the runs themselves agree");

    let a = odometry(&dds_bag);
    let b = odometry(&run_bag);
    let steps = in_process.trials[0].steps as usize + 1;
    assert_eq!(b.len(), 6 * steps, "in-process bag: 6 agents x every state");
    assert_eq!(a.len(), b.len(), "same number of odometry messages");
    for (k, (x, y)) in a.iter().zip(&b).enumerate() {
        assert_eq!(
            (&x.0, x.1),
            (&y.0, y.1),
            "message {k}: topic or log time differ"
        );
        assert_eq!(x.2, y.2, "message {k} on {} differs", x.0);
        assert_eq!(x.3, y.3, "message {k} on {}: CDR bytes differ", x.0);
    }
    // The simulator's markers (drawn from the RiskStates it received and the commands it
    // applied) are the in-process run's to the byte, one array per state.
    let a = messages_on(&dds_bag, "/riskshare/markers");
    let b = messages_on(&run_bag, "/riskshare/markers");
    assert_eq!(b.len(), steps, "one marker array per state");
    assert_eq!(a.len(), b.len(), "same number of marker arrays");
    for (k, (x, y)) in a.iter().zip(&b).enumerate() {
        assert_eq!(x.1, y.1, "marker array {k}: log time differs");
        assert!(x.3 == y.3, "marker array {k} at {} ns differs", x.1);
    }

    if let Some(py) = python() {
        for bag in [&dds_bag, &run_bag] {
            let view = check_bag(&py, bag);
            assert_eq!(
                view["steps"].as_u64(),
                Some(steps as u64),
                "{}",
                bag.display()
            );
            assert_eq!(
                view["min_distance_m"].as_f64(),
                Some(in_process.trials[0].min_distance_m),
                "{}",
                bag.display()
            );
        }
    }
}

/// Starts a realtime swap (20 steps/s, about 9 s of stepping) with one agent process
/// per agent, sends `signal` to the simulator 4 s after it starts stepping, and checks
/// the bag it leaves.
fn interrupted_sim_leaves_a_complete_bag(signal: &str) {
    if !netns_available() {
        return;
    }
    let dir = tempfile::tempdir().expect("tmp");
    let bag = dir.path().join("cut.mcap");
    let stats = dir.path().join("stats.json");
    let summary = dir.path().join("summary.json");
    let out = in_netns(&format!(
        r#"B="$RISKSHARE_BIN"; S=scenarios/swap6.toml
RUST_LOG=info "$B/riskshare-sim" --scenario $S --mode realtime --rate 20 --out {bag} --stats {stats} > {summary} 2> {bag}.log &
sim=$!
agents=()
for n in $("$B/riskshare-sim" --scenario $S --list-agents); do
  "$B/riskshare-agent" --scenario $S --name "$n" --mode realtime >/dev/null 2>&1 &
  agents+=($!)
done
# Interrupt 4 s into the stepping (discovery can take a while on a loaded machine).
for _ in $(seq 600); do grep -q "all agents discovered" {bag}.log 2>/dev/null && break; sleep 0.1; done
sleep 4
kill -{signal} $sim
wait $sim; rc=$?
for p in "${{agents[@]}}"; do kill -TERM $p; done
for p in "${{agents[@]}}"; do wait $p; done
exit $rc"#,
        bag = bag.display(),
        stats = stats.display(),
        summary = summary.display(),
    ));
    assert!(
        out.status.success(),
        "the simulator must exit cleanly on SIG{signal}: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).expect("stats written"))
            .expect("stats JSON");
    assert_eq!(stats["interrupted"], true, "{stats}");
    let integrated = stats["steps"].as_u64().expect("steps");
    assert!(
        integrated > 5 && integrated < 150,
        "the run must be cut mid-way: {integrated} steps"
    );

    // A finished bag (summary section written), read without truncation.
    let totals = bag_stats(&bag).expect("bag").expect("bag has its summary");
    let trace = read_trace(&bag).expect("trace");
    assert_eq!(trace.truncated, None);
    let decided = trace
        .steps
        .iter()
        .filter(|s| !s.decisions.is_empty())
        .count() as u64;
    assert_eq!(
        decided, integrated,
        "one recorded step (state + decisions) per integrated step"
    );
    assert_eq!(trace.steps.len() as u64, integrated, "no step beyond them");
    for (k, s) in trace.steps.iter().enumerate() {
        assert_eq!(s.step, k as u64, "steps 0..{integrated} in order");
    }
    assert_eq!(totals.end_ns, (integrated - 1) * 100_000_000, "last stamp");
    // The summary the simulator printed is the one the bag recomputes.
    let live: RunSummary =
        serde_json::from_str(&std::fs::read_to_string(&summary).expect("summary"))
            .expect("summary JSON");
    assert_eq!(
        live.trials,
        vec![trial_from_bag(&bag).expect("bag").summary]
    );

    if let Some(py) = python() {
        let view = check_bag(&py, &bag);
        assert_eq!(view["steps"].as_u64(), Some(integrated));
    }
}

#[test]
fn sigint_mid_run_leaves_a_finished_bag_with_every_integrated_step() {
    interrupted_sim_leaves_a_complete_bag("INT");
}

#[test]
fn sigterm_mid_run_leaves_a_finished_bag_with_every_integrated_step() {
    interrupted_sim_leaves_a_complete_bag("TERM");
}
