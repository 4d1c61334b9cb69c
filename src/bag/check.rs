//! Recomputing every recorded decision of a bag from the bag alone: the state recorded at
//! the decision's stamp (every agent's odometry), the specifications of the bag's
//! scenario, and the method and nominal velocity the decision's own `RiskState` names.
//!
//! A decision is *consistent* when the recomputation gives it back exactly: the same
//! command (bit for bit), status, risk and shares. That holds for every decision of an
//! in-process run without message loss and of a lockstep DDS run, whatever the method's
//! settings, because each `RiskState` carries its rule, gate, split, relaxation, alpha,
//! c and sensing range. A realtime run or a run with message loss decides from samples
//! older than the recorded state, and a parameter change of `gamma` is not in the
//! scenario: such decisions are counted as inconsistent, which says exactly that the bag
//! does not hold their inputs. Decisions without a method (ORCA, or a `RiskState` that
//! never arrived) cannot be recomputed and are counted apart.

use super::replay::Trace;
use crate::controller::{self, Solver, Workspace};
use crate::model::{Decision, Vec2};
use crate::world::observe;

/// What recomputing a bag's decisions found.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DecisionCheck {
    /// Decisions recomputed.
    pub checked: u64,
    /// Of those, the ones given back exactly.
    pub consistent: u64,
    /// Decisions that name no method (ORCA, a lost record) or are stale: not recomputed.
    pub not_recomputable: u64,
    /// The first inconsistent decision: (step, agent, what differed).
    pub first_mismatch: Option<(u64, usize, String)>,
}

impl DecisionCheck {
    /// `consistent N of M` (and the rest), for reports.
    pub fn summary(&self) -> String {
        let mut s = format!(
            "decisions consistent: {} of {}",
            self.consistent, self.checked
        );
        if self.not_recomputable > 0 {
            s.push_str(&format!(
                " ({} without a method or stale, not recomputed)",
                self.not_recomputable
            ));
        }
        if let Some((step, agent, why)) = &self.first_mismatch {
            s.push_str(&format!(
                "; first mismatch at step {step}, agent {agent}: {why}"
            ));
        }
        s
    }

    fn note(&mut self, step: u64, agent: usize, recorded: &Decision, again: &Decision) {
        self.checked += 1;
        match difference(recorded, again) {
            None => self.consistent += 1,
            Some(why) => {
                self.first_mismatch.get_or_insert((step, agent, why));
            }
        }
    }
}

/// What differs between a recorded decision and its recomputation, if anything. Shares
/// and risks are compared exactly, like the command: the recomputation runs the same
/// code on the same numbers.
fn difference(recorded: &Decision, again: &Decision) -> Option<String> {
    let bits = |v: Vec2| (v.x.to_bits(), v.y.to_bits());
    if bits(recorded.command) != bits(again.command) {
        return Some(format!(
            "command ({}, {}) recomputed as ({}, {})",
            recorded.command.x, recorded.command.y, again.command.x, again.command.y
        ));
    }
    if recorded.status != again.status {
        return Some(format!(
            "status {:?} recomputed as {:?}",
            recorded.status, again.status
        ));
    }
    if recorded.risk.to_bits() != again.risk.to_bits() {
        return Some(format!(
            "risk {} recomputed as {}",
            recorded.risk, again.risk
        ));
    }
    if recorded.neighbours != again.neighbours {
        return Some("neighbours or shares differ".into());
    }
    None
}

/// Recomputes every decision of `trace` (see the module docs).
pub fn check_decisions(trace: &Trace) -> DecisionCheck {
    let mut out = DecisionCheck::default();
    let scn = &trace.scenario;
    let mut ws = Workspace::default();
    let centralized = trace.run.controller == "centralized";
    for step in &trace.steps {
        if step.decisions.is_empty() || step.states.len() != scn.agents.len() {
            continue;
        }
        let obs = observe(&step.states, &scn.agents);
        if centralized {
            let complete = step.decided.len() == scn.agents.len();
            let method = step.decisions.first().and_then(|d| d.method);
            match (complete, method) {
                (true, Some(m)) => {
                    let nominals: Vec<Vec2> = step.decisions.iter().map(|d| d.nominal).collect();
                    let again = controller::centralized_decide(&obs, &nominals, &m);
                    for (k, d) in step.decisions.iter().enumerate() {
                        out.note(step.step, step.decided[k], d, &again[k]);
                    }
                }
                _ => out.not_recomputable += step.decisions.len() as u64,
            }
            continue;
        }
        for (k, d) in step.decisions.iter().enumerate() {
            let agent = step.decided[k];
            let Some(method) = d
                .method
                .filter(|_| !matches!(d.status, crate::model::QpStatus::Stale))
            else {
                out.not_recomputable += 1;
                continue;
            };
            let again =
                controller::decide_with(&obs, agent, d.nominal, &method, Solver::Exact, &mut ws);
            out.note(step.step, agent, d, &again);
        }
    }
    out
}
