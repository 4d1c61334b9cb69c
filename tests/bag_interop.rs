//! Bags from the in-process runner open in the Python ecosystem: `mcap` +
//! `mcap-ros2-support` decode (and re-encode) every message through the schema text,
//! `rosbags.rosbag2.Reader` opens the file, and the minimum distance recomputed in Python
//! from the decoded odometry equals the one `riskshare report` computes.
//!
//! Needs python3 with venv and PyPI; the virtual environment is created once under the
//! target directory. Set RISKSHARE_SKIP_PY=1 to skip (loudly).

use riskshare::bag::{BagOptions, record_trial};
use riskshare::report::{ReportArgs, cli_report};
use riskshare::runner::ControllerKind;
use riskshare::scenario::Scenario;
use std::path::{Path, PathBuf};
use std::process::Command;

const MANIFEST: &str = env!("CARGO_MANIFEST_DIR");

mod support;
use support::check_bag as check;

/// The venv's python, creating the venv from tests/interop/requirements.txt if missing.
fn python() -> Option<PathBuf> {
    if std::env::var("RISKSHARE_SKIP_PY").is_ok_and(|v| v == "1") {
        eprintln!(
            "\n*** SKIPPED: RISKSHARE_SKIP_PY=1, the Python interop checks of the bags did \
             NOT run ***\n"
        );
        return None;
    }
    // tests/run.sh prepares one venv for every Python check and names it here.
    if let Ok(py) = std::env::var("RISKSHARE_PYTHON") {
        return Some(PathBuf::from(py));
    }
    let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join("interop-venv");
    let py = venv.join("bin").join("python");
    let requirements = Path::new(MANIFEST).join("tests/interop/requirements.txt");
    let stamp = venv.join("requirements.txt");
    let wanted = std::fs::read_to_string(&requirements).expect("requirements.txt");
    if std::fs::read_to_string(&stamp).ok().as_deref() != Some(wanted.as_str()) {
        let ok = Command::new("python3")
            .args(["-m", "venv", "--clear"])
            .arg(&venv)
            .status()
            .expect("python3 must be installed to run the interop test");
        assert!(ok.success(), "python3 -m venv failed");
        let ok = Command::new(&py)
            .args([
                "-m",
                "pip",
                "install",
                "--quiet",
                "--disable-pip-version-check",
                "-r",
            ])
            .arg(&requirements)
            .status()
            .expect("pip runs");
        assert!(
            ok.success(),
            "pip install -r {} failed",
            requirements.display()
        );
        std::fs::write(&stamp, wanted).expect("stamp");
    }
    Some(py)
}

#[test]
fn python_readers_decode_every_message_and_agree_on_the_minimum_distance() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().expect("tmp");
    let scn = Scenario::from_file(&Path::new(MANIFEST).join("scenarios/swap6.toml"))
        .expect("swap6")
        .with_agents(4)
        .expect("4 agents");
    for kind in [ControllerKind::Risk, ControllerKind::Centralized] {
        let bag = dir.path().join(format!("{}.mcap", kind.name()));
        let live = record_trial(&bag, &scn, kind, 5, BagOptions::default()).expect("run");
        let py_view = check(&py, &bag);
        assert_eq!(py_view["steps"].as_u64(), Some(live.steps + 1));
        let out = dir.path().join(format!("report_{}", kind.name()));
        cli_report(&ReportArgs {
            bags: vec![bag.clone()],
            out: out.clone(),
        })
        .expect("report");
        let summary: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(out.join("summary.json")).expect("summary.json"),
        )
        .expect("json");
        let report_min = summary["trials"][0]["min_distance_m"]
            .as_f64()
            .expect("min");
        let report_margin = summary["trials"][0]["min_margin_m"]
            .as_f64()
            .expect("margin");
        let py_min = py_view["min_distance_m"].as_f64().expect("py min");
        let py_margin = py_view["min_margin_m"].as_f64().expect("py margin");
        assert!(
            (report_min - py_min).abs() <= 1e-12,
            "{report_min} vs {py_min}"
        );
        assert!(
            (report_margin - py_margin).abs() <= 1e-12,
            "{report_margin} vs {py_margin}"
        );
        assert_eq!(report_min, live.min_distance_m);
    }
}

#[test]
fn python_readers_open_a_double_integrator_ramp_merge_with_its_accel_stamped_topics() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().expect("tmp");
    let scn = Scenario::from_file(&Path::new(MANIFEST).join("scenarios/ramp_merge.toml"))
        .expect("ramp_merge");
    assert!(scn.agents.iter().all(|a| a.spec.dynamics.is_double()));
    let bag = dir.path().join("ramp_merge.mcap");
    let live =
        record_trial(&bag, &scn, ControllerKind::Risk, 1, BagOptions::default()).expect("run");
    let py_view = check(&py, &bag);
    assert_eq!(py_view["steps"].as_u64(), Some(live.steps + 1));
    for a in &scn.agents {
        let topic = format!("/{}/cmd_accel", a.name);
        assert_eq!(
            py_view["types"][&topic].as_str(),
            Some("geometry_msgs/msg/AccelStamped"),
            "{topic}: {py_view}"
        );
        assert_eq!(
            py_view["topics"][&topic].as_u64(),
            Some(live.steps),
            "one acceleration per step: {py_view}"
        );
        assert!(
            py_view["types"][format!("/{}/cmd_vel", a.name)].is_null(),
            "a double integrator has no cmd_vel: {py_view}"
        );
        assert_eq!(
            py_view["types"][format!("/{}/spec", a.name)].as_str(),
            Some("riskshare_msgs/msg/AgentSpec")
        );
    }
    let py_min = py_view["min_distance_m"].as_f64().expect("py min");
    assert!(
        (py_min - live.min_distance_m).abs() <= 1e-12,
        "{py_min} vs {}",
        live.min_distance_m
    );
}
