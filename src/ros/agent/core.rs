//! The agent without DDS ([`AgentCore`]): its view of the world, when it may decide,
//! and the decision, tested on its own.

use super::settings::{AgentMode, Settings};
use crate::controller::{self, Workspace};
use crate::model::{AgentObs, AgentSpec, Decision, MethodParams, Observed};
use crate::ros::convert::OdomState;
use crate::scenario::Scenario;
use anyhow::Context as _;
use std::time::{Duration, Instant};

/// A stale neighbour as the agent observes it: last observed position and velocity,
/// noise covariance raised by `u_max^2 I` (what an unobserved, bound-respecting velocity
/// could add). See the module docs for why.
pub fn stale_view(obs: &AgentObs) -> AgentObs {
    obs.stale()
}

#[derive(Clone, Copy, Debug)]
struct Sample {
    state: OdomState,
    received: Instant,
}

/// The agent's view of the world, and the decision rule, without any DDS: what the
/// node does with each message, testable on its own.
#[derive(Debug)]
pub struct AgentCore {
    scn: Scenario,
    me: usize,
    mode: AgentMode,
    settings: Settings,
    params: MethodParams,
    specs: Vec<AgentSpec>,
    /// The header stamp of the published spec in `specs[j]`, if one replaced the
    /// scenario's (own: the one this agent published last).
    spec_stamps: Vec<Option<u64>>,
    latest: Vec<Option<Sample>>,
    own_step_opened: Option<(u64, Instant)>,
    answered: Option<u64>,
    ws: Workspace,
    /// Which agents' published specifications have arrived (own: always).
    spec_seen: Vec<bool>,
    /// Whether the first decision waits for every neighbour's published spec.
    require_specs: bool,
    /// After this long since the first own sample, the first decision goes ahead with
    /// whoever has been seen (an open-ended crowd); `None`: wait for every agent.
    discovery_grace: Option<Duration>,
    first_own: Option<Instant>,
    /// Whether the first decision has been made (discovery is over for good).
    started: bool,
}

/// What the agent answers for one step.
#[derive(Clone, Debug, PartialEq)]
pub struct Answer {
    /// The stamp (ns) of the observation answered.
    pub stamp_nanos: u64,
    /// The decision.
    pub decision: Decision,
    /// Wall time spent in the decision (us).
    pub solve_time_us: f64,
}

impl AgentCore {
    /// The core of agent `name` of `scn` (already resolved for its trial).
    pub fn new(
        scn: Scenario,
        name: &str,
        mode: AgentMode,
        settings: Settings,
    ) -> anyhow::Result<Self> {
        let me = scn.agent_index(name).with_context(|| {
            let names: Vec<&str> = scn.agents.iter().map(|a| a.name.as_str()).collect();
            format!(
                "no agent {name:?} in scenario {:?} (agents: {})",
                scn.name,
                names.join(", ")
            )
        })?;
        settings.validate().map_err(|e| anyhow::anyhow!(e))?;
        let params = settings.method()?;
        let mut specs: Vec<AgentSpec> = scn.agents.iter().map(|a| a.spec.clone()).collect();
        specs[me] = settings.own_spec.clone();
        let n = scn.agents.len();
        Ok(Self {
            scn,
            me,
            mode,
            settings,
            params,
            specs,
            spec_stamps: vec![None; n],
            latest: vec![None; n],
            own_step_opened: None,
            answered: None,
            ws: Workspace::default(),
            spec_seen: (0..n).map(|j| j == me).collect(),
            require_specs: false,
            discovery_grace: None,
            first_own: None,
            started: false,
        })
    }

    /// What the first decision waits for (docs/ros.md, "Discovery"): besides a current
    /// odometry sample of every scenario agent, with `require_specs` every neighbour's
    /// published spec; with a `grace`, only until that long after the first own sample.
    pub fn set_discovery(&mut self, require_specs: bool, grace: Option<Duration>) {
        self.require_specs = require_specs;
        self.discovery_grace = grace;
    }

    /// Whether the agent may decide at stamp `k`: once it has decided, always; before
    /// that only once every scenario agent has a current (not stale) odometry sample and,
    /// if required, a published spec, or once the discovery grace is over. An agent must
    /// not command motion from an observation that leaves out a neighbour it was never
    /// shown.
    fn discovered(&self, k: u64, now: Instant) -> bool {
        self.started
            || (0..self.latest.len()).all(|j| {
                self.latest[j].is_some()
                    && !self.is_stale(j, k)
                    && (!self.require_specs || self.spec_seen[j])
            })
            || matches!(
                (self.discovery_grace, self.first_own),
                (Some(g), Some(t)) if now.saturating_duration_since(t) >= g
            )
    }

    /// This agent's scenario index.
    pub fn index(&self) -> usize {
        self.me
    }

    /// The scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scn
    }

    /// This agent's own specification (the scenario's, with the `gamma` setting).
    pub fn own_spec(&self) -> &AgentSpec {
        &self.specs[self.me]
    }

    /// The current settings.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// Applies new settings (from a parameter change).
    pub fn set_settings(&mut self, settings: Settings) -> anyhow::Result<()> {
        settings.validate().map_err(|e| anyhow::anyhow!(e))?;
        self.params = settings.method()?;
        self.specs[self.me] = settings.own_spec.clone();
        self.settings = settings;
        Ok(())
    }

    /// A neighbour's published specification (header stamp `stamp` ns) replaces the
    /// scenario's.
    pub fn on_spec(&mut self, idx: usize, spec: AgentSpec, stamp: u64) {
        if idx != self.me && idx < self.specs.len() {
            self.specs[idx] = spec;
            self.spec_stamps[idx] = Some(stamp);
            self.spec_seen[idx] = true;
        }
    }

    /// The header stamp (ns) for publishing the own spec at wall time `wall` (ns): never
    /// earlier than, nor equal to, the previous one, so that a stamp names one version
    /// of the spec. Recorded as the stamp of the own spec in use.
    pub fn own_spec_stamp(&mut self, wall: u64) -> u64 {
        let stamp = match self.spec_stamps[self.me] {
            Some(prev) if wall <= prev => prev + 1,
            _ => wall,
        };
        self.spec_stamps[self.me] = Some(stamp);
        stamp
    }

    /// Takes one odometry sample of agent `idx`; an older sample than the one held is
    /// ignored (DDS may reorder across writers, never within one).
    pub fn on_odom(&mut self, idx: usize, state: OdomState, now: Instant) {
        let Some(slot) = self.latest.get_mut(idx) else {
            return;
        };
        if slot.is_some_and(|s| s.state.stamp_nanos > state.stamp_nanos) {
            return;
        }
        *slot = Some(Sample {
            state,
            received: now,
        });
        if idx == self.me {
            self.first_own.get_or_insert(now);
        }
        if idx == self.me && self.answered.is_none_or(|a| state.stamp_nanos > a) {
            match self.own_step_opened {
                Some((k, _)) if k == state.stamp_nanos => {}
                _ => self.own_step_opened = Some((state.stamp_nanos, now)),
            }
        }
    }

    fn stale_after_nanos(&self) -> u64 {
        (self.settings.stale_timeout_s * 1e9) as u64
    }

    /// Whether agent `j`'s newest sample is stale relative to stamp `k` (sim time).
    fn is_stale(&self, j: usize, k: u64) -> bool {
        match self.latest[j] {
            Some(s) => k.saturating_sub(s.state.stamp_nanos) > self.stale_after_nanos(),
            None => true,
        }
    }

    /// The open step, if it can be answered now; `None` if nothing is open or it still
    /// waits for samples.
    pub fn ready(&self, now: Instant) -> Option<u64> {
        let (k, opened) = self.own_step_opened?;
        if !self.discovered(k, now) {
            return None;
        }
        let all_in = |only_live: bool| {
            (0..self.latest.len()).all(|j| match self.latest[j] {
                Some(s) if s.state.stamp_nanos >= k => true,
                _ => only_live && self.is_stale(j, k),
            })
        };
        match self.mode {
            AgentMode::Lockstep => all_in(false).then_some(k),
            AgentMode::Realtime => {
                let waited = now.duration_since(opened).as_secs_f64();
                (all_in(true) || waited >= self.settings.gather_timeout_s).then_some(k)
            }
        }
    }

    /// When the open step must be answered regardless (realtime), if one is open.
    pub fn deadline(&self) -> Option<Instant> {
        match (self.mode, self.own_step_opened) {
            (AgentMode::Realtime, Some((_, opened))) => {
                Some(opened + Duration::from_secs_f64(self.settings.gather_timeout_s))
            }
            _ => None,
        }
    }

    /// The observation of step `k`: everyone with a sample, scenario order, stale
    /// neighbours through [`stale_view`]; this agent's position in it; and what it holds
    /// besides the state at `k` and the scenario's specs (recorded with the decision).
    pub fn observation(&self, k: u64) -> (Vec<AgentObs>, usize, Observed) {
        let mut obs = Vec::with_capacity(self.latest.len());
        let mut me = 0;
        let mut noted = Observed::default();
        for (j, sample) in self.latest.iter().enumerate() {
            if let Some(stamp) = self.spec_stamps[j]
                && self.specs[j] != self.scn.agents[j].spec
            {
                noted.published_specs.push((j, stamp));
            }
            let Some(s) = sample else {
                noted.unobserved.push(j);
                continue;
            };
            let o = AgentObs {
                id: j,
                position: s.state.position,
                velocity: s.state.velocity,
                spec: self.specs[j].clone(),
            };
            let stale = j != self.me && self.is_stale(j, k);
            if s.state.stamp_nanos != k {
                noted.other_stamps.push((j, s.state.stamp_nanos, stale));
            }
            if j == self.me {
                me = obs.len();
                obs.push(o);
            } else if stale {
                obs.push(stale_view(&o));
            } else {
                obs.push(o);
            }
        }
        (obs, me, noted)
    }

    /// Answers the open step if it is ready (at most once per step).
    pub fn try_answer(&mut self, now: Instant) -> Option<Answer> {
        let k = self.ready(now)?;
        let (obs, me, observed) = self.observation(k);
        // With a sensing range the agent decides over what it senses (it reads every
        // odometry topic; the in-process runner finds the same agents with its grid).
        let (obs, me) = controller::sensed(obs, me, self.params.sensing_range);
        let t0 = Instant::now();
        let mut decision = controller::act_with(&self.scn, &self.params, &obs, me, &mut self.ws);
        decision.observed = observed;
        let solve_time_us = t0.elapsed().as_secs_f64() * 1e6;
        self.answered = Some(k);
        self.own_step_opened = None;
        self.started = true;
        Some(Answer {
            stamp_nanos: k,
            decision,
            solve_time_us,
        })
    }

    /// Whether this agent's own odometry is stale at wall time `now`: none yet for
    /// `stale_timeout` since `since`, or the newest is older than that.
    pub fn own_stale(&self, now: Instant, since: Instant) -> bool {
        let limit = Duration::from_secs_f64(self.settings.stale_timeout_s);
        match self.latest[self.me] {
            Some(s) => now.duration_since(s.received) > limit,
            None => now.duration_since(since) > limit,
        }
    }

    /// The stamp a `STATUS_STALE` report (zero command) must carry if one is due at
    /// `now`: realtime, the own odometry has gone silent for `stale_timeout`. Never before
    /// the first own sample: a report then could only be stamped 0.
    ///
    /// Never in lockstep. There the own odometry falls silent whenever the simulator waits
    /// for a slower agent, and the report, stamped with the step this agent has just
    /// answered, would replace that answer (the simulator holds the newest command of a
    /// stamp) or answer the open step with zero: the run would silently leave the
    /// in-process one (seen with DDS Security, whose key exchange delays the first
    /// odometry past `stale_timeout`, and with an agent paused for 1 s). A lockstep
    /// simulator zeroes a missing command itself, after its step timeout, and counts it.
    pub fn stale_report_stamp(&self, now: Instant) -> Option<u64> {
        if self.mode == AgentMode::Lockstep {
            return None;
        }
        let limit = Duration::from_secs_f64(self.settings.stale_timeout_s);
        self.latest[self.me]
            .filter(|s| now.saturating_duration_since(s.received) > limit)
            .map(|s| s.state.stamp_nanos)
    }

    /// How long (wall time) the own odometry has been silent at `now`; `None` before the
    /// first sample (a simulator that has not started yet is not one that died).
    pub fn own_silence(&self, now: Instant) -> Option<Duration> {
        self.latest[self.me].map(|s| now.saturating_duration_since(s.received))
    }

    /// The newest own stamp (ns), 0 before any.
    pub fn own_stamp(&self) -> u64 {
        self.latest[self.me].map_or(0, |s| s.state.stamp_nanos)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Allocation, Relaxation, Vec2};
    use crate::risk;
    use crate::ros::agent::settings::*;
    use ros2_client::ParameterValue;

    fn scn() -> Scenario {
        let text = r#"
name = "t3"
dt = 0.1
duration_s = 10.0
[method]
alpha = 0.95
c = 1.0
[defaults]
radius = 0.4
gamma = 1.0
u_max = 1.0
noise_mean = [0.0, 0.0]
noise_cov = [[1e-4, 0.0], [0.0, 1e-4]]
goal_tolerance = 0.05
[swap]
agents = 3
circle_radius = 2.0
"#;
        Scenario::from_toml_str(text, "test").unwrap()
    }

    /// The core of agent `k` of `s` with the test settings.
    fn core_of(s: &Scenario, k: usize, mode: AgentMode) -> AgentCore {
        AgentCore::new(s.clone(), &s.agents[k].name, mode, settings(s)).unwrap()
    }

    fn settings(s: &Scenario) -> Settings {
        Settings {
            alpha: s.method.alpha,
            c: s.method.c,
            allocation: s.method.allocation,
            share_gate: s.method.share_gate,
            sensing_range: None,
            split: s.method.split,
            relaxation: s.method.relaxation,
            own_spec: s.agents[0].spec.clone(),
            stale_timeout_s: 0.5,
            gather_timeout_s: 0.005,
        }
    }

    fn st(k: u64, dt: f64, p: Vec2) -> OdomState {
        OdomState {
            stamp_nanos: crate::world::stamp_nanos(k, dt),
            position: p,
            velocity: Vec2::zeros(),
        }
    }

    #[test]
    fn lockstep_answers_once_all_agents_of_the_step_are_in_and_equals_the_in_process_decision() {
        let s = scn();
        let world = crate::world::World::new(&s, 1);
        let obs = world.observation();
        let mut core = core_of(&s, 1, AgentMode::Lockstep);
        let t = Instant::now();
        core.on_odom(1, st(0, s.dt, obs[1].position), t);
        assert!(
            core.try_answer(t).is_none(),
            "answered before the others' odometry"
        );
        core.on_odom(0, st(0, s.dt, obs[0].position), t);
        assert!(
            core.try_answer(t + Duration::from_secs(5)).is_none(),
            "lockstep must not time out"
        );
        core.on_odom(2, st(0, s.dt, obs[2].position), t);
        let ans = core.try_answer(t).expect("all in");
        let expected = controller::act(&s, &s.method, &obs, 1);
        assert_eq!(ans.decision, expected);
        assert_eq!(ans.stamp_nanos, 0);
        assert!(core.try_answer(t).is_none(), "a step is answered only once");
    }

    #[test]
    fn a_newer_own_sample_abandons_the_unanswered_step() {
        let s = scn();
        let mut core = core_of(&s, 0, AgentMode::Lockstep);
        let t = Instant::now();
        core.on_odom(0, st(0, s.dt, Vec2::new(1.0, 0.0)), t);
        core.on_odom(0, st(1, s.dt, Vec2::new(1.0, 0.0)), t);
        core.on_odom(1, st(1, s.dt, Vec2::new(-1.0, 1.0)), t);
        core.on_odom(2, st(1, s.dt, Vec2::new(-1.0, -1.0)), t);
        let ans = core.try_answer(t).expect("step 1 complete");
        assert_eq!(ans.stamp_nanos, crate::world::stamp_nanos(1, s.dt));
    }

    #[test]
    fn realtime_answers_after_the_gather_timeout_without_a_missing_neighbour() {
        let s = scn();
        let mut core = core_of(&s, 0, AgentMode::Realtime);
        let t = Instant::now();
        for j in 0..3 {
            core.on_odom(j, st(0, s.dt, Vec2::new(j as f64, 0.0)), t);
        }
        assert!(
            core.try_answer(t).is_some(),
            "all live agents in: answer at once"
        );
        core.on_odom(0, st(1, s.dt, Vec2::new(0.0, 0.0)), t);
        core.on_odom(1, st(1, s.dt, Vec2::new(1.0, 0.0)), t);
        assert!(
            core.try_answer(t).is_none(),
            "agent 2 is live and not yet in"
        );
        let ans = core
            .try_answer(t + Duration::from_millis(10))
            .expect("gather timeout passed");
        assert_eq!(
            ans.decision.neighbours.len(),
            2,
            "agent 2 kept with its last sample"
        );
    }

    /// Realtime step 0 used to be answered after the gather timeout with whoever had been
    /// heard from (agent_k saw only agents 0..k-1). Before its first decision an agent now
    /// waits for a current odometry sample of every agent (and, with spec topics, every
    /// spec), or for the discovery grace of an open-ended crowd.
    #[test]
    fn realtime_step_0_waits_for_every_neighbour_and_its_spec_or_the_grace() {
        let s = scn();
        let make = |grace: Option<Duration>| {
            let mut core = core_of(&s, 0, AgentMode::Realtime);
            core.set_discovery(true, grace);
            core
        };
        let t = Instant::now();
        let late = t + Duration::from_secs(1);
        let mut core = make(None);
        for j in 0..2 {
            core.on_odom(j, st(0, s.dt, Vec2::new(j as f64, 0.0)), t);
        }
        core.on_spec(1, s.agents[1].spec.clone(), 0);
        assert!(
            core.try_answer(late).is_none(),
            "agent 2 never seen: no decision, however long the gather timeout has passed"
        );
        core.on_odom(2, st(0, s.dt, Vec2::new(2.0, 0.0)), late);
        assert!(core.try_answer(late).is_none(), "agent 2's spec not yet in");
        core.on_spec(2, s.agents[2].spec.clone(), 0);
        let ans = core.try_answer(late).expect("everyone seen");
        assert_eq!(ans.decision.neighbours.len(), 2);
        // An open-ended crowd: after the grace, go ahead with whoever was seen.
        let mut open = make(Some(Duration::from_millis(500)));
        open.on_odom(0, st(0, s.dt, Vec2::zeros()), t);
        open.on_odom(1, st(0, s.dt, Vec2::new(1.0, 0.0)), t);
        assert!(open.try_answer(t + Duration::from_millis(100)).is_none());
        assert!(open.try_answer(t + Duration::from_millis(600)).is_some());
    }

    #[test]
    fn own_odometry_goes_stale_after_the_timeout() {
        let s = scn();
        let mut core = core_of(&s, 0, AgentMode::Realtime);
        let t = Instant::now();
        assert!(!core.own_stale(t, t));
        assert!(
            core.own_stale(t + Duration::from_millis(600), t),
            "never received"
        );
        core.on_odom(
            0,
            st(0, s.dt, Vec2::zeros()),
            t + Duration::from_millis(600),
        );
        assert!(!core.own_stale(t + Duration::from_millis(700), t));
        assert!(core.own_stale(t + Duration::from_millis(1200), t));
    }

    #[test]
    fn odometry_older_than_the_held_sample_is_ignored_for_neighbours_and_self() {
        let s = scn();
        let mut core = core_of(&s, 0, AgentMode::Lockstep);
        let t = Instant::now();
        for j in 0..3 {
            core.on_odom(j, st(5, s.dt, Vec2::new(j as f64, 0.0)), t);
        }
        let ans = core.try_answer(t).expect("step 5 complete");
        assert_eq!(ans.stamp_nanos, crate::world::stamp_nanos(5, s.dt));
        // Sim time jumps back: a neighbour's and our own step-3 samples arrive.
        core.on_odom(1, st(3, s.dt, Vec2::new(9.0, 9.0)), t);
        core.on_odom(0, st(3, s.dt, Vec2::new(7.0, 7.0)), t);
        assert!(
            core.try_answer(t).is_none(),
            "an older own sample must not open a step"
        );
        assert_eq!(core.own_stamp(), crate::world::stamp_nanos(5, s.dt));
        let (obs, _, _) = core.observation(crate::world::stamp_nanos(5, s.dt));
        assert_eq!(
            obs[0].position,
            Vec2::new(0.0, 0.0),
            "own position rolled back"
        );
        assert_eq!(
            obs[1].position,
            Vec2::new(1.0, 0.0),
            "neighbour rolled back"
        );
        // A repeat of the answered step does not make it answer twice either.
        core.on_odom(0, st(5, s.dt, Vec2::new(0.0, 0.0)), t);
        assert!(core.try_answer(t).is_none(), "step 5 answered twice");
        // Time moving forward again is taken.
        for j in 0..3 {
            core.on_odom(j, st(6, s.dt, Vec2::new(j as f64, 1.0)), t);
        }
        assert_eq!(
            core.try_answer(t).map(|a| a.stamp_nanos),
            Some(crate::world::stamp_nanos(6, s.dt))
        );
    }

    #[test]
    fn no_stale_report_before_the_first_own_odometry_then_one_with_its_stamp() {
        let s = scn();
        let mut core = core_of(&s, 0, AgentMode::Realtime);
        let t = Instant::now();
        assert_eq!(
            core.stale_report_stamp(t + Duration::from_secs(5)),
            None,
            "a report before any own odometry could only be stamped 0"
        );
        core.on_odom(0, st(7, s.dt, Vec2::zeros()), t);
        assert_eq!(
            core.stale_report_stamp(t + Duration::from_millis(100)),
            None
        );
        assert_eq!(
            core.stale_report_stamp(t + Duration::from_secs(1)),
            Some(crate::world::stamp_nanos(7, s.dt))
        );
    }

    #[test]
    fn a_lockstep_agent_never_reports_stale_so_a_waiting_simulator_keeps_its_answer() {
        // The simulator waits for a slower agent: this one has answered step 7 and hears
        // nothing for 5 s. A zero command stamped 7 would replace its answer.
        let s = scn();
        let mut core = core_of(&s, 0, AgentMode::Lockstep);
        let t = Instant::now();
        for j in 0..3 {
            core.on_odom(j, st(7, s.dt, Vec2::new(j as f64, 0.0)), t);
        }
        assert!(core.try_answer(t).is_some(), "step 7 complete");
        assert!(core.own_stale(t + Duration::from_secs(5), t));
        assert_eq!(core.stale_report_stamp(t + Duration::from_secs(5)), None);
        // Unanswered (a neighbour's sample of step 8 is late): no zero answer either.
        core.on_odom(0, st(8, s.dt, Vec2::zeros()), t);
        assert!(
            core.try_answer(t).is_none(),
            "step 8 waits for its neighbours"
        );
        assert_eq!(core.stale_report_stamp(t + Duration::from_secs(5)), None);
        // The same agent in realtime stops, stamped with its newest own sample.
        let mut rt = core_of(&s, 0, AgentMode::Realtime);
        rt.on_odom(0, st(8, s.dt, Vec2::zeros()), t);
        assert_eq!(
            rt.stale_report_stamp(t + Duration::from_secs(5)),
            Some(crate::world::stamp_nanos(8, s.dt))
        );
    }

    #[test]
    fn own_silence_counts_only_after_the_first_sample() {
        let s = scn();
        let mut core = core_of(&s, 0, AgentMode::Realtime);
        let t = Instant::now();
        assert_eq!(
            core.own_silence(t + Duration::from_secs(60)),
            None,
            "a simulator that never started is not one that died"
        );
        core.on_odom(1, st(0, s.dt, Vec2::zeros()), t);
        assert_eq!(
            core.own_silence(t),
            None,
            "a neighbour's sample is not ours"
        );
        core.on_odom(0, st(0, s.dt, Vec2::zeros()), t);
        assert_eq!(
            core.own_silence(t + Duration::from_secs(3)),
            Some(Duration::from_secs(3))
        );
    }

    #[test]
    fn a_stale_neighbour_is_kept_where_last_seen_with_a_tighter_bound_and_higher_risk() {
        let s = scn();
        let mut core = core_of(&s, 0, AgentMode::Realtime);
        let t = Instant::now();
        let p0 = Vec2::new(0.0, 0.0);
        let p1 = Vec2::new(1.5, 0.0);
        core.on_odom(1, st(0, s.dt, p1), t);
        core.on_odom(2, st(0, s.dt, Vec2::new(-10.0, 10.0)), t);
        // 10 steps later (1 s > stale_timeout) only agents 0 and 2 are fresh.
        core.on_odom(0, st(10, s.dt, p0), t);
        core.on_odom(2, st(10, s.dt, Vec2::new(-10.0, 10.0)), t);
        let k = crate::world::stamp_nanos(10, s.dt);
        let (obs, me, _) = core.observation(k);
        assert_eq!(obs.len(), 3, "the stale neighbour is not dropped");
        assert_eq!(obs[1].position, p1, "kept at its last observed position");
        assert_eq!(obs[2].spec, s.agents[2].spec, "fresh neighbours untouched");
        let params = core.settings().method().unwrap();
        let mut fresh = obs.clone();
        fresh[1].spec = s.agents[1].spec.clone();
        let t_fresh = risk::pair_terms(&fresh[me], &fresh[1], &params);
        let t_stale = risk::pair_terms(&obs[me], &obs[1], &params);
        assert!(
            t_stale.bound < t_fresh.bound,
            "bound not tighter: {} >= {}",
            t_stale.bound,
            t_fresh.bound
        );
        assert!(t_stale.loss > t_fresh.loss, "risk not higher");
        // and the decision keeps more distance from it than from a fresh one
        let d_stale = controller::decide(&obs, me, Vec2::new(1.0, 0.0), &params);
        let d_fresh = controller::decide(&fresh, me, Vec2::new(1.0, 0.0), &params);
        assert!(
            d_stale.command.x < d_fresh.command.x,
            "{:?} vs {:?}",
            d_stale.command,
            d_fresh.command
        );
    }

    #[test]
    fn neighbour_specs_auto_switches_to_the_scenario_above_the_limit() {
        assert!(NeighbourSpecs::Auto.use_topics(6));
        assert!(NeighbourSpecs::Auto.use_topics(AUTO_SPEC_TOPICS_MAX_AGENTS));
        assert!(!NeighbourSpecs::Auto.use_topics(AUTO_SPEC_TOPICS_MAX_AGENTS + 1));
        assert!(NeighbourSpecs::Topics.use_topics(100));
        assert!(!NeighbourSpecs::Scenario.use_topics(2));
    }

    #[test]
    fn parameters_are_validated_by_name() {
        let s = scn();
        let base = settings(&s);
        assert_eq!(
            base.with("alpha", &ParameterValue::Double(0.99))
                .unwrap()
                .alpha,
            0.99
        );
        assert!(base.with("alpha", &ParameterValue::Double(1.5)).is_err());
        assert!(base.with("c", &ParameterValue::Double(-1.0)).is_err());
        assert!(base.with("gamma", &ParameterValue::Double(0.0)).is_err());
        // What a neighbour would refuse in the published spec is refused here too (the
        // pair would otherwise use two different gains), and so is a `c` no scenario may
        // have.
        let err = base
            .with("gamma", &ParameterValue::Double(1e9))
            .unwrap_err();
        assert!(err.contains("gamma"), "{err}");
        let err = base.with("c", &ParameterValue::Double(1e300)).unwrap_err();
        assert!(err.contains("c must be at most"), "{err}");
        assert!(
            base.with("share_gate", &ParameterValue::Double(0.0))
                .is_err()
        );
        assert_eq!(
            base.with("relaxation", &ParameterValue::String("uniform".into()))
                .unwrap()
                .relaxation,
            Relaxation::Uniform
        );
        let err = base
            .with("allocation", &ParameterValue::String("risk".into()))
            .unwrap_err();
        assert!(err.contains("gated") && err.contains("paper"), "{err}");
        assert!(
            base.with("allocation", &ParameterValue::String("both".into()))
                .is_err()
        );
        assert_eq!(
            base.with("allocation", &ParameterValue::String("equal".into()))
                .unwrap()
                .allocation,
            Allocation::Equal
        );
        assert_eq!(
            base.with("sensing_range", &ParameterValue::Double(0.0))
                .unwrap()
                .sensing_range,
            None
        );
        assert_eq!(
            base.with("sensing_range", &ParameterValue::Integer(3))
                .unwrap()
                .sensing_range,
            Some(3.0)
        );
        let err = base
            .with("alpha", &ParameterValue::String("x".into()))
            .unwrap_err();
        assert!(err.contains("alpha"), "{err}");
        assert!(base.with("nonsense", &ParameterValue::Double(1.0)).is_err());
        let declared: Vec<&str> = base.declarations().iter().map(|(n, _)| *n).collect();
        assert_eq!(
            declared,
            PARAMETERS.iter().map(|p| p.name).collect::<Vec<_>>()
        );
    }

    #[test]
    fn the_gamma_parameter_changes_the_own_spec_only() {
        let s = scn();
        let mut core = core_of(&s, 0, AgentMode::Lockstep);
        let next = core
            .settings()
            .with("gamma", &ParameterValue::Double(2.0))
            .unwrap();
        core.set_settings(next).unwrap();
        assert_eq!(core.own_spec().gamma, 2.0);
        let (obs, _, _) = {
            let t = Instant::now();
            for j in 0..3 {
                core.on_odom(j, st(0, s.dt, Vec2::new(j as f64, 0.0)), t);
            }
            core.observation(0)
        };
        assert_eq!(obs[0].spec.gamma, 2.0);
        assert_eq!(obs[1].spec.gamma, 1.0);
    }

    #[test]
    fn unknown_agent_name_is_refused_with_the_scenario_names() {
        let s = scn();
        let err =
            AgentCore::new(s.clone(), "agent_9", AgentMode::Lockstep, settings(&s)).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("agent_9") && msg.contains(&s.agents[0].name),
            "{msg}"
        );
    }
}
