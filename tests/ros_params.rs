//! The agent's options are ROS 2 parameters, served by ros2-client's parameter services
//! (what `ros2 param get/set` calls): readable, validated when set, and in effect.
//!
//! The test re-executes itself inside a private network namespace (`unshare -n`, only
//! loopback) and there starts a simulator and one agent, then talks to the agent's
//! `get_parameters` / `set_parameters` services as a ROS 2 client would.

use riskshare::bag::check::check_decisions;
use riskshare::bag::{read_trace, trial_from_bag};
use riskshare::metrics::RunSummary;
use riskshare::model::Split;
use riskshare::msgs::AgentSpecMsg;
use riskshare::ros::DdsKind;
use riskshare::ros::{self, MessageKind, RosContextConfig};
use ros2_client::rcl_interfaces::{
    GetParametersRequest, GetParametersResponse, SetParametersRequest, SetParametersResponse,
};
use ros2_client::{
    Message, Name, Node, NodeOptions, Parameter, ParameterValue, QosProfile, ServiceMapping,
    ServiceTypeName, qos::History, service::Client,
};

use std::process::{Child, Command};
use std::time::{Duration, Instant};

mod support;
use support::{bin_dir, root, run_inside, serial};

struct Kill(Vec<Child>);
impl Drop for Kill {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

async fn call<Req: Message + 'static, Resp: Message + 'static>(
    node: &Node,
    client: &Client<Req, Resp>,
    req: Req,
) -> Resp {
    tokio::time::timeout(Duration::from_secs(20), client.wait_for_service(node))
        .await
        .expect("parameter service discovered");
    let id = client.async_send_request(req).await.expect("request sent");
    tokio::time::timeout(Duration::from_secs(10), client.async_receive_response(id))
        .await
        .expect("response in time")
        .expect("response")
}

async fn get(
    node: &Node,
    client: &Client<GetParametersRequest, GetParametersResponse>,
    names: &[&str],
) -> Vec<ParameterValue> {
    let resp = call(
        node,
        client,
        GetParametersRequest {
            names: names.iter().map(|s| s.to_string()).collect(),
        },
    )
    .await;
    resp.values.into_iter().map(ParameterValue::from).collect()
}

async fn set(
    node: &Node,
    client: &Client<SetParametersRequest, SetParametersResponse>,
    name: &str,
    value: ParameterValue,
) -> (bool, String) {
    let resp = call(
        node,
        client,
        SetParametersRequest {
            parameter: vec![
                Parameter {
                    name: name.to_string(),
                    value,
                }
                .into(),
            ],
        },
    )
    .await;
    let r = resp.results.into_iter().next().expect("one result");
    (r.successful, r.reason)
}

async fn inside() {
    let scn = root().join("scenarios/swap6.toml");
    let _children = Kill(vec![
        Command::new(bin_dir().join("riskshare-sim"))
            .arg("--scenario")
            .arg(&scn)
            .args([
                "--mode",
                "realtime",
                "--rate",
                "20",
                "--wait-agents",
                "agent_0",
                "--max-steps",
                "100000",
            ])
            .stdout(std::process::Stdio::null())
            .spawn()
            .expect("start sim"),
        Command::new(bin_dir().join("riskshare-agent"))
            .arg("--scenario")
            .arg(&scn)
            .args(["--name", "agent_0", "--mode", "realtime", "--alpha", "0.9"])
            .spawn()
            .expect("start agent"),
    ]);

    let cfg = RosContextConfig::from_vars(None, None, None, None).expect("config");
    let context = ros::make_context(&cfg, 3).expect("context");
    let mut node = context
        .new_node(
            ros::node_name("param_test").unwrap(),
            NodeOptions::new().enable_rosout(false),
        )
        .expect("node");
    let _spinner = ros::spawn_spinner(&mut node).expect("spinner");
    let qos = QosProfile::publisher_default().history(History::KeepLast { depth: 1 });
    let getter = node
        .create_client::<GetParametersRequest, GetParametersResponse>(
            ServiceMapping::Enhanced,
            &Name::new("/agent_0", "get_parameters").unwrap(),
            &ServiceTypeName::new("rcl_interfaces", "GetParameters"),
            qos.clone(),
            qos.clone(),
        )
        .expect("get client");
    let setter = node
        .create_client::<SetParametersRequest, SetParametersResponse>(
            ServiceMapping::Enhanced,
            &Name::new("/agent_0", "set_parameters").unwrap(),
            &ServiceTypeName::new("rcl_interfaces", "SetParameters"),
            qos.clone(),
            qos,
        )
        .expect("set client");
    let spec_topic = ros::create_topic(&node, "agent_0", MessageKind::Spec).expect("spec topic");
    let spec_sub = node
        .create_subscription::<AgentSpecMsg>(&spec_topic, Some(MessageKind::Spec.dds_qos()))
        .expect("spec subscription");

    // Readable: the command-line value and the scenario defaults.
    let values = get(
        &node,
        &getter,
        &[
            "alpha",
            "allocation",
            "gamma",
            "sensing_range",
            "split",
            "share_gate",
            "relaxation",
        ],
    )
    .await;
    assert_eq!(
        values,
        vec![
            ParameterValue::Double(0.9),
            ParameterValue::String("gated".into()),
            ParameterValue::Double(1.0),
            ParameterValue::Double(0.0),
            ParameterValue::String("relclip".into()),
            ParameterValue::Double(0.1),
            ParameterValue::String("staged".into()),
        ]
    );
    // Validated: an out-of-range value is refused with the reason, and not applied.
    let (ok, reason) = set(&node, &setter, "alpha", ParameterValue::Double(1.5)).await;
    assert!(!ok, "alpha = 1.5 accepted");
    assert!(reason.contains("alpha"), "reason {reason:?}");
    assert_eq!(
        get(&node, &getter, &["alpha"]).await,
        vec![ParameterValue::Double(0.9)]
    );
    let (ok, _) = set(
        &node,
        &setter,
        "allocation",
        ParameterValue::String("both".into()),
    )
    .await;
    assert!(!ok, "allocation = both accepted");
    // The first edition's name is refused with the names of today's rules.
    let (ok, reason) = set(
        &node,
        &setter,
        "allocation",
        ParameterValue::String("risk".into()),
    )
    .await;
    assert!(
        !ok && reason.contains("paper") && reason.contains("gated"),
        "allocation = risk: {reason:?}"
    );
    let (ok, reason) = set(&node, &setter, "share_gate", ParameterValue::Double(-1.0)).await;
    assert!(
        !ok && reason.contains("share_gate"),
        "share_gate = -1: {reason:?}"
    );
    let (ok, reason) = set(&node, &setter, "share_gate", ParameterValue::Double(10.0)).await;
    assert!(ok, "{reason}");
    let (ok, reason) = set(
        &node,
        &setter,
        "split",
        ParameterValue::String("sideways".into()),
    )
    .await;
    assert!(
        !ok && reason.contains("split"),
        "split = sideways: {reason:?}"
    );
    let (ok, reason) = set(
        &node,
        &setter,
        "split",
        ParameterValue::String("relative".into()),
    )
    .await;
    assert!(ok, "{reason}");
    assert_eq!(
        get(&node, &getter, &["split"]).await,
        vec![ParameterValue::String("relative".into())]
    );
    // Settable.
    let (ok, reason) = set(
        &node,
        &setter,
        "allocation",
        ParameterValue::String("equal".into()),
    )
    .await;
    assert!(ok, "{reason}");
    assert_eq!(
        get(&node, &getter, &["allocation"]).await,
        vec![ParameterValue::String("equal".into())]
    );
    // In effect: a new gamma is republished in the agent's (latched) spec.
    let (ok, reason) = set(&node, &setter, "gamma", ParameterValue::Double(2.5)).await;
    assert!(ok, "{reason}");
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut seen = None;
    while Instant::now() < deadline {
        while let Ok(Some((msg, _))) = spec_sub.take() {
            seen = Some(msg.gamma);
        }
        if seen == Some(2.5) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert_eq!(seen, Some(2.5), "spec with the new gamma not published");
}

#[test]
fn agent_parameters_are_readable_validated_settable_and_applied() {
    let _serial = serial();
    run_inside(
        "agent_parameters_are_readable_validated_settable_and_applied",
        inside,
    );
}

/// The parameter clients of agent `name` on `node`.
fn clients(
    node: &mut Node,
    name: &str,
) -> (
    Client<GetParametersRequest, GetParametersResponse>,
    Client<SetParametersRequest, SetParametersResponse>,
) {
    let qos = QosProfile::publisher_default().history(History::KeepLast { depth: 1 });
    let ns = format!("/{name}");
    let getter = node
        .create_client::<GetParametersRequest, GetParametersResponse>(
            ServiceMapping::Enhanced,
            &Name::new(&ns, "get_parameters").unwrap(),
            &ServiceTypeName::new("rcl_interfaces", "GetParameters"),
            qos.clone(),
            qos.clone(),
        )
        .expect("get client");
    let setter = node
        .create_client::<SetParametersRequest, SetParametersResponse>(
            ServiceMapping::Enhanced,
            &Name::new(&ns, "set_parameters").unwrap(),
            &ServiceTypeName::new("rcl_interfaces", "SetParameters"),
            qos.clone(),
            qos,
        )
        .expect("set client");
    (getter, setter)
}

/// A realtime swap whose agents run a non-default method (alpha, c, share rule, split,
/// sensing range, one agent's gamma), two parameters changed mid-run: the simulator's
/// bag alone gives back the run's summary and every decision an agent published.
async fn bag_alone_inside() {
    let dir = tempfile::tempdir().expect("tmp");
    let bag = dir.path().join("live.mcap");
    let summary_path = dir.path().join("summary.json");
    let scn = root().join("scenarios/swap6.toml");
    let mut children = vec![
        Command::new(bin_dir().join("riskshare-sim"))
            .arg("--scenario")
            .arg(&scn)
            .args(["--mode", "realtime", "--rate", "20", "--out"])
            .arg(&bag)
            .stdout(std::fs::File::create(&summary_path).expect("summary file"))
            .spawn()
            .expect("start sim"),
    ];
    for k in 0..6 {
        let mut cmd = Command::new(bin_dir().join("riskshare-agent"));
        cmd.arg("--scenario").arg(&scn).args([
            "--name",
            &format!("agent_{k}"),
            "--mode",
            "realtime",
            "--alpha",
            "0.9",
            "--c",
            "0.3",
            "--allocation",
            "paper",
            "--split",
            "world",
            "--sensing-range",
            "6",
        ]);
        if k == 2 {
            cmd.args(["--gamma", "1.5"]);
        }
        children.push(cmd.spawn().expect("start agent"));
    }
    let mut children = Kill(children);

    let cfg = RosContextConfig::from_vars(None, None, None, None).expect("config");
    let context = ros::make_context(&cfg, 8).expect("context");
    let mut node = context
        .new_node(
            ros::node_name("bag_test").unwrap(),
            NodeOptions::new().enable_rosout(false),
        )
        .expect("node");
    let _spinner = ros::spawn_spinner(&mut node).expect("spinner");
    let (_, set0) = clients(&mut node, "agent_0");
    let (_, set1) = clients(&mut node, "agent_1");
    // Mid-run: once the simulator is 2 s into the run (sim time), well before the swap
    // completes (about 15 s of sim time, under 8 s of wall time at 20 steps/s).
    let clock_topic = ros::create_topic(&node, "", MessageKind::Clock).expect("clock topic");
    let clock = node
        .create_subscription::<riskshare::msgs::Clock>(&clock_topic, None)
        .expect("clock subscription");
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        assert!(
            Instant::now() < deadline,
            "the simulator did not start stepping"
        );
        match clock.take() {
            Ok(Some((c, _))) if c.clock.to_nanos() >= 2_000_000_000 => break,
            _ => tokio::time::sleep(Duration::from_millis(20)).await,
        }
    }
    let (ok, reason) = set(
        &node,
        &set0,
        "split",
        ParameterValue::String("relclip".into()),
    )
    .await;
    assert!(ok, "{reason}");
    let (ok, reason) = set(&node, &set1, "gamma", ParameterValue::Double(2.5)).await;
    assert!(ok, "{reason}");

    let deadline = Instant::now() + Duration::from_secs(60);
    let status = loop {
        if let Some(st) = children.0[0].try_wait().expect("sim status") {
            break st;
        }
        assert!(
            Instant::now() < deadline,
            "the simulator did not finish in 60 s"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    assert!(status.success(), "riskshare-sim failed: {status}");
    let live: RunSummary =
        serde_json::from_str(&std::fs::read_to_string(&summary_path).expect("summary"))
            .expect("summary JSON");

    // The summary, from the bag alone.
    let recovered = trial_from_bag(&bag).expect("bag");
    assert_eq!(
        vec![recovered.summary],
        live.trials,
        "bag summary differs from the live one"
    );
    // Every decision as published, from the bag alone.
    let trace = read_trace(&bag).expect("trace");
    assert!(trace.live);
    let check = check_decisions(&trace);
    eprintln!("realtime swap6, changed mid-run: {}", check.summary());
    let older: usize = trace
        .published
        .iter()
        .map(|p| p.decision.observed.other_stamps.len())
        .sum();
    eprintln!("observations from samples of another stamp: {older}");
    assert!(check.checked > 500, "{}", check.summary());
    assert_eq!(check.consistent, check.checked, "{}", check.summary());
    // ... which needed what the decisions name: published specs (agent_2's from the
    // start, agent_1's after the change) and the settings in force.
    let named_spec = |agent: usize| {
        trace.published.iter().any(|p| {
            p.decision
                .observed
                .published_specs
                .iter()
                .any(|e| e.0 == agent)
        })
    };
    assert!(
        named_spec(2) && named_spec(1),
        "decisions name no published spec"
    );
    let gammas: Vec<f64> = trace
        .specs
        .iter()
        .filter(|s| s.agent == 1)
        .map(|s| s.spec.gamma)
        .collect();
    assert_eq!(gammas, vec![1.0, 2.5], "agent_1's specs as published");
    let splits: Vec<Split> = trace
        .published
        .iter()
        .filter(|p| p.agent == 0)
        .filter_map(|p| p.decision.method.map(|m| m.split))
        .collect();
    assert_eq!(splits.first(), Some(&Split::World));
    assert_eq!(
        splits.last(),
        Some(&Split::RelClip),
        "the split change is not in effect"
    );
    // The settings themselves: every agent's start-up parameters, and both changes.
    for k in 0..6 {
        let node_name = format!("/agent_{k}");
        assert!(
            trace
                .parameter_events
                .iter()
                .any(|(_, e)| e.node == node_name
                    && e.new_parameters
                        .iter()
                        .any(|p| p.name == "alpha" && p.value.double_value == 0.9)),
            "no start-up parameter event of {node_name}"
        );
    }
    let changed = |node: &str, name: &str| {
        trace
            .parameter_events
            .iter()
            .any(|(_, e)| e.node == node && e.changed_parameters.iter().any(|p| p.name == name))
    };
    assert!(changed("/agent_0", "split") && changed("/agent_1", "gamma"));
}

#[test]
fn a_live_bag_alone_recomputes_its_summary_and_every_published_decision() {
    let _serial = serial();
    run_inside(
        "a_live_bag_alone_recomputes_its_summary_and_every_published_decision",
        bag_alone_inside,
    );
}

/// A node in a DDS participant of its own (loopback discovery), its spinner running.
fn spun_node(
    name: &str,
    options: NodeOptions,
) -> (ros2_client::Context, Node, tokio::task::JoinHandle<()>) {
    let cfg = RosContextConfig::from_vars(None, None, None, None).expect("config");
    let context = ros::make_context(&cfg, 2).expect("context");
    let mut node = context
        .new_node(ros::node_name(name).expect("name"), options)
        .expect("node");
    let spinner = ros::spawn_spinner(&mut node).expect("spinner");
    (context, node, spinner)
}

/// Two [`spun_node`]s: what the tests of ros2-client's matching below start from.
fn two_spun_nodes(
    first: (&str, NodeOptions),
    second: (&str, NodeOptions),
) -> [(ros2_client::Context, Node, tokio::task::JoinHandle<()>); 2] {
    [first, second].map(|(name, options)| spun_node(name, options))
}

/// A wait for a match (`Subscription::wait_for_publisher`, and so `Client::
/// wait_for_service`, which this file's parameter calls use) resolves once the match
/// is made even when the event announcing it was dropped: ros2-client's Spinner sends
/// its events into a channel of 8 per waiter with `try_send`, dropping them while it is
/// full, and upstream the wait re-checked the match only on the one event that
/// announces a remote writer, so a burst of other events stranded it for good (CI:
/// "parameter service discovered: Elapsed" after 20 s; vendor/README.md, ros2-client's
/// third change). Here the burst is made on purpose: the wait is created (its channel
/// registered) and polled until discovery is quiet, then not polled while twelve remote
/// readers match twelve local writers (twelve events, the channel full), and only then
/// does the awaited writer appear.
async fn wait_survives_a_burst_inside() {
    use riskshare::msgs::Clock;
    use ros2_client::MessageTypeName;
    let [(_here, mut a, _spin_a), (_there, mut b, _spin_b)] = two_spun_nodes(
        ("burst_a", NodeOptions::new()),
        ("burst_b", NodeOptions::new()),
    );
    let ty = || MessageTypeName::new("rosgraph_msgs", "Clock");
    let qos = MessageKind::Odom.dds_qos();
    let topic = |n: &mut Node, name: &str| {
        n.create_topic(&Name::new("/", name).expect("name"), ty(), &qos)
            .expect("topic")
    };
    let target_topic = topic(&mut a, "burst_target");
    let awaited = a
        .create_subscription::<Clock>(&target_topic, Some(qos.clone()))
        .expect("awaited subscription");
    let others: Vec<_> = (0..12)
        .map(|k| {
            let t = topic(&mut a, &format!("burst_{k}"));
            a.create_publisher::<Clock>(&t, Some(qos.clone()))
                .expect("publisher")
        })
        .collect();
    let mut wait = Box::pin(awaited.wait_for_publisher(&a));
    // Polled for a second first: it drains what the two nodes' discovery sent so far
    // (among it the matches of node b's own writers, `/parameter_events` and the like,
    // which would make the old code re-check), and there is no writer yet.
    assert!(
        tokio::time::timeout(Duration::from_secs(1), &mut wait)
            .await
            .is_err(),
        "resolved before there was a writer"
    );
    let readers: Vec<_> = (0..12)
        .map(|k| {
            let t = topic(&mut b, &format!("burst_{k}"));
            b.create_subscription::<Clock>(&t, Some(qos.clone()))
                .expect("subscription")
        })
        .collect();
    let until = Instant::now() + Duration::from_secs(30);
    while others.iter().any(|p| p.get_subscription_count(&a) == 0) {
        assert!(
            Instant::now() < until,
            "the twelve readers did not match in 30 s"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let t = topic(&mut b, "burst_target");
    let _writer = b
        .create_publisher::<Clock>(&t, Some(qos.clone()))
        .expect("awaited writer");
    while awaited.get_publisher_count(&a) == 0 {
        assert!(
            Instant::now() < until,
            "the awaited writer did not match in 30 s"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert!(
        tokio::time::timeout(Duration::from_secs(5), wait)
            .await
            .is_ok(),
        "the writer is matched, yet the wait for it did not resolve"
    );
    drop(readers);
}

#[test]
fn a_wait_for_a_match_resolves_though_a_burst_of_events_dropped_its_own() {
    let _serial = serial();
    run_inside(
        "a_wait_for_a_match_resolves_though_a_burst_of_events_dropped_its_own",
        wait_survives_a_burst_inside,
    );
}

/// A client whose response reader the server learns of only after it has taken the
/// request: the server must hold the response until that reader has matched (the
/// response topic is volatile, so a response written before the match never reaches
/// it). ros2-client's spinner answered at once, and such a response was lost
/// (vendor/README.md, ros2-client's fourth change); rmw_fastrtps waits for the match.
///
/// The client is built by hand from a publisher and a subscription on the service's
/// DDS topics, so that its reader can be made late on purpose: the request goes out
/// once the request writer has matched the server, and the response reader is made a
/// second later, after the server has answered.
async fn late_reader_inside() {
    use ros2_client::MessageTypeName;
    let [
        (_here, _server, _spin_server),
        (there, mut client, _spin_client),
    ] = two_spun_nodes(
        (
            "late_reply_server",
            NodeOptions::new().declare_parameter("answer", ParameterValue::Integer(42)),
        ),
        ("late_reply_client", NodeOptions::new()),
    );
    // The QoS of ros2-client's parameter services (reliable, volatile, keep last 1).
    let qos = QosProfile::publisher_default().history(History::KeepLast { depth: 1 });
    let topic = |dds_name: &str, ty: &str| {
        there
            .create_topic(
                dds_name.to_string(),
                MessageTypeName::new("rcl_interfaces", ty),
                &qos,
            )
            .expect("topic")
    };
    let requests = client
        .create_publisher::<GetParametersRequest>(
            &topic(
                "rq/late_reply_server/get_parametersRequest",
                "GetParameters_Request",
            ),
            Some(qos.clone()),
        )
        .expect("request writer");
    let until = Instant::now() + Duration::from_secs(30);
    while requests.get_subscription_count(&client) == 0 {
        assert!(
            Instant::now() < until,
            "the server's request reader did not match in 30 s"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    requests
        .publish(GetParametersRequest {
            names: vec!["answer".to_string()],
        })
        .expect("request sent");
    // Time for the server to take the request and answer it: an answer sent at once
    // is lost, as no reader of this client exists yet.
    tokio::time::sleep(Duration::from_secs(1)).await;
    let replies = client
        .create_subscription::<GetParametersResponse>(
            &topic(
                "rr/late_reply_server/get_parametersReply",
                "GetParameters_Response",
            ),
            Some(qos.clone()),
        )
        .expect("response reader");
    let reply = tokio::time::timeout(Duration::from_secs(20), replies.async_take())
        .await
        .expect("the response reached a reader that matched after the request was taken")
        .expect("response");
    let values: Vec<ParameterValue> = reply
        .0
        .values
        .into_iter()
        .map(ParameterValue::from)
        .collect();
    assert_eq!(values, vec![ParameterValue::Integer(42)]);
}

#[test]
fn a_parameter_response_waits_for_the_clients_reader_to_match() {
    let _serial = serial();
    run_inside(
        "a_parameter_response_waits_for_the_clients_reader_to_match",
        late_reader_inside,
    );
}

/// A lockstep agent holds its answer until its command and risk writers have matched
/// the readers of the simulator's participant (the participant of its odometry's
/// writer). Those writers are volatile: one that matches a reader only after it wrote
/// sends that reader a GAP for the sample, so an answer published before the match
/// never reaches the simulator, which waits out its step timeout and counts a miss.
/// The simulator's own wait before step 0 sees only its side of that match. Here a
/// stand-in simulator publishes step 0 and creates its command and risk readers a
/// second later: the answer must still reach them.
async fn late_simulator_readers_inside() {
    use riskshare::msgs::{Odometry, RiskStateMsg, TwistStamped};
    let scn_path = root().join("scenarios/swap6.toml");
    let scn = riskshare::scenario::Scenario::from_file(&scn_path).expect("swap6");
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("agent_0.log");
    let _agent = Kill(vec![
        Command::new(bin_dir().join("riskshare-agent"))
            .arg("--scenario")
            .arg(&scn_path)
            .args(["--name", "agent_0", "--mode", "lockstep"])
            .stderr(std::fs::File::create(&log).expect("log file"))
            .spawn()
            .expect("start the agent"),
    ]);
    let (_context, mut node, _spinner) = spun_node("stand_in_sim", NodeOptions::new());
    let odom: Vec<ros2_client::Publisher<Odometry>> = scn
        .agents
        .iter()
        .map(|a| ros::create_publisher(&mut node, &a.name, MessageKind::Odom).expect("odom"))
        .collect();
    // Both sides of every odometry match, as the real simulator waits for.
    let deadline = Instant::now() + Duration::from_secs(30);
    while !odom.iter().all(|p| p.confirmed_subscription_count() >= 1) {
        assert!(
            Instant::now() < deadline,
            "agent_0's odometry readers never matched: {}",
            std::fs::read_to_string(&log).unwrap_or_default()
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    for (a, p) in scn.agents.iter().zip(&odom) {
        p.publish(riskshare::bag::convert::odometry(
            &a.name,
            0,
            a.start,
            riskshare::model::Vec2::zeros(),
        ))
        .expect("publish step 0");
    }
    // The agent decides step 0 in well under a second; only then do the readers exist.
    tokio::time::sleep(Duration::from_secs(1)).await;
    let topic = |kind| ros::create_topic(&node, "agent_0", kind).expect("topic");
    let (cmd_t, risk_t) = (topic(MessageKind::CmdVel), topic(MessageKind::Risk));
    let cmd_sub = node
        .create_subscription::<TwistStamped>(&cmd_t, Some(MessageKind::CmdVel.dds_qos()))
        .expect("cmd_vel subscription");
    let risk_sub = node
        .create_subscription::<RiskStateMsg>(&risk_t, Some(MessageKind::Risk.dds_qos()))
        .expect("risk subscription");
    let (mut cmd, mut risk) = (None, None);
    let deadline = Instant::now() + Duration::from_secs(10);
    while (cmd.is_none() || risk.is_none()) && Instant::now() < deadline {
        if let Ok(Some((m, _))) = cmd_sub.take() {
            cmd = Some(m.header.stamp.to_nanos());
        }
        if let Ok(Some((m, _))) = risk_sub.take() {
            risk = Some(m.header.stamp.to_nanos());
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let said = std::fs::read_to_string(&log).unwrap_or_default();
    assert_eq!(
        cmd,
        Some(0),
        "agent_0's answer to step 0 never arrived: {said}"
    );
    assert_eq!(
        risk,
        Some(0),
        "agent_0's risk for step 0 never arrived: {said}"
    );
    assert!(!said.contains("answering regardless"), "{said}");
}

#[test]
fn a_lockstep_agent_holds_its_answer_until_its_writers_have_matched_the_simulators_readers() {
    let _serial = serial();
    run_inside(
        "a_lockstep_agent_holds_its_answer_until_its_writers_have_matched_the_simulators_readers",
        late_simulator_readers_inside,
    );
}
