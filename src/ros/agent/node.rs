//! The agent node: DDS endpoints and parameters around [`super::core::AgentCore`].

use super::core::{AgentCore, Answer};
use super::settings::{AgentArgs, AgentMode, Settings, initial_settings};
use crate::model::{Decision, Vec2};
use crate::msgs::{AgentSpecMsg, Odometry, ParameterEvent, RiskStateMsg, Time};
use crate::ros::convert;
use crate::ros::{self, DdsKind, MessageKind, RosContextConfig};
use crate::scenario::Scenario;
use crate::validate::{InputError, RejectCounter};
use ros2_client::{Gid, NodeOptions, Publisher};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

/// Loads the scenario as the simulator does: file, `--agents`, trial resolution.
pub fn load_scenario(
    path: &std::path::Path,
    agents: Option<usize>,
    seed: Option<u64>,
) -> anyhow::Result<(Scenario, u64)> {
    let base = Scenario::from_file(path).map_err(|e| crate::cli::bad(e.to_string()))?;
    let base = match agents {
        Some(n) => base
            .with_agents(n)
            .map_err(|e| crate::cli::bad(e.to_string()))?,
        None => base,
    };
    let seed = seed.unwrap_or(base.seed);
    Ok((base.for_trial(seed), seed))
}

enum Event {
    /// Agent `j`'s odometry, and the GID of the writer that sent it.
    Odom(usize, Box<Odometry>, Gid),
    Spec(usize, AgentSpecMsg, Gid),
    BadSample(String),
}

/// Resolves on SIGINT or SIGTERM.
async fn signal_received() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

/// Watches for SIGINT/SIGTERM on a runtime task: the returned future resolves on the
/// first signal. Should the process not have finished `grace` later (a stuck DDS
/// call), it exits with status 1 rather than ignore the request.
pub fn shutdown_signal_with_grace(grace: Duration) -> impl std::future::Future<Output = ()> {
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    tokio::spawn(async move {
        signal_received().await;
        let _ = tx.send(());
        tokio::time::sleep(grace).await;
        eprintln!("shutdown did not finish within {grace:?}; exiting");
        std::process::exit(1);
    });
    async move {
        let _ = rx.await;
    }
}

/// [`shutdown_signal_with_grace`] with 5 s of grace.
pub fn shutdown_signal() -> impl std::future::Future<Output = ()> {
    shutdown_signal_with_grace(Duration::from_secs(5))
}

fn wall_time() -> Time {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    Time::from_nanos(now.as_nanos() as u64)
}

/// The node's options with every parameter of [`crate::ros::agent::PARAMETERS`] declared
/// and served: a value is validated by [`Settings::with`] before it is accepted, and an
/// accepted change lands in the returned slot for the event loop to apply.
fn parameter_options(settings: &Settings) -> (NodeOptions, Arc<Mutex<Option<Settings>>>) {
    let shared = Arc::new(Mutex::new(settings.clone()));
    let pending: Arc<Mutex<Option<Settings>>> = Arc::new(Mutex::new(None));
    let mut options = NodeOptions::new()
        .enable_rosout(true)
        .start_parameter_services(true);
    for (name, value) in settings.declarations() {
        options = options.declare_parameter(name, value);
    }
    let validator_view = Arc::clone(&shared);
    let action_view = Arc::clone(&shared);
    let action_pending = Arc::clone(&pending);
    options = options
        .parameter_validator(Box::new(move |name, value| {
            let cur = validator_view
                .lock()
                .map_err(|_| "settings lock poisoned".to_string())?;
            cur.with(name, value).map(|_| ())
        }))
        .parameter_set_action(Box::new(move |name, value| {
            let mut cur = action_view
                .lock()
                .map_err(|_| "settings lock poisoned".to_string())?;
            let next = cur.with(name, value)?;
            if next != *cur {
                *cur = next.clone();
                if let Ok(mut p) = action_pending.lock() {
                    *p = Some(next);
                }
            }
            Ok(())
        }));
    (options, pending)
}

/// Every agent's odometry and (with spec topics, else only the own one, for the
/// duplicate-name check) spec, forwarded as [`Event`]s.
fn subscribe_inputs(
    node: &mut ros2_client::Node,
    args: &AgentArgs,
    names: &[String],
    me: usize,
) -> anyhow::Result<(
    Vec<tokio::task::JoinHandle<()>>,
    mpsc::UnboundedReceiver<Event>,
)> {
    let (tx, rx) = mpsc::unbounded_channel::<Event>();
    let mut tasks = Vec::new();
    // Lockstep must not lose a sample; in realtime a lost one is superseded 1/rate s
    // later, and best effort spares the simulator an acknowledgement per agent per
    // agent per step (the ROS 2 sensor-data convention for odometry).
    let odom_qos = match args.mode {
        AgentMode::Lockstep => MessageKind::Odom.dds_qos(),
        AgentMode::Realtime => MessageKind::Odom.dds_qos().reliability_best_effort(),
    };
    let spec_topics = args.neighbour_specs.use_topics(names.len());
    if !spec_topics {
        tracing::info!(
            agents = names.len(),
            "neighbours' specifications from the scenario (--neighbour-specs)"
        );
    }
    for (j, n) in names.iter().enumerate() {
        let sub = ros::subscribe::<Odometry>(node, n, MessageKind::Odom, odom_qos.clone())?;
        tasks.push(ros::forward(
            sub,
            tx.clone(),
            move |m, info| Event::Odom(j, Box::new(m), info.publisher_gid()),
            Event::BadSample,
        ));
        if !spec_topics && j != me {
            continue;
        }
        let sub = ros::subscribe::<AgentSpecMsg>(
            node,
            n,
            MessageKind::Spec,
            MessageKind::Spec.dds_qos(),
        )?;
        tasks.push(ros::forward(
            sub,
            tx.clone(),
            move |m, info| Event::Spec(j, m, info.publisher_gid()),
            Event::BadSample,
        ));
    }
    Ok((tasks, rx))
}

/// Announces the effective settings at start as rclcpp announces declared parameters:
/// one `/parameter_events` message with every parameter in `new_parameters`, from a
/// transient-local writer (returned: it must live as long as the node) so that a
/// recorder that joins later still gets it. Changes go out on the node's own volatile
/// writer, as ros2-client publishes them.
fn announce_settings(
    node: &mut ros2_client::Node,
    name: &str,
    settings: &Settings,
) -> anyhow::Result<Publisher<ParameterEvent>> {
    let topic = ros::create_topic(&*node, "", MessageKind::ParameterEvents)?;
    let qos = MessageKind::ParameterEvents
        .dds_qos()
        .durability(ros2_client::qos::Durability::TransientLocal);
    let writer = node
        .create_publisher(&topic, Some(qos))
        .map_err(|e| anyhow::anyhow!("cannot create the /parameter_events writer: {e:?}"))?;
    let event = ParameterEvent {
        stamp: wall_time(),
        node: format!("/{name}"),
        new_parameters: settings
            .declarations()
            .iter()
            .map(|(name, value)| convert::parameter(name, value))
            .collect(),
        ..ParameterEvent::default()
    };
    if let Err(e) = writer.publish(event) {
        tracing::warn!("cannot publish the start-up parameter event: {e:?}");
    }
    Ok(writer)
}

/// [`run_agent`] on a runtime of its own, until it ends: what `riskshare-agent` runs.
///
/// One worker thread, and the node's loop spawned onto it: the sample forwarders and the
/// decision loop then share a thread (no cross-thread wake-up per sample), while the
/// runtime stays a multi-thread one (ros2-client's spawned tasks need that).
///
/// A plain function of the library, so that the node's future is compiled here once,
/// not again in the binary (each crate that polls a future compiles it anew).
pub fn run_agent_blocking(args: AgentArgs) -> anyhow::Result<()> {
    let runtime = ros::runtime(1)?;
    runtime.block_on(async {
        match tokio::spawn(run_agent(args)).await {
            Ok(result) => result,
            Err(e) => Err(anyhow::anyhow!("agent task failed: {e}")),
        }
    })
}

/// Runs the agent node until SIGINT/SIGTERM (Ok) or a fatal error.
pub async fn run_agent(args: AgentArgs) -> anyhow::Result<()> {
    let (scn, _seed) = load_scenario(&args.scenario, args.agents, args.seed)?;
    let me = scn.agent_index(&args.name).ok_or_else(|| {
        let names: Vec<&str> = scn.agents.iter().map(|a| a.name.as_str()).collect();
        crate::cli::bad(format!(
            "no agent {:?} in scenario {:?} (agents: {})",
            args.name,
            scn.name,
            names.join(", ")
        ))
    })?;
    let names: Vec<String> = scn.agents.iter().map(|a| a.name.clone()).collect();
    for n in &names {
        ros::topic_ros_name(n, MessageKind::Odom)?;
    }
    let settings = initial_settings(&scn, me, &args);
    settings
        .validate()
        .map_err(|e| crate::cli::bad(format!("bad option: {e}")))?;
    if !(args.exit_after_stale.is_finite() && args.exit_after_stale >= 0.0) {
        anyhow::bail!(
            "bad option: --exit-after-stale must be >= 0 s (0 = never), got {}",
            args.exit_after_stale
        );
    }
    let exit_after_stale =
        (args.exit_after_stale > 0.0).then(|| Duration::from_secs_f64(args.exit_after_stale));
    let mut core = AgentCore::new(scn.clone(), &args.name, args.mode, settings.clone())?;
    let grace = match args.discovery_grace {
        None => None,
        Some(g) if g.is_finite() && g >= 0.0 => Some(Duration::from_secs_f64(g)),
        Some(g) => {
            return Err(crate::cli::bad(format!(
                "--discovery-grace must be >= 0 s, got {g}"
            )));
        }
    };
    // Lockstep does not wait for the specs: the simulator's step timeout would turn the
    // wait into a missed step (a zero command the in-process run never sees), e.g. under
    // DDS Security, whose key exchange delays the spec topics past it; until a spec
    // arrives the agent uses the scenario's, which every process of a lockstep run shares.
    let wait_for_specs =
        args.mode == AgentMode::Realtime && args.neighbour_specs.use_topics(names.len());
    core.set_discovery(wait_for_specs, grace);

    let mut cfg = RosContextConfig::from_env_with_peers(args.discovery, args.peers.as_deref())?;
    if let Some(keystore) = &args.keystore {
        cfg.enclave = Some(ros::context::enclave_dir(keystore, &args.name)?);
    }
    let context = ros::make_context(&cfg, names.len() + 1)?;

    let (options, pending) = parameter_options(&settings);
    let mut node = context
        .new_node(ros::node_name(&args.name)?, options)
        .map_err(|e| anyhow::anyhow!("cannot create node {}: {e:?}", args.name))?;
    let spinner = ros::spawn_spinner(&mut node)?;

    let (tasks, mut rx) = subscribe_inputs(&mut node, &args, &names, me)?;

    let me_name = args.name.clone();
    let spec_pub: Publisher<AgentSpecMsg> =
        ros::create_publisher(&mut node, &me_name, MessageKind::Spec)?;
    // A double integrator commands accelerations on cmd_accel, a single integrator
    // velocities on cmd_vel (its dynamics is the scenario's: a parameter changes only
    // gamma).
    let own_accel = core.own_spec().dynamics.is_double();
    let cmd_topic = MessageKind::commands(own_accel).0.base_name();
    let cmd_pub = ros::CommandPublisher::create(&mut node, &me_name, own_accel, false)?;
    let risk_pub: Publisher<RiskStateMsg> =
        ros::create_publisher(&mut node, &me_name, MessageKind::Risk)?;
    let start_events = announce_settings(&mut node, &me_name, core.settings())?;

    let started = wall_time();
    // Each publication of the own spec carries a stamp of its own (the first: the start
    // time, which also tells a duplicate process which of the two came first), so that
    // a decision can name the version it used.
    let publish_spec = |core: &mut AgentCore, wall: Time| -> anyhow::Result<()> {
        let stamp = core.own_spec_stamp(wall.to_nanos());
        spec_pub
            .publish(convert::spec_msg(&me_name, stamp, core.own_spec()))
            .map_err(|e| anyhow::anyhow!("cannot publish spec: {e:?}"))
    };
    publish_spec(&mut core, started)?;
    let own_spec_gid = spec_pub.gid();
    ros2_client::rosout!(
        node,
        ros2_client::log::LogLevel::Info,
        "agent {} (index {}) up in {:?} mode, {} agents, allocation {}",
        me_name,
        me,
        args.mode,
        names.len(),
        core.settings().allocation
    );
    tracing::info!(agent = %me_name, index = me, mode = ?args.mode, "agent up");

    let mut rejects = RejectCounter::new(REJECT_WARN_PERIOD);
    let mut last_stale_report: Option<Instant> = None;
    let shutdown = shutdown_signal();
    tokio::pin!(shutdown);
    let mut answers: u64 = 0;
    // Lockstep: the writer of our own odometry (the simulator), and the answer held
    // until our command and risk writers have matched the readers of its participant
    // (`AnswerHold`).
    let mut simulator: Option<Gid> = None;
    let mut hold = AnswerHold::default();
    let outcome: anyhow::Result<()> = loop {
        let stale_every = Duration::from_secs_f64(core.settings().stale_timeout_s);
        let now = Instant::now();
        let mut tick = core
            .deadline()
            .unwrap_or(now + stale_every)
            .min(now + stale_every);
        if hold.is_holding() {
            tick = tick.min(now + ANSWER_HOLD_POLL);
        }
        tokio::select! {
            _ = &mut shutdown => break Ok(()),
            ev = rx.recv() => match ev {
                None => break Err(anyhow::anyhow!("all subscriptions closed")),
                Some(Event::Odom(j, msg, gid)) => match convert::odom_state(&msg) {
                    Ok(st) => {
                        if j == me {
                            simulator = Some(gid);
                        }
                        core.on_odom(j, st, Instant::now())
                    }
                    // Refused and counted; the agent keeps its last good sample of j
                    // (and stops when its own goes stale).
                    Err(e) => warn_rejected(&node, &mut rejects, &format!("/{}/odom", names[j]), &e),
                },
                Some(Event::Spec(j, msg, gid)) => {
                    if j == me {
                        if gid != own_spec_gid {
                            let theirs = msg.header.stamp.to_nanos();
                            let mine = started.to_nanos();
                            if theirs < mine || (theirs == mine && gid < own_spec_gid) {
                                break Err(anyhow::anyhow!(
                                    "another process already runs agent {me_name:?} (its spec was \
                                     published first); refusing to run a duplicate"
                                ));
                            }
                            tracing::warn!("a second process claims to be {me_name}; it started later and should exit");
                        }
                    } else if msg.name != names[j] {
                        tracing::warn!("spec on {}'s topic names {:?}; ignored", names[j], msg.name);
                    } else {
                        match convert::spec_from_msg(&msg) {
                            Ok(spec) => core.on_spec(j, spec, msg.header.stamp.to_nanos()),
                            Err(e) => warn_rejected(&node, &mut rejects, &format!("/{}/spec", names[j]), &e),
                        }
                    }
                }
                Some(Event::BadSample(e)) => tracing::warn!("undecodable sample: {e}"),
            },
            _ = tokio::time::sleep_until(tokio::time::Instant::from_std(tick)) => {}
        }
        let next = pending.lock().ok().and_then(|mut p| p.take());
        if let Some(next) = next {
            let gamma_changed = next.own_spec != core.settings().own_spec;
            match core.set_settings(next) {
                Ok(()) => {
                    tracing::info!(settings = ?core.settings(), "parameters changed");
                    if gamma_changed && let Err(e) = publish_spec(&mut core, wall_time()) {
                        break Err(e);
                    }
                }
                Err(e) => tracing::warn!("parameter change refused: {e:#}"),
            }
        }
        let now = Instant::now();
        let answer = hold
            .take()
            .or_else(|| core.try_answer(now).map(|a| (a, now)));
        let answer = match (answer, simulator) {
            (Some((ans, since)), Some(sim)) if args.mode == AgentMode::Lockstep => {
                hold.decide(ans, since, sim, now, || {
                    cmd_pub.has_matched_subscription_of(&node, sim)
                        && risk_pub.has_matched_subscription_of(&node, sim)
                })
            }
            (answer, _) => answer.map(|(ans, _)| ans),
        };
        if let Some(ans) = answer {
            // The command first: it is what the simulator waits for.
            if let Err(e) = cmd_pub.publish(ans.stamp_nanos, ans.decision.command) {
                tracing::warn!("cannot publish {cmd_topic}: {e}");
            }
            let risk = convert::risk_state(
                &me_name,
                ans.stamp_nanos,
                &ans.decision,
                &names,
                ans.solve_time_us,
            );
            if let Err(e) = risk_pub.publish(risk) {
                tracing::warn!("cannot publish risk: {e:?}");
            }
            answers += 1;
            last_stale_report = None;
        } else if !hold.is_holding() {
            if let Some(stamp) = core.stale_report_stamp(now)
                && last_stale_report.is_none_or(|t| now.duration_since(t) >= stale_every)
            {
                // Own odometry stale (realtime): stop, and say so.
                let stop = Decision::stop(Vec2::zeros(), core.settings().method().ok());
                let _ = risk_pub.publish(convert::risk_state(&me_name, stamp, &stop, &names, 0.0));
                let _ = cmd_pub.publish(stamp, Vec2::zeros());
                if last_stale_report.is_none() && answers > 0 {
                    tracing::warn!("own odometry stale: commanding zero");
                }
                last_stale_report = Some(now);
            }
            if let Some(limit) = exit_after_stale
                && core.own_silence(now).is_some_and(|q| q >= limit)
            {
                tracing::warn!(
                    agent = %me_name,
                    "no odometry for {:.1} s: the simulator is gone; exiting",
                    limit.as_secs_f64()
                );
                break Ok(());
            }
        }
    };
    tracing::info!(agent = %me_name, answers, "agent shutting down");
    ros::stop_tasks(tasks).await;
    // Endpoints before the node, the node before the participant.
    drop((cmd_pub, risk_pub, spec_pub, start_events));
    ros::close_node(node, spinner, context).await;
    outcome
}

/// How often a held answer looks again whether its writers have matched.
const ANSWER_HOLD_POLL: Duration = Duration::from_millis(2);

/// How long an answer is held at most; then it goes out regardless (with a warning),
/// and answers to that simulator are not held again.
pub const ANSWER_HOLD_MAX: Duration = Duration::from_secs(5);

/// A lockstep answer held until the agent's command and risk writers have matched the
/// readers of the simulator's participant. A volatile writer sends a reader it matches
/// later a GAP for what it wrote before: an answer published before the match would
/// never reach the simulator, which would wait out its step timeout and count a miss.
/// The simulator's own wait (its readers have discovered our writers, and our
/// odometry readers have acknowledged its writers) cannot see this side of the match.
#[derive(Default)]
struct AnswerHold {
    held: Option<(Answer, Instant)>,
    /// The simulator whose readers our writers are known to have matched (or for which
    /// a hold ran out): its answers go out at once.
    confirmed: Option<Gid>,
}

impl AnswerHold {
    fn is_holding(&self) -> bool {
        self.held.is_some()
    }

    fn take(&mut self) -> Option<(Answer, Instant)> {
        self.held.take()
    }

    /// The answer to publish now, if any: `ans` (ready since `since`) goes out when
    /// the writers have matched `sim`'s readers (`matched`, asked only until they have
    /// once), or when it has been held for [`ANSWER_HOLD_MAX`]; otherwise it is held.
    fn decide(
        &mut self,
        ans: Answer,
        since: Instant,
        sim: Gid,
        now: Instant,
        matched: impl FnOnce() -> bool,
    ) -> Option<Answer> {
        if self.confirmed == Some(sim) || matched() {
            self.confirmed = Some(sim);
            return Some(ans);
        }
        if now.duration_since(since) >= ANSWER_HOLD_MAX {
            tracing::warn!(
                "the command and risk writers have not matched the simulator's readers \
                 within {} s; answering regardless (the simulator may not receive it)",
                ANSWER_HOLD_MAX.as_secs_f64()
            );
            self.confirmed = Some(sim);
            return Some(ans);
        }
        self.held = Some((ans, since));
        None
    }
}

/// At most one warning per topic per this period about refused messages.
pub const REJECT_WARN_PERIOD: Duration = Duration::from_secs(5);

/// Counts a refused message and, at most once per [`REJECT_WARN_PERIOD`] per topic,
/// says so on `/rosout` and stderr.
fn warn_rejected(
    node: &ros2_client::Node,
    rejects: &mut RejectCounter,
    topic: &str,
    e: &InputError,
) {
    if let Some(line) = rejects.reject(topic, e, Instant::now()) {
        ros2_client::rosout!(*node, ros2_client::log::LogLevel::Warn, "{}", line);
        tracing::warn!("{line}");
    }
}
