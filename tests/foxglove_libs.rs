//! riskshare bags and the committed Foxglove layout (`docs/foxglove/riskshare.json`),
//! checked with Foxglove's own code (npm packages pinned in `tests/foxglove/package-lock.json`):
//!
//! - `tests/foxglove/check_bag.mjs`: @mcap/core's indexed reader, @foxglove/rosmsg's schema
//!   parser and @foxglove/rosmsg2-serialization's CDR reader decode every message of bags
//!   recorded in-process (swap6, the 24-agent swap) and over DDS (`swap6.sh --out`); the
//!   markers are in the 3D panel's display frame `map` with types and actions its renderer
//!   draws, and every path of the layout resolves in the bag;
//! - `tests/foxglove/open_in_studio.mjs`: Foxglove Studio itself (@foxglove/studio-base
//!   1.48.0's web bundle) in headless Chromium opens those bags with the layout and draws
//!   the markers in its 3D panel.
//!
//! Both fail on a chunk without message indexes (what riskshare's writer produced before:
//! Studio refuses to play it); the library check on a bag whose markers are in another
//! frame and on a layout naming a path the bag does not have; Studio on a bag without
//! markers (nothing drawn in its 3D panel).
//!
//! Needs node and `npm ci` in tests/foxglove (`launch_scripts/setup.sh --foxglove`); Studio
//! also Chromium and `unshare -n` (root). Without them the tests are skipped loudly, or fail
//! when `RISKSHARE_REQUIRE_FOXGLOVE=1` (as in tests/run.sh).

mod support;

use riskshare::bag::{BagOptions, record_trial};
use riskshare::msgs::MarkerArray;
use riskshare::runner::ControllerKind;
use riskshare::scenario::Scenario;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;
use support::{in_netns, netns_available, output_within, root};

fn require() -> bool {
    std::env::var("RISKSHARE_REQUIRE_FOXGLOVE").is_ok_and(|v| v == "1")
}

fn skip(what: &str, why: String) -> Option<PathBuf> {
    assert!(!require(), "RISKSHARE_REQUIRE_FOXGLOVE=1 but {why}");
    eprintln!("\n*** SKIPPED {what}: {why} ***\n");
    None
}

/// node, when it and the npm packages of tests/foxglove are installed.
fn node() -> Option<PathBuf> {
    let node =
        std::env::var_os("RISKSHARE_NODE").map_or_else(|| PathBuf::from("node"), PathBuf::from);
    let runs = Command::new(&node)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !runs {
        return skip(
            "the Foxglove checks",
            format!(
                "no {} (launch_scripts/setup.sh --foxglove installs Debian's nodejs)",
                node.display()
            ),
        );
    }
    let modules = root().join("tests/foxglove/node_modules");
    for package in [
        "@mcap/core",
        "@foxglove/rosmsg",
        "@foxglove/rosmsg2-serialization",
        "@foxglove/wasm-zstd",
        "@foxglove/studio-base",
        "react",
        "react-dom",
    ] {
        if !modules.join(package).join("package.json").exists() {
            return skip(
                "the Foxglove checks",
                format!(
                    "{package} is not in {} (npm ci there: launch_scripts/setup.sh --foxglove)",
                    modules.display()
                ),
            );
        }
    }
    Some(node)
}

/// node and Chromium, for Studio; also needs `unshare -n`.
fn studio() -> Option<(PathBuf, PathBuf)> {
    let node = node()?;
    let chromium = support::chromium();
    if !chromium.exists() {
        skip(
            "Foxglove Studio in Chromium",
            format!(
                "no Chromium at {} (launch_scripts/setup.sh --browser)",
                chromium.display()
            ),
        )?;
    }
    if !netns_available() {
        skip(
            "Foxglove Studio in Chromium",
            "`unshare -n` is not permitted (needs root)".into(),
        )?;
    }
    Some((node, chromium))
}

fn check_bag(node: &Path, bag: &Path, layout: &Path) -> Output {
    Command::new(node)
        .arg(root().join("tests/foxglove/check_bag.mjs"))
        .arg(bag)
        .arg(layout)
        .output()
        .expect("run node")
}

/// `open_in_studio.mjs` on `bag`, with `extra` arguments after the script's own.
fn open_in_studio(node: &Path, chromium: &Path, bag: &Path, shot: &Path, extra: &[&str]) -> Output {
    let mut cmd = Command::new("unshare");
    cmd.args(["-n", "-p", "-f", "--mount-proc"])
        .args(["sh", "-c", "ip link set lo up && exec \"$@\"", "sh"])
        .arg(node)
        .arg(root().join("tests/foxglove/open_in_studio.mjs"))
        .arg(bag)
        .arg(root().join("docs/foxglove/riskshare.json"))
        .arg("--chromium")
        .arg(chromium)
        .arg("--screenshot")
        .arg(shot)
        .args(extra);
    output_within(&mut cmd, Duration::from_secs(300))
        .expect("open_in_studio.mjs did not finish within 5 minutes")
}

fn passed(what: &str, out: &Output) -> serde_json::Value {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "{what} failed ({}):\n{stderr}",
        out.status
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "{what} printed no JSON ({e}):\n{}\n{stderr}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

fn failed_with(what: &str, out: &Output, needles: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(1),
        "{what} should fail:\n{}\n{stderr}",
        String::from_utf8_lossy(&out.stdout)
    );
    for n in needles {
        assert!(stderr.contains(n), "{what}: {n:?} not in:\n{stderr}");
    }
}

/// The bags riskshare records: in-process swap6 and the 24-agent swap (`record_trial`, as
/// `riskshare run --out` does).
fn recorded(dir: &Path) -> Vec<(String, PathBuf)> {
    let swap6 = Scenario::from_file(&root().join("scenarios/swap6.toml")).expect("swap6");
    let swap24 = swap6.with_agents(24).expect("24 agents");
    let mut out = Vec::new();
    for (name, scn) in [("swap6", &swap6), ("swap24", &swap24)] {
        let bag = dir.join(format!("{name}.mcap"));
        record_trial(&bag, scn, ControllerKind::Risk, 1, BagOptions::default()).expect("run");
        out.push((name.to_string(), bag));
    }
    out
}

/// The swap6 bag the simulator node records over DDS (`launch_scripts/swap6.sh --out`),
/// when namespaces are permitted.
fn recorded_over_dds(dir: &Path) -> Option<PathBuf> {
    if !netns_available() {
        return None;
    }
    let bag = dir.join("dds.mcap");
    let out = in_netns(&format!(
        "launch_scripts/swap6.sh --seed 3 --out {} -- --step-timeout 60",
        bag.display()
    ));
    assert!(
        out.status.success(),
        "swap6.sh failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    Some(bag)
}

/// A copy of `bag` through the mcap crate: every marker's frame set to `frame` when given,
/// and, with `empty_first_chunk`, the schemas and channels alone in a first chunk (closed
/// by a metadata record), as riskshare's writer used to write them.
fn rewrite(bag: &Path, out: &Path, frame: Option<&str>, empty_first_chunk: bool) {
    let bytes = std::fs::read(bag).expect("read bag");
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .create(std::io::BufWriter::new(
            std::fs::File::create(out).expect("create"),
        ))
        .expect("writer");
    let summary = mcap::Summary::read(&bytes)
        .expect("summary")
        .expect("a summary");
    let mut ids = BTreeMap::new();
    if empty_first_chunk {
        for (id, ch) in &summary.channels {
            let schema = ch.schema.as_ref().expect("schema");
            let s = w
                .add_schema(&schema.name, &schema.encoding, &schema.data)
                .expect("schema");
            let c = w
                .add_channel(s, &ch.topic, &ch.message_encoding, &ch.metadata)
                .expect("channel");
            ids.insert(*id, c);
        }
        w.write_metadata(&mcap::records::Metadata {
            name: "closes the chunk".into(),
            metadata: BTreeMap::new(),
        })
        .expect("metadata");
    }
    for m in mcap::MessageStream::new(&bytes).expect("mcap") {
        let mut m = m.expect("message");
        if let Some(frame) = frame
            && m.channel.topic == "/riskshare/markers"
        {
            let mut array: MarkerArray = riskshare::bag::cdr::decode(&m.data).expect("markers");
            for marker in &mut array.markers {
                marker.header.frame_id = frame.to_string();
            }
            m.data = Cow::Owned(riskshare::bag::cdr::encode(&array).expect("encode"));
        }
        match ids.get(&m.channel.id) {
            Some(c) => w
                .write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: *c,
                        sequence: m.sequence,
                        log_time: m.log_time,
                        publish_time: m.publish_time,
                    },
                    &m.data,
                )
                .expect("write"),
            None => w.write(&m).expect("write"),
        }
    }
    w.finish().expect("finish");
}

#[test]
fn bags_recorded_in_process_and_over_dds_decode_with_foxglove_libraries_and_fit_the_layout() {
    let Some(node) = node() else {
        return;
    };
    let dir = tempfile::tempdir().expect("tmp");
    let mut bags = recorded(dir.path());
    bags.extend(recorded_over_dds(dir.path()).map(|b| ("swap6 over DDS".to_string(), b)));
    let layout = root().join("docs/foxglove/riskshare.json");
    for (name, bag) in &bags {
        let r = passed(
            &format!("check_bag.mjs on {name}"),
            &check_bag(&node, bag, &layout),
        );
        eprintln!("{name}: {r}");
        assert!(r["messages"].as_u64().unwrap_or(0) > 0, "{name}: {r}");
        assert!(r["markers"].as_u64().unwrap_or(0) > 0, "{name}: {r}");
        assert_eq!(r["panels"]["3D!scene"]["frame"], "map", "{name}");
        assert_eq!(
            r["panels"]["3D!scene"]["topics"],
            serde_json::json!(["/riskshare/markers"])
        );
        // No TF in the bag: the markers are drawn in the display frame itself.
        assert_eq!(r["tf_topics"], serde_json::json!([]), "{name}");
        // Every agent's R_i plotted in every RiskState of agent_0 .. agent_5.
        for k in 0..6 {
            let got = r["panels"]["Plot!risk"][format!("/agent_{k}/risk.risk")]
                .as_str()
                .unwrap_or_default()
                .to_string();
            let (n, of) = got.split_once('/').expect("n/of");
            assert!(n == of && n != "0", "{name}: agent_{k} risk in {got}");
        }
    }
}

#[test]
fn markers_outside_the_display_frame_and_a_chunk_without_message_indexes_fail_the_library_check() {
    let Some(node) = node() else {
        return;
    };
    let dir = tempfile::tempdir().expect("tmp");
    let (_, bag) = recorded(dir.path()).remove(0);
    let layout = root().join("docs/foxglove/riskshare.json");
    let odom = dir.path().join("odom.mcap");
    rewrite(&bag, &odom, Some("odom"), false);
    failed_with(
        "check_bag.mjs on markers in odom",
        &check_bag(&node, &odom, &layout),
        &[
            "/riskshare/markers marker ns=",
            "frame_id \"odom\" is not the 3D panel's display frame \"map\"",
        ],
    );
    // The copy itself passes: the failure is the frame.
    let copy = dir.path().join("copy.mcap");
    rewrite(&bag, &copy, None, false);
    passed("check_bag.mjs on a copy", &check_bag(&node, &copy, &layout));
    let empty = dir.path().join("empty_chunk.mcap");
    rewrite(&bag, &empty, None, true);
    failed_with(
        "check_bag.mjs on a schemas-only chunk",
        &check_bag(&node, &empty, &layout),
        &["chunk 0", "has no message index"],
    );
}

#[test]
fn a_layout_naming_a_field_or_topic_the_bag_lacks_fails_the_library_check_naming_it() {
    let Some(node) = node() else {
        return;
    };
    let dir = tempfile::tempdir().expect("tmp");
    let (_, bag) = recorded(dir.path()).remove(0);
    let text =
        std::fs::read_to_string(root().join("docs/foxglove/riskshare.json")).expect("layout");
    let cases = [
        (
            "/agent_0/risk.neighbour_shares[0]",
            "/agent_0/risk.neighbour_share[0]",
            vec![
                "Plot!shares",
                "/agent_0/risk.neighbour_share[0] resolves to no number",
            ],
        ),
        (
            "\"/agent_5/risk.risk\"",
            "\"/agent_6/risk.risk\"",
            vec!["Plot!risk", "topic /agent_6/risk is not in the bag"],
        ),
        (
            "\"topicPath\": \"/agent_0/risk\"",
            "\"topicPath\": \"/agent_0/risk.nothing\"",
            vec![
                "RawMessages!risk",
                "/agent_0/risk.nothing resolves to no message",
            ],
        ),
        (
            "\"/riskshare/markers\": {",
            "\"/agent_0/odom\": {",
            vec!["3D!scene", "/agent_0/odom has schema nav_msgs/msg/Odometry"],
        ),
    ];
    for (from, to, needles) in cases {
        assert!(text.contains(from), "the layout has {from}");
        let layout = dir.path().join("layout.json");
        std::fs::write(&layout, text.replacen(from, to, 1)).expect("write layout");
        failed_with(
            &format!("check_bag.mjs with {to}"),
            &check_bag(&node, &bag, &layout),
            &needles,
        );
    }
}

#[test]
fn foxglove_studio_opens_riskshare_bags_with_the_layout_and_draws_the_markers() {
    let Some((node, chromium)) = studio() else {
        return;
    };
    let _one = support::serial();
    let dir = tempfile::tempdir().expect("tmp");
    let mut bags = recorded(dir.path());
    bags.extend(recorded_over_dds(dir.path()).map(|b| ("swap6_dds".to_string(), b)));
    for (name, bag) in &bags {
        let shot = dir.path().join(format!("{name}.png"));
        let r = passed(
            &format!("open_in_studio.mjs on {name}"),
            &open_in_studio(&node, &chromium, bag, &shot, &[]),
        );
        eprintln!("{name}: {r}");
        assert_eq!(r["start"], "0.000000000", "{name}: the bag starts at 0");
        assert!(r["bag_requests"].as_u64().unwrap_or(0) > 0, "{name}: {r}");
    }
}

#[test]
fn foxglove_studio_draws_nothing_for_a_bag_without_markers_and_refuses_an_unindexed_chunk() {
    // (Markers in another frame than `followTf` are no reliable failure in Studio 1.48: when
    // the display frame is missing, its 3D panel may fall back to the frame it picked before
    // the layout's `followTf` applied, and draw them; check_bag.mjs refuses them instead.)
    let Some((node, chromium)) = studio() else {
        return;
    };
    let _one = support::serial();
    let dir = tempfile::tempdir().expect("tmp");
    let scn = Scenario::from_file(&root().join("scenarios/swap6.toml")).expect("swap6");
    let off = dir.path().join("off.mcap");
    let options = BagOptions {
        markers: false,
        ..BagOptions::default()
    };
    record_trial(&off, &scn, ControllerKind::Risk, 1, options).expect("run");
    // Nothing drawn within 10 s, not the positive test's 30: Studio draws riskshare's
    // markers about 2.5 s after the bag is loaded (`drawn_after_ms` in the positive test's
    // output), so 10 s still leaves four times that for a bag with markers, and the
    // failure comes 20 s sooner (it can only come at the deadline).
    failed_with(
        "open_in_studio.mjs on a bag recorded with --markers off",
        &open_in_studio(
            &node,
            &chromium,
            &off,
            &dir.path().join("off.png"),
            &["--draw-within", "10"],
        ),
        &["the 3D panel draws", "no markers shown"],
    );
    let (_, bag) = recorded(dir.path()).remove(0);
    let empty = dir.path().join("empty_chunk.mcap");
    rewrite(&bag, &empty, None, true);
    failed_with(
        "open_in_studio.mjs on a schemas-only chunk",
        &open_in_studio(&node, &chromium, &empty, &dir.path().join("empty.png"), &[]),
        &["Chunks without message indexes are not currently supported"],
    );
}

/// `(message index bytes, channels indexed)` of every chunk of `bag`, from its chunk indexes.
fn chunks(bag: &Path) -> Vec<(u64, usize)> {
    let bytes = std::fs::read(bag).expect("read bag");
    let summary = mcap::Summary::read(&bytes)
        .expect("summary")
        .expect("a summary");
    summary
        .chunk_indexes
        .iter()
        .map(|c| (c.message_index_length, c.message_index_offsets.len()))
        .collect()
}

#[test]
fn every_chunk_riskshare_writes_indexes_its_messages_as_foxglove_studio_requires() {
    // Needs no node: the mcap crate reads the chunk indexes.
    let dir = tempfile::tempdir().expect("tmp");
    let mut bags = recorded(dir.path());
    let scn = Scenario::from_file(&root().join("scenarios/swap6.toml")).expect("swap6");
    let off = dir.path().join("off.mcap");
    let options = BagOptions {
        markers: false,
        ..BagOptions::default()
    };
    record_trial(&off, &scn, ControllerKind::Risk, 1, options).expect("run");
    let added = dir.path().join("added.mcap");
    riskshare::bag::add_markers::add_markers(&off, &added, false).expect("add markers");
    bags.push(("--markers off".into(), off));
    bags.push(("riskshare markers".into(), added));
    for (name, bag) in &bags {
        let c = chunks(bag);
        assert!(!c.is_empty(), "{name}: no chunk");
        for (k, (index_len, channels)) in c.iter().enumerate() {
            assert!(
                *index_len > 0 && *channels > 0,
                "{name}: chunk {k} of {} indexes {channels} channels ({index_len} index bytes)",
                c.len()
            );
        }
    }
    // And the check sees a chunk without: the copy that puts schemas and channels alone
    // in a first chunk, as the writer did before.
    let empty = dir.path().join("empty_chunk.mcap");
    rewrite(&bags[0].1, &empty, None, true);
    assert_eq!(chunks(&empty)[0], (0, 0));
}
