//! The nodes' side of the ROS 2 messages: the checked readers that input from the
//! network needs (finite numbers, known codes, valid specs). The message builders are
//! written once, in [`crate::bag::convert`], and re-exported here: a value means the
//! same on the wire and in a bag.

use crate::model::{AgentSpec, Decision, Vec2};
use crate::msgs::{AgentSpecMsg, Odometry, RiskStateMsg};

pub use crate::bag::convert::{accel_command, command, odometry, risk_state, spec_msg};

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

/// The specification carried by an `AgentSpec` message, validated by
/// [`crate::validate::agent_spec`] (the one place that decides).
pub fn spec_from_msg(msg: &AgentSpecMsg) -> Result<AgentSpec, crate::validate::InputError> {
    crate::validate::agent_spec(msg)
}

/// Rebuilds a [`Decision`] from an agent's `RiskState` received over DDS
/// ([`crate::bag::convert::decision_from_risk_state`], which also refuses non-finite
/// command and nominal velocities); `index_of` maps a neighbour name to its scenario
/// index. The command is the one the RiskState reports; the simulator overrides it
/// with the `cmd_vel` it applied.
pub fn decision_from_risk(
    msg: &RiskStateMsg,
    index_of: impl Fn(&str) -> Option<usize>,
) -> anyhow::Result<Decision> {
    crate::bag::convert::decision_from_risk_state(msg, index_of).map_err(anyhow::Error::msg)
}

/// A ros2-client parameter as `rcl_interfaces/msg/Parameter` (riskshare's mirror, which
/// bags record).
pub fn parameter(name: &str, value: &ros2_client::ParameterValue) -> crate::msgs::Parameter {
    let raw: ros2_client::parameters::raw::ParameterValue = value.clone().into();
    crate::msgs::Parameter {
        name: name.to_string(),
        value: crate::msgs::ParameterValue {
            r#type: raw.ptype,
            bool_value: raw.boolean_value,
            integer_value: raw.int_value,
            double_value: raw.double_value,
            string_value: raw.string_value,
            byte_array_value: raw.byte_array,
            bool_array_value: raw.bool_array,
            integer_array_value: raw.int_array,
            double_array_value: raw.double_array,
            string_array_value: raw.string_array,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Mat2, NeighbourShare, QpStatus};
    use crate::msgs::Time;

    fn spec() -> AgentSpec {
        AgentSpec {
            radius: 0.4,
            gamma: 1.5,
            u_max: 1.0,
            noise_mean: Vec2::new(0.01, -0.02),
            noise_cov: Mat2::new(1e-4, 2e-5, 2e-5, 3e-4),
            dynamics: Default::default(),
        }
    }

    #[test]
    fn spec_survives_the_message_and_keeps_the_row_major_covariance() {
        let s = spec();
        let msg = spec_msg("agent_1", 5, &s);
        assert_eq!(msg.noise_cov.0, [1e-4, 2e-5, 2e-5, 3e-4]);
        assert_eq!(spec_from_msg(&msg).unwrap(), s);
    }

    #[test]
    fn invalid_spec_from_the_network_is_refused_by_name() {
        let mut msg = spec_msg("agent_1", 0, &spec());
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
        // Commands are read by crate::validate::command, the one place that decides.
        let mut cmd = command(7, Vec2::new(0.1, 0.2));
        assert_eq!(cmd.header.stamp.to_nanos(), 7);
        assert_eq!(
            crate::validate::command(&cmd, f64::MAX).unwrap().velocity,
            Vec2::new(0.1, 0.2)
        );
        cmd.twist.linear.y = f64::INFINITY;
        assert!(crate::validate::command(&cmd, f64::MAX).is_err());
    }

    #[test]
    fn decision_round_trips_through_risk_state_with_names() {
        let names: Vec<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
        let d = Decision {
            command: Vec2::new(0.3, -0.1),
            nominal: Vec2::new(0.5, 0.0),
            risk: 2.5,
            neighbours: smallvec::smallvec![
                NeighbourShare {
                    id: 0,
                    risk: 1.0,
                    share: 0.25,
                    bound: 2.0,
                    allowance: 0.5,
                },
                NeighbourShare {
                    id: 2,
                    risk: 3.0,
                    share: 0.75,
                    bound: -1.0,
                    allowance: -0.75,
                },
            ],
            status: QpStatus::Relaxed,
            method: Some(crate::model::MethodParams::default()),
            observed: Default::default(),
        };
        let msg = risk_state("b", 9, &d, &names, 12.0);
        assert_eq!(msg.neighbour_ids, vec!["a", "c"]);
        assert_eq!(msg.status, RiskStateMsg::STATUS_RELAXED);
        let back = decision_from_risk(&msg, |n| names.iter().position(|m| m == n)).unwrap();
        assert_eq!(back, d);
    }

    #[test]
    fn parameters_keep_their_type_code_and_value() {
        let d = parameter("alpha", &ros2_client::ParameterValue::Double(0.9));
        assert_eq!((d.name.as_str(), d.value.r#type), ("alpha", 3));
        assert_eq!(d.value.double_value, 0.9);
        let s = parameter(
            "split",
            &ros2_client::ParameterValue::String("world".into()),
        );
        assert_eq!(
            (s.value.r#type, s.value.string_value.as_str()),
            (4, "world")
        );
    }

    #[test]
    fn malformed_risk_state_is_refused() {
        let names: Vec<String> = vec!["a".into()];
        let d = Decision::stop(Vec2::zeros(), None);
        let mut msg = risk_state("a", 0, &d, &names, 0.0);
        msg.status = 9;
        assert!(decision_from_risk(&msg, |_| Some(0)).is_err());
        msg.status = 0;
        msg.command.x = f64::NAN;
        assert!(decision_from_risk(&msg, |_| Some(0)).is_err());
        msg.command.x = 0.0;
        msg.neighbour_ids.push("zz".into());
        assert!(decision_from_risk(&msg, |_| Some(0)).is_err());
    }
}
