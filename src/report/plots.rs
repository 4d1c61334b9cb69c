//! The report's figures (plotters, PNG): pairwise distance against the margin, the
//! responsibility shares, the control deviation with a min-max band, and trajectory
//! snapshots.

use crate::bag::Trace;
use anyhow::{Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// Figure size (pixels).
const SIZE: (u32, u32) = (1200, 800);

/// A colour per series index (a qualitative palette).
pub fn colour(k: usize) -> RGBColor {
    const P: [RGBColor; 10] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
    ];
    P[k % P.len()]
}

fn err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow::anyhow!("drawing failed: {e:?}")
}

fn t_end(traces: &[Trace]) -> f64 {
    traces
        .iter()
        .filter_map(|t| t.steps.last().map(|s| s.time_s))
        .fold(0.0, f64::max)
        .max(1e-3)
}

/// Pairwise distance over time of every pair of every bag, with each pair's margin
/// `r_ij` dashed; many bags (trials) go on one figure.
pub fn distance_figure(traces: &[Trace], out: &Path) -> Result<()> {
    let root = crate::report::png_canvas(out, SIZE);
    root.fill(&WHITE).map_err(err)?;
    let mut ymax: f64 = 0.0;
    let mut margins: Vec<f64> = Vec::new();
    for t in traces {
        for s in &t.steps {
            for a in 0..s.states.len() {
                for b in a + 1..s.states.len() {
                    ymax = ymax.max((s.states[a].position - s.states[b].position).norm());
                }
            }
        }
        let ag = &t.scenario.agents;
        for a in 0..ag.len() {
            for b in a + 1..ag.len() {
                let m = ag[a].spec.radius + ag[b].spec.radius;
                if !margins.iter().any(|x| (x - m).abs() < 1e-9) {
                    margins.push(m);
                }
            }
        }
    }
    let title = if traces.len() > 1 {
        format!("Pairwise distance, {} trials", traces.len())
    } else {
        "Pairwise distance".to_string()
    };
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 28))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_end(traces), 0.0..(ymax * 1.05).max(1.0))
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("centre distance |d| (m)")
        .draw()
        .map_err(err)?;
    let many = traces.len() > 3;
    for (bi, t) in traces.iter().enumerate() {
        let n = t.names.len();
        let mut pair = 0;
        for a in 0..n {
            for b in a + 1..n {
                let c = if many { colour(bi) } else { colour(pair) };
                let style = if many { c.mix(0.35) } else { c.mix(0.9) };
                let series = chart
                    .draw_series(LineSeries::new(
                        t.steps.iter().map(|s| {
                            (
                                s.time_s,
                                (s.states[a].position - s.states[b].position).norm(),
                            )
                        }),
                        style.stroke_width(1),
                    ))
                    .map_err(err)?;
                if !many && bi == 0 {
                    let label = format!("{}-{}", t.names[a], t.names[b]);
                    series.label(label).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                    });
                }
                pair += 1;
            }
        }
    }
    let te = t_end(traces);
    for (k, m) in margins.iter().enumerate() {
        let m = *m;
        let s = chart
            .draw_series(DashedLineSeries::new(
                vec![(0.0, m), (te, m)],
                8,
                5,
                RED.stroke_width(2),
            ))
            .map_err(err)?;
        if k == 0 {
            s.label("margin r_ij")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(err)?;
    root.present()
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(())
}

/// Responsibility share `w_ij` over time for each pair `i < j` (so `w_ji = 1 - w_ij`),
/// as agent `i` computed it, for every decentralized bag. Returns `false` (and draws
/// nothing) when no bag has shares (centralized runs only).
pub fn share_figure(traces: &[Trace], out: &Path) -> Result<bool> {
    let with_shares: Vec<&Trace> = traces
        .iter()
        .filter(|t| {
            t.steps
                .iter()
                .any(|s| s.decisions.iter().any(|d| !d.neighbours.is_empty()))
        })
        .collect();
    if with_shares.is_empty() {
        return Ok(false);
    }
    let root = crate::report::png_canvas(out, SIZE);
    root.fill(&WHITE).map_err(err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Responsibility share w_ij of agent i towards j",
            ("sans-serif", 28),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_end(traces), 0.0..1.0)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("share w_ij")
        .draw()
        .map_err(err)?;
    let many = with_shares.len() > 1;
    for (bi, t) in with_shares.iter().enumerate() {
        let n = t.names.len();
        let mut pair = 0;
        for a in 0..n {
            for b in a + 1..n {
                let points: Vec<(f64, f64)> = t
                    .steps
                    .iter()
                    .filter_map(|s| {
                        let k = s.decided.iter().position(|&i| i == a)?;
                        let nb = s.decisions[k].neighbours.iter().find(|x| x.id == b)?;
                        Some((s.time_s, nb.share))
                    })
                    .collect();
                let c = colour(pair);
                let style = if many { c.mix(0.4) } else { c.mix(0.9) };
                let series = chart
                    .draw_series(LineSeries::new(points, style.stroke_width(1)))
                    .map_err(err)?;
                if bi == 0 {
                    series
                        .label(format!("w({},{})", t.names[a], t.names[b]))
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                        });
                }
                pair += 1;
            }
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(err)?;
    root.present()
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(true)
}

/// The paper's Fig. 2 for one trace: one panel per pair, each with both agents' shares
/// `w_ij` and `w_ji` over time (they sum to one when both decided from the same state).
/// Returns false (and writes nothing) if the trace has no shares.
pub fn pair_share_figure(trace: &Trace, out: &Path) -> Result<bool> {
    let n = trace.names.len();
    let pairs: Vec<(usize, usize)> = (0..n)
        .flat_map(|a| (a + 1..n).map(move |b| (a, b)))
        .collect();
    let share_of = |a: usize, b: usize| -> Vec<(f64, f64)> {
        trace
            .steps
            .iter()
            .filter_map(|s| {
                let k = s.decided.iter().position(|&i| i == a)?;
                let nb = s.decisions[k].neighbours.iter().find(|x| x.id == b)?;
                Some((s.time_s, nb.share))
            })
            .collect()
    };
    if pairs.is_empty() || pairs.iter().all(|&(a, b)| share_of(a, b).is_empty()) {
        return Ok(false);
    }
    let height = 260 * pairs.len() as u32 + 40;
    let root = crate::report::png_canvas(out, (SIZE.0, height));
    root.fill(&WHITE).map_err(err)?;
    let root = root
        .titled(
            "Responsibility shares of each pair (both agents' views)",
            ("sans-serif", 26),
        )
        .map_err(err)?;
    let t_max = t_end(std::slice::from_ref(trace));
    for (panel, &(a, b)) in root.split_evenly((pairs.len(), 1)).iter().zip(&pairs) {
        let mut chart = ChartBuilder::on(panel)
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..t_max, 0.0..1.0)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc("share")
            .draw()
            .map_err(err)?;
        for (k, (i, j)) in [(a, b), (b, a)].into_iter().enumerate() {
            let c = colour(if k == 0 { a } else { b });
            chart
                .draw_series(LineSeries::new(share_of(i, j), c.stroke_width(2)))
                .map_err(err)?
                .label(format!("w({},{})", trace.names[i], trace.names[j]))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(err)?;
    }
    root.present()
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(true)
}

/// One point of a deviation band: (time s, mean, min, max) in m/s.
pub type BandPoint = (f64, f64, f64, f64);

/// Per time: (mean, min, max) of `|u_i - ubar_i|` over every agent of every trace given.
pub fn deviation_band(traces: &[&Trace]) -> Vec<BandPoint> {
    let steps = traces.iter().map(|t| t.steps.len()).max().unwrap_or(0);
    let mut out = Vec::with_capacity(steps);
    for k in 0..steps {
        let mut sum = 0.0;
        let mut n = 0usize;
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        let mut time = 0.0;
        for t in traces {
            let Some(s) = t.steps.get(k) else { continue };
            time = s.time_s;
            for d in &s.decisions {
                let dev = (d.command - d.nominal).norm();
                sum += dev;
                n += 1;
                lo = lo.min(dev);
                hi = hi.max(dev);
            }
        }
        if n > 0 {
            out.push((time, sum / n as f64, lo, hi));
        }
    }
    out
}

/// Mean control deviation over time with a band from min to max, one colour per
/// controller (all of its bags' agents pooled), legend = controller.
pub fn deviation_figure(traces: &[Trace], out: &Path) -> Result<()> {
    let mut controllers: Vec<String> = Vec::new();
    for t in traces {
        if !controllers.contains(&t.run.controller) {
            controllers.push(t.run.controller.clone());
        }
    }
    let bands: Vec<(String, Vec<BandPoint>)> = controllers
        .iter()
        .map(|c| {
            let ts: Vec<&Trace> = traces.iter().filter(|t| &t.run.controller == c).collect();
            (c.clone(), deviation_band(&ts))
        })
        .collect();
    let ymax = bands
        .iter()
        .flat_map(|(_, b)| b.iter().map(|x| x.3))
        .fold(0.0, f64::max);
    let root = crate::report::png_canvas(out, SIZE);
    root.fill(&WHITE).map_err(err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Control deviation |u - ubar| (mean, band min-max)",
            ("sans-serif", 28),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_end(traces), 0.0..(ymax * 1.05).max(1e-3))
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("deviation (m/s)")
        .draw()
        .map_err(err)?;
    for (k, (name, band)) in bands.iter().enumerate() {
        let c = colour(k);
        let mut poly: Vec<(f64, f64)> = band.iter().map(|b| (b.0, b.3)).collect();
        poly.extend(band.iter().rev().map(|b| (b.0, b.2)));
        chart
            .draw_series(std::iter::once(Polygon::new(poly, c.mix(0.2).filled())))
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(
                band.iter().map(|b| (b.0, b.1)),
                c.stroke_width(2),
            ))
            .map_err(err)?
            .label(name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(err)?;
    root.present()
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(())
}

fn snapshot_panel(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    t: &Trace,
    upto: usize,
    bounds: (f64, f64, f64, f64),
) -> Result<()> {
    let (x0, x1, y0, y1) = bounds;
    let time = t.steps.get(upto).map(|s| s.time_s).unwrap_or(0.0);
    let mut chart = ChartBuilder::on(area)
        .caption(format!("t = {time:.1} s"), ("sans-serif", 22))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(40)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart.configure_mesh().disable_mesh().draw().map_err(err)?;
    let px_per_m = area.dim_in_pixel().0 as f64 / (x1 - x0);
    for (a, cfg) in t.scenario.agents.iter().enumerate() {
        let c = colour(a);
        chart
            .draw_series(LineSeries::new(
                t.steps[..=upto].iter().map(|s| {
                    let p = s.states[a].position;
                    (p.x, p.y)
                }),
                c.mix(0.6).stroke_width(1),
            ))
            .map_err(err)?;
        if let crate::scenario::Task::Goal { goal, .. } = &cfg.task {
            chart
                .draw_series(std::iter::once(Cross::new(
                    (goal.x, goal.y),
                    5,
                    c.stroke_width(2),
                )))
                .map_err(err)?;
        }
        let p = t.steps[upto].states[a].position;
        let r = (cfg.spec.radius * px_per_m).max(2.0) as i32;
        chart
            .draw_series(std::iter::once(Circle::new(
                (p.x, p.y),
                r,
                c.stroke_width(2),
            )))
            .map_err(err)?;
    }
    Ok(())
}

/// Trajectory snapshots of one bag at four times (start, thirds, end): paths so far,
/// agents as circles of their radius, goals as crosses.
pub fn trajectory_figure(t: &Trace, out: &Path) -> Result<()> {
    if t.steps.is_empty() {
        anyhow::bail!("{}: no steps to draw", t.path.display());
    }
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for s in &t.steps {
        for st in &s.states {
            x0 = x0.min(st.position.x);
            x1 = x1.max(st.position.x);
            y0 = y0.min(st.position.y);
            y1 = y1.max(st.position.y);
        }
    }
    let pad = 1.0 + 0.05 * (x1 - x0).max(y1 - y0);
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let half = ((x1 - x0).max(y1 - y0) / 2.0 + pad).max(1.0);
    let bounds = (cx - half, cx + half, cy - half, cy + half);
    let root = crate::report::png_canvas(out, (1600, 450));
    root.fill(&WHITE).map_err(err)?;
    let root = root
        .titled(
            &format!(
                "Trajectories: {} / {} / seed {}",
                t.run.scenario, t.run.controller, t.run.seed
            ),
            ("sans-serif", 26),
        )
        .map_err(err)?;
    let last = t.steps.len() - 1;
    let picks = [0, last / 3, 2 * last / 3, last];
    for (area, &k) in root.split_evenly((1, 4)).iter().zip(&picks) {
        snapshot_panel(area, t, k, bounds)?;
    }
    root.present()
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(())
}
