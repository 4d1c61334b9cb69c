//! Conversions between the method's data ([`crate::model`]) and the ROS 2 messages a bag
//! holds ([`crate::msgs`]). The writer, the reader and the nodes use these, so that a
//! value means the same on the wire, in a bag and in the core.
//!
//! Conventions: the frame of positions and commands is `world`; an odometry's
//! `child_frame_id` is the agent's name; z components are 0; the orientation is the
//! heading of the velocity (identity at rest); covariances are zero.

use crate::model::{
    AgentSpec, Allocation, Choice, Decision, Dynamics, MethodParams, NeighbourShare, Observed,
    QpStatus, Relaxation, Split, Vec2,
};
use crate::msgs::{
    Accel, AccelStamped, AgentSpecMsg, F64Array, Header, Odometry, Point, Pose, PoseWithCovariance,
    RiskStateMsg, Time, Twist, TwistStamped, TwistWithCovariance, Vector3,
};

/// The fixed frame every position and velocity is expressed in.
pub const WORLD_FRAME: &str = "world";

fn header(stamp_nanos: u64) -> Header {
    Header {
        stamp: Time::from_nanos(stamp_nanos),
        frame_id: WORLD_FRAME.to_string(),
    }
}

fn vector3(v: Vec2) -> Vector3 {
    Vector3 {
        x: v.x,
        y: v.y,
        z: 0.0,
    }
}

fn vec2(v: &Vector3) -> Vec2 {
    Vec2::new(v.x, v.y)
}

/// The orientation an odometry carries: the heading of the velocity (identity at rest),
/// the same convention as the simulator node's odometry on the wire.
fn heading(velocity: Vec2) -> crate::msgs::Quaternion {
    if velocity.norm() > 0.0 {
        crate::msgs::Quaternion::from_yaw(velocity.y.atan2(velocity.x))
    } else {
        crate::msgs::Quaternion::default()
    }
}

/// One agent's state as `nav_msgs/Odometry`.
pub fn odometry(agent: &str, stamp_nanos: u64, position: Vec2, velocity: Vec2) -> Odometry {
    Odometry {
        header: header(stamp_nanos),
        child_frame_id: agent.to_string(),
        pose: PoseWithCovariance {
            pose: Pose {
                position: Point {
                    x: position.x,
                    y: position.y,
                    z: 0.0,
                },
                orientation: heading(velocity),
            },
            ..Default::default()
        },
        twist: TwistWithCovariance {
            twist: Twist {
                linear: vector3(velocity),
                angular: Vector3::default(),
            },
            ..Default::default()
        },
    }
}

/// Position and velocity (m, m/s) of an odometry message.
pub fn odometry_state(odom: &Odometry) -> (Vec2, Vec2) {
    let p = &odom.pose.pose.position;
    (Vec2::new(p.x, p.y), vec2(&odom.twist.twist.linear))
}

/// A velocity command as `geometry_msgs/TwistStamped`.
pub fn command(stamp_nanos: u64, command: Vec2) -> TwistStamped {
    TwistStamped {
        header: header(stamp_nanos),
        twist: Twist {
            linear: vector3(command),
            angular: Vector3::default(),
        },
    }
}

/// The commanded planar velocity of a `TwistStamped`.
pub fn command_velocity(cmd: &TwistStamped) -> Vec2 {
    vec2(&cmd.twist.linear)
}

/// An acceleration command (a double integrator's) as `geometry_msgs/AccelStamped`.
pub fn accel_command(stamp_nanos: u64, command: Vec2) -> AccelStamped {
    AccelStamped {
        header: header(stamp_nanos),
        accel: Accel {
            linear: vector3(command),
            angular: Vector3::default(),
        },
    }
}

/// The commanded planar acceleration of an `AccelStamped`.
pub fn command_acceleration(cmd: &AccelStamped) -> Vec2 {
    vec2(&cmd.accel.linear)
}

/// An agent's specification as `riskshare_msgs/AgentSpec` (the dynamics' code and
/// bounds; zero bounds for a single integrator).
pub fn spec_msg(agent: &str, stamp_nanos: u64, spec: &AgentSpec) -> AgentSpecMsg {
    let s = &spec.noise_cov;
    let (dynamics, a_max, gamma2, dt) = match spec.dynamics {
        Dynamics::Single => (AgentSpecMsg::SINGLE_INTEGRATOR, 0.0, 0.0, 0.0),
        Dynamics::Double { a_max, gamma2, dt } => {
            (AgentSpecMsg::DOUBLE_INTEGRATOR, a_max, gamma2, dt)
        }
    };
    AgentSpecMsg {
        header: header(stamp_nanos),
        name: agent.to_string(),
        radius: spec.radius,
        gamma: spec.gamma,
        u_max: spec.u_max,
        noise_mean: F64Array([spec.noise_mean.x, spec.noise_mean.y]),
        noise_cov: F64Array([s[(0, 0)], s[(0, 1)], s[(1, 0)], s[(1, 1)]]),
        dynamics,
        a_max,
        gamma2,
        dt,
    }
}

/// One decision as `riskshare_msgs/RiskState`; `names[k]` is the name of scenario agent
/// `k`. `solve_time_us` is the decision's wall time (0 where the bag must be
/// deterministic, e.g. the in-process runner).
pub fn risk_state(
    agent: &str,
    stamp_nanos: u64,
    decision: &Decision,
    names: &[String],
    solve_time_us: f64,
) -> RiskStateMsg {
    let name_of = |id: usize| names.get(id).cloned().unwrap_or_else(|| format!("#{id}"));
    let m = decision.method;
    let o = &decision.observed;
    RiskStateMsg {
        header: header(stamp_nanos),
        name: agent.to_string(),
        risk: decision.risk,
        neighbour_ids: decision.neighbours.iter().map(|n| name_of(n.id)).collect(),
        neighbour_risks: decision.neighbours.iter().map(|n| n.risk).collect(),
        neighbour_shares: decision.neighbours.iter().map(|n| n.share).collect(),
        neighbour_bounds: decision.neighbours.iter().map(|n| n.bound).collect(),
        neighbour_allowances: decision.neighbours.iter().map(|n| n.allowance).collect(),
        nominal: vector3(decision.nominal),
        command: vector3(decision.command),
        status: decision.status.code(),
        solve_time_us,
        allocation: m.map(|m| m.allocation.to_string()).unwrap_or_default(),
        share_gate: m.map_or(0.0, |m| m.share_gate),
        split: m.map(|m| m.split.to_string()).unwrap_or_default(),
        relaxation: m.map(|m| m.relaxation.to_string()).unwrap_or_default(),
        alpha: m.map_or(0.0, |m| m.alpha),
        c: m.map_or(0.0, |m| m.c),
        sensing_range: m.and_then(|m| m.sensing_range).unwrap_or(0.0),
        observed_ids: o.other_stamps.iter().map(|e| name_of(e.0)).collect(),
        observed_stamps: o
            .other_stamps
            .iter()
            .map(|e| Time::from_nanos(e.1))
            .collect(),
        observed_stale: o.other_stamps.iter().map(|e| e.2).collect(),
        spec_ids: o.published_specs.iter().map(|e| name_of(e.0)).collect(),
        spec_stamps: o
            .published_specs
            .iter()
            .map(|e| Time::from_nanos(e.1))
            .collect(),
        unobserved_ids: o.unobserved.iter().map(|&j| name_of(j)).collect(),
    }
}

/// The method parameters a `RiskState` names, checked like any other (names known,
/// numbers in range); `None` when it names none (an empty `allocation`: ORCA, or a
/// decision whose record was lost).
pub fn method_from_risk_state(msg: &RiskStateMsg) -> Result<Option<MethodParams>, String> {
    if msg.allocation.is_empty() {
        return Ok(None);
    }
    let bad = |e: String| format!("RiskState of {}: {e}", msg.name);
    let range = if msg.sensing_range == 0.0 {
        None
    } else if msg.sensing_range.is_finite() && msg.sensing_range > 0.0 {
        Some(msg.sensing_range)
    } else {
        return Err(bad(format!(
            "sensing_range must be 0 (full observation) or finite and > 0, got {}",
            msg.sensing_range
        )));
    };
    let input = crate::validate::MethodInput {
        alpha: msg.alpha,
        c: msg.c,
        allocation: Allocation::parse(&msg.allocation).map_err(bad)?,
        share_gate: msg.share_gate,
        sensing_range: range,
        split: Split::parse(&msg.split).map_err(bad)?,
        relaxation: Relaxation::parse(&msg.relaxation).map_err(bad)?,
    };
    crate::validate::method(&input, &crate::validate::Limits::default())
        .map(Some)
        .map_err(|e| bad(e.to_string()))
}

/// The decision a `RiskState` describes; `index_of` maps an agent name to its scenario
/// index. Refuses mismatched neighbour arrays, unknown codes and names, and non-finite
/// command or nominal velocities.
pub fn decision_from_risk_state(
    msg: &RiskStateMsg,
    index_of: impl Fn(&str) -> Option<usize>,
) -> Result<Decision, String> {
    let n = msg.neighbour_ids.len();
    let lengths = [
        msg.neighbour_risks.len(),
        msg.neighbour_shares.len(),
        msg.neighbour_bounds.len(),
        msg.neighbour_allowances.len(),
    ];
    if lengths.iter().any(|&l| l != n) {
        return Err(format!(
            "RiskState of {}: {} neighbour ids but {} risks, {} shares, {} bounds and {} \
             allowances",
            msg.name, n, lengths[0], lengths[1], lengths[2], lengths[3]
        ));
    }
    let status = QpStatus::from_code(msg.status)
        .ok_or_else(|| format!("RiskState of {}: unknown status {}", msg.name, msg.status))?;
    let neighbours = (0..n)
        .map(|k| {
            let id = &msg.neighbour_ids[k];
            index_of(id)
                .map(|id| NeighbourShare {
                    id,
                    risk: msg.neighbour_risks[k],
                    share: msg.neighbour_shares[k],
                    bound: msg.neighbour_bounds[k],
                    allowance: msg.neighbour_allowances[k],
                })
                .ok_or_else(|| format!("RiskState of {}: unknown neighbour {id:?}", msg.name))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let finite = |v: &Vector3, what: &str| {
        let u = vec2(v);
        if u.x.is_finite() && u.y.is_finite() {
            Ok(u)
        } else {
            Err(format!(
                "RiskState of {}: {what} is not finite: ({}, {})",
                msg.name, u.x, u.y
            ))
        }
    };
    Ok(Decision {
        command: finite(&msg.command, "command")?,
        nominal: finite(&msg.nominal, "nominal")?,
        risk: msg.risk,
        neighbours: neighbours.into(),
        status,
        method: method_from_risk_state(msg)?,
        observed: observed_from_risk_state(msg, &index_of)?,
    })
}

/// The [`Observed`] inputs a `RiskState` names; refuses ragged arrays and unknown names.
fn observed_from_risk_state(
    msg: &RiskStateMsg,
    index_of: &impl Fn(&str) -> Option<usize>,
) -> Result<Observed, String> {
    let n = msg.observed_ids.len();
    if msg.observed_stamps.len() != n || msg.observed_stale.len() != n {
        return Err(format!(
            "RiskState of {}: {n} observed ids but {} stamps and {} stale flags",
            msg.name,
            msg.observed_stamps.len(),
            msg.observed_stale.len()
        ));
    }
    if msg.spec_stamps.len() != msg.spec_ids.len() {
        return Err(format!(
            "RiskState of {}: {} spec ids but {} spec stamps",
            msg.name,
            msg.spec_ids.len(),
            msg.spec_stamps.len()
        ));
    }
    let index = |id: &String| {
        index_of(id).ok_or_else(|| format!("RiskState of {}: unknown agent {id:?}", msg.name))
    };
    Ok(Observed {
        other_stamps: (0..n)
            .map(|k| {
                Ok((
                    index(&msg.observed_ids[k])?,
                    msg.observed_stamps[k].to_nanos(),
                    msg.observed_stale[k],
                ))
            })
            .collect::<Result<_, String>>()?,
        published_specs: msg
            .spec_ids
            .iter()
            .zip(&msg.spec_stamps)
            .map(|(id, t)| Ok((index(id)?, t.to_nanos())))
            .collect::<Result<_, String>>()?,
        unobserved: msg
            .unobserved_ids
            .iter()
            .map(index)
            .collect::<Result<_, _>>()?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Mat2;

    #[test]
    fn decision_survives_risk_state_with_names_mapped_to_indices() {
        let names: Vec<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
        let d = Decision {
            command: Vec2::new(0.3, -0.1),
            nominal: Vec2::new(1.0, 0.0),
            risk: 12.5,
            neighbours: smallvec::smallvec![
                NeighbourShare {
                    id: 0,
                    risk: 3.0,
                    share: 0.2,
                    bound: -0.5,
                    allowance: -0.1,
                },
                NeighbourShare {
                    id: 2,
                    risk: 0.0,
                    share: 0.5,
                    bound: 4.0,
                    allowance: 1.5,
                },
            ],
            status: QpStatus::Relaxed,
            method: Some(
                MethodParams::first_edition(0.9, 0.2)
                    .expect("valid")
                    .with_sensing_range(Some(3.0))
                    .with_share_gate(2.5)
                    .expect("valid"),
            ),
            observed: Observed {
                other_stamps: vec![(0, 3, true), (2, 5, false)],
                published_specs: vec![(1, 9)],
                unobserved: vec![],
            },
        };
        let msg = risk_state("b", 7, &d, &names, 0.0);
        assert_eq!(msg.neighbour_ids, vec!["a", "c"]);
        let back =
            decision_from_risk_state(&msg, |n| names.iter().position(|m| m == n)).expect("ok");
        assert_eq!(back, d);
    }

    #[test]
    fn risk_state_with_unknown_neighbour_or_ragged_arrays_is_rejected() {
        let mut msg = RiskStateMsg {
            name: "a".into(),
            neighbour_ids: vec!["zz".into()],
            neighbour_risks: vec![1.0],
            neighbour_shares: vec![0.5],
            neighbour_bounds: vec![1.0],
            neighbour_allowances: vec![0.5],
            allocation: "gated".into(),
            share_gate: 0.1,
            split: "relclip".into(),
            relaxation: "staged".into(),
            alpha: 0.95,
            ..Default::default()
        };
        let err = decision_from_risk_state(&msg, |_| None).expect_err("unknown");
        assert!(err.contains("zz"), "{err}");
        msg.neighbour_shares.clear();
        let err = decision_from_risk_state(&msg, |_| Some(0)).expect_err("ragged");
        assert!(err.contains("0 shares"), "{err}");
        msg.neighbour_shares.push(0.5);
        decision_from_risk_state(&msg, |_| Some(0)).expect("whole again");
        msg.allocation = "risk".into();
        let err = decision_from_risk_state(&msg, |_| Some(0)).expect_err("old rule name");
        assert!(err.contains("paper") && err.contains("gated"), "{err}");
        msg.allocation = "gated".into();
        msg.sensing_range = -1.0;
        let err = decision_from_risk_state(&msg, |_| Some(0)).expect_err("negative range");
        assert!(err.contains("sensing_range"), "{err}");
    }

    #[test]
    fn odometry_and_spec_round_trip() {
        let odom = odometry(
            "a",
            1_500_000_000,
            Vec2::new(1.0, -2.0),
            Vec2::new(0.5, 0.25),
        );
        assert_eq!(
            odom.header.stamp,
            Time {
                sec: 1,
                nanosec: 500_000_000
            }
        );
        assert_eq!(
            odometry_state(&odom),
            (Vec2::new(1.0, -2.0), Vec2::new(0.5, 0.25))
        );
        let spec = AgentSpec {
            radius: 0.4,
            gamma: 2.0,
            u_max: 1.5,
            noise_mean: Vec2::new(0.01, 0.0),
            noise_cov: Mat2::new(1e-4, 2e-5, 2e-5, 3e-4),
            dynamics: Default::default(),
        };
        assert_eq!(
            crate::validate::agent_spec(&spec_msg("a", 0, &spec)).expect("valid"),
            spec
        );
        let mut bad = spec_msg(
            "a",
            0,
            &AgentSpec {
                radius: 0.4,
                gamma: 2.0,
                u_max: 1.5,
                noise_mean: Vec2::zeros(),
                noise_cov: Mat2::zeros(),
                dynamics: Default::default(),
            },
        );
        let di = AgentSpec {
            dynamics: Dynamics::Double {
                a_max: 4.0,
                gamma2: 1.0,
                dt: 0.05,
            },
            ..spec.clone()
        };
        let msg = spec_msg("a", 0, &di);
        assert_eq!(
            (msg.dynamics, msg.a_max, msg.gamma2, msg.dt),
            (AgentSpecMsg::DOUBLE_INTEGRATOR, 4.0, 1.0, 0.05)
        );
        assert_eq!(crate::validate::agent_spec(&msg).expect("valid"), di);
        let si = spec_msg("a", 0, &spec);
        assert_eq!(
            (si.dynamics, si.a_max, si.gamma2, si.dt),
            (AgentSpecMsg::SINGLE_INTEGRATOR, 0.0, 0.0, 0.0)
        );
        let accel = accel_command(9, Vec2::new(-1.5, 0.25));
        assert_eq!(accel.header.stamp.to_nanos(), 9);
        assert_eq!(accel.header.frame_id, WORLD_FRAME);
        assert_eq!(command_acceleration(&accel), Vec2::new(-1.5, 0.25));
        bad.radius = -1.0;
        assert!(
            crate::validate::agent_spec(&bad)
                .expect_err("negative radius")
                .to_string()
                .contains("radius")
        );
    }
}
