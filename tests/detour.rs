//! The nominal layer's detour rule (`right_hand = "detour"`, docs/method.md section 7):
//! the goal direction turned clockwise, by the least angle, out of the contact cones of
//! the neighbours that block it; and what it buys a crowd.

use proptest::prelude::*;
use riskshare::model::{AgentObs, AgentSpec, Mat2, Vec2};
use riskshare::nominal::detour;
use riskshare::runner::{ControllerKind, run_trial};
use riskshare::scenario::Scenario;
use riskshare::world::NullSink;
use std::f64::consts::PI;

fn body(id: usize, x: f64, y: f64, radius: f64) -> AgentObs {
    AgentObs {
        id,
        position: Vec2::new(x, y),
        velocity: Vec2::zeros(),
        spec: AgentSpec {
            radius,
            gamma: 1.0,
            u_max: 1.0,
            noise_mean: Vec2::zeros(),
            noise_cov: Mat2::identity() * 1e-4,
            dynamics: Default::default(),
        },
    }
}

/// The signed angle (counter-clockwise positive) from `a` to `b`.
fn angle(a: Vec2, b: Vec2) -> f64 {
    (a.x * b.y - a.y * b.x).atan2(a.dot(&b))
}

const EAST: Vec2 = Vec2::new(1.0, 0.0);

#[test]
fn a_clear_goal_direction_needs_no_detour() {
    // A neighbour behind, one far ahead (beyond the blocked distance) and one ahead but
    // well off the line: none of them is in the way.
    let agents = [
        body(0, 0.0, 0.0, 0.4),
        body(1, -1.0, 0.0, 0.4),
        body(2, 3.0, 0.0, 0.4),
        body(3, 1.0, 1.6, 0.4),
    ];
    assert_eq!(detour(&agents, 0, EAST, 10.0, 1.0), None);
}

#[test]
fn a_neighbour_at_contact_straight_ahead_turns_the_heading_right_by_its_contact_cone() {
    // Surface distance 0.1 m (under half the blocked distance: the full cone). The
    // least clockwise heading that misses the neighbour's disc grown by our radius is
    // tangent to it: asin(0.8 / 0.9) to the right.
    let agents = [body(0, 0.0, 0.0, 0.4), body(1, 0.9, 0.0, 0.4)];
    let h = detour(&agents, 0, EAST, 10.0, 1.0).expect("blocked ahead");
    assert!((h.norm() - 1.0).abs() < 1e-12);
    let expected = -(0.8f64 / 0.9).asin();
    assert!(
        (angle(EAST, h) - expected).abs() < 1e-6,
        "{}",
        angle(EAST, h)
    );
}

#[test]
fn a_neighbour_beyond_the_goal_does_not_block() {
    // The goal is 0.5 m ahead; the neighbour's surface is 0.6 m away.
    let agents = [body(0, 0.0, 0.0, 0.4), body(1, 1.4, 0.0, 0.4)];
    assert_eq!(detour(&agents, 0, EAST, 0.5, 1.0), None);
    assert!(detour(&agents, 0, EAST, 5.0, 1.0).is_some());
}

#[test]
fn a_gap_too_narrow_to_pass_counts_as_a_wall_even_where_the_cones_have_narrowed() {
    // Two neighbours ahead, 1.4 m apart: our disc (0.8 m across) does not fit between
    // discs of 0.4 m radius. At contact their cones would cover the gap by themselves;
    // here their surfaces are 0.77 m away, past half the blocked distance, so their
    // cones have narrowed (weight 2 (1 - 0.77 / 1)) and leave the goal direction, straight
    // through the gap, uncovered. The gap itself is blocked: the detour turns to the
    // clockwise edge of the right-hand neighbour's narrowed cone.
    let agents = [
        body(0, 0.0, 0.0, 0.4),
        body(1, 1.4, 0.7, 0.4),
        body(2, 1.4, -0.7, 0.4),
    ];
    let right = Vec2::new(1.4, -0.7);
    let weight = 2.0 * (1.0 - (right.norm() - 0.8) / 1.0);
    let half = (0.8 / right.norm()).asin() * weight;
    let bearing = right.y.atan2(right.x);
    assert!(bearing + half < 0.0, "the cones alone leave the gap open");
    let h = detour(&agents, 0, EAST, 10.0, 1.0).expect("walled in");
    assert!(
        (angle(EAST, h) - (bearing - half)).abs() < 1e-6,
        "heading at {} rad, expected the cone's edge at {}",
        angle(EAST, h),
        bearing - half
    );
    // A gap of 3 m lets the goal direction through.
    let wide = [
        body(0, 0.0, 0.0, 0.4),
        body(1, 1.4, 1.5, 0.4),
        body(2, 1.4, -1.5, 0.4),
    ];
    assert_eq!(detour(&wide, 0, EAST, 10.0, 1.0), None);
}

#[test]
fn an_agent_walled_in_on_every_side_keeps_its_goal_direction() {
    let mut agents = vec![body(0, 0.0, 0.0, 0.4)];
    for k in 0..8 {
        let th = k as f64 * PI / 4.0;
        agents.push(body(k + 1, 0.85 * th.cos(), 0.85 * th.sin(), 0.4));
    }
    assert_eq!(detour(&agents, 0, EAST, 10.0, 1.0), None);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// Whatever the neighbours, a detour is a unit heading clockwise of the goal
    /// direction that no blocking neighbour's (weighted) contact cone contains, and every
    /// heading strictly between the goal direction and it is blocked: the turn is the
    /// least one. Checked against the cones computed here from method.md's definition
    /// (full width up to half the blocked distance, then narrowing linearly to zero),
    /// with every pair of neighbours far enough apart to pass between (so that only
    /// cones block).
    #[test]
    fn a_detour_is_the_least_clockwise_turn_out_of_every_blocking_cone(
        raw in prop::collection::vec((-2.0f64..2.0, -2.0f64..2.0, 0.2f64..0.5), 1..6),
        heading_angle in -PI..PI,
        radius in 0.2f64..0.5,
    ) {
        let blocked_distance = 1.0;
        let mut agents = vec![body(0, 0.0, 0.0, radius)];
        for (k, (x, y, r)) in raw.iter().enumerate() {
            agents.push(body(k + 1, *x, *y, *r));
        }
        // Keep the configurations the cone-only reference covers: no overlaps, and every
        // pair of neighbours with room for our disc between them.
        for a in 1..agents.len() {
            let pa = agents[a].position;
            prop_assume!(pa.norm() > agents[a].spec.radius + radius + 1e-3);
            for b in a + 1..agents.len() {
                let pb = agents[b].position;
                prop_assume!(
                    (pa - pb).norm()
                        >= agents[a].spec.radius + agents[b].spec.radius + 2.0 * radius + 1e-3
                );
            }
        }
        let heading = Vec2::new(heading_angle.cos(), heading_angle.sin());
        // Reference cones (signed angles from the heading).
        let cones: Vec<(f64, f64)> = agents[1..]
            .iter()
            .filter_map(|o| {
                let rel = o.position;
                let dist = rel.norm();
                let reach = radius + o.spec.radius;
                let surface = dist - reach;
                if surface >= blocked_distance {
                    return None;
                }
                let weight = (2.0 * (1.0 - surface / blocked_distance)).min(1.0);
                Some((angle(heading, rel), (reach / dist).min(1.0).asin() * weight))
            })
            .collect();
        let blocked = |psi: f64| {
            cones.iter().any(|&(c, h)| {
                let d = (psi - c + PI).rem_euclid(2.0 * PI) - PI;
                d.abs() < h - 1e-9
            })
        };
        match detour(&agents, 0, heading, 100.0, blocked_distance) {
            None => {
                // Clear, or blocked all the way round.
                let all_round = (0..720).all(|k| blocked(-(k as f64) * PI / 360.0));
                prop_assert!(!blocked(0.0) || all_round);
            }
            Some(h) => {
                prop_assert!((h.norm() - 1.0).abs() < 1e-9);
                let mut turn = angle(heading, h);
                if turn > 1e-12 {
                    turn -= 2.0 * PI;
                }
                prop_assert!(turn < 0.0, "a detour turns clockwise: {}", turn);
                prop_assert!(!blocked(turn), "the detour heading is in a cone");
                // Every heading on the way there (sampled) is blocked.
                for k in 1..200 {
                    let psi = turn * k as f64 / 200.0;
                    let on_edge = cones.iter().any(|&(c, hw)| {
                        let d = (psi - c + PI).rem_euclid(2.0 * PI) - PI;
                        (d.abs() - hw).abs() < 1e-6
                    });
                    prop_assert!(blocked(psi) || on_edge, "a shorter turn {} was clear", psi);
                }
            }
        }
    }
}

fn crowd(agents: usize) -> Scenario {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/crowd.toml");
    let scn = match Scenario::from_file(std::path::Path::new(path)) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    match scn.with_agents(agents) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn crowd_layouts_are_drawn_per_trial_and_reproducible() {
    let scn = crowd(50);
    let (a, b, again) = (scn.for_trial(1), scn.for_trial(2), scn.for_trial(1));
    assert_eq!(a.agents, again.agents);
    assert_ne!(a.agents[0].start, b.agents[0].start);
    // The scenario's own seed gives the layout it was built with.
    assert_eq!(scn.for_trial(scn.seed).agents, scn.agents);
}

#[test]
fn a_crowd_of_150_with_the_detour_rule_arrives_without_a_violation() {
    // Three different crowds (the layouts are drawn per trial). With the `blocked` rule
    // two of these three end at the step limit with agents wedged between parked ones.
    let scn = crowd(150);
    for seed in 1..=3 {
        let summary = match run_trial(&scn, ControllerKind::Risk, seed, &mut NullSink) {
            Ok(s) => s,
            Err(e) => panic!("{e}"),
        };
        assert_eq!(summary.violations, 0, "seed {seed}");
        assert!(
            summary.completion_time_s.is_some(),
            "seed {seed}: the crowd did not arrive within {} steps",
            summary.steps
        );
    }
}
