//! The in-process runner: the world, every agent's decision and the metrics in one
//! process, at full speed, with no DDS. It calls the same per-agent policy
//! ([`crate::controller::act`]) as the agent node.

use crate::controller::{self, Workspace};
use crate::episode::Episode;
use crate::metrics::TrialSummary;
use crate::model::{AgentObs, Allocation, Decision, Vec2};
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
    while !episode.is_over() {
        let obs = episode.observe();
        let now = episode.world().stamp_nanos();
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
        let decisions: Vec<Decision> = match kind {
            ControllerKind::Centralized => controller::centralized(&scn, &params, &obs),
            ControllerKind::Orca => {
                let orca = OrcaParams {
                    time_horizon_s: scn.orca_time_horizon_s,
                    dt: scn.dt,
                    sensing_range: params.sensing_range,
                };
                (0..obs.len())
                    .map(|i| {
                        let v = &views[i];
                        orca_decide(v, i, crate::nominal::nominal(&scn, v, i), &orca)
                    })
                    .collect()
            }
            ControllerKind::Risk | ControllerKind::Equal => (0..obs.len())
                .map(|i| {
                    let mut d = controller::act_with(&scn, &params, &views[i], i, &mut ws);
                    if options.observation_loss > 0.0 {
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
