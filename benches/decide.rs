//! One agent's whole decision (every pairwise risk, the shares, the QP) among N agents,
//! with the exact solver and with Clarabel on the same inputs; ORCA's per-agent step
//! (dodgy_2d) on the same inputs beside it; and both with a sensing range. `exact_di`:
//! the same scene with every agent a double integrator (second-order rows, the
//! acceleration box). `exact_into`: `exact` into a reused `Decision` (`decide_into`, no
//! allocation per decision).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use riskshare::controller::{Solver, Workspace, decide_into, decide_with};
use riskshare::model::{AgentObs, Allocation, Dynamics, MethodParams, Vec2};
use riskshare::orca::{OrcaParams, orca_decide};
use std::hint::black_box;

#[path = "support/scene.rs"]
mod scene;
use scene::scene;

/// The sensing range of the `*_range` ids (m): the same as the scale study's.
const RANGE_M: f64 = riskshare::experiment::scale::SENSING_RANGE_M;

/// ORCA's step on the scene of `n` agents (`decide/orca/n`).
fn bench_orca(
    group: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    agents: &[AgentObs],
    (me, nominal): (usize, Vec2),
    orca: &OrcaParams,
) {
    group.bench_with_input(
        BenchmarkId::new("orca", agents.len()),
        &agents.len(),
        |b, _| b.iter(|| orca_decide(black_box(agents), me, nominal, orca)),
    );
}

fn bench_decide(c: &mut Criterion) {
    // With `DECIDE_ORCA_FIRST` set, `orca/n` is measured before `exact/n` instead of
    // after it: on a shared machine a benchmark's place in the run can move its time
    // (`benches/decide_ratio.sh` alternates the two orders).
    let orca_first = std::env::var_os("DECIDE_ORCA_FIRST").is_some();
    let orca = OrcaParams {
        time_horizon_s: 2.0,
        dt: 0.1,
        sensing_range: None,
    };
    let mut group = c.benchmark_group("decide");
    let params = match MethodParams::new(0.95, 0.1, Allocation::Gated) {
        Ok(p) => p,
        Err(e) => panic!("bench parameters: {e}"),
    };
    for n in [2usize, 6, 12, 25, 50, 100] {
        let agents = scene(n);
        let me = n / 2;
        let nominal = Vec2::new(0.8, -0.6);
        let mut ws = Workspace::default();
        if orca_first {
            bench_orca(&mut group, &agents, (me, nominal), &orca);
        }
        group.bench_with_input(BenchmarkId::new("exact", n), &n, |b, _| {
            b.iter(|| {
                decide_with(
                    black_box(&agents),
                    me,
                    (nominal, &[]),
                    &params,
                    Solver::Exact,
                    &mut ws,
                )
            })
        });
        // The same decision into a reused `Decision` (no allocation per decision).
        let mut out = decide_with(&agents, me, (nominal, &[]), &params, Solver::Exact, &mut ws);
        group.bench_with_input(BenchmarkId::new("exact_into", n), &n, |b, _| {
            b.iter(|| {
                decide_into(
                    black_box(&agents),
                    me,
                    (nominal, &[]),
                    &params,
                    (Solver::Exact, &mut ws),
                    &mut out,
                );
                black_box(out.command)
            })
        });
        // The first edition (paper shares, world split), for the cost of the second.
        let first = match MethodParams::first_edition(0.95, 0.1) {
            Ok(p) => p,
            Err(e) => panic!("bench parameters: {e}"),
        };
        group.bench_with_input(BenchmarkId::new("exact_first", n), &n, |b, _| {
            b.iter(|| {
                decide_with(
                    black_box(&agents),
                    me,
                    (nominal, &[]),
                    &first,
                    Solver::Exact,
                    &mut ws,
                )
            })
        });
        group.bench_with_input(BenchmarkId::new("clarabel", n), &n, |b, _| {
            b.iter(|| {
                decide_with(
                    black_box(&agents),
                    me,
                    (nominal, &[]),
                    &params,
                    Solver::Clarabel,
                    &mut ws,
                )
            })
        });
        let double: Vec<AgentObs> = agents
            .iter()
            .map(|a| {
                let mut a = a.clone();
                a.spec.dynamics = Dynamics::Double {
                    a_max: 2.0,
                    gamma2: 1.0,
                    dt: 0.1,
                };
                a
            })
            .collect();
        group.bench_with_input(BenchmarkId::new("exact_di", n), &n, |b, _| {
            b.iter(|| {
                decide_with(
                    black_box(&double),
                    me,
                    (nominal, &[]),
                    &params,
                    Solver::Exact,
                    &mut ws,
                )
            })
        });
        if !orca_first {
            bench_orca(&mut group, &agents, (me, nominal), &orca);
        }
        let ranged = params.with_sensing_range(Some(RANGE_M));
        group.bench_with_input(BenchmarkId::new("exact_range", n), &n, |b, _| {
            b.iter(|| {
                decide_with(
                    black_box(&agents),
                    me,
                    (nominal, &[]),
                    &ranged,
                    Solver::Exact,
                    &mut ws,
                )
            })
        });
        let orca_ranged = OrcaParams {
            sensing_range: Some(RANGE_M),
            ..orca
        };
        group.bench_with_input(BenchmarkId::new("orca_range", n), &n, |b, _| {
            b.iter(|| orca_decide(black_box(&agents), me, nominal, &orca_ranged))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_decide);
criterion_main!(benches);
