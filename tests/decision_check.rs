//! `riskshare report` recomputes every recorded decision from the bag alone (the state at
//! its stamp, the scenario's specs, the method its `RiskState` names): a bag made with
//! non-default method settings is given back decision by decision, and so is a run with
//! message loss, whose decisions name the older samples they used; a bag whose record of
//! those inputs is altered is caught.

use riskshare::bag::check::check_decisions;
use riskshare::bag::{BagOptions, BagWriter, read_trace, record_trial};
use riskshare::model::{Allocation, Relaxation, Split};
use riskshare::runner::{ControllerKind, RunOptions, run_trial_with};
use riskshare::scenario::Scenario;
use std::path::Path;

fn swap(n: usize) -> Scenario {
    Scenario::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/swap6.toml"))
        .expect("swap6")
        .with_agents(n)
        .expect("n agents")
}

#[test]
fn every_decision_of_bags_with_non_default_methods_is_recomputed_exactly() {
    let dir = tempfile::tempdir().expect("tmp");
    let mut first = swap(8);
    first.method = first
        .method
        .with_alpha_c(0.9, 0.5)
        .expect("valid")
        .with_allocation(Allocation::Paper)
        .with_split(Split::World)
        .with_relaxation(Relaxation::Uniform)
        .with_sensing_range(Some(3.0));
    let mut second = swap(8);
    second.method = second
        .method
        .with_allocation(Allocation::Gated)
        .with_share_gate(0.5)
        .expect("valid")
        .with_split(Split::Relative);
    for (k, scn) in [first, second].iter().enumerate() {
        for kind in [
            ControllerKind::Risk,
            ControllerKind::Equal,
            ControllerKind::Centralized,
        ] {
            let bag = dir.path().join(format!("{k}_{}.mcap", kind.name()));
            record_trial(&bag, scn, kind, 3, BagOptions::default()).expect("run");
            let check = check_decisions(&read_trace(&bag).expect("trace"));
            assert!(check.checked > 100, "{}", check.summary());
            assert_eq!(check.consistent, check.checked, "{}", check.summary());
            assert_eq!(check.not_recomputable, 0);
        }
    }
}

#[test]
fn decisions_made_from_lost_observations_name_their_samples_and_are_recomputed_exactly() {
    let dir = tempfile::tempdir().expect("tmp");
    let scn = swap(6);
    let bag = dir.path().join("loss.mcap");
    let mut writer =
        BagWriter::for_trial(&bag, &scn, ControllerKind::Risk, 1, BagOptions::default())
            .expect("bag");
    run_trial_with(
        &scn,
        ControllerKind::Risk,
        1,
        RunOptions {
            observation_loss: 0.3,
        },
        &mut writer,
    )
    .expect("run");
    writer.finish().expect("finish");
    let mut trace = read_trace(&bag).expect("trace");
    let older: usize = trace
        .published
        .iter()
        .map(|p| p.decision.observed.other_stamps.len())
        .sum();
    assert!(older > 100, "only {older} observations from older samples");
    let check = check_decisions(&trace);
    assert!(check.checked > 100);
    assert_eq!(check.consistent, check.checked, "{}", check.summary());
    // Forgetting which samples were old makes decisions that used one unrecomputable:
    // the check is not blind to those inputs.
    for p in trace.published.iter_mut() {
        p.decision.observed.other_stamps.clear();
    }
    let blind = check_decisions(&trace);
    assert!(blind.consistent < blind.checked, "{}", blind.summary());
}

#[test]
fn orca_decisions_name_no_method_and_are_not_recomputed() {
    let dir = tempfile::tempdir().expect("tmp");
    let bag = dir.path().join("orca.mcap");
    record_trial(
        &bag,
        &swap(4),
        ControllerKind::Orca,
        1,
        BagOptions::default(),
    )
    .expect("run");
    let check = check_decisions(&read_trace(&bag).expect("trace"));
    assert_eq!(check.checked, 0);
    assert!(check.not_recomputable > 0);
}
