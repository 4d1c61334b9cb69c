//! `riskshare experiment paper --quick --processes`: the six-agent swap with one agent
//! process per agent over DDS (lockstep) gives exactly the in-process table.
//!
//! The experiment puts every launch in its own network namespace when it runs as root
//! on a host with a network, or runs them as they are when it already is inside one;
//! both ways are run here. Skipped (loudly) where namespaces are not permitted, so
//! that no DDS traffic of a test ever reaches a real network.

mod support;

use serde_json::Value;
use std::path::Path;
use std::process::Command;
use support::{bin_dir, netns_available, root};

fn check(out: &Path, isolation: &str) {
    let md = std::fs::read_to_string(out.join("paper_processes.md")).expect("paper_processes.md");
    assert!(
        md.contains("**Every DDS trial summary equals the in-process one exactly: yes**"),
        "{md}"
    );
    assert!(md.contains("centralized (in-process only)"), "{md}");
    assert!(md.contains("orca (in-process only)"), "{md}");
    let r: Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("paper_processes.json")).expect("json"),
    )
    .expect("json");
    assert_eq!(r["all_equal"], true, "{r}");
    assert_eq!(r["rows_equal"], true);
    assert_eq!(r["isolation"], isolation);
    let trials = r["trials"].as_array().expect("trials");
    // risk and equal, seeds 1 and 2 (--quick), the figure seed (1) among them.
    assert_eq!(trials.len(), 4);
    for t in trials {
        assert_eq!(t["dds"], t["in_process"], "{t}");
        assert_eq!(t["equal"], true);
    }
    let controllers: Vec<&str> = r["rows"]
        .as_array()
        .expect("rows")
        .iter()
        .map(|row| row["controller"].as_str().expect("name"))
        .collect();
    assert_eq!(controllers, ["risk", "equal"]);
    // The rows are paper.json's swap rows, number for number.
    let paper: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("paper.json")).expect("paper.json"))
            .expect("json");
    for row in r["rows"].as_array().expect("rows") {
        let same = paper["swap"]
            .as_array()
            .expect("swap")
            .iter()
            .find(|p| p["controller"] == row["controller"])
            .expect("paper row");
        assert_eq!(same, row);
    }
}

#[test]
fn processes_table_equals_the_in_process_table_with_one_namespace_per_launch() {
    if !netns_available() {
        return;
    }
    let dir = tempfile::tempdir().expect("tmp");
    let status = Command::new(bin_dir().join("riskshare"))
        .args(["experiment", "paper", "--quick", "--processes", "--out"])
        .arg(dir.path())
        .current_dir(root())
        .status()
        .expect("riskshare experiment");
    assert!(status.success(), "riskshare experiment failed: {status}");
    check(dir.path(), "unshare");
}

#[test]
fn processes_table_equals_the_in_process_table_inside_a_namespace() {
    if !netns_available() {
        return;
    }
    let dir = tempfile::tempdir().expect("tmp");
    let status = Command::new("unshare")
        .args(["-n", "sh", "-c", "ip link set lo up && exec \"$@\"", "sh"])
        .arg(bin_dir().join("riskshare"))
        .args(["experiment", "paper", "--quick", "--processes", "--out"])
        .arg(dir.path())
        .current_dir(root())
        .status()
        .expect("riskshare experiment");
    assert!(status.success(), "riskshare experiment failed: {status}");
    check(dir.path(), "already_isolated");
}
