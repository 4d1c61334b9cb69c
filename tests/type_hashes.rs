//! The type hashes riskshare announces (`riskshare::ros::type_hash::TYPE_HASHES`) are the
//! ones ROS 2's own generator computed: each entry equals the hash in the type
//! description file (`share/<pkg>/<msg|srv>/<Type>.json`) of the rclpy wheels in the
//! project's virtual environment, or of riskshare_msgs as
//! `launch_scripts/build_msgs_python.sh` generated it from `msgs/` (so a changed `.msg`
//! file without a regenerated table fails here). Skipped loudly without those files,
//! unless `RISKSHARE_REQUIRE_INTEROP=1` (tests/run.sh).

use riskshare::ros::type_hash::TYPE_HASHES;
use std::path::{Path, PathBuf};

/// The share directories to look in, or `None` (skip) when they are not there.
fn shares() -> Option<Vec<PathBuf>> {
    let require = std::env::var("RISKSHARE_REQUIRE_INTEROP").is_ok_and(|v| v == "1");
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let venv_share = std::env::var("RISKSHARE_PYTHON")
        .ok()
        .and_then(|py| Path::new(&py).parent()?.parent().map(|v| v.join("share")))
        .unwrap_or_else(|| root.join("target/pyenv/share"));
    let msgs_share = root.join("target/riskshare_msgs_py/share");
    let found = venv_share.join("nav_msgs/msg/Odometry.json").exists()
        && msgs_share
            .join("riskshare_msgs/msg/RiskState.json")
            .exists();
    if !found {
        assert!(
            !require,
            "RISKSHARE_REQUIRE_INTEROP=1 but no type description files in {} and {}",
            venv_share.display(),
            msgs_share.display()
        );
        eprintln!(
            "\n*** SKIPPED: no ROS 2 type description files (launch_scripts/setup.sh --python; build_msgs_python.sh) ***\n"
        );
        return None;
    }
    Some(vec![venv_share, msgs_share])
}

/// `pkg::msg::dds_::Type_` -> (`pkg/msg/Type.json`, `pkg/msg/Type`); a service's
/// `pkg::srv::dds_::Svc_Request_` -> (`pkg/srv/Svc.json`, `pkg/srv/Svc_Request`).
fn ros_names(dds: &str) -> (String, String) {
    let parts: Vec<&str> = dds.split("::").collect();
    assert_eq!(parts.len(), 4, "{dds}");
    assert_eq!(parts[2], "dds_", "{dds}");
    let (pkg, kind) = (parts[0], parts[1]);
    let ty = parts[3].strip_suffix('_').expect("a DDS name ends in _");
    let file_ty = match kind {
        "srv" => ty
            .strip_suffix("_Request")
            .or_else(|| ty.strip_suffix("_Response"))
            .expect("a service topic type is _Request or _Response"),
        _ => ty,
    };
    (
        format!("{pkg}/{kind}/{file_ty}.json"),
        format!("{pkg}/{kind}/{ty}"),
    )
}

#[test]
fn every_announced_type_hash_is_the_one_ros2s_generator_wrote() {
    let Some(shares) = shares() else { return };
    assert!(TYPE_HASHES.len() >= 20, "the table lost entries");
    for (dds, hash) in TYPE_HASHES {
        let (file, ros_name) = ros_names(dds);
        let path = shares
            .iter()
            .map(|s| s.join(&file))
            .find(|p| p.exists())
            .unwrap_or_else(|| panic!("no {file} under {shares:?}"));
        let text = std::fs::read_to_string(&path).expect("read a type description file");
        let json: serde_json::Value = serde_json::from_str(&text).expect("parse it");
        let expected = json["type_hashes"]
            .as_array()
            .into_iter()
            .flatten()
            .find(|e| e["type_name"] == ros_name.as_str())
            .and_then(|e| e["hash_string"].as_str())
            .unwrap_or_else(|| panic!("{} has no hash of {ros_name}", path.display()));
        assert_eq!(*hash, expected, "{dds} ({})", path.display());
    }
}
