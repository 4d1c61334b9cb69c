//! ORCA (optimal reciprocal collision avoidance, van den Berg et al.) as a comparison
//! controller, through the `dodgy_2d` crate (a Rust port of RVO2), fed the same
//! observations, nominal velocities, radii, speed bound and time step as the
//! risk-aware controller.
//!
//! A double integrator is compared through its velocity: its preferred velocity is the
//! velocity its nominal acceleration reaches in one step (`v + dt ubar`), and ORCA's new
//! velocity `v*` becomes the acceleration that reaches it in one step,
//! `(v* - v) / dt`, clipped to its acceleration box ([`crate::qp::command_box`]).
//! ORCA knows no road edges.
//!
//! `dodgy_2d::Agent::compute_avoiding_velocity` is called directly with the neighbours
//! chosen here (everyone observed, or everyone within the sensing range); its
//! `Simulator::step` is not used (its neighbour filter looks inverted).

use crate::model::{AgentObs, Decision, Dynamics, QpStatus, Vec2};
use dodgy_2d::{Agent, AvoidanceOptions};
use std::borrow::Cow;

/// ORCA's parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrcaParams {
    /// How far ahead (s) ORCA considers collisions between agents.
    pub time_horizon_s: f64,
    /// Time step (s) of the simulation (ORCA resolves existing overlaps within it).
    pub dt: f64,
    /// Optional sensing range (m).
    pub sensing_range: Option<f64>,
}

fn g(v: Vec2) -> glam::Vec2 {
    glam::Vec2::new(v.x as f32, v.y as f32)
}

fn orca_agent(a: &AgentObs) -> Agent {
    Agent {
        position: g(a.position),
        velocity: g(a.velocity),
        radius: a.spec.radius as f32,
        avoidance_responsibility: 1.0,
    }
}

/// ORCA's command for `agents[me]` given its nominal command (for a single integrator
/// its preferred velocity; a double integrator: see the module docs). The result is
/// clamped to the box and reported as `optimal` (ORCA has no relaxation status of
/// its own: when its linear program is infeasible it degrades gracefully inside).
pub fn orca_decide(agents: &[AgentObs], me: usize, nominal: Vec2, p: &OrcaParams) -> Decision {
    let this = &agents[me];
    let range2 = p.sensing_range.map(|r| r * r);
    let neighbours: Vec<Cow<'_, Agent>> = agents
        .iter()
        .enumerate()
        .filter(|(k, a)| {
            *k != me && range2.is_none_or(|r2| (a.position - this.position).norm_squared() <= r2)
        })
        .map(|(_, a)| Cow::Owned(orca_agent(a)))
        .collect();
    let options = AvoidanceOptions {
        obstacle_margin: 0.0,
        time_horizon: p.time_horizon_s as f32,
        obstacle_time_horizon: p.time_horizon_s as f32,
    };
    let preferred = match this.spec.dynamics {
        Dynamics::Single => nominal,
        Dynamics::Double { dt, .. } => this.velocity + nominal * dt,
    };
    let u = orca_agent(this).compute_avoiding_velocity(
        &neighbours,
        &[],
        g(preferred),
        this.spec.u_max as f32,
        p.dt as f32,
        &options,
    );
    let command = Vec2::new(f64::from(u.x), f64::from(u.y));
    let command = match this.spec.dynamics {
        Dynamics::Single => command,
        Dynamics::Double { dt, .. } => (command - this.velocity) / dt,
    };
    let bx = crate::qp::command_box(this);
    let command = if command.x.is_finite() && command.y.is_finite() {
        bx.clamp(command)
    } else {
        bx.clamp(Vec2::zeros())
    };
    Decision {
        command,
        nominal,
        risk: 0.0,
        neighbours: Default::default(),
        status: QpStatus::Optimal,
        method: None,
        observed: Default::default(),
    }
}
