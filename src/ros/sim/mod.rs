//! The simulator node (`riskshare-sim`): steps [`crate::world::World`], publishes every
//! agent's odometry and `/clock`, applies the agents' `cmd_vel`, and scores the run with
//! the same [`MetricsAccumulator`](crate::metrics::MetricsAccumulator) as the in-process runner.
//!
//! - **lockstep**: publish the state of step `k` (stamp `k dt`), wait for the `cmd_vel`
//!   and `risk` stamped `k` from every live agent (timeout: zero command, a counted
//!   miss; an agent that misses 3 steps in a row is not waited for until it answers
//!   again), integrate, repeat until [`World::done`](crate::world::World::done). The states equal the in-process
//!   run's at every step, because every agent decides from the same observation with the
//!   same function, and f64 survive CDR unchanged.
//! - **realtime**: one step per `1/rate` s of wall time; the newest command of each
//!   agent is held, and zeroed once older than `cmd_timeout` or once the state it
//!   answers is more than `max_command_age` steps old ([`core::CommandLimits`]).
//!
//! Before step 0 it waits until every required agent is discovered (its `spec`
//! received, and its readers and writers matched), or fails with the missing names.
//! At the end it prints the `RunSummary` JSON (as `riskshare run`) on stdout.
//!
//! Besides odometry and `/clock` it publishes its own view of every step:
//! `/<agent>/cmd_vel_applied` (the command integrated; `cmd_accel_applied`, an
//! `AccelStamped`, for a double integrator, whose commands it reads on `cmd_accel`) and
//! `/diagnostics` (answered, held, missed, clamped, risk scored). With `--out` it
//! records a live bag: those, and every message the agents published as it arrived
//! (specs, commands, `RiskState`s, `/parameter_events`), so that `riskshare report`
//! recomputes the summary and every decision from the bag alone.
//! The code is in three parts: [`settings`] (the command line and its checks),
//! [`core`] (everything the simulator decides, without DDS: testable on its own) and
//! [`node`] (the DDS endpoints and the step loop's timing).

pub mod core;
pub mod node;
pub mod settings;

pub use self::core::{
    Applied, LatencyStats, SimCore, SimStats, StateLine, latency_stats, stamp_acceptable,
};
pub use node::{run_sim, run_sim_blocking};
pub use settings::{SimArgs, SimController, SimMode, wait_set};
