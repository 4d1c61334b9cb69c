//! One exit-code policy for the three binaries: 2 when the input is bad (a malformed
//! scenario, an option out of range, an unknown agent), with one line on stderr naming
//! the problem, before any DDS participant exists; 0 on success. None of these cases
//! opens a DDS participant, so no network namespace is needed.

use std::path::PathBuf;
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn run(bin: &str, args: &[&str]) -> Output {
    let exe = match bin {
        "riskshare" => env!("CARGO_BIN_EXE_riskshare"),
        "riskshare-agent" => env!("CARGO_BIN_EXE_riskshare-agent"),
        _ => env!("CARGO_BIN_EXE_riskshare-sim"),
    };
    Command::new(exe)
        .args(args)
        .current_dir(root())
        .output()
        .expect("run binary")
}

fn assert_bad(out: &Output, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {err}");
    assert!(err.contains(needle), "`{needle}` not in: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

fn malformed_scenario() -> tempfile::NamedTempFile {
    let f = tempfile::Builder::new()
        .suffix(".toml")
        .tempfile()
        .expect("tmp");
    std::fs::write(
        f.path(),
        "name = \"bad\"\ndt = -0.1\nduration_s = 10.0\n[swap]\nagents = 3\ncircle_radius = 2.0\n",
    )
    .expect("write");
    f
}

#[test]
fn a_malformed_scenario_exits_2_from_every_binary_naming_the_field() {
    let bad = malformed_scenario();
    let path = bad.path().to_str().expect("utf-8 path");
    assert_bad(&run("riskshare", &["run", path]), "dt");
    assert_bad(
        &run(
            "riskshare-agent",
            &["--scenario", path, "--name", "agent_0"],
        ),
        "dt",
    );
    assert_bad(&run("riskshare-sim", &["--scenario", path]), "dt");
    assert_bad(
        &run("riskshare-sim", &["--scenario", path, "--list-agents"]),
        "dt",
    );
}

#[test]
fn an_unknown_agent_and_out_of_range_options_exit_2() {
    let swap = "scenarios/swap6.toml";
    assert_bad(
        &run(
            "riskshare-agent",
            &["--scenario", swap, "--name", "agent_99"],
        ),
        "agent_99",
    );
    assert_bad(
        &run("riskshare-sim", &["--scenario", swap, "--step-timeout=-1"]),
        "--step-timeout",
    );
    assert_bad(
        &run("riskshare-sim", &["--scenario", swap, "--rate", "0"]),
        "--rate",
    );
}

/// The agent's own values go through the check its neighbours apply to a received
/// spec: a gain they would refuse (and replace by the scenario's, so that the pair's two
/// agents computed different `g_ij`) is refused at start, and so is an offset `c` that
/// a scenario file may not have.
#[test]
fn an_agent_refuses_a_gain_or_offset_its_neighbours_or_a_scenario_would_refuse() {
    let swap = "scenarios/swap6.toml";
    let agent = |extra: &[&str]| {
        let mut args = vec!["--scenario", swap, "--name", "agent_0"];
        args.extend_from_slice(extra);
        run("riskshare-agent", &args)
    };
    assert_bad(&agent(&["--gamma", "1e9"]), "gamma");
    assert_bad(&agent(&["--c", "1e300"]), "c must be at most");
    assert_bad(&agent(&["--share-gate", "0"]), "share_gate");
    assert_bad(&agent(&["--allocation", "risk"]), "paper");
}
