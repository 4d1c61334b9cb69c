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

/// The detour heading of `agents[me]` (the [`RightHand::Detour`] rule): `heading` (the
/// unit goal direction) turned clockwise by the least angle that takes it out of every
/// blocking neighbour's contact cone, the cone of directions from `me` that meet the
/// neighbour's disc grown by `me`'s radius. A neighbour blocks when its surface is within
/// `blocked_distance` of `me`'s and nearer than the goal (`goal_distance`). `None` when the
/// goal direction is clear, or when every direction is blocked (then the goal direction
/// stays, and the safety filter holds the agent).
pub fn detour(
    agents: &[AgentObs],
    me: usize,
    heading: Vec2,
    goal_distance: f64,
    blocked_distance: f64,
) -> Option<Vec2> {
    use std::f64::consts::{PI, TAU};
    const MAX_BLOCKERS: usize = 12;
    let this = &agents[me];
    // Blocked directions as intervals of angle relative to `heading` (counter-clockwise
    // positive): (centre in (-pi, pi], half-width). Each blocker's contact cone, and the
    // arc between two blockers whose gap is too narrow for this agent to pass.
    let mut blockers = [(Vec2::zeros(), 0.0f64, 0.0f64, 0.0f64); MAX_BLOCKERS];
    let mut nb = 0;
    let mut cones = [(0.0f64, 0.0f64); MAX_BLOCKERS * (MAX_BLOCKERS + 1) / 2];
    let mut count = 0;
    for (k, o) in agents.iter().enumerate() {
        if k == me || nb == MAX_BLOCKERS {
            continue;
        }
        let rel = o.position - this.position;
        let dist = rel.norm();
        let reach = this.spec.radius + o.spec.radius;
        let surface = dist - reach;
        if dist.is_nan() || dist <= 0.0 || surface >= blocked_distance || surface >= goal_distance {
            continue;
        }
        let centre = (heading.x * rel.y - heading.y * rel.x).atan2(heading.dot(&rel));
        // Full width up to half the blocked distance, narrowing to nothing at it, so the
        // heading moves continuously with the agents (no flip at the cut-off).
        let weight = (2.0 * (1.0 - surface.max(0.0) / blocked_distance)).min(1.0);
        cones[count] = (centre, (reach / dist).min(1.0).asin() * weight);
        count += 1;
        blockers[nb] = (o.position, o.spec.radius, centre, weight);
        nb += 1;
    }
    for a in 0..nb {
        for b in a + 1..nb {
            let (pa, ra, ca, wa) = blockers[a];
            let (pb, rb, cb, wb) = blockers[b];
            if (pa - pb).norm() >= ra + rb + 2.0 * this.spec.radius {
                continue;
            }
            // The shorter arc from a's bearing to b's.
            let span = (cb - ca + PI).rem_euclid(TAU) - PI;
            let mid = ((ca + span / 2.0) + PI).rem_euclid(TAU) - PI;
            cones[count] = (mid, span.abs() / 2.0 * wa.min(wb));
            count += 1;
        }
    }
    let cones = &cones[..count];
    let inside = |psi: f64, (c, h): (f64, f64)| {
        let d = (psi - c + PI).rem_euclid(TAU) - PI;
        d.abs() < h
    };
    // The least clockwise turn out of the blocked intervals: step past the clockwise edge
    // of any interval that holds the heading until none does (each interval can push it
    // once per turn, so 2 count + 1 rounds settle it); a full turn means no way out.
    let sweep = || {
        let mut psi = 0.0f64;
        for _ in 0..=2 * count {
            let Some(&(c, h)) = cones.iter().find(|&&cone| inside(psi, cone)) else {
                return psi.abs();
            };
            let d = (psi - c + PI).rem_euclid(TAU) - PI;
            psi -= h + d + 1e-9;
            if psi.abs() >= TAU {
                break;
            }
        }
        TAU
    };
    let clockwise = sweep();
    if clockwise == 0.0 || clockwise >= TAU {
        // The goal direction is clear, or every direction is blocked.
        return None;
    }
    let psi = -clockwise;
    let (s, c) = psi.sin_cos();
    Some(Vec2::new(
        c * heading.x - s * heading.y,
        s * heading.x + c * heading.y,
    ))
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
                RightHand::Detour => {
                    return detour(agents, me, heading, to_goal.norm(), p.blocked_distance)
                        .map_or(base, |h| h * speed);
                }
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
