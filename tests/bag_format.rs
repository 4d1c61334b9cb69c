//! The bag writer and reader on hand-made runs: round trip, determinism, durability,
//! and the errors for files that are not (complete) riskshare bags.

use riskshare::bag::reader::bag_stats;
use riskshare::bag::{BagError, BagMessage, BagOptions, BagReader, BagWriter, MsgType, RunInfo};
use riskshare::model::{
    AgentSpec, Decision, Mat2, MethodParams, NeighbourShare, Observed, QpStatus, Vec2,
};
use std::path::Path;

fn spec(radius: f64) -> AgentSpec {
    AgentSpec {
        radius,
        gamma: 1.0,
        u_max: 1.0,
        noise_mean: Vec2::zeros(),
        noise_cov: Mat2::identity() * 1e-4,
        dynamics: Default::default(),
    }
}

fn run() -> RunInfo {
    RunInfo {
        scenario: "hand".into(),
        scenario_toml: "name = \"hand\"\n".into(),
        agents_override: None,
        seed: 7,
        controller: "risk".into(),
    }
}

/// Agent k at step s: a deterministic, non-trivial trajectory.
fn state(k: usize, s: u64) -> (Vec2, Vec2) {
    let t = s as f64 * 0.1;
    let p = Vec2::new(
        (k as f64 + t).sin() * 3.0,
        (k as f64 * 0.7 - t).cos() * 2.0 + 0.1,
    );
    (p, Vec2::new(t.cos() / 3.0, -t.sin() / 7.0))
}

fn decision(k: usize, s: u64, n: usize) -> Decision {
    Decision {
        command: Vec2::new(0.1 * k as f64, -(s as f64) / 1000.0),
        nominal: Vec2::new(1.0 / (k as f64 + 1.0), 0.5),
        risk: (s * k as u64) as f64 / 3.0,
        neighbours: (0..n)
            .filter(|&j| j != k)
            .map(|j| NeighbourShare {
                id: j,
                risk: j as f64 + s as f64,
                share: 1.0 / (j as f64 + 2.0),
                bound: s as f64 - j as f64,
                allowance: (s as f64 - j as f64) / (j as f64 + 2.0),
            })
            .collect(),
        status: match s % 17 {
            3 => QpStatus::Relaxed,
            5 => QpStatus::RelaxedAll,
            _ => QpStatus::Optimal,
        },
        method: Some(if k.is_multiple_of(2) {
            MethodParams::default()
        } else {
            MethodParams::first_edition(0.99, 0.5)
                .expect("valid")
                .with_sensing_range(Some(2.5))
        }),
        // Every third decision names inputs besides the state at its stamp.
        observed: if k % 3 == 1 {
            Observed {
                other_stamps: vec![(0, s.saturating_sub(1) * DT_NS, s.is_multiple_of(2))],
                published_specs: vec![(k, 17)],
                unobserved: vec![n - 1],
            }
        } else {
            Observed::default()
        },
    }
}

const DT_NS: u64 = 100_000_000;

fn write_bag(path: &Path, agents: usize, steps: u64, options: BagOptions) -> BagWriter {
    let specs: Vec<(String, AgentSpec)> = (0..agents)
        .map(|k| (format!("agent_{k}"), spec(0.2 + 0.1 * k as f64)))
        .collect();
    let mut w = BagWriter::create(path, &run(), &specs, options).expect("create");
    for s in 0..steps {
        let decisions: Vec<Decision> = (0..agents).map(|k| decision(k, s, agents)).collect();
        w.write_step(s * DT_NS, (0..agents).map(|k| state(k, s)), &decisions)
            .expect("step");
    }
    w.write_step(steps * DT_NS, (0..agents).map(|k| state(k, steps)), &[])
        .expect("final");
    w
}

#[test]
fn every_written_message_reads_back_identical_and_in_order() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("a.mcap");
    let mut w = write_bag(&path, 3, 50, BagOptions::default());
    w.finish().expect("finish");
    let mut reader = BagReader::open(&path).expect("open");
    let (info, names) = reader.run_info().expect("run info");
    assert_eq!(info, run());
    assert_eq!(names, vec!["agent_0", "agent_1", "agent_2"]);
    let mut specs = 0;
    let mut odoms = 0;
    let mut risks = 0;
    let mut last_time = 0;
    for rec in reader.by_ref() {
        let rec = rec.expect("message");
        assert!(rec.log_time >= last_time, "log times never go back");
        last_time = rec.log_time;
        let s = rec.log_time / DT_NS;
        match &rec.message {
            BagMessage::AgentSpec(m) => {
                specs += 1;
                assert_eq!(rec.topic, format!("/{}/spec", m.name));
                assert_eq!(rec.log_time, 0);
            }
            BagMessage::Odometry(m) => {
                odoms += 1;
                let k: usize = m.child_frame_id["agent_".len()..].parse().expect("k");
                let (p, v) = state(k, s);
                assert_eq!(m.pose.pose.position.x, p.x);
                assert_eq!(m.pose.pose.position.y, p.y);
                assert_eq!(m.twist.twist.linear.x, v.x);
                assert_eq!(m.twist.twist.linear.y, v.y);
                assert_eq!(m.header.stamp.to_nanos(), rec.log_time);
            }
            BagMessage::RiskState(m) => {
                risks += 1;
                let k: usize = m.name["agent_".len()..].parse().expect("k");
                let d = decision(k, s, 3);
                assert_eq!(m.risk, d.risk);
                assert_eq!(m.command.x, d.command.x);
                assert_eq!(m.status, d.status.code());
                assert_eq!(
                    m.neighbour_shares,
                    d.neighbours.iter().map(|n| n.share).collect::<Vec<_>>()
                );
            }
            BagMessage::TwistStamped(_) | BagMessage::Clock(_) => {}
            other => panic!("{}: {other:?} has no place in an in-process bag", rec.topic),
        }
    }
    assert_eq!((specs, odoms, risks), (3, 3 * 51, 3 * 50));
    let stats = bag_stats(&path)
        .expect("stats")
        .expect("finished bag has stats");
    // 3 specs + 51 clocks + 153 odoms + 150 cmd_vel + 150 risk
    assert_eq!(stats.message_count, 3 + 51 + 153 + 300);
    assert_eq!(stats.end_ns, 50 * DT_NS);
}

#[test]
fn the_same_run_gives_byte_identical_bags() {
    let dir = tempfile::tempdir().expect("tmp");
    let (a, b) = (dir.path().join("a.mcap"), dir.path().join("b.mcap"));
    let opts = BagOptions {
        chunk_bytes: 8 * 1024,
        ..BagOptions::default()
    };
    write_bag(&a, 4, 120, opts).finish().expect("finish a");
    write_bag(&b, 4, 120, opts).finish().expect("finish b");
    let (a, b) = (std::fs::read(a).expect("a"), std::fs::read(b).expect("b"));
    assert!(a.len() > 10_000);
    assert!(a == b, "bags of the same run differ");
}

#[test]
fn a_killed_recorder_leaves_its_flushed_chunks_readable() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("killed.mcap");
    let opts = BagOptions {
        chunk_bytes: 4 * 1024,
        ..BagOptions::default()
    };
    let w = write_bag(&path, 3, 200, opts);
    // Simulate SIGKILL: the process never finishes the bag.
    std::mem::forget(w);
    let bytes = std::fs::read(&path).expect("read");
    assert!(bag_stats(&path).expect("stats").is_none(), "no summary yet");
    let mut reader = BagReader::open(&path).expect("open");
    let mut n = 0u64;
    let err = loop {
        match reader.next() {
            Some(Ok(_)) => n += 1,
            Some(Err(e)) => break e,
            None => panic!("an unfinished bag must not read as complete"),
        }
    };
    assert!(n > 100, "only {n} messages of the flushed chunks were read");
    match err {
        BagError::Truncated {
            messages_read,
            last_log_time_ns,
            ..
        } => {
            assert_eq!(messages_read, n);
            assert!(last_log_time_ns.is_some_and(|t| t > 0));
        }
        e => panic!("expected Truncated, got {e}"),
    }
    // Cutting a finished bag anywhere inside also reports what could be read.
    let full = dir.path().join("full.mcap");
    write_bag(&full, 3, 200, opts).finish().expect("finish");
    let full_bytes = std::fs::read(&full).expect("read full");
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &full_bytes[..full_bytes.len() * 2 / 3]).expect("write cut");
    let mut reader = BagReader::open(&cut).expect("open cut");
    let read: Vec<_> = reader.by_ref().collect();
    let ok = read.iter().filter(|r| r.is_ok()).count();
    assert!(ok > 200, "{ok}");
    let last = read.last().expect("some");
    assert!(
        matches!(last, Err(BagError::Truncated { messages_read, .. }) if *messages_read == ok as u64),
        "{last:?}"
    );
    let _ = bytes;
}

#[test]
fn a_file_that_is_not_mcap_gets_a_clear_error() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("notes.mcap");
    std::fs::write(&path, "this is a text file, not a bag\n").expect("write");
    let err = BagReader::open(&path).err().expect("must fail");
    assert!(matches!(err, BagError::NotMcap { .. }), "{err}");
    assert!(err.to_string().contains("not an MCAP file"), "{err}");
    let empty = dir.path().join("empty.mcap");
    std::fs::write(&empty, "").expect("write");
    assert!(matches!(
        BagReader::open(&empty),
        Err(BagError::NotMcap { .. })
    ));
    let missing = BagReader::open(&dir.path().join("nope.mcap"))
        .err()
        .expect("missing");
    assert!(matches!(missing, BagError::Io { .. }), "{missing}");
}

#[test]
fn a_message_of_an_unknown_schema_is_a_typed_error() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("foreign.mcap");
    {
        let file = std::fs::File::create(&path).expect("create");
        let mut w = mcap::WriteOptions::new()
            .profile("ros2")
            .create(std::io::BufWriter::new(file))
            .expect("writer");
        let schema = w
            .add_schema("std_msgs/msg/String", "ros2msg", b"string data\n")
            .expect("schema");
        let ch = w
            .add_channel(schema, "/chatter", "cdr", &Default::default())
            .expect("channel");
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: 0,
                log_time: 5,
                publish_time: 5,
            },
            &[0, 1, 0, 0, 3, 0, 0, 0, b'h', b'i', 0],
        )
        .expect("write");
        w.finish().expect("finish");
    }
    let mut reader = BagReader::open(&path).expect("open");
    let err = reader
        .next()
        .expect("one item")
        .expect_err("unknown schema");
    match &err {
        BagError::UnknownSchema { topic, schema, .. } => {
            assert_eq!(topic, "/chatter");
            assert_eq!(schema, "std_msgs/msg/String");
        }
        e => panic!("expected UnknownSchema, got {e}"),
    }
    assert!(
        reader.run_info().is_err(),
        "a foreign bag has no riskshare record"
    );
    // Filtering the topic out skips the message without decoding it.
    let reader = BagReader::open(&path)
        .expect("open")
        .with_topics(["/other".to_string()]);
    assert_eq!(reader.count(), 0);
}

#[test]
fn schemas_carry_the_type_names_rosbag2_uses() {
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("a.mcap");
    write_bag(&path, 1, 1, BagOptions::default())
        .finish()
        .expect("finish");
    let bytes = std::fs::read(&path).expect("read");
    let summary = mcap::Summary::read(&bytes)
        .expect("summary")
        .expect("present");
    let mut names: Vec<String> = summary.schemas.values().map(|s| s.name.clone()).collect();
    names.sort();
    let mut want: Vec<String> = MsgType::ALL.iter().map(|t| t.name().to_string()).collect();
    want.sort();
    assert_eq!(names, want);
    for s in summary.schemas.values() {
        assert_eq!(s.encoding, "ros2msg");
    }
    for c in summary.channels.values() {
        assert_eq!(c.message_encoding, "cdr");
        assert!(
            c.metadata.contains_key("offered_qos_profiles"),
            "{}",
            c.topic
        );
    }
    let names: Vec<&str> = summary
        .metadata_indexes
        .iter()
        .map(|m| m.name.as_str())
        .collect();
    assert_eq!(names, vec!["riskshare", "rosbag2"]);
    let rosbag2 = mcap::read::metadata(&bytes, &summary.metadata_indexes[1]).expect("record");
    let yaml = &rosbag2.metadata["serialized_metadata"];
    assert!(yaml.contains("storage_identifier: mcap"), "{yaml}");
    assert!(yaml.contains("serialization_format: cdr"), "{yaml}");
    // 1 spec, 2 clocks, 2 odometries, 1 command, 1 risk state
    assert!(yaml.contains("message_count: 7\n"), "{yaml}");
    let header = &bytes[8..];
    assert_eq!(header[0], mcap::records::op::HEADER);
    assert_eq!(&header[9 + 4..9 + 8], b"ros2");
}

#[test]
fn a_double_integrator_ramp_merge_records_its_accelerations_as_accel_stamped_on_cmd_accel() {
    use riskshare::bag::{convert, read_trace, record_trial};
    use riskshare::msgs::AgentSpecMsg;
    use riskshare::runner::ControllerKind;
    use riskshare::scenario::Scenario;
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("ramp.mcap");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut scn = Scenario::from_file(&root.join("scenarios/ramp_merge.toml")).expect("ramp");
    scn.max_steps = 30;
    assert!(
        scn.agents.iter().all(|a| a.spec.dynamics.is_double()),
        "ramp_merge.toml is all double integrators"
    );
    let live =
        record_trial(&path, &scn, ControllerKind::Risk, 2, BagOptions::default()).expect("run");
    let mut channels = std::collections::BTreeMap::new();
    let mut accels = 0;
    for rec in BagReader::open(&path).expect("open") {
        let rec = rec.expect("message");
        channels.insert(rec.topic.clone(), rec.ty);
        match &rec.message {
            BagMessage::AccelStamped(m) => {
                accels += 1;
                assert_eq!(m.header.stamp.to_nanos(), rec.log_time);
                assert_eq!(m.header.frame_id, "world");
            }
            BagMessage::AgentSpec(m) => {
                assert_eq!(m.dynamics, AgentSpecMsg::DOUBLE_INTEGRATOR, "{}", m.name);
                let spec = riskshare::validate::agent_spec(m).expect("valid spec");
                let want = &scn.for_trial(2).agents;
                let a = want.iter().find(|a| a.name == m.name).expect("agent");
                assert_eq!(spec, a.spec, "{}", m.name);
            }
            _ => {}
        }
    }
    for a in &scn.agents {
        let accel = format!("/{}/cmd_accel", a.name);
        assert_eq!(
            channels.get(&accel),
            Some(&MsgType::AccelStamped),
            "{accel}"
        );
        assert!(
            !channels.contains_key(&format!("/{}/cmd_vel", a.name)),
            "{} has no cmd_vel",
            a.name
        );
    }
    assert_eq!(accels as u64, live.steps * scn.agents.len() as u64);
    // The accelerations are the decisions' commands, and the bag scores as the run did.
    let trace = read_trace(&path).expect("trace");
    assert_eq!(trace.summary(), live);
    let first = &trace.steps[0].decisions[0];
    let mut reader = BagReader::open(&path).expect("open");
    let cmd = reader
        .by_ref()
        .filter_map(Result::ok)
        .find_map(|r| match r.message {
            BagMessage::AccelStamped(m)
                if r.topic == format!("/{}/cmd_accel", scn.agents[0].name) =>
            {
                Some(m)
            }
            _ => None,
        })
        .expect("a cmd_accel");
    assert_eq!(convert::command_acceleration(&cmd), first.command);
}

#[test]
fn a_command_of_the_wrong_kind_for_an_agents_dynamics_is_not_written() {
    use riskshare::bag::convert;
    use riskshare::model::Dynamics;
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("mixed.mcap");
    let di = AgentSpec {
        dynamics: Dynamics::Double {
            a_max: 4.0,
            gamma2: 1.0,
            dt: 0.1,
        },
        ..spec(0.3)
    };
    let agents = vec![("si".to_string(), spec(0.3)), ("di".to_string(), di)];
    let mut w = BagWriter::create(&path, &run(), &agents, BagOptions::live()).expect("create");
    let twist = convert::command(0, Vec2::new(0.1, 0.0));
    let accel = convert::accel_command(0, Vec2::new(0.1, 0.0));
    w.write_cmd_msg(0, 0, &twist).expect("si on cmd_vel");
    w.write_accel_msg(1, 0, &accel).expect("di on cmd_accel");
    let e = w.write_cmd_msg(1, 0, &twist).expect_err("di on cmd_vel");
    assert!(e.to_string().contains("cmd_accel"), "{e}");
    let e = w
        .write_accel_msg(0, 0, &accel)
        .expect_err("si on cmd_accel");
    assert!(e.to_string().contains("cmd_vel"), "{e}");
    w.write_applied(0, 0, Vec2::new(0.1, 0.0))
        .expect("applied si");
    w.write_applied(1, 0, Vec2::new(0.2, 0.0))
        .expect("applied di");
    w.finish().expect("finish");
    let mut types = std::collections::BTreeMap::new();
    for rec in BagReader::open(&path).expect("open") {
        let rec = rec.expect("message");
        types.insert(rec.topic, rec.ty);
    }
    assert_eq!(types.get("/si/cmd_vel"), Some(&MsgType::TwistStamped));
    assert_eq!(
        types.get("/si/cmd_vel_applied"),
        Some(&MsgType::TwistStamped)
    );
    assert_eq!(types.get("/di/cmd_accel"), Some(&MsgType::AccelStamped));
    assert_eq!(
        types.get("/di/cmd_accel_applied"),
        Some(&MsgType::AccelStamped)
    );
}
