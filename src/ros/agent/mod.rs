//! The agent node: one process per agent (`riskshare-agent --scenario F --name agent_3`).
//!
//! It subscribes to every scenario agent's `odom` and `spec` (and, through the spinner,
//! `/clock` and its parameter services), builds the observation the in-process runner
//! would build (scenario order, ids = scenario index), calls
//! [`crate::controller::act_with`], and publishes `cmd_vel` and `risk`. It never
//! subscribes to another agent's `risk` or `cmd_vel`: the only things that pass between
//! agents are what the method says everyone observes (states and specifications).
//!
//! # When it answers
//! An odometry sample of step `k` (stamp `k dt`) of this agent opens step `k`. The agent
//! answers it exactly once, as soon as
//! - **lockstep**: every scenario agent's odometry of step `k` has arrived (the simulator
//!   publishes them all), so that the observation equals the in-process one;
//! - **realtime**: every *live* agent's odometry of step `k` has arrived (live: its
//!   previous sample is not stale), or `gather_timeout` has passed since its own sample,
//!   whichever comes first; then it decides with the newest sample of each agent.
//!
//! A newer own sample abandons an unanswered older step (the simulator gave up on it).
//!
//! # Specifications
//! A neighbour's specification is the one it publishes on `/<name>/spec` (latched);
//! until that arrives the scenario's is used, since the scenario is the knowledge every
//! process shares. The agent's own published specification is the scenario's, with the
//! `gamma` parameter applied.
//!
//! # Staleness
//! - **Own odometry stale** (realtime; no sample for `stale_timeout` s of wall time):
//!   the agent cannot know where it is, so it commands zero and reports `STATUS_STALE`,
//!   every `stale_timeout` until odometry resumes. Not in lockstep, where the silence is
//!   the simulator waiting for a slower agent and such a report would replace the answer
//!   just given ([`AgentCore::stale_report_stamp`]); the simulator's step timeout zeroes
//!   a missing command there.
//! - **A neighbour's odometry stale** (its newest stamp older than ours by more than
//!   `stale_timeout` s of sim time): it is kept, never dropped, at its last observed
//!   position and velocity, and its noise covariance is raised by `u_max_j^2 I` (see
//!   [`stale_view`]). Dropping it would let us drive into where it was last seen, and
//!   extrapolating its last velocity would compound an unknown error. Raising its
//!   covariance is the one handle the method has on "we do not know what it does": the
//!   pair's CVaR term grows by about `2 k_alpha u_max_j |d|`, so the bound
//!   `b_ij = g h - 2 CVaR` tightens in proportion to the distance and we keep more
//!   clearance; the pair's loss, and so both agents' risks, rise with it. (Our share
//!   `w_ij` moves only as far as the neighbour's *other* pairs raise its risk more than
//!   ours: the method has no separate handle for "it does not cooperate".)
//!
//! # Duplicate names
//! The agent listens on its own `spec` topic; a specification there from another writer
//! with an earlier start stamp means another process already is this agent: this one
//! exits with an error. (The older one logs a warning and carries on.)
//!
//! The code is in three parts: [`settings`] (the command line and the ROS 2 parameter
//! table), [`core`] (everything the agent decides, without DDS) and [`node`] (the DDS
//! endpoints, parameters services and the event loop).

pub mod core;
pub mod node;
pub mod settings;

pub use self::core::{AgentCore, Answer, stale_view};
pub use node::{
    REJECT_WARN_PERIOD, load_scenario, run_agent, run_agent_blocking, shutdown_signal,
    shutdown_signal_with_grace,
};
pub use settings::{
    AUTO_SPEC_TOPICS_MAX_AGENTS, AgentArgs, AgentMode, DEFAULT_EXIT_AFTER_STALE_S, NeighbourSpecs,
    PARAMETERS, Param, Settings, initial_settings,
};
