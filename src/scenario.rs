//! Scenario files (TOML): the world, the agents, their tasks and the method's parameters.
//!
//! A scenario either lists its agents (`[[agents]]`) or generates them (`[swap]`: N agents
//! evenly on a circle, each going to the antipodal point). Agents have a goal point or
//! follow a lane (a polyline, for the ramp merge). Per-trial randomisation (`[a, b]`
//! ranges instead of numbers) is drawn from the trial's seed by [`Scenario::for_trial`].
//! Unknown fields are errors; every error names the file, the field and the reason.

use crate::model::{AgentSpec, Allocation, Dynamics, Mat2, MethodParams, Vec2};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Uniform};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

/// A scenario that cannot be used, with the file, the field and the reason.
#[derive(Debug, thiserror::Error)]
#[error("{origin}: {field}: {reason}")]
pub struct ScenarioError {
    /// The file (or `<inline>`).
    pub origin: String,
    /// The offending field, as a dotted path (or `file` / `toml`).
    pub field: String,
    /// What is wrong.
    pub reason: String,
}

/// A number, or a range `[lo, hi]` drawn uniformly per trial.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(untagged, expecting = "a number, or a range [lo, hi] of two numbers")]
pub enum Draw {
    /// A fixed value.
    Fixed(f64),
    /// A uniform range `[lo, hi]`.
    Range([f64; 2]),
}

impl Draw {
    /// A draw from `rng`, or without one (the unrandomised scenario) the range's midpoint.
    fn resolve(&self, rng: Option<&mut StdRng>) -> f64 {
        match (*self, rng) {
            (Draw::Fixed(v), _) => v,
            (Draw::Range([lo, hi]), Some(rng)) if hi > lo => match Uniform::new(lo, hi) {
                Ok(u) => u.sample(rng),
                Err(_) => lo,
            },
            (Draw::Range([lo, hi]), _) => 0.5 * (lo + hi),
        }
    }

    fn check(&self, field: &str) -> Result<(), (String, String)> {
        let ok = match *self {
            Draw::Fixed(v) => v.is_finite(),
            Draw::Range([lo, hi]) => lo.is_finite() && hi.is_finite() && lo <= hi,
        };
        if ok {
            Ok(())
        } else {
            Err((
                field.into(),
                "must be a finite number or a range [lo, hi] with lo <= hi".into(),
            ))
        }
    }
}

pub use crate::model::{Lane, NominalParams, RightHand, Task};

/// One agent of a scenario.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentConfig {
    /// Name (the ROS 2 namespace: `/<name>/odom`, ...).
    pub name: String,
    /// What others observe of it.
    pub spec: AgentSpec,
    /// Initial position (m).
    pub start: Vec2,
    /// Initial velocity (m/s).
    pub start_velocity: Vec2,
    /// Its task.
    pub task: Task,
    /// What [`Scenario::for_trial`] re-draws for this agent (lane agents with ranges).
    pub draws: Option<LaneDraw>,
}

/// The per-trial draws of a lane agent: its desired speed and, when placed by distance,
/// its distance before the merge point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LaneDraw {
    /// Desired speed (m/s).
    pub speed: Draw,
    /// Distance before the lane's merge point (m), if the start is drawn.
    pub merge_distance_m: Option<Draw>,
    /// Whether the start velocity was given in the file (else: along the lane at speed).
    pub explicit_velocity: bool,
    /// The initial speed along the lane, if drawn apart from the desired speed
    /// (`start_speed`; else the vehicle starts at its desired speed).
    pub start_speed: Option<Draw>,
}

/// A scenario, validated and with its randomisation resolved for one trial.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    /// Scenario name (from the file).
    pub name: String,
    /// Time step (s).
    pub dt: f64,
    /// Step limit: the run ends here if not every agent arrived.
    pub max_steps: u64,
    /// Default seed.
    pub seed: u64,
    /// Method parameters (alpha, c, share rule and gate, sensing range, split, relaxation).
    pub method: MethodParams,
    /// Nominal controller parameters.
    pub nominal: NominalParams,
    /// Deviation (m/s) above which a step counts as an intervention.
    pub intervention_threshold: f64,
    /// ORCA's time horizon (s), for the ORCA comparison controller.
    pub orca_time_horizon_s: f64,
    /// Lanes (for lane-following agents).
    pub lanes: Vec<Lane>,
    /// The agents, in index order.
    pub agents: Vec<AgentConfig>,
    /// The source file's text (recorded in bags so that a bag is self-contained).
    pub source: String,
    raw: RawScenario,
    /// Where it was read from (the file, or `<inline>`), for errors.
    origin: String,
}

// ---------------------------------------------------------------- raw file format

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    name: String,
    #[serde(default)]
    description: Option<String>,
    dt: f64,
    duration_s: f64,
    #[serde(default = "default_seed")]
    seed: u64,
    #[serde(default = "default_threshold")]
    intervention_threshold: f64,
    #[serde(default = "default_orca_horizon")]
    orca_time_horizon_s: f64,
    #[serde(default)]
    method: RawMethod,
    #[serde(default)]
    defaults: RawDefaults,
    #[serde(default)]
    nominal: RawNominal,
    #[serde(default)]
    swap: Option<RawSwap>,
    #[serde(default)]
    crowd: Option<RawCrowd>,
    #[serde(default)]
    lanes: BTreeMap<String, RawLane>,
    #[serde(default)]
    agents: Vec<RawAgent>,
}

fn default_seed() -> u64 {
    1
}
fn default_threshold() -> f64 {
    1e-3
}
fn default_orca_horizon() -> f64 {
    2.0
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMethod {
    #[serde(default = "default_alpha")]
    alpha: f64,
    #[serde(default = "default_c")]
    c: f64,
    #[serde(default)]
    allocation: Allocation,
    #[serde(default = "default_gate")]
    share_gate: f64,
    #[serde(default)]
    sensing_range: Option<f64>,
    #[serde(default)]
    split: crate::model::Split,
    #[serde(default)]
    relaxation: crate::model::Relaxation,
}

fn default_gate() -> f64 {
    crate::model::DEFAULT_SHARE_GATE
}

fn default_alpha() -> f64 {
    0.95
}
fn default_c() -> f64 {
    1.0
}

impl Default for RawMethod {
    fn default() -> Self {
        Self {
            alpha: default_alpha(),
            c: default_c(),
            allocation: Allocation::default(),
            share_gate: default_gate(),
            sensing_range: None,
            split: crate::model::Split::default(),
            relaxation: crate::model::Relaxation::default(),
        }
    }
}

use crate::model::DynamicsKind as RawDynamics;

#[derive(Clone, Debug, PartialEq, Default)]
struct RawSpec {
    radius: Option<f64>,
    gamma: Option<f64>,
    u_max: Option<f64>,
    noise_mean: Option<[f64; 2]>,
    noise_cov: Option<[[f64; 2]; 2]>,
    goal_tolerance: Option<f64>,
    dynamics: Option<RawDynamics>,
    a_max: Option<f64>,
    v_max: Option<f64>,
    gamma1: Option<f64>,
    gamma2: Option<f64>,
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDefaults {
    #[serde(default = "d_radius")]
    radius: f64,
    #[serde(default = "d_one")]
    gamma: f64,
    #[serde(default = "d_one")]
    u_max: f64,
    #[serde(default)]
    noise_mean: [f64; 2],
    #[serde(default = "d_cov")]
    noise_cov: [[f64; 2]; 2],
    #[serde(default = "d_tol")]
    goal_tolerance: f64,
    #[serde(default)]
    dynamics: Option<RawDynamics>,
    #[serde(default)]
    a_max: Option<f64>,
    #[serde(default)]
    v_max: Option<f64>,
    #[serde(default)]
    gamma1: Option<f64>,
    #[serde(default)]
    gamma2: Option<f64>,
}

fn d_radius() -> f64 {
    0.4
}
fn d_one() -> f64 {
    1.0
}
fn d_cov() -> [[f64; 2]; 2] {
    [[1e-4, 0.0], [0.0, 1e-4]]
}
fn d_tol() -> f64 {
    0.05
}

impl Default for RawDefaults {
    fn default() -> Self {
        Self {
            radius: d_radius(),
            gamma: d_one(),
            u_max: d_one(),
            noise_mean: [0.0; 2],
            noise_cov: d_cov(),
            goal_tolerance: d_tol(),
            dynamics: None,
            a_max: None,
            v_max: None,
            gamma1: None,
            gamma2: None,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawNominal {
    #[serde(default = "d_one")]
    gain: f64,
    #[serde(default = "d_lane_gain")]
    lane_gain: f64,
    #[serde(default = "d_right_hand")]
    right_hand: RightHand,
    #[serde(default = "d_bias")]
    right_hand_bias: f64,
    #[serde(default = "d_blocked")]
    blocked_distance: f64,
    #[serde(default = "d_one")]
    accel_gain: f64,
    #[serde(default = "d_one")]
    lateral_kp: f64,
}

fn d_lane_gain() -> f64 {
    2.0
}
fn d_right_hand() -> RightHand {
    RightHand::Always
}
fn d_bias() -> f64 {
    0.3
}
fn d_blocked() -> f64 {
    1.0
}

impl Default for RawNominal {
    fn default() -> Self {
        Self {
            gain: d_one(),
            lane_gain: d_lane_gain(),
            right_hand: d_right_hand(),
            right_hand_bias: d_bias(),
            blocked_distance: d_blocked(),
            accel_gain: d_one(),
            lateral_kp: d_one(),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSwap {
    agents: usize,
    circle_radius: f64,
    /// Smallest arc between neighbours on the circle (m): for large N the circle grows
    /// so that the agents start this far apart.
    #[serde(default)]
    min_spacing: Option<f64>,
    #[serde(default)]
    center: [f64; 2],
    #[serde(default = "d_prefix")]
    name_prefix: String,
}

/// A generated crowd: `agents` agents with random starts and goals in a square sized for
/// `density` agents per square metre, starts (and goals) at least `min_spacing` apart.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCrowd {
    agents: usize,
    density: f64,
    #[serde(default = "d_crowd_spacing")]
    min_spacing: f64,
    #[serde(default)]
    center: [f64; 2],
    #[serde(default = "d_prefix")]
    name_prefix: String,
}

fn d_crowd_spacing() -> f64 {
    1.0
}

fn d_prefix() -> String {
    "agent_".into()
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLane {
    points: Vec<[f64; 2]>,
    merge_s: f64,
    #[serde(default)]
    lateral_limit: Option<f64>,
    #[serde(default)]
    road_half_width: Option<f64>,
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAgent {
    name: String,
    // The spec fields, spelled out rather than `#[serde(flatten)]`ed from `RawSpec`:
    // flatten loses the position of an error (and serde does not support it together
    // with `deny_unknown_fields`), so a wrong type would be reported without its key.
    radius: Option<f64>,
    gamma: Option<f64>,
    u_max: Option<f64>,
    noise_mean: Option<[f64; 2]>,
    noise_cov: Option<[[f64; 2]; 2]>,
    goal_tolerance: Option<f64>,
    dynamics: Option<RawDynamics>,
    a_max: Option<f64>,
    v_max: Option<f64>,
    gamma1: Option<f64>,
    gamma2: Option<f64>,
    start: Option<[f64; 2]>,
    #[serde(default)]
    start_velocity: Option<[f64; 2]>,
    goal: Option<[f64; 2]>,
    lane: Option<String>,
    speed: Option<Draw>,
    /// Distance (m) along its lane before the lane's merge point: places the vehicle.
    merge_distance_m: Option<Draw>,
    /// Initial speed (m/s) along the lane, drawn apart from the desired speed.
    start_speed: Option<Draw>,
}

impl RawAgent {
    /// The agent's own spec fields (unset ones come from `[defaults]`).
    fn spec(&self) -> RawSpec {
        RawSpec {
            radius: self.radius,
            gamma: self.gamma,
            u_max: self.u_max,
            noise_mean: self.noise_mean,
            noise_cov: self.noise_cov,
            goal_tolerance: self.goal_tolerance,
            dynamics: self.dynamics,
            a_max: self.a_max,
            v_max: self.v_max,
            gamma1: self.gamma1,
            gamma2: self.gamma2,
        }
    }
}

// ---------------------------------------------------------------- building

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn from_file(path: &Path) -> Result<Scenario, ScenarioError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
            origin: origin.clone(),
            field: "file".into(),
            reason: match e.kind() {
                std::io::ErrorKind::InvalidData => {
                    format!("not a text file (a scenario is UTF-8 TOML): {e}")
                }
                _ => e.to_string(),
            },
        })?;
        Self::from_toml_str(&text, &origin)
    }

    /// Parses and validates scenario text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
        if text.trim().is_empty() {
            return Err(ScenarioError {
                origin: origin.into(),
                field: "file".into(),
                reason: "is empty: a scenario needs at least name, dt, duration_s and agents"
                    .into(),
            });
        }
        let raw: RawScenario = toml::from_str(text).map_err(|e| {
            let message = e.message().trim_end().replace('\n', "; ");
            let (table, at) = match e.span() {
                Some(s) => {
                    let (line, field) = toml_location(text, s.start);
                    (field, format!(" (at line {line})"))
                }
                None => (None, String::new()),
            };
            // serde names the key of a missing or unknown field only in its message.
            let named = ["missing field `", "unknown field `"]
                .iter()
                .find_map(|p| message.strip_prefix(p)?.split('`').next());
            let field = match (table, named) {
                (Some(t), Some(k)) if !t.ends_with(&format!(".{k}")) => format!("{t}.{k}"),
                (None, Some(k)) => k.to_string(),
                (Some(t), _) => t,
                (None, None) => "toml".into(),
            };
            ScenarioError {
                origin: origin.into(),
                field,
                reason: message + &at,
            }
        })?;
        let mut scn = build(raw, origin)?;
        scn.source = text.to_string();
        Ok(scn)
    }

    /// The same scenario with `n` agents: only for generated (`[swap]`) scenarios. The
    /// method parameters are `self`'s (an override applied after loading is kept).
    pub fn with_agents(&self, n: usize) -> Result<Scenario, ScenarioError> {
        let mut raw = self.raw.clone();
        match (raw.swap.as_mut(), raw.crowd.as_mut()) {
            (Some(swap), _) => swap.agents = n,
            (None, Some(crowd)) => crowd.agents = n,
            (None, None) => {
                return Err(ScenarioError {
                    origin: self.origin.clone(),
                    field: "swap".into(),
                    reason: "--agents needs a generated scenario (a [swap] or [crowd] section)"
                        .into(),
                });
            }
        }
        let mut scn = build(raw, &self.origin)?;
        scn.source = self.source.clone();
        scn.method = self.method;
        Ok(scn)
    }

    /// The scenario with its `[lo, hi]` ranges drawn from `seed` (trial randomisation).
    /// Without ranges it is the scenario itself.
    ///
    /// Only the drawn quantities change: any other field set on `self` after loading
    /// (gains, noise, parameters) is kept.
    pub fn for_trial(&self, seed: u64) -> Scenario {
        let mut rng = StdRng::seed_from_u64(seed ^ 0x5eed_7121_a1a1_0001);
        let mut out = self.clone();
        // A crowd is drawn anew for each trial (the scenario's own seed gives the layout it
        // was built with). The density check of `build` makes a failure here practically
        // impossible; should one happen, the built layout stays.
        if let Some(crowd) = &self.raw.crowd
            && let Ok(layout) = crowd_layout(crowd, seed, &self.origin)
        {
            for (agent, (start, goal)) in out.agents.iter_mut().zip(layout) {
                agent.start = start;
                if let Task::Goal { goal: g, .. } = &mut agent.task {
                    *g = goal;
                }
            }
        }
        for agent in out.agents.iter_mut() {
            let (Some(draws), Task::Lane { lane, speed }) = (agent.draws, &mut agent.task) else {
                continue;
            };
            let lane = &self.lanes[*lane];
            *speed = draws.speed.resolve(Some(&mut rng));
            if let Some(md) = draws.merge_distance_m {
                agent.start = lane.at(lane.merge_s - md.resolve(Some(&mut rng))).0;
            }
            if !draws.explicit_velocity {
                let v0 = draws
                    .start_speed
                    .map_or(*speed, |d| d.resolve(Some(&mut rng)));
                agent.start_velocity = lane.project(agent.start).2 * v0;
            }
        }
        out
    }

    /// The index of the agent called `name`.
    pub fn agent_index(&self, name: &str) -> Option<usize> {
        self.agents.iter().position(|a| a.name == name)
    }

    /// Whether agent `i` at `position` has completed its task.
    pub fn arrived(&self, i: usize, position: Vec2) -> bool {
        self.agents[i].task.arrived(position, &self.lanes)
    }

    /// Whether this scenario is generated by `[swap]` (so `--agents` applies).
    pub fn is_generated(&self) -> bool {
        self.raw.swap.is_some() || self.raw.crowd.is_some()
    }

    /// The scenario's description, if any.
    pub fn description(&self) -> Option<&str> {
        self.raw.description.as_deref()
    }
}

/// The line (1-based) of byte `offset` in `text`, and the dotted path of the key on that
/// line (`agents[1].radius`, `method.alpha`, `dt`), or of its table when the line holds
/// no key (a table header, a continuation line). A best effort from the text, for error
/// messages only: `[[x]]` headers count as `x[0]`, `x[1]`, ...
fn toml_location(text: &str, offset: usize) -> (usize, Option<String>) {
    let bytes = &text.as_bytes()[..offset.min(text.len())];
    let line_no = bytes.iter().filter(|&&b| b == b'\n').count() + 1;
    let unquote = |k: &str| k.trim().trim_matches(|c| c == '"' || c == '\'').to_string();
    let mut table: Option<String> = None;
    let mut arrays: BTreeMap<String, usize> = BTreeMap::new();
    for (k, line) in text.lines().take(line_no).enumerate() {
        let line = line.trim();
        if let Some(rest) = line.strip_prefix("[[") {
            if let Some(name) = rest.split("]]").next() {
                let name = unquote(name);
                let n = arrays
                    .entry(name.clone())
                    .and_modify(|n| *n += 1)
                    .or_insert(0);
                table = Some(format!("{name}[{n}]"));
            }
        } else if let Some(rest) = line.strip_prefix('[') {
            if let Some(name) = rest.split(']').next() {
                table = Some(unquote(name));
            }
        } else if k + 1 == line_no
            && let Some((key, _)) = line.split_once('=')
            && !key.trim_start().starts_with('#')
        {
            let key = unquote(key);
            return (
                line_no,
                Some(match table {
                    Some(t) => format!("{t}.{key}"),
                    None => key,
                }),
            );
        }
    }
    (line_no, table)
}

/// The error of `field` in the file `origin`.
fn field_error(origin: &str, field: &str, reason: &str) -> ScenarioError {
    ScenarioError {
        origin: origin.into(),
        field: field.into(),
        reason: reason.into(),
    }
}

/// `v` if it is finite and > 0, else the error of `field` in `origin`.
fn positive_field(origin: &str, v: f64, field: &str) -> Result<f64, ScenarioError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(field_error(
            origin,
            field,
            &format!("must be finite and > 0, got {v}"),
        ))
    }
}

fn build(raw: RawScenario, origin: &str) -> Result<Scenario, ScenarioError> {
    let err = |field: &str, reason: &str| field_error(origin, field, reason);
    let positive = |v: f64, field: &str| positive_field(origin, v, field);
    if raw.name.trim().is_empty() {
        return Err(err("name", "must not be empty"));
    }
    let dt = positive(raw.dt, "dt")?;
    let duration = positive(raw.duration_s, "duration_s")?;
    let max_steps = (duration / dt).round() as u64;
    if max_steps == 0 || max_steps > 100_000_000 {
        return Err(err("duration_s", "must give between 1 and 1e8 steps of dt"));
    }
    let threshold = positive(raw.intervention_threshold, "intervention_threshold")?;
    let orca_time_horizon_s = positive(raw.orca_time_horizon_s, "orca_time_horizon_s")?;
    // The limits on what may come from outside the process (see crate::validate):
    // beyond them the pairwise terms of the method overflow.
    let limits = crate::validate::Limits::default();
    let bounded = |v: Vec2, limit: f64, field: &str| {
        if v.iter().all(|x| x.is_finite()) && v.norm() <= limit {
            Ok(())
        } else {
            Err(err(
                field,
                &format!("must be finite and at most {limit:e} in magnitude, got {v:?}"),
            ))
        }
    };

    let m = &raw.method;
    let method = crate::validate::method(
        &crate::validate::MethodInput {
            alpha: m.alpha,
            c: m.c,
            allocation: m.allocation,
            share_gate: m.share_gate,
            sensing_range: m.sensing_range,
            split: m.split,
            relaxation: m.relaxation,
        },
        &limits,
    )
    .map_err(|e| err(&format!("method.{}", e.field), &e.reason))?;
    let n = &raw.nominal;
    let nominal = NominalParams {
        gain: positive(n.gain, "nominal.gain")?,
        lane_gain: positive(n.lane_gain, "nominal.lane_gain")?,
        right_hand: n.right_hand,
        right_hand_bias: if n.right_hand_bias.is_finite() && n.right_hand_bias >= 0.0 {
            n.right_hand_bias
        } else {
            return Err(err("nominal.right_hand_bias", "must be finite and >= 0"));
        },
        blocked_distance: positive(n.blocked_distance, "nominal.blocked_distance")?,
        accel_gain: positive(n.accel_gain, "nominal.accel_gain")?,
        lateral_kp: positive(n.lateral_kp, "nominal.lateral_kp")?,
    };
    let d = &raw.defaults;
    let defaults = RawSpec {
        radius: Some(d.radius),
        gamma: Some(d.gamma),
        u_max: Some(d.u_max),
        noise_mean: Some(d.noise_mean),
        noise_cov: Some(d.noise_cov),
        goal_tolerance: Some(d.goal_tolerance),
        dynamics: d.dynamics,
        a_max: d.a_max,
        v_max: d.v_max,
        gamma1: d.gamma1,
        gamma2: d.gamma2,
    };
    let make_spec = |s: &RawSpec, field: &str| -> Result<(AgentSpec, f64), ScenarioError> {
        let pick = |o: Option<f64>, dflt: Option<f64>| o.or(dflt).unwrap_or(f64::NAN);
        let mean = s.noise_mean.or(defaults.noise_mean).unwrap_or([0.0; 2]);
        let cov = s.noise_cov.or(defaults.noise_cov).unwrap_or([[0.0; 2]; 2]);
        let double = s.dynamics.or(defaults.dynamics) == Some(RawDynamics::DoubleIntegrator);
        // A double integrator's gains and bounds: its own, then `[defaults]`'s; `gamma1`
        // and `v_max` fall back on `gamma` and `u_max`.
        let (gamma, u_max, dynamics) = if double {
            let a_max = s.a_max.or(defaults.a_max).ok_or_else(|| {
                err(
                    &format!("{field}.a_max"),
                    "a double integrator needs an acceleration bound a_max (m/s^2)",
                )
            })?;
            (
                s.gamma1
                    .or(s.gamma)
                    .or(defaults.gamma1)
                    .or(defaults.gamma)
                    .unwrap_or(f64::NAN),
                s.v_max
                    .or(s.u_max)
                    .or(defaults.v_max)
                    .or(defaults.u_max)
                    .unwrap_or(f64::NAN),
                Dynamics::Double {
                    a_max,
                    gamma2: pick(s.gamma2, defaults.gamma2.or(Some(1.0))),
                    dt,
                },
            )
        } else {
            for (key, v) in [
                ("a_max", s.a_max),
                ("v_max", s.v_max),
                ("gamma1", s.gamma1),
                ("gamma2", s.gamma2),
            ] {
                if v.is_some() {
                    return Err(err(
                        &format!("{field}.{key}"),
                        "is for double integrators only (set dynamics = \"double_integrator\")",
                    ));
                }
            }
            (
                pick(s.gamma, defaults.gamma),
                pick(s.u_max, defaults.u_max),
                Dynamics::Single,
            )
        };
        let spec = AgentSpec {
            radius: pick(s.radius, defaults.radius),
            gamma,
            u_max,
            noise_mean: Vec2::new(mean[0], mean[1]),
            noise_cov: Mat2::new(cov[0][0], cov[0][1], cov[1][0], cov[1][1]),
            dynamics,
        };
        crate::validate::spec_within_limits(&spec, &limits)
            .map_err(|e| err(&format!("{field}.{}", e.field()), &e.to_string()))?;
        let tol = positive(
            pick(s.goal_tolerance, defaults.goal_tolerance),
            &format!("{field}.goal_tolerance"),
        )?;
        Ok((spec, tol))
    };
    make_spec(&RawSpec::default(), "defaults")?;

    let mut lanes = Vec::new();
    let mut lane_index = BTreeMap::new();
    for (name, l) in &raw.lanes {
        let field = format!("lanes.{name}");
        if l.points.len() < 2 {
            return Err(err(&format!("{field}.points"), "needs at least two points"));
        }
        for p in &l.points {
            bounded(
                Vec2::new(p[0], p[1]),
                limits.max_position_m,
                &format!("{field}.points"),
            )?;
        }
        if let Some(e) = l.lateral_limit {
            positive(e, &format!("{field}.lateral_limit"))?;
        }
        if let Some(w) = l.road_half_width {
            positive(w, &format!("{field}.road_half_width"))?;
            if l.lateral_limit.is_some_and(|e| e > w) {
                return Err(err(
                    &format!("{field}.lateral_limit"),
                    "must not exceed road_half_width (the rows would let vehicles off the road)",
                ));
            }
        }
        let lane = Lane {
            name: name.clone(),
            points: l.points.iter().map(|p| Vec2::new(p[0], p[1])).collect(),
            merge_s: l.merge_s,
            lateral_limit: l.lateral_limit,
            road_half_width: l.road_half_width,
        };
        if !(l.merge_s.is_finite() && l.merge_s >= 0.0 && l.merge_s <= lane.length()) {
            return Err(err(
                &format!("{field}.merge_s"),
                "must lie between 0 and the lane's length",
            ));
        }
        lane_index.insert(name.clone(), lanes.len());
        lanes.push(lane);
    }

    let mut agents = Vec::new();
    if let Some(swap) = &raw.swap {
        if swap.agents == 0 || swap.agents > 10_000 {
            return Err(err("swap.agents", "must be between 1 and 10000"));
        }
        let mut radius = positive(swap.circle_radius, "swap.circle_radius")?;
        if let Some(sp) = swap.min_spacing {
            let sp = positive(sp, "swap.min_spacing")?;
            radius = radius.max(sp * swap.agents as f64 / (2.0 * std::f64::consts::PI));
        }
        let (spec, tol) = make_spec(&RawSpec::default(), "defaults")?;
        let c = Vec2::new(swap.center[0], swap.center[1]);
        for k in 0..swap.agents {
            let th = 2.0 * std::f64::consts::PI * k as f64 / swap.agents as f64;
            let p = Vec2::new(th.cos(), th.sin()) * radius;
            if [c + p, c - p]
                .iter()
                .any(|q| bounded(*q, limits.max_position_m, "swap").is_err())
            {
                return Err(err(
                    "swap",
                    &format!(
                        "center, circle_radius and min_spacing must keep every start and \
                         goal within {:e} m of the origin",
                        limits.max_position_m
                    ),
                ));
            }
            agents.push(AgentConfig {
                name: format!("{}{k}", swap.name_prefix),
                spec: spec.clone(),
                start: c + p,
                start_velocity: Vec2::zeros(),
                task: Task::Goal {
                    goal: c - p,
                    tolerance: tol,
                },
                draws: None,
            });
        }
    }
    if let Some(crowd) = &raw.crowd {
        if raw.swap.is_some() {
            return Err(err("crowd", "a scenario has [swap] or [crowd], not both"));
        }
        if crowd.agents == 0 || crowd.agents > 100_000 {
            return Err(err("crowd.agents", "must be between 1 and 100000"));
        }
        let (spec, tol) = make_spec(&RawSpec::default(), "defaults")?;
        for (k, (start, goal)) in crowd_layout(crowd, raw.seed, origin)?
            .into_iter()
            .enumerate()
        {
            for (q, what) in [(start, "start"), (goal, "goal")] {
                bounded(
                    q,
                    limits.max_position_m,
                    &format!("crowd ({what} of agent {k})"),
                )?;
            }
            agents.push(AgentConfig {
                name: format!("{}{k}", crowd.name_prefix),
                spec: spec.clone(),
                start,
                start_velocity: Vec2::zeros(),
                task: Task::Goal {
                    goal,
                    tolerance: tol,
                },
                draws: None,
            });
        }
    }
    for (k, a) in raw.agents.iter().enumerate() {
        let field = format!("agents[{k}]");
        let (spec, tol) = make_spec(&a.spec(), &field)?;
        let v0 = a.start_velocity.map(|v| Vec2::new(v[0], v[1]));
        let mut draws = None;
        let (start, start_velocity, task) = match (&a.goal, &a.lane) {
            (Some(g), None) => {
                let s = a
                    .start
                    .ok_or_else(|| err(&format!("{field}.start"), "a goal agent needs a start"))?;
                (
                    Vec2::new(s[0], s[1]),
                    v0.unwrap_or_else(Vec2::zeros),
                    Task::Goal {
                        goal: Vec2::new(g[0], g[1]),
                        tolerance: tol,
                    },
                )
            }
            (None, Some(lane_name)) => {
                let li = *lane_index.get(lane_name).ok_or_else(|| {
                    err(
                        &format!("{field}.lane"),
                        &format!("no lane called `{lane_name}`"),
                    )
                })?;
                let speed_draw = a
                    .speed
                    .ok_or_else(|| err(&format!("{field}.speed"), "a lane agent needs a speed"))?;
                speed_draw
                    .check(&format!("{field}.speed"))
                    .map_err(|(f, r)| err(&f, &r))?;
                let (lo, hi) = match speed_draw {
                    Draw::Fixed(v) => (v, v),
                    Draw::Range([lo, hi]) => (lo, hi),
                };
                if !(lo > 0.0 && hi <= spec.u_max) {
                    return Err(err(
                        &format!("{field}.speed"),
                        "must be > 0 and at most u_max",
                    ));
                }
                let speed = speed_draw.resolve(None);
                let lane = &lanes[li];
                let start = match (&a.start, &a.merge_distance_m) {
                    (Some(s), None) => Vec2::new(s[0], s[1]),
                    (None, Some(md)) => {
                        md.check(&format!("{field}.merge_distance_m"))
                            .map_err(|(f, r)| err(&f, &r))?;
                        lane.at(lane.merge_s - md.resolve(None)).0
                    }
                    _ => {
                        return Err(err(
                            &field,
                            "a lane agent needs exactly one of start, merge_distance_m",
                        ));
                    }
                };
                let tangent = lane.project(start).2;
                draws = Some(LaneDraw {
                    speed: speed_draw,
                    merge_distance_m: if a.start.is_some() {
                        None
                    } else {
                        a.merge_distance_m
                    },
                    explicit_velocity: v0.is_some(),
                    start_speed: a.start_speed,
                });
                if let Some(d) = a.start_speed {
                    if v0.is_some() {
                        return Err(err(
                            &format!("{field}.start_speed"),
                            "give start_velocity or start_speed, not both",
                        ));
                    }
                    d.check(&format!("{field}.start_speed"))
                        .map_err(|(f, r)| err(&f, &r))?;
                    let (lo, hi) = match d {
                        Draw::Fixed(v) => (v, v),
                        Draw::Range([lo, hi]) => (lo, hi),
                    };
                    if !(lo >= 0.0 && hi <= spec.u_max) {
                        return Err(err(
                            &format!("{field}.start_speed"),
                            "must be >= 0 and at most the velocity bound",
                        ));
                    }
                }
                let v_start = a.start_speed.map_or(speed, |d| d.resolve(None));
                (
                    start,
                    v0.unwrap_or(tangent * v_start),
                    Task::Lane { lane: li, speed },
                )
            }
            _ => return Err(err(&field, "needs exactly one of goal, lane")),
        };
        bounded(start, limits.max_position_m, &format!("{field}.start"))?;
        bounded(
            start_velocity,
            limits.max_speed_mps,
            &format!("{field}.start_velocity"),
        )?;
        if let Task::Goal { goal, .. } = &task {
            bounded(*goal, limits.max_position_m, &format!("{field}.goal"))?;
        }
        agents.push(AgentConfig {
            name: a.name.clone(),
            spec,
            start,
            start_velocity,
            task,
            draws,
        });
    }
    if agents.is_empty() {
        return Err(err(
            "agents",
            "a scenario needs at least one agent ([[agents]] or [swap])",
        ));
    }
    let mut seen = std::collections::HashSet::new();
    for a in &agents {
        if !valid_name(&a.name) {
            return Err(err(
                "agents.name",
                &format!(
                    "`{}` is not a valid ROS 2 name (letters, digits, _; not starting with a digit)",
                    a.name
                ),
            ));
        }
        if !seen.insert(a.name.clone()) {
            return Err(err(
                "agents.name",
                &format!("duplicate agent name `{}`", a.name),
            ));
        }
    }
    Ok(Scenario {
        name: raw.name.clone(),
        dt,
        max_steps,
        seed: raw.seed,
        method,
        nominal,
        intervention_threshold: threshold,
        orca_time_horizon_s,
        lanes,
        agents,
        source: String::new(),
        raw,
        origin: origin.to_string(),
    })
}

/// `n` points uniformly in the square `[-side/2, side/2]^2`, pairwise at least `spacing`
/// apart (rejection sampling on a grid of cells of side `spacing`); `None` when the square
/// cannot hold them (after 200 attempts per point).
/// The most area (as a fraction of the square) that a crowd's starts, or its goals, may
/// cover with discs of diameter `min_spacing`: well below random sequential packing's
/// jamming limit (about 0.547), so that the rejection sampler places every agent for any
/// seed, not only the scenario's.
const MAX_CROWD_COVERAGE: f64 = 0.35;

/// A crowd's starts and goals drawn from `seed` (the scenario's seed when it is built, the
/// trial's seed in [`Scenario::for_trial`]).
fn crowd_layout(
    crowd: &RawCrowd,
    seed: u64,
    origin: &str,
) -> Result<Vec<(Vec2, Vec2)>, ScenarioError> {
    let err = |field: &str, reason: &str| field_error(origin, field, reason);
    let positive = |v: f64, field: &str| positive_field(origin, v, field);
    let density = positive(crowd.density, "crowd.density")?;
    let spacing = positive(crowd.min_spacing, "crowd.min_spacing")?;
    let coverage = std::f64::consts::FRAC_PI_4 * density * spacing * spacing;
    if coverage > MAX_CROWD_COVERAGE {
        return Err(err(
            "crowd",
            &format!(
                "density {density} per m^2 with min_spacing {spacing} m covers {:.2} of the \
                 square with spacing discs; at most {MAX_CROWD_COVERAGE} can be drawn \
                 reliably (lower the density or the spacing)",
                coverage
            ),
        ));
    }
    let side = (crowd.agents as f64 / density).sqrt();
    let centre = Vec2::new(crowd.center[0], crowd.center[1]);
    let mut rng = StdRng::seed_from_u64(seed ^ 0xc70d_5eed_0000_0001);
    let starts = scatter(&mut rng, crowd.agents, side, spacing)
        .ok_or_else(|| err("crowd", &crowd_too_dense(crowd, side)))?;
    let goals = scatter(&mut rng, crowd.agents, side, spacing)
        .ok_or_else(|| err("crowd", &crowd_too_dense(crowd, side)))?;
    Ok(starts
        .into_iter()
        .zip(goals)
        .map(|(s0, g0)| (centre + s0, centre + g0))
        .collect())
}

fn scatter(rng: &mut StdRng, n: usize, side: f64, spacing: f64) -> Option<Vec<Vec2>> {
    let half = 0.5 * side;
    let u = Uniform::new(-half, half.max(-half + f64::EPSILON)).ok()?;
    let cells = ((side / spacing).ceil() as usize).max(1);
    if cells.saturating_mul(cells) > 100_000_000 {
        return None;
    }
    let mut grid: Vec<Vec<usize>> = vec![Vec::new(); cells * cells];
    let cell_of = |p: Vec2| -> (usize, usize) {
        let f = |v: f64| (((v + half) / spacing).floor().max(0.0) as usize).min(cells - 1);
        (f(p.x), f(p.y))
    };
    let mut out: Vec<Vec2> = Vec::with_capacity(n);
    for _ in 0..n {
        let mut placed = false;
        for _ in 0..200 {
            let p = Vec2::new(u.sample(rng), u.sample(rng));
            let (cx, cy) = cell_of(p);
            let clear = (cy.saturating_sub(1)..=(cy + 1).min(cells - 1)).all(|y| {
                (cx.saturating_sub(1)..=(cx + 1).min(cells - 1)).all(|x| {
                    grid[y * cells + x]
                        .iter()
                        .all(|&k| (out[k] - p).norm() >= spacing)
                })
            });
            if clear {
                grid[cy * cells + cx].push(out.len());
                out.push(p);
                placed = true;
                break;
            }
        }
        if !placed {
            return None;
        }
    }
    Some(out)
}

fn crowd_too_dense(crowd: &RawCrowd, side: f64) -> String {
    format!(
        "cannot place {} agents {} m apart in a {side:.1} m square (density {} per m^2): \
         lower crowd.density or crowd.min_spacing",
        crowd.agents, crowd.min_spacing, crowd.density
    )
}

/// Whether `name` is usable as a ROS 2 namespace token.
pub fn valid_name(name: &str) -> bool {
    let mut chars = name.chars();
    match chars.next() {
        Some(c) if c.is_ascii_alphabetic() || c == '_' => {}
        _ => return false,
    }
    chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

impl crate::model::Mission for Scenario {
    fn dt(&self) -> f64 {
        self.dt
    }
    fn max_steps(&self) -> u64 {
        self.max_steps
    }
    fn agent_count(&self) -> usize {
        self.agents.len()
    }
    fn spec(&self, i: usize) -> &AgentSpec {
        &self.agents[i].spec
    }
    fn start(&self, i: usize) -> (Vec2, Vec2) {
        (self.agents[i].start, self.agents[i].start_velocity)
    }
    fn task(&self, i: usize) -> Option<&Task> {
        self.agents.get(i).map(|a| &a.task)
    }
    fn lanes(&self) -> &[Lane] {
        &self.lanes
    }
    fn nominal_params(&self) -> &NominalParams {
        &self.nominal
    }
}
