//! Bags of in-process runs: they recompute the live summary exactly, and the same
//! scenario and seed give the same bytes.

use riskshare::bag::{BagOptions, read_trace, record_trial, trial_from_bag};
use riskshare::runner::{self, ControllerKind, NullSink};
use riskshare::scenario::Scenario;
use std::path::Path;

fn swap(n: usize) -> Scenario {
    let scn = Scenario::from_file(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenarios/swap6.toml"
    )))
    .expect("swap6 loads");
    scn.with_agents(n).expect("n agents")
}

#[test]
fn summary_from_the_bag_equals_the_live_summary_for_every_controller() {
    let dir = tempfile::tempdir().expect("tmp");
    let scn = swap(4);
    for kind in [
        ControllerKind::Risk,
        ControllerKind::Equal,
        ControllerKind::Centralized,
    ] {
        let path = dir.path().join(format!("{}.mcap", kind.name()));
        let live = record_trial(&path, &scn, kind, 3, BagOptions::default()).expect("run");
        let unrecorded = runner::run_trial(&scn, kind, 3, &mut NullSink).expect("run");
        assert_eq!(live, unrecorded, "recording must not change the run");
        let back = trial_from_bag(&path).expect("bag reads");
        assert_eq!(back.truncated, None);
        assert_eq!(back.run.controller, kind.name());
        assert_eq!(back.summary, live, "{}", kind.name());
    }
}

#[test]
fn the_trace_holds_every_step_with_states_and_decisions() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("t.mcap");
    let scn = swap(3);
    let live =
        record_trial(&path, &scn, ControllerKind::Risk, 1, BagOptions::default()).expect("run");
    let trace = read_trace(&path).expect("trace");
    assert_eq!(trace.names.len(), 3);
    assert_eq!(
        trace.steps.len() as u64,
        live.steps + 1,
        "initial..final states"
    );
    let last = trace.steps.last().expect("steps");
    assert!(last.decisions.is_empty(), "the final state has no decision");
    for s in &trace.steps[..trace.steps.len() - 1] {
        assert_eq!(s.decisions.len(), 3);
        assert_eq!(s.decided, vec![0, 1, 2]);
    }
    assert_eq!(
        trace.steps[0].states[0].position,
        scn.for_trial(1).agents[0].start
    );
}

#[test]
fn recording_the_same_trial_twice_gives_byte_identical_bags() {
    let dir = tempfile::tempdir().expect("tmp");
    let scn = swap(6);
    let (a, b) = (dir.path().join("a.mcap"), dir.path().join("b.mcap"));
    record_trial(&a, &scn, ControllerKind::Risk, 9, BagOptions::default()).expect("a");
    record_trial(&b, &scn, ControllerKind::Risk, 9, BagOptions::default()).expect("b");
    let (ba, bb) = (std::fs::read(&a).expect("a"), std::fs::read(&b).expect("b"));
    assert!(ba == bb, "same scenario and seed, different bytes");
    let c = dir.path().join("c.mcap");
    record_trial(&c, &scn, ControllerKind::Risk, 10, BagOptions::default()).expect("c");
    assert!(
        std::fs::read(&c).expect("c") != ba,
        "another seed, another bag"
    );
}

#[test]
fn a_truncated_bag_gives_the_summary_of_what_could_be_read() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("full.mcap");
    let scn = swap(6);
    let opts = BagOptions {
        chunk_bytes: 16 * 1024,
        ..BagOptions::default()
    };
    let live = record_trial(&path, &scn, ControllerKind::Risk, 2, opts).expect("run");
    let bytes = std::fs::read(&path).expect("read");
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).expect("write");
    let trace = read_trace(&cut).expect("a truncated bag still reads");
    let why = trace.truncated.clone().expect("marked truncated");
    assert!(why.contains("truncated"), "{why}");
    assert!(trace.steps.len() > 10);
    assert!((trace.steps.len() as u64) < live.steps);
    let part = trace.summary();
    assert!(part.steps < live.steps);
    assert!(part.min_distance_m >= live.min_distance_m);
}
