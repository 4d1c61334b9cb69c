//! `riskshare view BAG --out run.html`: a one-file HTML replay of a bag.
//!
//! The page is self-contained: the run's data, the script and the style sheet are inline,
//! and it loads nothing (no network, no CDN, no other file). It draws the agents as discs
//! of their radius coloured by their risk `R_i` on the risk map's colour scale
//! ([`viridis`] of `log(1 + R) / log(1 + R_max)`, `R_max` the largest risk of the run),
//! each agent's pairwise margin as a ring, its velocity, command and nominal as arrows, its
//! goal, and a line for every pair in conflict (`L_ij > 0`), split where the pair's
//! constraint is split between the two agents (`w_ij` of the line from agent `i`) and
//! coloured by each side's share. Under it, a timeline slider with a play button, and the
//! risk and shares of the selected agent (click one) with a cursor at the current step; a
//! tooltip gives the step's numbers of the agent or pair under the mouse.
//!
//! # Encoding
//! The data is one JSON object in a `<script type="application/json">` element, its
//! per-step arrays base64 typed arrays (little-endian):
//! - positions as `float32` (the page draws exactly `f32(x)` of the odometry);
//! - velocity, command and nominal as `int16` times one scale per run (`vel_q` m/s, the
//!   largest magnitude over 32767; `-32768` where an agent has no decision);
//! - risk as `uint16` of `log(1 + R) / log(1 + R_max)` times 65534 (65535: no decision);
//! - status as `uint8` (the `RiskState.status` code + 1; 0: no decision);
//! - the conflict pairs of every step: offsets (`uint32`), agent indices (`uint16`),
//!   `w_ij` of the lower index as `uint16` times 65535, `L_ij` as `float32`.
//!
//! A run of more than `max_steps` steps, or of more than `max_agent_steps` agents times
//! steps, is decimated to every `stride`-th step (and the last one), so the file stays
//! bounded: about 23 bytes per kept step and agent plus 10 bytes per pair in conflict,
//! and a third more for base64 (the default budget, 240,000 agent-steps, keeps 100
//! agents over 2,000 steps, or 1,000 agents over 240 of their steps).

use super::riskmap::viridis;
use crate::bag::{Trace, read_trace};
use crate::model::{Task, Vec2};
use anyhow::{Context, Result, bail};
use serde_json::json;
use std::path::{Path, PathBuf};

/// The page's style sheet.
const CSS: &str = include_str!("view/view.css");
/// The page's script (no dependencies).
const JS: &str = include_str!("view/view.js");

/// `riskshare view BAG --out run.html`: a self-contained HTML replay of a bag.
#[derive(clap::Args, Debug, Clone)]
pub struct ViewArgs {
    /// The bag (.mcap) to replay.
    pub bag: PathBuf,
    /// The HTML file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Keep at most this many steps (longer runs keep every k-th step and the last).
    #[arg(long, default_value_t = ViewOptions::default().max_steps)]
    pub max_steps: usize,
    /// Keep at most this many agent-steps (agents times kept steps): bounds the file of
    /// a large crowd (about 31 bytes each, plus the pairs in conflict).
    #[arg(long, default_value_t = ViewOptions::default().max_agent_steps)]
    pub max_agent_steps: usize,
}

/// How a view is built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ViewOptions {
    /// Steps kept at most (at least 2): a longer run is decimated.
    pub max_steps: usize,
    /// Agent-steps kept at most: a run of `N` agents keeps at most
    /// `max(2, max_agent_steps / N)` steps.
    pub max_agent_steps: usize,
}

impl Default for ViewOptions {
    fn default() -> Self {
        ViewOptions {
            max_steps: 2000,
            max_agent_steps: 240_000,
        }
    }
}

impl ViewOptions {
    /// The steps a run of `agents` agents keeps at most.
    pub fn step_limit(&self, agents: usize) -> usize {
        self.max_steps
            .min((self.max_agent_steps / agents.max(1)).max(2))
    }
}

/// Runs `riskshare view`: reads the bag and writes the page.
pub fn cli_view(args: &ViewArgs) -> Result<()> {
    if args.max_steps < 2 {
        return Err(crate::cli::bad(format!(
            "--max-steps must be at least 2, got {}",
            args.max_steps
        )));
    }
    if args.max_agent_steps == 0 {
        return Err(crate::cli::bad(
            "--max-agent-steps must be at least 1, got 0",
        ));
    }
    let trace = read_trace(&args.bag)?;
    if let Some(why) = &trace.truncated {
        eprintln!("riskshare: warning: {why}; the view shows the steps before the cut");
    }
    let bytes = write_view(
        &trace,
        &ViewOptions {
            max_steps: args.max_steps,
            max_agent_steps: args.max_agent_steps,
        },
        &args.out,
    )?;
    eprintln!(
        "riskshare: {}: {} agents, {} steps, {:.2} MB",
        args.out.display(),
        trace.names.len(),
        trace.steps.len(),
        bytes as f64 / 1e6
    );
    Ok(())
}

/// Writes the page of `trace` to `out`; returns its size in bytes.
pub fn write_view(trace: &Trace, opts: &ViewOptions, out: &Path) -> Result<usize> {
    let html = view_html(trace, opts)?;
    std::fs::write(out, &html).with_context(|| format!("writing {}", out.display()))?;
    Ok(html.len())
}

/// The step indices a view keeps: all of them up to `max_steps`, else every `stride`-th
/// and the last one.
pub fn kept_steps(len: usize, max_steps: usize) -> (Vec<usize>, usize) {
    if len <= max_steps {
        return ((0..len).collect(), 1);
    }
    let stride = (len - 1).div_ceil(max_steps.max(2) - 1);
    let mut keep: Vec<usize> = (0..len).step_by(stride).collect();
    if keep.last() != Some(&(len - 1)) {
        keep.push(len - 1);
    }
    (keep, stride)
}

/// Standard base64 (RFC 4648, with padding).
pub fn base64(bytes: &[u8]) -> String {
    use base64::Engine as _;
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

/// Text safe inside an HTML element.
fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The pairs in conflict at step `k` of `trace`, by the markers' rule
/// ([`crate::markers::conflicts`]): every pair that one of its two agents' recorded
/// decisions lists as a neighbour and whose loss `L_ij`, evaluated on the recorded state
/// with the method that decision names, is positive. Ordered by `(i, j)`.
pub fn conflict_pairs(trace: &Trace, k: usize) -> Vec<crate::markers::Conflict> {
    let step = &trace.steps[k];
    let views = crate::markers::decided_views(&step.states, &step.decisions, &step.decided);
    use crate::model::Mission as _;
    let n = trace.scenario.agent_count();
    crate::markers::conflicts(
        &views,
        |i| (i < n).then(|| trace.scenario.spec(i)),
        &trace.scenario.method,
    )
}

/// The whole page of `trace`.
pub fn view_html(trace: &Trace, opts: &ViewOptions) -> Result<String> {
    if trace.steps.is_empty() {
        bail!("{}: no steps to show", trace.path.display());
    }
    if opts.max_steps < 2 {
        bail!("--max-steps must be at least 2, got {}", opts.max_steps);
    }
    let n = trace.names.len();
    if n > usize::from(u16::MAX) {
        bail!(
            "{}: {n} agents; the view holds at most 65535",
            trace.path.display()
        );
    }
    let (keep, stride) = kept_steps(trace.steps.len(), opts.step_limit(n));
    let kk = keep.len();

    let mut risk_max: f64 = 0.0;
    let mut vmax: f64 = 0.0;
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &k in &keep {
        let s = &trace.steps[k];
        for st in &s.states {
            x0 = x0.min(st.position.x);
            x1 = x1.max(st.position.x);
            y0 = y0.min(st.position.y);
            y1 = y1.max(st.position.y);
            vmax = vmax.max(st.velocity.x.abs()).max(st.velocity.y.abs());
        }
        for d in &s.decisions {
            if d.risk.is_finite() {
                risk_max = risk_max.max(d.risk);
            }
            for u in [d.command, d.nominal] {
                vmax = vmax.max(u.x.abs()).max(u.y.abs());
            }
        }
    }
    let mut goals = Vec::with_capacity(n);
    for a in &trace.scenario.agents {
        match a.task {
            Task::Goal { goal, .. } => {
                x0 = x0.min(goal.x);
                x1 = x1.max(goal.x);
                y0 = y0.min(goal.y);
                y1 = y1.max(goal.y);
                goals.push(json!([goal.x, goal.y]));
            }
            Task::Lane { .. } => goals.push(serde_json::Value::Null),
        }
    }
    let rmax_radius = trace
        .scenario
        .agents
        .iter()
        .map(|a| a.spec.radius)
        .fold(0.0, f64::max);
    let pad = 2.0 * rmax_radius + 0.5;
    let extent = [x0 - pad, x1 + pad, y0 - pad, y1 + pad];
    if !extent.iter().all(|v| v.is_finite()) || !vmax.is_finite() {
        bail!(
            "{}: non-finite positions or velocities",
            trace.path.display()
        );
    }
    let vel_q = if vmax > 0.0 { vmax / 32767.0 } else { 1.0 };
    let log_rmax = risk_max.ln_1p();

    let mut pos = Vec::with_capacity(kk * n * 8);
    let mut vel = Vec::with_capacity(kk * n * 4);
    let mut cmd = Vec::with_capacity(kk * n * 4);
    let mut nom = Vec::with_capacity(kk * n * 4);
    let mut risk = Vec::with_capacity(kk * n * 2);
    let mut status = Vec::with_capacity(kk * n);
    let mut pair_off: Vec<u8> = Vec::with_capacity((kk + 1) * 4);
    let (mut pi, mut pj, mut pw, mut pl) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let q16 = |v: f64| ((v / vel_q).round().clamp(-32767.0, 32767.0) as i16).to_le_bytes();
    let none16 = i16::MIN.to_le_bytes();
    let mut pairs_total: u32 = 0;
    let mut stamps = Vec::with_capacity(kk);
    let mut step_index = Vec::with_capacity(kk);
    for &k in &keep {
        let s = &trace.steps[k];
        stamps.push(s.stamp_nanos);
        step_index.push(s.step);
        let mut dec: Vec<Option<&crate::model::Decision>> = vec![None; n];
        for (d, &a) in s.decisions.iter().zip(&s.decided) {
            if a < n {
                dec[a] = Some(d);
            }
        }
        for (st, d) in s.states.iter().zip(&dec) {
            pos.extend_from_slice(&(st.position.x as f32).to_le_bytes());
            pos.extend_from_slice(&(st.position.y as f32).to_le_bytes());
            vel.extend_from_slice(&q16(st.velocity.x));
            vel.extend_from_slice(&q16(st.velocity.y));
            let push = |out: &mut Vec<u8>, u: Option<Vec2>| match u {
                Some(u) => {
                    out.extend_from_slice(&q16(u.x));
                    out.extend_from_slice(&q16(u.y));
                }
                None => {
                    out.extend_from_slice(&none16);
                    out.extend_from_slice(&none16);
                }
            };
            push(&mut cmd, d.map(|d| d.command));
            push(&mut nom, d.map(|d| d.nominal));
            let r = match d {
                Some(d) if d.risk.is_finite() && log_rmax > 0.0 => {
                    ((d.risk.max(0.0).ln_1p() / log_rmax) * 65534.0).round() as u16
                }
                Some(d) if d.risk.is_finite() => 0,
                _ => u16::MAX,
            };
            risk.extend_from_slice(&r.to_le_bytes());
            status.push(d.map_or(0, |d| d.status.code() + 1));
        }
        pair_off.extend_from_slice(&pairs_total.to_le_bytes());
        for p in conflict_pairs(trace, k) {
            pi.extend_from_slice(&(p.i as u16).to_le_bytes());
            pj.extend_from_slice(&(p.j as u16).to_le_bytes());
            let w = (p.share.clamp(0.0, 1.0) * 65535.0).round() as u16;
            pw.extend_from_slice(&w.to_le_bytes());
            pl.extend_from_slice(&(p.loss as f32).to_le_bytes());
            pairs_total += 1;
        }
    }
    pair_off.extend_from_slice(&pairs_total.to_le_bytes());

    // The risk map's colour scale: viridis is linear between its anchors at k / 8, which
    // the page interpolates as `viridis` does.
    let mut lut = Vec::with_capacity(9 * 3);
    for k in 0..9 {
        let c = viridis(k as f64 / 8.0);
        lut.extend_from_slice(&[c.0, c.1, c.2]);
    }
    let lanes: Vec<Vec<[f64; 2]>> = trace
        .scenario
        .lanes
        .iter()
        .map(|l| l.points.iter().map(|p| [p.x, p.y]).collect())
        .collect();
    // The rule the agents used (a run's --allocation is in its RiskStates, not its scenario).
    let allocation = trace
        .steps
        .iter()
        .flat_map(|s| &s.decisions)
        .find_map(|d| d.method)
        .unwrap_or(trace.scenario.method)
        .allocation;
    let allocation = format!("{allocation:?}").to_lowercase();
    let title = format!(
        "{} / {} / seed {}",
        trace.run.scenario, trace.run.controller, trace.run.seed
    );
    let data = json!({
        "format": 1,
        "title": title,
        "bag": trace.path.file_name().map(|f| f.to_string_lossy().to_string()),
        "names": trace.names,
        "radius": trace.scenario.agents.iter().map(|a| a.spec.radius).collect::<Vec<_>>(),
        "accel": trace
            .scenario
            .agents
            .iter()
            .map(|a| matches!(a.spec.dynamics, crate::model::Dynamics::Double { .. }))
            .collect::<Vec<_>>(),
        "goals": goals,
        "lanes": lanes,
        "dt": trace.scenario.dt,
        "recorded_steps": trace.steps.len(),
        "stride": stride,
        "step_index": step_index,
        "stamps_ns": stamps,
        "extent": extent,
        "risk_max": risk_max,
        "vel_q": vel_q,
        "c": trace.scenario.method.c,
        "allocation": allocation,
        "truncated": trace.truncated,
        "lut": base64(&lut),
        "pos": base64(&pos),
        "vel": base64(&vel),
        "cmd": base64(&cmd),
        "nom": base64(&nom),
        "risk": base64(&risk),
        "status": base64(&status),
        "pair_off": base64(&pair_off),
        "pair_i": base64(&pi),
        "pair_j": base64(&pj),
        "pair_w": base64(&pw),
        "pair_l": base64(&pl),
    });
    // Inside <script>, "</" would end the element early: JSON allows "<\/" for it.
    let data = serde_json::to_string(&data)?.replace("</", "<\\/");
    let mut html = String::with_capacity(data.len() + JS.len() + CSS.len() + 2048);
    html.push_str("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n");
    // Nothing may be fetched: no network, no other file (inline script and style only).
    html.push_str(
        "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; \
         script-src 'unsafe-inline'; style-src 'unsafe-inline'; img-src data:\">\n",
    );
    html.push_str(&format!(
        "<title>riskshare view: {}</title>\n<style>\n{CSS}</style>\n</head>\n<body>\n",
        html_escape(&title)
    ));
    html.push_str(
        "<div id=\"app\"><header><h1 id=\"title\"></h1><div id=\"info\"></div></header>\n\
         <div id=\"stage\"><canvas id=\"scene\"></canvas><div id=\"tip\" hidden></div></div>\n\
         <div id=\"controls\"><button id=\"play\" type=\"button\">Play</button>\
         <input id=\"slider\" type=\"range\" min=\"0\" value=\"0\" step=\"1\">\
         <span id=\"clock\"></span><label>speed <select id=\"speed\">\
         <option value=\"0.25\">0.25x</option><option value=\"1\" selected>1x</option>\
         <option value=\"4\">4x</option><option value=\"16\">16x</option></select></label>\
         <label><input id=\"rings\" type=\"checkbox\" checked> margins</label></div>\n\
         <div id=\"legend\"></div>\n<canvas id=\"plots\"></canvas>\n</div>\n",
    );
    html.push_str("<script type=\"application/json\" id=\"riskshare-data\">");
    html.push_str(&data);
    html.push_str("</script>\n<script>\n");
    html.push_str(JS);
    html.push_str("</script>\n</body>\n</html>\n");
    Ok(html)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc_4648_test_vectors() {
        for (plain, coded) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(plain.as_bytes()), coded, "{plain:?}");
        }
        assert_eq!(base64(&[0xff, 0xfe, 0xfd]), "//79");
    }

    #[test]
    fn long_runs_keep_every_stride_th_step_and_the_last() {
        assert_eq!(kept_steps(5, 10), (vec![0, 1, 2, 3, 4], 1));
        let (keep, stride) = kept_steps(4001, 1200);
        assert_eq!(stride, 4);
        assert!(keep.len() <= 1200, "{}", keep.len());
        assert_eq!(keep[0], 0);
        assert_eq!(*keep.last().unwrap(), 4000);
        let (keep, stride) = kept_steps(10, 4);
        assert_eq!((keep, stride), (vec![0, 3, 6, 9], 3));
        let (keep, _) = kept_steps(11, 4);
        assert_eq!(keep, vec![0, 4, 8, 10]);
    }

    #[test]
    fn large_crowds_keep_fewer_steps() {
        let o = ViewOptions::default();
        assert_eq!(o.step_limit(24), 2000);
        assert_eq!(o.step_limit(100), 2000);
        assert_eq!(o.step_limit(1000), 240);
        assert_eq!(o.step_limit(1_000_000), 2);
    }

    #[test]
    fn html_escape_leaves_no_markup() {
        assert_eq!(
            html_escape("<a href=\"x\">&"),
            "&lt;a href=&quot;x&quot;&gt;&amp;"
        );
    }
}
