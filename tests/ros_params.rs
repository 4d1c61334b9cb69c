//! The agent's options are ROS 2 parameters, served by ros2-client's parameter services
//! (what `ros2 param get/set` calls): readable, validated when set, and in effect.
//!
//! The test re-executes itself inside a private network namespace (`unshare -n`, only
//! loopback) and there starts a simulator and one agent, then talks to the agent's
//! `get_parameters` / `set_parameters` services as a ROS 2 client would.

use riskshare::msgs::AgentSpecMsg;
use riskshare::ros::{self, RosContextConfig, TopicKind};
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
use support::{bin_dir, root, run_inside};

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
    let spinner = node.spinner().expect("spinner");
    tokio::spawn(spinner.spin());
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
    let spec_topic = ros::create_topic(&node, "agent_0", TopicKind::Spec).expect("spec topic");
    let spec_sub = node
        .create_subscription::<AgentSpecMsg>(&spec_topic, Some(TopicKind::Spec.qos()))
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
    run_inside(
        "agent_parameters_are_readable_validated_settable_and_applied",
        inside,
    );
}
