//! One world step of a crowd (`scenarios/crowd.toml` with N agents): every agent's
//! decision over its neighbourhood (found on one grid per step, the same lists for
//! riskshare and ORCA) plus the integration, single-threaded; and the same decisions on
//! every core (rayon) beside it. The crowd is taken after 50 steps, so that it moves;
//! each iteration decides for that same state and integrates one step of a second copy
//! of the world (the integration's cost does not depend on where the agents are).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use riskshare::model::Vec2;
use riskshare::runner::{ControllerKind, Neighbourhoods};
use riskshare::scenario::Scenario;
use riskshare::world::World;
use std::hint::black_box;
use std::path::Path;

fn crowd(n: usize) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/crowd.toml");
    let base = match Scenario::from_file(&path) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    match base.with_agents(n) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    }
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("world_step");
    group.sample_size(20);
    for n in [100usize, 1000] {
        let scn = crowd(n);
        let mut world = World::new(&scn, 1);
        let mut near = Neighbourhoods::default();
        let mut ws = riskshare::controller::Workspace::default();
        let params = ControllerKind::Risk.params(&scn);
        for _ in 0..50 {
            let obs = world.observation();
            let d = near.decide_all(&scn, ControllerKind::Risk, &params, &obs, &mut ws);
            world.integrate(&d.iter().map(|d| d.command).collect::<Vec<Vec2>>());
        }
        let obs = world.observation();
        let mut other = World::new(&scn, 2);
        for (label, kind) in [
            ("risk", ControllerKind::Risk),
            ("orca", ControllerKind::Orca),
        ] {
            let params = kind.params(&scn);
            group.bench_with_input(BenchmarkId::new(label, n), &n, |b, _| {
                b.iter(|| {
                    let d = near.decide_all(&scn, kind, &params, black_box(&obs), &mut ws);
                    other.integrate(&d.iter().map(|d| d.command).collect::<Vec<Vec2>>());
                })
            });
            group.bench_with_input(
                BenchmarkId::new(format!("{label}_parallel"), n),
                &n,
                |b, _| {
                    b.iter(|| {
                        let d = near.decide_all_parallel(&scn, kind, &params, black_box(&obs));
                        other.integrate(&d.iter().map(|d| d.command).collect::<Vec<Vec2>>());
                    })
                },
            );
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
