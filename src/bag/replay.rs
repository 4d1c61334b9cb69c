//! Rebuilding a run from its bag alone: the per-step states and decisions, and from them
//! the same [`TrialSummary`] the live run computed.
//!
//! A step is the set of messages logged at one sim time: every agent's odometry (the
//! state) and, except on the final step, every agent's decision: the `RiskState` it
//! published for that stamp (command, nominal, risk, shares, status) as far as it was
//! received within the step. A live recording (the simulator node's) also holds, on the
//! simulator's own topics, the command it applied to each agent
//! (`/<agent>/cmd_vel_applied`, or `/<agent>/cmd_accel_applied` for a double integrator): the step's decision then carries that command, and an
//! agent whose `RiskState` did not arrive in time gets [`Decision::missing`], exactly as
//! the simulator scored it. Every `RiskState` as published, late ones included, is kept
//! in [`Trace::published`] for [`super::check`]. The scenario (goals, radii, dt,
//! thresholds) comes from the bag's `riskshare` metadata record, so no other file is
//! needed.

use super::BagError;
use super::convert;
use super::reader::{BagMessage, BagReader};
use super::writer::RunInfo;
use crate::metrics::{MetricsAccumulator, TrialSummary};
use crate::model::{AgentSpec, Decision, Vec2};
use crate::msgs::ParameterEvent;
use crate::runner::StepRecord;
use crate::scenario::Scenario;
use crate::world::{AgentState, stamp_nanos};
use std::path::{Path, PathBuf};

/// One recorded step.
#[derive(Clone, Debug, PartialEq)]
pub struct TraceStep {
    /// Step index (0 for the initial state).
    pub step: u64,
    /// Sim time (s): `step * dt`, as the live runner computes it.
    pub time_s: f64,
    /// The stamp (ns) of the step's messages.
    pub stamp_nanos: u64,
    /// Every agent's state, scenario order.
    pub states: Vec<AgentState>,
    /// The decisions recorded at this step, scenario order (empty on the final step;
    /// a live DDS run that lost a `RiskState` has fewer than one per agent).
    pub decisions: Vec<Decision>,
    /// Agent index of each entry of `decisions`.
    pub decided: Vec<usize>,
}

impl TraceStep {
    /// The runner's record of this step.
    pub fn record(&self) -> StepRecord<'_> {
        StepRecord {
            step: self.step,
            time_s: self.time_s,
            stamp_nanos: self.stamp_nanos,
            states: &self.states,
            decisions: &self.decisions,
        }
    }
}

/// A whole run read back from a bag.
#[derive(Clone, Debug)]
pub struct Trace {
    /// The bag.
    pub path: PathBuf,
    /// The run (scenario text, seed, controller).
    pub run: RunInfo,
    /// The trial's scenario, randomisation resolved.
    pub scenario: Scenario,
    /// The agents' names, scenario order.
    pub names: Vec<String>,
    /// The steps, in order.
    pub steps: Vec<TraceStep>,
    /// Why the bag ended early (a truncated file), if it did; `steps` holds what could
    /// be read.
    pub truncated: Option<String>,
    /// Every decision as its agent published it, in recording order.
    pub published: Vec<Published>,
    /// Every specification the agents published (live recordings), in recording order.
    pub specs: Vec<RecordedSpec>,
    /// Every `/parameter_events` message (live recordings): (log time ns, event).
    pub parameter_events: Vec<(u64, ParameterEvent)>,
    /// Whether this is a live recording (with the simulator's applied commands).
    pub live: bool,
}

/// One decision as its agent published it (its `RiskState`).
#[derive(Clone, Debug, PartialEq)]
pub struct Published {
    /// The agent's scenario index.
    pub agent: usize,
    /// The stamp of the observation it answers (ns).
    pub stamp_nanos: u64,
    /// When the recorder received it (ns, sim time).
    pub log_nanos: u64,
    /// The decision, with the agent's own command.
    pub decision: Decision,
}

/// One specification an agent published.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedSpec {
    /// The agent's scenario index.
    pub agent: usize,
    /// Its header stamp (ns), which names this version of the spec.
    pub stamp_nanos: u64,
    /// The specification.
    pub spec: AgentSpec,
}

/// A trial recovered from a bag: its summary, and whether the bag was complete.
#[derive(Clone, Debug, PartialEq)]
pub struct RecoveredTrial {
    /// The run.
    pub run: RunInfo,
    /// The metrics, recomputed from the bag.
    pub summary: TrialSummary,
    /// Why the bag ended early, if it did (the summary then covers what could be read).
    pub truncated: Option<String>,
}

impl Trace {
    /// Recomputes the trial's metrics exactly as the live run did.
    pub fn summary(&self) -> TrialSummary {
        let mut m = MetricsAccumulator::new(&self.scenario);
        for s in &self.steps {
            m.record(&s.record());
        }
        m.finish(self.run.seed)
    }

    /// The index of the step at or just before `time_s`.
    pub fn step_at(&self, time_s: f64) -> Option<&TraceStep> {
        self.steps
            .iter()
            .take_while(|s| s.time_s <= time_s + 1e-9)
            .last()
            .or(self.steps.first())
    }
}

#[derive(Default)]
struct Pending {
    stamp: u64,
    states: Vec<Option<AgentState>>,
    /// Per agent: its last `RiskState` for this stamp received within the step.
    decisions: Vec<Option<Decision>>,
    /// Per agent: the command the simulator applied (live recordings).
    applied: Vec<Option<Vec2>>,
}

/// Reads a riskshare bag into a [`Trace`]. A truncated bag gives the steps before the
/// cut (with `truncated` set); any other problem is an error.
pub fn read_trace(path: &Path) -> Result<Trace, BagError> {
    let mut reader = BagReader::open(path)?;
    let (run, names) = reader.run_info()?;
    let content = |what: String| BagError::Content {
        path: path.to_path_buf(),
        what,
    };
    let scenario = run
        .trial_scenario()
        .map_err(|e| content(format!("recorded scenario: {e}")))?;
    let scn_names: Vec<&str> = scenario.agents.iter().map(|a| a.name.as_str()).collect();
    if scn_names != names {
        return Err(content(format!(
            "bag agents {names:?} differ from the recorded scenario's {scn_names:?}"
        )));
    }
    let n = names.len();
    let index_of = |name: &str| names.iter().position(|m| m == name);
    let mut steps: Vec<TraceStep> = Vec::new();
    let mut pending: Option<Pending> = None;
    let mut truncated = None;
    let mut published = Vec::new();
    let mut specs = Vec::new();
    let mut parameter_events = Vec::new();
    let mut live = false;
    let dt = scenario.dt;
    let close = |p: Pending, steps: &mut Vec<TraceStep>| -> Result<(), BagError> {
        let step = steps.len() as u64;
        let states: Option<Vec<AgentState>> = p.states.into_iter().collect();
        let Some(states) = states else {
            return Err(BagError::Content {
                path: path.to_path_buf(),
                what: format!("step at {} ns lacks some agent's odometry", p.stamp),
            });
        };
        if stamp_nanos(step, dt) != p.stamp {
            return Err(BagError::Content {
                path: path.to_path_buf(),
                what: format!(
                    "step {step} is stamped {} ns, expected {} ns (dt {dt} s): \
                     steps missing from the bag",
                    p.stamp,
                    stamp_nanos(step, dt)
                ),
            });
        }
        let mut decided = Vec::new();
        let mut decisions = Vec::new();
        let live_step = p.applied.iter().any(Option::is_some);
        for (k, (d, applied)) in p.decisions.into_iter().zip(p.applied).enumerate() {
            let d = match (live_step, applied) {
                (false, _) => d,
                (true, Some(u)) => Some(match d {
                    Some(d) => Decision { command: u, ..d },
                    None => Decision::missing(u),
                }),
                (true, None) => {
                    return Err(BagError::Content {
                        path: path.to_path_buf(),
                        what: format!(
                            "step at {} ns has applied commands for some agents but not for \
                             agent {k}",
                            p.stamp
                        ),
                    });
                }
            };
            if let Some(d) = d {
                decided.push(k);
                decisions.push(d);
            }
        }
        steps.push(TraceStep {
            step,
            time_s: step as f64 * dt,
            stamp_nanos: p.stamp,
            states,
            decisions,
            decided,
        });
        Ok(())
    };
    loop {
        let rec = match reader.next() {
            None => break,
            Some(Ok(rec)) => rec,
            Some(Err(e @ BagError::Truncated { .. })) => {
                truncated = Some(e.to_string());
                break;
            }
            Some(Err(e)) => return Err(e),
        };
        let agent_of = |name: &str| {
            index_of(name).ok_or_else(|| content(format!("{}: unknown agent {name:?}", rec.topic)))
        };
        // One short-lived value per record: boxing the large variant would allocate
        // once per decision read.
        #[allow(clippy::large_enum_variant)]
        enum Item {
            State(AgentState),
            Decision(Decision),
            Applied(Vec2),
        }
        let (k, item) = match &rec.message {
            BagMessage::Odometry(m) => {
                let (position, velocity) = convert::odometry_state(m);
                (
                    agent_of(&m.child_frame_id)?,
                    Item::State(AgentState { position, velocity }),
                )
            }
            BagMessage::RiskState(m) => {
                let d = convert::decision_from_risk_state(m, index_of).map_err(content)?;
                let agent = agent_of(&m.name)?;
                let stamp = m.header.stamp.to_nanos();
                published.push(Published {
                    agent,
                    stamp_nanos: stamp,
                    log_nanos: rec.log_time,
                    decision: d.clone(),
                });
                if stamp != rec.log_time {
                    // A late answer (realtime): recorded, but not this step's decision.
                    continue;
                }
                (agent, Item::Decision(d))
            }
            BagMessage::TwistStamped(m) if rec.topic.ends_with("/cmd_vel_applied") => {
                live = true;
                let name = rec
                    .topic
                    .strip_prefix('/')
                    .and_then(|t| t.strip_suffix("/cmd_vel_applied"))
                    .unwrap_or_default();
                (agent_of(name)?, Item::Applied(convert::command_velocity(m)))
            }
            BagMessage::AccelStamped(m) if rec.topic.ends_with("/cmd_accel_applied") => {
                live = true;
                let name = rec
                    .topic
                    .strip_prefix('/')
                    .and_then(|t| t.strip_suffix("/cmd_accel_applied"))
                    .unwrap_or_default();
                (
                    agent_of(name)?,
                    Item::Applied(convert::command_acceleration(m)),
                )
            }
            BagMessage::AgentSpec(m) => {
                let agent = agent_of(&m.name)?;
                let spec = crate::validate::agent_spec(m)
                    .map_err(|e| content(format!("{}: {e}", rec.topic)))?;
                specs.push(RecordedSpec {
                    agent,
                    stamp_nanos: m.header.stamp.to_nanos(),
                    spec,
                });
                continue;
            }
            BagMessage::ParameterEvent(m) => {
                parameter_events.push((rec.log_time, (**m).clone()));
                continue;
            }
            _ => continue,
        };
        if let Some(p) = pending.take_if(|p| p.stamp != rec.log_time) {
            if rec.log_time < p.stamp {
                return Err(content(format!(
                    "{} at {} ns is older than the step at {} ns",
                    rec.topic, rec.log_time, p.stamp
                )));
            }
            close(p, &mut steps)?;
        }
        let p = pending.get_or_insert_with(|| Pending {
            stamp: rec.log_time,
            states: vec![None; n],
            decisions: vec![None; n],
            applied: vec![None; n],
        });
        match item {
            Item::State(s) => p.states[k] = Some(s),
            Item::Decision(d) => p.decisions[k] = Some(d),
            Item::Applied(u) => p.applied[k] = Some(u),
        }
    }
    if let Some(p) = pending {
        let complete = p.states.iter().all(Option::is_some);
        if complete {
            close(p, &mut steps)?;
        } else if truncated.is_none() {
            return Err(content(format!(
                "last step at {} ns lacks some agent's odometry",
                p.stamp
            )));
        }
    }
    Ok(Trace {
        path: path.to_path_buf(),
        run,
        scenario,
        names,
        steps,
        truncated,
        published,
        specs,
        parameter_events,
        live,
    })
}

/// Reads a bag and recomputes its trial's summary (see [`read_trace`]).
pub fn trial_from_bag(path: &Path) -> Result<RecoveredTrial, BagError> {
    let trace = read_trace(path)?;
    Ok(RecoveredTrial {
        summary: trace.summary(),
        run: trace.run,
        truncated: trace.truncated,
    })
}
