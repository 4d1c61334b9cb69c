//! The ROS 2 edge of riskshare: one `riskshare-agent` process per agent and one
//! `riskshare-sim` simulator, over ros2-client (pure Rust, RustDDS).
//!
//! Everything that touches DDS lives here; the mathematics stays in the pure core and is
//! called, never rewritten: the agent node calls [`crate::controller::act`], the
//! simulator steps [`crate::world::World`].
//!
//! Topics (all absolute, `rt/` prefixed on the wire as ROS 2 does):
//!
//! | topic | type | who | QoS |
//! | --- | --- | --- | --- |
//! | `/<agent>/odom` | `nav_msgs/msg/Odometry` | sim -> all | reliable, volatile, keep last 1 |
//! | `/<agent>/cmd_vel` | `geometry_msgs/msg/TwistStamped` | agent -> sim (single integrators) | reliable, volatile, keep last 1 |
//! | `/<agent>/cmd_accel` | `geometry_msgs/msg/AccelStamped` | agent -> sim (double integrators) | reliable, volatile, keep last 1 |
//! | `/<agent>/spec` | `riskshare_msgs/msg/AgentSpec` | agent -> all | reliable, transient local, keep last 1 |
//! | `/<agent>/risk` | `riskshare_msgs/msg/RiskState` | agent -> sim, tools | reliable, volatile, keep last 1 |
//! | `/clock` | `rosgraph_msgs/msg/Clock` | sim -> all | best effort, volatile, keep last 1 (as rclcpp) |
//!
//! No agent subscribes to another agent's `risk`, `cmd_vel` or `cmd_accel`.

pub mod agent;
pub mod context;
pub mod convert;
pub mod replay;
pub mod rustdds;
pub mod sim;
pub mod type_hash;

use ros2_client::{
    MessageTypeName, Name,
    qos::{Durability, History, QosProfile, Reliability, WhenFull},
};
use std::time::Duration;

pub use context::{DiscoveryRange, RosContextConfig, make_context};

/// The `world` frame every pose and twist is expressed in.
pub use crate::bag::convert::WORLD_FRAME;

pub use crate::topics::MessageKind;

/// What DDS needs of a [`MessageKind`]: its QoS (from [`crate::topics::QosSpec`]) and
/// its type name.
pub trait DdsKind {
    /// The QoS profile both ends of this topic use.
    fn dds_qos(self) -> QosProfile;
    /// The ros2-client type name (its DDS form is `pkg::msg::dds_::Type_`).
    fn type_name(self) -> MessageTypeName;
}

impl DdsKind for MessageKind {
    fn dds_qos(self) -> QosProfile {
        if self == MessageKind::Clock {
            // What ros2-client's own `/clock` reader uses.
            return QosProfile::subscription_default();
        }
        let q = MessageKind::qos(self);
        let base = if q.reliable {
            reliable_qos()
        } else {
            reliable_qos().reliability(Reliability::BestEffort)
        };
        base.durability(if q.transient_local {
            Durability::TransientLocal
        } else {
            Durability::Volatile
        })
        .history(History::KeepLast {
            depth: q.depth as usize,
        })
    }

    fn type_name(self) -> MessageTypeName {
        let (pkg, ty) = self.ros_type();
        MessageTypeName::new(pkg, ty)
    }
}

/// Reliable, volatile, keep-last-1: a late sample is superseded by the next one, so
/// only the newest matters, but none may be lost in lockstep mode.
pub fn reliable_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability(Reliability::Reliable {
            when_full: WhenFull::Wait(Duration::from_millis(100)),
        })
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 1 })
}

/// The latched specification: reliable, transient local, keep-last-1, so an agent that
/// starts late still receives every neighbour's specification.
pub fn spec_qos() -> QosProfile {
    reliable_qos().durability(Durability::TransientLocal)
}

/// The ROS topic name of `kind` for `agent` (`/agent_0/odom`; `/clock` ignores `agent`).
pub fn topic_name(agent: &str, kind: MessageKind) -> String {
    kind.topic(agent)
}

/// The ros2-client [`Name`] of `kind` for `agent`; fails on an agent name that is not a
/// valid ROS name token (letters, digits, single underscores, not starting with a digit).
pub fn topic_ros_name(agent: &str, kind: MessageKind) -> anyhow::Result<Name> {
    if agent.is_empty() && !kind.is_global() {
        anyhow::bail!("an agent name must not be empty");
    }
    let name = if kind.is_global() {
        Name::new(kind.global_namespace(), kind.base_name())
    } else {
        Name::new(&format!("/{agent}"), kind.base_name())
    };
    name.map_err(|e| {
        anyhow::anyhow!(
            "agent name {agent:?} cannot be used in a ROS 2 topic name ({e:?}); \
             use letters, digits and single underscores, not starting with a digit"
        )
    })
}

/// The DDS topic name on the wire (`rt/agent_0/odom`).
pub fn dds_topic_name(agent: &str, kind: MessageKind) -> String {
    format!("rt{}", topic_name(agent, kind))
}

/// A ROS 2 node name for an agent or the simulator: the agent name itself when it is a
/// valid node name.
pub fn node_name(base: &str) -> anyhow::Result<ros2_client::NodeName> {
    ros2_client::NodeName::new("/", base)
        .map_err(|e| anyhow::anyhow!("{base:?} is not a valid ROS 2 node name: {e:?}"))
}

/// Spawns a task that forwards every sample of `sub` into `tx`, mapped by `tag` (a read
/// error by `bad`). Abort the returned handle before dropping the DDS context: a reader
/// must not outlive its participant.
pub(crate) fn forward<M, E, F, B>(
    sub: ros2_client::Subscription<M>,
    tx: tokio::sync::mpsc::UnboundedSender<E>,
    tag: F,
    bad: B,
) -> tokio::task::JoinHandle<()>
where
    M: serde::de::DeserializeOwned + Send + Sync + 'static,
    E: Send + 'static,
    F: Fn(M, ros2_client::MessageInfo) -> E + Send + 'static,
    B: Fn(String) -> E + Send + 'static,
{
    use futures::StreamExt;
    tokio::spawn(async move {
        let stream = sub.async_stream();
        futures::pin_mut!(stream);
        while let Some(item) = stream.next().await {
            let ev = match item {
                Ok((msg, info)) => tag(msg, info),
                Err(e) => bad(format!("{e:?}")),
            };
            if tx.send(ev).is_err() {
                break;
            }
        }
    })
}

/// A multi-thread tokio runtime with `workers` worker threads and every driver enabled:
/// what the nodes and `riskshare replay` run on.
pub fn runtime(workers: usize) -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(workers)
        .enable_all()
        .build()
        .map_err(|e| anyhow::anyhow!("cannot start the async runtime: {e}"))
}

/// Starts `node`'s spinner (graph, `/clock`, parameter services) as a task on the
/// current tokio runtime (call it from within one). The nodes hand the returned task to
/// `close_node` when they shut down.
///
/// A plain function, not an `async` one: the spinner's future (ros2-client's largest
/// state machine) is then compiled once, here, and not again in every binary and test
/// that starts a node (an `async fn` or a `tokio::spawn(spinner.spin())` at the call site
/// makes each calling crate compile it anew).
pub fn spawn_spinner(node: &mut ros2_client::Node) -> anyhow::Result<tokio::task::JoinHandle<()>> {
    let spinner = node
        .spinner()
        .map_err(|e| anyhow::anyhow!("cannot create spinner: {e:?}"))?;
    Ok(tokio::spawn(async move {
        if let Err(e) = spinner.spin().await {
            tracing::error!("spinner stopped: {e:?}");
        }
    }))
}

/// Shuts a node down in order (drop its endpoints first): the node, whose drop tells the
/// spinner to stop (once: a second request would find the spinner gone and log an
/// error), then, once the spinner and the readers it holds are gone, the participant.
pub(crate) async fn close_node(
    node: ros2_client::Node,
    spinner: tokio::task::JoinHandle<()>,
    context: ros2_client::Context,
) {
    drop(node);
    if tokio::time::timeout(Duration::from_secs(2), spinner)
        .await
        .is_err()
    {
        tracing::warn!("the node's spinner did not stop within 2 s");
    }
    drop(context);
}

/// The `kind` topic of `agent` (`/clock` ignores `agent`) on `node`, with its ROS 2
/// type and QoS.
pub fn create_topic(
    node: &ros2_client::Node,
    agent: &str,
    kind: MessageKind,
) -> anyhow::Result<ros2_client::dds::rustdds::Topic> {
    node.create_topic(
        &topic_ros_name(agent, kind)?,
        kind.type_name(),
        &kind.dds_qos(),
    )
    .map_err(|e| anyhow::anyhow!("{} topic of {agent}: {e:?}", kind.base_name()))
}

/// A publisher on the `kind` topic of `agent`, with the topic's QoS.
pub fn create_publisher<M: serde::Serialize>(
    node: &mut ros2_client::Node,
    agent: &str,
    kind: MessageKind,
) -> anyhow::Result<ros2_client::Publisher<M>> {
    let topic = create_topic(node, agent, kind)?;
    node.create_publisher(&topic, Some(kind.dds_qos()))
        .map_err(|e| anyhow::anyhow!("{} publisher of {agent}: {e:?}", kind.base_name()))
}

/// A subscription with `qos` on the `kind` topic of `agent`. (RustDDS 0.15.1 refused to
/// create readers while its queue of new readers, bounded at 100, was full, which 50
/// agent processes starting at once on two cores met; the vendored copy's queue is
/// unbounded, vendor/README.md, so no retry is needed.)
pub(crate) fn subscribe<M: 'static>(
    node: &mut ros2_client::Node,
    agent: &str,
    kind: MessageKind,
    qos: QosProfile,
) -> anyhow::Result<ros2_client::Subscription<M>> {
    let topic = &create_topic(node, agent, kind)?;
    node.create_subscription::<M>(topic, Some(qos))
        .map_err(|e| anyhow::anyhow!("{} subscription of {agent}: {e:?}", kind.base_name()))
}

/// A publisher of one agent's commands: `TwistStamped` velocities for a single
/// integrator, `AccelStamped` accelerations for a double integrator (the agent's
/// `cmd_vel` / `cmd_accel`, or the simulator's `cmd_vel_applied` /
/// `cmd_accel_applied`).
pub enum CommandPublisher {
    /// A single integrator's.
    Velocity(ros2_client::Publisher<crate::msgs::TwistStamped>),
    /// A double integrator's.
    Acceleration(ros2_client::Publisher<crate::msgs::AccelStamped>),
}

impl CommandPublisher {
    /// The publisher of `agent`'s commands (`accel`: a double integrator's) on its
    /// command topic, or (`applied`) on the simulator's topic of what it applied.
    pub fn create(
        node: &mut ros2_client::Node,
        agent: &str,
        accel: bool,
        applied: bool,
    ) -> anyhow::Result<Self> {
        let (cmd, applied_kind) = MessageKind::commands(accel);
        let kind = if applied { applied_kind } else { cmd };
        Ok(if accel {
            CommandPublisher::Acceleration(create_publisher(node, agent, kind)?)
        } else {
            CommandPublisher::Velocity(create_publisher(node, agent, kind)?)
        })
    }

    /// Whether this publisher has matched a subscription of the participant `peer`
    /// belongs to (`Publisher::has_matched_subscription_of`).
    pub fn has_matched_subscription_of(
        &self,
        node: &ros2_client::Node,
        peer: ros2_client::Gid,
    ) -> bool {
        match self {
            CommandPublisher::Velocity(p) => p.has_matched_subscription_of(node, peer),
            CommandPublisher::Acceleration(p) => p.has_matched_subscription_of(node, peer),
        }
    }

    /// Publishes the command `u` (m/s or m/s^2) stamped `stamp_nanos` (the observation
    /// it answers, or the step it was applied at).
    pub fn publish(&self, stamp_nanos: u64, u: crate::model::Vec2) -> Result<(), String> {
        match self {
            CommandPublisher::Velocity(p) => p
                .publish(convert::command(stamp_nanos, u))
                .map_err(|e| format!("{e:?}")),
            CommandPublisher::Acceleration(p) => p
                .publish(convert::accel_command(stamp_nanos, u))
                .map_err(|e| format!("{e:?}")),
        }
    }
}

/// Aborts the forwarding tasks and waits until they are gone (their readers dropped).
pub(crate) async fn stop_tasks(tasks: Vec<tokio::task::JoinHandle<()>>) {
    for t in &tasks {
        t.abort();
    }
    for t in tasks {
        let _ = t.await;
    }
}

/// Human-readable logs on stderr (`RUST_LOG` overrides the default filter), with one
/// known-harmless library error dropped (see [`rustdds::is_known_noise`]).
pub fn init_tracing() {
    use tracing_subscriber::{Layer as _, layer::SubscriberExt as _, util::SubscriberInitExt as _};
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(rustdds::LOG_FILTER));
    let fmt = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_filter(filter);
    let _ = tracing_subscriber::registry()
        .with(rustdds::KnownNoise)
        .with(fmt)
        .try_init();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_clock_type_inconsistency_is_dropped_from_the_logs() {
        use std::sync::{Arc, Mutex};
        use tracing_subscriber::layer::SubscriberExt as _;
        struct Count(Arc<Mutex<Vec<String>>>);
        impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for Count {
            fn on_event(
                &self,
                event: &tracing::Event<'_>,
                _: tracing_subscriber::layer::Context<'_, S>,
            ) {
                if let Ok(mut v) = self.0.lock() {
                    v.push(event.metadata().level().to_string());
                }
            }
        }
        let seen = Arc::new(Mutex::new(Vec::new()));
        let subscriber = tracing_subscriber::registry()
            .with(rustdds::KnownNoise)
            .with(Count(Arc::clone(&seen)));
        tracing::subscriber::with_default(subscriber, || {
            let clock = "\"builtin_interfaces::msg::dds_::Time_\" new type: \"rosgraph_msgs::msg::dds_::Clock_\"";
            tracing::error!("Inconsistent topic update from GUID {{..}}: type was: {clock}");
            tracing::error!(
                "Inconsistent topic update from GUID {{..}}: type was: \"a::Odometry_\" new type: \"b::Pose_\""
            );
            tracing::error!("something else broke");
            tracing::warn!("Inconsistent topic update {clock}");
        });
        let seen = seen.lock().expect("lock").clone();
        assert_eq!(seen, vec!["ERROR", "ERROR", "WARN"], "{seen:?}");
    }

    #[test]
    fn dds_type_names_are_the_ros2_ones() {
        assert_eq!(
            MessageKind::Odom.type_name().dds_msg_type(),
            "nav_msgs::msg::dds_::Odometry_"
        );
        assert_eq!(
            MessageKind::CmdVel.type_name().dds_msg_type(),
            "geometry_msgs::msg::dds_::TwistStamped_"
        );
        assert_eq!(
            MessageKind::Spec.type_name().dds_msg_type(),
            "riskshare_msgs::msg::dds_::AgentSpec_"
        );
        assert_eq!(
            MessageKind::Risk.type_name().dds_msg_type(),
            "riskshare_msgs::msg::dds_::RiskState_"
        );
        assert_eq!(
            MessageKind::Clock.type_name().dds_msg_type(),
            "rosgraph_msgs::msg::dds_::Clock_"
        );
    }

    #[test]
    fn topic_names_are_absolute_and_rt_prefixed_on_the_wire() {
        let node = ros2_client::NodeName::new("/", "someone").unwrap();
        for kind in [
            MessageKind::Odom,
            MessageKind::CmdVel,
            MessageKind::Spec,
            MessageKind::Risk,
        ] {
            let name = topic_ros_name("agent_3", kind).unwrap();
            assert_eq!(
                name.to_dds_name("rt", &node, ""),
                format!("rt/agent_3/{}", kind.base_name())
            );
            assert_eq!(
                dds_topic_name("agent_3", kind),
                name.to_dds_name("rt", &node, "")
            );
        }
        let clock = topic_ros_name("ignored", MessageKind::Clock).unwrap();
        assert_eq!(clock.to_dds_name("rt", &node, ""), "rt/clock");
    }

    #[test]
    fn invalid_agent_names_are_refused_with_the_name_in_the_error() {
        for bad in ["3agent", "a b", "a__b", ""] {
            let err = topic_ros_name(bad, MessageKind::Odom);
            assert!(err.is_err(), "{bad:?} accepted");
        }
        let msg = topic_ros_name("a b", MessageKind::Odom)
            .unwrap_err()
            .to_string();
        assert!(msg.contains("\"a b\""), "{msg}");
    }

    #[test]
    fn spec_is_latched_and_reliable_and_state_topics_are_reliable() {
        assert_eq!(
            MessageKind::Spec.dds_qos().durability,
            Durability::TransientLocal
        );
        assert!(matches!(
            MessageKind::Spec.dds_qos().reliability,
            Reliability::Reliable { .. }
        ));
        for kind in [MessageKind::Odom, MessageKind::CmdVel, MessageKind::Risk] {
            assert_eq!(kind.dds_qos().durability, Durability::Volatile);
            assert!(matches!(
                kind.dds_qos().reliability,
                Reliability::Reliable { .. }
            ));
        }
    }
}
