//! Property tests of the method's invariants (method.md): shares sum to one, the two
//! agents' split rows sum to the centralized row (for method.md's world-frame split and
//! for the opt-in split around observed velocities), the exact solver's answer is feasible
//! and optimal (against Clarabel), and no command is ever non-finite or outside the box.

use proptest::prelude::*;
use riskshare::controller::{Workspace, constraints, decide};
use riskshare::model::{
    AgentObs, AgentSpec, Allocation, Mat2, MethodParams, QpStatus, Split, Vec2,
};
use riskshare::qp::{
    ClarabelOutcome, HalfPlane, agent_problem, is_feasible, solve_clarabel, solve_exact,
};
use riskshare::risk::{pair_terms, share};

fn agent_strategy(extent: f64) -> impl Strategy<Value = AgentObs> {
    (
        (-extent..extent, -extent..extent),
        (-2.0..2.0f64, -2.0..2.0f64),
        (0.05..1.0f64, 0.1..5.0f64, 0.1..3.0f64),
        (-0.3..0.3f64, -0.3..0.3f64),
        (0.0..0.2f64, 0.0..0.2f64, -0.99..0.99f64),
    )
        .prop_map(|(p, v, (radius, gamma, u_max), mu, (sx, sy, r))| AgentObs {
            id: 0,
            position: Vec2::new(p.0, p.1),
            velocity: Vec2::new(v.0, v.1),
            spec: AgentSpec {
                radius,
                gamma,
                u_max,
                noise_mean: Vec2::new(mu.0, mu.1),
                noise_cov: {
                    let xy = r * (sx * sy).sqrt();
                    Mat2::new(sx, xy, xy, sy)
                },
            },
        })
}

fn agents_strategy(extent: f64) -> impl Strategy<Value = Vec<AgentObs>> {
    prop::collection::vec(agent_strategy(extent), 2..9).prop_map(|mut v| {
        for (k, a) in v.iter_mut().enumerate() {
            a.id = k;
        }
        v
    })
}

fn params_strategy() -> impl Strategy<Value = MethodParams> {
    (0.5..0.9999f64, 0.0..10.0f64, any::<bool>(), any::<bool>()).prop_map(
        |(alpha, c, eq, relative)| {
            MethodParams::new(
                alpha,
                c,
                if eq {
                    Allocation::Equal
                } else {
                    Allocation::Risk
                },
            )
            .expect("valid parameters")
            .with_split(if relative {
                Split::Relative
            } else {
                Split::World
            })
        },
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(500))]

    #[test]
    fn shares_of_a_pair_sum_to_one(agents in agents_strategy(5.0), params in params_strategy()) {
        let n = agents.len();
        let decisions: Vec<_> = (0..n).map(|i| decide(&agents, i, Vec2::zeros(), &params)).collect();
        for i in 0..n {
            for j in 0..n {
                if i == j { continue; }
                let wij = decisions[i].neighbours.iter().find(|s| s.id == j).expect("neighbour").share;
                let wji = decisions[j].neighbours.iter().find(|s| s.id == i).expect("neighbour").share;
                prop_assert!((wij + wji - 1.0).abs() < 1e-12, "w_ij {wij} + w_ji {wji}");
                prop_assert!((0.0..=1.0).contains(&wij));
            }
        }
    }

    #[test]
    fn split_rows_of_a_pair_sum_to_the_centralized_row(agents in agents_strategy(5.0), params in params_strategy()) {
        let n = agents.len();
        let mut rows = Vec::new();
        for i in 0..n {
            let mut ws = Workspace::default();
            let (_, nb) = constraints(&agents, i, &params, &mut ws);
            let r: Vec<(usize, HalfPlane)> = nb.iter().map(|s| s.id).zip(ws.rows().iter().copied()).collect();
            rows.push(r);
        }
        for i in 0..n {
            for j in i + 1..n {
                let ri = rows[i].iter().find(|(id, _)| *id == j).expect("row").1;
                let rj = rows[j].iter().find(|(id, _)| *id == i).expect("row").1;
                let central = pair_terms(&agents[i], &agents[j], &params);
                // a_i u_i + a_j u_j <= b_i + b_j must be -2 d^T (u_i - u_j) <= b_ij.
                prop_assert!((ri.a + 2.0 * central.d).norm() <= 1e-12 * (1.0 + central.d.norm()));
                prop_assert!((rj.a - 2.0 * central.d).norm() <= 1e-12 * (1.0 + central.d.norm()));
                let tol = 1e-9 * (1.0 + central.bound.abs());
                prop_assert!((ri.b + rj.b - central.bound).abs() <= tol, "{} + {} vs {}", ri.b, rj.b, central.bound);
            }
        }
    }

    #[test]
    fn pairwise_loss_and_bound_are_symmetric(a in agent_strategy(5.0), b in agent_strategy(5.0), params in params_strategy()) {
        let ab = pair_terms(&a, &b, &params);
        let ba = pair_terms(&b, &a, &params);
        prop_assert!((ab.loss - ba.loss).abs() <= 1e-9 * (1.0 + ab.loss.abs()));
        prop_assert!((ab.bound - ba.bound).abs() <= 1e-9 * (1.0 + ab.bound.abs()));
        prop_assert!(ab.loss >= 0.0);
    }

    #[test]
    fn more_noise_tightens_the_constraint_and_raises_the_risk(a in agent_strategy(5.0), b in agent_strategy(5.0), params in params_strategy(), extra in 0.001..1.0f64) {
        let mut noisier = a.clone();
        noisier.spec.noise_cov += Mat2::identity() * extra;
        let base = pair_terms(&a, &b, &params);
        let more = pair_terms(&noisier, &b, &params);
        prop_assert!(more.bound <= base.bound + 1e-12);
        prop_assert!(more.loss >= base.loss - 1e-12);
    }

    #[test]
    fn exact_answer_is_feasible_and_no_feasible_point_is_closer(
        target in (-3.0..3.0f64, -3.0..3.0f64),
        rows in prop::collection::vec(((0.0..std::f64::consts::TAU), -0.5..2.0f64, 0.01..5.0f64), 0..10),
        u_max in 0.1..2.0f64,
    ) {
        let target = Vec2::new(target.0, target.1);
        let rows: Vec<HalfPlane> = rows.iter().map(|&(th, b, s)| HalfPlane { a: Vec2::new(th.cos(), th.sin()) * s, b: b * s }).collect();
        let (outcome, x) = solve_clarabel(&agent_problem(target, &rows, u_max));
        match solve_exact(target, &rows, u_max) {
            Some(u) => {
                prop_assert!(is_feasible(u, &rows, u_max, 1e-9));
                if outcome == ClarabelOutcome::Solved {
                    let c = Vec2::new(x[0], x[1]);
                    // Clarabel's point is (nearly) feasible; it is not closer than ours.
                    prop_assert!((u - target).norm_squared() <= (c - target).norm_squared() + 1e-7);
                }
            }
            None => prop_assert!(outcome != ClarabelOutcome::Solved || !is_feasible(Vec2::new(x[0], x[1]), &rows, u_max, 1e-7)),
        }
    }

    #[test]
    fn commands_are_always_finite_and_inside_the_box(
        agents in agents_strategy(1e4),
        params in params_strategy(),
        nominal in (-1e6..1e6f64, -1e6..1e6f64),
        squash in any::<bool>(),
    ) {
        let mut agents = agents;
        if squash {
            // Everybody on top of everybody: h < 0 for every pair.
            for a in agents.iter_mut() { a.position *= 1e-9; }
        }
        for i in 0..agents.len() {
            let d = decide(&agents, i, Vec2::new(nominal.0, nominal.1), &params);
            let u_max = agents[i].spec.u_max;
            prop_assert!(d.command.x.is_finite() && d.command.y.is_finite());
            prop_assert!(d.command.x.abs() <= u_max && d.command.y.abs() <= u_max);
            prop_assert!(d.risk.is_finite());
            prop_assert!(d.status == QpStatus::Optimal || d.status == QpStatus::Relaxed);
        }
    }
}

/// A specification with gain 1, zero-mean noise of variance 1e-3 per axis.
fn quiet_spec(radius: f64, u_max: f64) -> AgentSpec {
    AgentSpec {
        radius,
        gamma: 1.0,
        u_max,
        noise_mean: Vec2::zeros(),
        noise_cov: Mat2::identity() * 1e-3,
    }
}

#[test]
fn relative_split_lets_a_follower_keep_the_leaders_speed_where_the_world_split_brakes_it() {
    // Two agents in one lane, 4 m apart, both at 1 m/s forward, each wanting to keep
    // going: the pair's constraint is slack (b > 0) and the gap does not close.
    let spec = quiet_spec(0.5, 2.0);
    let at = |id, x: f64| AgentObs {
        id,
        position: Vec2::new(x, 0.0),
        velocity: Vec2::new(1.0, 0.0),
        spec: spec.clone(),
    };
    let agents = vec![at(0, 0.0), at(1, 4.0)];
    let nominal = Vec2::new(1.0, 0.0);
    let base = MethodParams::new(0.95, 1.0, Allocation::Risk).expect("params");
    let world = decide(&agents, 0, nominal, &base);
    let relative = decide(
        &agents,
        0,
        nominal,
        &base.clone().with_split(Split::Relative),
    );
    // World frame: the follower's half, -2 d^T u_0 <= w b, caps its forward speed at
    // w b / (2 |d|) whatever the leader does.
    let terms = pair_terms(&agents[0], &agents[1], &base);
    let cap = 0.5 * terms.bound / (2.0 * 4.0);
    assert!(
        cap < 1.0,
        "the example must make the world-frame row bind (cap {cap})"
    );
    assert!(
        (world.command.x - cap).abs() < 1e-9,
        "{:?} vs cap {cap}",
        world.command
    );
    // Around the observed velocities: keeping 1 m/s changes nothing the pair needs.
    assert!(
        (relative.command - nominal).norm() < 1e-12,
        "{:?}",
        relative.command
    );
    assert_eq!(relative.status, QpStatus::Optimal);
}

#[test]
fn share_is_half_when_both_risks_are_zero_and_fixed_for_equal_allocation() {
    assert_eq!(share(0.0, 0.0, Allocation::Risk), 0.5);
    assert_eq!(share(3.0, 1.0, Allocation::Risk), 0.25);
    assert_eq!(share(3.0, 1.0, Allocation::Equal), 0.5);
}

#[test]
fn cvar_factor_matches_the_standard_normal_tables() {
    // phi(1.6449)/0.05 = 2.0627; phi(3.0902)/0.001 = 3.3671.
    let p = MethodParams::new(0.95, 0.0, Allocation::Risk).expect("params");
    assert!((p.k_alpha() - 2.062713).abs() < 1e-5, "{}", p.k_alpha());
    let p = MethodParams::new(0.999, 0.0, Allocation::Risk).expect("params");
    assert!((p.k_alpha() - 3.367090).abs() < 1e-5, "{}", p.k_alpha());
}

#[test]
fn riskier_agent_takes_the_smaller_share() {
    // Agent 0 is boxed in between 1 and 2; agent 3 is far away from everyone but 0's pair.
    let spec = quiet_spec(0.3, 1.0);
    let at = |id, x: f64, y: f64| AgentObs {
        id,
        position: Vec2::new(x, y),
        velocity: Vec2::zeros(),
        spec: spec.clone(),
    };
    let agents = vec![
        at(0, 0.0, 0.0),
        at(1, 0.7, 0.0),
        at(2, -0.7, 0.0),
        at(3, 0.0, 2.0),
    ];
    let params = MethodParams::new(0.95, 0.1, Allocation::Risk).expect("params");
    let d = decide(&agents, 0, Vec2::zeros(), &params);
    let w03 = d.neighbours.iter().find(|s| s.id == 3).expect("3").share;
    assert!(
        w03 < 0.5,
        "the boxed-in agent must take less than half: {w03}"
    );
}
