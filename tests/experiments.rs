//! `riskshare experiment`: the claims the results must support, checked on a fresh run.

use serde_json::Value;
use std::path::Path;
use std::process::Command;

fn experiment(args: &[&str], out: &Path) {
    let status = Command::new(env!("CARGO_BIN_EXE_riskshare"))
        .arg("experiment")
        .args(args)
        .arg("--out")
        .arg(out)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .status()
        .expect("spawn riskshare");
    assert!(status.success(), "riskshare experiment {args:?} failed");
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("read")).expect("json")
}

#[test]
fn paper_study_has_no_ramp_violation_and_every_controller_completes_the_swap() {
    let dir = tempfile::tempdir().expect("tmp");
    experiment(&["paper"], dir.path());
    let r = json(&dir.path().join("paper.json"));
    let ramp = r["ramp"].as_array().expect("ramp");
    let risk = ramp
        .iter()
        .find(|x| x["controller"] == "risk")
        .expect("risk row");
    assert_eq!(risk["trials"], 50);
    assert_eq!(risk["trials_with_violation"], 0, "{risk}");
    assert!(risk["min_distance_m"].as_f64().expect("min") > 5.0);
    let swap = r["swap"].as_array().expect("swap");
    assert_eq!(swap.len(), 4);
    for row in swap {
        assert_eq!(
            row["completed"], row["seeds"],
            "{} did not always complete: {row}",
            row["controller"]
        );
        assert_eq!(row["violations"], 0, "{row}");
    }
    for f in [
        "paper.md",
        "ramp_distance.png",
        "swap_deviation_vs_centralized.png",
        "swap_deviation_vs_equal.png",
        "swap_shares.png",
        "swap_riskmap_risk_peak.png",
    ] {
        let p = dir.path().join(f);
        assert!(
            p.metadata().map(|m| m.len() > 1000).unwrap_or(false),
            "{f} missing or empty"
        );
    }
    let md = std::fs::read_to_string(dir.path().join("paper.md")).expect("md");
    assert!(
        md.contains("402 s vs 617 s") && md.contains("4.7% faster") && md.contains("44% shorter")
    );
    // 50 ramp bags and one per swap controller, readable by `riskshare report`.
    let bags: Vec<_> = std::fs::read_dir(dir.path().join("bags"))
        .expect("bags")
        .collect();
    assert_eq!(bags.len(), 54);
}

#[test]
fn every_study_runs_in_quick_mode_and_writes_its_tables() {
    let dir = tempfile::tempdir().expect("tmp");
    experiment(&["all", "--quick"], dir.path());
    for f in [
        "README.md",
        "paper.md",
        "scale.md",
        "calibration.md",
        "sensitivity.md",
        "loss.md",
        "split.md",
        "scale_decision_time.png",
        "calibration.png",
        "sensitivity_c.png",
        "split_ramp_speed.png",
    ] {
        assert!(dir.path().join(f).exists(), "{f} missing");
    }
    let scale = json(&dir.path().join("scale.json"));
    assert!(
        scale
            .as_array()
            .expect("rows")
            .iter()
            .any(|r| r["sensing_range_m"].is_number())
    );
}

#[test]
fn the_relative_split_lets_the_ramp_merge_flow_without_violation() {
    let dir = tempfile::tempdir().expect("tmp");
    experiment(&["split", "--quick"], dir.path());
    let rows = json(&dir.path().join("split.json"));
    let find = |scenario: &str, split: &str, controller: &str| -> Value {
        rows.as_array()
            .expect("rows")
            .iter()
            .find(|r| {
                r["scenario"] == scenario && r["split"] == split && r["controller"] == controller
            })
            .unwrap_or_else(|| panic!("no row {scenario}/{split}/{controller}"))
            .clone()
    };
    for scenario in ["ramp_merge", "swap6"] {
        let world = find(scenario, "world", "risk");
        let relative = find(scenario, "relative", "risk");
        assert_eq!(relative["violations"], 0, "{relative}");
        assert_eq!(relative["completed"], relative["trials"], "{relative}");
        // Splitting around the observed velocities throttles the co-moving traffic
        // less than method.md's world-frame split (README, "On method.md").
        let dev = |r: &Value| r["mean_deviation"].as_f64().expect("deviation");
        assert!(
            dev(&relative) < dev(&world),
            "{scenario}: {relative} vs {world}"
        );
    }
}

#[test]
fn calibration_failure_rates_respect_the_chance_bound() {
    let dir = tempfile::tempdir().expect("tmp");
    experiment(&["calibration", "--quick"], dir.path());
    let rows = json(&dir.path().join("calibration.json"));
    for r in rows.as_array().expect("rows") {
        let tight = r["counts"]["tight"].as_u64().expect("tight");
        assert!(
            tight > 100,
            "too few tight constraints to say anything: {r}"
        );
        let lo = r["tight_interval"][0].as_f64().expect("interval");
        let bound = r["bound"].as_f64().expect("bound");
        assert!(lo <= bound, "the chance bound 1 - alpha does not hold: {r}");
    }
}

#[test]
fn five_percent_message_loss_leaves_the_six_agent_swap_without_violation() {
    let dir = tempfile::tempdir().expect("tmp");
    experiment(&["loss"], dir.path());
    for r in json(&dir.path().join("loss.json"))
        .as_array()
        .expect("rows")
    {
        if r["loss"].as_f64() == Some(0.05) && r["controller"] != "orca" {
            assert_eq!(r["violations"], 0, "{r}");
            assert_eq!(r["completed"], r["seeds"], "{r}");
        }
    }
}
