//! The simulator node: DDS endpoints around [`super::core::SimCore`].

use super::core::{Event, SimCore, SimSink};
use super::settings::{SimArgs, SimMode, wait_set};
use crate::bag::BagWriter;
use crate::cli::bad;
use crate::episode::Episode;
use crate::markers::{MarkerScene, record_views};
use crate::metrics::RunSummary;
use crate::model::{Decision, Vec2};
use crate::msgs::{
    AccelStamped, AgentSpecMsg, Clock, DiagnosticArray, MarkerArray, Odometry, ParameterEvent,
    RiskStateMsg, Time, TwistStamped,
};
use crate::ros::agent::{load_scenario, shutdown_signal};
use crate::ros::convert;
use crate::ros::{self, DdsKind, MessageKind, RosContextConfig};
use crate::runner::ControllerKind;
use crate::world::World;
use anyhow::{Context as _, bail};
use ros2_client::{Gid, Node, NodeOptions, Publisher};
use std::collections::BTreeMap;
use std::io::Write;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

// Field order is drop order: endpoints, then the node, then the participant.
struct Dds {
    odom: Vec<Publisher<Odometry>>,
    clock: Publisher<Clock>,
    applied: Vec<ros::CommandPublisher>,
    diagnostics: Publisher<DiagnosticArray>,
    /// `/riskshare/markers`, unless `--markers off`.
    markers: Option<Publisher<MarkerArray>>,
    node: Node,
    context: ros2_client::Context,
}

struct Sim {
    core: SimCore,
    rx: mpsc::UnboundedReceiver<Event>,
    dds: Dds,
}

impl Sim {
    /// Receives events until `deadline` or until `done(self)` holds; `false` if the
    /// deadline came first. `done` is checked after every batch of events and, when
    /// `poll` is given, at least that often without any (a condition on DDS matching,
    /// which changes without an event reaching us), and once more at the deadline.
    async fn pump_until(
        &mut self,
        deadline: Instant,
        poll: Option<Duration>,
        done: impl Fn(&Sim) -> bool,
    ) -> anyhow::Result<bool> {
        loop {
            if done(self) {
                return Ok(true);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(false);
            }
            let wake = poll.map_or(deadline, |p| deadline.min(now + p));
            match tokio::time::timeout(wake - now, self.rx.recv()).await {
                Ok(Some(ev)) => self.core.handle(ev),
                Ok(None) => bail!("all subscriptions closed"),
                // Checked again at the top of the loop (the deadline included).
                Err(_) => continue,
            }
            while let Ok(ev) = self.rx.try_recv() {
                self.core.handle(ev);
            }
        }
    }

    fn publish_state(&self, world: &World) -> anyhow::Result<()> {
        let stamp = world.stamp_nanos();
        for (j, s) in world.states().iter().enumerate() {
            self.dds.odom[j]
                .publish(convert::odometry(
                    &self.core.names[j],
                    stamp,
                    s.position,
                    s.velocity,
                ))
                .map_err(|e| {
                    anyhow::anyhow!("cannot publish odometry of {}: {e:?}", self.core.names[j])
                })?;
        }
        // `/clock` after the odometry: no agent needs it to answer, so it must not
        // delay the samples they wait for.
        self.dds
            .clock
            .publish(Clock {
                clock: Time::from_nanos(stamp),
            })
            .map_err(|e| anyhow::anyhow!("cannot publish /clock: {e:?}"))?;
        Ok(())
    }

    /// Publishes the simulator's own view of step `k` (applied commands, diagnostics);
    /// a failure is logged, never fatal: nobody needs these to carry on.
    fn publish_view(&self, k: u64, commands: &[Vec2], diagnostics: &DiagnosticArray) {
        for (j, p) in self.dds.applied.iter().enumerate() {
            if let Err(e) = p.publish(k, commands[j]) {
                tracing::warn!(
                    "cannot publish the applied command of {}: {e}",
                    self.core.names[j]
                );
            }
        }
        if let Err(e) = self.dds.diagnostics.publish(diagnostics.clone()) {
            tracing::warn!("cannot publish /diagnostics: {e:?}");
        }
    }

    /// Publishes a step's markers; a failure is logged, never fatal.
    fn publish_markers(&self, markers: &MarkerArray) {
        if let Some(p) = &self.dds.markers
            && let Err(e) = p.publish(markers.clone())
        {
            tracing::warn!("cannot publish /riskshare/markers: {e:?}");
        }
    }
}

use crate::ros::rustdds::DISCOVERY_POLL;

/// The simulator's participant, node and endpoints: odometry, `/clock` and its own view
/// out; every agent's `cmd_vel` (`cmd_accel` for the double integrators, `accel[j]`),
/// `risk` and `spec`, and every node's `/parameter_events`, in (forwarded as
/// [`Event`]s).
async fn open_dds(
    args: &SimArgs,
    names: &[String],
    accel: &[bool],
) -> anyhow::Result<(
    Dds,
    tokio::task::JoinHandle<()>,
    mpsc::UnboundedReceiver<Event>,
    Vec<tokio::task::JoinHandle<()>>,
)> {
    let mut cfg = RosContextConfig::from_env_with_peers(args.discovery, args.peers.as_deref())?;
    // Realtime only: its odometry is best effort, and one multicast datagram per sample
    // takes the N² unicast copies off the step's critical path. Lockstep keeps
    // reliable unicast: with many agents, a shared multicast socket per participant
    // overflows at lockstep rates and every loss then waits for a repair.
    cfg.multicast_fan_out = args.mode == SimMode::Realtime;
    if let Some(keystore) = &args.keystore {
        cfg.enclave = Some(ros::context::enclave_dir(keystore, "riskshare_sim")?);
    }
    let context = ros::make_context(&cfg, names.len() + 1)?;
    let mut node = context
        .new_node(
            ros::node_name("riskshare_sim")?,
            NodeOptions::new()
                .enable_rosout(true)
                .start_parameter_services(true),
        )
        .map_err(|e| anyhow::anyhow!("cannot create node riskshare_sim: {e:?}"))?;
    let spinner = ros::spawn_spinner(&mut node)?;

    // The agents' answers: reliable in lockstep (every one is waited for). In realtime
    // a command is held until the next one, so a lost one is superseded a period
    // later; a best-effort reader (compatible with the agents' reliable writers) spares
    // each agent's answer an ACKNACK round on the step's critical path. Risk records
    // that did not arrive are counted (`SimStats::missing_risk`).
    let answer_qos = |kind: MessageKind| match args.mode {
        SimMode::Lockstep => kind.dds_qos(),
        SimMode::Realtime => kind.dds_qos().reliability_best_effort(),
    };
    // `/clock` before the odometry: a participant processes our endpoints' announcements
    // in order (ours reach it in order, vendor/README.md's fifth RustDDS change), so a
    // subscriber whose odometry readers have matched our writers (what the discovery
    // wait checks) has matched this best-effort writer too, though nothing can confirm
    // that of a best-effort reader itself.
    let clock = ros::create_publisher::<Clock>(&mut node, "", MessageKind::Clock)?;
    let (tx, rx) = mpsc::unbounded_channel::<Event>();
    let mut tasks = Vec::new();
    let mut odom = Vec::with_capacity(names.len());
    for (j, n) in names.iter().enumerate() {
        odom.push(ros::create_publisher::<Odometry>(
            &mut node,
            n,
            MessageKind::Odom,
        )?);
        if accel[j] {
            let sub = ros::subscribe::<AccelStamped>(
                &mut node,
                n,
                MessageKind::CmdAccel,
                answer_qos(MessageKind::CmdAccel),
            )?;
            tasks.push(ros::forward(
                sub,
                tx.clone(),
                move |m, _| Event::Accel(j, m, Instant::now()),
                Event::Bad,
            ));
        } else {
            let sub = ros::subscribe::<TwistStamped>(
                &mut node,
                n,
                MessageKind::CmdVel,
                answer_qos(MessageKind::CmdVel),
            )?;
            tasks.push(ros::forward(
                sub,
                tx.clone(),
                move |m, _| Event::Cmd(j, m, Instant::now()),
                Event::Bad,
            ));
        }
        let sub = ros::subscribe::<RiskStateMsg>(
            &mut node,
            n,
            MessageKind::Risk,
            answer_qos(MessageKind::Risk),
        )?;
        tasks.push(ros::forward(
            sub,
            tx.clone(),
            move |m, _| Event::Risk(j, Box::new(m)),
            Event::Bad,
        ));
        let sub = ros::subscribe::<AgentSpecMsg>(
            &mut node,
            n,
            MessageKind::Spec,
            MessageKind::Spec.dds_qos(),
        )?;
        tasks.push(ros::forward(
            sub,
            tx.clone(),
            move |m, info| Event::Spec(j, m, info.publisher_gid()),
            Event::Bad,
        ));
    }
    // Every node's parameter events, for the bag: the agents' start-up events (their
    // effective settings) through a transient-local reader, which gets them however
    // late this reader matched, and the changes through a volatile one.
    for durable in [false, true] {
        let qos = if durable {
            MessageKind::ParameterEvents
                .dds_qos()
                .durability(ros2_client::qos::Durability::TransientLocal)
        } else {
            MessageKind::ParameterEvents.dds_qos()
        };
        let sub =
            ros::subscribe::<ParameterEvent>(&mut node, "", MessageKind::ParameterEvents, qos)?;
        tasks.push(ros::forward(
            sub,
            tx.clone(),
            move |m, _| Event::Param(Box::new(m), durable),
            Event::Bad,
        ));
    }
    drop(tx);
    let applied_pubs = names
        .iter()
        .zip(accel)
        .map(|(n, &a)| ros::CommandPublisher::create(&mut node, n, a, true))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let diagnostics_pub =
        ros::create_publisher::<DiagnosticArray>(&mut node, "", MessageKind::Diagnostics)?;
    let markers_pub = if args.markers.is_on() {
        Some(ros::create_publisher::<MarkerArray>(
            &mut node,
            "",
            MessageKind::Markers,
        )?)
    } else {
        None
    };

    let dds = Dds {
        node,
        context,
        odom,
        clock,
        applied: applied_pubs,
        diagnostics: diagnostics_pub,
        markers: markers_pub,
    };
    Ok((dds, spinner, rx, tasks))
}

impl Sim {
    /// Why discovery did not complete for the agents `waited` within `timeout_s`: who
    /// published no spec, or whose readers and writers were not matched. `extra` is
    /// `--wait-subscribers`: the subscribers beyond the agents each odometry topic needed.
    fn discovery_failure(&self, waited: &[usize], extra: usize, timeout_s: f64) -> anyhow::Error {
        let n_wait = waited.len();
        let need = n_wait + extra;
        let missing: Vec<&str> = waited
            .iter()
            .filter(|&&j| !self.core.discovered(j))
            .map(|&j| self.core.names[j].as_str())
            .collect();
        if missing.is_empty() {
            // Per odometry topic: (readers we matched, of them known to have matched us).
            let counts: Vec<(usize, usize)> = self
                .dds
                .odom
                .iter()
                .map(|p| {
                    (
                        p.get_subscription_count(&self.dds.node),
                        p.confirmed_subscription_count(),
                    )
                })
                .collect();
            let lagging: Vec<String> = counts
                .iter()
                .zip(&self.core.names)
                .filter(|((_, confirmed), _)| *confirmed < need)
                .map(|((matched, confirmed), n)| format!("{n} {confirmed}/{matched}"))
                .collect();
            let writers_missing: Vec<String> = waited
                .iter()
                .flat_map(|&j| {
                    [
                        (j, MessageKind::commands(self.core.is_accel(j)).0),
                        (j, MessageKind::Risk),
                    ]
                })
                .filter(|&(j, kind)| {
                    self.dds
                        .node
                        .publisher_count(&ros::topic_name(&self.core.names[j], kind))
                        == 0
                })
                .map(|(j, kind)| ros::topic_name(&self.core.names[j], kind))
                .collect();
            return anyhow::anyhow!(
                "every agent published its spec, but discovery did not complete within {} s: \
                     odometry readers that have matched our writers too, per topic min {}, max \
                     {}, needed {need} ({n_wait} agents + {extra} --wait-subscribers; lagging, \
                     as confirmed/matched: {}); agent writers not discovered: {}",
                timeout_s,
                counts.iter().map(|c| c.1).min().unwrap_or(0),
                counts.iter().map(|c| c.1).max().unwrap_or(0),
                if lagging.is_empty() {
                    "none".to_string()
                } else {
                    lagging.join(", ")
                },
                if writers_missing.is_empty() {
                    "none".to_string()
                } else {
                    writers_missing.join(", ")
                }
            );
        }
        anyhow::anyhow!(
            "agents not discovered within {} s (no spec received): {}",
            timeout_s,
            missing.join(", ")
        )
    }
}

/// [`run_sim`] on a runtime of its own (two worker threads), until it ends: what
/// `riskshare-sim` runs. A plain function of the library, so that the simulator's future
/// is compiled here once, not again in the binary (each crate that polls a future
/// compiles it anew).
pub fn run_sim_blocking(args: SimArgs, bag: Option<BagWriter>) -> anyhow::Result<RunSummary> {
    let runtime = ros::runtime(2)?;
    runtime.block_on(run_sim(args, bag))
}

/// Runs the simulator. `bag` (a live recording, [`crate::bag::BagOptions::live`])
/// receives every step: the simulator's own odometry, `/clock`, applied commands and
/// diagnostics, and every message the agents published as it arrived; it is finished
/// at the end, also on SIGINT/SIGTERM. Returns the summary that was printed.
pub async fn run_sim(args: SimArgs, mut bag: Option<BagWriter>) -> anyhow::Result<RunSummary> {
    let (mut scn, seed) = load_scenario(&args.scenario, args.agents, args.seed)?;
    if let Some(m) = args.max_steps {
        scn.max_steps = m;
    }
    let names: Vec<String> = scn.agents.iter().map(|a| a.name.clone()).collect();
    for n in &names {
        ros::topic_ros_name(n, MessageKind::Odom)?;
    }
    let waited = wait_set(&scn, &args.wait_agents).map_err(|e| bad(format!("{e:#}")))?;
    if args.mode == SimMode::Lockstep && waited.len() != names.len() {
        return Err(bad(
            "lockstep needs every agent: --wait-agents must be `all`",
        ));
    }
    let rate = args.rate.unwrap_or(1.0 / scn.dt);
    args.check_timing(rate)?;
    let mut dump = match &args.dump_states {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("cannot create {}", p.display()))?,
        )),
        None => None,
    };

    let specs: Vec<crate::model::AgentSpec> = scn.agents.iter().map(|a| a.spec.clone()).collect();
    let accel: Vec<bool> = specs.iter().map(|s| s.dynamics.is_double()).collect();
    let (dds, spinner, rx, tasks) = open_dds(&args, &names, &accel).await?;
    let mut sim = Sim {
        core: SimCore::new(names.clone(), &specs, scn.dt, bag.is_some()),
        rx,
        dds,
    };

    let shutdown = shutdown_signal();
    tokio::pin!(shutdown);

    // Discovery: every waited-for agent's spec, and its odometry readers matched with
    // our writers (else step 0 could be published before anyone listens), and as many
    // other subscribers on every odometry topic as `--wait-subscribers` asks for. A
    // reader counts once it has matched our writer too (`confirmed_subscription_count`:
    // a reliable reader once it has acknowledged): our side matching a reader means
    // only that its announcement reached us, and one whose participant has not yet
    // processed ours drops what we publish (rclpy lost whole lockstep runs of some
    // odometry topics that way, a run lasting half a second).
    let n_wait = waited.len();
    let need_readers = n_wait + args.wait_subscribers;
    let deadline = Instant::now() + Duration::from_secs_f64(args.discovery_timeout);
    tracing::info!(
        agents = names.len(),
        waiting_for = n_wait,
        "waiting for agents"
    );
    let discovered = tokio::select! {
        r = sim.pump_until(deadline, Some(DISCOVERY_POLL), |s| {
            waited.iter().all(|&j| s.core.discovered(j))
                && s.dds.odom.iter().all(|p| p.confirmed_subscription_count() >= need_readers)
                && waited.iter().all(|&j| {
                    s.dds.node.publisher_count(&ros::topic_name(&s.core.names[j], MessageKind::commands(s.core.is_accel(j)).0)) >= 1
                        && s.dds.node.publisher_count(&ros::topic_name(&s.core.names[j], MessageKind::Risk)) >= 1
                })
        }) => r?,
        _ = &mut shutdown => {
            tracing::warn!("interrupted while waiting for agents");
            return Ok(RunSummary { scenario: scn.name.clone(), controller: ControllerKind::from(args.controller).name().into(), trials: vec![] });
        }
    };
    if !discovered {
        return Err(sim.discovery_failure(&waited, args.wait_subscribers, args.discovery_timeout));
    }
    tracing::info!("all agents discovered; starting");

    let mut episode = Episode::new(&scn, seed);
    // The scene of each step (the same module as the in-process bags' markers), drawn
    // from the states the step publishes and the decisions it applies.
    let scene = args.markers.is_on().then(|| {
        MarkerScene::for_mission(
            &scn,
            names.clone(),
            ControllerKind::from(args.controller).params(&scn),
        )
    });
    let mut markers = MarkerArray::default();
    let mut interrupted = false;
    let step_timeout = Duration::from_secs_f64(args.step_timeout);
    let period = Duration::from_secs_f64(1.0 / rate);
    let limits = super::core::CommandLimits {
        timeout: Duration::from_secs_f64(args.cmd_timeout),
        max_age_steps: args.max_command_age,
    };
    let t_start = Instant::now();
    let mut next_tick = t_start;
    let mut last_pub: Option<Instant> = None;
    let mut max_step_interval = Duration::ZERO;
    // The step whose publication ended the longest interval.
    let mut slowest_step = None;
    while !episode.is_over() {
        let k = episode.world().stamp_nanos();
        // Each command is clamped into the box of the step it answers (a double
        // integrator's depends on its velocity), the box the agent's own decision used.
        sim.core.set_boxes(&episode.observe());
        sim.core.begin_step(k);
        sim.publish_state(episode.world())?;
        let t_pub = Instant::now();
        if let Some(prev) = last_pub
            && t_pub - prev > max_step_interval
        {
            max_step_interval = t_pub - prev;
            slowest_step = Some(episode.world().step_index());
        }
        last_pub = Some(t_pub);
        let applied = match args.mode {
            SimMode::Lockstep => {
                let live = sim.core.live();
                let got = tokio::select! {
                    r = sim.pump_until(t_pub + step_timeout, None, |s| s.core.answered_all(&live, k)) => Some(r?),
                    _ = &mut shutdown => None,
                };
                if got.is_none() {
                    interrupted = true;
                    break;
                }
                sim.core.apply_lockstep(k, t_pub)
            }
            SimMode::Realtime => {
                next_tick += period;
                let tick = next_tick;
                let got = tokio::select! {
                    r = sim.pump_until(tick, None, |_| false) => Some(r?),
                    _ = &mut shutdown => None,
                };
                if got.is_none() {
                    interrupted = true;
                    break;
                }
                sim.core.apply_realtime(k, t_pub, Instant::now(), limits)
            }
        };
        let commands = applied.commands;
        let answered = applied.answered;
        let decisions: Vec<Decision> = (0..names.len())
            .map(|j| sim.core.decision(j, k, commands[j]))
            .collect();
        let diagnostics = sim.core.diagnostics(k, &commands, &answered);
        sim.publish_view(k, &commands, &diagnostics);
        if let Some(scene) = &scene {
            let views = record_views(episode.world().states(), &decisions);
            scene.build_into(k, &views, &mut markers);
            sim.publish_markers(&markers);
        }
        let mut sink = SimSink {
            sim: &mut sim.core,
            bag: bag.as_mut(),
            dump: dump.as_mut(),
            commands: &commands,
            diagnostics: &diagnostics,
            markers: scene.as_ref().map(|_| &markers),
        };
        episode.apply(&decisions, &commands, &mut sink)?;
    }
    let steps = episode.world().step_index();
    let trial = if interrupted {
        episode.abandon()
    } else {
        if let Some(scene) = &scene {
            let world = episode.world();
            scene.build_into(
                world.stamp_nanos(),
                &record_views(world.states(), &[]),
                &mut markers,
            );
            sim.publish_markers(&markers);
        }
        let mut sink = SimSink {
            sim: &mut sim.core,
            bag: bag.as_mut(),
            dump: dump.as_mut(),
            commands: &[],
            diagnostics: &DiagnosticArray::default(),
            markers: scene.as_ref().map(|_| &markers),
        };
        episode.finish(&mut sink)?
    };
    let wall_s = t_start.elapsed().as_secs_f64();
    if let Some(mut d) = dump.take() {
        d.flush()?;
    }
    if let Some(mut b) = bag.take() {
        b.finish()
            .map_err(|e| anyhow::anyhow!("cannot finish the bag: {e}"))?;
    }
    let mut stats = sim
        .core
        .stats(&format!("{:?}", args.mode).to_lowercase(), steps, wall_s);
    stats.max_step_interval_ms = max_step_interval.as_secs_f64() * 1e3;
    stats.max_step_interval_step = slowest_step;
    stats.interrupted = interrupted;
    tracing::info!(
        steps,
        wall_s,
        steps_per_s = stats.steps_per_s,
        misses = stats.misses,
        p50_us = stats.latency_us.p50,
        p99_us = stats.latency_us.p99,
        "run finished"
    );
    if let Some(p) = &args.stats {
        std::fs::write(p, serde_json::to_string_pretty(&stats)?)
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    if let Some(p) = &args.graph_dump {
        let graph = subscriptions_by_agent(&sim);
        std::fs::write(p, serde_json::to_string_pretty(&graph)?)
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    let summary = RunSummary {
        scenario: scn.name.clone(),
        controller: ControllerKind::from(args.controller).name().into(),
        trials: vec![trial],
    };
    ros::stop_tasks(tasks).await;
    let Dds {
        odom,
        clock,
        applied,
        diagnostics,
        markers,
        node,
        context,
    } = sim.dds;
    drop((odom, clock, applied, diagnostics, markers));
    ros::close_node(node, spinner, context).await;
    Ok(summary)
}

/// Per agent: the (topic, type) of every reader discovered in the DDS participant that
/// published that agent's `spec`, i.e. what the agent's process subscribes to.
fn subscriptions_by_agent(sim: &Sim) -> BTreeMap<String, Vec<(String, String)>> {
    let readers = sim.dds.node_context_readers();
    let mut out = BTreeMap::new();
    for (j, link) in sim.core.links.iter().enumerate() {
        let Some(gid) = link.spec_gid else { continue };
        let prefix = &gid.as_bytes()[..12];
        let mut topics: Vec<(String, String)> = readers
            .iter()
            .filter(|(g, _, _)| &g.as_bytes()[..12] == prefix)
            .map(|(_, t, ty)| (t.clone(), ty.clone()))
            .collect();
        topics.sort();
        topics.dedup();
        out.insert(sim.core.names[j].clone(), topics);
    }
    out
}

impl Dds {
    /// Every discovered remote reader: (its GID, DDS topic name, DDS type name).
    fn node_context_readers(&self) -> Vec<(Gid, String, String)> {
        self.context
            .domain_participant()
            .discovered_readers()
            .iter()
            .map(|r| {
                (
                    Gid::from(r.reader_proxy.remote_reader_guid),
                    r.subscription_topic_data.topic_name().clone(),
                    r.subscription_topic_data.type_name().clone(),
                )
            })
            .collect()
    }
}
