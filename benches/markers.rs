//! The markers of one step of a crowd (`scenarios/crowd.toml`, 100 agents, taken after
//! 50 steps as in `benches/world_step.rs`, whose `world_step/risk/100` is the step they
//! are compared with). Each iteration draws step 50 or step 51 in turn, so that every
//! iteration builds into the array of a different step (what the simulator and the bag
//! writer do), never into the array of the same input:
//!
//! - `markers/100`: [`MarkerScene::build_into`] into the array of the step before;
//! - `markers_fresh/100`: [`MarkerScene::build`] into a new array (every allocation);
//! - `markers_cdr/100`: build and serialize into the buffer of the step before with
//!   [`riskshare::bag::cdr::encode_marker_array_into`], what recording does;
//! - `markers_cdr_serde/100`: build and serialize through serde
//!   ([`riskshare::bag::cdr::encode`]), as publishing through ros2-client does;
//! - `markers_floor/100`: a floor, not a scene: only the stamp and the position of each
//!   of the 701 markers written into the array of the step before. No design with a
//!   marker per agent and kind can build a step in less.
//!
//! On this machine (2 shared cores, load 3 to 4; medians of three to eight runs, in
//! the same session as `world_step/risk/100` at about 34 us): `markers/100` about
//! 7.2 us (21% of a step), `markers_cdr/100` about 73 us, `markers_cdr_serde/100`
//! about 136 us, `markers_floor/100` about 2.0 us (6%: the 5% is below what
//! any array of a marker per agent and kind can cost).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use riskshare::markers::{AGENT_KINDS, MarkerScene, record_views};
use riskshare::model::{Decision, Vec2};
use riskshare::msgs::{MarkerArray, Point, Time};
use riskshare::runner::{ControllerKind, Neighbourhoods};
use riskshare::scenario::Scenario;
use riskshare::world::{AgentState, World};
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
    // Steps 50 and 51: (stamp, states, decisions).
    let mut steps: Vec<(u64, Vec<AgentState>, Vec<Decision>)> = Vec::new();
    for k in 0..=51 {
        let obs = world.observation();
        let decisions = near.decide_all(&scn, ControllerKind::Risk, &params, &obs, &mut ws);
        if k >= 50 {
            steps.push((
                world.stamp_nanos(),
                world.states().to_vec(),
                decisions.clone(),
            ));
        }
        world.integrate(&decisions.iter().map(|d| d.command).collect::<Vec<Vec2>>());
    }
    let names: Vec<String> = scn.agents.iter().map(|a| a.name.clone()).collect();
    let scene = MarkerScene::for_mission(&scn, names, params);
    let mut array = MarkerArray::default();
    let (stamp, states, decisions) = &steps[1];
    scene.build_into(*stamp, &record_views(states, decisions), &mut array);
    let mut turn = 0usize;
    let mut next = || {
        turn ^= 1;
        &steps[turn]
    };
    group.bench_with_input(BenchmarkId::new("markers", n), &n, |b, _| {
        b.iter(|| {
            let (stamp, states, decisions) = next();
            let views = record_views(black_box(states), black_box(decisions));
            scene.build_into(*stamp, &views, &mut array);
        })
    });
    group.bench_with_input(BenchmarkId::new("markers_fresh", n), &n, |b, _| {
        b.iter(|| {
            let (stamp, states, decisions) = next();
            scene.build(*stamp, &record_views(black_box(states), decisions))
        })
    });
    let mut cdr = Vec::new();
    group.bench_with_input(BenchmarkId::new("markers_cdr", n), &n, |b, _| {
        b.iter(|| {
            let (stamp, states, decisions) = next();
            let views = record_views(black_box(states), black_box(decisions));
            scene.build_into(*stamp, &views, &mut array);
            riskshare::bag::cdr::encode_marker_array_into(&array, &mut cdr);
            cdr.len()
        })
    });
    group.bench_with_input(BenchmarkId::new("markers_cdr_serde", n), &n, |b, _| {
        b.iter(|| {
            let (stamp, states, decisions) = next();
            let views = record_views(black_box(states), black_box(decisions));
            scene.build_into(*stamp, &views, &mut array);
            riskshare::bag::cdr::encode(&array).map(|v| v.len())
        })
    });
    group.bench_with_input(BenchmarkId::new("markers_floor", n), &n, |b, _| {
        b.iter(|| {
            let (stamp, states, _) = next();
            let stamp = Time::from_nanos(*stamp);
            let states = black_box(states);
            let (agents, _) = array.markers.split_at_mut(n * AGENT_KINDS.len());
            for (block, s) in agents.chunks_exact_mut(AGENT_KINDS.len()).zip(states) {
                for m in block {
                    m.header.stamp = stamp;
                    m.pose.position = Point {
                        x: s.position.x,
                        y: s.position.y,
                        z: 0.0,
                    };
                }
            }
            if let Some(m) = array.markers.last_mut() {
                m.header.stamp = stamp;
            }
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
