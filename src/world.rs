//! The world: the agents' true states, each agent's dynamics (single or double
//! integrator) with Gaussian velocity noise from a seeded generator, and the sim clock.
//! The in-process runner and the simulator node both step this same type, so a lockstep
//! run over DDS and an in-process run of the same scenario and seed visit the same
//! states.

use crate::model::{AgentObs, AgentSpec, Decision, Dynamics, Lane, Mat2, Mission, Task, Vec2};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

/// One agent's true state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AgentState {
    /// Position (m).
    pub position: Vec2,
    /// Velocity (m/s): for a single integrator the realized velocity over the last step
    /// (command plus noise); for a double integrator its velocity state `v` (the noise
    /// acts on the position: `x' = v + eps`).
    pub velocity: Vec2,
}

/// The simulated world of one trial.
#[derive(Debug)]
pub struct World {
    dt: f64,
    max_steps: u64,
    specs: Vec<AgentSpec>,
    tasks: Vec<Option<Task>>,
    lanes: Vec<Lane>,
    step: u64,
    states: Vec<AgentState>,
    noise_factor: Vec<Mat2>,
    rng: StdRng,
}

/// A lower-triangular `L` with `L L^T = S` for a symmetric PSD 2x2 `S` (zero where `S`
/// is singular), so that `mu + L z` with `z ~ N(0, I)` has covariance `S`.
pub fn noise_factor(s: &Mat2) -> Mat2 {
    let l11 = s[(0, 0)].max(0.0).sqrt();
    let l21 = if l11 > 0.0 { s[(1, 0)] / l11 } else { 0.0 };
    let l22 = (s[(1, 1)] - l21 * l21).max(0.0).sqrt();
    Mat2::new(l11, 0.0, l21, l22)
}

impl World {
    /// The world at step 0 of `mission` (a scenario already resolved for its trial),
    /// noise seeded by `seed`.
    pub fn new(mission: &dyn Mission, seed: u64) -> World {
        let n = mission.agent_count();
        World {
            states: (0..n)
                .map(|i| {
                    let (position, velocity) = mission.start(i);
                    AgentState { position, velocity }
                })
                .collect(),
            noise_factor: (0..n)
                .map(|i| noise_factor(&mission.spec(i).noise_cov))
                .collect(),
            dt: mission.dt(),
            max_steps: mission.max_steps(),
            specs: (0..n).map(|i| mission.spec(i).clone()).collect(),
            tasks: (0..n).map(|i| mission.task(i).cloned()).collect(),
            lanes: mission.lanes().to_vec(),
            step: 0,
            rng: StdRng::seed_from_u64(seed),
        }
    }

    /// Steps integrated so far.
    pub fn step_index(&self) -> u64 {
        self.step
    }

    /// Sim time (s): `step * dt`.
    pub fn time_s(&self) -> f64 {
        self.step as f64 * self.dt
    }

    /// Sim time (ns), the stamp of the current observation.
    pub fn stamp_nanos(&self) -> u64 {
        stamp_nanos(self.step, self.dt)
    }

    /// Every agent's true state, in scenario order.
    pub fn states(&self) -> &[AgentState] {
        &self.states
    }

    /// What every agent observes: everyone's state and specification, scenario order.
    pub fn observation(&self) -> Vec<AgentObs> {
        observe_with(&self.states, &self.specs)
    }

    /// Advances one step, noise drawn in agent order (two standard normals per agent): a
    /// single integrator moves with `v = u + eps`, `x += dt v`; a double integrator with
    /// `v += dt u`, `x += dt (v + eps)` (method.md, second edition, section 5). A
    /// non-finite command is taken as zero.
    pub fn integrate(&mut self, commands: &[Vec2]) {
        let dt = self.dt;
        for (i, state) in self.states.iter_mut().enumerate() {
            let z = Vec2::new(
                StandardNormal.sample(&mut self.rng),
                StandardNormal.sample(&mut self.rng),
            );
            let eps = self.specs[i].noise_mean + self.noise_factor[i] * z;
            let u = commands
                .get(i)
                .copied()
                .filter(|u| u.x.is_finite() && u.y.is_finite())
                .unwrap_or_else(Vec2::zeros);
            match self.specs[i].dynamics {
                Dynamics::Single => {
                    state.velocity = u + eps;
                    state.position += state.velocity * dt;
                }
                Dynamics::Double { .. } => {
                    state.velocity += u * dt;
                    state.position += (state.velocity + eps) * dt;
                }
            }
        }
        self.step += 1;
    }

    /// Whether every agent has completed its task.
    pub fn all_arrived(&self) -> bool {
        self.states.iter().enumerate().all(|(i, s)| {
            self.tasks[i]
                .as_ref()
                .is_none_or(|t| t.arrived(s.position, &self.lanes))
        })
    }

    /// Whether the trial is over: every agent arrived, or the step limit is reached.
    pub fn done(&self) -> bool {
        self.step >= self.max_steps || self.all_arrived()
    }
}

/// The observation of `states` (agent order) with the specifications of `mission`:
/// what every agent sees of the world, ids = agent indices.
pub fn observe(states: &[AgentState], mission: &dyn Mission) -> Vec<AgentObs> {
    let n = states.len().min(mission.agent_count());
    observe_by(&states[..n], |id| mission.spec(id))
}

/// [`observe`] with the specifications given directly (`specs[i]` for `states[i]`).
pub fn observe_with(states: &[AgentState], specs: &[AgentSpec]) -> Vec<AgentObs> {
    let n = states.len().min(specs.len());
    observe_by(&states[..n], |id| &specs[id])
}

fn observe_by<'a>(states: &[AgentState], spec: impl Fn(usize) -> &'a AgentSpec) -> Vec<AgentObs> {
    states
        .iter()
        .enumerate()
        .map(|(id, s)| AgentObs {
            id,
            position: s.position,
            velocity: s.velocity,
            spec: spec(id).clone(),
        })
        .collect()
}

/// The sim-time stamp (ns) of step `step` with time step `dt_s`.
pub fn stamp_nanos(step: u64, dt_s: f64) -> u64 {
    (step as f64 * dt_s * 1e9).round() as u64
}

/// What happened at one step: the state observed at `step` and the decisions applied
/// from it (empty on the final, terminal record, which has no decisions).
#[derive(Clone, Copy, Debug)]
pub struct StepRecord<'a> {
    /// Step index.
    pub step: u64,
    /// Sim time (s).
    pub time_s: f64,
    /// Sim time (ns): the stamp of the observation.
    pub stamp_nanos: u64,
    /// Every agent's state, scenario order.
    pub states: &'a [AgentState],
    /// Every agent's decision, scenario order; empty on the terminal record.
    pub decisions: &'a [Decision],
}

/// Receives every step of a run (a bag writer, a state dump, a plot).
pub trait StepSink {
    /// Takes one record.
    fn on_step(&mut self, rec: &StepRecord<'_>) -> anyhow::Result<()>;
}

/// A sink that keeps nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct NullSink;

impl StepSink for NullSink {
    fn on_step(&mut self, _rec: &StepRecord<'_>) -> anyhow::Result<()> {
        Ok(())
    }
}

/// Feeds every record to two sinks, in order.
pub struct Tee<'a>(pub &'a mut dyn StepSink, pub &'a mut dyn StepSink);

impl StepSink for Tee<'_> {
    fn on_step(&mut self, rec: &StepRecord<'_>) -> anyhow::Result<()> {
        self.0.on_step(rec)?;
        self.1.on_step(rec)
    }
}
