//! The one place that decides whether a message from outside the process may be used.
//!
//! Every number that arrives over DDS (odometry, agent specifications, velocity
//! commands) passes through here before the core sees it. A rejected message is never
//! used: the caller keeps its last good value and counts the rejection in a
//! [`RejectCounter`], which also rate-limits the warnings the nodes send to `/rosout`.
//!
//! The checks are deliberately tighter than "finite": a position of 1e300 m is finite,
//! but squaring it overflows, and the pairwise risk of method.md would turn into an
//! infinity or a NaN. Inside the [`Limits`] every pairwise term of the method stays
//! finite (|d|^2 <= 4e12 m^2, g h <= 4e18, d^T S d <= 1.6e19), so an accepted observation
//! cannot become a non-finite command.

use crate::model::{AgentSpec, Dynamics, Mat2, SpecError, Vec2};
use crate::msgs::{AccelStamped, AgentSpecMsg, Odometry, TwistStamped};
use crate::qp::Bounds;
use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::time::{Duration, Instant};

/// The magnitudes beyond which a finite value is still refused as absurd.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Largest accepted distance of a position from the origin (m).
    pub max_position_m: f64,
    /// Largest accepted speed (m/s): velocities, velocity bounds and noise means.
    pub max_speed_mps: f64,
    /// Largest accepted safety radius (m); radii must also be > 0.
    pub max_radius_m: f64,
    /// Largest accepted CBF gain (1/s), `gamma2` of a double integrator included.
    pub max_gamma: f64,
    /// Largest accepted acceleration bound `a_max` of a double integrator (m/s^2).
    pub max_accel_mps2: f64,
    /// Largest accepted control period `dt` of a double integrator (s).
    pub max_period_s: f64,
    /// Largest accepted loss offset `c` (risks sum `c` over every pair, so it must stay
    /// far from overflow).
    pub max_offset: f64,
}

impl Default for Limits {
    /// 1e6 m, 1e3 m/s, 1e3 m, 1e6 1/s, 1e4 m/s^2, 60 s, c <= 1e9.
    fn default() -> Self {
        Self {
            max_position_m: 1e6,
            max_speed_mps: 1e3,
            max_radius_m: 1e3,
            max_gamma: 1e6,
            max_accel_mps2: 1e4,
            max_period_s: 60.0,
            max_offset: 1e9,
        }
    }
}

/// The kind of a rejection, for counting (see [`RejectCounter`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Reason {
    /// A NaN or an infinity.
    NonFinite,
    /// A finite value beyond its [`Limits`].
    TooLarge,
    /// A specification that [`AgentSpec::validate`] refuses.
    InvalidSpec,
    /// The velocity bound given to [`command`] is not finite and > 0.
    InvalidBound,
    /// Not a rejection: a command outside the box that was clamped into it.
    Clamped,
    /// Fields that do not fit together (ragged arrays, unknown codes or names).
    Malformed,
}

impl Reason {
    /// A short lowercase name (`non_finite`, `too_large`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            Reason::NonFinite => "non_finite",
            Reason::TooLarge => "too_large",
            Reason::InvalidSpec => "invalid_spec",
            Reason::InvalidBound => "invalid_bound",
            Reason::Clamped => "clamped",
            Reason::Malformed => "malformed",
        }
    }
}

impl fmt::Display for Reason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Why a message was refused; names the field (as a path into the message) and the
/// reason.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum InputError {
    /// A number is NaN or infinite.
    #[error("{field} is not finite ({value})")]
    NonFinite {
        /// The field, e.g. `pose.pose.position.x`.
        field: &'static str,
        /// The value found.
        value: f64,
    },
    /// A finite magnitude beyond its limit.
    #[error("{field} has magnitude {value:e}, beyond the limit {limit:e}")]
    TooLarge {
        /// The field, e.g. `twist.twist.linear`.
        field: &'static str,
        /// The magnitude found (a vector's length, or a number's absolute value).
        value: f64,
        /// The limit it exceeds.
        limit: f64,
    },
    /// The specification is out of its range (see [`AgentSpec::validate`]; its reason
    /// starts with the field's name).
    #[error("{reason}")]
    InvalidSpec {
        /// The field, e.g. `radius` or `noise_cov`.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The receiver's own velocity bound is unusable (a bug upstream, never input).
    #[error("velocity bound u_max must be finite and > 0, got {0}")]
    InvalidBound(f64),
    /// The receiver's own command box is unusable (a bug upstream, never input).
    #[error("command box must be finite and not empty, got {0:?}")]
    InvalidBox(Bounds),
    /// Fields that do not fit together (ragged arrays, unknown codes or names).
    #[error("{0}")]
    Malformed(String),
}

impl InputError {
    /// The field the error is about (`""` for [`InputError::InvalidBound`]).
    pub fn field(&self) -> &'static str {
        match self {
            InputError::NonFinite { field, .. }
            | InputError::TooLarge { field, .. }
            | InputError::InvalidSpec { field, .. } => field,
            InputError::InvalidBound(_) | InputError::InvalidBox(_) | InputError::Malformed(_) => {
                ""
            }
        }
    }

    /// The kind of this rejection, for counting.
    pub fn reason(&self) -> Reason {
        match self {
            InputError::NonFinite { .. } => Reason::NonFinite,
            InputError::TooLarge { .. } => Reason::TooLarge,
            InputError::InvalidSpec { .. } => Reason::InvalidSpec,
            InputError::InvalidBound(_) | InputError::InvalidBox(_) => Reason::InvalidBound,
            InputError::Malformed(_) => Reason::Malformed,
        }
    }
}

/// A finite planar vector no longer than `limit`; `fields` names its x and y components
/// and `name` the vector.
fn bounded_vec2(
    x: f64,
    y: f64,
    fields: [&'static str; 2],
    name: &'static str,
    limit: f64,
) -> Result<Vec2, InputError> {
    for (field, value) in fields.into_iter().zip([x, y]) {
        if !value.is_finite() {
            return Err(InputError::NonFinite { field, value });
        }
    }
    let v = Vec2::new(x, y);
    // `norm` of two finite doubles can overflow only past ~1.3e154, far beyond any limit,
    // and then it is +inf, which the comparison below refuses too.
    let len = v.norm();
    if len.is_nan() || len > limit {
        return Err(InputError::TooLarge {
            field: name,
            value: len,
            limit,
        });
    }
    Ok(v)
}

/// Position and velocity (m, m/s) of an agent's odometry, if both may be used.
///
/// Position is `pose.pose.position` x/y, velocity `twist.twist.linear` x/y; z components,
/// the orientation and the covariances are not used and not checked. Refuses NaN and
/// infinities, positions farther than `limits.max_position_m` from the origin and speeds
/// above `limits.max_speed_mps`.
pub fn odometry_state(msg: &Odometry, limits: &Limits) -> Result<(Vec2, Vec2), InputError> {
    let p = &msg.pose.pose.position;
    let position = bounded_vec2(
        p.x,
        p.y,
        ["pose.pose.position.x", "pose.pose.position.y"],
        "pose.pose.position",
        limits.max_position_m,
    )?;
    let v = &msg.twist.twist.linear;
    let velocity = bounded_vec2(
        v.x,
        v.y,
        ["twist.twist.linear.x", "twist.twist.linear.y"],
        "twist.twist.linear",
        limits.max_speed_mps,
    )?;
    Ok((position, velocity))
}

/// The specification an `AgentSpec` message carries, if it may be used, within the
/// default [`Limits`] (see [`agent_spec_within`]).
pub fn agent_spec(msg: &AgentSpecMsg) -> Result<AgentSpec, InputError> {
    agent_spec_within(msg, &Limits::default())
}

/// The specification an `AgentSpec` message carries, if it may be used.
///
/// Everything [`AgentSpec::validate`] checks (finite; radius, gamma, u_max > 0; noise
/// covariance symmetric positive semi-definite; a double integrator's a_max, gamma2 and
/// dt finite and > 0), and in addition the magnitudes: radius below
/// `limits.max_radius_m`, gamma (and gamma2) at most `limits.max_gamma`, u_max and
/// |noise_mean| at most `limits.max_speed_mps`, noise variances at most
/// `limits.max_speed_mps^2`, a_max at most `limits.max_accel_mps2`, dt at most
/// `limits.max_period_s`. `noise_cov` is row-major. `dynamics` must be one of the
/// message's constants; a single integrator's a_max, gamma2 and dt must be 0 (what the
/// message definition says), so that no bound is silently dropped.
pub fn agent_spec_within(msg: &AgentSpecMsg, limits: &Limits) -> Result<AgentSpec, InputError> {
    let c = msg.noise_cov.0;
    let [mx, my] = msg.noise_mean.0;
    let dynamics = match msg.dynamics {
        AgentSpecMsg::SINGLE_INTEGRATOR => {
            for (field, v) in [("a_max", msg.a_max), ("gamma2", msg.gamma2), ("dt", msg.dt)] {
                if v != 0.0 {
                    return Err(InputError::InvalidSpec {
                        field,
                        reason: format!(
                            "{field} must be 0 for a single integrator (dynamics \
                             SINGLE_INTEGRATOR), got {v}"
                        ),
                    });
                }
            }
            Dynamics::Single
        }
        AgentSpecMsg::DOUBLE_INTEGRATOR => Dynamics::Double {
            a_max: msg.a_max,
            gamma2: msg.gamma2,
            dt: msg.dt,
        },
        code => {
            return Err(InputError::InvalidSpec {
                field: "dynamics",
                reason: format!(
                    "dynamics must be {} (SINGLE_INTEGRATOR) or {} (DOUBLE_INTEGRATOR), got \
                     {code}",
                    AgentSpecMsg::SINGLE_INTEGRATOR,
                    AgentSpecMsg::DOUBLE_INTEGRATOR
                ),
            });
        }
    };
    let spec = AgentSpec {
        radius: msg.radius,
        gamma: msg.gamma,
        u_max: msg.u_max,
        noise_mean: Vec2::new(mx, my),
        noise_cov: Mat2::new(c[0], c[1], c[2], c[3]),
        dynamics,
    };
    spec_within_limits(&spec, limits)?;
    Ok(spec)
}

/// Whether `spec` may be used: [`AgentSpec::validate`], and its magnitudes within
/// `limits` (see [`agent_spec_within`]). For specifications from any source (messages,
/// snapshots).
pub fn spec_within_limits(spec: &AgentSpec, limits: &Limits) -> Result<(), InputError> {
    spec.validate().map_err(|e| InputError::InvalidSpec {
        field: e.field,
        reason: e.to_string(),
    })?;
    // validate() guarantees finite, positive radius/gamma/u_max and a finite PSD
    // covariance; only the magnitudes are left to check.
    let too_large = |field, value: f64, limit: f64| {
        if value <= limit {
            Ok(())
        } else {
            Err(InputError::TooLarge {
                field,
                value,
                limit,
            })
        }
    };
    if spec.radius >= limits.max_radius_m {
        return Err(InputError::TooLarge {
            field: "radius",
            value: spec.radius,
            limit: limits.max_radius_m,
        });
    }
    too_large("gamma", spec.gamma, limits.max_gamma)?;
    too_large("u_max", spec.u_max, limits.max_speed_mps)?;
    too_large("noise_mean", spec.noise_mean.norm(), limits.max_speed_mps)?;
    let max_var = limits.max_speed_mps * limits.max_speed_mps;
    // For a PSD matrix the diagonal bounds every entry: |s_xy| <= sqrt(s_xx s_yy).
    let c = &spec.noise_cov;
    too_large("noise_cov", c[(0, 0)].max(c[(1, 1)]), max_var)?;
    if let Dynamics::Double { a_max, gamma2, dt } = spec.dynamics {
        too_large("a_max", a_max, limits.max_accel_mps2)?;
        too_large("gamma2", gamma2, limits.max_gamma)?;
        too_large("dt", dt, limits.max_period_s)?;
        // dt divides the velocity bound in the acceleration box: a tiny one overflows it.
        if dt < 1e-6 {
            return Err(InputError::InvalidSpec {
                field: "dt",
                reason: format!("dt must be at least 1e-6 s, got {dt}"),
            });
        }
    }
    Ok(())
}

/// The method's parameters as they come from outside the process, before any check: a
/// scenario file's `[method]`, a `riskshare step` snapshot's `params`, an agent's
/// settings (command line, ROS parameters) or a recorded `RiskState`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MethodInput {
    /// CVaR level.
    pub alpha: f64,
    /// Loss offset.
    pub c: f64,
    /// Share rule.
    pub allocation: crate::model::Allocation,
    /// Share gate (m^2/s).
    pub share_gate: f64,
    /// Sensing range (m), `None` for full observation.
    pub sensing_range: Option<f64>,
    /// Split.
    pub split: crate::model::Split,
    /// Relaxation.
    pub relaxation: crate::model::Relaxation,
}

/// The one validation path of the method's parameters, whatever their source (see
/// [`MethodInput`]): the model's own ranges (alpha in (0, 1), c >= 0, share gate > 0)
/// and `limits` (c at most `max_offset`, beyond which the pairwise terms overflow; a
/// sensing range finite, > 0 and at most twice `max_position_m`). The error names the
/// field as the parameters call it; callers prefix where it came from.
pub fn method(raw: &MethodInput, limits: &Limits) -> Result<crate::model::MethodParams, SpecError> {
    let params = crate::model::MethodParams::new(raw.alpha, raw.c, raw.allocation)?
        .with_share_gate(raw.share_gate)?
        .with_split(raw.split)
        .with_relaxation(raw.relaxation)
        .with_sensing_range(raw.sensing_range);
    if params.c > limits.max_offset {
        return Err(SpecError::new(
            "c",
            format!("must be at most {:e}, got {}", limits.max_offset, params.c),
        ));
    }
    if let Some(r) = params.sensing_range
        && !(r.is_finite() && r > 0.0 && r <= 2.0 * limits.max_position_m)
    {
        return Err(SpecError::new(
            "sensing_range",
            format!(
                "must be finite, > 0 and at most {:e} m, got {r}",
                2.0 * limits.max_position_m
            ),
        ));
    }
    Ok(params)
}

/// A velocity command as the simulator may apply it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CheckedCommand {
    /// The planar velocity (m/s), inside the box `|u_k| <= u_max`.
    pub velocity: Vec2,
    /// Whether the command was outside the box and has been clamped into it (count it
    /// as [`Reason::Clamped`]).
    pub clamped: bool,
}

/// The planar velocity of a `cmd_vel` message, as the simulator may apply it to an agent
/// with velocity bound `u_max` (m/s, per axis).
///
/// A non-finite `twist.linear.x` or `.y` is refused; a finite command outside the box is
/// clamped into it per axis and marked `clamped`. z and the angular part are ignored.
pub fn command(msg: &TwistStamped, u_max: f64) -> Result<CheckedCommand, InputError> {
    if !(u_max.is_finite() && u_max > 0.0) {
        return Err(InputError::InvalidBound(u_max));
    }
    let l = &msg.twist.linear;
    let (velocity, clamped) = clamped_planar(
        [("twist.linear.x", l.x), ("twist.linear.y", l.y)],
        &Bounds::symmetric(u_max),
    )?;
    Ok(CheckedCommand { velocity, clamped })
}

/// The planar command `(x, y)` (each named by its field) clamped per axis into `bx`, and
/// whether that changed it; a non-finite component is refused. What [`command`] and
/// [`accel_command`] share.
fn clamped_planar(
    fields: [(&'static str, f64); 2],
    bx: &Bounds,
) -> Result<(Vec2, bool), InputError> {
    for (field, value) in fields {
        if !value.is_finite() {
            return Err(InputError::NonFinite { field, value });
        }
    }
    let given = Vec2::new(fields[0].1, fields[1].1);
    let inside = bx.clamp(given);
    Ok((inside, inside != given))
}

/// An acceleration command as the simulator may apply it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CheckedAccel {
    /// The planar acceleration (m/s^2), inside the box it was checked against.
    pub acceleration: Vec2,
    /// Whether the command was outside the box and has been clamped into it (count it
    /// as [`Reason::Clamped`]).
    pub clamped: bool,
}

/// The planar acceleration of a `cmd_accel` message, as the simulator may apply it to a
/// double-integrator agent whose command box at this step is `bx`
/// ([`crate::qp::command_box`]: `|u_k| <= a_max` intersected with the next
/// step's velocity bound, so not symmetric in general).
///
/// A non-finite `accel.linear.x` or `.y` is refused; a finite command outside the box
/// is clamped into it per axis and marked `clamped`. z and the angular part are ignored.
pub fn accel_command(msg: &AccelStamped, bx: &Bounds) -> Result<CheckedAccel, InputError> {
    if !bx.is_valid() {
        return Err(InputError::InvalidBox(*bx));
    }
    let l = &msg.accel.linear;
    let (acceleration, clamped) =
        clamped_planar([("accel.linear.x", l.x), ("accel.linear.y", l.y)], bx)?;
    Ok(CheckedAccel {
        acceleration,
        clamped,
    })
}

/// Counts refused (and clamped) messages per topic and reason, and rate-limits the
/// warnings about them: at most one warning per `period` per topic.
#[derive(Clone, Debug)]
pub struct RejectCounter {
    period: Duration,
    counts: BTreeMap<(String, Reason), u64>,
    /// Per topic: when the last warning went out, and how many events came since.
    warned: HashMap<String, (Instant, u64)>,
}

impl Default for RejectCounter {
    /// One warning per topic every 5 s.
    fn default() -> Self {
        Self::new(Duration::from_secs(5))
    }
}

impl RejectCounter {
    /// A counter that allows one warning per topic every `period`.
    pub fn new(period: Duration) -> Self {
        Self {
            period,
            counts: BTreeMap::new(),
            warned: HashMap::new(),
        }
    }

    /// Counts one event on `topic`, without deciding about a warning.
    pub fn record(&mut self, topic: &str, reason: Reason) {
        *self.counts.entry((topic.to_string(), reason)).or_default() += 1;
    }

    /// Whether a warning about `topic` may go out at `now`: true for the first call on
    /// a topic and then again once `period` has passed since the last true answer.
    pub fn should_warn(&mut self, topic: &str, now: Instant) -> bool {
        match self.warned.get_mut(topic) {
            Some((last, since)) => {
                if now.saturating_duration_since(*last) >= self.period {
                    *last = now;
                    *since = 0;
                    true
                } else {
                    *since += 1;
                    false
                }
            }
            None => {
                self.warned.insert(topic.to_string(), (now, 0));
                true
            }
        }
    }

    /// Counts `err` on `topic` and returns the warning line to log, if one may go out at
    /// `now` (it tells how many were suppressed since the last one).
    pub fn reject(&mut self, topic: &str, err: &InputError, now: Instant) -> Option<String> {
        self.record(topic, err.reason());
        let suppressed = self.warned.get(topic).map_or(0, |(_, since)| *since);
        self.should_warn(topic, now).then(|| {
            let mut line = format!("rejected a message on {topic}: {err}");
            if suppressed > 0 {
                line += &format!(" ({suppressed} more suppressed since the last warning)");
            }
            line
        })
    }

    /// How many events of `reason` were counted on `topic`.
    pub fn count(&self, topic: &str, reason: Reason) -> u64 {
        self.counts
            .get(&(topic.to_string(), reason))
            .copied()
            .unwrap_or(0)
    }

    /// How many events were counted in all, clamps included.
    pub fn total(&self) -> u64 {
        self.counts.values().sum()
    }

    /// Every (topic, reason, count), sorted by topic then reason.
    pub fn counts(&self) -> impl Iterator<Item = (&str, Reason, u64)> + '_ {
        self.counts
            .iter()
            .map(|((topic, reason), n)| (topic.as_str(), *reason, *n))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bag::convert;
    use crate::controller;
    use crate::model::{AgentObs, Allocation, MethodParams};
    use proptest::prelude::*;

    fn good_spec() -> AgentSpec {
        AgentSpec {
            radius: 0.4,
            gamma: 1.5,
            u_max: 1.0,
            noise_mean: Vec2::new(0.01, -0.02),
            noise_cov: Mat2::new(1e-4, 2e-5, 2e-5, 3e-4),
            dynamics: Default::default(),
        }
    }

    fn good_spec_msg() -> AgentSpecMsg {
        convert::spec_msg("agent_0", 0, &good_spec())
    }

    fn input() -> MethodInput {
        MethodInput {
            alpha: 0.95,
            c: 1.0,
            allocation: Allocation::Gated,
            share_gate: 0.1,
            sensing_range: None,
            split: crate::model::Split::RelClip,
            relaxation: crate::model::Relaxation::Staged,
        }
    }

    #[test]
    fn every_rejected_method_value_is_named_by_its_field_not_guessed_from_the_message() {
        let limits = Limits::default();
        assert_eq!(method(&input(), &limits).map(|m| m.alpha), Ok(0.95));
        type Spoil = fn(&mut MethodInput);
        let cases: [(&str, Spoil); 6] = [
            ("alpha", |m| m.alpha = 1.0),
            ("c", |m| m.c = -1.0),
            ("c", |m| m.c = 1e300),
            ("share_gate", |m| m.share_gate = 0.0),
            ("sensing_range", |m| m.sensing_range = Some(f64::NAN)),
            ("sensing_range", |m| m.sensing_range = Some(1e12)),
        ];
        for (field, spoil) in cases {
            let mut raw = input();
            spoil(&mut raw);
            let e = method(&raw, &limits).expect_err(field);
            assert_eq!(e.field, field, "{e}");
            assert!(e.to_string().starts_with(field), "{e}");
        }
    }

    #[test]
    fn a_refused_spec_names_its_field() {
        let mut s = good_spec();
        s.noise_cov = Mat2::new(1e-4, 2e-5, 0.0, 3e-4);
        let e = spec_within_limits(&s, &Limits::default()).expect_err("asymmetric");
        assert_eq!(e.field(), "noise_cov", "{e}");
        let mut s = good_spec();
        s.u_max = -1.0;
        assert_eq!(s.validate().expect_err("negative").field, "u_max");
    }

    fn odom(p: (f64, f64), v: (f64, f64)) -> Odometry {
        convert::odometry("agent_0", 0, Vec2::new(p.0, p.1), Vec2::new(v.0, v.1))
    }

    fn cmd(x: f64, y: f64) -> TwistStamped {
        convert::command(0, Vec2::new(x, y))
    }

    #[test]
    fn good_odometry_gives_position_and_velocity_and_ignores_z() {
        let mut m = odom((1.0, -2.0), (0.5, 0.25));
        m.pose.pose.position.z = 7.0;
        m.twist.twist.linear.z = f64::NAN;
        assert_eq!(
            odometry_state(&m, &Limits::default()),
            Ok((Vec2::new(1.0, -2.0), Vec2::new(0.5, 0.25)))
        );
    }

    #[test]
    fn odometry_with_nan_or_infinite_component_is_refused_naming_it() {
        let limits = Limits::default();
        type SetOdom = fn(&mut Odometry, f64);
        let cases: [(SetOdom, &str); 4] = [
            (|m, v| m.pose.pose.position.x = v, "pose.pose.position.x"),
            (|m, v| m.pose.pose.position.y = v, "pose.pose.position.y"),
            (|m, v| m.twist.twist.linear.x = v, "twist.twist.linear.x"),
            (|m, v| m.twist.twist.linear.y = v, "twist.twist.linear.y"),
        ];
        for (set, name) in cases {
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                let mut m = odom((0.0, 0.0), (0.0, 0.0));
                set(&mut m, bad);
                match odometry_state(&m, &limits) {
                    Err(InputError::NonFinite { field, .. }) => assert_eq!(field, name),
                    other => panic!("{name} = {bad}: {other:?}"),
                }
            }
        }
    }

    #[test]
    fn odometry_beyond_the_limits_is_refused_as_too_large() {
        let limits = Limits::default();
        let e = odometry_state(&odom((8e5, 8e5), (0.0, 0.0)), &limits).expect_err("far");
        assert_eq!(e.reason(), Reason::TooLarge);
        assert!(e.to_string().contains("pose.pose.position"), "{e}");
        let e = odometry_state(&odom((0.0, 0.0), (0.0, -1001.0)), &limits).expect_err("fast");
        assert!(matches!(
            e,
            InputError::TooLarge {
                field: "twist.twist.linear",
                ..
            }
        ));
        // On the limit is still fine.
        assert!(odometry_state(&odom((1e6, 0.0), (0.0, 1e3)), &limits).is_ok());
        let tight = Limits {
            max_position_m: 10.0,
            ..limits
        };
        assert!(odometry_state(&odom((10.5, 0.0), (0.0, 0.0)), &tight).is_err());
    }

    #[test]
    fn a_valid_spec_message_gives_the_spec_it_was_made_from() {
        assert_eq!(agent_spec(&good_spec_msg()), Ok(good_spec()));
    }

    fn good_di_spec() -> AgentSpec {
        AgentSpec {
            dynamics: Dynamics::Double {
                a_max: 4.0,
                gamma2: 1.0,
                dt: 0.05,
            },
            u_max: 30.0,
            ..good_spec()
        }
    }

    #[test]
    fn a_double_integrator_spec_message_gives_its_dynamics_and_bounds_back() {
        let msg = convert::spec_msg("V1", 0, &good_di_spec());
        assert_eq!(msg.dynamics, AgentSpecMsg::DOUBLE_INTEGRATOR);
        assert_eq!(agent_spec(&msg), Ok(good_di_spec()));
    }

    #[test]
    fn unknown_dynamics_and_out_of_range_double_integrator_fields_are_refused_by_name() {
        type Mutate = fn(&mut AgentSpecMsg);
        let di = || convert::spec_msg("V1", 0, &good_di_spec());
        let cases: Vec<(AgentSpecMsg, Mutate, &str, Reason)> = vec![
            (di(), |m| m.dynamics = 2, "dynamics", Reason::InvalidSpec),
            (di(), |m| m.dynamics = 255, "dynamics", Reason::InvalidSpec),
            (di(), |m| m.a_max = 0.0, "a_max", Reason::InvalidSpec),
            (di(), |m| m.a_max = f64::NAN, "a_max", Reason::InvalidSpec),
            (di(), |m| m.a_max = 2e4, "a_max", Reason::TooLarge),
            (di(), |m| m.gamma2 = -1.0, "gamma2", Reason::InvalidSpec),
            (
                di(),
                |m| m.gamma2 = f64::INFINITY,
                "gamma2",
                Reason::InvalidSpec,
            ),
            (di(), |m| m.gamma2 = 2e6, "gamma2", Reason::TooLarge),
            (di(), |m| m.dt = 0.0, "dt", Reason::InvalidSpec),
            (di(), |m| m.dt = 61.0, "dt", Reason::TooLarge),
            // A single integrator carries no double-integrator bounds.
            (
                good_spec_msg(),
                |m| m.a_max = 4.0,
                "a_max",
                Reason::InvalidSpec,
            ),
            (
                good_spec_msg(),
                |m| m.gamma2 = 1.0,
                "gamma2",
                Reason::InvalidSpec,
            ),
            (
                good_spec_msg(),
                |m| m.dt = f64::NAN,
                "dt",
                Reason::InvalidSpec,
            ),
        ];
        for (k, (mut m, mutate, name, reason)) in cases.into_iter().enumerate() {
            mutate(&mut m);
            let e = agent_spec(&m).expect_err(&format!("case {k} ({name}) accepted"));
            assert_eq!((e.field(), e.reason()), (name, reason), "case {k}: {e}");
            assert!(e.to_string().contains(name), "case {k}: {e}");
        }
    }

    #[test]
    fn an_acceleration_is_clamped_into_the_asymmetric_box_and_non_finite_ones_refused() {
        // v_x = 29.9 with v_max 30, a_max 4, dt 0.05: the next step's velocity bound
        // leaves u_x <= (30 - 29.9) / 0.05 = 2, tighter than a_max; u_y in [-4, 4].
        let obs = AgentObs {
            id: 0,
            position: Vec2::zeros(),
            velocity: Vec2::new(29.9, -1.0),
            spec: good_di_spec(),
        };
        let bx = crate::qp::command_box(&obs);
        assert!((bx.hi.x - 2.0).abs() < 1e-9 && bx.lo.x == -4.0, "{bx:?}");
        let acc = |x, y| convert::accel_command(0, Vec2::new(x, y));
        let inside = accel_command(&acc(1.0, -3.0), &bx).expect("finite");
        assert_eq!(
            (inside.acceleration, inside.clamped),
            (Vec2::new(1.0, -3.0), false)
        );
        let out = accel_command(&acc(3.0, -5.0), &bx).expect("finite");
        assert_eq!(out.acceleration, Vec2::new(bx.hi.x, -4.0));
        assert!(out.clamped);
        let e = accel_command(&acc(f64::NAN, 0.0), &bx).expect_err("nan");
        assert_eq!(
            (e.field(), e.reason()),
            ("accel.linear.x", Reason::NonFinite)
        );
        let empty = Bounds {
            lo: Vec2::new(1.0, 0.0),
            hi: Vec2::new(0.0, 0.0),
        };
        assert_eq!(
            accel_command(&acc(0.0, 0.0), &empty).map_err(|e| e.reason()),
            Err(Reason::InvalidBound)
        );
    }

    #[test]
    fn every_out_of_range_spec_field_is_refused_naming_the_field() {
        type Mutate = fn(&mut AgentSpecMsg);
        let cases: Vec<(Mutate, &str, Reason)> = vec![
            (|m| m.radius = -0.1, "radius", Reason::InvalidSpec),
            (|m| m.radius = 0.0, "radius", Reason::InvalidSpec),
            (|m| m.radius = f64::NAN, "radius", Reason::InvalidSpec),
            (|m| m.radius = 1e3, "radius", Reason::TooLarge),
            (|m| m.gamma = 0.0, "gamma", Reason::InvalidSpec),
            (|m| m.gamma = f64::INFINITY, "gamma", Reason::InvalidSpec),
            (|m| m.gamma = 2e6, "gamma", Reason::TooLarge),
            (|m| m.u_max = -1.0, "u_max", Reason::InvalidSpec),
            (|m| m.u_max = 1e4, "u_max", Reason::TooLarge),
            (
                |m| m.noise_mean.0[1] = f64::NAN,
                "noise_mean",
                Reason::InvalidSpec,
            ),
            (|m| m.noise_mean.0[0] = 2e3, "noise_mean", Reason::TooLarge),
            (
                |m| m.noise_cov.0[3] = f64::NAN,
                "noise_cov",
                Reason::InvalidSpec,
            ),
            // asymmetric
            (|m| m.noise_cov.0[1] = 0.5, "noise_cov", Reason::InvalidSpec),
            // negative variance
            (
                |m| m.noise_cov.0[0] = -1e-4,
                "noise_cov",
                Reason::InvalidSpec,
            ),
            // symmetric, positive diagonal, but indefinite (det < 0)
            (
                |m| m.noise_cov.0 = [1e-4, 1.0, 1.0, 1e-4],
                "noise_cov",
                Reason::InvalidSpec,
            ),
            (
                |m| m.noise_cov.0 = [2e6, 0.0, 0.0, 1.0],
                "noise_cov",
                Reason::TooLarge,
            ),
        ];
        for (k, (mutate, name, reason)) in cases.into_iter().enumerate() {
            let mut m = good_spec_msg();
            mutate(&mut m);
            let e = agent_spec(&m).expect_err(&format!("case {k} ({name}) accepted"));
            assert_eq!(e.reason(), reason, "case {k}: {e}");
            let field = match &e {
                InputError::InvalidSpec { field, .. } | InputError::TooLarge { field, .. } => {
                    *field
                }
                other => panic!("case {k}: {other:?}"),
            };
            assert_eq!(field, name, "case {k}: {e}");
        }
    }

    #[test]
    fn commands_inside_the_box_pass_unchanged_and_outside_are_clamped() {
        assert_eq!(
            command(&cmd(0.5, -1.0), 1.0),
            Ok(CheckedCommand {
                velocity: Vec2::new(0.5, -1.0),
                clamped: false
            })
        );
        assert_eq!(
            command(&cmd(3.0, -1e300), 1.0),
            Ok(CheckedCommand {
                velocity: Vec2::new(1.0, -1.0),
                clamped: true
            })
        );
    }

    #[test]
    fn non_finite_commands_and_unusable_bounds_are_refused() {
        for (x, y, name) in [
            (f64::NAN, 0.0, "twist.linear.x"),
            (0.0, f64::NEG_INFINITY, "twist.linear.y"),
        ] {
            assert_eq!(
                command(&cmd(x, y), 1.0).map_err(|e| match e {
                    InputError::NonFinite { field, .. } => field,
                    _ => "other",
                }),
                Err(name)
            );
        }
        for u_max in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert_eq!(
                command(&cmd(0.0, 0.0), u_max).map_err(|e| e.reason()),
                Err(Reason::InvalidBound)
            );
        }
    }

    #[test]
    fn counter_counts_per_topic_and_reason() {
        let mut c = RejectCounter::default();
        c.record("/a/odom", Reason::NonFinite);
        c.record("/a/odom", Reason::NonFinite);
        c.record("/a/odom", Reason::TooLarge);
        c.record("/b/cmd_vel", Reason::Clamped);
        assert_eq!(c.count("/a/odom", Reason::NonFinite), 2);
        assert_eq!(c.count("/a/odom", Reason::TooLarge), 1);
        assert_eq!(c.count("/a/odom", Reason::Clamped), 0);
        assert_eq!(c.count("/b/cmd_vel", Reason::Clamped), 1);
        assert_eq!(c.total(), 4);
        let all: Vec<_> = c.counts().collect();
        assert_eq!(
            all,
            vec![
                ("/a/odom", Reason::NonFinite, 2),
                ("/a/odom", Reason::TooLarge, 1),
                ("/b/cmd_vel", Reason::Clamped, 1)
            ]
        );
    }

    #[test]
    fn warnings_go_out_at_most_once_per_period_per_topic() {
        let mut c = RejectCounter::new(Duration::from_secs(2));
        let t0 = Instant::now();
        let at = |ms| t0 + Duration::from_millis(ms);
        assert!(c.should_warn("/a/odom", at(0)));
        assert!(!c.should_warn("/a/odom", at(1)));
        assert!(!c.should_warn("/a/odom", at(1999)));
        // Another topic has its own budget.
        assert!(c.should_warn("/b/odom", at(1000)));
        assert!(c.should_warn("/a/odom", at(2000)));
        assert!(!c.should_warn("/a/odom", at(3999)));
        assert!(!c.should_warn("/b/odom", at(2999)));
        assert!(c.should_warn("/b/odom", at(3000)));
        // A clock that goes backwards does not open the gate.
        assert!(!c.should_warn("/a/odom", t0));
    }

    #[test]
    fn reject_counts_every_message_and_reports_the_suppressed_ones() {
        let mut c = RejectCounter::new(Duration::from_secs(1));
        let t0 = Instant::now();
        let e = InputError::NonFinite {
            field: "pose.pose.position.x",
            value: f64::NAN,
        };
        let first = c.reject("/a/odom", &e, t0).expect("first warns");
        assert!(first.contains("/a/odom") && first.contains("pose.pose.position.x"));
        assert!(!first.contains("suppressed"), "{first}");
        for k in 1..=3 {
            assert_eq!(c.reject("/a/odom", &e, t0 + Duration::from_millis(k)), None);
        }
        let next = c
            .reject("/a/odom", &e, t0 + Duration::from_secs(1))
            .expect("period passed");
        assert!(next.contains("3 more suppressed"), "{next}");
        assert_eq!(c.count("/a/odom", Reason::NonFinite), 5);
    }

    /// Any double, with NaN, the infinities, huge and tiny values all likely, and a good
    /// share of small ordinary values so that some inputs are accepted.
    fn wild() -> impl Strategy<Value = f64> {
        prop_oneof![
            4 => -10.0..10.0f64,
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
            1 => Just(f64::NEG_INFINITY),
            1 => Just(0.0),
            1 => Just(-0.0),
            2 => any::<f64>(),
            1 => prop::sample::select(vec![1e3, 1e6, 1e150, 1e300, f64::MAX, f64::MIN_POSITIVE]),
        ]
    }

    /// A positive magnitude, log-uniform between 1e-6 and `10^max_exp`.
    fn magnitude(max_exp: f64) -> impl Strategy<Value = f64> {
        (-6.0..max_exp).prop_map(|e: f64| 10f64.powf(e))
    }

    /// A signed value up to `10^max_exp` in magnitude, or (one time in eight) wild.
    fn signed(max_exp: f64) -> impl Strategy<Value = f64> {
        prop_oneof![
            7 => (magnitude(max_exp), any::<bool>()).prop_map(|(m, neg)| if neg { -m } else { m }),
            1 => wild(),
        ]
    }

    /// A positive value up to `10^max_exp`, or (one time in eight) wild.
    fn positive(max_exp: f64) -> impl Strategy<Value = f64> {
        prop_oneof![7 => magnitude(max_exp), 1 => wild()]
    }

    /// Odometry with components up to a little past the limits, sometimes wild.
    fn wild_odom() -> impl Strategy<Value = Odometry> {
        (signed(6.2), signed(6.2), signed(3.2), signed(3.2)).prop_map(|(px, py, vx, vy)| {
            let mut m = Odometry::default();
            m.pose.pose.position.x = px;
            m.pose.pose.position.y = py;
            m.twist.twist.linear.x = vx;
            m.twist.twist.linear.y = vy;
            m
        })
    }

    /// Spec messages with every field up to a little past its limit: the covariance is
    /// `L L^T` for a random lower-triangular `L` (so PSD), sometimes perturbed into an
    /// asymmetric or indefinite one; any field may be wild.
    fn wild_spec() -> impl Strategy<Value = AgentSpecMsg> {
        (
            (positive(3.2), positive(6.2), positive(3.2)),
            (signed(3.2), signed(3.2)),
            (signed(1.6), signed(1.6), signed(1.6)),
            prop_oneof![6 => Just(None), 1 => (0..4usize, wild()).prop_map(Some)],
        )
            .prop_map(|((radius, gamma, u_max), (mx, my), (a, b, c), perturb)| {
                let mut cov = [a * a, a * b, a * b, b * b + c * c];
                if let Some((k, v)) = perturb {
                    cov[k] = v;
                }
                AgentSpecMsg {
                    radius,
                    gamma,
                    u_max,
                    noise_mean: crate::msgs::F64Array([mx, my]),
                    noise_cov: crate::msgs::F64Array(cov),
                    ..Default::default()
                }
            })
    }

    /// Guards the properties below against being vacuous: the generators must give
    /// both accepted and refused inputs in good numbers.
    #[test]
    fn generators_give_both_accepted_and_refused_inputs() {
        use proptest::strategy::ValueTree;
        use proptest::test_runner::TestRunner;
        let mut runner = TestRunner::deterministic();
        let (odoms, specs) = (wild_odom(), wild_spec());
        let (mut odom_ok, mut spec_ok) = (0, 0);
        for _ in 0..1000 {
            let o = odoms.new_tree(&mut runner).expect("tree").current();
            odom_ok += usize::from(odometry_state(&o, &Limits::default()).is_ok());
            let s = specs.new_tree(&mut runner).expect("tree").current();
            spec_ok += usize::from(agent_spec(&s).is_ok());
        }
        assert!(
            (200..=900).contains(&odom_ok),
            "odometry accepted {odom_ok}/1000"
        );
        assert!(
            (200..=900).contains(&spec_ok),
            "specs accepted {spec_ok}/1000"
        );
    }

    proptest! {
        #[test]
        fn accepted_odometry_is_finite_and_within_limits(m in wild_odom()) {
            let limits = Limits::default();
            if let Ok((p, v)) = odometry_state(&m, &limits) {
                prop_assert!(p.iter().chain(v.iter()).all(|x| x.is_finite()));
                prop_assert!(p.norm() <= limits.max_position_m);
                prop_assert!(v.norm() <= limits.max_speed_mps);
            }
        }

        #[test]
        fn accepted_spec_is_finite_positive_psd_and_within_limits(m in wild_spec()) {
            let limits = Limits::default();
            if let Ok(s) = agent_spec(&m) {
                prop_assert!(s.radius > 0.0 && s.radius < limits.max_radius_m);
                prop_assert!(s.gamma > 0.0 && s.gamma <= limits.max_gamma);
                prop_assert!(s.u_max > 0.0 && s.u_max <= limits.max_speed_mps);
                prop_assert!(s.noise_mean.iter().all(|x| x.is_finite()));
                let c = &s.noise_cov;
                prop_assert!(c.iter().all(|x| x.is_finite()));
                prop_assert!(c[(0, 0)] >= 0.0 && c[(1, 1)] >= 0.0);
                prop_assert!(c[(0, 0)] * c[(1, 1)] - c[(0, 1)] * c[(1, 0)] >= -1e-15);
            }
        }

        #[test]
        fn accepted_commands_are_finite_and_inside_the_box(x in wild(), y in wild()) {
            if let Ok(c) = command(&cmd(x, y), 0.8) {
                prop_assert!(c.velocity.x.abs() <= 0.8 && c.velocity.y.abs() <= 0.8);
                prop_assert_eq!(c.clamped, x.abs() > 0.8 || y.abs() > 0.8);
            }
        }

        /// The point of all of the above: whatever passes validation, the agent's
        /// decision is a finite command inside its box.
        #[test]
        fn decisions_from_accepted_observations_are_finite_and_in_the_box(
            inputs in prop::collection::vec((wild_odom(), wild_spec()), 2..5),
            nominal in (wild(), wild()),
            equal in any::<bool>(),
        ) {
            let limits = Limits::default();
            let agents: Vec<AgentObs> = inputs
                .iter()
                .filter_map(|(o, s)| Some((odometry_state(o, &limits).ok()?, agent_spec(s).ok()?)))
                .enumerate()
                .map(|(id, ((position, velocity), spec))| AgentObs { id, position, velocity, spec })
                .collect();
            prop_assume!(!agents.is_empty());
            let nominal = Vec2::new(nominal.0, nominal.1);
            let allocation = if equal { Allocation::Equal } else { Allocation::Gated };
            let params = MethodParams::new(0.999, 1.0, allocation).expect("valid params");
            let nominal = if nominal.iter().all(|v| v.is_finite()) { nominal } else { Vec2::zeros() };
            let d = controller::decide(&agents, 0, nominal, &params);
            let u_max = agents[0].spec.u_max;
            prop_assert!(d.command.iter().all(|v| v.is_finite()), "{:?}", d);
            prop_assert!(d.command.x.abs() <= u_max && d.command.y.abs() <= u_max, "{:?}", d);
            prop_assert!(d.risk.is_finite(), "{:?}", d);
            prop_assert!(d.neighbours.iter().all(|n| n.risk.is_finite() && (0.0..=1.0).contains(&n.share)), "{:?}", d);
        }
    }
}
