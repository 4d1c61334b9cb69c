//! rosbag2's YAML documents, written and read through a YAML library: the
//! `offered_qos_profiles` of a channel (a list of publisher profiles, rmw's enum values
//! as integers, as rosbag2 up to metadata version 8 writes them) and the bag metadata
//! (version 8) of the `rosbag2` metadata record.

use serde::Serialize;
use std::collections::BTreeMap;

/// A DDS duration as rosbag2 writes it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct YamlDuration {
    /// Seconds.
    pub sec: u64,
    /// Nanoseconds.
    pub nsec: u64,
}

/// rmw's "infinite" duration, which DDS offers for deadline, lifespan and lease.
pub const INFINITE: YamlDuration = YamlDuration {
    sec: 9_223_372_036,
    nsec: 854_775_807,
};

/// One publisher's offered QoS, with all nine keys rosbag2 writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct OfferedQos {
    /// 1 keep last, 2 keep all.
    pub history: u8,
    /// History depth.
    pub depth: u32,
    /// 1 reliable, 2 best effort.
    pub reliability: u8,
    /// 1 transient local, 2 volatile.
    pub durability: u8,
    /// Deadline.
    pub deadline: YamlDuration,
    /// Lifespan.
    pub lifespan: YamlDuration,
    /// 1 automatic.
    pub liveliness: u8,
    /// Liveliness lease.
    pub liveliness_lease_duration: YamlDuration,
    /// Always false for ROS topics.
    pub avoid_ros_namespace_conventions: bool,
}

impl OfferedQos {
    /// Keep last `depth`, reliable or best effort, transient local or volatile, every
    /// duration infinite, automatic liveliness.
    pub fn new(depth: u32, best_effort: bool, transient_local: bool) -> Self {
        Self {
            history: 1,
            depth,
            reliability: if best_effort { 2 } else { 1 },
            durability: if transient_local { 1 } else { 2 },
            deadline: INFINITE,
            lifespan: INFINITE,
            liveliness: 1,
            liveliness_lease_duration: INFINITE,
            avoid_ros_namespace_conventions: false,
        }
    }
}

/// The `offered_qos_profiles` YAML of a channel whose one publisher offers `qos`.
pub fn offered_qos_yaml(qos: &OfferedQos) -> String {
    // Serializing plain integers, booleans and nested structs cannot fail.
    serde_yaml_ng::to_string(&[qos]).unwrap_or_default()
}

/// The profiles of an `offered_qos_profiles` YAML document as key -> value mappings (a
/// value is a number, a policy name, or a `sec`/`nsec` mapping); an empty document is
/// an empty list.
pub fn parse_offered_qos(
    yaml: &str,
) -> Result<Vec<BTreeMap<String, serde_yaml_ng::Value>>, String> {
    if yaml.trim().is_empty() {
        return Ok(Vec::new());
    }
    serde_yaml_ng::from_str::<Option<Vec<BTreeMap<String, serde_yaml_ng::Value>>>>(yaml)
        .map(Option::unwrap_or_default)
        .map_err(|e| format!("offered_qos_profiles is not a list of profiles: {e}"))
}

#[derive(Serialize)]
struct Nanoseconds {
    nanoseconds: u64,
}

#[derive(Serialize)]
struct SinceEpoch {
    nanoseconds_since_epoch: u64,
}

#[derive(Serialize)]
struct TopicMetadata<'a> {
    name: &'a str,
    #[serde(rename = "type")]
    ty: &'a str,
    serialization_format: &'a str,
    offered_qos_profiles: &'a str,
    type_description_hash: &'a str,
}

#[derive(Serialize)]
struct TopicWithCount<'a> {
    topic_metadata: TopicMetadata<'a>,
    message_count: u64,
}

#[derive(Serialize)]
struct BagMetadata<'a> {
    version: u32,
    storage_identifier: &'a str,
    duration: Nanoseconds,
    starting_time: SinceEpoch,
    message_count: u64,
    topics_with_message_count: Vec<TopicWithCount<'a>>,
    compression_format: &'a str,
    compression_mode: &'a str,
    relative_file_paths: Vec<String>,
    files: Vec<String>,
    custom_data: BTreeMap<String, String>,
    ros_distro: &'a str,
}

/// One channel as the bag metadata lists it.
#[derive(Clone, Copy, Debug)]
pub struct ChannelSummary<'a> {
    /// Topic.
    pub topic: &'a str,
    /// ROS 2 type name.
    pub ty: &'a str,
    /// Its `offered_qos_profiles` YAML.
    pub qos: &'a str,
    /// Messages written.
    pub count: u64,
}

/// rosbag2's bag metadata (version 8, storage `mcap`, serialization `cdr`) of a bag
/// spanning `start..=end` (ns) with `channels`.
pub fn metadata_yaml(
    start: u64,
    end: u64,
    channels: &[ChannelSummary<'_>],
    distro: &str,
) -> String {
    let doc = BagMetadata {
        version: 8,
        storage_identifier: "mcap",
        duration: Nanoseconds {
            nanoseconds: end.saturating_sub(start),
        },
        starting_time: SinceEpoch {
            nanoseconds_since_epoch: start,
        },
        message_count: channels.iter().map(|c| c.count).sum(),
        topics_with_message_count: channels
            .iter()
            .map(|c| TopicWithCount {
                topic_metadata: TopicMetadata {
                    name: c.topic,
                    ty: c.ty,
                    serialization_format: "cdr",
                    offered_qos_profiles: c.qos,
                    type_description_hash: "",
                },
                message_count: c.count,
            })
            .collect(),
        compression_format: "",
        compression_mode: "",
        relative_file_paths: Vec::new(),
        files: Vec::new(),
        custom_data: BTreeMap::new(),
        ros_distro: distro,
    };
    // Strings, integers and lists only: serializing cannot fail.
    serde_yaml_ng::to_string(&doc).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offered_qos_has_all_nine_keys_and_reads_back() {
        let y = offered_qos_yaml(&OfferedQos::new(1, false, true));
        let back = parse_offered_qos(&y).expect("parses");
        assert_eq!(back.len(), 1);
        let keys: Vec<&str> = back[0].keys().map(String::as_str).collect();
        assert_eq!(keys.len(), 9, "{keys:?}");
        assert_eq!(back[0]["durability"].as_u64(), Some(1));
        assert_eq!(back[0]["deadline"]["nsec"].as_u64(), Some(854_775_807));
    }

    #[test]
    fn bag_metadata_is_yaml_with_the_qos_text_as_a_string() {
        let qos = offered_qos_yaml(&OfferedQos::new(1, true, false));
        let y = metadata_yaml(
            5,
            25,
            &[ChannelSummary {
                topic: "/clock",
                ty: "rosgraph_msgs/msg/Clock",
                qos: &qos,
                count: 3,
            }],
            "jazzy",
        );
        let v: serde_yaml_ng::Value = serde_yaml_ng::from_str(&y).expect("yaml");
        assert_eq!(v["version"].as_u64(), Some(8));
        assert_eq!(v["duration"]["nanoseconds"].as_u64(), Some(20));
        let t = &v["topics_with_message_count"][0];
        assert_eq!(
            t["topic_metadata"]["offered_qos_profiles"].as_str(),
            Some(qos.as_str())
        );
        assert_eq!(t["message_count"].as_u64(), Some(3));
    }
}
