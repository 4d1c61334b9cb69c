//! Every accommodation riskshare makes for RustDDS 0.15.1 (through ros2-client 0.12),
//! in one place, each with its reason. Fixes that belong in RustDDS itself are carried
//! as a patch of a vendored copy instead (`vendor/README.md`): its discovery
//! notifications and its queue of new readers are unbounded, which removed a deadlock
//! and a retry from riskshare.
//!
//! Here:
//! - [`LOG_FILTER`]: RustDDS logs a harmless "leave_multicast_group: No such device" at
//!   every exit where `lo` has no multicast (network namespaces); that module's logs are
//!   off, RustDDS's others at error level.
//! - [`is_known_noise`] / [`KnownNoise`]: every ros2-client spinner subscribes to
//!   `/clock` as `builtin_interfaces/Time` while the simulator publishes the standard
//!   `rosgraph_msgs/Clock`; RustDDS's discovery reports the two type names as an
//!   inconsistent topic at every run. That one message is dropped.
//! - [`DISCOVERY_POLL`]: how often the simulator re-reads matched counts while it waits
//!   for agents; not faster, because every read clones RustDDS's discovered writers
//!   under the discovery database's lock, which secure discovery also needs.
//! - [`AUTO_SPEC_TOPICS_MAX_AGENTS`]: RustDDS keeps at most 4096 discovered readers per
//!   participant (the resource limits of its SEDP subscription reader); past that,
//!   announcements are dropped and some readers are never matched. Subscribing to every
//!   neighbour's `spec` topic doubles an agent's readers, so above this many agents the
//!   agents take their neighbours' specs from the scenario (`--neighbour-specs auto`).
//! - In [`super::context`]: loopback discovery binds to 127.0.0.1 only; beyond 12
//!   participants `lo` needs the MULTICAST flag (RustDDS probes only 12 localhost
//!   participant slots by unicast) and the context says so; the realtime simulator's
//!   odometry fan-out goes by loopback multicast when `lo` has it
//!   (`RosContextConfig::multicast_fan_out`).

use std::time::Duration;

/// The default log filter of the nodes (`RUST_LOG` overrides it).
pub const LOG_FILTER: &str = "info,rustdds=error,rustdds::network::udp_listener=off,\
                              ros2_client=warn,ros2_client::distributions=error";

/// How often the simulator re-checks DDS matching counts while no sample arrives.
pub const DISCOVERY_POLL: Duration = Duration::from_millis(250);

/// Largest scenario for which `--neighbour-specs auto` subscribes to the spec topics.
pub const AUTO_SPEC_TOPICS_MAX_AGENTS: usize = 32;

/// Whether a log message is the one known-harmless library error: every node's
/// ros2-client spinner subscribes to `/clock` as `builtin_interfaces/Time`, while the
/// simulator publishes the standard `rosgraph_msgs/Clock`, and RustDDS's discovery
/// reports the two type names of `/clock` as an inconsistent topic at every run.
pub fn is_known_noise(message: &str) -> bool {
    message.starts_with("Inconsistent topic update")
        && message.contains("builtin_interfaces::msg::dds_::Time_")
        && message.contains("rosgraph_msgs::msg::dds_::Clock_")
}

/// Drops the events [`is_known_noise`] recognises (error level only: nothing else is
/// formatted for the check).
pub struct KnownNoise;

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for KnownNoise {
    fn event_enabled(
        &self,
        event: &tracing::Event<'_>,
        _: tracing_subscriber::layer::Context<'_, S>,
    ) -> bool {
        if *event.metadata().level() != tracing::Level::ERROR {
            return true;
        }
        struct Message(String);
        impl tracing::field::Visit for Message {
            fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn std::fmt::Debug) {
                if field.name() == "message" {
                    self.0 = format!("{value:?}");
                }
            }
            fn record_str(&mut self, field: &tracing::field::Field, value: &str) {
                if field.name() == "message" {
                    self.0 = value.to_string();
                }
            }
        }
        let mut m = Message(String::new());
        event.record(&mut m);
        !is_known_noise(&m.0)
    }
}
