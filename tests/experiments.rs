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
        "rules.md",
        "scale_decision_time.png",
        "scale_step_cost.png",
        "calibration.png",
        "sensitivity_c.png",
        "rules_completion.png",
        "rules_shares_gated.png",
        "rules_ramp_speed.png",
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
    // The crowd rows: riskshare and ORCA over the same neighbour lists.
    for controller in ["risk", "orca"] {
        assert!(
            scale
                .as_array()
                .expect("rows")
                .iter()
                .any(|r| r["scenario"] == "crowd"
                    && r["controller"] == controller
                    && r["wall_ms_per_step"].is_number()),
            "no crowd row for {controller}: {scale}"
        );
    }
}

/// The second edition's claims on the quick rules study: the defaults keep every swap and
/// ramp run safe and complete, the gated shares never jump where the paper's do, every
/// interacting pair agrees on its shares, the clipped relative split lets the ramp
/// traffic flow where the world split (the first edition) brakes it, and the first
/// edition row is exactly the paper / world / uniform controller.
#[test]
fn rules_study_defaults_are_safe_smooth_and_agree() {
    let dir = tempfile::tempdir().expect("tmp");
    experiment(&["rules", "--quick"], dir.path());
    let rows = json(&dir.path().join("rules.json"));
    let rows = rows.as_array().expect("rows");
    let find = |case: &str, controller: &str| -> &Value {
        rows.iter()
            .find(|r| r["case"] == case && r["controller"] == controller)
            .unwrap_or_else(|| panic!("no row {case} / {controller}"))
    };
    for r in rows.iter().filter(|r| r["controller"] == "gated / relclip") {
        assert_eq!(r["violations"], 0, "{r}");
        assert_eq!(r["completed"], r["seeds"], "{r}");
        assert_eq!(r["share_loosening"], 0, "{r}");
        assert!(
            r["share_disagreement_max"].as_f64().expect("max") < 1e-12,
            "{r}"
        );
    }
    let gated = find("swap, N = 6", "gated / relclip");
    let paper = find("swap, N = 6", "paper / relclip");
    assert_eq!(gated["share_jumps"], 0, "{gated}");
    assert!(paper["share_jumps"].as_u64().expect("jumps") > 0, "{paper}");
    let dev = |r: &Value| r["mean_intervention_s"].as_f64().expect("intervention");
    let relclip = find("ramp merge", "gated / relclip");
    let first = find("ramp merge", "first edition");
    assert!(dev(relclip) < dev(first), "{relclip} vs {first}");
    let md = std::fs::read_to_string(dir.path().join("rules.md")).expect("md");
    assert!(
        md.contains("## The second edition's targets, judged from the table"),
        "{md}"
    );
}

/// `--first-edition` runs a study with the paper's shares, the world split and the
/// uniform relaxation, and says so on its page.
#[test]
fn first_edition_flag_runs_the_first_edition_and_labels_its_pages() {
    let dir = tempfile::tempdir().expect("tmp");
    experiment(&["loss", "--quick", "--first-edition"], dir.path());
    let md = std::fs::read_to_string(dir.path().join("loss.md")).expect("md");
    assert!(md.contains("**First edition**"), "{md}");
    let index = std::fs::read_to_string(dir.path().join("README.md")).expect("index");
    assert!(index.contains("--first-edition"), "{index}");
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
