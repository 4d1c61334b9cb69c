//! The decision of one agent, and the centralized baseline.
//!
//! [`decide`] is the paper's Algorithm 1 for one agent `i`: evaluate every pairwise loss
//! among the agents it observes (each unordered pair once: `L_jk = L_kj`), aggregate the
//! risks, take the share `w_ij` of every pairwise constraint, and solve
//! `min |u_i - ubar_i|^2` s.t. `-2 d_ij^T u_i <= w_ij b_ij` and the box (method.md,
//! "The decentralized controller"). [`act`] puts the nominal controller in front of it:
//! it is the one per-agent policy that the in-process runner, `riskshare step` and the
//! agent node all call.

use crate::model::{AgentObs, Allocation, Decision, MethodParams, NeighbourShare, QpStatus, Vec2};
use crate::qp::{self, ClarabelOutcome, HalfPlane, QpProblem};
use crate::risk::{self, pair_terms};
use crate::scenario::Scenario;

/// Which solver decides the per-agent QP.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Solver {
    /// The exact 2-variable solver (the default; Clarabel only for the relaxation).
    Exact,
    /// Clarabel for every solve (the reference; slow).
    Clarabel,
}

/// Buffers reused across decisions so that the hot path does not allocate.
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    visible: Vec<usize>,
    risks: Vec<f64>,
    bounds: Vec<f64>,
    rows: Vec<HalfPlane>,
}

/// One agent's decision with the exact solver (see [`decide_with`]).
pub fn decide(agents: &[AgentObs], me: usize, nominal: Vec2, params: &MethodParams) -> Decision {
    decide_with(
        agents,
        me,
        nominal,
        params,
        Solver::Exact,
        &mut Workspace::default(),
    )
}

/// One agent's decision: agent `agents[me]` filters `nominal` given what it observes.
///
/// `agents` holds everyone the agent observes, itself included. With a sensing range,
/// agents farther than the range from `agents[me]` are neither counted in any risk nor
/// constrained against. The command is always finite and inside the agent's box.
pub fn decide_with(
    agents: &[AgentObs],
    me: usize,
    nominal: Vec2,
    params: &MethodParams,
    solver: Solver,
    ws: &mut Workspace,
) -> Decision {
    let this = &agents[me];
    ws.visible.clear();
    match params.sensing_range {
        Some(range) => {
            let r2 = range * range;
            ws.visible.extend(
                (0..agents.len()).filter(|&k| {
                    k == me || (agents[k].position - this.position).norm_squared() <= r2
                }),
            );
        }
        None => ws.visible.extend(0..agents.len()),
    }
    let n = ws.visible.len();
    let me_v = ws.visible.iter().position(|&k| k == me).unwrap_or_default();
    ws.risks.clear();
    ws.risks.resize(n, 0.0);
    ws.bounds.clear();
    ws.bounds.resize(n, 0.0);
    // Every unordered pair once; the pairs with `me` also give the constraint bound.
    for a in 0..n {
        let oa = &agents[ws.visible[a]];
        for b in a + 1..n {
            let t = pair_terms(oa, &agents[ws.visible[b]], params);
            ws.risks[a] += t.loss;
            ws.risks[b] += t.loss;
            if a == me_v {
                ws.bounds[b] = t.bound;
            } else if b == me_v {
                ws.bounds[a] = t.bound;
            }
        }
    }
    let risk_me = ws.risks[me_v];
    let mut neighbours = Vec::with_capacity(n.saturating_sub(1));
    ws.rows.clear();
    for k in 0..n {
        if k == me_v {
            continue;
        }
        let other = &agents[ws.visible[k]];
        let w = risk::share(risk_me, ws.risks[k], params.allocation);
        let d = this.position - other.position;
        ws.rows.push(HalfPlane {
            a: -2.0 * d,
            b: w * ws.bounds[k],
        });
        neighbours.push(NeighbourShare {
            id: other.id,
            risk: ws.risks[k],
            share: w,
        });
    }
    let u_max = this.spec.u_max;
    let exact = match solver {
        Solver::Exact => qp::solve_exact(nominal, &ws.rows, u_max),
        Solver::Clarabel => {
            let (outcome, x) = qp::solve_clarabel(&qp::agent_problem(nominal, &ws.rows, u_max));
            (outcome == ClarabelOutcome::Solved)
                .then(|| qp::clamp_box(Vec2::new(x[0], x[1]), u_max))
        }
    };
    let (command, status) = match exact {
        Some(u) => (u, QpStatus::Optimal),
        None => (
            qp::solve_relaxed(nominal, &ws.rows, u_max),
            QpStatus::Relaxed,
        ),
    };
    Decision {
        command: finite_or_zero(command, u_max),
        nominal,
        risk: risk_me,
        neighbours,
        status,
    }
}

/// The last line of defence: a non-finite command becomes zero, and every command is
/// clamped to the box.
fn finite_or_zero(u: Vec2, u_max: f64) -> Vec2 {
    if u.x.is_finite() && u.y.is_finite() && u_max.is_finite() {
        qp::clamp_box(u, u_max)
    } else {
        Vec2::zeros()
    }
}

/// The per-agent policy: the scenario's nominal controller for `agents[me]`, filtered by
/// [`decide`]. Every decentralized decision in the product goes through here.
pub fn act(scn: &Scenario, params: &MethodParams, agents: &[AgentObs], me: usize) -> Decision {
    act_with(scn, params, agents, me, &mut Workspace::default())
}

/// [`act`] with a reusable [`Workspace`].
pub fn act_with(
    scn: &Scenario,
    params: &MethodParams,
    agents: &[AgentObs],
    me: usize,
    ws: &mut Workspace,
) -> Decision {
    let nominal = crate::nominal::nominal(scn, agents, me);
    decide_with(agents, me, nominal, params, Solver::Exact, ws)
}

/// The centralized baseline: one QP over all `2N` velocities,
/// `min sum_i |u_i - ubar_i|^2` s.t. `-2 d_ij^T (u_i - u_j) <= b_ij` for every pair and
/// every box (method.md). When infeasible, the pairwise rows are relaxed as in the
/// per-agent case and every decision is marked `relaxed`.
///
/// Risks are reported for diagnostics; there are no shares.
pub fn centralized_decide(
    agents: &[AgentObs],
    nominals: &[Vec2],
    params: &MethodParams,
) -> Vec<Decision> {
    let n = agents.len();
    let mut problem = QpProblem::new(2 * n);
    for (i, nom) in nominals.iter().enumerate() {
        problem.targets[2 * i] = nom.x;
        problem.targets[2 * i + 1] = nom.y;
    }
    let mut risks = vec![0.0; n];
    for a in 0..n {
        for b in a + 1..n {
            let t = pair_terms(&agents[a], &agents[b], params);
            risks[a] += t.loss;
            risks[b] += t.loss;
            let norm = 2.0 * t.d.norm();
            if norm < 1e-14 {
                problem.push_row(&[], t.bound);
                continue;
            }
            // -2 d^T (u_a - u_b) <= b, normalized by |2 d|.
            let g = -2.0 * t.d / norm;
            problem.push_row(
                &[
                    (2 * a, g.x),
                    (2 * a + 1, g.y),
                    (2 * b, -g.x),
                    (2 * b + 1, -g.y),
                ],
                t.bound / norm,
            );
        }
    }
    let pair_rows = problem.rhs.len();
    for (i, a) in agents.iter().enumerate() {
        qp::push_box(&mut problem, 2 * i, a.spec.u_max);
    }
    let (mut outcome, mut x) = qp::solve_clarabel(&problem);
    let mut status = QpStatus::Optimal;
    if outcome != ClarabelOutcome::Solved {
        status = QpStatus::Relaxed;
        (outcome, x) = qp::solve_clarabel(&qp::relax_rows(&problem, pair_rows));
    }
    (0..n)
        .map(|i| {
            let u_max = agents[i].spec.u_max;
            let command = if outcome == ClarabelOutcome::Solved {
                finite_or_zero(Vec2::new(x[2 * i], x[2 * i + 1]), u_max)
            } else {
                qp::clamp_box(nominals[i], u_max)
            };
            Decision {
                command,
                nominal: nominals[i],
                risk: risks[i],
                neighbours: Vec::new(),
                status,
            }
        })
        .collect()
}

/// The centralized baseline with every agent's nominal from the scenario.
pub fn centralized(scn: &Scenario, params: &MethodParams, agents: &[AgentObs]) -> Vec<Decision> {
    let nominals: Vec<Vec2> = (0..agents.len())
        .map(|i| crate::nominal::nominal(scn, agents, i))
        .collect();
    centralized_decide(agents, &nominals, params)
}

/// The parameters a controller kind runs with: the scenario's, with the allocation set.
pub fn params_for(scn: &Scenario, allocation: Allocation) -> MethodParams {
    let mut p = scn.method.clone();
    p.allocation = allocation;
    p
}
