//! `riskshare view` in a real browser: headless Debian Chromium, driven over the Chrome
//! DevTools Protocol by `tests/browser/view_check.py`, opens the page generated from a
//! bag of a `riskshare run` and checks it against the bag (read independently in Python
//! with mcap-ros2-support): every agent drawn at its odometry at every step, its colour
//! the risk map's colour of its `RiskState` risk, the conflict lines those of the pairs
//! with `L_ij > 0`, click/hover/keys/Play, and no request besides the page's own file.
//! Chromium runs inside `unshare -n` (only loopback up), without a proxy and with every
//! host name unresolvable.
//!
//! Needs root (for the namespace), Chromium (`launch_scripts/setup.sh --browser`: Debian's
//! `chromium`) and the interop venv with websocket-client (`RISKSHARE_PYTHON`, set by
//! tests/run.sh). Without them the tests are skipped loudly, or fail when
//! `RISKSHARE_REQUIRE_BROWSER=1` (as in tests/run.sh).

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

/// The Python (with websocket-client and mcap-ros2-support) and the Chromium to use.
fn browser() -> Option<(PathBuf, PathBuf)> {
    let require = std::env::var("RISKSHARE_REQUIRE_BROWSER").is_ok_and(|v| v == "1");
    let skip = |why: String| {
        assert!(!require, "RISKSHARE_REQUIRE_BROWSER=1 but {why}");
        eprintln!("\n*** SKIPPED the browser test of `riskshare view`: {why} ***\n");
        None
    };
    let chromium = support::chromium();
    if !chromium.exists() {
        return skip(format!(
            "no Chromium at {} (launch_scripts/setup.sh --browser installs Debian's; \
             RISKSHARE_CHROMIUM names another)",
            chromium.display()
        ));
    }
    let Some(python) = std::env::var_os("RISKSHARE_PYTHON").map(PathBuf::from) else {
        return skip("RISKSHARE_PYTHON is not set (the venv of tests/run.sh)".into());
    };
    let has = Command::new(&python)
        .args(["-c", "import websocket, mcap_ros2.decoder"])
        .status()
        .is_ok_and(|s| s.success());
    if !has {
        return skip(format!(
            "{} lacks websocket-client or mcap-ros2-support (tests/browser/requirements.txt)",
            python.display()
        ));
    }
    if !support::netns_available() {
        return skip("`unshare -n` is not permitted (needs root)".into());
    }
    Some((python, chromium))
}

/// `riskshare ARGS`, which must succeed.
fn riskshare(args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_riskshare"))
        .args(args)
        .current_dir(support::root())
        .output()
        .expect("run riskshare");
    assert!(
        out.status.success(),
        "riskshare {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Runs view_check.py on `page` and `bag` inside a loopback-only network namespace (and
/// a PID namespace of its own, so that a Chromium left behind by a killed check ends with
/// it); returns its JSON report.
fn view_check(
    python: &Path,
    chromium: &Path,
    page: &Path,
    bag: &Path,
    extra: &[&str],
) -> serde_json::Value {
    let mut cmd = Command::new("unshare");
    cmd.args(["-n", "-p", "-f", "--mount-proc"])
        .args(["sh", "-c", "ip link set lo up && exec \"$@\"", "sh"])
        .arg(python)
        .arg(support::root().join("tests/browser/view_check.py"))
        .arg("--page")
        .arg(page)
        .arg("--bag")
        .arg(bag)
        .arg("--chromium")
        .arg(chromium)
        .args(extra);
    let out = support::output_within(&mut cmd, Duration::from_secs(600))
        .expect("view_check.py did not finish within 10 minutes");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "view_check.py failed ({}):\n{stderr}",
        out.status
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "view_check.py printed no JSON ({e}):\n{}\n{stderr}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

#[test]
fn the_view_of_the_24_agent_swap_draws_every_agent_at_its_odometry_offline() {
    let Some((python, chromium)) = browser() else {
        return;
    };
    let _one = support::serial();
    let dir = tempfile::tempdir().expect("tmp");
    let bag = dir.path().join("swap24.mcap");
    let page = dir.path().join("swap24.html");
    let s = |p: &Path| p.to_str().expect("utf-8 path").to_string();
    riskshare(&[
        "run",
        "scenarios/swap6.toml",
        "--agents",
        "24",
        "--out",
        &s(&bag),
    ]);
    riskshare(&["view", &s(&bag), "--out", &s(&page)]);
    let trace = riskshare::bag::read_trace(&bag).expect("the bag reads");
    assert_eq!(trace.names.len(), 24);
    let r = view_check(&python, &chromium, &page, &bag, &[]);
    let steps = trace.steps.len() as u64;
    assert_eq!(r["steps"].as_u64(), Some(steps), "{r}");
    assert_eq!(r["steps_checked"].as_u64(), Some(steps), "{r}");
    assert_eq!(r["positions_checked"].as_u64(), Some(steps * 24), "{r}");
    // Every step but the last has a decision for every agent.
    assert_eq!(r["colours_checked"].as_u64(), Some((steps - 1) * 24), "{r}");
    assert!(r["pairs_checked"].as_u64() > Some(100), "agents meet: {r}");
    let url = format!("file://{}", page.display());
    assert_eq!(r["requests"], serde_json::json!([url]), "{r}");
    eprintln!(
        "view of the 24-agent swap: {} bytes, {} steps; frame {}",
        r["size_bytes"], r["steps"], r["frame"]
    );
}

#[test]
fn the_view_of_100_agents_over_1200_steps_stays_bounded_and_draws_every_step() {
    let Some((python, chromium)) = browser() else {
        return;
    };
    let _one = support::serial();
    let dir = tempfile::tempdir().expect("tmp");
    let bag = dir.path().join("swap100.mcap");
    let page = dir.path().join("swap100.html");
    let s = |p: &Path| p.to_str().expect("utf-8 path").to_string();
    // The first edition deadlocks 100 agents in the centre: the run goes to its 1,200-step
    // limit with every pair of the knot in conflict, the page's worst case.
    riskshare(&[
        "run",
        "scenarios/swap6.toml",
        "--agents",
        "100",
        "--allocation",
        "paper",
        "--split",
        "world",
        "--relaxation",
        "uniform",
        "--out",
        &s(&bag),
    ]);
    riskshare(&["view", &s(&bag), "--out", &s(&page)]);
    let r = view_check(&python, &chromium, &page, &bag, &["--sample", "40"]);
    assert_eq!(r["agents"].as_u64(), Some(100), "{r}");
    assert_eq!(r["steps"].as_u64(), Some(1201), "{r}");
    assert_eq!(
        r["frame"]["frames"].as_u64(),
        Some(1201),
        "every step drawn: {r}"
    );
    let size = r["size_bytes"].as_u64().expect("size");
    // view.rs's bound: 23 bytes per agent and step plus 10 per pair in conflict, and a
    // third more for base64 (4.2 MB measured).
    assert!(size < 6_000_000, "{size} bytes: {r}");
    let url = format!("file://{}", page.display());
    assert_eq!(r["requests"], serde_json::json!([url]), "{r}");
    eprintln!(
        "view of 100 agents x 1,201 steps: {size} bytes; frame {}",
        r["frame"]
    );
}

/// The page's data object.
fn page_data(page: &Path) -> serde_json::Value {
    let html = std::fs::read_to_string(page).expect("page");
    let start = html.find("id=\"riskshare-data\">").expect("data element") + 20;
    let end = start + html[start..].find("</script>").expect("end of data");
    serde_json::from_str(&html[start..end]).expect("JSON")
}

#[test]
fn view_of_a_long_run_keeps_every_kth_step_and_the_last() {
    let dir = tempfile::tempdir().expect("tmp");
    let bag = dir.path().join("swap6.mcap");
    let page = dir.path().join("swap6.html");
    let s = |p: &Path| p.to_str().expect("utf-8 path").to_string();
    riskshare(&["run", "scenarios/swap6.toml", "--out", &s(&bag)]);
    riskshare(&["view", &s(&bag), "--out", &s(&page), "--max-steps", "50"]);
    let trace = riskshare::bag::read_trace(&bag).expect("trace");
    let len = trace.steps.len();
    assert!(len > 100, "{len} steps");
    let d = page_data(&page);
    let stride = d["stride"].as_u64().expect("stride") as usize;
    assert_eq!(stride, (len - 1).div_ceil(49));
    let mut want: Vec<u64> = trace
        .steps
        .iter()
        .step_by(stride)
        .map(|s| s.stamp_nanos)
        .collect();
    let last = trace.steps[len - 1].stamp_nanos;
    if want.last() != Some(&last) {
        want.push(last);
    }
    assert!(want.len() <= 50);
    assert_eq!(d["stamps_ns"], serde_json::json!(want));
    assert_eq!(d["recorded_steps"].as_u64(), Some(len as u64));
}

#[test]
fn view_refuses_a_missing_bag_a_file_that_is_not_mcap_and_too_few_steps() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("x.html");
    let run = |args: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_riskshare"))
            .arg("view")
            .args(args)
            .arg("--out")
            .arg(&out)
            .current_dir(support::root())
            .output()
            .expect("run riskshare view");
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).to_string(),
        )
    };
    let (code, err) = run(&["no/such.mcap"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("no/such.mcap"), "{err}");
    let (code, err) = run(&["README.md"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("not an MCAP file"), "{err}");
    let (code, err) = run(&["README.md", "--max-steps", "1"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--max-steps"), "{err}");
    assert!(!out.exists(), "no page for bad input");
}
