//! Risk map speed: a 400 x 400 grid with 10 agents must take well under a second.
//! Group `riskmap`: `grid/400x400/10` (the risk evaluation alone) and
//! `render/400x400/10` (evaluation plus drawing the 800-pixel PNG).

use criterion::{Criterion, criterion_group, criterion_main};
use riskshare::model::{AgentObs, AgentSpec, Allocation, Mat2, MethodParams, Vec2};
use riskshare::report::riskmap::{Extent, MapStyle, Probe, RiskGrid, render};
use std::hint::black_box;

fn agents(n: usize) -> Vec<AgentObs> {
    (0..n)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / n as f64;
            AgentObs {
                id: k,
                position: Vec2::new(4.0 * a.cos(), 4.0 * a.sin()),
                velocity: Vec2::new(-a.cos(), -a.sin()) * (0.2 + 0.1 * k as f64),
                spec: AgentSpec {
                    radius: 0.3 + 0.05 * k as f64,
                    gamma: 0.5 + 0.25 * k as f64,
                    u_max: 1.0,
                    noise_mean: Vec2::zeros(),
                    noise_cov: Mat2::identity() * 1e-3,
                    dynamics: Default::default(),
                },
            }
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let agents = agents(10);
    let params = MethodParams::new(0.95, 0.0, Allocation::Gated).expect("params");
    let extent = Extent {
        x_min: -6.0,
        x_max: 6.0,
        y_min: -6.0,
        y_max: 6.0,
    };
    let probe = Probe::default_for(&agents);
    let mut g = c.benchmark_group("riskmap");
    g.sample_size(20);
    g.bench_function("grid/400x400/10", |b| {
        b.iter(|| RiskGrid::compute(black_box(&agents), &params, probe, extent, 400))
    });
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("map.png");
    let style = MapStyle {
        width_px: 800,
        velocity_scale_s: 1.0,
        title: "bench".into(),
        labels: Vec::new(),
    };
    g.bench_function("render/400x400/10", |b| {
        b.iter(|| {
            let grid = RiskGrid::compute(black_box(&agents), &params, probe, extent, 400);
            render(&grid, &agents, &style, &out).expect("render")
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
