//! Property tests of the method's invariants (method.md, both editions): for every share
//! rule and split, shares of a pair sum to one and the two agents' rows sum to the
//! centralized row, also under a sensing range (neighbourhoods of half the range); gated
//! shares stay strictly inside (0, 1); the clipped relative split keeps stopping
//! feasible; the staged relaxation keeps every row inside the buffer whenever it can;
//! the exact solver's answer is feasible and optimal (against Clarabel); and no command
//! is ever non-finite or outside the box.

use proptest::prelude::*;
use riskshare::controller::{Workspace, constraints, decide};
use riskshare::model::{
    AgentObs, AgentSpec, Allocation, Dynamics, Mat2, MethodParams, QpStatus, Relaxation, Split,
    Vec2,
};
use riskshare::qp::{
    ClarabelOutcome, HalfPlane, agent_problem, is_feasible, solve_clarabel, solve_exact,
};
use riskshare::risk::{control_map, pair_bound, pair_terms, share};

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
                dynamics: Default::default(),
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

/// Every rule, split and relaxation, with gates from far below to far above the losses.
fn params_strategy() -> impl Strategy<Value = MethodParams> {
    (
        0.5..0.9999f64,
        0.0..10.0f64,
        0..3usize,
        0..3usize,
        any::<bool>(),
        -3.0..3.0f64,
    )
        .prop_map(|(alpha, c, rule, split, uniform, log_gate)| {
            MethodParams::new(
                alpha,
                c,
                [Allocation::Gated, Allocation::Paper, Allocation::Equal][rule],
            )
            .expect("valid parameters")
            .with_split([Split::RelClip, Split::World, Split::Relative][split])
            .with_relaxation(if uniform {
                Relaxation::Uniform
            } else {
                Relaxation::Staged
            })
            .with_share_gate(10f64.powf(log_gate))
            .expect("valid gate")
        })
}

/// [`params_strategy`] with a sensing range of 0.5 to 12 m (the crowds span 10 m).
fn ranged_params_strategy() -> impl Strategy<Value = MethodParams> {
    (params_strategy(), 0.5..12.0f64).prop_map(|(p, r)| p.with_sensing_range(Some(r)))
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

    /// Method.md, second edition, section 3: with observation range r_s and interaction
    /// neighbourhoods of r_s / 2, two agents inside each other's neighbourhood compute
    /// the same pair of risks from their own observations, so their shares sum to 1.
    #[test]
    fn under_a_sensing_range_every_interacting_pair_agrees_on_its_shares(
        agents in prop::collection::vec(agent_strategy(5.0), 2..25).prop_map(|mut v| {
            for (k, a) in v.iter_mut().enumerate() { a.id = k; }
            v
        }),
        params in ranged_params_strategy(),
    ) {
        let n = agents.len();
        let reach = params.interaction_range();
        // Agent i decides from what it observes: the agents within r_s, itself included.
        let decisions: Vec<_> = (0..n).map(|i| {
            let r = params.sensing_range.expect("ranged");
            let seen: Vec<AgentObs> = agents.iter().filter(|a| (a.position - agents[i].position).norm_squared() <= r * r).cloned().collect();
            let me = seen.iter().position(|a| a.id == i).expect("itself");
            decide(&seen, me, Vec2::zeros(), &params)
        }).collect();
        let mut pairs = 0;
        for i in 0..n {
            for j in 0..n {
                if i == j { continue; }
                let near = (agents[i].position - agents[j].position).norm_squared() <= reach * reach;
                let wij = decisions[i].neighbours.iter().find(|s| s.id == j);
                // A row, and a share, exactly for the neighbours inside r_s / 2.
                prop_assert_eq!(wij.is_some(), near, "pair ({}, {})", i, j);
                let (Some(wij), Some(wji)) = (wij, decisions[j].neighbours.iter().find(|s| s.id == i)) else { continue };
                prop_assert!((wij.share + wji.share - 1.0).abs() <= 1e-12, "w_ij {} + w_ji {}", wij.share, wji.share);
                prop_assert!((wij.bound - wji.bound).abs() <= 1e-9 * (1.0 + wij.bound.abs()));
                prop_assert!((wij.allowance + wji.allowance - wij.bound).abs() <= 1e-9 * (1.0 + wij.bound.abs()));
                pairs += 1;
            }
        }
        let _ = pairs;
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

    /// docs/method.md, section 6: in crowds of single and double integrators every
    /// pair's two rows (each in its agent's own command: a velocity or an acceleration)
    /// sum to the pair's row `-2 d^T (q_i - q_j) <= B_ij`, where `q` is the command or a
    /// double integrator's next velocity `v + dt a` in a mixed pair, and `B` is `b_ij`
    /// or, for two double integrators, `b2_ij`; the recorded allowances sum to `B_ij`.
    #[test]
    fn rows_of_mixed_single_and_double_integrator_pairs_sum_to_the_pairs_row(
        agents in agents_strategy(5.0),
        kinds in prop::collection::vec((any::<bool>(), 0.2..5.0f64, 0.2..3.0f64, 0.01..0.3f64), 9),
        params in params_strategy(),
    ) {
        let mut agents = agents;
        for (a, (double, a_max, gamma2, dt)) in agents.iter_mut().zip(kinds) {
            if double {
                a.spec.dynamics = Dynamics::Double { a_max, gamma2, dt };
            }
        }
        let n = agents.len();
        let mut rows = Vec::new();
        for i in 0..n {
            let mut ws = Workspace::default();
            let (_, nb) = constraints(&agents, i, &params, &mut ws);
            let r: Vec<(usize, HalfPlane, f64)> = nb.iter().zip(ws.rows().iter().copied()).map(|(s, r)| (s.id, r, s.allowance)).collect();
            rows.push(r);
        }
        for i in 0..n {
            for j in i + 1..n {
                let (_, ri, allow_i) = *rows[i].iter().find(|(id, _, _)| *id == j).expect("row");
                let (_, rj, allow_j) = *rows[j].iter().find(|(id, _, _)| *id == i).expect("row");
                let d = agents[i].position - agents[j].position;
                let bound = pair_bound(&agents[i], &agents[j], &params);
                let (si, oi) = control_map(&agents[i], &agents[j].spec);
                let (sj, oj) = control_map(&agents[j], &agents[i].spec);
                let scale = 1e-12 * (1.0 + d.norm());
                prop_assert!((ri.a + 2.0 * si * d).norm() <= scale);
                prop_assert!((rj.a - 2.0 * sj * d).norm() <= scale);
                // Back in q: -2 d^T q_i <= b_i - 2 d^T o_i and 2 d^T q_j <= b_j + 2 d^T o_j.
                let qi = ri.b - 2.0 * d.dot(&oi);
                let qj = rj.b + 2.0 * d.dot(&oj);
                let tol = 1e-9 * (1.0 + bound.abs() + 2.0 * d.norm() * (oi.norm() + oj.norm()));
                prop_assert!((qi + qj - bound).abs() <= tol, "{qi} + {qj} vs {bound}");
                prop_assert!((allow_i + allow_j - bound).abs() <= tol, "{allow_i} + {allow_j} vs {bound}");
            }
        }
    }

    /// Section 1: a gated share is never 0 or 1, is 1/2 for a pair with no loss, and is
    /// the paper's share once the pair's loss reaches the gate.
    #[test]
    fn gated_shares_lie_strictly_inside_zero_one_and_meet_the_paper_at_the_gate(
        agents in agents_strategy(3.0),
        params in params_strategy(),
    ) {
        let gated = params.with_allocation(Allocation::Gated);
        let paper = params.with_allocation(Allocation::Paper);
        for i in 0..agents.len() {
            let g = decide(&agents, i, Vec2::zeros(), &gated);
            let p = decide(&agents, i, Vec2::zeros(), &paper);
            for (gs, ps) in g.neighbours.iter().zip(&p.neighbours) {
                let loss = pair_terms(&agents[i], &agents[gs.id], &params).loss;
                prop_assert!(gs.share > 0.0 && gs.share < 1.0, "{gs:?}");
                if loss == 0.0 {
                    prop_assert_eq!(gs.share, 0.5);
                } else if loss >= params.share_gate {
                    prop_assert!((gs.share - ps.share).abs() <= 1e-12, "{} vs paper {}", gs.share, ps.share);
                } else {
                    // Between 1/2 and the paper's share.
                    let (lo, hi) = if ps.share < 0.5 { (ps.share, 0.5) } else { (0.5, ps.share) };
                    prop_assert!(gs.share >= lo - 1e-12 && gs.share <= hi + 1e-12);
                }
            }
        }
    }

    /// Section 2: the clipped relative split gives every row of a pair outside its
    /// buffer a right-hand side in [0, b_ij], so standing still is always allowed by it;
    /// inside the buffer it is the world split.
    #[test]
    fn relclip_rows_let_an_agent_stop_whenever_its_pairs_are_outside_the_buffer(
        agents in agents_strategy(5.0),
        params in params_strategy(),
    ) {
        let params = params.with_split(Split::RelClip);
        for i in 0..agents.len() {
            let d = decide(&agents, i, Vec2::zeros(), &params);
            for nb in &d.neighbours {
                if nb.bound >= 0.0 {
                    prop_assert!(nb.allowance >= 0.0 && nb.allowance <= nb.bound * (1.0 + 1e-12), "{nb:?}");
                } else {
                    prop_assert_eq!(nb.allowance, nb.share * nb.bound);
                }
            }
            if d.neighbours.iter().all(|nb| nb.bound >= 0.0) {
                prop_assert_eq!(d.status, QpStatus::Optimal, "u = 0 is feasible");
            }
        }
    }

    /// Section 4: when the rows of pairs inside their buffer can be kept (with the box),
    /// the staged relaxation keeps them; and it never gives a worse command than zero for
    /// them.
    #[test]
    fn staged_relaxation_keeps_the_rows_inside_the_buffer_when_it_can(
        agents in agents_strategy(1.5),
        params in params_strategy(),
        nominal in (-3.0..3.0f64, -3.0..3.0f64),
    ) {
        let params = params.with_relaxation(Relaxation::Staged);
        for i in 0..agents.len() {
            let mut ws = Workspace::default();
            let d = riskshare::controller::decide_with(&agents, i, (Vec2::new(nominal.0, nominal.1), &[]), &params, riskshare::controller::Solver::Exact, &mut ws);
            let u_max = agents[i].spec.u_max;
            let buffer: Vec<HalfPlane> = ws.rows().iter().zip(ws.row_bounds()).filter(|(_, b)| **b < 0.0).map(|(r, _)| *r).collect();
            // Whether the buffer rows and the box have a common point.
            let keepable = solve_exact(Vec2::zeros(), &buffer, u_max).is_some();
            match d.status {
                QpStatus::Optimal => prop_assert!(is_feasible(d.command, ws.rows(), u_max, 1e-7)),
                QpStatus::Relaxed => prop_assert!(is_feasible(d.command, &buffer, u_max, 1e-6), "stage 1 must keep the buffer rows: {d:?}"),
                QpStatus::RelaxedAll => prop_assert!(!keepable, "stage 2 although the buffer rows were keepable: {d:?}"),
                QpStatus::Stale => prop_assert!(false, "a decision is never stale"),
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
            prop_assert!(d.status != QpStatus::Stale);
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
        dynamics: Default::default(),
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
    let base = MethodParams::new(0.95, 1.0, Allocation::Gated)
        .expect("params")
        .with_split(Split::World);
    let world = decide(&agents, 0, nominal, &base);
    let relative = decide(&agents, 0, nominal, &base.with_split(Split::Relative));
    let relclip = decide(&agents, 0, nominal, &base.with_split(Split::RelClip));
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
    // Clipped: the pair has b > 0 to spare, and keeping the speed needs less than the
    // follower's allowance up to b.
    assert!(
        (relclip.command - nominal).norm() < 1e-12,
        "{:?}",
        relclip.command
    );
}

#[test]
fn relclip_lets_an_agent_squeezed_between_two_approaching_neighbours_stop_where_relative_cannot() {
    // Agent 0 at rest between two neighbours 1.4 m away on either side, both driving at
    // it at 1 m/s. The relative split asks agent 0 to make up for both approaches at
    // once (two opposite rows): with its box it cannot, and only a relaxation is left.
    // The clipped split asks at most what is left of b_ij, so standing still is allowed.
    let spec = quiet_spec(0.3, 1.0);
    let at = |id, x: f64, vx: f64| AgentObs {
        id,
        position: Vec2::new(x, 0.0),
        velocity: Vec2::new(vx, 0.0),
        spec: spec.clone(),
    };
    let agents = vec![at(0, 0.0, 0.0), at(1, 1.4, -1.0), at(2, -1.4, 1.0)];
    let base = MethodParams::new(0.95, 0.1, Allocation::Equal).expect("params");
    let relative = decide(&agents, 0, Vec2::zeros(), &base.with_split(Split::Relative));
    let relclip = decide(&agents, 0, Vec2::zeros(), &base.with_split(Split::RelClip));
    assert!(
        relative.status.is_relaxed(),
        "relative split: {:?}",
        relative
    );
    assert_eq!(relclip.status, QpStatus::Optimal, "{relclip:?}");
    assert!(relclip.command.norm() < 1e-12, "{relclip:?}");
}

#[test]
fn share_is_half_when_both_risks_are_zero_and_fixed_for_equal_allocation() {
    assert_eq!(share(0.0, 0.0, 0.0, Allocation::Paper, 0.1), 0.5);
    assert_eq!(share(3.0, 1.0, 1.0, Allocation::Paper, 0.1), 0.25);
    assert_eq!(share(3.0, 1.0, 1.0, Allocation::Equal, 0.1), 0.5);
}

#[test]
fn gated_share_follows_the_formula_of_method_md() {
    // lambda = min(1, L / l0); w = 1/2 + lambda/2 (R_j - R_i) / (R_i + R_j).
    // R_i = 3, R_j = 1: the paper's share is 1/4.
    assert_eq!(share(3.0, 1.0, 0.0, Allocation::Gated, 0.1), 0.5);
    assert_eq!(share(3.0, 1.0, 0.05, Allocation::Gated, 0.1), 0.375);
    assert_eq!(share(3.0, 1.0, 0.1, Allocation::Gated, 0.1), 0.25);
    assert_eq!(share(3.0, 1.0, 7.0, Allocation::Gated, 0.1), 0.25);
    // Where the paper walls an agent in (R_j = 0 < R_i: share 0), the gate keeps the
    // share away from 0 unless the pair itself is in conflict.
    assert_eq!(share(2.0, 0.0, 0.0, Allocation::Paper, 0.1), 0.0);
    assert_eq!(share(2.0, 0.0, 0.0, Allocation::Gated, 0.1), 0.5);
}

#[test]
fn the_old_rule_name_risk_is_refused_with_the_new_names() {
    use riskshare::model::Choice;
    let err = Allocation::parse("risk").expect_err("renamed");
    for name in ["paper", "gated", "equal"] {
        assert!(err.contains(name), "{err}");
    }
    let err = Split::parse("sideways").expect_err("unknown");
    assert!(
        err.contains("relclip") && err.contains("world") && err.contains("relative"),
        "{err}"
    );
}

#[test]
fn cvar_factor_matches_the_standard_normal_tables() {
    // phi(1.6449)/0.05 = 2.0627; phi(3.0902)/0.001 = 3.3671.
    let p = MethodParams::new(0.95, 0.0, Allocation::Gated).expect("params");
    assert!((p.k_alpha() - 2.062713).abs() < 1e-5, "{}", p.k_alpha());
    let p = MethodParams::new(0.999, 0.0, Allocation::Gated).expect("params");
    assert!((p.k_alpha() - 3.367090).abs() < 1e-5, "{}", p.k_alpha());
}

#[test]
fn riskier_agent_takes_the_smaller_share() {
    // Agent 0 is boxed in between 1 and 2 (and 3); agent 3 is close to 0 only.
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
        at(3, 0.0, 0.7),
    ];
    for rule in [Allocation::Paper, Allocation::Gated] {
        let params = MethodParams::new(0.95, 0.1, rule).expect("params");
        let d = decide(&agents, 0, Vec2::zeros(), &params);
        let w03 = d.neighbours.iter().find(|s| s.id == 3).expect("3").share;
        assert!(
            w03 < 0.5,
            "{rule}: the boxed-in agent must take less than half: {w03}"
        );
    }
}
