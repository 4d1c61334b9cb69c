//! The CBF-inspired risk map (the paper's Sec. III-B figure): at every grid point a
//! static point agent (zero velocity, no noise) and the aggregated risk there from all
//! agents, [`crate::risk::point_risk`], drawn as a heat map from dark blue to yellow,
//! with the agents as circles of their radius, velocity lines, and the collision zones
//! (grid points where `h < 0` towards some agent) tinted red.

use crate::model::{AgentObs, MethodParams, Vec2};
use crate::risk::point_risk;
use anyhow::{Context, Result};
use plotters::coord::ReverseCoordTranslate;
use plotters::prelude::*;
use std::path::Path;

/// The rectangle of the plane a map covers (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Extent {
    /// Left.
    pub x_min: f64,
    /// Right.
    pub x_max: f64,
    /// Bottom.
    pub y_min: f64,
    /// Top.
    pub y_max: f64,
}

impl Extent {
    /// Checks the extent is finite and not empty.
    pub fn validate(&self) -> Result<(), String> {
        let all = [self.x_min, self.x_max, self.y_min, self.y_max];
        if !all.iter().all(|v| v.is_finite()) {
            return Err("extent must be finite".into());
        }
        if !(self.x_max > self.x_min && self.y_max > self.y_min) {
            return Err(format!(
                "extent must have x_max > x_min and y_max > y_min, got {self:?}"
            ));
        }
        Ok(())
    }

    /// A square extent around every agent with room for their discs and velocity lines.
    pub fn around(agents: &[AgentObs], velocity_scale_s: f64) -> Extent {
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for a in agents {
            for p in [a.position, a.position + a.velocity * velocity_scale_s] {
                x0 = x0.min(p.x - 3.0 * a.spec.radius);
                x1 = x1.max(p.x + 3.0 * a.spec.radius);
                y0 = y0.min(p.y - 3.0 * a.spec.radius);
                y1 = y1.max(p.y + 3.0 * a.spec.radius);
            }
        }
        if agents.is_empty() {
            (x0, x1, y0, y1) = (-1.0, 1.0, -1.0, 1.0);
        }
        let half = ((x1 - x0).max(y1 - y0) / 2.0) * 1.15 + 0.5;
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        Extent {
            x_min: cx - half,
            x_max: cx + half,
            y_min: cy - half,
            y_max: cy + half,
        }
    }
}

/// The probe: the static point agent placed at every grid point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Probe {
    /// Its radius (m): the collision zone of agent `j` is `|p - x_j| < radius + rho_j`.
    pub radius: f64,
    /// Its CBF gain (1/s); a pair uses `min(gamma, gamma_j)`.
    pub gamma: f64,
}

impl Probe {
    /// Sensible defaults for a set of agents: the smallest radius present (a probe the
    /// size of the smallest agent) and the largest gain (so that each agent's own gain
    /// shapes its risk).
    pub fn default_for(agents: &[AgentObs]) -> Probe {
        let radius = agents
            .iter()
            .map(|a| a.spec.radius)
            .fold(f64::INFINITY, f64::min);
        let gamma = agents.iter().map(|a| a.spec.gamma).fold(0.0, f64::max);
        Probe {
            radius: if radius.is_finite() { radius } else { 0.1 },
            gamma: if gamma > 0.0 { gamma } else { 1.0 },
        }
    }
}

/// The risk at every grid point.
#[derive(Clone, Debug, PartialEq)]
pub struct RiskGrid {
    /// The area covered.
    pub extent: Extent,
    /// Cells per side (x and y).
    pub resolution: usize,
    /// Risk of cell `(ix, iy)` at `iy * resolution + ix`; `iy = 0` is the bottom row.
    pub risk: Vec<f64>,
    /// Whether the cell centre is inside some agent's collision zone (`h < 0`).
    pub collision: Vec<bool>,
}

impl RiskGrid {
    /// The centre of cell `(ix, iy)`.
    pub fn centre(&self, ix: usize, iy: usize) -> Vec2 {
        let e = &self.extent;
        let n = self.resolution as f64;
        Vec2::new(
            e.x_min + (ix as f64 + 0.5) * (e.x_max - e.x_min) / n,
            e.y_min + (iy as f64 + 0.5) * (e.y_max - e.y_min) / n,
        )
    }

    /// Evaluates the map: `resolution^2` calls of [`point_risk`].
    pub fn compute(
        agents: &[AgentObs],
        params: &MethodParams,
        probe: Probe,
        extent: Extent,
        resolution: usize,
    ) -> RiskGrid {
        let mut grid = RiskGrid {
            extent,
            resolution,
            risk: Vec::with_capacity(resolution * resolution),
            collision: Vec::with_capacity(resolution * resolution),
        };
        for iy in 0..resolution {
            for ix in 0..resolution {
                let p = grid.centre(ix, iy);
                grid.risk
                    .push(point_risk(p, probe.radius, probe.gamma, agents, params));
                grid.collision.push(agents.iter().any(|a| {
                    let r = probe.radius + a.spec.radius;
                    (p - a.position).norm_squared() < r * r
                }));
            }
        }
        grid
    }

    /// The largest finite risk on the grid (0 if none).
    pub fn max_risk(&self) -> f64 {
        self.risk
            .iter()
            .copied()
            .filter(|v| v.is_finite())
            .fold(0.0, f64::max)
    }
}

/// Viridis-like colour of `v` in [0, 1]: dark blue (0) through teal and green to yellow
/// (1); the scale of [`crate::markers::viridis_rgb`], which the markers share.
pub fn viridis(v: f64) -> RGBColor {
    let [r, g, b] = crate::markers::viridis_rgb(v);
    RGBColor(r, g, b)
}

/// How the map is drawn.
#[derive(Clone, Debug, PartialEq)]
pub struct MapStyle {
    /// Plot area width (pixels); the height follows the extent's aspect ratio.
    pub width_px: u32,
    /// Length of the velocity lines: the distance covered in this time (s).
    pub velocity_scale_s: f64,
    /// Caption.
    pub title: String,
    /// Agent labels (drawn beside each circle), if any.
    pub labels: Vec<String>,
}

/// Draws a computed grid with its agents to a PNG.
pub fn render(grid: &RiskGrid, agents: &[AgentObs], style: &MapStyle, out: &Path) -> Result<()> {
    let e = grid.extent;
    let aspect = (e.y_max - e.y_min) / (e.x_max - e.x_min);
    let plot_w = style.width_px.max(100);
    let plot_h = ((plot_w as f64 * aspect).round() as u32).clamp(100, 4 * plot_w);
    let (left, right, top, bottom) = (70u32, 150u32, 50u32, 50u32);
    let size = (plot_w + left + right, plot_h + top + bottom);
    let err = |e| anyhow::anyhow!("drawing {}: {e:?}", out.display());
    let root = crate::report::png_canvas(out, size);
    root.fill(&WHITE).map_err(err)?;
    let (main, bar) = root.split_horizontally(plot_w + left + 20);
    let mut chart = ChartBuilder::on(&main)
        .caption(&style.title, ("sans-serif", 24))
        .margin_top(10)
        .margin_right(10)
        .x_label_area_size(bottom - 10)
        .y_label_area_size(left - 10)
        .build_cartesian_2d(e.x_min..e.x_max, e.y_min..e.y_max)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .draw()
        .map_err(err)?;
    let norm = grid.max_risk().ln_1p().max(f64::MIN_POSITIVE);
    let n = grid.resolution;
    {
        let area = chart.plotting_area();
        let (xr, yr) = area.get_pixel_range();
        let coord = chart.as_coord_spec();
        let w = (e.x_max - e.x_min) / n as f64;
        let h = (e.y_max - e.y_min) / n as f64;
        for py in yr.clone() {
            for px in xr.clone() {
                let Some((x, y)) = coord.reverse_translate((px, py)) else {
                    continue;
                };
                let ix = (((x - e.x_min) / w).floor().max(0.0) as usize).min(n - 1);
                let iy = (((y - e.y_min) / h).floor().max(0.0) as usize).min(n - 1);
                let k = iy * n + ix;
                let mut c = viridis(grid.risk[k].ln_1p() / norm);
                if grid.collision[k] {
                    // Tint towards red: the point agent would already overlap an agent.
                    c = RGBColor(
                        ((c.0 as u16 + 3 * 230) / 4) as u8,
                        ((c.1 as u16 + 3 * 40) / 4) as u8,
                        ((c.2 as u16 + 3 * 40) / 4) as u8,
                    );
                }
                // Absolute pixel coordinates: `root` starts at the image origin.
                root.draw_pixel((px, py), &c).map_err(err)?;
            }
        }
    }
    let px_per_m = plot_w as f64 / (e.x_max - e.x_min);
    for (k, a) in agents.iter().enumerate() {
        let p = (a.position.x, a.position.y);
        let r = (a.spec.radius * px_per_m).max(2.0) as i32;
        chart
            .draw_series(std::iter::once(Circle::new(p, r, WHITE.stroke_width(2))))
            .map_err(err)?;
        let tip = a.position + a.velocity * style.velocity_scale_s;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![p, (tip.x, tip.y)],
                WHITE.stroke_width(3),
            )))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(Circle::new(
                (tip.x, tip.y),
                3,
                WHITE.filled(),
            )))
            .map_err(err)?;
        if let Some(label) = style.labels.get(k) {
            chart
                .draw_series(std::iter::once(Text::new(
                    label.clone(),
                    (a.position.x + a.spec.radius, a.position.y + a.spec.radius),
                    ("sans-serif", 18).into_font().color(&WHITE),
                )))
                .map_err(err)?;
        }
    }
    // Colour bar: log(1 + R) from 0 to the maximum.
    let bar = bar.margin(top as i32, bottom as i32, 10, 10);
    let (bw, bh) = bar.dim_in_pixel();
    let bh = bh.max(1);
    for y in 0..bh {
        let v = 1.0 - y as f64 / bh as f64;
        for x in 0..20.min(bw) {
            bar.draw_pixel((x as i32, y as i32), &viridis(v))
                .map_err(err)?;
        }
    }
    let font = ("sans-serif", 15).into_font();
    let max = grid.max_risk();
    bar.draw(&Text::new(format!("R={max:.3e}"), (24, 0), font.clone()))
        .map_err(err)?;
    bar.draw(&Text::new("R=0", (24, bh as i32 - 15), font.clone()))
        .map_err(err)?;
    bar.draw(&Text::new("log(1+R)", (24, bh as i32 / 2), font))
        .map_err(err)?;
    root.present()
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{AgentSpec, Allocation, Mat2};

    fn agent(id: usize, x: f64, y: f64, vx: f64) -> AgentObs {
        AgentObs {
            id,
            position: Vec2::new(x, y),
            velocity: Vec2::new(vx, 0.0),
            spec: AgentSpec {
                radius: 0.5,
                gamma: 1.0,
                u_max: 1.0,
                noise_mean: Vec2::zeros(),
                noise_cov: Mat2::identity() * 1e-3,
                dynamics: Default::default(),
            },
        }
    }

    #[test]
    fn risk_is_highest_near_agents_and_ahead_of_a_moving_one() {
        let params = MethodParams::new(0.95, 0.0, Allocation::Gated).expect("params");
        let agents = vec![agent(0, 0.0, 0.0, 1.0)];
        let extent = Extent {
            x_min: -4.0,
            x_max: 4.0,
            y_min: -4.0,
            y_max: 4.0,
        };
        let probe = Probe {
            radius: 0.5,
            gamma: 1.0,
        };
        let g = RiskGrid::compute(&agents, &params, probe, extent, 80);
        let at = |x: f64, y: f64| {
            let ix = ((x + 4.0) / 0.1) as usize;
            let iy = ((y + 4.0) / 0.1) as usize;
            g.risk[iy * 80 + ix]
        };
        assert!(
            at(1.2, 0.05) > at(-1.2, 0.05),
            "ahead of the motion is riskier"
        );
        assert!(at(1.2, 0.05) > at(3.9, 3.9));
        let inside = g.collision.iter().filter(|&&c| c).count();
        // Collision disc radius 1 m: area pi m^2 of 64 m^2 on 6400 cells.
        let expected = std::f64::consts::PI / 64.0 * 6400.0;
        assert!(
            (inside as f64 - expected).abs() < 0.05 * expected,
            "{inside}"
        );
    }

    #[test]
    fn viridis_runs_from_dark_blue_to_yellow() {
        let lo = viridis(0.0);
        let hi = viridis(1.0);
        assert!(lo.2 > lo.1 && lo.0 < 100, "{lo:?}");
        assert!(hi.0 > 200 && hi.1 > 200 && hi.2 < 60, "{hi:?}");
        assert_eq!(viridis(f64::NAN), hi);
    }

    #[test]
    fn empty_or_inverted_extents_are_rejected() {
        let e = Extent {
            x_min: 1.0,
            x_max: 1.0,
            y_min: 0.0,
            y_max: 2.0,
        };
        assert!(e.validate().is_err());
        let e = Extent {
            x_min: 0.0,
            x_max: f64::INFINITY,
            y_min: 0.0,
            y_max: 2.0,
        };
        assert!(e.validate().is_err());
    }
}
