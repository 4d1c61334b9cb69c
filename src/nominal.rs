//! Nominal controllers: what an agent would do if nobody else were there.
//!
//! * Move-to-goal (position swap): `ubar = -k (x - x_goal)`, its norm clipped to the
//!   velocity bound, plus the right-hand deadlock rule (after Pierson et al. 2020): a
//!   rightward bias of `right_hand_bias` times the nominal speed, always or only when a
//!   neighbour blocks the way ahead. The rule belongs to the nominal layer; the safety
//!   filter never sees it as anything but the nominal.
//! * Lane following (ramp merge): the desired speed along the lane's tangent at the
//!   closest centreline point, plus a lateral pull towards the centreline.
//!
//! For a double integrator the nominal is an acceleration: move-to-goal tracks the
//! velocity above (a PD on the position: `a = k_a (ubar(x) - v)`), lane following tracks
//! the desired speed along the tangent (`k_a (speed - t^T v)`) plus a critically damped
//! lateral PD on the centreline; both clipped in norm to `a_max`.

use crate::model::{AgentObs, Dynamics, Mission, RightHand, Task, Vec2};

/// Clips the norm of `v` to `limit`.
pub fn clip_norm(v: Vec2, limit: f64) -> Vec2 {
    let n = v.norm();
    if n > limit && n > 0.0 {
        v * (limit / n)
    } else {
        v
    }
}

/// The right-hand normal of `v` (`v` rotated by -90 degrees).
pub fn right_of(v: Vec2) -> Vec2 {
    Vec2::new(v.y, -v.x)
}

/// The nominal command of `agents[me]` (whose scenario index is `agents[me].id`): a
/// velocity for a single integrator, an acceleration for a double integrator.
pub fn nominal(mission: &dyn Mission, agents: &[AgentObs], me: usize) -> Vec2 {
    let this = &agents[me];
    let Dynamics::Double { a_max, .. } = this.spec.dynamics else {
        return nominal_velocity(mission, agents, me);
    };
    let p = mission.nominal_params();
    let accel = match mission.task(this.id) {
        None => -this.velocity * p.accel_gain,
        Some(Task::Goal { .. }) => {
            (nominal_velocity(mission, agents, me) - this.velocity) * p.accel_gain
        }
        Some(Task::Lane { lane, speed }) => {
            let Some(lane) = mission.lanes().get(*lane) else {
                return clip_norm(-this.velocity * p.accel_gain, a_max);
            };
            let (_, closest, tangent) = lane.project(this.position);
            let normal = Vec2::new(-tangent.y, tangent.x);
            let along = (speed - tangent.dot(&this.velocity)) * p.accel_gain;
            let lateral = normal.dot(&(closest - this.position)) * p.lateral_kp
                - normal.dot(&this.velocity) * 2.0 * p.lateral_kp.sqrt();
            tangent * along + normal * lateral
        }
    };
    clip_norm(accel, a_max)
}

/// The nominal velocity of `agents[me]`: the single integrator's nominal command, and
/// what a double integrator's move-to-goal nominal tracks.
pub fn nominal_velocity(mission: &dyn Mission, agents: &[AgentObs], me: usize) -> Vec2 {
    let this = &agents[me];
    let Some(task) = mission.task(this.id) else {
        return Vec2::zeros();
    };
    let u_max = this.spec.u_max;
    let p = mission.nominal_params();
    match task {
        Task::Goal { goal, tolerance } => {
            let to_goal = goal - this.position;
            let base = clip_norm(to_goal * p.gain, u_max);
            let speed = base.norm();
            if speed == 0.0 || to_goal.norm() <= *tolerance {
                return base;
            }
            let heading = base / speed;
            let biased = match p.right_hand {
                RightHand::Off => false,
                RightHand::Always => true,
                RightHand::Blocked => agents.iter().enumerate().any(|(k, o)| {
                    if k == me {
                        return false;
                    }
                    let rel = o.position - this.position;
                    let dist = rel.norm();
                    let surface = dist - this.spec.radius - o.spec.radius;
                    dist > 0.0 && surface < p.blocked_distance && rel.dot(&heading) > 0.5 * dist
                }),
            };
            if biased {
                clip_norm(
                    base + right_of(heading) * (p.right_hand_bias * speed),
                    u_max,
                )
            } else {
                base
            }
        }
        Task::Lane { lane, speed } => {
            let Some(lane) = mission.lanes().get(*lane) else {
                return Vec2::zeros();
            };
            let (_, closest, tangent) = lane.project(this.position);
            let v = tangent * *speed + (closest - this.position) * p.lane_gain;
            clip_norm(v, u_max)
        }
    }
}
