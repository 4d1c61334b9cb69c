//! The plain data the method works on: agent specifications, observations, parameters
//! and decisions. Everything here is pure data; the mathematics is in [`crate::risk`],
//! [`crate::qp`] and [`crate::controller`].

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};
use statrs::distribution::{Continuous, ContinuousCDF, Normal};

/// `k_alpha = phi(Phi^-1(alpha)) / (1 - alpha)`: the CVaR of a standard normal at level
/// `alpha`, so that `CVaR_alpha(X) = m + s k_alpha` for `X ~ N(m, s^2)`. Here, with the
/// parameters that cache it, so that the model depends on nothing else of the crate.
pub fn cvar_factor(alpha: f64) -> f64 {
    // `Normal::standard()` cannot fail; `new(0, 1)` is the same without an expect.
    let n = Normal::standard();
    let q = n.inverse_cdf(alpha);
    n.pdf(q) / (1.0 - alpha)
}

/// A vector in the plane (m, or m/s).
pub type Vec2 = Vector2<f64>;
/// A 2x2 matrix (a noise covariance, (m/s)^2).
pub type Mat2 = Matrix2<f64>;

/// How an agent moves, and what its command is (method.md; second edition, section 5
/// for double integrators).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum Dynamics {
    /// `x' = u + eps`: the command `u` is a velocity, `|u_k| <= u_max` per axis.
    #[default]
    Single,
    /// `x' = v + eps`, `v' = u`: the command `u` is an acceleration, `|u_k| <= a_max`
    /// per axis and `|v_k + u_k dt| <= u_max` (the velocity bound of the next step).
    /// The agent's `gamma` is the first-order gain `gamma1`.
    Double {
        /// Acceleration bound (m/s^2) per axis.
        a_max: f64,
        /// Second-order CBF gain `gamma2` (1/s); a pair uses the smaller of the two.
        gamma2: f64,
        /// The agent's control period (s): each acceleration is held for `dt`.
        dt: f64,
    },
}

impl Dynamics {
    /// The name used in scenario files, snapshots and messages.
    pub fn name(&self) -> &'static str {
        match self {
            Dynamics::Single => "single_integrator",
            Dynamics::Double { .. } => "double_integrator",
        }
    }

    /// Whether the command is an acceleration.
    pub fn is_double(&self) -> bool {
        matches!(self, Dynamics::Double { .. })
    }
}

/// The name of a [`Dynamics`] in files and snapshots: `single_integrator` or
/// `double_integrator`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DynamicsKind {
    /// [`Dynamics::Single`].
    SingleIntegrator,
    /// [`Dynamics::Double`].
    DoubleIntegrator,
}

/// The static specification of one agent: what every other agent can observe of it.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentSpec {
    /// Safety radius `rho_i` (m). The pairwise margin is `r_ij = rho_i + rho_j`.
    pub radius: f64,
    /// CBF gain `gamma_i` (1/s), the first-order gain `gamma1` of a double integrator.
    /// A pair uses `g_ij = min(gamma_i, gamma_j)`.
    pub gamma: f64,
    /// Velocity bound (m/s): `|u_k| <= u_max` on each axis for a single integrator's
    /// command, `|v_k| <= u_max` for a double integrator's velocity (`v_max`).
    pub u_max: f64,
    /// Mean `mu_i` of the Gaussian velocity noise (m/s).
    pub noise_mean: Vec2,
    /// Covariance `S_i` of the Gaussian velocity noise ((m/s)^2), symmetric PSD.
    pub noise_cov: Mat2,
    /// How it moves (single integrator by default).
    pub dynamics: Dynamics,
}

impl AgentSpec {
    /// Checks that every number is finite and in its range; names the field otherwise.
    pub fn validate(&self) -> Result<(), SpecError> {
        if !(self.radius.is_finite() && self.radius > 0.0) {
            return Err(SpecError::new(
                "radius",
                format!("must be finite and > 0, got {}", self.radius),
            ));
        }
        if !(self.gamma.is_finite() && self.gamma > 0.0) {
            return Err(SpecError::new(
                "gamma",
                format!("must be finite and > 0, got {}", self.gamma),
            ));
        }
        if !(self.u_max.is_finite() && self.u_max > 0.0) {
            return Err(SpecError::new(
                "u_max",
                format!("must be finite and > 0, got {}", self.u_max),
            ));
        }
        if let Dynamics::Double { a_max, gamma2, dt } = self.dynamics {
            for (field, v) in [("a_max", a_max), ("gamma2", gamma2), ("dt", dt)] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(SpecError::new(
                        field,
                        format!("must be finite and > 0, got {v}"),
                    ));
                }
            }
        }
        if !self.noise_mean.iter().all(|v| v.is_finite()) {
            return Err(SpecError::new("noise_mean", "must be finite"));
        }
        let s = &self.noise_cov;
        if !s.iter().all(|v| v.is_finite()) {
            return Err(SpecError::new("noise_cov", "must be finite"));
        }
        let asym = (s[(0, 1)] - s[(1, 0)]).abs();
        if asym > 1e-12 * (1.0 + s[(0, 1)].abs()) {
            return Err(SpecError::new("noise_cov", "must be symmetric"));
        }
        let det = s[(0, 0)] * s[(1, 1)] - s[(0, 1)] * s[(1, 0)];
        if s[(0, 0)] < 0.0 || s[(1, 1)] < 0.0 || det < -1e-15 {
            return Err(SpecError::new(
                "noise_cov",
                "must be positive semi-definite",
            ));
        }
        Ok(())
    }
}

/// A value of an agent's specification or of the method's parameters out of its range:
/// the field (`radius`, `alpha`, `share_gate`, ...) and what is wrong with it. Callers
/// that know where the value came from prefix the field (`method.alpha`,
/// `params.share_gate`) instead of guessing it from the message.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{field} {reason}")]
pub struct SpecError {
    /// The field, as named in the specification or the parameters.
    pub field: &'static str,
    /// What is wrong (`must be finite and > 0, got -1`).
    pub reason: String,
}

impl SpecError {
    /// The error of `field`.
    pub fn new(field: &'static str, reason: impl Into<String>) -> Self {
        Self {
            field,
            reason: reason.into(),
        }
    }
}

/// What one agent observes of one agent (possibly itself) at one instant.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentObs {
    /// The observed agent's index in the scenario (stable across steps and processes).
    pub id: usize,
    /// Position (m).
    pub position: Vec2,
    /// Velocity (m/s): the realized velocity over the last step.
    pub velocity: Vec2,
    /// Its static specification.
    pub spec: AgentSpec,
}

impl AgentObs {
    /// This observation taken as stale (a neighbour not heard from for too long): kept
    /// where it was last seen, with its noise covariance raised by `u_max^2 I` (what an
    /// unobserved velocity inside its box could add).
    pub fn stale(&self) -> AgentObs {
        let mut out = self.clone();
        let u2 = self.spec.u_max * self.spec.u_max;
        out.spec.noise_cov = self.spec.noise_cov + Mat2::identity() * u2;
        out
    }
}

/// A closed set of named choices of the method (share rule, split, relaxation). Each is
/// written the same way everywhere: scenario files, the command line, ROS parameters,
/// `riskshare step` snapshots and bags.
pub trait Choice: Copy + PartialEq + Sized + 'static {
    /// What the choice is called in errors (`allocation`, `split`, ...).
    const WHAT: &'static str;
    /// Every value with its name, the default first.
    const NAMES: &'static [(&'static str, Self)];
    /// Old names that are refused with a hint: `(old, what to use instead)`.
    const RENAMED: &'static [(&'static str, &'static str)] = &[];

    /// The value's name.
    fn name(self) -> &'static str {
        Self::NAMES
            .iter()
            .find(|(_, v)| *v == self)
            .map_or("?", |(n, _)| n)
    }

    /// The names, as `a|b|c`.
    fn names() -> String {
        Self::NAMES
            .iter()
            .map(|(n, _)| *n)
            .collect::<Vec<_>>()
            .join("|")
    }

    /// The value called `text`; an error names the accepted values (and, for a renamed
    /// value, what it is called now).
    fn parse(text: &str) -> Result<Self, String> {
        if let Some((_, v)) = Self::NAMES.iter().find(|(n, _)| *n == text) {
            return Ok(*v);
        }
        let accepted = Self::NAMES
            .iter()
            .map(|(n, _)| format!("`{n}`"))
            .collect::<Vec<_>>()
            .join(", ");
        match Self::RENAMED.iter().find(|(old, _)| *old == text) {
            Some((old, hint)) => Err(format!(
                "{} `{old}` is no longer a name: {hint} (the {}s are {accepted})",
                Self::WHAT,
                Self::WHAT
            )),
            None => Err(format!(
                "unknown {} `{text}`: expected one of {accepted}",
                Self::WHAT
            )),
        }
    }
}

/// A [`Choice`] from a command-line argument (a clap `value_parser`).
pub fn parse_choice<C: Choice>(text: &str) -> Result<C, String> {
    C::parse(text)
}

/// Display, FromStr and serde (as the name) for a [`Choice`].
macro_rules! choice_impls {
    ($t:ty) => {
        impl std::fmt::Display for $t {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }
        impl std::str::FromStr for $t {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                <$t as Choice>::parse(s)
            }
        }
        impl Serialize for $t {
            fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_str(self.name())
            }
        }
        impl<'de> Deserialize<'de> for $t {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                let text = String::deserialize(d)?;
                <$t as Choice>::parse(&text).map_err(serde::de::Error::custom)
            }
        }
        impl Default for $t {
            fn default() -> Self {
                <$t as Choice>::NAMES[0].1
            }
        }
    };
}

/// How a pairwise constraint's responsibility is shared between its two agents
/// (method.md, second edition, section 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Allocation {
    /// Pair-gated shares (the default): `lambda_ij = min(1, L_ij / l0)`,
    /// `w_ij = 1/2 + (lambda_ij / 2) (R_j - R_i) / (R_i + R_j)`. Strictly inside (0, 1),
    /// continuous in the state, 1/2 for a pair not in conflict.
    Gated,
    /// The paper's shares `w_ij = R_j / (R_i + R_j)` (0.5 when both risks are 0): the
    /// first edition (its name used to be `risk`).
    Paper,
    /// The fixed split `w_ij = 0.5` (the paper's non-risk-aware baseline).
    Equal,
}

impl Choice for Allocation {
    const WHAT: &'static str = "allocation";
    const NAMES: &'static [(&'static str, Self)] = &[
        ("gated", Allocation::Gated),
        ("paper", Allocation::Paper),
        ("equal", Allocation::Equal),
    ];
    const RENAMED: &'static [(&'static str, &'static str)] = &[(
        "risk",
        "the first edition's rule R_j / (R_i + R_j) is now `paper`, and the default \
         risk-aware rule is `gated`",
    )];
}
choice_impls!(Allocation);

/// The frame in which a pairwise constraint is split between its two agents (method.md,
/// second edition, section 2). Agent `i`'s row is `-2 d_ij^T u_i <= w_ij b_ij + theta_ij`;
/// every split has `theta_ji = -theta_ij`, so the pair's two rows sum to exactly the
/// centralized row `-2 d_ij^T (u_i - u_j) <= b_ij` (the paper's Theorem 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    /// The clipped relative split (the default): `theta_ij` of [`Split::Relative`],
    /// clipped to `[-w_ij b_ij, (1 - w_ij) b_ij]` when `b_ij >= 0` (so the right-hand side
    /// lies in `[0, b_ij]` and stopping is always allowed), and 0 inside the buffer.
    RelClip,
    /// `theta_ij = 0`: the first edition's world-frame rule `-2 d_ij^T u_i <= w_ij b_ij`.
    World,
    /// Around the observed velocities: `theta_ij = -2 d_ij^T ((1 - w_ij) v_i + w_ij v_j)`,
    /// i.e. `-2 d_ij^T (u_i - v_i) <= w_ij (b_ij + 2 d_ij^T (v_i - v_j))`.
    Relative,
}

impl Choice for Split {
    const WHAT: &'static str = "split";
    const NAMES: &'static [(&'static str, Self)] = &[
        ("relclip", Split::RelClip),
        ("world", Split::World),
        ("relative", Split::Relative),
    ];
}
choice_impls!(Split);

/// What an agent gives up when its rows and its box have no common point (method.md,
/// second edition, section 4).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Relaxation {
    /// Two stages (the default): first every row with `b_ij < 0` (the pair is inside its
    /// buffer) stays hard and only the others are softened; only if that is infeasible
    /// too is every row softened. A row with a smaller `b_ij` costs more to violate.
    Staged,
    /// The first edition: every row softened at one cost.
    Uniform,
}

impl Choice for Relaxation {
    const WHAT: &'static str = "relaxation";
    const NAMES: &'static [(&'static str, Self)] = &[
        ("staged", Relaxation::Staged),
        ("uniform", Relaxation::Uniform),
    ];
}
choice_impls!(Relaxation);

/// The default share gate `l0` (m^2/s) of [`Allocation::Gated`].
pub const DEFAULT_SHARE_GATE: f64 = 0.1;

/// Parameters of the method shared by all agents of a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MethodParams {
    /// CVaR confidence level, in (0, 1).
    pub alpha: f64,
    /// Offset `c >= 0` in the pairwise loss.
    pub c: f64,
    /// Share rule.
    pub allocation: Allocation,
    /// The gate `l0 > 0` (m^2/s) of [`Allocation::Gated`]: a pair whose loss reaches it
    /// gets the paper's share, a pair with no loss gets 1/2.
    pub share_gate: f64,
    /// Optional observation range `r_s` (m): an agent observes the agents within it and
    /// interacts (counts risk, keeps a row) with those within `r_s / 2` (method.md,
    /// second edition, section 3). `None`: full observation.
    pub sensing_range: Option<f64>,
    /// How each pairwise constraint is split (default [`Split::RelClip`]).
    pub split: Split,
    /// What is given up when the QP is infeasible (default [`Relaxation::Staged`]).
    pub relaxation: Relaxation,
    /// `k_alpha = phi(Phi^-1(alpha)) / (1 - alpha)`, cached (see [`cvar_factor`]).
    k_alpha: f64,
}

impl MethodParams {
    /// Builds the parameters with the second edition's defaults for everything but
    /// `alpha`, `c` and the share rule; `alpha` must lie in (0, 1) and `c` be finite and
    /// >= 0.
    pub fn new(alpha: f64, c: f64, allocation: Allocation) -> Result<Self, SpecError> {
        if !(alpha.is_finite() && alpha > 0.0 && alpha < 1.0) {
            return Err(SpecError::new(
                "alpha",
                format!("must lie in (0, 1), got {alpha}"),
            ));
        }
        if !(c.is_finite() && c >= 0.0) {
            return Err(SpecError::new(
                "c",
                format!("must be finite and >= 0, got {c}"),
            ));
        }
        Ok(Self {
            alpha,
            c,
            allocation,
            share_gate: DEFAULT_SHARE_GATE,
            sensing_range: None,
            split: Split::default(),
            relaxation: Relaxation::default(),
            k_alpha: cvar_factor(alpha),
        })
    }

    /// The first edition (method.md before its second edition): the paper's shares, the
    /// world-frame split and the uniform relaxation.
    pub fn first_edition(alpha: f64, c: f64) -> Result<Self, SpecError> {
        Ok(Self::new(alpha, c, Allocation::Paper)?
            .with_split(Split::World)
            .with_relaxation(Relaxation::Uniform))
    }

    /// The same parameters with a sensing range (`None`: full observation).
    pub fn with_sensing_range(mut self, range_m: Option<f64>) -> Self {
        self.sensing_range = range_m;
        self
    }

    /// The same parameters with another split rule.
    pub fn with_split(mut self, split: Split) -> Self {
        self.split = split;
        self
    }

    /// The same parameters with another relaxation.
    pub fn with_relaxation(mut self, relaxation: Relaxation) -> Self {
        self.relaxation = relaxation;
        self
    }

    /// The same parameters with another share rule.
    pub fn with_allocation(mut self, allocation: Allocation) -> Self {
        self.allocation = allocation;
        self
    }

    /// The same parameters with another share gate; it must be finite and > 0.
    pub fn with_share_gate(mut self, gate: f64) -> Result<Self, SpecError> {
        if !(gate.is_finite() && gate > 0.0) {
            return Err(SpecError::new(
                "share_gate",
                format!("must be finite and > 0, got {gate}"),
            ));
        }
        self.share_gate = gate;
        Ok(self)
    }

    /// The same parameters with another alpha (and its cached `k_alpha`) and `c`;
    /// everything else kept. Same checks as [`Self::new`].
    pub fn with_alpha_c(self, alpha: f64, c: f64) -> Result<Self, SpecError> {
        let fresh = Self::new(alpha, c, self.allocation)?;
        Ok(Self {
            alpha,
            c,
            k_alpha: fresh.k_alpha,
            ..self
        })
    }

    /// `k_alpha = phi(Phi^-1(alpha)) / (1 - alpha)`.
    pub fn k_alpha(&self) -> f64 {
        self.k_alpha
    }

    /// The interaction radius (m): `r_s / 2`, or infinite with full observation.
    pub fn interaction_range(&self) -> f64 {
        self.sensing_range.map_or(f64::INFINITY, |r| 0.5 * r)
    }
}

impl Default for MethodParams {
    /// The second edition's defaults with method.md's reference `alpha = 0.95`, `c = 0`.
    fn default() -> Self {
        Self {
            alpha: 0.95,
            c: 0.0,
            allocation: Allocation::default(),
            share_gate: DEFAULT_SHARE_GATE,
            sensing_range: None,
            split: Split::default(),
            relaxation: Relaxation::default(),
            k_alpha: cvar_factor(0.95),
        }
    }
}

/// The outcome of an agent's QP.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QpStatus {
    /// The QP was feasible and solved exactly.
    Optimal,
    /// The CBF rows and the box had no common point; only rows of pairs outside their
    /// buffer (`b_ij >= 0`) were softened, every row with `b_ij < 0` was kept (stage 1 of
    /// [`Relaxation::Staged`]).
    Relaxed,
    /// The agent had no fresh observation of itself and commands zero (nodes only).
    Stale,
    /// Every CBF row was softened (stage 2 of [`Relaxation::Staged`], or
    /// [`Relaxation::Uniform`]).
    RelaxedAll,
}

impl QpStatus {
    /// The `RiskState.status` code of this status.
    pub fn code(self) -> u8 {
        match self {
            QpStatus::Optimal => 0,
            QpStatus::Relaxed => 1,
            QpStatus::Stale => 2,
            QpStatus::RelaxedAll => 3,
        }
    }

    /// The status of a `RiskState.status` code, if known.
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(QpStatus::Optimal),
            1 => Some(QpStatus::Relaxed),
            2 => Some(QpStatus::Stale),
            3 => Some(QpStatus::RelaxedAll),
            _ => None,
        }
    }

    /// Whether the QP was relaxed (either stage).
    pub fn is_relaxed(self) -> bool {
        matches!(self, QpStatus::Relaxed | QpStatus::RelaxedAll)
    }
}

/// One neighbour as the deciding agent sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NeighbourShare {
    /// The neighbour's scenario index.
    pub id: usize,
    /// The neighbour's aggregated risk `R_j`, as the deciding agent evaluates it.
    pub risk: f64,
    /// The deciding agent's share `w_ij` of the pair's constraint.
    pub share: f64,
    /// The pair's centralized bound `b_ij = g_ij h - 2 cvar` (m^2/s), as the deciding agent
    /// evaluates it.
    pub bound: f64,
    /// The right-hand side of the deciding agent's row, `w_ij b_ij + theta_ij`
    /// (`-2 d_ij^T u_i <= allowance`, m^2/s). The pair's two allowances sum to `b_ij`
    /// when both agents saw the same state.
    pub allowance: f64,
}

/// How many neighbours a [`Decision`] holds without allocating.
pub const INLINE_NEIGHBOURS: usize = 6;

/// The neighbour list of a [`Decision`]: a vector that keeps up to
/// [`INLINE_NEIGHBOURS`] entries inline.
pub type Neighbours = smallvec::SmallVec<[NeighbourShare; INLINE_NEIGHBOURS]>;

/// One agent's decision for one step.
#[derive(Clone, Debug, PartialEq)]
pub struct Decision {
    /// The chosen velocity `u_i` (m/s), always finite and inside the box.
    pub command: Vec2,
    /// The nominal velocity `ubar_i` it was filtered from (m/s).
    pub nominal: Vec2,
    /// The agent's own aggregated risk `R_i`.
    pub risk: f64,
    /// Every neighbour in the agent's interaction neighbourhood, in observation order
    /// (up to [`INLINE_NEIGHBOURS`] of them held inline: a decision allocates nothing
    /// unless it has more).
    pub neighbours: Neighbours,
    /// Whether the QP was solved exactly or relaxed (and how far).
    pub status: QpStatus,
    /// The method's parameters this decision was made with (recorded with it, so that a
    /// bag tells which rule, split, gate and relaxation each agent used); `None` for a
    /// controller that does not use them (ORCA) or a decision whose record was lost.
    pub method: Option<MethodParams>,
    /// What the decision observed besides the state at its own stamp (empty when it saw
    /// exactly that state and the scenario's specifications).
    pub observed: Observed,
}

/// The inputs of a decision that are not the world's state at the decision's stamp and
/// the scenario's specifications: what a recording must name so that the decision can
/// be recomputed from it alone (message loss, realtime timing, published specs).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Observed {
    /// Agents observed from a sample of another stamp: `(agent id, stamp in ns, taken as
    /// stale)`. A stale sample is kept where it was last seen with its noise covariance
    /// raised by `u_max^2 I` ([`AgentObs::stale`]).
    pub other_stamps: Vec<(usize, u64, bool)>,
    /// Agents whose specification was a published one that differs from the
    /// scenario's: `(agent id, header stamp of that spec in ns)`.
    pub published_specs: Vec<(usize, u64)>,
    /// Scenario agents that were not observed at all.
    pub unobserved: Vec<usize>,
}

impl Observed {
    /// Whether the decision saw exactly the state at its stamp and the scenario's specs.
    pub fn is_empty(&self) -> bool {
        self.other_stamps.is_empty()
            && self.published_specs.is_empty()
            && self.unobserved.is_empty()
    }
}

impl Decision {
    /// The record of an agent whose decision did not reach the simulator in time: the
    /// command `applied` (held or zero), status `Stale`, no neighbours, no method. Its
    /// nominal is unknown and taken as the command, so it adds no deviation to the
    /// metrics.
    pub fn missing(applied: Vec2) -> Self {
        Self {
            nominal: applied,
            command: applied,
            ..Self::stop(applied, None)
        }
    }

    /// The zero command an agent sends when it cannot decide (stale observation).
    pub fn stop(nominal: Vec2, method: Option<MethodParams>) -> Self {
        Self {
            command: Vec2::zeros(),
            nominal,
            risk: 0.0,
            neighbours: Neighbours::new(),
            status: QpStatus::Stale,
            method,
            observed: Observed::default(),
        }
    }
}

/// What an agent is trying to do.
#[derive(Clone, Debug, PartialEq)]
pub enum Task {
    /// Reach `goal` (within `tolerance`, m) with the move-to-goal controller.
    Goal {
        /// Goal position (m).
        goal: Vec2,
        /// Arrival tolerance (m).
        tolerance: f64,
    },
    /// Follow lane `lane` (an index into the run's lanes) at `speed` (m/s); arrived
    /// once past the lane's end.
    Lane {
        /// Index into the run's lanes ([`Mission::lanes`]).
        lane: usize,
        /// Desired speed (m/s).
        speed: f64,
    },
}

/// A lane: a polyline the vehicle follows, its centreline.
#[derive(Clone, Debug, PartialEq)]
pub struct Lane {
    /// Lane name.
    pub name: String,
    /// Vertices (m), at least two.
    pub points: Vec<Vec2>,
    /// Arc length (m) of the merge point along the lane (for placing vehicles).
    pub merge_s: f64,
    /// The road's edges (m): how far a vehicle's centre may leave the centreline on
    /// either side (hard rows of its QP, [`crate::controller::lane_rows`]); `None`: no
    /// edges.
    pub lateral_limit: Option<f64>,
    /// The paved half-width (m) for a vehicle's centre, for the metrics: a recorded
    /// state with a centre farther than this from the centreline is off the road.
    /// `None`: the road is as wide as `lateral_limit` (or has no edges).
    pub road_half_width: Option<f64>,
}

impl Lane {
    /// How far from the centreline a vehicle's centre is off the road, if the lane has
    /// edges: `road_half_width`, else `lateral_limit`.
    pub fn off_road_beyond(&self) -> Option<f64> {
        self.road_half_width.or(self.lateral_limit)
    }
}

impl Lane {
    /// Total length (m).
    pub fn length(&self) -> f64 {
        self.points.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
    }

    /// The point at arc length `s` (extrapolated past either end) and the unit tangent there.
    pub fn at(&self, s: f64) -> (Vec2, Vec2) {
        let mut acc = 0.0;
        let last = self.points.len() - 2;
        for (k, w) in self.points.windows(2).enumerate() {
            let seg = w[1] - w[0];
            let len = seg.norm();
            if s <= acc + len || k == last {
                let t = if len > 0.0 { seg / len } else { Vec2::x() };
                return (w[0] + t * (s - acc), t);
            }
            acc += len;
        }
        (self.points[0], Vec2::x())
    }

    /// Projection of `p` on the lane: (arc length, closest point, unit tangent).
    /// Beyond the last vertex the last segment is extended.
    pub fn project(&self, p: Vec2) -> (f64, Vec2, Vec2) {
        let mut best = (f64::INFINITY, 0.0, self.points[0], Vec2::x());
        let mut acc = 0.0;
        let last = self.points.len() - 2;
        for (k, w) in self.points.windows(2).enumerate() {
            let seg = w[1] - w[0];
            let len = seg.norm();
            let t = if len > 0.0 { seg / len } else { Vec2::x() };
            let hi = if k == last { f64::INFINITY } else { len };
            let lo = if k == 0 { f64::NEG_INFINITY } else { 0.0 };
            let along = t.dot(&(p - w[0])).clamp(lo, hi);
            let q = w[0] + t * along;
            let dist = (p - q).norm();
            if dist < best.0 {
                best = (dist, acc + along, q, t);
            }
            acc += len;
        }
        (best.1, best.2, best.3)
    }
}

/// When the right-hand deadlock rule biases the nominal velocity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RightHand {
    /// Never.
    Off,
    /// Always (a constant rightward bias, scaled by the nominal speed).
    Always,
    /// Only when blocked: a neighbour within `blocked_distance` ahead.
    Blocked,
    /// The goal direction turned clockwise to the first heading clear of every
    /// neighbour's contact cone (neighbours within `blocked_distance`, surface to
    /// surface, and nearer than the goal): a deterministic, memoryless detour that
    /// slides around parked agents and wedges instead of pressing into them.
    Detour,
}

/// Parameters of the nominal controllers.
#[derive(Clone, Debug, PartialEq)]
pub struct NominalParams {
    /// Move-to-goal gain `k` (1/s): `ubar = -k (x - x_goal)`.
    pub gain: f64,
    /// Lateral gain towards the lane centreline (1/s).
    pub lane_gain: f64,
    /// When the right-hand rule applies.
    pub right_hand: RightHand,
    /// Rightward bias as a fraction of the nominal speed.
    pub right_hand_bias: f64,
    /// Distance (m, between surfaces) under which a neighbour ahead blocks.
    pub blocked_distance: f64,
    /// Double integrators: the gain (1/s) with which the acceleration tracks the
    /// single-integrator nominal velocity (goal tasks) or the desired speed (lanes).
    pub accel_gain: f64,
    /// Double integrators on lanes: the lateral PD's stiffness (1/s^2) towards the
    /// centreline; its damping is `2 sqrt(lateral_kp)` (critical).
    pub lateral_kp: f64,
}

impl Task {
    /// Whether an agent with this task at `position` has completed it (`lanes`: the
    /// run's lanes, which a lane task indexes; an unknown lane counts as completed).
    pub fn arrived(&self, position: Vec2, lanes: &[Lane]) -> bool {
        match self {
            Task::Goal { goal, tolerance } => (position - goal).norm() <= *tolerance,
            Task::Lane { lane, .. } => lanes
                .get(*lane)
                .is_none_or(|l| l.project(position).0 >= l.length()),
        }
    }
}

/// What the nominal controllers and the world need to know of a run: every agent's
/// specification, start and task, the lanes, the nominal controllers' parameters, the
/// time step and the step limit. The core reads a run only through this, so it depends
/// on no file format; a scenario file ([`crate::scenario::Scenario`]) is one source.
pub trait Mission {
    /// Time step (s).
    fn dt(&self) -> f64;
    /// Step limit.
    fn max_steps(&self) -> u64;
    /// Number of agents; they are indexed `0..agent_count()`.
    fn agent_count(&self) -> usize;
    /// Agent `i`'s specification.
    fn spec(&self, i: usize) -> &AgentSpec;
    /// Agent `i`'s initial position and velocity.
    fn start(&self, i: usize) -> (Vec2, Vec2);
    /// Agent `i`'s task (`None` for an index out of range).
    fn task(&self, i: usize) -> Option<&Task>;
    /// The lanes lane tasks refer to.
    fn lanes(&self) -> &[Lane];
    /// The nominal controllers' parameters.
    fn nominal_params(&self) -> &NominalParams;
}
