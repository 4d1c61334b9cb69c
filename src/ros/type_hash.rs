//! ROS 2 type hashes (REP 2011, `RIHS01_<sha256>`) of the message and service types that
//! riskshare's endpoints carry, announced in each endpoint's USER_DATA as `rmw` does
//! (`typehash=RIHS01_...;`), so that `ros2 topic info -v` and rclpy's
//! `get_publishers_info_by_topic` show a type hash instead of `INVALID`.
//!
//! The table is generated from the type description files that ROS 2's own generator
//! wrote (the rclpy wheels' ones, and riskshare_msgs' from
//! `launch_scripts/build_msgs_python.sh`) by `launch_scripts/gen_type_hashes.py`;
//! tests/type_hashes.rs checks it against those files. The hashes are those of the ROS 2
//! release the wheels in `tests/interop/requirements.txt` belong to.

use ros2_client::dds::rustdds::DomainParticipant;

/// `(DDS type name, ROS 2 type hash)`, sorted by type name. A service's request and
/// reply topics carry the hashes of its `_Request` and `_Response` messages.
pub const TYPE_HASHES: &[(&str, &str)] = &[
    (
        "builtin_interfaces::msg::dds_::Time_",
        "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197",
    ),
    (
        "diagnostic_msgs::msg::dds_::DiagnosticArray_",
        "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e",
    ),
    (
        "geometry_msgs::msg::dds_::AccelStamped_",
        "RIHS01_ef1df9eabae0a708cc049a061ebcddc4e2a5f745730100ba680e086a9698b165",
    ),
    (
        "geometry_msgs::msg::dds_::TwistStamped_",
        "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
    ),
    (
        "nav_msgs::msg::dds_::Odometry_",
        "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    ),
    (
        "rcl_interfaces::msg::dds_::Log_",
        "RIHS01_e28ce254ca8abc06abf92773b74602cdbf116ed34fbaf294fb9f81da9f318eac",
    ),
    (
        "rcl_interfaces::msg::dds_::ParameterEvent_",
        "RIHS01_043e627780fcad87a22d225bc2a037361dba713fca6a6b9f4b869a5aa0393204",
    ),
    (
        "rcl_interfaces::srv::dds_::DescribeParameters_Request_",
        "RIHS01_05dd1c2bc87dec2627105c8070d6f9725c781a4f2ab852975bf105462b82b644",
    ),
    (
        "rcl_interfaces::srv::dds_::DescribeParameters_Response_",
        "RIHS01_ad6747319613c6131589e062e095b469a46cc764f7d0f12a001a49e6cd893995",
    ),
    (
        "rcl_interfaces::srv::dds_::GetParameterTypes_Request_",
        "RIHS01_87d7ec5ef545d4daa289d500025d31fb2437bc8b8365ca367161c4dac4be33fd",
    ),
    (
        "rcl_interfaces::srv::dds_::GetParameterTypes_Response_",
        "RIHS01_ac1335dce67c478e669434f6ac2fbff34fcd529580f272d3006785ba8b54e47f",
    ),
    (
        "rcl_interfaces::srv::dds_::GetParameters_Request_",
        "RIHS01_135a9e1c3d7cebef792f6687d7ddf99949b21a0bd9a320d863a9110a3f5cf4d6",
    ),
    (
        "rcl_interfaces::srv::dds_::GetParameters_Response_",
        "RIHS01_9fa773b46e39cc5d02db6224d8fd520bb9caeeffc2b27c96c1e59431baba9f2a",
    ),
    (
        "rcl_interfaces::srv::dds_::ListParameters_Request_",
        "RIHS01_a1b0b5d6b967a5b8ac5bc8563c3ea678f349e312a6a4967227c5a96bc5ce38df",
    ),
    (
        "rcl_interfaces::srv::dds_::ListParameters_Response_",
        "RIHS01_31b937b82de3612426be79f231e386259f97e8dc843e3f2845288b4bfa296bdd",
    ),
    (
        "rcl_interfaces::srv::dds_::SetParametersAtomically_Request_",
        "RIHS01_db0bd950ed5ed867a0e90b225e44dea382d762c0762ff3e0ee842190042a59e5",
    ),
    (
        "rcl_interfaces::srv::dds_::SetParametersAtomically_Response_",
        "RIHS01_31b1a38c5b0b9d893ee24da45f69638f4561c78461d82d52750f429b534502b8",
    ),
    (
        "rcl_interfaces::srv::dds_::SetParameters_Request_",
        "RIHS01_130d46386b7e84ea9ecf60608a4d83cbe5e5cb7c6cc5b712b7a4e3a6c254e932",
    ),
    (
        "rcl_interfaces::srv::dds_::SetParameters_Response_",
        "RIHS01_7a0e8140a0b8d98308fa81a5403a766e610af29a239caf54b7553227906fc266",
    ),
    (
        "riskshare_msgs::msg::dds_::AgentSpec_",
        "RIHS01_01ef7342b8ed8330804b9a1a30d6b44076025b89b0a86c50f986dab9840ef696",
    ),
    (
        "riskshare_msgs::msg::dds_::RiskState_",
        "RIHS01_908f7d820e7b6e6dd11f35f78dd1b7e10dcc3f16355451387b3fd1febe34007a",
    ),
    (
        "rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_",
        "RIHS01_91a0593bacdcc50ea9bdcf849a938b128412cc1ea821245c663bcd26f83c295e",
    ),
    (
        "rosgraph_msgs::msg::dds_::Clock_",
        "RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564",
    ),
    (
        "visualization_msgs::msg::dds_::MarkerArray_",
        "RIHS01_86cb8800b6fb05b5eff1abd7a56f62a5641d3ae9a1c29e78e67e704f1d067dcf",
    ),
];

/// The type hash announced for the DDS type `dds_type_name`, if riskshare knows it.
pub fn type_hash(dds_type_name: &str) -> Option<&'static str> {
    TYPE_HASHES
        .binary_search_by(|(name, _)| name.cmp(&dds_type_name))
        .ok()
        .map(|i| TYPE_HASHES[i].1)
}

/// The USER_DATA octets that carry `hash`, as rmw writes them.
pub fn user_data(hash: &str) -> Vec<u8> {
    format!("typehash={hash};").into_bytes()
}

/// Makes every endpoint of a type in [`TYPE_HASHES`] that `participant` creates from now
/// on announce its type hash.
pub fn announce(participant: &DomainParticipant) {
    for (name, hash) in TYPE_HASHES {
        participant.set_endpoint_user_data(name, user_data(hash));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_is_sorted_without_duplicates_so_lookups_find_every_entry() {
        for pair in TYPE_HASHES.windows(2) {
            assert!(pair[0].0 < pair[1].0, "{:?} before {:?}", pair[0], pair[1]);
        }
        for (name, hash) in TYPE_HASHES {
            assert_eq!(type_hash(name), Some(*hash));
            assert!(
                hash.starts_with("RIHS01_") && hash.len() == 7 + 64,
                "{hash}"
            );
        }
        assert_eq!(type_hash("nav_msgs::msg::dds_::Nope_"), None);
    }

    #[test]
    fn user_data_is_rmws_typehash_entry() {
        assert_eq!(user_data("RIHS01_ab"), b"typehash=RIHS01_ab;".to_vec());
    }
}
