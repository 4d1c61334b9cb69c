//! Rebuilding a run from its bag alone: the per-step states and decisions, and from them
//! the same [`TrialSummary`] the live run computed.
//!
//! A step is the set of messages stamped with one sim time: every agent's odometry (the
//! state) and, except on the final step, every agent's `RiskState` (the decision:
//! command, nominal, risk, shares, status). The scenario (goals, radii, dt, thresholds)
//! comes from the bag's `riskshare` metadata record, so no other file is needed.

use super::BagError;
use super::convert;
use super::reader::{BagMessage, BagReader};
use super::writer::RunInfo;
use crate::metrics::{MetricsAccumulator, TrialSummary};
use crate::model::Decision;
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
    decisions: Vec<Option<Decision>>,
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
        for (k, d) in p.decisions.into_iter().enumerate() {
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
        let (k, state, decision) = match &rec.message {
            BagMessage::Odometry(m) => {
                let (position, velocity) = convert::odometry_state(m);
                (
                    agent_of(&m.child_frame_id)?,
                    Some(AgentState { position, velocity }),
                    None,
                )
            }
            BagMessage::RiskState(m) => {
                let d = convert::decision_from_risk_state(m, index_of).map_err(content)?;
                (agent_of(&m.name)?, None, Some(d))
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
        });
        if let Some(s) = state {
            p.states[k] = Some(s);
        }
        if let Some(d) = decision {
            p.decisions[k] = Some(d);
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
