//! `/riskshare/markers` in bags: every marker of an agent sits at that agent's odometry
//! of the same stamp, the identities are the same at every step, and
//! `riskshare markers` adds to a bag recorded with `--markers off` exactly the marker
//! messages a recording with markers writes, copying every other message unchanged.

use riskshare::bag::add_markers::add_markers;
use riskshare::bag::{BagMessage, BagOptions, BagReader, record_trial};
use riskshare::markers::{AGENT_KINDS, CONFLICTS, FRAME};
use riskshare::msgs::Marker;
use riskshare::runner::ControllerKind;
use riskshare::scenario::Scenario;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

const MANIFEST: &str = env!("CARGO_MANIFEST_DIR");

fn scenario(file: &str, agents: Option<usize>) -> Scenario {
    let s = Scenario::from_file(&Path::new(MANIFEST).join("scenarios").join(file)).expect(file);
    match agents {
        Some(n) => s.with_agents(n).expect("agents"),
        None => s,
    }
}

/// Every message of a bag in file order: (topic, log time, publish time, sequence,
/// bytes).
fn messages(path: &Path) -> Vec<(String, u64, u64, u32, Vec<u8>)> {
    let bytes = std::fs::read(path).expect("read");
    mcap::MessageStream::new(&bytes)
        .expect("mcap")
        .map(|m| {
            let m = m.expect("message");
            (
                m.channel.topic.clone(),
                m.log_time,
                m.publish_time,
                m.sequence,
                m.data.into_owned(),
            )
        })
        .collect()
}

#[test]
fn adding_markers_copies_every_other_message_unchanged_and_equals_a_fresh_recording() {
    let dir = tempfile::tempdir().expect("tmp");
    for (file, agents, kind) in [
        ("swap6.toml", Some(4), ControllerKind::Risk),
        ("ramp_merge.toml", None, ControllerKind::Risk),
        ("swap6.toml", Some(3), ControllerKind::Orca),
    ] {
        let scn = scenario(file, agents);
        let with = dir.path().join(format!("{file}_{}_with.mcap", kind.name()));
        let without = dir
            .path()
            .join(format!("{file}_{}_without.mcap", kind.name()));
        let added = dir
            .path()
            .join(format!("{file}_{}_added.mcap", kind.name()));
        record_trial(&with, &scn, kind, 4, BagOptions::default()).expect("run");
        let off = BagOptions {
            markers: false,
            ..BagOptions::default()
        };
        record_trial(&without, &scn, kind, 4, off).expect("run");
        let done = add_markers(&without, &added, false).expect("add markers");
        let (fresh, plain, out) = (messages(&with), messages(&without), messages(&added));
        let is_marker = |m: &(String, u64, u64, u32, Vec<u8>)| m.0 == "/riskshare/markers";
        assert!(
            plain.iter().all(|m| !is_marker(m)),
            "--markers off has none"
        );
        let copied: Vec<_> = out.iter().filter(|m| !is_marker(m)).cloned().collect();
        assert_eq!(
            copied, plain,
            "{file}: every other message copied, in order"
        );
        let want: Vec<_> = fresh.iter().filter(|m| is_marker(m)).cloned().collect();
        let got: Vec<_> = out.iter().filter(|m| is_marker(m)).cloned().collect();
        assert!(!want.is_empty());
        assert_eq!(got.len(), want.len(), "{file}: one array per step");
        assert!(
            got == want,
            "{file}: the added markers differ from a recording's"
        );
        assert_eq!(
            out, fresh,
            "{file}: and in the same place in the file order"
        );
        assert_eq!(
            (done.copied, done.markers),
            (plain.len() as u64, want.len() as u64)
        );
        // The result is a bag riskshare reads like the recording.
        let a = riskshare::bag::read_trace(&with).expect("trace");
        let b = riskshare::bag::read_trace(&added).expect("trace");
        assert_eq!(a.steps, b.steps);
    }
}

#[test]
fn every_agent_marker_sits_at_its_odometry_of_the_same_stamp_with_the_same_ids_every_step() {
    let dir = tempfile::tempdir().expect("tmp");
    let scn = scenario("swap6.toml", None);
    let bag = dir.path().join("swap6.mcap");
    let summary =
        record_trial(&bag, &scn, ControllerKind::Risk, 1, BagOptions::default()).expect("run");
    let reader = BagReader::open(&bag).expect("open");
    let (_, names) = reader.run_info().expect("run info");
    let mut odom: BTreeMap<(u64, String), (f64, f64)> = BTreeMap::new();
    let mut arrays = Vec::new();
    for rec in reader {
        let rec = rec.expect("message");
        match rec.message {
            BagMessage::Odometry(o) => {
                let p = o.pose.pose.position;
                odom.insert((rec.log_time, o.child_frame_id.clone()), (p.x, p.y));
            }
            BagMessage::MarkerArray(m) => arrays.push((rec.log_time, m)),
            _ => {}
        }
    }
    assert_eq!(
        arrays.len() as u64,
        summary.steps + 1,
        "one array per record"
    );
    let ids = |m: &[Marker]| -> Vec<(String, i32, i32)> {
        m.iter().map(|m| (m.ns.clone(), m.id, m.r#type)).collect()
    };
    let first = ids(&arrays[0].1.markers);
    assert_eq!(first.len(), AGENT_KINDS.len() * names.len() + 1);
    let mut checked = 0;
    let mut conflicts = 0;
    for (t, array) in &arrays {
        assert_eq!(ids(&array.markers), first, "identities at {t} ns");
        for m in &array.markers {
            assert_eq!(m.header.frame_id, FRAME);
            assert_eq!(m.header.stamp.to_nanos(), *t, "stamp = log time");
            if m.ns == CONFLICTS {
                if m.action == Marker::ADD {
                    conflicts += 1;
                    // Each segment joins two agents' positions of this stamp.
                    for p in &m.points {
                        assert!(
                            names.iter().any(|n| odom[&(*t, n.clone())] == (p.x, p.y)),
                            "a conflict line end off every agent at {t}"
                        );
                    }
                }
                continue;
            }
            if m.ns == "goals" || m.action != Marker::ADD {
                continue;
            }
            let name = &names[m.id as usize];
            let (x, y) = odom[&(*t, name.clone())];
            assert_eq!(
                (m.pose.position.x, m.pose.position.y),
                (x, y),
                "{}/{} at {t} ns",
                m.ns,
                m.id
            );
            checked += 1;
        }
    }
    // Six agents, six kinds at their position at every step; the terminal record has no
    // decision, so no nominal and command arrows.
    assert_eq!(checked, 6 * 6 * (arrays.len() - 1) + 6 * 4);
    assert!(
        conflicts > 0,
        "the swap has pairs in conflict at some steps"
    );
    // The terminal record has no decisions: its nominal and command arrows are deleted.
    let last = &arrays[arrays.len() - 1].1;
    assert!(
        last.markers
            .iter()
            .filter(|m| m.ns == "command")
            .all(|m| m.action == Marker::DELETE)
    );
}

#[test]
fn the_markers_command_refuses_an_existing_output_and_a_bag_that_has_markers() {
    let dir = tempfile::tempdir().expect("tmp");
    let scn = scenario("swap6.toml", Some(2));
    let with = dir.path().join("with.mcap");
    record_trial(&with, &scn, ControllerKind::Risk, 1, BagOptions::default()).expect("run");
    let exe = env!("CARGO_BIN_EXE_riskshare");
    let run = |args: &[&Path]| {
        let out = Command::new(exe)
            .arg("markers")
            .arg(args[0])
            .arg("--out")
            .arg(args[1])
            .output()
            .expect("riskshare runs");
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).to_string(),
        )
    };
    let (code, err) = run(&[&with, &dir.path().join("new.mcap")]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("already has /riskshare/markers"), "{err}");
    assert!(!dir.path().join("new.mcap").exists(), "nothing written");
    let existing = dir.path().join("existing.mcap");
    std::fs::write(&existing, b"keep me").expect("write");
    let (code, err) = run(&[&with, &existing]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("exists") && err.contains("overwrites nothing"),
        "{err}"
    );
    assert_eq!(std::fs::read(&existing).expect("read"), b"keep me");
    let (code, err) = run(&[&dir.path().join("missing.mcap"), &dir.path().join("x.mcap")]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("missing.mcap"), "{err}");
}

/// The topics of a six-agent swap recorded in-process, with their types.
fn swap6_topics(dir: &Path) -> BTreeMap<String, String> {
    let bag = dir.join("swap6_topics.mcap");
    let scn = scenario("swap6.toml", None);
    record_trial(&bag, &scn, ControllerKind::Risk, 1, BagOptions::default()).expect("run");
    let bytes = std::fs::read(&bag).expect("read");
    let summary = mcap::Summary::read(&bytes).expect("mcap").expect("summary");
    summary
        .channels
        .values()
        .map(|c| {
            let ty = c
                .schema
                .as_ref()
                .map(|s| s.name.clone())
                .unwrap_or_default();
            (c.topic.clone(), ty)
        })
        .collect()
}

/// The panel ids a layout tree names (a string leaf, or `first` / `second` splits).
fn layout_panels(node: &serde_json::Value, out: &mut Vec<String>) {
    match node {
        serde_json::Value::String(id) => out.push(id.clone()),
        serde_json::Value::Object(split) => {
            for side in ["first", "second"] {
                let child = split
                    .get(side)
                    .unwrap_or_else(|| panic!("split without {side}"));
                layout_panels(child, out);
            }
            let dir = split.get("direction").and_then(|d| d.as_str());
            assert!(matches!(dir, Some("row" | "column")), "direction {dir:?}");
        }
        other => panic!("layout node {other}"),
    }
}

#[test]
fn the_foxglove_layout_shows_the_markers_in_map_and_names_only_topics_riskshare_records() {
    let dir = tempfile::tempdir().expect("tmp");
    let topics = swap6_topics(dir.path());
    let path = Path::new(MANIFEST).join("docs/foxglove/riskshare.json");
    let layout: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).expect("layout")).expect("JSON");
    let config = layout["configById"].as_object().expect("configById");
    let mut panels = Vec::new();
    layout_panels(&layout["layout"], &mut panels);
    let mut ids: Vec<&String> = config.keys().collect();
    ids.sort();
    let mut named = panels.iter().collect::<Vec<_>>();
    named.sort();
    assert_eq!(
        named, ids,
        "the layout places exactly the configured panels"
    );
    let mut named_topics = Vec::new();
    let mut kinds = Vec::new();
    for (id, cfg) in config {
        // Foxglove panel ids are `<panel type>!<instance>`.
        let kind = id.split('!').next().expect("type");
        kinds.push(kind.to_string());
        match kind {
            "3D" => {
                assert_eq!(cfg["followTf"].as_str(), Some(FRAME), "display frame");
                let t = cfg["topics"].as_object().expect("3D topics");
                assert_eq!(t["/riskshare/markers"]["visible"].as_bool(), Some(true));
                named_topics.extend(t.keys().cloned());
            }
            "Plot" => {
                for p in cfg["paths"].as_array().expect("plot paths") {
                    let value = p["value"].as_str().expect("message path");
                    let (topic, field) = value.split_once('.').expect("topic.field");
                    assert_eq!(
                        topics.get(topic).map(String::as_str),
                        Some("riskshare_msgs/msg/RiskState"),
                        "{value}"
                    );
                    // Fields of RiskState: the risk, or a share of one of the five neighbours.
                    let ok = field == "risk"
                        || field
                            .strip_prefix("neighbour_shares[")
                            .and_then(|k| k.strip_suffix(']'))
                            .and_then(|k| k.parse::<usize>().ok())
                            .is_some_and(|k| k < 5);
                    assert!(ok, "{value}: not a RiskState field riskshare fills");
                    named_topics.push(topic.to_string());
                }
            }
            "RawMessages" => {
                let t = cfg["topicPath"].as_str().expect("topicPath");
                assert_eq!(
                    topics.get(t).map(String::as_str),
                    Some("riskshare_msgs/msg/RiskState")
                );
                named_topics.push(t.to_string());
            }
            other => panic!("unexpected panel type {other}"),
        }
    }
    kinds.sort();
    assert_eq!(kinds, ["3D", "Plot", "Plot", "RawMessages"]);
    for t in &named_topics {
        assert!(
            topics.contains_key(t),
            "{t} is not a topic of a riskshare bag"
        );
    }
    for agent in 0..6 {
        let risk = format!("/agent_{agent}/risk");
        assert!(
            named_topics.contains(&risk),
            "every agent's risk is plotted: {risk}"
        );
    }
    assert_eq!(
        topics.get("/riskshare/markers").map(String::as_str),
        Some("visualization_msgs/msg/MarkerArray")
    );
}

#[test]
fn the_rviz_config_shows_the_marker_array_in_map_and_odometry_topics_riskshare_records() {
    let dir = tempfile::tempdir().expect("tmp");
    let topics = swap6_topics(dir.path());
    let path = Path::new(MANIFEST).join("launch_scripts/riskshare.rviz");
    let rviz: serde_yaml_ng::Value =
        serde_yaml_ng::from_str(&std::fs::read_to_string(&path).expect("rviz")).expect("YAML");
    let manager = &rviz["Visualization Manager"];
    assert_eq!(
        manager["Global Options"]["Fixed Frame"].as_str(),
        Some(FRAME)
    );
    let displays = manager["Displays"].as_sequence().expect("displays");
    let mut seen = BTreeMap::new();
    for d in displays {
        let class = d["Class"].as_str().expect("class");
        if let Some(topic) = d["Topic"]["Value"].as_str() {
            let want = match class {
                "rviz_default_plugins/MarkerArray" => "visualization_msgs/msg/MarkerArray",
                "rviz_default_plugins/Odometry" => "nav_msgs/msg/Odometry",
                other => panic!("{other} on {topic}"),
            };
            assert_eq!(topics.get(topic).map(String::as_str), Some(want), "{topic}");
            *seen.entry(class.to_string()).or_insert(0) += 1;
        }
    }
    assert_eq!(seen.get("rviz_default_plugins/MarkerArray"), Some(&1));
    assert_eq!(seen.get("rviz_default_plugins/Odometry"), Some(&6));
}
