//! Conversions between the core's plain data and the ROS 2 messages, with the checks
//! that input from the network needs (finite numbers, known codes, valid specs).

use crate::model::{AgentSpec, Decision, NeighbourShare, QpStatus, Vec2};
use crate::msgs::{
    AgentSpecMsg, F64Array, Header, Odometry, Point, Pose, PoseWithCovariance, RiskStateMsg, Time,
    Twist, TwistStamped, TwistWithCovariance, Vector3,
};
use anyhow::{Context as _, bail, ensure};

use super::WORLD_FRAME;

fn vector3(v: Vec2) -> Vector3 {
    Vector3 {
        x: v.x,
        y: v.y,
        z: 0.0,
    }
}

fn finite2(x: f64, y: f64, what: &str) -> anyhow::Result<Vec2> {
    ensure!(
        x.is_finite() && y.is_finite(),
        "{what} is not finite: ({x}, {y})"
    );
    Ok(Vec2::new(x, y))
}

/// The odometry the simulator publishes for one agent: stamp = sim time, frame `world`,
/// `child_frame_id` = the agent's name, twist = realized velocity over the last step,
/// orientation = heading of that velocity (identity when at rest).
pub fn odometry(name: &str, stamp_nanos: u64, position: Vec2, velocity: Vec2) -> Odometry {
    let orientation = if velocity.norm() > 0.0 {
        crate::msgs::Quaternion::from_yaw(velocity.y.atan2(velocity.x))
    } else {
        crate::msgs::Quaternion::default()
    };
    Odometry {
        header: Header {
            stamp: Time::from_nanos(stamp_nanos),
            frame_id: WORLD_FRAME.to_string(),
        },
        child_frame_id: name.to_string(),
        pose: PoseWithCovariance {
            pose: Pose {
                position: Point {
                    x: position.x,
                    y: position.y,
                    z: 0.0,
                },
                orientation,
            },
            covariance: F64Array::default(),
        },
        twist: TwistWithCovariance {
            twist: Twist {
                linear: vector3(velocity),
                angular: Vector3::default(),
            },
            covariance: F64Array::default(),
        },
    }
}

/// An agent's state as read from odometry: (stamp in ns, position, velocity).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OdomState {
    /// `header.stamp` in nanoseconds.
    pub stamp_nanos: u64,
    /// Position (m) in `world`.
    pub position: Vec2,
    /// Velocity (m/s) in `world`.
    pub velocity: Vec2,
}

/// Reads an agent's state from odometry; refuses non-finite numbers and absurd
/// magnitudes (see [`crate::validate::odometry_state`], the one place that decides).
pub fn odom_state(msg: &Odometry) -> Result<OdomState, crate::validate::InputError> {
    let (position, velocity) =
        crate::validate::odometry_state(msg, &crate::validate::Limits::default())?;
    Ok(OdomState {
        stamp_nanos: msg.header.stamp.to_nanos(),
        position,
        velocity,
    })
}

/// The `AgentSpec` message of an agent's specification.
pub fn spec_msg(name: &str, spec: &AgentSpec, stamp: Time) -> AgentSpecMsg {
    let s = &spec.noise_cov;
    AgentSpecMsg {
        header: Header {
            stamp,
            frame_id: WORLD_FRAME.to_string(),
        },
        name: name.to_string(),
        radius: spec.radius,
        gamma: spec.gamma,
        u_max: spec.u_max,
        noise_mean: F64Array([spec.noise_mean.x, spec.noise_mean.y]),
        noise_cov: F64Array([s[(0, 0)], s[(0, 1)], s[(1, 0)], s[(1, 1)]]),
    }
}

/// The specification carried by an `AgentSpec` message, validated by
/// [`crate::validate::agent_spec`] (the one place that decides).
pub fn spec_from_msg(msg: &AgentSpecMsg) -> Result<AgentSpec, crate::validate::InputError> {
    crate::validate::agent_spec(msg)
}

/// The velocity command an agent sends: `header.stamp` = the stamp of the observation
/// it answers.
pub fn command_msg(command: Vec2, stamp_nanos: u64) -> TwistStamped {
    TwistStamped {
        header: Header {
            stamp: Time::from_nanos(stamp_nanos),
            frame_id: WORLD_FRAME.to_string(),
        },
        twist: Twist {
            linear: vector3(command),
            angular: Vector3::default(),
        },
    }
}

/// Reads a velocity command: (stamp in ns, planar velocity); refuses non-finite values.
pub fn command_from_msg(msg: &TwistStamped) -> anyhow::Result<(u64, Vec2)> {
    let l = &msg.twist.linear;
    Ok((
        msg.header.stamp.to_nanos(),
        finite2(l.x, l.y, "cmd_vel linear velocity")?,
    ))
}

/// The `RiskState` of a decision; `names[id]` names the neighbour with scenario index
/// `id`.
pub fn risk_msg(
    name: &str,
    stamp_nanos: u64,
    decision: &Decision,
    names: &[String],
    solve_time_us: f64,
) -> RiskStateMsg {
    let name_of = |id: usize| {
        names
            .get(id)
            .cloned()
            .unwrap_or_else(|| format!("agent#{id}"))
    };
    RiskStateMsg {
        header: Header {
            stamp: Time::from_nanos(stamp_nanos),
            frame_id: WORLD_FRAME.to_string(),
        },
        name: name.to_string(),
        risk: decision.risk,
        neighbour_ids: decision.neighbours.iter().map(|n| name_of(n.id)).collect(),
        neighbour_risks: decision.neighbours.iter().map(|n| n.risk).collect(),
        neighbour_shares: decision.neighbours.iter().map(|n| n.share).collect(),
        nominal: vector3(decision.nominal),
        command: vector3(decision.command),
        status: decision.status.code(),
        solve_time_us,
    }
}

/// Rebuilds a [`Decision`] from an agent's `RiskState`; `index_of` maps a neighbour name
/// to its scenario index. The command is the one the RiskState reports; the simulator
/// overrides it with the `cmd_vel` it applied.
pub fn decision_from_risk(
    msg: &RiskStateMsg,
    index_of: impl Fn(&str) -> Option<usize>,
) -> anyhow::Result<Decision> {
    let n = msg.neighbour_ids.len();
    if msg.neighbour_risks.len() != n || msg.neighbour_shares.len() != n {
        bail!(
            "RiskState from {:?}: {} neighbour ids but {} risks and {} shares",
            msg.name,
            n,
            msg.neighbour_risks.len(),
            msg.neighbour_shares.len()
        );
    }
    let status = QpStatus::from_code(msg.status).with_context(|| {
        format!(
            "RiskState from {:?}: unknown status {}",
            msg.name, msg.status
        )
    })?;
    let mut neighbours = Vec::with_capacity(n);
    for k in 0..n {
        let id_name = &msg.neighbour_ids[k];
        let id = index_of(id_name).with_context(|| {
            format!(
                "RiskState from {:?}: unknown neighbour {id_name:?}",
                msg.name
            )
        })?;
        neighbours.push(NeighbourShare {
            id,
            risk: msg.neighbour_risks[k],
            share: msg.neighbour_shares[k],
        });
    }
    Ok(Decision {
        command: finite2(msg.command.x, msg.command.y, "RiskState command")?,
        nominal: finite2(msg.nominal.x, msg.nominal.y, "RiskState nominal")?,
        risk: msg.risk,
        neighbours,
        status,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Mat2;

    fn spec() -> AgentSpec {
        AgentSpec {
            radius: 0.4,
            gamma: 1.5,
            u_max: 1.0,
            noise_mean: Vec2::new(0.01, -0.02),
            noise_cov: Mat2::new(1e-4, 2e-5, 2e-5, 3e-4),
        }
    }

    #[test]
    fn spec_survives_the_message_and_keeps_the_row_major_covariance() {
        let s = spec();
        let msg = spec_msg("agent_1", &s, Time::from_nanos(5));
        assert_eq!(msg.noise_cov.0, [1e-4, 2e-5, 2e-5, 3e-4]);
        assert_eq!(spec_from_msg(&msg).unwrap(), s);
    }

    #[test]
    fn invalid_spec_from_the_network_is_refused_by_name() {
        let mut msg = spec_msg("agent_1", &spec(), Time::default());
        msg.radius = -1.0;
        let err = spec_from_msg(&msg).unwrap_err();
        assert!(err.to_string().contains("radius"), "{err}");
        // The nodes report it per topic, which names the agent.
        let mut counter = crate::validate::RejectCounter::new(std::time::Duration::from_secs(5));
        let line = counter
            .reject("/agent_1/spec", &err, std::time::Instant::now())
            .expect("first warning goes out");
        assert!(
            line.contains("agent_1") && line.contains("radius"),
            "{line}"
        );
    }

    #[test]
    fn odometry_carries_stamp_frame_name_pose_and_realized_velocity() {
        let msg = odometry(
            "agent_2",
            1_500_000_000,
            Vec2::new(1.0, -2.0),
            Vec2::new(0.0, 0.5),
        );
        assert_eq!(msg.header.frame_id, "world");
        assert_eq!(msg.child_frame_id, "agent_2");
        assert_eq!(
            msg.header.stamp,
            Time {
                sec: 1,
                nanosec: 500_000_000
            }
        );
        let st = odom_state(&msg).unwrap();
        assert_eq!(st.stamp_nanos, 1_500_000_000);
        assert_eq!(st.position, Vec2::new(1.0, -2.0));
        assert_eq!(st.velocity, Vec2::new(0.0, 0.5));
        // heading +y: yaw pi/2
        let q = msg.pose.pose.orientation;
        assert!((q.z - (std::f64::consts::FRAC_PI_4).sin()).abs() < 1e-12);
    }

    #[test]
    fn non_finite_odometry_and_commands_are_refused() {
        let mut msg = odometry("a", 0, Vec2::zeros(), Vec2::zeros());
        msg.pose.pose.position.x = f64::NAN;
        assert!(odom_state(&msg).is_err());
        let mut cmd = command_msg(Vec2::new(0.1, 0.2), 7);
        assert_eq!(command_from_msg(&cmd).unwrap(), (7, Vec2::new(0.1, 0.2)));
        cmd.twist.linear.y = f64::INFINITY;
        assert!(command_from_msg(&cmd).is_err());
    }

    #[test]
    fn decision_round_trips_through_risk_state_with_names() {
        let names: Vec<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
        let d = Decision {
            command: Vec2::new(0.3, -0.1),
            nominal: Vec2::new(0.5, 0.0),
            risk: 2.5,
            neighbours: vec![
                NeighbourShare {
                    id: 0,
                    risk: 1.0,
                    share: 0.25,
                },
                NeighbourShare {
                    id: 2,
                    risk: 3.0,
                    share: 0.75,
                },
            ],
            status: QpStatus::Relaxed,
        };
        let msg = risk_msg("b", 9, &d, &names, 12.0);
        assert_eq!(msg.neighbour_ids, vec!["a", "c"]);
        assert_eq!(msg.status, RiskStateMsg::STATUS_RELAXED);
        let back = decision_from_risk(&msg, |n| names.iter().position(|m| m == n)).unwrap();
        assert_eq!(back, d);
    }

    #[test]
    fn malformed_risk_state_is_refused() {
        let names: Vec<String> = vec!["a".into()];
        let d = Decision::stop(Vec2::zeros());
        let mut msg = risk_msg("a", 0, &d, &names, 0.0);
        msg.status = 9;
        assert!(decision_from_risk(&msg, |_| Some(0)).is_err());
        msg.status = 0;
        msg.neighbour_ids.push("zz".into());
        assert!(decision_from_risk(&msg, |_| Some(0)).is_err());
    }
}
