//! The scene of one step as `visualization_msgs/MarkerArray` for RViz and Foxglove: the
//! one implementation behind the simulator's `/riskshare/markers`, the in-process
//! runner's bags and `riskshare markers`.
//!
//! Pure: the agents' states and decisions (their `RiskState`s) of one stamp in, a
//! [`MarkerArray`] out, nothing else read. Every marker is in frame [`FRAME`] (`map`),
//! stamped with the step's stamp, and has a stable identity: one namespace per kind,
//! id = the agent's scenario index, so a viewer replaces each marker from step to step
//! instead of piling them up. Per agent:
//!
//! | namespace | type | what |
//! | --- | --- | --- |
//! | `agents` | `CYLINDER` | the agent's safety radius `rho_i`, coloured by its risk `R_i` (the risk map's scale, [`risk_colour`]; grey without a decision) |
//! | `margins` | `LINE_STRIP` | a ring of radius `rho_i + min_j rho_j`: where the barrier `h_ij = 0` lies for the smallest neighbour (no other centre may enter it) |
//! | `velocity` | `ARROW` | the velocity over [`ARROW_TIME_S`] |
//! | `nominal` | `ARROW` | the nominal command `ubar_i` (an acceleration for a double integrator) |
//! | `command` | `ARROW` | the applied command `u_i` |
//! | `goals` | `SPHERE` | the goal (the lane's end for a lane task) |
//! | `labels` | `TEXT_VIEW_FACING` | the name and `R_i` |
//!
//! and one `LINE_LIST` (namespace `conflicts`, id 0) with a segment per pair in conflict
//! (`L_ij > 0`), each end coloured by that agent's share of the pair's constraint
//! ([`share_colour`]: blue 0, white 1/2, red 1). The poses of `agents`, `margins`, the
//! three arrows and `labels` are the agent's position (z = 0, the label above it);
//! points are relative to the pose. An agent that has left the scene gets `DELETE` for
//! each of its markers; a kind with nothing to show (no decision: no nominal or
//! command; no goal; no pair in conflict) is deleted likewise. In a riskshare run no
//! agent ever leaves the world (arrived agents stay, parked), so `DELETE` of whole
//! agents is only reached through [`AgentView::Left`].
//!
//! Cost (`benches/markers.rs`; on this 2-core machine with nothing else running,
//! criterion medians beside `world_step/risk/100` at 28.4 us): building the 701
//! markers of a 100-agent crowd step into the array of the step before takes 7.8 to
//! 8.3 us, 27-29% of a world step, and serializing them for a bag
//! ([`crate::bag::cdr::encode_marker_array_into`]) brings it to 62 us (126 us
//! through serde). The target, under 5% of a step (1.4 us), is out of reach
//! for markers one per agent and kind: writing nothing but the stamp and the position
//! of each of the 701 markers (`markers_floor/100`) already takes 1.84 us, 6.5% of a
//! step, since every marker is 448 bytes of its own. Removing the libm `round` calls,
//! rewriting arrows in place and keeping the labels' names were tried and changed the
//! build's time by less than the noise (7.2 us before and after), so they are not here.

use crate::model::{AgentSpec, Decision, MethodParams, Mission, Task, Vec2};
use crate::msgs::{ColorRGBA, Header, Marker, MarkerArray, Point, Pose, Time, Vector3};
use crate::risk::{pair_inputs_of, pair_scalars};
use crate::world::AgentState;
use std::fmt::Write as _;

/// The frame of every marker.
pub const FRAME: &str = "map";
/// The velocity and command arrows show this many seconds of travel.
pub const ARROW_TIME_S: f64 = 1.0;
/// The risk at which the colour scale reaches its top (yellow), m^2/s: the scale is
/// `ln(1 + R) / ln(1 + RISK_FULL_SCALE)`, as the risk map's with a fixed top, so that a
/// colour means the same risk at every step.
pub const RISK_FULL_SCALE: f64 = 2.0;
/// Height of the agents' cylinders (m).
pub const AGENT_HEIGHT: f64 = 0.1;
/// Height of a label's anchor above the ground (m).
pub const LABEL_Z: f64 = 0.5;
/// Segments of a margin ring.
pub const RING_SEGMENTS: usize = 24;

/// The kinds of per-agent markers, in the order they appear for each agent.
pub const AGENT_KINDS: [&str; 7] = [
    "agents", "margins", "velocity", "nominal", "command", "goals", "labels",
];
/// The namespace of the conflict lines.
pub const CONFLICTS: &str = "conflicts";

const AGENTS: usize = 0;
const MARGINS: usize = 1;
const VELOCITY: usize = 2;
const NOMINAL: usize = 3;
const COMMAND: usize = 4;
const GOALS: usize = 5;
const LABELS: usize = 6;

/// What the scene shows of one agent at a step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum AgentView<'a> {
    /// In the world, with its state and (if one answers the step) its decision.
    Present {
        /// Its true state.
        state: AgentState,
        /// Its decision of the step: the risk, shares and nominal its `RiskState`
        /// names, with the command applied.
        decision: Option<&'a Decision>,
    },
    /// Gone from the scene: each of its markers is deleted.
    Left,
}

/// The views of a step's record: `states[k]` with `decisions[k]` when there is one
/// decision per agent, with none when `decisions` is empty (the terminal record).
pub fn record_views<'a>(states: &[AgentState], decisions: &'a [Decision]) -> Vec<AgentView<'a>> {
    states
        .iter()
        .enumerate()
        .map(|(k, s)| AgentView::Present {
            state: *s,
            decision: if decisions.len() == states.len() {
                decisions.get(k)
            } else {
                None
            },
        })
        .collect()
}

/// The views of a recorded step whose decisions belong to the agents `decided` (a live
/// recording may lack some).
pub fn decided_views<'a>(
    states: &[AgentState],
    decisions: &'a [Decision],
    decided: &[usize],
) -> Vec<AgentView<'a>> {
    let mut views: Vec<AgentView<'a>> = states
        .iter()
        .map(|s| AgentView::Present {
            state: *s,
            decision: None,
        })
        .collect();
    for (d, &k) in decisions.iter().zip(decided) {
        if let Some(AgentView::Present { decision, .. }) = views.get_mut(k) {
            *decision = Some(d);
        }
    }
    views
}

/// Viridis-like colour of `v` in [0, 1] as RGB bytes: dark blue (0) through teal and
/// green to yellow (1); the risk map's scale.
pub fn viridis_rgb(v: f64) -> [u8; 3] {
    // Anchor colours of the viridis map at 0, 1/8, ..., 1.
    const A: [[f64; 3]; 9] = [
        [68.0, 1.0, 84.0],
        [71.0, 44.0, 122.0],
        [59.0, 81.0, 139.0],
        [44.0, 113.0, 142.0],
        [33.0, 144.0, 141.0],
        [39.0, 173.0, 129.0],
        [92.0, 200.0, 99.0],
        [170.0, 220.0, 50.0],
        [253.0, 231.0, 37.0],
    ];
    let v = if v.is_finite() {
        v.clamp(0.0, 1.0)
    } else {
        1.0
    };
    let x = v * (A.len() - 1) as f64;
    let k = (x.floor() as usize).min(A.len() - 2);
    let f = x - k as f64;
    let mix = |c: usize| (A[k][c] + (A[k + 1][c] - A[k][c]) * f).round() as u8;
    [mix(0), mix(1), mix(2)]
}

/// The colour of risk `risk` (m^2/s): [`viridis_rgb`] of `ln(1 + R) / ln(1 + `
/// [`RISK_FULL_SCALE`]`)`, opaque.
pub fn risk_colour(risk: f64) -> ColorRGBA {
    let v = risk.max(0.0).ln_1p() / RISK_FULL_SCALE.ln_1p();
    let [r, g, b] = viridis_rgb(v);
    ColorRGBA {
        r: f32::from(r) / 255.0,
        g: f32::from(g) / 255.0,
        b: f32::from(b) / 255.0,
        a: 1.0,
    }
}

/// The colour of a share `w` in [0, 1]: blue at 0 (the other agent takes the whole
/// constraint), white at 1/2, red at 1 (this agent takes all of it).
pub fn share_colour(w: f64) -> ColorRGBA {
    let w = if w.is_finite() {
        w.clamp(0.0, 1.0)
    } else {
        0.5
    };
    let (lo, hi) = ([0.15f64, 0.35, 1.0], [1.0f64, 0.2, 0.15]);
    let mix = |c: usize| {
        if w < 0.5 {
            lo[c] + (1.0 - lo[c]) * (w / 0.5)
        } else {
            1.0 + (hi[c] - 1.0) * ((w - 0.5) / 0.5)
        }
    };
    ColorRGBA {
        r: mix(0) as f32,
        g: mix(1) as f32,
        b: mix(2) as f32,
        a: 1.0,
    }
}

/// An RGBA colour (components in 0..1).
const fn rgba(r: f32, g: f32, b: f32, a: f32) -> ColorRGBA {
    ColorRGBA { r, g, b, a }
}

const GREY: ColorRGBA = rgba(0.6, 0.6, 0.6, 1.0);
const RING: ColorRGBA = rgba(1.0, 1.0, 1.0, 0.6);
const WHITE: ColorRGBA = rgba(1.0, 1.0, 1.0, 1.0);
const NOMINAL_COLOUR: ColorRGBA = rgba(0.55, 0.7, 1.0, 1.0);
const COMMAND_COLOUR: ColorRGBA = rgba(0.2, 0.9, 0.3, 1.0);
const GOAL_COLOUR: ColorRGBA = rgba(0.9, 0.9, 0.9, 0.5);

/// Shaft diameter, head diameter and head length of the arrows (m).
const ARROW_SCALE: Vector3 = Vector3 {
    x: 0.05,
    y: 0.12,
    z: 0.12,
};
/// Height of the arrows and conflict lines above the ground (m): over the cylinders.
const LINE_Z: f64 = AGENT_HEIGHT * 0.6;

/// The fixed part of a scene: who the agents are (names, specifications, goals) and
/// the method whose loss decides which pairs are in conflict when a decision names
/// none.
#[derive(Clone, Debug, PartialEq)]
pub struct MarkerScene {
    names: Vec<String>,
    specs: Vec<AgentSpec>,
    goals: Vec<Option<Vec2>>,
    ring_radius: Vec<f64>,
    fallback: MethodParams,
}

impl MarkerScene {
    /// The scene of agents `names` (scenario order) with specifications `specs` and
    /// goals `goals`; `fallback` is the method whose `alpha` and `c` evaluate `L_ij` for
    /// a decision that names no method (ORCA, a lost `RiskState`).
    pub fn new(
        names: Vec<String>,
        specs: Vec<AgentSpec>,
        goals: Vec<Option<Vec2>>,
        fallback: MethodParams,
    ) -> Self {
        let radii: Vec<f64> = specs.iter().map(|s| s.radius).collect();
        let ring_radius = (0..radii.len())
            .map(|i| {
                let nearest = radii
                    .iter()
                    .enumerate()
                    .filter(|&(j, _)| j != i)
                    .map(|(_, &r)| r)
                    .fold(f64::INFINITY, f64::min);
                radii[i]
                    + if nearest.is_finite() {
                        nearest
                    } else {
                        radii[i]
                    }
            })
            .collect();
        Self {
            names,
            specs,
            goals,
            ring_radius,
            fallback,
        }
    }

    /// The scene of a mission (a scenario resolved for its trial): its agents' names,
    /// specifications and goals (a lane task's goal is its lane's last point).
    pub fn for_mission(mission: &dyn Mission, names: Vec<String>, fallback: MethodParams) -> Self {
        let n = mission.agent_count().min(names.len());
        let goals = (0..n)
            .map(|i| match mission.task(i) {
                Some(Task::Goal { goal, .. }) => Some(*goal),
                Some(Task::Lane { lane, .. }) => mission
                    .lanes()
                    .get(*lane)
                    .and_then(|l| l.points.last().copied()),
                None => None,
            })
            .collect();
        let specs = (0..n).map(|i| mission.spec(i).clone()).collect();
        Self::new(names.into_iter().take(n).collect(), specs, goals, fallback)
    }

    /// The agents' names, scenario order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The number of markers of every array: [`AGENT_KINDS`] per agent and the
    /// conflict lines.
    pub fn marker_count(&self) -> usize {
        AGENT_KINDS.len() * self.names.len() + 1
    }

    /// The scene at `stamp_nanos` with the agents as `views` (scenario order; an agent
    /// beyond `views` counts as [`AgentView::Left`]).
    pub fn build(&self, stamp_nanos: u64, views: &[AgentView<'_>]) -> MarkerArray {
        let mut out = MarkerArray::default();
        self.build_into(stamp_nanos, views, &mut out);
        out
    }

    /// [`MarkerScene::build`] into `out`, reusing its allocations: the result is the
    /// same whatever `out` held (an array of another length is rebuilt).
    pub fn build_into(&self, stamp_nanos: u64, views: &[AgentView<'_>], out: &mut MarkerArray) {
        let n = self.names.len();
        if out.markers.len() != self.marker_count() {
            out.markers = (0..self.marker_count()).map(|m| self.template(m)).collect();
        }
        let stamp = Time::from_nanos(stamp_nanos);
        for i in 0..n {
            let view = views.get(i).copied().unwrap_or(AgentView::Left);
            let block = &mut out.markers[i * AGENT_KINDS.len()..(i + 1) * AGENT_KINDS.len()];
            for m in block.iter_mut() {
                m.header.stamp = stamp;
            }
            let AgentView::Present { state, decision } = view else {
                for m in block.iter_mut() {
                    delete(m);
                }
                continue;
            };
            let at = Point {
                x: state.position.x,
                y: state.position.y,
                z: 0.0,
            };
            let r = self.specs[i].radius;
            {
                let m = &mut block[AGENTS];
                add(m, at);
                m.scale = Vector3 {
                    x: 2.0 * r,
                    y: 2.0 * r,
                    z: AGENT_HEIGHT,
                };
                m.color = decision.map_or(GREY, |d| risk_colour(d.risk));
            }
            {
                let m = &mut block[MARGINS];
                add(m, at);
                m.scale = Vector3 {
                    x: 0.03,
                    ..Vector3::default()
                };
                m.color = RING;
                if m.points.len() != RING_SEGMENTS + 1 {
                    m.points = ring(self.ring_radius[i]);
                }
            }
            arrow(&mut block[VELOCITY], at, Some(state.velocity), WHITE);
            arrow(
                &mut block[NOMINAL],
                at,
                decision.map(|d| d.nominal),
                NOMINAL_COLOUR,
            );
            arrow(
                &mut block[COMMAND],
                at,
                decision.map(|d| d.command),
                COMMAND_COLOUR,
            );
            {
                let m = &mut block[GOALS];
                match self.goals[i] {
                    Some(g) => {
                        add(
                            m,
                            Point {
                                x: g.x,
                                y: g.y,
                                z: 0.0,
                            },
                        );
                        m.scale = Vector3 { x: r, y: r, z: r };
                        m.color = GOAL_COLOUR;
                    }
                    None => delete(m),
                }
            }
            {
                let m = &mut block[LABELS];
                add(m, Point { z: LABEL_Z, ..at });
                m.scale = Vector3 {
                    z: 0.25,
                    ..Vector3::default()
                };
                m.color = WHITE;
                m.text.clear();
                m.text.push_str(&self.names[i]);
                if let Some(d) = decision {
                    m.text.push_str("\nR=");
                    push_fixed3(&mut m.text, d.risk);
                }
            }
        }
        let conflicts = &mut out.markers[n * AGENT_KINDS.len()];
        conflicts.header.stamp = stamp;
        self.conflict_lines(views, conflicts);
    }

    /// The conflict lines: a segment for each pair in conflict ([`conflicts`]), each end
    /// coloured by that agent's share.
    fn conflict_lines(&self, views: &[AgentView<'_>], m: &mut Marker) {
        m.points.clear();
        m.colors.clear();
        for c in conflicts(views, |k| self.specs.get(k), &self.fallback) {
            for (k, w) in [(c.i, c.share), (c.j, c.share_ji)] {
                if let Some(AgentView::Present { state, .. }) = views.get(k) {
                    m.points.push(Point {
                        x: state.position.x,
                        y: state.position.y,
                        z: LINE_Z,
                    });
                    m.colors.push(share_colour(w));
                }
            }
        }
        if m.points.is_empty() {
            delete(m);
        } else {
            m.action = Marker::ADD;
            m.pose = Pose::default();
            m.scale = Vector3 {
                x: 0.04,
                ..Vector3::default()
            };
            m.color = WHITE;
        }
    }

    /// Marker `m` of the array with its fixed fields: namespace, id, type, frame.
    fn template(&self, m: usize) -> Marker {
        let n = self.names.len();
        let (ns, id, ty) = if m == n * AGENT_KINDS.len() {
            (CONFLICTS, 0, Marker::LINE_LIST)
        } else {
            let kind = m % AGENT_KINDS.len();
            let ty = match kind {
                AGENTS => Marker::CYLINDER,
                MARGINS => Marker::LINE_STRIP,
                VELOCITY | NOMINAL | COMMAND => Marker::ARROW,
                GOALS => Marker::SPHERE,
                _ => Marker::TEXT_VIEW_FACING,
            };
            (AGENT_KINDS[kind], (m / AGENT_KINDS.len()) as i32, ty)
        };
        Marker {
            header: Header {
                stamp: Time::default(),
                frame_id: FRAME.to_string(),
            },
            ns: ns.to_string(),
            id,
            r#type: ty,
            ..Marker::default()
        }
    }
}

/// A pair of agents in conflict at a step: `L_ij > 0`, `i < j`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Conflict {
    /// The lower agent index `i`.
    pub i: usize,
    /// The higher agent index `j`.
    pub j: usize,
    /// Agent `i`'s share `w_ij` (from its decision, else `1 - w_ji` from `j`'s).
    pub share: f64,
    /// Agent `j`'s share `w_ji` (from its decision, else `1 - w_ij` from `i`'s).
    pub share_ji: f64,
    /// The pairwise loss `L_ij`, evaluated on the step's states.
    pub loss: f64,
}

/// The pairs in conflict among `views`, ordered by `(i, j)`: every pair of present agents
/// that one of the two agents' decisions lists as a neighbour and whose loss `L_ij`,
/// evaluated on their states with their specifications (`spec(k)`; an agent without one
/// is left out) and the method of the lower agent's decision if it lists the pair (else
/// the higher one's; `fallback` for a decision that names none), is positive. The one
/// rule behind the markers' conflict lines and `riskshare view`'s.
pub fn conflicts<'s>(
    views: &[AgentView<'_>],
    spec: impl Fn(usize) -> Option<&'s AgentSpec>,
    fallback: &MethodParams,
) -> Vec<Conflict> {
    let present = |k: usize| match views.get(k) {
        Some(AgentView::Present { state, decision }) => Some((*state, *decision)),
        _ => None,
    };
    // (lo, hi, listed by lo, the lister's share, the lister's method)
    let mut listed = Vec::new();
    for (a, view) in views.iter().enumerate() {
        let AgentView::Present {
            decision: Some(d), ..
        } = view
        else {
            continue;
        };
        let method = d.method.unwrap_or(*fallback);
        for nb in &d.neighbours {
            let b = nb.id;
            if b != a && present(b).is_some() {
                listed.push((a.min(b), a.max(b), a < b, nb.share, method));
            }
        }
    }
    // Per pair, the lower agent's own listing first (a stable sort keeps each agent's
    // first listing of a pair first).
    listed.sort_by_key(|x| (x.0, x.1, !x.2));
    let mut out = Vec::new();
    let mut at = 0;
    while at < listed.len() {
        let (i, j) = (listed[at].0, listed[at].1);
        let group = listed[at..]
            .iter()
            .take_while(|x| x.0 == i && x.1 == j)
            .count();
        let of = |by_lo: bool| {
            listed[at..at + group]
                .iter()
                .find(|x| x.2 == by_lo)
                .map(|x| (x.3, x.4))
        };
        let (lo, hi) = (of(true), of(false));
        at += group;
        let method = lo.or(hi).map_or(*fallback, |x| x.1);
        let share = lo.map_or_else(|| hi.map_or(0.5, |h| 1.0 - h.0), |l| l.0);
        let share_ji = hi.map_or(1.0 - share, |h| h.0);
        let (Some((si, _)), Some((sj, _)), Some(spec_i), Some(spec_j)) =
            (present(i), present(j), spec(i), spec(j))
        else {
            continue;
        };
        let p = pair_inputs_of(
            (si.position, si.velocity, spec_i),
            (sj.position, sj.velocity, spec_j),
        );
        let loss = pair_scalars(p, method.k_alpha(), method.c).3;
        if loss > 0.0 {
            out.push(Conflict {
                i,
                j,
                share,
                share_ji,
                loss,
            });
        }
    }
    out
}

/// Appends `v` with three decimals (`{:.3}` up to the rounding of `v * 1000` at a tie),
/// without the float formatter, which cost a third of a step's markers.
fn push_fixed3(s: &mut String, v: f64) {
    if !(0.0..1e15).contains(&v) {
        // Writing into a String cannot fail.
        let _ = write!(s, "{v:.3}");
        return;
    }
    let q = (v * 1000.0).round() as u64;
    let mut digits = [0u8; 24];
    let mut at = digits.len();
    let mut rest = q;
    for place in 0.. {
        if place == 3 {
            at -= 1;
            digits[at] = b'.';
        }
        at -= 1;
        digits[at] = b'0' + (rest % 10) as u8;
        rest /= 10;
        if rest == 0 && place >= 3 {
            break;
        }
    }
    s.extend(digits[at..].iter().map(|&b| char::from(b)));
}

/// Makes `m` an addition at `at`.
fn add(m: &mut Marker, at: Point) {
    m.action = Marker::ADD;
    m.pose = Pose {
        position: at,
        ..Pose::default()
    };
}

/// Makes `m` a deletion, every variable field cleared.
fn delete(m: &mut Marker) {
    m.action = Marker::DELETE;
    m.pose = Pose::default();
    m.scale = Vector3::default();
    m.color = ColorRGBA::default();
    m.points.clear();
    m.colors.clear();
    m.text.clear();
}

/// An arrow at `at` along `v` (over [`ARROW_TIME_S`]), or a deletion without one.
fn arrow(m: &mut Marker, at: Point, v: Option<Vec2>, colour: ColorRGBA) {
    let Some(v) = v else {
        delete(m);
        return;
    };
    add(m, at);
    m.scale = ARROW_SCALE;
    m.color = colour;
    m.points.clear();
    m.points.push(Point {
        x: 0.0,
        y: 0.0,
        z: LINE_Z,
    });
    m.points.push(Point {
        x: v.x * ARROW_TIME_S,
        y: v.y * ARROW_TIME_S,
        z: LINE_Z,
    });
}

/// A closed ring of radius `r` around the origin.
fn ring(r: f64) -> Vec<Point> {
    (0..=RING_SEGMENTS)
        .map(|k| {
            let a = std::f64::consts::TAU * (k % RING_SEGMENTS) as f64 / RING_SEGMENTS as f64;
            Point {
                x: r * a.cos(),
                y: r * a.sin(),
                z: LINE_Z,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_print_risk_with_three_decimals_as_the_float_formatter_does() {
        for v in [
            0.0, 0.0004, 0.001, 0.1234, 0.9999, 1.0, 12.3456, 1234.5678, 7e9,
        ] {
            let mut s = String::new();
            push_fixed3(&mut s, v);
            assert_eq!(s, format!("{v:.3}"), "{v}");
        }
        for v in [-0.5, f64::NAN, f64::INFINITY, 2e15] {
            let mut s = String::new();
            push_fixed3(&mut s, v);
            assert_eq!(s, format!("{v:.3}"), "{v}");
        }
    }
    use crate::model::{Mat2, NeighbourShare, QpStatus};

    fn spec(radius: f64) -> AgentSpec {
        AgentSpec {
            radius,
            gamma: 1.0,
            u_max: 1.0,
            noise_mean: Vec2::zeros(),
            noise_cov: Mat2::identity() * 0.01,
            dynamics: Default::default(),
        }
    }

    fn scene() -> MarkerScene {
        MarkerScene::new(
            vec!["a".into(), "b".into(), "c".into()],
            vec![spec(0.4), spec(0.5), spec(0.3)],
            vec![Some(Vec2::new(5.0, 0.0)), None, Some(Vec2::new(0.0, 5.0))],
            MethodParams::default(),
        )
    }

    fn state(x: f64, vx: f64) -> AgentState {
        AgentState {
            position: Vec2::new(x, 0.0),
            velocity: Vec2::new(vx, 0.0),
        }
    }

    fn decision(risk: f64, neighbours: &[(usize, f64)]) -> Decision {
        Decision {
            command: Vec2::new(0.3, 0.0),
            nominal: Vec2::new(1.0, 0.0),
            risk,
            neighbours: neighbours
                .iter()
                .map(|&(id, share)| NeighbourShare {
                    id,
                    risk: 0.0,
                    share,
                    bound: 0.0,
                    allowance: 0.0,
                })
                .collect(),
            status: QpStatus::Optimal,
            method: Some(MethodParams::default()),
            observed: Default::default(),
        }
    }

    /// Agents 0 and 1 closing head-on at 2 m/s, 1 m apart (`L_01 > 0`) with decisions
    /// `d`, agent 2 gone.
    fn head_on(d: &[Decision; 2]) -> [AgentView<'_>; 3] {
        [
            AgentView::Present {
                state: state(0.0, 1.0),
                decision: Some(&d[0]),
            },
            AgentView::Present {
                state: state(1.0, -1.0),
                decision: Some(&d[1]),
            },
            AgentView::Left,
        ]
    }

    fn find<'a>(a: &'a MarkerArray, ns: &str, id: i32) -> &'a Marker {
        a.markers
            .iter()
            .find(|m| m.ns == ns && m.id == id)
            .unwrap_or_else(|| panic!("no marker {ns}/{id}"))
    }

    #[test]
    fn an_agent_that_leaves_gets_delete_for_each_of_its_markers_and_comes_back_with_add() {
        let s = scene();
        let d = [decision(1.0, &[]), decision(0.0, &[]), decision(0.0, &[])];
        let all = [
            AgentView::Present {
                state: state(0.0, 1.0),
                decision: Some(&d[0]),
            },
            AgentView::Present {
                state: state(3.0, 0.0),
                decision: Some(&d[1]),
            },
            AgentView::Present {
                state: state(6.0, 0.0),
                decision: Some(&d[2]),
            },
        ];
        let before = s.build(0, &all);
        let mut gone = all;
        gone[1] = AgentView::Left;
        let after = s.build(100, &gone);
        assert_eq!(before.markers.len(), after.markers.len(), "same identities");
        for ns in AGENT_KINDS {
            assert_eq!(find(&after, ns, 1).action, Marker::DELETE, "{ns}");
            assert_eq!(find(&after, ns, 0).action, find(&before, ns, 0).action);
        }
        assert_eq!(find(&before, "agents", 1).action, Marker::ADD);
        // b has no goal: its goal marker is a deletion even while present.
        assert_eq!(find(&before, "goals", 1).action, Marker::DELETE);
        let back = s.build(200, &all);
        assert_eq!(find(&back, "agents", 1).action, Marker::ADD);
        let mut stamped = before.clone();
        for m in &mut stamped.markers {
            m.header.stamp = Time::from_nanos(200);
        }
        assert_eq!(back, stamped, "coming back restores every marker");
    }

    #[test]
    fn reusing_an_array_gives_what_a_fresh_build_gives() {
        let s = scene();
        let d = [decision(2.0, &[(1, 0.7)]), decision(0.5, &[(0, 0.3)])];
        let close = head_on(&d);
        let far = [
            AgentView::Present {
                state: state(-9.0, 0.0),
                decision: None,
            },
            AgentView::Left,
            AgentView::Present {
                state: state(9.0, 0.0),
                decision: None,
            },
        ];
        let mut reused = s.build(0, &close);
        s.build_into(5, &far, &mut reused);
        assert_eq!(reused, s.build(5, &far));
        s.build_into(7, &close, &mut reused);
        assert_eq!(reused, s.build(7, &close));
    }

    #[test]
    fn a_pair_in_conflict_gets_one_line_coloured_by_both_shares_and_a_calm_pair_none() {
        let s = scene();
        let d = [decision(2.0, &[(1, 0.8)]), decision(0.5, &[(0, 0.2)])];
        // Closing head-on at 2 m/s, 1 m apart: L_01 > 0.
        let closing = head_on(&d);
        let a = s.build(0, &closing);
        let lines = find(&a, CONFLICTS, 0);
        assert_eq!(lines.action, Marker::ADD);
        assert_eq!(lines.r#type, Marker::LINE_LIST);
        assert_eq!(lines.points.len(), 2, "one segment, drawn once");
        assert_eq!((lines.points[0].x, lines.points[1].x), (0.0, 1.0));
        assert_eq!(lines.colors, vec![share_colour(0.8), share_colour(0.2)]);
        assert!(
            share_colour(0.8).r > share_colour(0.8).b,
            "a large share is red"
        );
        assert!(
            share_colour(0.2).b > share_colour(0.2).r,
            "a small one blue"
        );
        // Far apart and at rest: no conflict, the line is deleted.
        let calm = [
            AgentView::Present {
                state: state(0.0, 0.0),
                decision: Some(&d[0]),
            },
            AgentView::Present {
                state: state(20.0, 0.0),
                decision: Some(&d[1]),
            },
            AgentView::Left,
        ];
        assert_eq!(
            find(&s.build(0, &calm), CONFLICTS, 0).action,
            Marker::DELETE
        );
    }

    #[test]
    fn a_pair_listed_by_only_the_higher_agent_is_drawn_with_the_complement_of_its_share() {
        let s = scene();
        // Agent 0 decided without listing 1 (it did not see it: a lost sample); agent 1
        // lists 0 with share 0.3. Closing head-on, 1 m apart: L_01 > 0.
        let d = [decision(2.0, &[]), decision(0.5, &[(0, 0.3)])];
        let views = head_on(&d);
        let c = conflicts(&views, |k| s.specs.get(k), &s.fallback);
        assert_eq!(c.len(), 1, "{c:?}");
        assert_eq!((c[0].i, c[0].j), (0, 1));
        assert_eq!((c[0].share, c[0].share_ji), (1.0 - 0.3, 0.3));
        assert!(c[0].loss > 0.0);
        let built = s.build(0, &views);
        let lines = find(&built, CONFLICTS, 0);
        assert_eq!(lines.action, Marker::ADD);
        assert_eq!(lines.colors, vec![share_colour(0.7), share_colour(0.3)]);
        // Nobody lists the pair: no conflict, however close.
        let none = [decision(2.0, &[]), decision(0.5, &[])];
        let unlisted = head_on(&none);
        assert!(conflicts(&unlisted, |k| s.specs.get(k), &s.fallback).is_empty());
    }

    #[test]
    fn the_cylinder_shows_the_radius_and_the_risk_colour_rises_from_blue_to_yellow() {
        let s = scene();
        let d = decision(RISK_FULL_SCALE, &[]);
        let v = [AgentView::Present {
            state: state(2.0, 0.5),
            decision: Some(&d),
        }];
        let a = s.build(0, &v);
        let c = find(&a, "agents", 0);
        assert_eq!((c.scale.x, c.scale.y), (0.8, 0.8));
        assert_eq!(c.color, risk_colour(RISK_FULL_SCALE));
        assert_eq!(viridis_rgb(1.0), [253, 231, 37]);
        assert_eq!(viridis_rgb(0.0), [68, 1, 84]);
        assert!(risk_colour(0.0).b > risk_colour(0.0).g);
        let label = find(&a, "labels", 0);
        assert_eq!(label.text, "a\nR=2.000");
        assert_eq!(label.pose.position.x, 2.0);
        let ring = find(&a, "margins", 0);
        let rr = (ring.points[0].x.powi(2) + ring.points[0].y.powi(2)).sqrt();
        assert!(
            (rr - 0.7).abs() < 1e-12,
            "rho_a + the smallest other radius: {rr}"
        );
        let vel = find(&a, "velocity", 0);
        assert_eq!(vel.points[1].x, 0.5 * ARROW_TIME_S);
        assert!(a.markers.iter().all(|m| m.header.frame_id == FRAME));
    }
}
