//! Interop with real ROS 2 rclpy (rmw_fastrtps_cpp, Fast DDS 3.2): every riskshare topic
//! echoed by rclpy with the types it is announced with, rclpy's graph complete (every
//! node by name, one type per topic, `/clock` included), parameters listed, set and
//! refused, in lockstep (every odometry sample of the run, from step 0) and realtime,
//! with `lo`'s MULTICAST flag on and off; and rclpy launched together with the riskshare
//! processes, and already running when they start, 20 times each, with no incomplete
//! graph (each of those runs ends as soon as the graph is complete and every topic has
//! delivered a message). Each configuration runs
//! `tests/interop/run_rclpy_check.sh`, which puts every process in a private network
//! namespace with only loopback.
//!
//! Needs root, a Python with rclpy in `RISKSHARE_PYTHON` (`launch_scripts/setup.sh
//! --python`) and, for `spec` and `risk`, riskshare_msgs for Python
//! (`launch_scripts/build_msgs_python.sh`); tests/run.sh provides all three. Without them
//! the tests are skipped loudly, or fail when `RISKSHARE_REQUIRE_INTEROP=1` (as in
//! tests/run.sh).

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

/// One configuration at a time: they would share the two cores and slow each other's
/// discovery down.
static SERIAL: Mutex<()> = Mutex::new(());

fn python_with_rclpy() -> Option<String> {
    let require = std::env::var("RISKSHARE_REQUIRE_INTEROP").is_ok_and(|v| v == "1");
    let skip = |why: String| {
        assert!(!require, "RISKSHARE_REQUIRE_INTEROP=1 but {why}");
        eprintln!("\n*** SKIPPED: {why} ***\n");
        None
    };
    let Ok(python) = std::env::var("RISKSHARE_PYTHON") else {
        return skip("RISKSHARE_PYTHON is not set (a Python with rclpy)".into());
    };
    let has = |module: &str| {
        Command::new(&python)
            .args(["-c", &format!("import {module}")])
            .status()
            .is_ok_and(|s| s.success())
    };
    if !has("rclpy") || !has("nav_msgs") {
        return skip(format!("no rclpy / nav_msgs in {python}"));
    }
    if !support::netns_available() {
        return skip("`unshare -n` is not permitted (needs root)".into());
    }
    Some(python)
}

/// Runs the check script; returns its per-run reports and its totals line.
fn run_check(args: &[&str]) -> (Vec<serde_json::Value>, serde_json::Value) {
    let Some(python) = python_with_rclpy() else {
        return (Vec::new(), serde_json::Value::Null);
    };
    let _one_at_a_time = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let bin_dir = Path::new(env!("CARGO_BIN_EXE_riskshare-sim"))
        .parent()
        .expect("binary directory")
        .to_path_buf();
    let out = Command::new("bash")
        .arg(root.join("tests/interop/run_rclpy_check.sh"))
        .args(args)
        .env("RISKSHARE_BIN", &bin_dir)
        .env("RISKSHARE_PYTHON", &python)
        .output()
        .expect("run the rclpy check script");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<serde_json::Value> = stdout
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let total = lines
        .iter()
        .find(|l| l.get("total").is_some())
        .cloned()
        .unwrap_or(serde_json::Value::Null);
    if !out.status.success() {
        // The failed runs' whole reports first (which nodes and topics were missing),
        // the totals, then the script's stderr: the passing runs' lines would only
        // push them out of a truncated CI log.
        let failed: Vec<String> = lines
            .iter()
            .filter(|l| {
                l.get("check")
                    .is_some_and(|c| c["ok"] != serde_json::Value::Bool(true))
            })
            .map(|l| l.to_string())
            .collect();
        panic!(
            "rclpy check {args:?} failed\nfailed runs:\n{}\ntotals: {total}\n{stderr}",
            failed.join("\n")
        );
    }
    (lines, total)
}

/// The checks every configuration must pass, on one run's report.
fn assert_full_echo(run: &serde_json::Value) {
    let check = &run["check"];
    assert_eq!(check["ok"], serde_json::Value::Bool(true), "{run}");
    assert_eq!(
        check["have_msgs"],
        serde_json::Value::Bool(true),
        "riskshare_msgs for Python missing: spec and risk were not echoed ({run})"
    );
    for k in 0..6 {
        for topic in ["odom", "cmd_vel", "spec", "risk"] {
            let n = check["counts"][format!("{topic}:agent_{k}")]
                .as_u64()
                .unwrap_or(0);
            assert!(n >= 1, "nothing on /agent_{k}/{topic}: {run}");
        }
    }
    assert!(check["counts"]["clock"].as_u64().unwrap_or(0) >= 1, "{run}");
    assert!(check["graph_complete_after_s"].is_number(), "{run}");
}

#[test]
fn rclpy_echoes_every_topic_and_sets_parameters_in_realtime_without_loopback_multicast() {
    let (runs, _) = run_check(&[
        "--mode",
        "realtime",
        "--multicast",
        "off",
        "--runs",
        "1",
        "--params",
    ]);
    let Some(run) = runs.first() else { return };
    assert_full_echo(run);
    let params = &run["check"]["params"];
    assert_eq!(params["alpha"].as_f64(), Some(0.95), "{run}");
    assert!(
        params["refused_reason"]
            .as_str()
            .is_some_and(|r| r.contains("alpha")),
        "a refused value names the parameter: {run}"
    );
}

#[test]
fn rclpy_receives_the_realtime_fan_out_and_sets_parameters_with_loopback_multicast() {
    let (runs, _) = run_check(&[
        "--mode",
        "realtime",
        "--multicast",
        "on",
        "--runs",
        "1",
        "--params",
    ]);
    if let Some(run) = runs.first() {
        assert_full_echo(run);
        assert!(
            run["check"]["params"]["refused_reason"].is_string(),
            "parameters with lo multicast on: {run}"
        );
    }
}

#[test]
fn rclpy_echoes_a_lockstep_run_and_gets_every_odometry_sample_with_and_without_loopback_multicast()
{
    for mc in ["off", "on"] {
        let (runs, _) = run_check(&["--mode", "lockstep", "--multicast", mc, "--runs", "1"]);
        let Some(run) = runs.first() else { return };
        assert_full_echo(run);
        // `--wait-subscribers 1` holds step 0 until rclpy's reliable odometry readers
        // have matched the simulator's writers too (acknowledged them), so not one step
        // is lost: a match on the simulator's side alone let rclpy miss the first
        // steps, or a topic's whole run.
        let steps = run["sim_steps"].as_u64().unwrap_or(0);
        assert!(steps > 0, "the simulator wrote no --stats: {run}");
        for k in 0..6 {
            let n = run["check"]["counts"][format!("odom:agent_{k}")].as_u64();
            assert_eq!(n, Some(steps), "/agent_{k}/odom, multicast {mc}: {run}");
        }
    }
}

#[test]
fn rclpy_launched_with_the_riskshare_processes_sees_the_whole_graph_20_times_in_20() {
    let (_, total) = run_check(&[
        "--mode",
        "realtime",
        "--multicast",
        "off",
        "--runs",
        "20",
        "--start",
        "together",
        "--until-complete",
    ]);
    if total.is_null() {
        return;
    }
    assert_eq!(
        total["total"]["incomplete_graphs"].as_u64(),
        Some(0),
        "{total}"
    );
    assert_eq!(total["total"]["failed"].as_u64(), Some(0), "{total}");
}

/// examples/python against real nodes: a lockstep swap with five riskshare agents and
/// `rclpy_agent.py` as the sixth completes without a violation and is recorded (the
/// bag holds every one of the rclpy agent's commands); `watch_risk.py` sees agent_0's
/// rule change when `set_allocation.py` switches it, and a refused value is reported
/// with the agent's reason.
#[test]
fn the_python_examples_join_watch_and_steer_a_run() {
    let Some(python) = python_with_rclpy() else {
        return;
    };
    let _one_at_a_time = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let bin_dir = Path::new(env!("CARGO_BIN_EXE_riskshare-sim"))
        .parent()
        .expect("binary directory")
        .to_path_buf();
    let out = Command::new("bash")
        .arg(root.join("tests/interop/run_rclpy_examples.sh"))
        .env("RISKSHARE_BIN", &bin_dir)
        .env("RISKSHARE_PYTHON", &python)
        .output()
        .expect("run the examples script");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "examples failed\n{stdout}\n{stderr}");
    let report: serde_json::Value =
        serde_json::from_str(stdout.trim().lines().last().unwrap_or(""))
            .unwrap_or_else(|e| panic!("no JSON report ({e}): {stdout}"));
    assert_eq!(report["ok"], serde_json::Value::Bool(true), "{report}");
    let steps = report["lockstep"]["steps"].as_u64().unwrap_or(0);
    assert!(steps > 0, "{report}");
    assert_eq!(
        report["bag"]["/agent_5/cmd_vel"].as_u64(),
        Some(steps),
        "{report}"
    );
    assert_eq!(
        report["lockstep"]["violations"].as_u64(),
        Some(0),
        "{report}"
    );
}

#[test]
fn rclpy_already_running_when_the_riskshare_processes_start_sees_the_whole_graph_20_times_in_20() {
    let (_, total) = run_check(&[
        "--mode",
        "realtime",
        "--multicast",
        "off",
        "--runs",
        "20",
        "--start",
        "rclpy-first",
        "--until-complete",
    ]);
    if total.is_null() {
        return;
    }
    assert_eq!(
        total["total"]["incomplete_graphs"].as_u64(),
        Some(0),
        "{total}"
    );
    assert_eq!(total["total"]["failed"].as_u64(), Some(0), "{total}");
}
