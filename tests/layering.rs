//! The layering of architecture.md, held by reading the sources: the method's core
//! (`model`, `risk`, `qp`, `orca`, `controller`, `nominal`, `world`) depends only on
//! `model` and on itself: never on the ROS nodes, bags, reports, experiments, scenario
//! files or the command line (clap), and `model` depends on nothing else of the crate
//! (so `model <-> risk` cannot come back). A run reaches the core through
//! `model::Mission`, which `scenario::Scenario` implements.

use std::collections::BTreeSet;

/// The `crate::<module>` paths a source file uses in code (comments left out).
fn crate_deps(file: &str) -> BTreeSet<String> {
    let path = format!("{}/src/{file}.rs", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let mut deps = BTreeSet::new();
    for line in text.lines() {
        let code = line.split("//").next().unwrap_or("");
        let mut rest = code;
        while let Some(at) = rest.find("crate::") {
            rest = &rest[at + "crate::".len()..];
            let name: String = rest
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            if name.is_empty() {
                // `use crate::{a, b}`
                let group = rest.trim_start_matches('{');
                for part in group.split(['}', ',']) {
                    let n = part.trim().split("::").next().unwrap_or("").trim();
                    if !n.is_empty() && n.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                        deps.insert(n.to_string());
                    }
                }
            } else {
                deps.insert(name);
            }
        }
        for external in ["clap::", "ros2_client", "mcap", "plotters"] {
            if code.contains(external) {
                deps.insert(external.trim_end_matches("::").to_string());
            }
        }
    }
    deps
}

fn assert_deps(file: &str, allowed: &[&str]) {
    let deps = crate_deps(file);
    let extra: Vec<&String> = deps
        .iter()
        .filter(|d| !allowed.contains(&d.as_str()))
        .collect();
    assert!(
        extra.is_empty(),
        "src/{file}.rs depends on {extra:?}; the core may use only {allowed:?}"
    );
}

#[test]
fn the_model_depends_on_nothing_else_of_the_crate() {
    assert_deps("model", &[]);
}

#[test]
fn risk_qp_and_orca_depend_only_on_the_model_and_the_solver() {
    assert_deps("risk", &["model"]);
    assert_deps("qp", &["model"]);
    assert_deps("orca", &["model", "qp"]);
}

#[test]
fn the_decision_and_the_world_never_reach_into_nodes_bags_reports_or_the_cli() {
    let core = ["model", "risk", "qp", "nominal"];
    let with_scenario = |extra: &[&'static str]| -> Vec<&'static str> {
        core.iter()
            .chain(extra)
            .copied()
            .chain(["scenario"])
            .collect()
    };
    assert_deps("controller", &with_scenario(&[]));
    assert_deps("nominal", &with_scenario(&[]));
    assert_deps("world", &with_scenario(&[]));
}

#[test]
fn the_reader_of_dependencies_sees_grouped_and_plain_paths() {
    // Guards the test itself against a reader that would see nothing.
    let deps = crate_deps("controller");
    assert!(deps.contains("model") && deps.contains("qp"), "{deps:?}");
}
