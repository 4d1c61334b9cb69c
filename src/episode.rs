//! One trial's step loop: the world, the metrics and a sink, driven the same way by the
//! in-process runner ([`crate::runner`]) and by the simulator node
//! ([`crate::ros::sim`]), so that the two cannot drift apart.
//!
//! Each step: [`Episode::observe`] the world; whoever decides (the agents' policy
//! in-process, the agents' messages over DDS) produces the decisions and the commands
//! to integrate; [`Episode::apply`] records the step (metrics first, then the sink) and
//! integrates. Once [`Episode::is_over`], [`Episode::finish`] writes the terminal record
//! (the final state, no decisions) and returns the trial's summary.

use crate::metrics::{MetricsAccumulator, TrialSummary};
use crate::model::{AgentObs, Decision, Vec2};
use crate::scenario::Scenario;
use crate::world::{StepRecord, StepSink, World};

/// One trial being run.
#[derive(Debug)]
pub struct Episode {
    world: World,
    metrics: MetricsAccumulator,
    seed: u64,
}

impl Episode {
    /// Trial `seed` of `scn` (already resolved for that trial) at step 0.
    pub fn new(scn: &Scenario, seed: u64) -> Self {
        Self {
            world: World::new(scn, seed),
            metrics: MetricsAccumulator::new(scn),
            seed,
        }
    }

    /// The world (its step, clock and true states).
    pub fn world(&self) -> &World {
        &self.world
    }

    /// Whether the trial is over (every agent arrived, or the step limit).
    pub fn is_over(&self) -> bool {
        self.world.done()
    }

    /// What every agent observes at this step.
    pub fn observe(&self) -> Vec<AgentObs> {
        self.world.observation()
    }

    fn record(&mut self, decisions: &[Decision], sink: &mut dyn StepSink) -> anyhow::Result<()> {
        let rec = StepRecord {
            step: self.world.step_index(),
            time_s: self.world.time_s(),
            stamp_nanos: self.world.stamp_nanos(),
            states: self.world.states(),
            decisions,
        };
        self.metrics.record(&rec);
        sink.on_step(&rec)
    }

    /// Records this step with `decisions` (the metrics, then `sink`) and integrates
    /// `commands` (what is applied, which the simulator may have clamped, held or
    /// zeroed). Refused once the trial is over: its last record is [`Episode::finish`]'s.
    pub fn apply(
        &mut self,
        decisions: &[Decision],
        commands: &[Vec2],
        sink: &mut dyn StepSink,
    ) -> anyhow::Result<()> {
        if self.is_over() {
            anyhow::bail!(
                "step {} applied after the trial ended",
                self.world.step_index()
            );
        }
        self.record(decisions, sink)?;
        self.world.integrate(commands);
        Ok(())
    }

    /// Writes the terminal record (the final state, no decisions) and returns the
    /// trial's summary.
    pub fn finish(mut self, sink: &mut dyn StepSink) -> anyhow::Result<TrialSummary> {
        self.record(&[], sink)?;
        Ok(self.metrics.finish(self.seed))
    }

    /// The summary of what was recorded so far, without a terminal record (a run that
    /// was interrupted).
    pub fn abandon(self) -> TrialSummary {
        self.metrics.finish(self.seed)
    }
}
