//! The world: the agents' true states, the single-integrator dynamics with Gaussian
//! velocity noise from a seeded generator, and the sim clock. The in-process runner and
//! the simulator node both step this same type, so a lockstep run over DDS and an
//! in-process run of the same scenario and seed visit the same states.

use crate::model::{AgentObs, Mat2, Vec2};
use crate::scenario::{AgentConfig, Scenario};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

/// One agent's true state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AgentState {
    /// Position (m).
    pub position: Vec2,
    /// Realized velocity over the last step (m/s): command plus noise.
    pub velocity: Vec2,
}

/// The simulated world of one trial.
#[derive(Debug)]
pub struct World {
    scenario: Scenario,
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
    /// The world at step 0 of `scn` (already resolved for its trial), noise seeded by `seed`.
    pub fn new(scn: &Scenario, seed: u64) -> World {
        World {
            states: scn
                .agents
                .iter()
                .map(|a| AgentState {
                    position: a.start,
                    velocity: a.start_velocity,
                })
                .collect(),
            noise_factor: scn
                .agents
                .iter()
                .map(|a| noise_factor(&a.spec.noise_cov))
                .collect(),
            scenario: scn.clone(),
            step: 0,
            rng: StdRng::seed_from_u64(seed),
        }
    }

    /// The scenario this world runs.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Steps integrated so far.
    pub fn step_index(&self) -> u64 {
        self.step
    }

    /// Sim time (s): `step * dt`.
    pub fn time_s(&self) -> f64 {
        self.step as f64 * self.scenario.dt
    }

    /// Sim time (ns), the stamp of the current observation.
    pub fn stamp_nanos(&self) -> u64 {
        stamp_nanos(self.step, self.scenario.dt)
    }

    /// Every agent's true state, in scenario order.
    pub fn states(&self) -> &[AgentState] {
        &self.states
    }

    /// What every agent observes: everyone's state and specification, scenario order.
    pub fn observation(&self) -> Vec<AgentObs> {
        observe(&self.states, &self.scenario.agents)
    }

    /// Advances one step: `v = u + eps`, `x += dt v`, noise drawn in agent order (two
    /// standard normals per agent). A non-finite command is taken as zero.
    pub fn integrate(&mut self, commands: &[Vec2]) {
        let dt = self.scenario.dt;
        for (i, state) in self.states.iter_mut().enumerate() {
            let z = Vec2::new(
                StandardNormal.sample(&mut self.rng),
                StandardNormal.sample(&mut self.rng),
            );
            let eps = self.scenario.agents[i].spec.noise_mean + self.noise_factor[i] * z;
            let u = commands
                .get(i)
                .copied()
                .filter(|u| u.x.is_finite() && u.y.is_finite())
                .unwrap_or_else(Vec2::zeros);
            state.velocity = u + eps;
            state.position += state.velocity * dt;
        }
        self.step += 1;
    }

    /// Whether every agent has completed its task.
    pub fn all_arrived(&self) -> bool {
        self.states
            .iter()
            .enumerate()
            .all(|(i, s)| self.scenario.arrived(i, s.position))
    }

    /// Whether the trial is over: every agent arrived, or the step limit is reached.
    pub fn done(&self) -> bool {
        self.step >= self.scenario.max_steps || self.all_arrived()
    }
}

/// The observation of `states` (scenario order) with the specifications of `agents`:
/// what every agent sees of the world, ids = scenario indices.
pub fn observe(states: &[AgentState], agents: &[AgentConfig]) -> Vec<AgentObs> {
    states
        .iter()
        .zip(agents)
        .enumerate()
        .map(|(id, (s, a))| AgentObs {
            id,
            position: s.position,
            velocity: s.velocity,
            spec: a.spec.clone(),
        })
        .collect()
}

/// The sim-time stamp (ns) of step `step` with time step `dt_s`.
pub fn stamp_nanos(step: u64, dt_s: f64) -> u64 {
    (step as f64 * dt_s * 1e9).round() as u64
}
