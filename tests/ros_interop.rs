//! Interop with an independent DDS implementation (Eclipse Cyclone DDS, Python binding):
//! runs `tests/interop/run_cyclone_check.sh`, which does everything inside a private
//! network namespace with a loopback-only Cyclone configuration. Needs root and a Python
//! with `cyclonedds` in `RISKSHARE_PYTHON` (tests/run.sh sets it up from
//! tests/interop/requirements.txt); skipped loudly otherwise.

use std::path::{Path, PathBuf};
use std::process::Command;

#[test]
fn cyclone_dds_reads_odometry_and_risk_and_commands_an_agent() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let python = match std::env::var("RISKSHARE_PYTHON") {
        Ok(p) => p,
        Err(_) => {
            eprintln!(
                "\n*** SKIPPED: RISKSHARE_PYTHON is not set (a Python with cyclonedds) ***\n"
            );
            return;
        }
    };
    let has_cyclone = Command::new(&python)
        .args(["-c", "import cyclonedds"])
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    let netns = Command::new("unshare")
        .args(["-n", "true"])
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !has_cyclone || !netns {
        eprintln!(
            "\n*** SKIPPED: needs cyclonedds in {python} ({has_cyclone}) and `unshare -n` ({netns}) ***\n"
        );
        return;
    }
    let bin_dir = Path::new(env!("CARGO_BIN_EXE_riskshare-sim"))
        .parent()
        .expect("binary directory")
        .to_path_buf();
    let out = Command::new("bash")
        .arg(root.join("tests/interop/run_cyclone_check.sh"))
        .env("RISKSHARE_BIN", &bin_dir)
        .env("RISKSHARE_PYTHON", &python)
        .output()
        .expect("run the interop script");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "interop failed\n{stdout}\n{stderr}");
    let report: serde_json::Value =
        serde_json::from_str(stdout.trim().lines().last().unwrap_or(""))
            .unwrap_or_else(|e| panic!("no JSON report ({e}): {stdout}"));
    assert_eq!(report["ok"], serde_json::Value::Bool(true), "{report}");
    assert!(report["odom"].as_u64().unwrap_or(0) >= 5, "{report}");
    assert!(report["risk"].as_u64().unwrap_or(0) >= 5, "{report}");
}
