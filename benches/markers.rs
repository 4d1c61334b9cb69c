//! The markers of one step of a crowd (`scenarios/crowd.toml`, 100 agents, taken after
//! 50 steps as in `benches/world_step.rs`, whose `world_step/risk/100` is the step they
//! are compared with): `markers/100` builds the MarkerArray into the array of the step
//! before (what the simulator and the bag writer do), `markers_fresh/100` into a new
//! one, `markers_cdr/100` builds and serializes it (what publishing and recording add).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use riskshare::markers::{MarkerScene, record_views};
use riskshare::model::Vec2;
use riskshare::msgs::MarkerArray;
use riskshare::runner::{ControllerKind, Neighbourhoods};
use riskshare::scenario::Scenario;
use riskshare::world::World;
use std::hint::black_box;
use std::path::Path;

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("markers");
    group.sample_size(30);
    let n = 100usize;
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/crowd.toml");
    let scn = match Scenario::from_file(&path).and_then(|s| s.with_agents(n)) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    let mut world = World::new(&scn, 1);
    let mut near = Neighbourhoods::default();
    let mut ws = riskshare::controller::Workspace::default();
    let params = ControllerKind::Risk.params(&scn);
    let mut decisions = Vec::new();
    for _ in 0..=50 {
        let obs = world.observation();
        decisions = near.decide_all(&scn, ControllerKind::Risk, &params, &obs, &mut ws);
        world.integrate(&decisions.iter().map(|d| d.command).collect::<Vec<Vec2>>());
    }
    let names: Vec<String> = scn.agents.iter().map(|a| a.name.clone()).collect();
    let scene = MarkerScene::for_mission(&scn, names, params);
    let states = world.states().to_vec();
    let stamp = world.stamp_nanos();
    let mut array = MarkerArray::default();
    scene.build_into(stamp, &record_views(&states, &decisions), &mut array);
    group.bench_with_input(BenchmarkId::new("markers", n), &n, |b, _| {
        b.iter(|| {
            let views = record_views(black_box(&states), black_box(&decisions));
            scene.build_into(stamp, &views, &mut array);
        })
    });
    group.bench_with_input(BenchmarkId::new("markers_fresh", n), &n, |b, _| {
        b.iter(|| scene.build(stamp, &record_views(black_box(&states), &decisions)))
    });
    group.bench_with_input(BenchmarkId::new("markers_cdr", n), &n, |b, _| {
        b.iter(|| {
            let views = record_views(black_box(&states), black_box(&decisions));
            scene.build_into(stamp, &views, &mut array);
            riskshare::bag::cdr::encode(&array).map(|v| v.len())
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
