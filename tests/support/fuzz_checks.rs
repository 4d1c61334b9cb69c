//! The properties every decoder and parser must keep on arbitrary input: never a panic,
//! and whatever is accepted is valid. Shared by the cargo-fuzz targets (`fuzz/`) and the
//! bounded property tests (`tests/fuzz_bytes.rs`), so that both check the same thing.
//!
//! Every function panics (with a message) when a property is broken: that is how a fuzz
//! target reports a finding.
#![allow(dead_code)]

use riskshare::bag::cdr;
use riskshare::bag::convert;
use riskshare::controller;
use riskshare::model::{
    AgentSpec, Decision, Dynamics, Mat2, MethodParams, NeighbourShare, QpStatus, Vec2,
};
use riskshare::msgs::{
    AccelStamped, AgentSpecMsg, Clock, Odometry, RiskStateMsg, Time, TwistStamped,
};
use riskshare::qp::Bounds;
use riskshare::scenario::Scenario;
use riskshare::snapshot::{self, Snapshot};
use riskshare::validate::{self, Limits};
use riskshare::world::World;
use serde::Serialize;
use serde::de::DeserializeOwned;

/// Decodes `bytes` as a `T`; when it decodes, encoding it again and decoding that gives
/// the same bytes (the decoder and the encoder agree on what the value is).
fn decode_stable<T: Serialize + DeserializeOwned>(bytes: &[u8]) -> Option<T> {
    let value: T = cdr::decode(bytes).ok()?;
    let again = cdr::encode(&value).expect("a decoded value re-encodes");
    let back: T = cdr::decode(&again).expect("a re-encoded value decodes");
    let twice = cdr::encode(&back).expect("re-encodes");
    assert_eq!(again, twice, "encode(decode(x)) is not stable");
    Some(value)
}

fn assert_spec_in_range(s: &AgentSpec, limits: &Limits) {
    assert!(
        s.radius > 0.0 && s.radius < limits.max_radius_m,
        "radius {}",
        s.radius
    );
    assert!(
        s.gamma > 0.0 && s.gamma <= limits.max_gamma,
        "gamma {}",
        s.gamma
    );
    assert!(
        s.u_max > 0.0 && s.u_max <= limits.max_speed_mps,
        "u_max {}",
        s.u_max
    );
    assert!(s.noise_mean.iter().all(|v| v.is_finite()), "noise_mean");
    assert!(s.noise_cov.iter().all(|v| v.is_finite()), "noise_cov");
    if let Dynamics::Double { a_max, gamma2, dt } = s.dynamics {
        assert!(
            a_max > 0.0 && a_max <= limits.max_accel_mps2,
            "a_max {a_max}"
        );
        assert!(
            gamma2 > 0.0 && gamma2 <= limits.max_gamma,
            "gamma2 {gamma2}"
        );
        assert!(dt > 0.0 && dt <= limits.max_period_s, "dt {dt}");
    }
    assert!(s.validate().is_ok(), "accepted spec fails validate");
}

fn assert_in_box(u: Vec2, u_max: f64, what: &str) {
    assert!(
        u.x.is_finite() && u.y.is_finite(),
        "{what}: non-finite command {u:?}"
    );
    assert!(
        u.x.abs() <= u_max && u.y.abs() <= u_max,
        "{what}: command {u:?} outside the box {u_max}"
    );
}

/// `nav_msgs/Odometry` bytes: an accepted state is finite and inside the limits.
pub fn cdr_odometry(bytes: &[u8]) {
    let Some(m) = decode_stable::<Odometry>(bytes) else {
        return;
    };
    let limits = Limits::default();
    if let Ok((p, v)) = validate::odometry_state(&m, &limits) {
        assert!(p.iter().chain(v.iter()).all(|x| x.is_finite()));
        assert!(p.norm() <= limits.max_position_m, "position {p:?}");
        assert!(v.norm() <= limits.max_speed_mps, "velocity {v:?}");
    }
    let _ = m.header.stamp.to_nanos();
}

/// `geometry_msgs/TwistStamped` bytes: an accepted command is finite and in the box.
pub fn cdr_twist_stamped(bytes: &[u8]) {
    let Some(m) = decode_stable::<TwistStamped>(bytes) else {
        return;
    };
    for u_max in [0.5, 1.0] {
        if let Ok(c) = validate::command(&m, u_max) {
            assert_in_box(c.velocity, u_max, "cmd_vel");
            let raw = convert::command_velocity(&m);
            assert_eq!(c.clamped, raw != c.velocity, "clamped flag");
        }
    }
    let _ = m.header.stamp.to_nanos();
}

/// `geometry_msgs/AccelStamped` bytes: an accepted acceleration is finite and inside the
/// (asymmetric) box it was checked against.
pub fn cdr_accel_stamped(bytes: &[u8]) {
    let Some(m) = decode_stable::<AccelStamped>(bytes) else {
        return;
    };
    let boxes = [
        Bounds::symmetric(4.0),
        Bounds {
            lo: Vec2::new(-4.0, -0.5),
            hi: Vec2::new(1.5, 4.0),
        },
    ];
    for bx in boxes {
        if let Ok(c) = validate::accel_command(&m, &bx) {
            let a = c.acceleration;
            assert!(a.x.is_finite() && a.y.is_finite(), "cmd_accel {a:?}");
            assert!(bx.contains(a, 0.0), "cmd_accel {a:?} outside {bx:?}");
            let raw = convert::command_acceleration(&m);
            assert_eq!(c.clamped, raw != a, "clamped flag");
        }
    }
    let _ = m.header.stamp.to_nanos();
}

/// `riskshare_msgs/AgentSpec` bytes: an accepted spec is in range, and the bag's
/// conversion agrees with the validator.
pub fn cdr_agent_spec(bytes: &[u8]) {
    let Some(m) = decode_stable::<AgentSpecMsg>(bytes) else {
        return;
    };
    if let Ok(s) = &validate::agent_spec(&m) {
        assert_spec_in_range(s, &Limits::default());
    }
}

/// `riskshare_msgs/RiskState` bytes: turning one into a decision never panics, and an
/// accepted one has one neighbour per id.
pub fn cdr_risk_state(bytes: &[u8]) {
    let Some(m) = decode_stable::<RiskStateMsg>(bytes) else {
        return;
    };
    let names = ["agent_0", "agent_1", "a", ""];
    let index_of = |n: &str| names.iter().position(|m| *m == n);
    if let Ok(d) = convert::decision_from_risk_state(&m, index_of) {
        assert_eq!(d.neighbours.len(), m.neighbour_ids.len());
    }
}

/// `rosgraph_msgs/Clock` bytes: any decoded time converts to nanoseconds.
pub fn cdr_clock(bytes: &[u8]) {
    if let Some(m) = decode_stable::<Clock>(bytes) {
        let _ = m.clock.to_nanos();
    }
}

/// Scenario TOML: an accepted scenario is valid, and a small one runs a few steps with
/// finite states and commands inside every agent's box.
pub fn scenario_toml(text: &str) {
    let Ok(scn) = Scenario::from_toml_str(text, "<fuzz>") else {
        return;
    };
    assert!(scn.dt.is_finite() && scn.dt > 0.0, "dt {}", scn.dt);
    assert!(scn.max_steps >= 1);
    assert!(!scn.agents.is_empty());
    let limits = Limits::default();
    assert!(scn.method.c <= limits.max_offset, "c {}", scn.method.c);
    for a in &scn.agents {
        assert_spec_in_range(&a.spec, &limits);
        assert!(
            a.start
                .iter()
                .chain(a.start_velocity.iter())
                .all(|v| v.is_finite())
                && a.start.norm() <= limits.max_position_m
                && a.start_velocity.norm() <= limits.max_speed_mps,
            "{}: start {:?} {:?}",
            a.name,
            a.start,
            a.start_velocity
        );
    }
    if scn.agents.len() > 8 {
        return;
    }
    let scn = scn.for_trial(7);
    let mut world = World::new(&scn, 7);
    for _ in 0..3 {
        if world.done() {
            break;
        }
        let obs = world.observation();
        let commands: Vec<Vec2> = (0..obs.len())
            .map(|i| {
                let d = controller::act(&scn, &scn.method, &obs, i);
                let name = &scn.agents[i].name;
                assert_in_box(d.command, obs[i].spec.u_max, name);
                assert!(
                    d.risk.is_finite() && d.risk >= 0.0,
                    "{name}: risk {}",
                    d.risk
                );
                for n in &d.neighbours {
                    assert!((0.0..=1.0).contains(&n.share), "{name}: share {}", n.share);
                }
                d.command
            })
            .collect();
        world.integrate(&commands);
    }
    let _ = world.all_arrived();
}

/// Snapshot JSON (`riskshare step`): an accepted snapshot gives one finite, in-box
/// command per agent from both the decentralized and the centralized controller.
pub fn snapshot_json(text: &str) {
    let Ok(snap) = Snapshot::from_json(text) else {
        return;
    };
    let Ok(resolved) = snap.resolve() else {
        return;
    };
    if resolved.agents.len() > 8 {
        return;
    }
    for centralized in [false, true] {
        let out = snapshot::step(&snap, centralized).expect("a resolved snapshot steps");
        assert_eq!(out.agents.len(), resolved.agents.len());
        for (answer, obs) in out.agents.iter().zip(&resolved.agents) {
            let u = Vec2::new(answer.command[0], answer.command[1]);
            assert_in_box(u, obs.spec.u_max, &answer.id);
            if let Some(r) = answer.risk {
                assert!(r.is_finite() && r >= 0.0, "{}: risk {r}", answer.id);
            }
            for (other, w) in answer.shares.iter().flatten() {
                assert!(
                    (0.0..=1.0).contains(w),
                    "{} -> {other}: share {w}",
                    answer.id
                );
            }
        }
    }
}

/// A check over bytes.
pub type Check = fn(&[u8]);

/// Every CDR fuzz target: its name, its check and one valid encoding of its message
/// type (the seed of its corpus and the start of the mutation tests).
pub fn cdr_samples() -> Vec<(&'static str, Check, Vec<u8>)> {
    let spec = AgentSpec {
        radius: 0.4,
        gamma: 1.0,
        u_max: 1.0,
        noise_mean: Vec2::new(0.01, 0.0),
        noise_cov: Mat2::new(1e-4, 1e-5, 1e-5, 2e-4),
        dynamics: Default::default(),
    };
    let decision = Decision {
        command: Vec2::new(0.3, -0.2),
        nominal: Vec2::new(1.0, 0.0),
        risk: 2.5,
        neighbours: vec![
            NeighbourShare {
                id: 0,
                risk: 1.0,
                share: 0.3,
                bound: 1.5,
                allowance: 0.45,
            },
            NeighbourShare {
                id: 2,
                risk: 4.0,
                share: 0.8,
                bound: -0.5,
                allowance: -0.4,
            },
        ]
        .into(),
        status: QpStatus::Relaxed,
        method: Some(MethodParams::default()),
        observed: Default::default(),
    };
    let names = vec!["agent_0".to_string(), "a".into(), "agent_1".into()];
    let enc = |r: Result<Vec<u8>, cdr::CdrError>| r.expect("a valid message encodes");
    vec![
        (
            "cdr_odometry",
            cdr_odometry as Check,
            enc(cdr::encode(&convert::odometry(
                "agent_0",
                1_500_000_000,
                Vec2::new(1.0, -2.0),
                Vec2::new(0.5, 0.25),
            ))),
        ),
        (
            "cdr_twist_stamped",
            cdr_twist_stamped,
            enc(cdr::encode(&convert::command(
                7_000_000,
                Vec2::new(0.25, -0.75),
            ))),
        ),
        (
            "cdr_accel_stamped",
            cdr_accel_stamped,
            enc(cdr::encode(&convert::accel_command(
                7_000_000,
                Vec2::new(1.25, -3.5),
            ))),
        ),
        (
            "cdr_agent_spec",
            cdr_agent_spec,
            enc(cdr::encode(&convert::spec_msg("agent_0", 0, &spec))),
        ),
        (
            "cdr_agent_spec:double_integrator",
            cdr_agent_spec,
            enc(cdr::encode(&convert::spec_msg(
                "V1",
                0,
                &AgentSpec {
                    dynamics: Dynamics::Double {
                        a_max: 4.0,
                        gamma2: 1.0,
                        dt: 0.05,
                    },
                    ..spec.clone()
                },
            ))),
        ),
        (
            "cdr_risk_state",
            cdr_risk_state,
            enc(cdr::encode(&convert::risk_state(
                "a", 42, &decision, &names, 3.5,
            ))),
        ),
        (
            "cdr_clock",
            cdr_clock,
            enc(cdr::encode(&Clock {
                clock: Time { sec: 3, nanosec: 7 },
            })),
        ),
    ]
}

/// A valid three-agent snapshot (`riskshare step` input).
pub const SNAPSHOT: &str = r#"{"params": {"gamma": 1.0, "radius": 0.3, "alpha": 0.95, "c": 1.0,
  "noise_mean": [0, 0], "noise_cov": [[0.01, 0], [0, 0.01]], "u_max": 1.0, "allocation": "gated"},
 "agents": [
  {"id": "a0", "position": [0, 0], "velocity": [0.1, 0], "nominal": [1, 0],
   "gamma": 2.0, "radius": 0.2, "u_max": 1.5},
  {"id": "a1", "position": [1, 0], "velocity": [-0.1, 0], "nominal": [-1, 0]},
  {"id": "a2", "position": [0.5, 0.6], "velocity": [0, -0.1], "nominal": [0, -1]}]}"#;
