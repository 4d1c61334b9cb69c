//! The in-process runner: the world, every agent's decision and the metrics in one
//! process, at full speed, with no DDS. It calls the same per-agent policy
//! ([`crate::controller::act`]) as the agent node.

use crate::controller::{self, Workspace};
use crate::episode::Episode;
use crate::metrics::TrialSummary;
use crate::model::{AgentObs, Allocation, Decision, Vec2};
use crate::neighbours::Grid;
use crate::orca::{OrcaParams, orca_decide};
use crate::scenario::Scenario;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

/// Which controller a run uses.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum ControllerKind {
    /// Risk-aware decentralized shares, with the scenario's share rule (`method.allocation`,
    /// `gated` by default).
    Risk,
    /// Decentralized with fixed equal shares.
    Equal,
    /// One centralized QP over all agents.
    Centralized,
    /// ORCA (RVO2's reciprocal collision avoidance, via dodgy_2d) on the same nominals.
    Orca,
}

impl ControllerKind {
    /// The method parameters this controller runs `scn` with: the scenario's, with equal
    /// shares for [`ControllerKind::Equal`].
    pub fn params(self, scn: &Scenario) -> crate::model::MethodParams {
        match self {
            ControllerKind::Equal => scn.method.with_allocation(Allocation::Equal),
            _ => scn.method,
        }
    }

    /// `risk`, `equal`, `centralized` or `orca`.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Risk => "risk",
            ControllerKind::Equal => "equal",
            ControllerKind::Centralized => "centralized",
            ControllerKind::Orca => "orca",
        }
    }
}

pub use crate::world::{NullSink, StepRecord, StepSink, Tee};

/// Options of the in-process runner beyond the scenario.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RunOptions {
    /// Probability in [0, 1) that one agent's observation of one agent (itself included)
    /// is lost at a step; the agent then decides from the last one it received, as an
    /// agent node does when an odometry message is lost. Per-agent controllers only (the
    /// centralized QP sees everything). Drawn from its own seeded stream, so the noise of
    /// the world is the same as without loss.
    pub observation_loss: f64,
}

/// Runs one trial of `scn` (randomised by `seed`) with `kind`, feeding every record to
/// `sink`, and returns its summary.
pub fn run_trial(
    scn: &Scenario,
    kind: ControllerKind,
    seed: u64,
    sink: &mut dyn StepSink,
) -> anyhow::Result<TrialSummary> {
    run_trial_with(scn, kind, seed, RunOptions::default(), sink)
}

/// [`run_trial`] with [`RunOptions`].
pub fn run_trial_with(
    scn: &Scenario,
    kind: ControllerKind,
    seed: u64,
    options: RunOptions,
    sink: &mut dyn StepSink,
) -> anyhow::Result<TrialSummary> {
    if !(0.0..1.0).contains(&options.observation_loss) {
        anyhow::bail!(
            "observation loss must lie in [0, 1), got {}",
            options.observation_loss
        );
    }
    let scn = scn.for_trial(seed);
    let mut loss_rng = StdRng::seed_from_u64(seed ^ 0x1055_0b5e_7a71_0000);
    // views[i][j]: what agent i last received of agent j, and its stamp.
    let mut views: Vec<Vec<AgentObs>> = Vec::new();
    let mut view_stamps: Vec<Vec<u64>> = Vec::new();
    let mut episode = Episode::new(&scn, seed);
    let params = kind.params(&scn);
    let mut ws = Workspace::default();
    let mut near = Neighbourhoods::default();
    // Without loss and with a sensing range every agent decides over its neighbourhood
    // of the world's state, found on the grid: no per-agent views to keep (N^2 copies).
    let on_grid = options.observation_loss == 0.0
        && params.sensing_range.is_some()
        && kind != ControllerKind::Centralized;
    // The centralized QP sees the world's state directly.
    let keep_views = !on_grid && kind != ControllerKind::Centralized;
    let orca = orca_params(&scn, &params);
    while !episode.is_over() {
        let obs = episode.observe();
        let now = episode.world().stamp_nanos();
        if keep_views {
            if views.is_empty() {
                views = vec![obs.clone(); obs.len()];
                view_stamps = vec![vec![now; obs.len()]; obs.len()];
            } else if options.observation_loss > 0.0 {
                for (view, stamps) in views.iter_mut().zip(view_stamps.iter_mut()) {
                    for ((seen, stamp), fresh) in view.iter_mut().zip(stamps.iter_mut()).zip(&obs) {
                        if loss_rng.random::<f64>() >= options.observation_loss {
                            seen.clone_from(fresh);
                            *stamp = now;
                        }
                    }
                }
            } else {
                // Without loss every view is the world's state at this step: no stamps to
                // keep (and none to record).
                for view in views.iter_mut() {
                    view.clone_from(&obs);
                }
            }
        }
        let decisions: Vec<Decision> = match kind {
            ControllerKind::Centralized => controller::centralized(&scn, &params, &obs),
            ControllerKind::Orca | ControllerKind::Risk | ControllerKind::Equal if on_grid => {
                // Every view is the world's state: each agent decides over the agents
                // its sensing range holds, found on one grid per step.
                near.decide_all(&scn, kind, &params, &obs, &mut ws)
            }
            ControllerKind::Orca | ControllerKind::Risk | ControllerKind::Equal => (0..obs.len())
                .map(|i| {
                    let (v, me) = sensed_view(&views[i], i, &params);
                    let mut d = decide_one(&scn, kind, &params, &orca, &v, me, &mut ws);
                    if options.observation_loss > 0.0 && kind != ControllerKind::Orca {
                        // What a recording must name to recompute it: the samples it
                        // decided from that are older than this step.
                        d.observed.other_stamps = (0..obs.len())
                            .filter(|&j| view_stamps[i][j] != now)
                            .map(|j| (j, view_stamps[i][j], false))
                            .collect();
                    }
                    d
                })
                .collect(),
        };
        let commands: Vec<Vec2> = decisions.iter().map(|d| d.command).collect();
        episode.apply(&decisions, &commands, sink)?;
    }
    episode.finish(sink)
}

/// What agent `i` senses of its view (the view itself, borrowed, without a sensing
/// range), and its index there.
fn sensed_view<'a>(
    view: &'a [AgentObs],
    i: usize,
    params: &crate::model::MethodParams,
) -> (std::borrow::Cow<'a, [AgentObs]>, usize) {
    match params.sensing_range {
        None => (std::borrow::Cow::Borrowed(view), i),
        Some(_) => {
            let (v, me) = controller::sensed(view.to_vec(), i, params.sensing_range);
            (std::borrow::Cow::Owned(v), me)
        }
    }
}

/// ORCA's parameters for `scn` run with `params`.
fn orca_params(scn: &Scenario, params: &crate::model::MethodParams) -> OrcaParams {
    OrcaParams {
        time_horizon_s: scn.orca_time_horizon_s,
        dt: scn.dt,
        sensing_range: params.sensing_range,
    }
}

/// Every agent's neighbourhood at one step, from one [`Grid`] over the positions: what
/// the in-process runner (and `benches/world_step.rs`) hands each agent's decision when
/// the scenario has a sensing range, so that a step costs the neighbourhoods, not N^2.
#[derive(Debug, Default)]
pub struct Neighbourhoods {
    grid: Grid,
    positions: Vec<Vec2>,
    found: Vec<usize>,
    local: Vec<AgentObs>,
}

impl Neighbourhoods {
    /// Every agent's decision with `kind` (risk, equal or ORCA; the centralized QP is
    /// not per agent) from the world's observation `obs`, each over the agents within
    /// its sensing range (all of them without a range). The decisions equal the ones
    /// made from the whole observation (the same agents in the same order).
    pub fn decide_all(
        &mut self,
        scn: &Scenario,
        kind: ControllerKind,
        params: &crate::model::MethodParams,
        obs: &[AgentObs],
        ws: &mut Workspace,
    ) -> Vec<Decision> {
        let range = self.rebuild(params, obs);
        let orca = orca_params(scn, params);
        let (grid, positions) = (&self.grid, &self.positions);
        (0..obs.len())
            .map(|i| {
                let me = gather(
                    grid,
                    positions,
                    obs,
                    i,
                    range,
                    &mut self.found,
                    &mut self.local,
                );
                decide_one(scn, kind, params, &orca, &self.local, me, ws)
            })
            .collect()
    }

    /// [`Self::decide_all`] on every core (rayon): the same decisions, in agent order.
    pub fn decide_all_parallel(
        &mut self,
        scn: &Scenario,
        kind: ControllerKind,
        params: &crate::model::MethodParams,
        obs: &[AgentObs],
    ) -> Vec<Decision> {
        use rayon::prelude::*;
        let range = self.rebuild(params, obs);
        let orca = orca_params(scn, params);
        let (grid, positions) = (&self.grid, &self.positions);
        (0..obs.len())
            .into_par_iter()
            .map_init(
                || (Vec::new(), Vec::new(), Workspace::default()),
                |(found, local, ws), i| {
                    let me = gather(grid, positions, obs, i, range, found, local);
                    decide_one(scn, kind, params, &orca, local, me, ws)
                },
            )
            .collect()
    }

    /// The grid over `obs`'s positions; returns the query radius.
    fn rebuild(&mut self, params: &crate::model::MethodParams, obs: &[AgentObs]) -> f64 {
        let range = params.sensing_range.unwrap_or(f64::INFINITY);
        self.positions.clear();
        self.positions.extend(obs.iter().map(|a| a.position));
        self.grid.rebuild(&self.positions, range);
        range
    }
}

/// Agent `i`'s neighbourhood (the agents within `range`, ascending) into `local`;
/// returns `i`'s index there.
fn gather(
    grid: &Grid,
    positions: &[Vec2],
    obs: &[AgentObs],
    i: usize,
    range: f64,
    found: &mut Vec<usize>,
    local: &mut Vec<AgentObs>,
) -> usize {
    grid.within(positions, positions[i], range, found);
    local.clear();
    local.extend(found.iter().map(|&k| obs[k].clone()));
    found.iter().position(|&k| k == i).unwrap_or_default()
}

/// One per-agent decision of `kind` over `local`.
fn decide_one(
    scn: &Scenario,
    kind: ControllerKind,
    params: &crate::model::MethodParams,
    orca: &OrcaParams,
    local: &[AgentObs],
    me: usize,
    ws: &mut Workspace,
) -> Decision {
    match kind {
        ControllerKind::Orca => {
            let nominal = crate::nominal::nominal(scn, local, me);
            orca_decide(local, me, nominal, orca)
        }
        _ => controller::act_with(scn, params, local, me, ws),
    }
}

/// A sink that writes one JSON object per record (step, time, every agent's position,
/// velocity, command and nominal) as a line: a plain-text trace of a run.
pub struct JsonLinesSink<W: std::io::Write> {
    out: W,
}

impl<W: std::io::Write> JsonLinesSink<W> {
    /// A sink writing to `out`.
    pub fn new(out: W) -> Self {
        Self { out }
    }
}

impl<W: std::io::Write> StepSink for JsonLinesSink<W> {
    fn on_step(&mut self, rec: &StepRecord<'_>) -> anyhow::Result<()> {
        let pair = |v: Vec2| [v.x, v.y];
        let line = serde_json::json!({
            "step": rec.step,
            "time_s": rec.time_s,
            "positions": rec.states.iter().map(|s| pair(s.position)).collect::<Vec<_>>(),
            "velocities": rec.states.iter().map(|s| pair(s.velocity)).collect::<Vec<_>>(),
            "commands": rec.decisions.iter().map(|d| pair(d.command)).collect::<Vec<_>>(),
            "nominals": rec.decisions.iter().map(|d| pair(d.nominal)).collect::<Vec<_>>(),
            "statuses": rec.decisions.iter().map(|d| d.status).collect::<Vec<_>>(),
        });
        writeln!(self.out, "{line}")?;
        Ok(())
    }
}
