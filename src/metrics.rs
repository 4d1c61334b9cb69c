//! Metrics, computed the same way from an in-process run, a live DDS run or a bag
//! (method.md, "Metrics"): minimum distance and margin, violations, completion time,
//! control deviation, intervention duration, relaxed steps by stage, and the shares'
//! smoothness and agreement (method.md, second edition, sections 1 and 6).

use crate::model::{Decision, NeighbourShare, QpStatus, Task};
use crate::scenario::Scenario;
use crate::world::StepRecord;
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
    /// Steps on which at least one agent relaxed its QP (either stage).
    pub relaxed_steps: u64,
    /// Steps on which at least one agent had to soften every row, those of pairs inside
    /// their buffer included (stage 2 of the staged relaxation, or the uniform one).
    #[serde(default)]
    pub relaxed_all_steps: u64,
    /// Steps on which some agent's share towards a neighbour changed by more than
    /// [`SHARE_JUMP`] from the step before while the pair stayed in its neighbourhood.
    #[serde(default)]
    pub share_jumps: u64,
    /// Pair observations: (pair, stamp) at which both agents decided with the other in
    /// their neighbourhood, so that `w_ij + w_ji` can be checked.
    #[serde(default)]
    pub share_pairs: u64,
    /// Of those, the ones with `|w_ij + w_ji - 1| > ` [`AGREEMENT_TOL`].
    #[serde(default)]
    pub share_disagreements: u64,
    /// The largest `|w_ij + w_ji - 1|` over every pair observation (0 if none).
    #[serde(default)]
    pub share_disagreement_max: f64,
    /// Pair observations whose two allowances sum to more than the pair's bound `b_ij`
    /// (the smaller of the two agents' values): a disagreement that loosened the pair's
    /// constraint, voiding Theorem 1 at that step.
    #[serde(default)]
    pub share_loosening: u64,
    /// The largest swing of one share over the run: `max_t w_ij - min_t w_ij` over
    /// every ordered pair (0 when shares never move).
    #[serde(default)]
    pub share_swing: f64,
    /// Lane agents: the largest distance (m) of a vehicle's centre from its lane's
    /// centreline at any recorded state (`None` without lane agents).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_lateral_deviation_m: Option<f64>,
    /// Recorded states with a vehicle's centre beyond its lane's road edge
    /// (`road_half_width`, else `lateral_limit`): off the road. `None` when no lane has
    /// edges.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub off_road: Option<u64>,
    /// Agents that had completed their task (within their goal tolerance, or past the
    /// end of their lane) at the last recorded state: for crowds, how many arrived when
    /// not all did.
    #[serde(default)]
    pub arrived_at_end: u64,
}

/// A share change above this from one step to the next counts as a jump.
pub const SHARE_JUMP: f64 = 0.5;
/// `|w_ij + w_ji - 1|` above this counts as a disagreement.
pub const AGREEMENT_TOL: f64 = 1e-9;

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
    relaxed_all_steps: u64,
    shares: ShareTracker,
    max_lateral: Option<f64>,
    off_road: Option<u64>,
    arrived: u64,
}

/// The share metrics: jumps from step to step, and agreement within each pair.
#[derive(Clone, Debug, Default)]
struct ShareTracker {
    /// Each agent's neighbours (id, share) at the step before, sorted by id.
    previous: Vec<Vec<(usize, f64)>>,
    jumps: u64,
    pairs: u64,
    disagreements: u64,
    max_disagreement: f64,
    loosening: u64,
    /// Per ordered pair `(i, j)`: the smallest and largest `w_ij` seen.
    range: std::collections::HashMap<(usize, usize), (f64, f64)>,
}

/// The entry of `id` in `list` (sorted by id, as decisions list their neighbours in
/// observation order; unsorted lists are searched linearly).
fn find(list: &[NeighbourShare], id: usize) -> Option<&NeighbourShare> {
    if list.windows(2).all(|w| w[0].id < w[1].id) {
        list.binary_search_by_key(&id, |n| n.id)
            .ok()
            .map(|k| &list[k])
    } else {
        list.iter().find(|n| n.id == id)
    }
}

impl ShareTracker {
    fn record(&mut self, decisions: &[Decision]) {
        self.previous.resize(decisions.len(), Vec::new());
        let mut jumped = false;
        for (i, d) in decisions.iter().enumerate() {
            let prev = &self.previous[i];
            for n in &d.neighbours {
                if n.share.is_finite() {
                    let r = self.range.entry((i, n.id)).or_insert((n.share, n.share));
                    r.0 = r.0.min(n.share);
                    r.1 = r.1.max(n.share);
                }
                if let Ok(k) = prev.binary_search_by_key(&n.id, |p| p.0)
                    && (n.share - prev[k].1).abs() > SHARE_JUMP
                {
                    jumped = true;
                }
                // Each pair once, from its lower index.
                let Some(j) = (n.id > i).then_some(n.id) else {
                    continue;
                };
                let Some(m) = decisions.get(j).and_then(|dj| find(&dj.neighbours, i)) else {
                    continue;
                };
                self.pairs += 1;
                let gap = (n.share + m.share - 1.0).abs();
                if gap > AGREEMENT_TOL {
                    self.disagreements += 1;
                }
                if gap.is_finite() {
                    self.max_disagreement = self.max_disagreement.max(gap);
                }
                let bound = n.bound.min(m.bound);
                if n.allowance + m.allowance > bound + AGREEMENT_TOL * (1.0 + bound.abs()) {
                    self.loosening += 1;
                }
            }
        }
        self.jumps += u64::from(jumped);
        for (i, d) in decisions.iter().enumerate() {
            let prev = &mut self.previous[i];
            prev.clear();
            prev.extend(d.neighbours.iter().map(|n| (n.id, n.share)));
            prev.sort_by_key(|p| p.0);
        }
    }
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
            relaxed_all_steps: 0,
            shares: ShareTracker::default(),
            max_lateral: None,
            off_road: scn
                .lanes
                .iter()
                .any(|l| l.off_road_beyond().is_some())
                .then_some(0),
            arrived: 0,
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
        let mut off = false;
        for (i, st) in s.iter().enumerate().take(self.n) {
            let Task::Lane { lane, .. } = self.scenario.agents[i].task else {
                continue;
            };
            let Some(lane) = self.scenario.lanes.get(lane) else {
                continue;
            };
            let e = (lane.project(st.position).1 - st.position).norm();
            self.max_lateral = Some(self.max_lateral.map_or(e, |m| m.max(e)));
            off |= lane.off_road_beyond().is_some_and(|edge| e > edge);
        }
        if let Some(count) = self.off_road.as_mut() {
            *count += u64::from(off);
        }
        if s.len() == self.n {
            self.arrived = s
                .iter()
                .enumerate()
                .filter(|(i, st)| self.scenario.arrived(*i, st.position))
                .count() as u64;
            if self.completion.is_none() && self.arrived == self.n as u64 {
                self.completion = Some(rec.time_s);
            }
        }
        if rec.decisions.is_empty() {
            return;
        }
        self.steps = self.steps.max(rec.step + 1);
        let mut intervened = false;
        let mut relaxed = false;
        let mut relaxed_all = false;
        for d in rec.decisions {
            let dev = (d.command - d.nominal).norm();
            self.deviation_sum += dev;
            self.deviation_count += 1;
            self.max_deviation = self.max_deviation.max(dev);
            intervened |= dev > self.threshold;
            relaxed |= d.status.is_relaxed();
            relaxed_all |= d.status == QpStatus::RelaxedAll;
        }
        self.intervention_steps += u64::from(intervened);
        self.relaxed_steps += u64::from(relaxed);
        self.relaxed_all_steps += u64::from(relaxed_all);
        self.shares.record(rec.decisions);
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
            relaxed_all_steps: self.relaxed_all_steps,
            share_jumps: self.shares.jumps,
            share_pairs: self.shares.pairs,
            share_disagreements: self.shares.disagreements,
            share_disagreement_max: self.shares.max_disagreement,
            share_loosening: self.shares.loosening,
            share_swing: self
                .shares
                .range
                .values()
                .map(|(lo, hi)| hi - lo)
                .fold(0.0, f64::max),
            max_lateral_deviation_m: self.max_lateral,
            off_road: self.off_road,
            arrived_at_end: self.arrived,
        }
    }
}
