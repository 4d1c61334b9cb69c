//! Scenario files: the shipped ones load, generators and overrides work, per-trial
//! randomisation is seeded, and every malformed file gets an error naming the field.

use riskshare::scenario::{Scenario, Task};
use std::path::Path;

fn load(name: &str) -> Scenario {
    Scenario::from_file(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("scenarios")
            .join(name),
    )
    .unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn err_of(text: &str) -> String {
    match Scenario::from_toml_str(text, "bad.toml") {
        Ok(_) => panic!("accepted a bad scenario:\n{text}"),
        Err(e) => e.to_string(),
    }
}

const MINIMAL: &str =
    "name = \"t\"\ndt = 0.1\nduration_s = 10.0\n[swap]\nagents = 4\ncircle_radius = 2.0\n";

#[test]
fn swap6_puts_six_agents_on_a_circle_each_heading_to_its_antipode() {
    let s = load("swap6.toml");
    assert_eq!(s.agents.len(), 6);
    for (k, a) in s.agents.iter().enumerate() {
        assert_eq!(a.name, format!("agent_{k}"));
        assert!((a.start.norm() - 5.0).abs() < 1e-12);
        match a.task {
            Task::Goal { goal, .. } => assert!((goal + a.start).norm() < 1e-12),
            _ => panic!("swap agents have goals"),
        }
    }
}

#[test]
fn agents_override_makes_the_same_swap_for_any_n() {
    let s = load("swap6.toml").with_agents(24).expect("generated");
    assert_eq!(s.agents.len(), 24);
    assert_eq!(s.agents[23].name, "agent_23");
    // 24 agents 2 m of arc apart need a circle of radius 24 * 2 / (2 pi) > 5 m.
    let radius = 24.0 * 2.0 / (2.0 * std::f64::consts::PI);
    assert!((s.agents[0].start.norm() - radius).abs() < 1e-9);
    let gap = (s.agents[0].start - s.agents[1].start).norm();
    assert!((gap - 2.0 * radius * (std::f64::consts::PI / 24.0).sin()).abs() < 1e-9);
    // Six agents keep the 5 m circle.
    assert!((load("swap6.toml").agents[0].start.norm() - 5.0).abs() < 1e-12);
}

/// A method override applied after loading (`riskshare experiment --first-edition`, a
/// study's variant) survives `--agents N`; it used to be rebuilt from the file.
#[test]
fn agents_override_keeps_a_method_set_after_loading() {
    let mut s = load("swap6.toml");
    s.method = riskshare::model::MethodParams::first_edition(0.9, 0.2).expect("valid");
    let big = s.with_agents(12).expect("generated");
    assert_eq!(big.method, s.method);
    assert_eq!(big.agents.len(), 12);
}

#[test]
fn agents_override_is_refused_for_a_listed_scenario() {
    let e = load("ramp_merge.toml")
        .with_agents(5)
        .expect_err("not generated")
        .to_string();
    assert!(e.contains("swap"), "{e}");
}

#[test]
fn for_trial_keeps_fields_set_after_loading() {
    let mut s = load("ramp_merge.toml");
    s.agents[1].spec.gamma = 7.0;
    s.dt = 0.01;
    let t = s.for_trial(3);
    assert_eq!(t.agents[1].spec.gamma, 7.0);
    assert_eq!(t.dt, 0.01);
}

#[test]
fn ramp_merge_trials_are_randomised_from_the_seed_and_reproducible() {
    let s = load("ramp_merge.toml");
    assert_eq!(s.agents.len(), 3);
    let (a, b, c) = (s.for_trial(1), s.for_trial(1), s.for_trial(2));
    assert_eq!(a, b);
    assert_ne!(a.agents[0].start, c.agents[0].start);
    for t in [a, c] {
        // V1 ahead of V3 on the ramp by at least 14 m; all start before the merge point.
        let (v1, v3) = (&t.agents[0], &t.agents[2]);
        assert!((v1.start - v3.start).norm() >= 14.0 - 1e-9);
        assert!(t.agents.iter().all(|v| v.start.x < 0.0));
        for v in &t.agents {
            let Task::Lane { speed, .. } = v.task else {
                panic!("lane agents")
            };
            assert!((22.0..=28.0).contains(&speed));
        }
    }
}

#[test]
fn unknown_fields_are_errors_naming_the_field() {
    let e = err_of(&MINIMAL.replace("dt = 0.1", "dt = 0.1\nspeeed = 3"));
    assert!(e.starts_with("bad.toml:") && e.contains("speeed"), "{e}");
    let e = err_of(&format!("{MINIMAL}[method]\nalfa = 0.9\n"));
    assert!(e.contains("alfa"), "{e}");
}

#[test]
fn out_of_range_values_are_errors_naming_the_field() {
    let e = err_of(&format!("{MINIMAL}[method]\nalpha = 1.5\n"));
    assert!(e.contains("method.alpha"), "{e}");
    let e = err_of(&MINIMAL.replace("dt = 0.1", "dt = -0.1"));
    assert!(e.contains("dt"), "{e}");
    let e = err_of(&format!("{MINIMAL}[defaults]\nradius = 0.0\n"));
    assert!(e.contains("defaults.radius"), "{e}");
    let e = err_of(&format!(
        "{MINIMAL}[defaults]\nnoise_cov = [[1.0, 2.0], [2.0, 1.0]]\n"
    ));
    assert!(e.contains("noise_cov") && e.contains("positive"), "{e}");
    let e = err_of(
        "name = \"t\"\ndt = 0.1\nduration_s = 1.0\n[[agents]]\nname = \"a\"\nstart = [0, 0]\ngoal = [1, 0]\nradius = -1.0\n",
    );
    assert!(e.contains("agents[0].radius"), "{e}");
}

#[test]
fn malformed_toml_names_the_line() {
    let e = err_of("name = \"t\"\ndt = = 0.1\n");
    assert!(e.contains("line 2"), "{e}");
}

#[test]
fn duplicate_and_invalid_agent_names_are_refused() {
    let a = "[[agents]]\nname = \"x\"\nstart = [0, 0]\ngoal = [1, 0]\n";
    let e = err_of(&format!("name = \"t\"\ndt = 0.1\nduration_s = 1.0\n{a}{a}"));
    assert!(e.contains("duplicate"), "{e}");
    let e = err_of(&format!(
        "name = \"t\"\ndt = 0.1\nduration_s = 1.0\n{}",
        a.replace("\"x\"", "\"9bad-name\"")
    ));
    assert!(e.contains("valid ROS 2 name"), "{e}");
}

#[test]
fn a_missing_file_is_an_error_naming_the_file() {
    let e = Scenario::from_file(Path::new("/nonexistent/s.toml"))
        .expect_err("missing")
        .to_string();
    assert!(e.contains("/nonexistent/s.toml"), "{e}");
}

#[test]
fn lanes_project_points_onto_their_centreline() {
    let s = load("ramp_merge.toml");
    let main = &s.lanes[s.lanes.iter().position(|l| l.name == "main").expect("main")];
    let (arc, closest, tangent) = main.project(riskshare::model::Vec2::new(-10.0, 3.0));
    assert!(
        (arc - 390.0).abs() < 1e-9 && closest.y.abs() < 1e-12 && (tangent.x - 1.0).abs() < 1e-12
    );
}

#[test]
fn double_integrator_fields_are_checked_and_named() {
    let base = "name = \"d\"\ndt = 0.1\nduration_s = 10\n[[agents]]\nname = \"a\"\nstart = [0, 0]\ngoal = [1, 0]\n";
    let err = |extra: &str| {
        Scenario::from_toml_str(&format!("{base}{extra}"), "inline")
            .expect_err("must be refused")
            .to_string()
    };
    // A double integrator needs its acceleration bound.
    assert!(err("dynamics = \"double_integrator\"\n").contains("agents[0].a_max"));
    // Acceleration bounds and second-order gains are for double integrators only.
    assert!(err("a_max = 2.0\n").contains("agents[0].a_max"));
    assert!(err("gamma2 = 1.0\n").contains("agents[0].gamma2"));
    assert!(err("dynamics = \"double_integrator\"\na_max = -1.0\n").contains("a_max"));
    assert!(err("dynamics = \"triple_integrator\"\n").contains("dynamics"));
    let s = Scenario::from_toml_str(
        &format!(
            "{base}dynamics = \"double_integrator\"\na_max = 2.0\ngamma1 = 0.5\nv_max = 3.0\n"
        ),
        "inline",
    )
    .expect("scenario");
    let spec = &s.agents[0].spec;
    assert_eq!((spec.gamma, spec.u_max), (0.5, 3.0));
    assert_eq!(
        spec.dynamics,
        riskshare::model::Dynamics::Double {
            a_max: 2.0,
            gamma2: 1.0,
            dt: 0.1
        }
    );
}
