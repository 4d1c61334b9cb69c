//! The exact 2-variable solver against Clarabel on random problems: the same optimum
//! (to 1e-6) whenever the problem is feasible, and infeasibility detected alike.

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use riskshare::model::Vec2;
use riskshare::qp::{
    ClarabelOutcome, HalfPlane, agent_problem, is_feasible, solve_clarabel, solve_exact,
};

fn random_problem(rng: &mut StdRng) -> (Vec2, Vec<HalfPlane>, f64) {
    let m = rng.random_range(0..12);
    let u_max = rng.random_range(0.2..2.0);
    let target = Vec2::new(rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0));
    let rows = (0..m)
        .map(|_| {
            let th: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let scale = rng.random_range(0.01..10.0);
            HalfPlane {
                a: Vec2::new(th.cos(), th.sin()) * scale,
                b: rng.random_range(-0.8..2.0) * scale,
            }
        })
        .collect();
    (target, rows, u_max)
}

/// Largest violation of the normalized rows and the box.
fn max_violation(u: Vec2, rows: &[HalfPlane], u_max: f64) -> f64 {
    let mut v: f64 = (u.x.abs() - u_max).max(u.y.abs() - u_max).max(0.0);
    for r in rows {
        let n = r.a.norm();
        v = v.max((r.a.dot(&u) - r.b) / n);
    }
    v
}

#[test]
fn exact_solver_matches_clarabel_on_ten_thousand_random_problems() {
    let mut rng = StdRng::seed_from_u64(20261213);
    let (mut feasible, mut infeasible, mut borderline) = (0, 0, 0);
    for case in 0..10_000 {
        let (target, rows, u_max) = random_problem(&mut rng);
        let exact = solve_exact(target, &rows, u_max);
        let (outcome, x) = solve_clarabel(&agent_problem(target, &rows, u_max));
        match (exact, outcome) {
            (Some(u), ClarabelOutcome::Solved) => {
                let c = Vec2::new(x[0], x[1]);
                assert!(
                    (u - c).norm() <= 1e-6,
                    "case {case}: exact {u:?} vs clarabel {c:?} (target {target:?}, rows {rows:?}, u_max {u_max})"
                );
                assert!(
                    is_feasible(u, &rows, u_max, 1e-9),
                    "case {case}: exact answer infeasible"
                );
                feasible += 1;
            }
            (None, ClarabelOutcome::Infeasible) => infeasible += 1,
            (Some(u), ClarabelOutcome::Infeasible) => {
                // Only a sliver of a feasible set may be missed by Clarabel's certificate.
                assert!(max_violation(u, &rows, u_max) <= 1e-9, "case {case}");
                borderline += 1;
            }
            (None, ClarabelOutcome::Solved) => {
                // Exact says infeasible: Clarabel's point must then violate a row by a
                // hair at most (a feasible set thinner than the tolerance).
                let c = Vec2::new(x[0], x[1]);
                assert!(
                    max_violation(c, &rows, u_max) <= 1e-6,
                    "case {case}: exact found no point but clarabel found {c:?} (rows {rows:?}, u_max {u_max})"
                );
                borderline += 1;
            }
            (_, ClarabelOutcome::Failed) => panic!("case {case}: clarabel failed"),
        }
    }
    assert!(
        feasible > 3_000 && infeasible > 500,
        "feasible {feasible}, infeasible {infeasible}"
    );
    assert!(borderline < 20, "borderline {borderline}");
}

#[test]
fn exact_solver_returns_the_target_when_it_is_feasible() {
    let rows = [HalfPlane {
        a: Vec2::new(1.0, 0.0),
        b: 1.0,
    }];
    assert_eq!(
        solve_exact(Vec2::new(0.5, -0.25), &rows, 1.0),
        Some(Vec2::new(0.5, -0.25))
    );
}

#[test]
fn exact_solver_projects_onto_a_single_active_row() {
    // min |u - (1, 1)|^2 s.t. u_x + u_y <= 0: the projection (0, 0).
    let rows = [HalfPlane {
        a: Vec2::new(1.0, 1.0),
        b: 0.0,
    }];
    let u = solve_exact(Vec2::new(1.0, 1.0), &rows, 5.0).expect("feasible");
    assert!(u.norm() < 1e-12, "{u:?}");
}

#[test]
fn exact_solver_reports_infeasible_rows_and_box() {
    // u_x >= 2 with |u_x| <= 1.
    let rows = [HalfPlane {
        a: Vec2::new(-1.0, 0.0),
        b: -2.0,
    }];
    assert_eq!(solve_exact(Vec2::zeros(), &rows, 1.0), None);
}

#[test]
fn exact_solver_rejects_non_finite_input_instead_of_panicking() {
    let rows = [HalfPlane {
        a: Vec2::new(f64::NAN, 0.0),
        b: 1.0,
    }];
    assert_eq!(solve_exact(Vec2::zeros(), &rows, 1.0), None);
    assert_eq!(solve_exact(Vec2::new(f64::INFINITY, 0.0), &[], 1.0), None);
}

/// A zero row `0 . u <= b` holds everywhere or nowhere: with every zero row's `b >= 0`
/// the answer is the answer without them, to the bit, wherever they stand among the
/// other rows (before and after violated ones, so that the line searches meet them
/// too); with one `b < 0` (beyond the solver's 1e-9 tolerance) there is none.
#[test]
fn zero_rows_are_ignored_when_they_hold_and_make_the_problem_infeasible_when_not() {
    let mut rng = StdRng::seed_from_u64(20261225);
    let zero = |b: f64| HalfPlane {
        a: Vec2::zeros(),
        b,
    };
    for case in 0..2_000 {
        let (target, rows, u_max) = random_problem(&mut rng);
        let plain = solve_exact(target, &rows, u_max);
        let mut with_zeros = rows.clone();
        for _ in 0..rng.random_range(1..4) {
            let at = rng.random_range(0..=with_zeros.len());
            with_zeros.insert(at, zero(rng.random_range(0.0..1.0)));
        }
        let bits = |u: Option<Vec2>| u.map(|u| (u.x.to_bits(), u.y.to_bits()));
        assert_eq!(
            bits(solve_exact(target, &with_zeros, u_max)),
            bits(plain),
            "case {case}: zero rows that hold changed the answer"
        );
        let at = rng.random_range(0..=with_zeros.len());
        with_zeros.insert(at, zero(-rng.random_range(1e-6..1.0)));
        assert_eq!(
            solve_exact(target, &with_zeros, u_max),
            None,
            "case {case}: a zero row that never holds left an answer"
        );
    }
}
