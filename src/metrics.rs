//! Metrics, computed the same way from an in-process run, a live DDS run or a bag
//! (method.md, "Metrics"): minimum distance and margin, violations, completion time,
//! control deviation, intervention duration and relaxed steps.

use crate::model::QpStatus;
use crate::runner::StepRecord;
use crate::scenario::Scenario;
use serde::{Deserialize, Serialize};

/// The summary of one trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialSummary {
    /// The trial's seed.
    pub seed: u64,
    /// Steps integrated.
    pub steps: u64,
    /// First time (s) every agent was within its goal tolerance; `None` if never.
    pub completion_time_s: Option<f64>,
    /// Smallest centre distance (m) of any pair at any recorded state.
    pub min_distance_m: f64,
    /// Smallest `|d| - r_ij` (m) of any pair at any recorded state.
    pub min_margin_m: f64,
    /// Recorded states with at least one pair closer than its margin.
    pub violations: u64,
    /// Mean over steps and agents of `|u_i - ubar_i|` (m/s).
    pub mean_deviation: f64,
    /// Largest `|u_i - ubar_i|` (m/s).
    pub max_deviation: f64,
    /// Time (s) during which some agent's deviation exceeded the scenario's threshold.
    pub intervention_s: f64,
    /// Steps on which at least one agent relaxed its QP.
    pub relaxed_steps: u64,
}

/// The summary of a run: one entry per trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Scenario name.
    pub scenario: String,
    /// `risk`, `equal` or `centralized`.
    pub controller: String,
    /// The trials, in seed order.
    pub trials: Vec<TrialSummary>,
}

/// Accumulates a trial's metrics record by record.
#[derive(Clone, Debug)]
pub struct MetricsAccumulator {
    margins: Vec<f64>,
    n: usize,
    dt: f64,
    threshold: f64,
    scenario: Scenario,
    steps: u64,
    completion: Option<f64>,
    min_distance: f64,
    min_margin: f64,
    violations: u64,
    deviation_sum: f64,
    deviation_count: u64,
    max_deviation: f64,
    intervention_steps: u64,
    relaxed_steps: u64,
}

impl MetricsAccumulator {
    /// A fresh accumulator for `scn`.
    pub fn new(scn: &Scenario) -> Self {
        let n = scn.agents.len();
        let mut margins = Vec::with_capacity(n * n);
        for a in &scn.agents {
            for b in &scn.agents {
                margins.push(a.spec.radius + b.spec.radius);
            }
        }
        Self {
            margins,
            n,
            dt: scn.dt,
            threshold: scn.intervention_threshold,
            scenario: scn.clone(),
            steps: 0,
            completion: None,
            min_distance: f64::INFINITY,
            min_margin: f64::INFINITY,
            violations: 0,
            deviation_sum: 0.0,
            deviation_count: 0,
            max_deviation: 0.0,
            intervention_steps: 0,
            relaxed_steps: 0,
        }
    }

    /// Takes one record: the state at `rec.step` and, unless terminal, the decisions
    /// applied from it.
    pub fn record(&mut self, rec: &StepRecord<'_>) {
        let s = rec.states;
        let mut violated = false;
        for a in 0..s.len().min(self.n) {
            for b in a + 1..s.len().min(self.n) {
                let dist = (s[a].position - s[b].position).norm();
                let margin = dist - self.margins[a * self.n + b];
                self.min_distance = self.min_distance.min(dist);
                self.min_margin = self.min_margin.min(margin);
                violated |= margin < 0.0;
            }
        }
        self.violations += u64::from(violated);
        if self.completion.is_none()
            && s.len() == self.n
            && s.iter()
                .enumerate()
                .all(|(i, st)| self.scenario.arrived(i, st.position))
        {
            self.completion = Some(rec.time_s);
        }
        if rec.decisions.is_empty() {
            return;
        }
        self.steps = self.steps.max(rec.step + 1);
        let mut intervened = false;
        let mut relaxed = false;
        for d in rec.decisions {
            let dev = (d.command - d.nominal).norm();
            self.deviation_sum += dev;
            self.deviation_count += 1;
            self.max_deviation = self.max_deviation.max(dev);
            intervened |= dev > self.threshold;
            relaxed |= d.status == QpStatus::Relaxed;
        }
        self.intervention_steps += u64::from(intervened);
        self.relaxed_steps += u64::from(relaxed);
    }

    /// The trial's summary.
    pub fn finish(self, seed: u64) -> TrialSummary {
        let finite = |v: f64| if v.is_finite() { v } else { f64::MAX };
        TrialSummary {
            seed,
            steps: self.steps,
            completion_time_s: self.completion,
            min_distance_m: finite(self.min_distance),
            min_margin_m: finite(self.min_margin),
            violations: self.violations,
            mean_deviation: if self.deviation_count > 0 {
                self.deviation_sum / self.deviation_count as f64
            } else {
                0.0
            },
            max_deviation: self.max_deviation,
            intervention_s: self.intervention_steps as f64 * self.dt,
            relaxed_steps: self.relaxed_steps,
        }
    }
}
