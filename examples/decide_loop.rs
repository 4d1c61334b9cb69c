//! One agent's decision among six (`decide/exact/6`'s inputs) and ORCA's step on the same
//! inputs (`decide/orca/6`'s), timed in a plain loop: blocks of 100,000 calls of each,
//! alternating, and per kind the fastest block, the first quartile and the median, in
//! ns per call. On a shared virtual machine the fastest of many blocks moves far less
//! from run to run than one criterion median, so this loop is what compares two builds
//! (copy this file into the older revision to time it the same way; pin it to one core):
//!
//! `taskset -c 1 cargo run --release --locked --example decide_loop [BLOCKS]`
//!
//! The target itself is a ratio of criterion medians (`benches/decide_ratio.sh`).

#[path = "../benches/support/scene.rs"]
mod scene;

use anyhow::{Context, bail};
use riskshare::controller::{Solver, Workspace, decide_with};
use riskshare::model::{Allocation, MethodParams, Vec2};
use riskshare::orca::{OrcaParams, orca_decide};
use std::hint::black_box;
use std::time::Instant;

/// Calls per block.
const CALLS: u32 = 100_000;

/// ns per call of `f`, over one block.
fn block(mut f: impl FnMut()) -> f64 {
    let start = Instant::now();
    for _ in 0..CALLS {
        f();
    }
    start.elapsed().as_nanos() as f64 / f64::from(CALLS)
}

/// The fastest, the first quartile and the median of `v` (sorted here).
fn summary(v: &mut [f64]) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[0], v[v.len() / 4], v[v.len() / 2])
}

fn main() -> anyhow::Result<()> {
    let blocks: usize = match std::env::args().nth(1) {
        None => 25,
        Some(a) => a
            .parse()
            .with_context(|| format!("BLOCKS must be a positive integer, got '{a}'"))?,
    };
    if blocks == 0 {
        bail!("BLOCKS must be a positive integer, got 0");
    }
    let params = MethodParams::new(0.95, 0.1, Allocation::Gated)?;
    let orca = OrcaParams {
        time_horizon_s: 2.0,
        dt: 0.1,
        sensing_range: None,
    };
    let agents = scene::scene(6);
    let (me, nominal) = (3, Vec2::new(0.8, -0.6));
    let mut ws = Workspace::default();
    let (mut exact, mut orcas) = (Vec::new(), Vec::new());
    for _ in 0..blocks {
        exact.push(block(|| {
            black_box(decide_with(
                black_box(&agents),
                me,
                (nominal, &[]),
                &params,
                Solver::Exact,
                &mut ws,
            ));
        }));
        orcas.push(block(|| {
            black_box(orca_decide(black_box(&agents), me, nominal, &orca));
        }));
    }
    let (e, o) = (summary(&mut exact), summary(&mut orcas));
    println!("{blocks} blocks of {CALLS} calls, ns per call (fastest / first quartile / median):");
    println!("exact/6 {:.1} / {:.1} / {:.1}", e.0, e.1, e.2);
    println!("orca/6  {:.1} / {:.1} / {:.1}", o.0, o.1, o.2);
    println!(
        "exact/6 / orca/6: {:.3} (fastest), {:.3} (median)",
        e.0 / o.0,
        e.2 / o.2
    );
    Ok(())
}
