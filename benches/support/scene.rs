//! The scene of the `decide` benchmark (and of `examples/decide_loop.rs`): N agents on a
//! jittered grid, moving towards its centre.

use riskshare::model::{AgentObs, AgentSpec, Mat2, Vec2};

/// N agents on a jittered grid, moving towards the centre: a crowded, deterministic scene.
pub fn scene(n: usize) -> Vec<AgentObs> {
    let side = (n as f64).sqrt().ceil() as usize;
    (0..n)
        .map(|k| {
            let (gx, gy) = ((k % side) as f64, (k / side) as f64);
            // Deterministic jitter from a small LCG-free hash of k.
            let j = ((k * 7919) % 97) as f64 / 97.0 - 0.5;
            let position = Vec2::new(gx * 1.5 + 0.3 * j, gy * 1.5 - 0.2 * j);
            let centre = Vec2::new(side as f64 * 0.75, side as f64 * 0.75);
            AgentObs {
                id: k,
                position,
                velocity: (centre - position).normalize() * 0.5,
                spec: AgentSpec {
                    radius: 0.3 + 0.1 * (k % 3) as f64,
                    gamma: 1.0 + 0.5 * (k % 2) as f64,
                    u_max: 1.0,
                    noise_mean: Vec2::zeros(),
                    noise_cov: Mat2::identity() * 1e-3,
                    dynamics: Default::default(),
                },
            }
        })
        .collect()
}
