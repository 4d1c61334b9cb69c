//! The command-line contract: `riskshare step` and `riskshare run` outputs, and bad
//! input answered with one line naming the field and exit status 2.

use serde_json::{Value, json};
use std::io::Write;
use std::process::{Command, Output, Stdio};

fn riskshare(args: &[&str], stdin: &str) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_riskshare"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(stdin.as_bytes())
        .expect("write");
    child.wait_with_output().expect("wait")
}

fn snapshot() -> Value {
    json!({"params": {"gamma": 1.0, "radius": 0.3, "alpha": 0.95, "c": 100.0,
                      "noise_mean": [0, 0], "noise_cov": [[0.01, 0], [0, 0.01]],
                      "u_max": 1.0, "allocation": "gated"},
           "agents": [{"id": "a0", "position": [0, 0], "velocity": [0.1, 0], "nominal": [1, 0],
                       "gamma": 2.0, "radius": 0.2, "u_max": 1.5,
                       "noise_mean": [0, 0], "noise_cov": [[0.02, 0], [0, 0.02]]},
                      {"id": "a1", "position": [1, 0], "velocity": [-0.1, 0], "nominal": [-1, 0]}]})
}

fn assert_bad(out: &Output, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(err.contains(needle), "`{needle}` not in: {err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn step_answers_every_agent_in_input_order_with_the_contract_fields() {
    let out = riskshare(&["step", "-"], &snapshot().to_string());
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).expect("json");
    let agents = v["agents"].as_array().expect("agents");
    assert_eq!(agents[0]["id"], "a0");
    assert_eq!(agents[1]["id"], "a1");
    for a in agents {
        assert!(a["risk"].as_f64().expect("risk") >= 0.0);
        assert!(a["shares"].is_object());
        assert_eq!(a["command"].as_array().expect("command").len(), 2);
        assert!(
            ["optimal", "relaxed", "relaxed_all"].contains(&a["status"].as_str().expect("status"))
        );
    }
    let (w01, w10) = (
        agents[0]["shares"]["a1"].as_f64().expect("w"),
        agents[1]["shares"]["a0"].as_f64().expect("w"),
    );
    assert!((w01 + w10 - 1.0).abs() < 1e-12);
}

/// The three share rules and the three splits are all answered; the defaults (no
/// `allocation`, `split`, `share_gate`, `relaxation`) are the second edition's, `gated`
/// and `relclip`.
#[test]
fn step_answers_every_rule_and_split_and_defaults_to_the_second_edition() {
    let answer = |s: &Value| -> Value {
        let out = riskshare(&["step", "-"], &s.to_string());
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).expect("json")
    };
    // a0 boxed in between a1 (closing on it) and a2: in conflict, with unequal risks,
    // so the shares act, and unequal velocities, so the splits differ.
    let mut base = snapshot();
    base["params"]["c"] = json!(0.1);
    base["agents"][1]["velocity"] = json!([-0.6, 0.0]);
    base["agents"].as_array_mut().expect("agents").push(
        json!({"id": "a2", "position": [-0.9, 0.2], "velocity": [0.0, 0.0], "nominal": [0.0, 0.0]}),
    );
    let mut implicit = base.clone();
    for key in ["allocation", "split", "share_gate", "relaxation"] {
        implicit["params"]
            .as_object_mut()
            .expect("params")
            .remove(key);
    }
    let mut explicit = base.clone();
    explicit["params"]["allocation"] = json!("gated");
    explicit["params"]["split"] = json!("relclip");
    explicit["params"]["share_gate"] = json!(0.1);
    explicit["params"]["relaxation"] = json!("staged");
    assert_eq!(answer(&implicit), answer(&explicit));
    let mut seen = std::collections::BTreeSet::new();
    for rule in ["paper", "gated", "equal"] {
        for split in ["world", "relative", "relclip"] {
            let mut s = base.clone();
            s["params"]["allocation"] = json!(rule);
            s["params"]["split"] = json!(split);
            let v = answer(&s);
            let w = v["agents"][0]["shares"]["a1"].as_f64().expect("share");
            if rule == "equal" {
                assert_eq!(w, 0.5);
            }
            seen.insert(v["agents"][0]["command"].to_string());
        }
    }
    assert!(
        seen.len() > 3,
        "rules and splits must change the commands: {seen:?}"
    );
    let mut s = base.clone();
    s["params"]["allocation"] = json!("risk");
    assert_bad(&riskshare(&["step", "-"], &s.to_string()), "paper");
    let mut s = base;
    s["params"]["split"] = json!("diagonal");
    assert_bad(&riskshare(&["step", "-"], &s.to_string()), "relclip");
}

#[test]
fn step_centralized_answers_commands_and_statuses() {
    let out = riskshare(&["step", "-", "--centralized"], &snapshot().to_string());
    assert!(out.status.success());
    let v: Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v["agents"].as_array().expect("agents").len(), 2);
    assert!(v["agents"][0]["command"].is_array());
}

#[test]
fn step_rejects_bad_input_with_one_line_naming_the_field() {
    assert_bad(&riskshare(&["step", "-"], "{not json"), "json");
    let mut s = snapshot();
    s["params"].as_object_mut().expect("params").remove("alpha");
    assert_bad(&riskshare(&["step", "-"], &s.to_string()), "alpha");
    let mut s = snapshot();
    s["params"]["alpha"] = json!(1.0);
    assert_bad(&riskshare(&["step", "-"], &s.to_string()), "params.alpha");
    let mut s = snapshot();
    s["agents"][1]["radius"] = json!(-0.1);
    assert_bad(
        &riskshare(&["step", "-"], &s.to_string()),
        "agents[1].radius",
    );
    let mut s = snapshot();
    s["params"]["radius"] = json!(0.0);
    assert_bad(&riskshare(&["step", "-"], &s.to_string()), "params.radius");
    let mut s = snapshot();
    s["agents"][1]["id"] = json!("a0");
    assert_bad(&riskshare(&["step", "-"], &s.to_string()), "duplicate id");
    let mut s = snapshot();
    s["agents"] = json!([]);
    assert_bad(&riskshare(&["step", "-"], &s.to_string()), "agents");
    // JSON has no NaN; an overflowing literal is the non-finite number it can carry.
    let text = snapshot()
        .to_string()
        .replace("\"position\":[1,0]", "\"position\":[1e999,0]");
    assert_bad(&riskshare(&["step", "-"], &text), "json");
    let mut s = snapshot();
    s["agents"][0]["colour"] = json!("red");
    assert_bad(&riskshare(&["step", "-"], &s.to_string()), "colour");
    assert_bad(
        &riskshare(&["step", "/nonexistent.json"], ""),
        "/nonexistent.json",
    );
}

#[test]
fn run_prints_the_summary_contract() {
    let out = riskshare(
        &[
            "run",
            "scenarios/swap6.toml",
            "--agents",
            "3",
            "--trials",
            "2",
            "--seed",
            "5",
        ],
        "",
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v["scenario"], "swap6");
    assert_eq!(v["controller"], "risk");
    let trials = v["trials"].as_array().expect("trials");
    assert_eq!(trials.len(), 2);
    assert_eq!(trials[0]["seed"], 5);
    assert_eq!(trials[1]["seed"], 6);
    for key in [
        "steps",
        "completion_time_s",
        "min_distance_m",
        "min_margin_m",
        "violations",
        "mean_deviation",
        "max_deviation",
        "intervention_s",
        "relaxed_steps",
    ] {
        assert!(trials[0].get(key).is_some(), "missing {key}");
    }
}

#[test]
fn run_rejects_a_bad_scenario_with_exit_status_2() {
    let dir = tempfile::tempdir().expect("tmp");
    let p = dir.path().join("bad.toml");
    std::fs::write(&p, "name = \"x\"\ndt = 0.1\nduration_s = 1.0\nbogus = 1\n").expect("write");
    assert_bad(&riskshare(&["run", p.to_str().expect("path")], ""), "bogus");
    assert_bad(
        &riskshare(&["run", "scenarios/ramp_merge.toml", "--agents", "4"], ""),
        "scenarios/ramp_merge.toml: swap",
    );
}

/// A minimal valid scenario; the cases below break one thing in it each.
const GOOD_SCENARIO: &str = "name = \"t\"\ndt = 0.1\nduration_s = 1.0\n\n[[agents]]\nname = \"a\"\nstart = [0.0, 0.0]\ngoal = [1.0, 0.0]\n";

/// Runs `riskshare run` on a file with `contents` and checks for one line on stderr,
/// exit status 2, naming the file and containing every needle (field, reason).
fn assert_bad_scenario(contents: &[u8], needles: &[&str]) {
    let dir = tempfile::tempdir().expect("tmp");
    let p = dir.path().join("broken.toml");
    std::fs::write(&p, contents).expect("write");
    let path = p.to_str().expect("utf-8 path");
    let out = riskshare(&["run", path], "");
    assert_bad(&out, path);
    let err = String::from_utf8_lossy(&out.stderr);
    for needle in needles {
        assert!(err.contains(needle), "`{needle}` not in: {err}");
    }
}

#[test]
fn the_minimal_scenario_of_the_bad_scenario_cases_is_valid() {
    let dir = tempfile::tempdir().expect("tmp");
    let p = dir.path().join("good.toml");
    std::fs::write(&p, GOOD_SCENARIO).expect("write");
    let out = riskshare(&["run", p.to_str().expect("path")], "");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_string_where_a_number_belongs_names_the_field_and_the_types() {
    assert_bad_scenario(
        GOOD_SCENARIO
            .replace("dt = 0.1", "dt = \"fast\"")
            .as_bytes(),
        &[": dt: ", "string", "line 2"],
    );
    assert_bad_scenario(
        GOOD_SCENARIO
            .replace("goal = [1.0, 0.0]", "goal = [1.0, \"far\"]")
            .as_bytes(),
        &["agents[0].goal", "string", "line 8"],
    );
    assert_bad_scenario(
        format!("{GOOD_SCENARIO}\n[method]\nalpha = \"high\"\n").as_bytes(),
        &["method.alpha", "string"],
    );
    assert_bad_scenario(
        GOOD_SCENARIO
            .replace("name = \"a\"", "name = \"a\"\nradius = \"big\"")
            .as_bytes(),
        &["agents[0].radius", "string", "line 7"],
    );
}

#[test]
fn a_negative_duration_is_refused_naming_duration_s() {
    assert_bad_scenario(
        GOOD_SCENARIO
            .replace("duration_s = 1.0", "duration_s = -5.0")
            .as_bytes(),
        &["duration_s", "> 0", "-5"],
    );
}

#[test]
fn an_unknown_field_in_an_agent_is_refused_naming_it() {
    assert_bad_scenario(
        GOOD_SCENARIO
            .replace("name = \"a\"", "name = \"a\"\ncolour = \"red\"")
            .as_bytes(),
        &["agents[0].colour", "unknown field", "line 7"],
    );
    // A typo of a spec field (spec fields sit beside the agent's own ones).
    assert_bad_scenario(
        GOOD_SCENARIO
            .replace("name = \"a\"", "name = \"a\"\nradiuss = 0.3")
            .as_bytes(),
        &["agents[0].radiuss", "unknown field"],
    );
}

#[test]
fn a_lane_that_does_not_exist_is_refused_naming_the_lane() {
    assert_bad_scenario(
        GOOD_SCENARIO
            .replace("goal = [1.0, 0.0]", "lane = \"nowhere\"\nspeed = 1.0")
            .as_bytes(),
        &["agents[0].lane", "nowhere"],
    );
}

#[test]
fn a_wrong_type_for_a_drawn_value_says_what_is_expected() {
    assert_bad_scenario(
        GOOD_SCENARIO
            .replace(
                "goal = [1.0, 0.0]",
                "lane = \"main\"\nspeed = \"fast\"\n\n[lanes.main]\npoints = [[0.0, 0.0], [9.0, 0.0]]\nmerge_s = 5.0",
            )
            .as_bytes(),
        &["agents[0].speed", "a number, or a range [lo, hi]", "line 9"],
    );
}

#[test]
fn an_empty_file_is_refused_as_empty() {
    assert_bad_scenario(b"", &["file", "is empty"]);
    assert_bad_scenario(b"\n   \n", &["file", "is empty"]);
    // Not empty, but without the required keys: the first missing one is named.
    assert_bad_scenario(b"dt = 0.1\n", &["name", "missing field"]);
}

#[test]
fn a_binary_file_is_refused_as_not_text() {
    assert_bad_scenario(
        &[0x89, b'P', b'N', b'G', 0, 0xff, 0xfe, 0x00, 0x9f],
        &["UTF-8"],
    );
}
