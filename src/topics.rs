//! Every kind of message riskshare sends or records, in one table: its topic, its ROS 2
//! type ([`MsgType`], whose schema text bags carry) and the QoS its publishers offer.
//! The nodes ([`crate::ros`]) turn [`QosSpec`] into DDS QoS, the bag writer into
//! rosbag2's `offered_qos_profiles`, and the player reads a recorded topic's kind back
//! from its name, so none of them keeps a list of its own.

use crate::bag::MsgType;

/// A kind of riskshare topic.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum MessageKind {
    /// `/<agent>/odom`, `nav_msgs/msg/Odometry`: the simulator's state of the agent.
    Odom,
    /// `/<agent>/cmd_vel`, `geometry_msgs/msg/TwistStamped`: a single integrator's
    /// command (a velocity).
    CmdVel,
    /// `/<agent>/cmd_accel`, `geometry_msgs/msg/AccelStamped`: a double integrator's
    /// command (an acceleration).
    CmdAccel,
    /// `/<agent>/spec`, `riskshare_msgs/msg/AgentSpec`: the agent's specification.
    Spec,
    /// `/<agent>/risk`, `riskshare_msgs/msg/RiskState`: the agent's decision.
    Risk,
    /// `/clock`, `rosgraph_msgs/msg/Clock`.
    Clock,
    /// `/<agent>/cmd_vel_applied`, `geometry_msgs/msg/TwistStamped`: what the simulator
    /// integrated for the agent at each step (its own view, published by the simulator).
    AppliedCmd,
    /// `/<agent>/cmd_accel_applied`, `geometry_msgs/msg/AccelStamped`: the acceleration
    /// the simulator integrated for a double-integrator agent at each step.
    AppliedAccel,
    /// `/parameter_events`, `rcl_interfaces/msg/ParameterEvent`.
    ParameterEvents,
    /// `/diagnostics`, `diagnostic_msgs/msg/DiagnosticArray`: the simulator's account of
    /// each agent at each step (answered, missed, clamped).
    Diagnostics,
    /// `/riskshare/markers`, `visualization_msgs/msg/MarkerArray`: the scene of each
    /// step for RViz and Foxglove (frame `map`, [`crate::markers`]).
    Markers,
}

/// The QoS a kind's publishers offer, independent of any middleware.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct QosSpec {
    /// Reliable (else best effort).
    pub reliable: bool,
    /// Transient local (else volatile).
    pub transient_local: bool,
    /// Keep-last depth.
    pub depth: u32,
}

impl MessageKind {
    /// Every kind.
    pub const ALL: [MessageKind; 11] = [
        MessageKind::Odom,
        MessageKind::CmdVel,
        MessageKind::CmdAccel,
        MessageKind::Spec,
        MessageKind::Risk,
        MessageKind::Clock,
        MessageKind::AppliedCmd,
        MessageKind::AppliedAccel,
        MessageKind::ParameterEvents,
        MessageKind::Diagnostics,
        MessageKind::Markers,
    ];

    /// The base name of the topic (`odom`, `cmd_vel`, ...).
    pub fn base_name(self) -> &'static str {
        match self {
            MessageKind::Odom => "odom",
            MessageKind::CmdVel => "cmd_vel",
            MessageKind::CmdAccel => "cmd_accel",
            MessageKind::Spec => "spec",
            MessageKind::Risk => "risk",
            MessageKind::Clock => "clock",
            MessageKind::AppliedCmd => "cmd_vel_applied",
            MessageKind::AppliedAccel => "cmd_accel_applied",
            MessageKind::ParameterEvents => "parameter_events",
            MessageKind::Diagnostics => "diagnostics",
            MessageKind::Markers => "markers",
        }
    }

    /// The namespace of a global topic: `/riskshare` for the markers, `/` for the
    /// others (`/clock`, `/parameter_events`, `/diagnostics` keep their ROS names).
    pub fn global_namespace(self) -> &'static str {
        match self {
            MessageKind::Markers => "/riskshare",
            _ => "/",
        }
    }

    /// Whether the topic is one for the whole run (`/clock`, `/parameter_events`,
    /// `/diagnostics`, `/riskshare/markers`) rather than one per agent.
    pub fn is_global(self) -> bool {
        matches!(
            self,
            MessageKind::Clock
                | MessageKind::ParameterEvents
                | MessageKind::Diagnostics
                | MessageKind::Markers
        )
    }

    /// The message type.
    pub fn msg_type(self) -> MsgType {
        match self {
            MessageKind::Odom => MsgType::Odometry,
            MessageKind::CmdVel | MessageKind::AppliedCmd => MsgType::TwistStamped,
            MessageKind::CmdAccel | MessageKind::AppliedAccel => MsgType::AccelStamped,
            MessageKind::Spec => MsgType::AgentSpec,
            MessageKind::Risk => MsgType::RiskState,
            MessageKind::Clock => MsgType::Clock,
            MessageKind::ParameterEvents => MsgType::ParameterEvent,
            MessageKind::Diagnostics => MsgType::DiagnosticArray,
            MessageKind::Markers => MsgType::MarkerArray,
        }
    }

    /// The ROS 2 package and type name, e.g. `("nav_msgs", "Odometry")`, from
    /// [`MsgType::name`] (`nav_msgs/msg/Odometry`).
    pub fn ros_type(self) -> (&'static str, &'static str) {
        let name = self.msg_type().name();
        let pkg = name.split('/').next().unwrap_or(name);
        let leaf = name.rsplit('/').next().unwrap_or(name);
        (pkg, leaf)
    }

    /// The QoS its publishers offer: reliable keep-last-1 (a late sample is superseded
    /// by the next, but none may be lost in lockstep), transient local for the specs
    /// (an agent that starts late still gets them), best effort for `/clock` (as
    /// rclcpp), rclcpp's keep-last-1000 for `/parameter_events`, 10 for `/diagnostics`
    /// and the markers (a viewer that falls behind still gets the arrays that delete).
    pub fn qos(self) -> QosSpec {
        let reliable = QosSpec {
            reliable: true,
            transient_local: false,
            depth: 1,
        };
        match self {
            MessageKind::Odom
            | MessageKind::CmdVel
            | MessageKind::CmdAccel
            | MessageKind::Risk
            | MessageKind::AppliedCmd
            | MessageKind::AppliedAccel => reliable,
            MessageKind::Spec => QosSpec {
                transient_local: true,
                ..reliable
            },
            MessageKind::Clock => QosSpec {
                reliable: false,
                ..reliable
            },
            MessageKind::ParameterEvents => QosSpec {
                depth: 1000,
                ..reliable
            },
            MessageKind::Diagnostics | MessageKind::Markers => QosSpec {
                depth: 10,
                ..reliable
            },
        }
    }

    /// The command topic of an agent (`cmd_accel` for a double integrator, else
    /// `cmd_vel`), and the simulator's topic of what it applied.
    pub fn commands(double_integrator: bool) -> (MessageKind, MessageKind) {
        if double_integrator {
            (MessageKind::CmdAccel, MessageKind::AppliedAccel)
        } else {
            (MessageKind::CmdVel, MessageKind::AppliedCmd)
        }
    }

    /// The topic of this kind for `agent` (`/agent_0/odom`; global kinds ignore it).
    pub fn topic(self, agent: &str) -> String {
        if self.is_global() {
            match self.global_namespace() {
                "/" => format!("/{}", self.base_name()),
                ns => format!("{ns}/{}", self.base_name()),
            }
        } else {
            format!("/{agent}/{}", self.base_name())
        }
    }

    /// The kind of a riskshare topic name, if it is one.
    pub fn of_topic(topic: &str) -> Option<MessageKind> {
        MessageKind::ALL.into_iter().find(|k| {
            if k.is_global() {
                topic == k.topic("")
            } else {
                topic
                    .strip_prefix('/')
                    .and_then(|t| t.strip_suffix(k.base_name()))
                    .and_then(|agent| agent.strip_suffix('/'))
                    .is_some_and(|agent| !agent.is_empty() && !agent.contains('/'))
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_is_found_back_from_its_topic_and_nothing_else_is() {
        for k in MessageKind::ALL {
            assert_eq!(MessageKind::of_topic(&k.topic("agent_3")), Some(k), "{k:?}");
        }
        assert_eq!(MessageKind::Markers.topic("agent_3"), "/riskshare/markers");
        assert_eq!(
            MessageKind::Markers.ros_type(),
            ("visualization_msgs", "MarkerArray")
        );
        for other in [
            "/agent_3/cmd",
            "/a/b/odom",
            "//odom",
            "/odom",
            "/clock/x",
            "/markers",
            "/riskshare/markers/x",
        ] {
            assert_eq!(MessageKind::of_topic(other), None, "{other}");
        }
    }

    #[test]
    fn the_type_names_are_the_schemas_ones() {
        assert_eq!(MessageKind::Odom.ros_type(), ("nav_msgs", "Odometry"));
        assert_eq!(
            MessageKind::ParameterEvents.ros_type(),
            ("rcl_interfaces", "ParameterEvent")
        );
        assert_eq!(MessageKind::AppliedCmd.msg_type(), MsgType::TwistStamped);
        assert_eq!(
            MessageKind::CmdAccel.ros_type(),
            ("geometry_msgs", "AccelStamped")
        );
        assert_eq!(MessageKind::AppliedAccel.msg_type(), MsgType::AccelStamped);
    }

    #[test]
    fn a_double_integrator_commands_on_cmd_accel_with_cmd_vel_qos() {
        assert_eq!(
            MessageKind::commands(true),
            (MessageKind::CmdAccel, MessageKind::AppliedAccel)
        );
        assert_eq!(
            MessageKind::commands(false),
            (MessageKind::CmdVel, MessageKind::AppliedCmd)
        );
        assert_eq!(MessageKind::CmdAccel.topic("V1"), "/V1/cmd_accel");
        assert_eq!(MessageKind::CmdAccel.qos(), MessageKind::CmdVel.qos());
        assert_eq!(
            MessageKind::AppliedAccel.qos(),
            MessageKind::AppliedCmd.qos()
        );
    }
}
