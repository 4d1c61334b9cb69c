//! In-process runs: the shipped scenarios are safe, runs are reproducible from their
//! seed, and the noise has the specified distribution.

use riskshare::metrics::TrialSummary;
use riskshare::model::Vec2;
use riskshare::runner::{ControllerKind, NullSink, run_trial};
use riskshare::scenario::Scenario;
use riskshare::world::World;
use std::path::Path;

fn load(name: &str) -> Scenario {
    Scenario::from_file(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("scenarios")
            .join(name),
    )
    .expect("scenario")
}

fn run(s: &Scenario, kind: ControllerKind, seed: u64) -> TrialSummary {
    run_trial(s, kind, seed, &mut NullSink).expect("run")
}

#[test]
fn swap6_completes_without_violations_for_every_controller() {
    let s = load("swap6.toml");
    for kind in [
        ControllerKind::Risk,
        ControllerKind::Equal,
        ControllerKind::Centralized,
    ] {
        let t = run(&s, kind, 1);
        assert_eq!(t.violations, 0, "{kind:?}: {t:?}");
        assert!(t.min_margin_m > 0.0, "{kind:?}: {t:?}");
        assert!(
            t.completion_time_s.is_some(),
            "{kind:?} did not complete: {t:?}"
        );
    }
}

#[test]
fn double_integrator_ramp_merge_keeps_every_pair_apart_on_the_road_and_moves_the_shares() {
    let s = load("ramp_merge.toml");
    assert_eq!(s.method.alpha, 0.999);
    assert!(s.agents.iter().all(|a| a.spec.dynamics.is_double()));
    let mut moved = 0;
    for seed in 1..=50 {
        let t = run(&s, ControllerKind::Risk, seed);
        assert_eq!(t.violations, 0, "seed {seed}: {t:?}");
        assert!(t.min_distance_m > 5.0, "seed {seed}: {t:?}");
        assert!(t.completion_time_s.is_some(), "seed {seed}: {t:?}");
        assert_eq!(t.off_road, Some(0), "seed {seed}: {t:?}");
        moved += u32::from(t.share_swing >= 0.2);
    }
    // The issue's bar: shares move by 0.2 or more in at least a fifth of the trials.
    assert!(moved >= 10, "shares moved in only {moved} of 50 trials");
}

#[test]
fn single_integrator_ramp_merge_has_no_violation_in_fifty_trials_at_confidence_0_999() {
    let s = load("ramp_merge_si.toml");
    assert_eq!(s.method.alpha, 0.999);
    assert!(s.agents.iter().all(|a| !a.spec.dynamics.is_double()));
    for seed in 1..=50 {
        let t = run(&s, ControllerKind::Risk, seed);
        assert_eq!(t.violations, 0, "seed {seed}: {t:?}");
        assert!(t.min_distance_m > 5.0, "seed {seed}: {t:?}");
        assert!(t.completion_time_s.is_some(), "seed {seed}: {t:?}");
    }
}

#[test]
fn the_same_seed_gives_the_same_run_and_another_seed_another() {
    let s = load("swap6.toml");
    assert_eq!(
        run(&s, ControllerKind::Risk, 3),
        run(&s, ControllerKind::Risk, 3)
    );
    assert_ne!(
        run(&s, ControllerKind::Risk, 3),
        run(&s, ControllerKind::Risk, 4)
    );
}

#[test]
fn velocity_noise_has_the_scenario_mean_and_covariance() {
    let text = "name = \"n\"\ndt = 0.1\nduration_s = 1e5\n[defaults]\nnoise_mean = [0.1, -0.2]\nnoise_cov = [[0.04, 0.01], [0.01, 0.09]]\n[[agents]]\nname = \"a\"\nstart = [0, 0]\ngoal = [100, 0]\n";
    let s = Scenario::from_toml_str(text, "inline").expect("scenario");
    let mut w = World::new(&s, 11);
    let n = 40_000;
    let mut samples = Vec::with_capacity(n);
    for _ in 0..n {
        w.integrate(&[Vec2::new(0.5, 0.5)]);
        samples.push(w.states()[0].velocity - Vec2::new(0.5, 0.5));
    }
    let mean = samples.iter().sum::<Vec2>() / n as f64;
    let cov = samples
        .iter()
        .map(|e| (e - mean) * (e - mean).transpose())
        .sum::<riskshare::model::Mat2>()
        / (n - 1) as f64;
    assert!((mean - Vec2::new(0.1, -0.2)).norm() < 0.005, "{mean:?}");
    assert!(
        (cov[(0, 0)] - 0.04).abs() < 0.002
            && (cov[(1, 1)] - 0.09).abs() < 0.004
            && (cov[(0, 1)] - 0.01).abs() < 0.002,
        "{cov:?}"
    );
}

#[test]
fn a_run_stops_at_the_step_limit_without_completion() {
    let text = "name = \"slow\"\ndt = 0.1\nduration_s = 1.0\n[[agents]]\nname = \"a\"\nstart = [0, 0]\ngoal = [100, 0]\n";
    let s = Scenario::from_toml_str(text, "inline").expect("scenario");
    let t = run(&s, ControllerKind::Risk, 1);
    assert_eq!(t.steps, 10);
    assert_eq!(t.completion_time_s, None);
}

/// Four agents crossing through the centre, two single and two double integrators (the
/// scenario's default overridden per agent): every controller keeps every pair apart and
/// completes, and the world moves each agent in its own model.
#[test]
fn a_mixed_crowd_of_single_and_double_integrators_crosses_without_violation() {
    let text = r#"
name = "mixed"
dt = 0.1
duration_s = 120.0
[method]
alpha = 0.95
c = 0.1
[defaults]
dynamics = "double_integrator"
a_max = 1.0
gamma2 = 2.0
[[agents]]
name = "si_east"
dynamics = "single_integrator"
start = [-4.0, 0.0]
goal = [4.0, 0.0]
[[agents]]
name = "si_west"
dynamics = "single_integrator"
start = [4.0, 0.3]
goal = [-4.0, 0.3]
[[agents]]
name = "di_north"
start = [0.2, -4.0]
goal = [0.2, 4.0]
[[agents]]
name = "di_south"
start = [-0.2, 4.0]
goal = [-0.2, -4.0]
"#;
    let s = Scenario::from_toml_str(text, "inline").expect("scenario");
    let kinds: Vec<bool> = s
        .agents
        .iter()
        .map(|a| a.spec.dynamics.is_double())
        .collect();
    assert_eq!(kinds, [false, false, true, true]);
    for kind in [
        ControllerKind::Risk,
        ControllerKind::Equal,
        ControllerKind::Centralized,
    ] {
        for seed in 1..=3 {
            let t = run(&s, kind, seed);
            assert_eq!(t.violations, 0, "{kind:?} seed {seed}: {t:?}");
            assert!(t.completion_time_s.is_some(), "{kind:?} seed {seed}: {t:?}");
        }
    }
    // One step from rest with the same command 0.5 along x: a single integrator moves by
    // about 0.5 dt, a double integrator by 0.5 dt^2 (velocity noise aside).
    let mut world = World::new(&s, 7);
    world.integrate(&[Vec2::new(0.5, 0.0); 4]);
    let moved: Vec<f64> = world
        .states()
        .iter()
        .zip(&s.agents)
        .map(|(st, a)| st.position.x - a.start.x)
        .collect();
    assert!((moved[0] - 0.05).abs() < 0.01, "{moved:?}");
    assert!(
        (moved[2] - 0.005).abs() < 0.01 && moved[2] < 0.03,
        "{moved:?}"
    );
    assert!(
        (world.states()[2].velocity.x - 0.05).abs() < 1e-12,
        "{:?}",
        world.states()[2]
    );
}

/// The grid's neighbourhoods feed each agent exactly what it senses: every decision of
/// `Neighbourhoods::decide_all` (risk-aware and ORCA) equals the one made from the whole
/// observation cut to the sensing range, along a crowd's run.
#[test]
fn grid_neighbourhoods_give_the_same_decisions_as_the_whole_observation() {
    use riskshare::controller::{Workspace, act_with, sensed};
    use riskshare::orca::{OrcaParams, orca_decide};
    use riskshare::runner::Neighbourhoods;
    let scn = load("crowd.toml").with_agents(150).expect("crowd");
    let mut world = World::new(&scn, 3);
    let (mut near, mut ws) = (Neighbourhoods::default(), Workspace::default());
    let params = ControllerKind::Risk.params(&scn);
    let orca = OrcaParams {
        time_horizon_s: scn.orca_time_horizon_s,
        dt: scn.dt,
        sensing_range: params.sensing_range,
    };
    let mut interacting = 0;
    for step in 0..120 {
        let obs = world.observation();
        let fast = near.decide_all(&scn, ControllerKind::Risk, &params, &obs, &mut ws);
        let fast_orca = near.decide_all(&scn, ControllerKind::Orca, &params, &obs, &mut ws);
        for i in (0..obs.len()).step_by(7) {
            let (local, me) = sensed(obs.clone(), i, params.sensing_range);
            assert_eq!(
                fast[i],
                act_with(&scn, &params, &local, me, &mut ws),
                "step {step} agent {i}"
            );
            let nominal = riskshare::nominal::nominal(&scn, &local, me);
            assert_eq!(
                fast_orca[i],
                orca_decide(&local, me, nominal, &orca),
                "step {step} agent {i}"
            );
            interacting += usize::from(!fast[i].neighbours.is_empty());
        }
        world.integrate(&fast.iter().map(|d| d.command).collect::<Vec<Vec2>>());
    }
    assert!(
        interacting > 100,
        "too few decisions with neighbours ({interacting}) to say anything"
    );
}

#[test]
fn a_crowd_scenario_draws_spaced_starts_and_goals_and_refuses_an_impossible_density() {
    let s = load("crowd.toml").with_agents(300).expect("crowd");
    assert_eq!(s.agents.len(), 300);
    for (a, b) in s
        .agents
        .iter()
        .enumerate()
        .flat_map(|(k, a)| s.agents[k + 1..].iter().map(move |b| (a, b)))
    {
        assert!(
            (a.start - b.start).norm() >= 1.0,
            "{} and {} start too close",
            a.name,
            b.name
        );
    }
    let dense =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/crowd.toml"))
            .expect("read")
            .replace("density = 0.05", "density = 5.0");
    let e = Scenario::from_toml_str(&dense, "inline")
        .expect_err("too dense")
        .to_string();
    assert!(e.contains("crowd") && e.contains("density"), "{e}");
}
