//! `riskshare step` against an independent reference of method.md (both editions) on
//! random snapshots of 2-10 heterogeneous agents, for every share rule (paper, gated,
//! equal), split (world, relative, relclip), relaxation (uniform, staged), with and
//! without a sensing range: risks and shares to 1e-6 relative, commands to 1e-5,
//! statuses equal. A third of the cases are the first edition exactly (paper, world,
//! uniform relaxation, full observation), so that it keeps behaving as before.
//!
//! The reference here shares no code with the product: it computes `k_alpha` by
//! bisection on a numerically integrated normal CDF, the pairwise terms with plain
//! arrays, and the QP by enumerating every candidate active set of the 2-D problem.
//! Relaxed decisions are compared with relaxations built directly on Clarabel's API.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde_json::{Value, json};
use std::io::Write;
use std::process::{Command, Stdio};

fn pdf(z: f64) -> f64 {
    (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt()
}

/// Phi(z) by composite Simpson integration of the pdf from -12.
fn cdf(z: f64) -> f64 {
    let (a, n) = (-12.0, 20_000);
    let h = (z - a) / n as f64;
    let mut s = pdf(a) + pdf(z);
    for k in 1..n {
        s += pdf(a + k as f64 * h) * if k % 2 == 1 { 4.0 } else { 2.0 };
    }
    s * h / 3.0
}

fn k_alpha(alpha: f64) -> f64 {
    let (mut lo, mut hi) = (-10.0, 10.0);
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if cdf(mid) < alpha { lo = mid } else { hi = mid }
    }
    pdf(0.5 * (lo + hi)) / (1.0 - alpha)
}

#[derive(Clone, Debug)]
struct A {
    x: [f64; 2],
    v: [f64; 2],
    nom: [f64; 2],
    rho: f64,
    gamma: f64,
    umax: f64,
    mu: [f64; 2],
    s: [[f64; 2]; 2],
}

/// (loss, bound) of the pair (i, j), written from method.md.
fn pair(i: &A, j: &A, ka: f64, c: f64) -> (f64, f64) {
    let d = [i.x[0] - j.x[0], i.x[1] - j.x[1]];
    let r = i.rho + j.rho;
    let g = i.gamma.min(j.gamma);
    let h = d[0] * d[0] + d[1] * d[1] - r * r;
    let m = d[0] * (i.mu[0] - j.mu[0]) + d[1] * (i.mu[1] - j.mu[1]);
    let mut s2 = 0.0;
    for a in 0..2 {
        for b in 0..2 {
            s2 += d[a] * (i.s[a][b] + j.s[a][b]) * d[b];
        }
    }
    let cvar = -m + s2.max(0.0).sqrt() * ka;
    let dv = d[0] * (i.v[0] - j.v[0]) + d[1] * (i.v[1] - j.v[1]);
    let loss = (-2.0 * dv + 2.0 * cvar - g * h + c).max(0.0);
    (loss, g * h - 2.0 * cvar)
}

/// min |u - t|^2 over { a.u <= b } by enumerating candidate active sets; None if empty.
fn brute_qp(t: [f64; 2], rows: &[([f64; 2], f64)]) -> Option<[f64; 2]> {
    let feas = |u: [f64; 2]| {
        rows.iter().all(|(a, b)| {
            let n = (a[0] * a[0] + a[1] * a[1]).sqrt();
            n == 0.0 && *b >= -1e-9 || n > 0.0 && (a[0] * u[0] + a[1] * u[1] - b) / n <= 1e-9
        })
    };
    let mut cands = vec![t];
    for (a, b) in rows {
        let nn = a[0] * a[0] + a[1] * a[1];
        if nn > 0.0 {
            let k = (a[0] * t[0] + a[1] * t[1] - b) / nn;
            cands.push([t[0] - k * a[0], t[1] - k * a[1]]);
        }
    }
    for p in 0..rows.len() {
        for q in p + 1..rows.len() {
            let ((a1, b1), (a2, b2)) = (rows[p], rows[q]);
            let det = a1[0] * a2[1] - a1[1] * a2[0];
            if det.abs() > 1e-12 {
                cands.push([
                    (b1 * a2[1] - b2 * a1[1]) / det,
                    (a1[0] * b2 - a2[0] * b1) / det,
                ]);
            }
        }
    }
    cands.into_iter().filter(|&u| feas(u)).min_by(|u, w| {
        let f = |z: &[f64; 2]| (z[0] - t[0]).powi(2) + (z[1] - t[1]).powi(2);
        f(u).total_cmp(&f(w))
    })
}

/// The relaxation of method.md on Clarabel directly: box hard, one slack per CBF row
/// with linear cost `cost[k]` (`None`: the row stays hard) and weight 1e-6.
fn clarabel_relaxed(
    t: [f64; 2],
    rows: &[([f64; 2], f64)],
    cost: &[Option<f64>],
    umax: f64,
) -> [f64; 2] {
    let soft: Vec<usize> = (0..rows.len()).filter(|&k| cost[k].is_some()).collect();
    let m = soft.len();
    let n = 2 + m;
    let mut pd = vec![2.0, 2.0];
    pd.extend(std::iter::repeat_n(2e-6, m));
    let p = CscMatrix::new_from_triplets(n, n, (0..n).collect(), (0..n).collect(), pd);
    let mut q = vec![-2.0 * t[0], -2.0 * t[1]];
    q.extend(soft.iter().map(|&k| cost[k].unwrap_or(0.0)));
    let (mut ri, mut ci, mut vi, mut rhs) = (vec![], vec![], vec![], vec![]);
    let mut row = 0;
    for (k, (a, b)) in rows.iter().enumerate() {
        let nn = (a[0] * a[0] + a[1] * a[1]).sqrt();
        for (col, val) in [(0, a[0] / nn), (1, a[1] / nn)] {
            ri.push(row);
            ci.push(col);
            vi.push(val);
        }
        if let Some(s) = soft.iter().position(|&x| x == k) {
            ri.push(row);
            ci.push(2 + s);
            vi.push(-1.0);
        }
        rhs.push(b / nn);
        row += 1;
    }
    for col in 0..2 {
        for sign in [1.0, -1.0] {
            ri.push(row);
            ci.push(col);
            vi.push(sign);
            rhs.push(umax);
            row += 1;
        }
    }
    for k in 0..m {
        ri.push(row);
        ci.push(2 + k);
        vi.push(-1.0);
        rhs.push(0.0);
        row += 1;
    }
    let a = CscMatrix::new_from_triplets(row, n, ri, ci, vi);
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(1e-11)
        .tol_gap_rel(1e-11)
        .tol_feas(1e-11)
        .max_iter(400)
        .presolve_enable(false)
        .build()
        .expect("settings");
    let mut s =
        DefaultSolver::new(&p, &q, &a, &rhs, &[NonnegativeConeT(row)], settings).expect("solver");
    s.solve();
    [s.solution.x[0], s.solution.x[1]]
}

/// The method's choices of one snapshot.
#[derive(Clone, Copy, Debug)]
struct Rules {
    alpha: f64,
    c: f64,
    rule: &'static str,
    split: &'static str,
    staged: bool,
    gate: f64,
    range: Option<f64>,
}

/// The slack cost per m/s of violation of a row whose normalized pair bound is `beta`
/// (README, "Infeasibility"): 1e4 (2 + beta) / (1 + beta) outside the buffer, 1e4 (2 -
/// beta) inside it.
fn urgency(beta: f64) -> f64 {
    1e4 * if beta >= 0.0 {
        (2.0 + beta) / (1.0 + beta)
    } else {
        2.0 - beta
    }
}

fn random_snapshot(rng: &mut StdRng, first_edition: bool) -> (Value, Vec<A>, Rules) {
    let n = rng.random_range(2..=10);
    let alpha = rng.random_range(0.5..0.999);
    let c = rng.random_range(0.0..3.0);
    let rules = if first_edition {
        Rules {
            alpha,
            c,
            rule: "paper",
            split: "world",
            staged: false,
            gate: 0.1,
            range: None,
        }
    } else {
        Rules {
            alpha,
            c,
            rule: ["paper", "gated", "equal"][rng.random_range(0..3)],
            split: ["world", "relative", "relclip"][rng.random_range(0..3)],
            staged: rng.random_bool(0.7),
            gate: 10f64.powf(rng.random_range(-2.0..1.0)),
            range: rng.random_bool(0.4).then(|| rng.random_range(1.0..8.0)),
        }
    };
    let (rho0, g0, u0, s0) = (0.3, 1.0, 1.0, 0.01);
    let spread = rng.random_range(1.0..6.0);
    let mut agents = vec![];
    let mut js = vec![];
    for k in 0..n {
        let mut a = A {
            x: [
                rng.random_range(-spread..spread),
                rng.random_range(-spread..spread),
            ],
            v: [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)],
            nom: [rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5)],
            rho: rho0,
            gamma: g0,
            umax: u0,
            mu: [0.0, 0.0],
            s: [[s0, 0.0], [0.0, s0]],
        };
        let mut j =
            json!({"id": format!("a{k}"), "position": a.x, "velocity": a.v, "nominal": a.nom});
        if rng.random_bool(0.6) {
            a.rho = rng.random_range(0.1..0.6);
            j["radius"] = json!(a.rho);
        }
        if rng.random_bool(0.6) {
            a.gamma = rng.random_range(0.2..3.0);
            j["gamma"] = json!(a.gamma);
        }
        if rng.random_bool(0.6) {
            a.umax = rng.random_range(0.3..2.0);
            j["u_max"] = json!(a.umax);
        }
        if rng.random_bool(0.4) {
            a.mu = [rng.random_range(-0.2..0.2), rng.random_range(-0.2..0.2)];
            j["noise_mean"] = json!(a.mu);
        }
        if rng.random_bool(0.5) {
            let (sx, sy, r): (f64, f64, f64) = (
                rng.random_range(0.001..0.1),
                rng.random_range(0.001..0.1),
                rng.random_range(-0.9..0.9),
            );
            let xy = r * (sx * sy).sqrt();
            a.s = [[sx, xy], [xy, sy]];
            j["noise_cov"] = json!(a.s);
        }
        agents.push(a);
        js.push(j);
    }
    let mut doc = json!({
        "params": {"gamma": g0, "radius": rho0, "alpha": alpha, "c": c,
                   "noise_mean": [0.0, 0.0], "noise_cov": [[s0, 0.0], [0.0, s0]],
                   "u_max": u0, "allocation": rules.rule, "split": rules.split,
                   "relaxation": if rules.staged {"staged"} else {"uniform"},
                   "share_gate": rules.gate},
        "agents": js,
    });
    if let Some(r) = rules.range {
        doc["params"]["sensing_range"] = json!(r);
    }
    (doc, agents, rules)
}

fn run_step(doc: &Value) -> Value {
    let mut child = Command::new(env!("CARGO_BIN_EXE_riskshare"))
        .args(["step", "-"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn riskshare");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(doc.to_string().as_bytes())
        .expect("write");
    let out = child.wait_with_output().expect("wait");
    assert!(
        out.status.success(),
        "riskshare step failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("json output")
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(1.0)
}

#[test]
fn step_agrees_with_an_independent_reference_on_random_heterogeneous_snapshots() {
    let mut rng = StdRng::seed_from_u64(7);
    let (mut optimal, mut relaxed, mut relaxed_all, mut first) = (0, 0, 0, 0);
    // Several snapshots per process call would be faster, but one call per snapshot
    // exercises the command-line contract exactly as a user drives it.
    for case in 0..300 {
        let first_edition = case % 3 == 0;
        first += usize::from(first_edition);
        let (doc, agents, rules) = random_snapshot(&mut rng, first_edition);
        let out = run_step(&doc);
        let ka = k_alpha(rules.alpha);
        let n = agents.len();
        // Interaction neighbourhoods: within half the sensing range (everyone without).
        let reach = rules.range.map_or(f64::INFINITY, |r| r / 2.0);
        let near = |i: usize, j: usize| {
            let d = [
                agents[i].x[0] - agents[j].x[0],
                agents[i].x[1] - agents[j].x[1],
            ];
            d[0] * d[0] + d[1] * d[1] <= reach * reach
        };
        let mut risk = vec![0.0; n];
        let mut loss = vec![vec![0.0; n]; n];
        let mut bound = vec![vec![0.0; n]; n];
        for i in 0..n {
            for j in 0..n {
                if i != j {
                    let (l, b) = pair(&agents[i], &agents[j], ka, rules.c);
                    loss[i][j] = l;
                    bound[i][j] = b;
                    if near(i, j) {
                        risk[i] += l;
                    }
                }
            }
        }
        let answers = out["agents"].as_array().expect("agents array");
        assert_eq!(answers.len(), n);
        for (i, ans) in answers.iter().enumerate() {
            assert_eq!(ans["id"], format!("a{i}"), "case {case}: output order");
            let r = ans["risk"].as_f64().expect("risk");
            assert!(
                close(r, risk[i], 1e-6),
                "case {case} agent {i}: risk {r} vs {}",
                risk[i]
            );
            let shares = ans["shares"].as_object().expect("shares");
            let mut rows = vec![];
            let mut pair_bounds = vec![];
            for j in 0..n {
                if j == i {
                    continue;
                }
                if !near(i, j) {
                    assert!(
                        !shares.contains_key(&format!("a{j}")),
                        "case {case}: {i} has a share towards {j} outside its neighbourhood"
                    );
                    continue;
                }
                let (ri, rj) = (risk[i], risk[j]);
                let w = match rules.rule {
                    "equal" => 0.5,
                    "paper" if ri + rj == 0.0 => 0.5,
                    "paper" => rj / (ri + rj),
                    _ => {
                        let lambda = (loss[i][j] / rules.gate).min(1.0);
                        if lambda == 0.0 {
                            0.5
                        } else {
                            0.5 + lambda / 2.0 * (rj - ri) / (ri + rj)
                        }
                    }
                };
                let got = shares[&format!("a{j}")].as_f64().expect("share");
                assert!(
                    close(got, w, 1e-6),
                    "case {case} {rules:?}: share {i}->{j} {got} vs {w}"
                );
                let d = [
                    agents[i].x[0] - agents[j].x[0],
                    agents[i].x[1] - agents[j].x[1],
                ];
                let b = bound[i][j];
                // theta_ij = -2 d^T ((1 - w) v_i + w v_j), the relative split's offset.
                let theta = -2.0
                    * (d[0] * ((1.0 - w) * agents[i].v[0] + w * agents[j].v[0])
                        + d[1] * ((1.0 - w) * agents[i].v[1] + w * agents[j].v[1]));
                let allowance = match rules.split {
                    "world" => w * b,
                    "relative" => w * b + theta,
                    _ if b >= 0.0 => w * b + theta.max(-w * b).min((1.0 - w) * b),
                    _ => w * b,
                };
                rows.push(([-2.0 * d[0], -2.0 * d[1]], allowance));
                pair_bounds.push(b / (2.0 * (d[0] * d[0] + d[1] * d[1]).sqrt()));
            }
            let cbf = rows.len();
            let um = agents[i].umax;
            for (a, b) in [
                ([1.0, 0.0], um),
                ([-1.0, 0.0], um),
                ([0.0, 1.0], um),
                ([0.0, -1.0], um),
            ] {
                rows.push((a, b));
            }
            let cmd = [
                ans["command"][0].as_f64().expect("cmd"),
                ans["command"][1].as_f64().expect("cmd"),
            ];
            let near_cmd =
                |u: [f64; 2]| (cmd[0] - u[0]).abs() <= 1e-5 && (cmd[1] - u[1]).abs() <= 1e-5;
            let nom = agents[i].nom;
            if let Some(u) = brute_qp(nom, &rows) {
                assert_eq!(ans["status"], "optimal", "case {case} agent {i}");
                assert!(
                    near_cmd(u),
                    "case {case} agent {i}: command {cmd:?} vs {u:?}"
                );
                optimal += 1;
                continue;
            }
            let cbf_rows = &rows[..cbf];
            if !rules.staged {
                assert_eq!(ans["status"], "relaxed_all", "case {case} agent {i}");
                let u = clarabel_relaxed(nom, cbf_rows, &vec![Some(1e4); cbf], um);
                assert!(
                    near_cmd(u),
                    "case {case} agent {i}: relaxed command {cmd:?} vs {u:?}"
                );
                relaxed_all += 1;
                continue;
            }
            // Staged: keep the rows of pairs inside their buffer if they and the box
            // have a common point; else soften everything.
            let mut hard: Vec<([f64; 2], f64)> = (0..cbf)
                .filter(|&k| pair_bounds[k] < 0.0)
                .map(|k| rows[k])
                .collect();
            hard.extend_from_slice(&rows[cbf..]);
            let stage1 = brute_qp(nom, &hard).is_some();
            let cost: Vec<Option<f64>> = (0..cbf)
                .map(|k| (!stage1 || pair_bounds[k] >= 0.0).then(|| urgency(pair_bounds[k])))
                .collect();
            let u = clarabel_relaxed(nom, cbf_rows, &cost, um);
            assert_eq!(
                ans["status"],
                if stage1 { "relaxed" } else { "relaxed_all" },
                "case {case} agent {i}"
            );
            assert!(
                near_cmd(u),
                "case {case} agent {i} {rules:?}: staged command {cmd:?} vs {u:?}"
            );
            if stage1 {
                relaxed += 1;
            } else {
                relaxed_all += 1;
            }
        }
    }
    eprintln!(
        "optimal {optimal}, relaxed {relaxed}, relaxed_all {relaxed_all}, first edition {first}"
    );
    assert!(
        optimal > 600 && relaxed > 10 && relaxed_all > 10 && first == 100,
        "optimal {optimal}, relaxed {relaxed}, relaxed_all {relaxed_all}: the sample must \
         exercise every outcome"
    );
}

/// A double integrator of the section-5 reference (`a` is `None` for a single integrator).
#[derive(Clone, Debug)]
struct Di {
    base: A,
    /// `(a_max, gamma2, dt)` of a double integrator.
    a: Option<(f64, f64, f64)>,
}

/// Method.md, second edition, section 5, written from its formulas: the pair's bound
/// `b2` for two double integrators.
fn bound2(i: &Di, j: &Di, ka: f64) -> f64 {
    let (x, y) = (&i.base, &j.base);
    let d = [x.x[0] - y.x[0], x.x[1] - y.x[1]];
    let dv = [x.v[0] - y.v[0], x.v[1] - y.v[1]];
    let r = x.rho + y.rho;
    let g1 = x.gamma.min(y.gamma);
    let g2 = i.a.map_or(0.0, |a| a.1).min(j.a.map_or(0.0, |a| a.1));
    let h = d[0] * d[0] + d[1] * d[1] - r * r;
    let e = [dv[0] + g1 * d[0], dv[1] + g1 * d[1]];
    let m2 = 2.0 * (e[0] * (x.mu[0] - y.mu[0]) + e[1] * (x.mu[1] - y.mu[1]));
    let mut s2 = 0.0;
    for a in 0..2 {
        for b in 0..2 {
            s2 += 4.0 * e[a] * (x.s[a][b] + y.s[a][b]) * e[b];
        }
    }
    let cvar2 = -m2 + s2.max(0.0).sqrt() * ka;
    let ddv = d[0] * dv[0] + d[1] * dv[1];
    2.0 * (dv[0] * dv[0] + dv[1] * dv[1]) + 2.0 * (g1 + g2) * ddv + g1 * g2 * h - cvar2
}

/// The reference decision of agent `me` among `all` (gated shares, world split, full
/// observation): `(risk, shares, command)`, or `None` when its QP is infeasible.
fn reference_di(
    all: &[Di],
    me: usize,
    ka: f64,
    c: f64,
    gate: f64,
) -> (f64, Vec<f64>, Option<[f64; 2]>) {
    let n = all.len();
    let mut loss = vec![vec![0.0; n]; n];
    let mut bound = vec![vec![0.0; n]; n];
    for i in 0..n {
        for j in 0..n {
            if i != j {
                (loss[i][j], bound[i][j]) = pair(&all[i].base, &all[j].base, ka, c);
            }
        }
    }
    let risk: Vec<f64> = (0..n)
        .map(|i| (0..n).filter(|&j| j != i).map(|j| loss[i][j]).sum())
        .collect();
    let me_a = &all[me];
    let mut rows = Vec::new();
    let mut shares = Vec::new();
    for j in (0..n).filter(|&j| j != me) {
        let lambda = (loss[me][j] / gate).min(1.0);
        let total = risk[me] + risk[j];
        let w = if lambda > 0.0 && total > 0.0 {
            0.5 + 0.5 * lambda * (risk[j] - risk[me]) / total
        } else {
            0.5
        };
        shares.push(w);
        let d = [
            me_a.base.x[0] - all[j].base.x[0],
            me_a.base.x[1] - all[j].base.x[1],
        ];
        // The pair's row -2 d^T (q_i - q_j) <= B, q = the command, or a double
        // integrator's next velocity v + dt a in a pair with a single integrator.
        let (b, scale, offset) = match (me_a.a, all[j].a) {
            (Some(_), Some(_)) => (bound2(me_a, &all[j], ka), 1.0, [0.0, 0.0]),
            (Some((_, _, dt)), None) => (bound[me][j], dt, me_a.base.v),
            (None, _) => (bound[me][j], 1.0, [0.0, 0.0]),
        };
        rows.push((
            [-2.0 * scale * d[0], -2.0 * scale * d[1]],
            w * b + 2.0 * (d[0] * offset[0] + d[1] * offset[1]),
        ));
    }
    // The box: |a_k| <= a_max and |v_k + a_k dt| <= v_max, or |u_k| <= u_max.
    for k in 0..2 {
        let mut e = [0.0; 2];
        e[k] = 1.0;
        let (lo, hi) = match me_a.a {
            Some((a_max, _, dt)) => (
                (-a_max).max((-me_a.base.umax - me_a.base.v[k]) / dt),
                a_max.min((me_a.base.umax - me_a.base.v[k]) / dt),
            ),
            None => (-me_a.base.umax, me_a.base.umax),
        };
        rows.push((e, hi));
        rows.push(([-e[0], -e[1]], -lo));
    }
    (risk[me], shares, brute_qp(me_a.base.nom, &rows))
}

#[test]
fn step_for_double_integrators_agrees_with_an_independent_section_5_computation_to_1e_9() {
    let mut rng = StdRng::seed_from_u64(0x5ec7_1005);
    let (mut compared, mut cases) = (0, 0);
    for case in 0..300 {
        let n = rng.random_range(2..=6);
        let mixed = case % 3 == 2;
        let alpha: f64 = rng.random_range(0.9..0.999);
        let c: f64 = rng.random_range(0.0..1.0);
        let gate: f64 = rng.random_range(0.05..20.0);
        let ka = k_alpha(alpha);
        let mut agents = Vec::new();
        let mut docs = Vec::new();
        for k in 0..n {
            let ang = k as f64 / n as f64 * std::f64::consts::TAU;
            let rad = rng.random_range(2.0..8.0);
            let x = [
                rad * ang.cos() + rng.random_range(-0.5..0.5),
                rad * ang.sin() + rng.random_range(-0.5..0.5),
            ];
            let umax = rng.random_range(1.0..6.0);
            let v = [rng.random_range(-umax..umax), rng.random_range(-umax..umax)];
            let double = !mixed || k % 2 == 0;
            let a = double.then(|| {
                (
                    rng.random_range(0.5..5.0),
                    rng.random_range(0.2..3.0),
                    rng.random_range(0.02..0.2),
                )
            });
            let var = rng.random_range(1e-4..0.05);
            let base = A {
                x,
                v,
                nom: [rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0)],
                rho: rng.random_range(0.2..0.6),
                gamma: rng.random_range(0.2..2.0),
                umax,
                mu: [rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05)],
                s: [[var, 0.3 * var], [0.3 * var, 1.5 * var]],
            };
            let mut doc = json!({
                "id": format!("a{k}"), "position": base.x, "velocity": base.v, "nominal": base.nom,
                "radius": base.rho, "noise_mean": base.mu, "noise_cov": base.s,
            });
            match a {
                Some((a_max, g2, dt)) => {
                    doc["dynamics"] = json!("double_integrator");
                    doc["gamma1"] = json!(base.gamma);
                    doc["v_max"] = json!(base.umax);
                    doc["a_max"] = json!(a_max);
                    doc["gamma2"] = json!(g2);
                    doc["dt"] = json!(dt);
                }
                None => {
                    doc["gamma"] = json!(base.gamma);
                    doc["u_max"] = json!(base.umax);
                }
            }
            docs.push(doc);
            agents.push(Di { base, a });
        }
        let doc = json!({
            "params": {
                "gamma": 1.0, "radius": 0.4, "alpha": alpha, "c": c, "u_max": 1.0,
                "noise_cov": [[1e-4, 0.0], [0.0, 1e-4]], "allocation": "gated", "share_gate": gate,
                // Pairs with a double integrator always split in the world frame; the
                // single-integrator pairs of a mixed snapshot use it too here.
                "split": if mixed { "world" } else { "relclip" },
            },
            "agents": docs,
        });
        let out = run_step(&doc);
        for (me, ans) in out["agents"].as_array().expect("agents").iter().enumerate() {
            cases += 1;
            let (risk, shares, command) = reference_di(&agents, me, ka, c, gate);
            let got_risk = ans["risk"].as_f64().expect("risk");
            assert!(
                close(got_risk, risk, 1e-9),
                "case {case} agent {me}: risk {got_risk} vs {risk}"
            );
            let others: Vec<usize> = (0..n).filter(|&j| j != me).collect();
            for (w, j) in shares.iter().zip(&others) {
                let got = ans["shares"][format!("a{j}")].as_f64().expect("share");
                assert!(
                    close(got, *w, 1e-9),
                    "case {case} agent {me} share to {j}: {got} vs {w}"
                );
            }
            let (Some(u), Some("optimal")) = (command, ans["status"].as_str()) else {
                continue;
            };
            let got = [
                ans["command"][0].as_f64().expect("x"),
                ans["command"][1].as_f64().expect("y"),
            ];
            assert!(
                close(got[0], u[0], 1e-9) && close(got[1], u[1], 1e-9),
                "case {case} agent {me}: command {got:?} vs reference {u:?}"
            );
            compared += 1;
        }
    }
    // Most decisions must be feasible ones, or the comparison says little.
    assert!(
        compared * 2 > cases,
        "only {compared} of {cases} decisions compared"
    );
}
