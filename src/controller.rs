//! The decision of one agent, and the centralized baseline.
//!
//! [`decide`] is the paper's Algorithm 1 for one agent `i`: evaluate every pairwise loss
//! among the agents it observes (each unordered pair once: `L_jk = L_kj`), aggregate the
//! risks, take the share `w_ij` of every pairwise constraint, and solve
//! `min |u_i - ubar_i|^2` s.t. `-2 d_ij^T u_i <= w_ij b_ij` and the box (method.md,
//! "The decentralized controller"). [`act`] puts the nominal controller in front of it:
//! it is the one per-agent policy that the in-process runner, `riskshare step` and the
//! agent node all call.

use crate::model::{
    AgentObs, AgentSpec, Decision, Dynamics, INLINE_NEIGHBOURS, Mat2, MethodParams, Mission,
    NeighbourShare, Neighbours, QpStatus, Relaxation, Split, Task, Vec2,
};
use crate::qp::{self, Bounds, ClarabelOutcome, HalfPlane, QpProblem, command_box};
use crate::risk::{self, PairInputs, pair_scalars, pair_terms};
use std::mem::MaybeUninit;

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
    bounds2: Vec<f64>,
    losses: Vec<f64>,
    rows: Vec<HalfPlane>,
    row_bounds: Vec<f64>,
    row: Vec<f64>,
    flat: Flat,
    /// The visible agents of the small all-pairs loop (up to [`SMALL`]).
    small: Small,
    /// The small loop's `b_{me,k}`, `B_{me,k}` and `L_{me,k}` ([`PerAgent`]).
    small_pairs: [[f64; SMALL_ROOM]; 3],
    /// The rows normalized for the exact solver, made with [`Self::rows`].
    unit: UnitRows,
}

/// The rows of a decision as the exact solver takes them ([`qp::unit_row`]), normalized
/// where each row is made (not in a second pass over the rows).
#[derive(Clone, Debug, Default)]
struct UnitRows {
    rows: Vec<HalfPlane>,
    /// Whether every row pushed since the last [`Self::clear`] was finite (else the
    /// exact solver has no answer, and `rows` lacks the ones that were not).
    finite: bool,
}

impl UnitRows {
    fn clear(&mut self) {
        self.rows.clear();
        self.finite = true;
    }

    #[inline(always)]
    fn push(&mut self, row: &HalfPlane) {
        match qp::unit_row(row) {
            Some(unit) => self.rows.push(unit),
            None => self.finite = false,
        }
    }
}

impl Workspace {
    /// The rows left by the last [`constraints`] (or decision): one per neighbour, then
    /// the agent's own rows (road edges) of a decision.
    pub fn rows(&self) -> &[HalfPlane] {
        &self.rows
    }

    /// The pair bound `b_ij` of each row of [`Self::rows`], same order.
    pub fn row_bounds(&self) -> &[f64] {
        &self.row_bounds
    }
}

/// Up to this many visible agents, the all-pairs loop is the plain double loop.
const SMALL: usize = 12;

/// Room of [`Small`]'s arrays (at least [`SMALL`]).
const SMALL_ROOM: usize = 16;

/// Up to [`SMALL`] visible agents as fixed arrays, kept in the [`Workspace`] (filled
/// slot by slot, never allocated or cleared on the hot path), for the small all-pairs
/// loop.
#[derive(Clone, Debug)]
struct Small {
    px: [f64; SMALL_ROOM],
    py: [f64; SMALL_ROOM],
    vx: [f64; SMALL_ROOM],
    vy: [f64; SMALL_ROOM],
    mx: [f64; SMALL_ROOM],
    my: [f64; SMALL_ROOM],
    sxx: [f64; SMALL_ROOM],
    sxy: [f64; SMALL_ROOM],
    syy: [f64; SMALL_ROOM],
    rho: [f64; SMALL_ROOM],
    gamma: [f64; SMALL_ROOM],
    /// `gamma2` of a double integrator, 0 for a single integrator.
    gamma2: [f64; SMALL_ROOM],
}

impl Default for Small {
    fn default() -> Self {
        let z = [0.0; SMALL_ROOM];
        Self {
            px: z,
            py: z,
            vx: z,
            vy: z,
            mx: z,
            my: z,
            sxx: z,
            sxy: z,
            syy: z,
            rho: z,
            gamma: z,
            gamma2: z,
        }
    }
}

impl Small {
    /// Fills the slots from `slots` (the `n` visible agents, then [`PAD`]) up to the
    /// first multiple of four past `n`, so that every slot the lanes of [`lane_pairs`]
    /// read (up to slot `n`) holds a visible agent or the pad, with one of four fills of
    /// a fixed number of slots ([`Self::fill_fixed`]; [`Self::fill_avx`] when `AVX`).
    #[inline(always)]
    fn fill_in<const AVX: bool>(&mut self, slots: &[&AgentObs; SMALL_ROOM], n: usize) {
        match n / 4 {
            0 => self.fill_fixed_in::<4, AVX>(slots),
            1 => self.fill_fixed_in::<8, AVX>(slots),
            2 => self.fill_fixed_in::<12, AVX>(slots),
            _ => self.fill_fixed_in::<16, AVX>(slots),
        }
    }

    /// The first `S` slots: [`Self::fill_avx`] when `AVX`, else [`Self::fill_fixed`].
    #[inline(always)]
    fn fill_fixed_in<const S: usize, const AVX: bool>(&mut self, slots: &[&AgentObs; SMALL_ROOM]) {
        #[cfg(target_arch = "x86_64")]
        if AVX {
            // SAFETY: `AVX` is true only in the build of [`decide_parts_avx`], which is
            // called only on CPUs with AVX, the one feature the callee is compiled for.
            unsafe { self.fill_avx::<S>(slots) };
            return;
        }
        self.fill_fixed::<S>(slots);
    }

    /// The first `S` slots from `slots`, one field at a time: the stores of one array are
    /// issued together, so that they have left the store buffer before [`lane_pairs`]
    /// loads them as vectors (a vector load over several pending scalar stores cannot be
    /// forwarded from them and waits; agent by agent, the whole fill did). `S` is a
    /// constant, so each field's loop is unrolled whole, with no branch.
    #[inline(always)]
    fn fill_fixed<const S: usize>(&mut self, slots: &[&AgentObs; SMALL_ROOM]) {
        macro_rules! field {
            ($dst:ident, $get:expr) => {
                for k in 0..S {
                    self.$dst[k] = $get(slots[k]);
                }
            };
        }
        field!(px, |a: &AgentObs| a.position.x);
        field!(py, |a: &AgentObs| a.position.y);
        field!(vx, |a: &AgentObs| a.velocity.x);
        field!(vy, |a: &AgentObs| a.velocity.y);
        field!(mx, |a: &AgentObs| a.spec.noise_mean.x);
        field!(my, |a: &AgentObs| a.spec.noise_mean.y);
        field!(sxx, |a: &AgentObs| a.spec.noise_cov[(0, 0)]);
        field!(sxy, |a: &AgentObs| a.spec.noise_cov[(0, 1)]);
        field!(syy, |a: &AgentObs| a.spec.noise_cov[(1, 1)]);
        self.fill_scalars::<S>(slots);
    }

    /// The fields of the first `S` slots that are single values in [`AgentObs`] (radius,
    /// gain, `gamma2`), one field at a time: the part both fills share.
    #[inline(always)]
    fn fill_scalars<const S: usize>(&mut self, slots: &[&AgentObs; SMALL_ROOM]) {
        for (dst, a) in self.rho[..S].iter_mut().zip(&slots[..S]) {
            *dst = a.spec.radius;
        }
        for (dst, a) in self.gamma[..S].iter_mut().zip(&slots[..S]) {
            *dst = a.spec.gamma;
        }
        for (dst, a) in self.gamma2[..S].iter_mut().zip(&slots[..S]) {
            *dst = gamma2_or_zero(a.spec.dynamics);
        }
    }

    /// [`Self::fill_fixed`] with AVX: the fields stored as an `(x, y)` pair in
    /// [`AgentObs`] (position, velocity, noise mean, and the noise covariance's columns)
    /// are read two at a time and transposed four slots at a time, `[A.x A.y C.x C.y]`
    /// and `[B.x B.y D.x D.y]` interleaved into `[A.x B.x C.x D.x]` and `[A.y B.y C.y
    /// D.y]`: eight loads and stores of two values each become four loads, two
    /// shuffles and two stores. The same values land in the same slots.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx")]
    #[inline]
    fn fill_avx<const S: usize>(&mut self, slots: &[&AgentObs; SMALL_ROOM]) {
        use std::arch::x86_64::{
            _mm_loadu_pd, _mm256_castpd128_pd256, _mm256_insertf128_pd, _mm256_storeu_pd,
            _mm256_unpackhi_pd, _mm256_unpacklo_pd,
        };
        // The (x, y) pair of field `$get` (a slice of at least two f64) of slots g..g+4,
        // as the vectors of its x and of its y.
        macro_rules! pair {
            ($g:expr, $a:ident => $get:expr) => {{
                let load = |k: usize| {
                    let $a: &AgentObs = slots[$g + k];
                    let two: &[f64] = $get;
                    let two = &two[..2];
                    // SAFETY: `two` holds two f64, what the 128-bit load reads.
                    unsafe { _mm_loadu_pd(two.as_ptr()) }
                };
                let ac = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(load(0)), load(2));
                let bd = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(load(1)), load(3));
                (_mm256_unpacklo_pd(ac, bd), _mm256_unpackhi_pd(ac, bd))
            }};
        }
        macro_rules! store {
            ($dst:ident, $g:expr, $v:expr) => {{
                let four = &mut self.$dst[$g..$g + 4];
                // SAFETY: `four` holds four f64, what the 256-bit store writes.
                unsafe { _mm256_storeu_pd(four.as_mut_ptr(), $v) };
            }};
        }
        let mut g = 0;
        while g < S {
            let (px, py) = pair!(g, a => a.position.as_slice());
            store!(px, g, px);
            store!(py, g, py);
            let (vx, vy) = pair!(g, a => a.velocity.as_slice());
            store!(vx, g, vx);
            store!(vy, g, vy);
            let (mx, my) = pair!(g, a => a.spec.noise_mean.as_slice());
            store!(mx, g, mx);
            store!(my, g, my);
            // Column-major: (0, 0), (1, 0), then (0, 1), (1, 1).
            let (sxx, _) = pair!(g, a => &a.spec.noise_cov.as_slice()[0..2]);
            store!(sxx, g, sxx);
            let (sxy, syy) = pair!(g, a => &a.spec.noise_cov.as_slice()[2..4]);
            store!(sxy, g, sxy);
            store!(syy, g, syy);
            g += 4;
        }
        self.fill_scalars::<S>(slots);
    }

    /// The inputs of the pair `(a, b)`, as [`Flat::pair`] computes them.
    #[inline(always)]
    fn pair(&self, a: usize, b: usize) -> PairInputs {
        PairInputs {
            dx: self.px[a] - self.px[b],
            dy: self.py[a] - self.py[b],
            dvx: self.vx[a] - self.vx[b],
            dvy: self.vy[a] - self.vy[b],
            dmx: self.mx[a] - self.mx[b],
            dmy: self.my[a] - self.my[b],
            sxx: self.sxx[a] + self.sxx[b],
            sxy: self.sxy[a] + self.sxy[b],
            syy: self.syy[a] + self.syy[b],
            margin: self.rho[a] + self.rho[b],
            gain: self.gamma[a].min(self.gamma[b]),
        }
    }
}

/// The agent of the slots past the visible ones: at a NaN position, so that no pair with
/// it is within any range ([`within`] is false for NaN) and the lanes of [`lane_pairs`]
/// past the visible agents have zero loss; its other fields are zeros.
static PAD: AgentObs = AgentObs {
    id: usize::MAX,
    position: Vec2::new(f64::NAN, f64::NAN),
    velocity: Vec2::new(0.0, 0.0),
    spec: AgentSpec {
        radius: 0.0,
        gamma: 0.0,
        u_max: 0.0,
        noise_mean: Vec2::new(0.0, 0.0),
        noise_cov: Mat2::new(0.0, 0.0, 0.0, 0.0),
        dynamics: Dynamics::Single,
    },
};

/// The slots of `agents` (at most [`SMALL`] of them, in order), the rest [`PAD`].
#[inline(always)]
fn slots_of<'a>(agents: impl IntoIterator<Item = &'a AgentObs>) -> [&'a AgentObs; SMALL_ROOM] {
    let mut slots = [&PAD; SMALL_ROOM];
    for (s, a) in slots.iter_mut().zip(agents).take(SMALL) {
        *s = a;
    }
    slots
}

/// A double integrator's `gamma2`; 0 for a single integrator (what [`condition_bound`]
/// takes the smaller of for a pair).
#[inline(always)]
fn gamma2_or_zero(d: Dynamics) -> f64 {
    match d {
        Dynamics::Single => 0.0,
        Dynamics::Double { gamma2, .. } => gamma2,
    }
}

/// The bound of a pair's condition: `b2` ([`risk::second_order_bound`]) when both agents
/// are double integrators (`g2`, the smaller `gamma2`, is then > 0; a single
/// integrator's is 0), else the first-order `bound` given.
#[inline(always)]
fn condition_bound(p: PairInputs, g2: f64, k_alpha: f64, bound: f64) -> f64 {
    if g2 > 0.0 {
        risk::second_order_bound(p, g2, k_alpha)
    } else {
        bound
    }
}

/// What the all-pairs loop leaves per visible agent `k`: `risks[k] = R_k`, and for
/// `k != me` the pair's `bounds[k] = b_{me,k}`, `bounds2[k]` (the bound of the pair's
/// condition: `b2_{me,k}` for two double integrators, else `b_{me,k}`) and
/// `losses[k] = L_{me,k}`.
struct PerAgent<'a> {
    risks: &'a mut [f64],
    bounds: &'a mut [f64],
    bounds2: &'a mut [f64],
    losses: &'a mut [f64],
}

/// The small all-pairs loop over the first `n <= SMALL` slots of `s`: adds `L_ab` to
/// `R_a` and `R_b` for every pair `a < b` within the interaction range (`reach2` = its
/// square), each pair evaluated once, and fills the pairs with `me` (see [`PerAgent`]).
///
/// The pairs `(a, b)` of one `a` are evaluated [`LANES`] at a time ([`lane_pairs`]), and
/// on x86-64 with AVX (detected at run time) the whole loop is compiled for AVX, so that
/// those lanes are one vector each. Every lane is the scalar arithmetic of
/// [`pair_scalars`] (no fused multiply-add, each operation correctly rounded), and the
/// sums are made one pair at a time in the order of `b`, so the result is the same, to
/// the last bit, with or without AVX (`the_avx_pair_loop_equals_the_plain_one_bit_for_bit`).
fn small_losses(s: &Small, n: usize, me: usize, consts: (f64, f64, f64), out: PerAgent) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU has AVX (checked just above), the one feature the callee
        // is compiled for.
        unsafe { small_losses_avx(s, n, me, consts, out) };
        return;
    }
    small_losses_lanes(s, n, me, consts, out, lane_pairs, lane_pairs_two);
}

/// [`small_losses`] for a caller compiled with AVX (`AVX`: [`decide_parts_avx`] and
/// [`small_losses_avx`]): the AVX pair loop inlined there, with no run-time check of the
/// CPU and no call; [`small_losses`] otherwise.
#[inline(always)]
fn small_losses_in<const AVX: bool>(
    s: &Small,
    n: usize,
    me: usize,
    consts: (f64, f64, f64),
    out: PerAgent,
) {
    #[cfg(target_arch = "x86_64")]
    if AVX {
        // SAFETY (both closures): `AVX` is true only in the builds of
        // [`decide_parts_avx`] and [`small_losses_avx`], which are called only on CPUs
        // with AVX, the one feature the callees are compiled for.
        small_losses_lanes(
            s,
            n,
            me,
            consts,
            out,
            |s, a, b0, consts| unsafe { lane_pairs_avx(s, a, b0, consts) },
            |s, a, b0, consts| unsafe { lane_pairs_avx_half(s, a, b0, consts) },
        );
        return;
    }
    small_losses(s, n, me, consts, out);
}

/// [`small_losses_lanes`] compiled for AVX, with [`lane_pairs_avx`] for the full
/// vectors and [`lane_pairs_avx_half`] for the tails of at most two pairs.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
fn small_losses_avx(s: &Small, n: usize, me: usize, consts: (f64, f64, f64), out: PerAgent) {
    small_losses_in::<true>(s, n, me, consts, out);
}

/// A build of [`lane_pairs`] as vectors of `$lanes` lanes, with the AVX intrinsics
/// named: the same operations in the same order, lane by lane (`f64::min`'s NaN rule
/// included), so the same bits. The lanes past `$lanes` are returned as zeros.
macro_rules! lane_pairs_simd {
    ($(#[$doc:meta])* $name:ident, $v:ident, $lanes:expr, $load:ident, $store:ident,
     $set1:ident, $sub:ident, $add:ident, $mul:ident, $min:ident, $blendv:ident,
     $cmp:ident, $and:ident, $sqrt:ident) => {
        $(#[$doc])*
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx")]
        #[inline]
        fn $name(
            s: &Small,
            a: usize,
            b0: usize,
            (k_alpha, c, reach2): (f64, f64, f64),
        ) -> (Lanes, Lanes) {
            use std::arch::x86_64::{
                $add, $and, $blendv, $cmp, $load, $min, $mul, $set1, $sqrt, $store, $sub,
                $v, _CMP_GT_OQ, _CMP_LE_OQ, _CMP_UNORD_Q,
            };
            const N: usize = $lanes;
            let b0 = b0.min(SMALL_ROOM - N);
            let lanes = |v: &[f64; SMALL_ROOM]| -> $v {
                let x: &[f64] = &v[b0..b0 + N];
                // SAFETY: `x` holds N f64, what the unaligned load reads.
                unsafe { $load(x.as_ptr()) }
            };
            let one = |v: &[f64; SMALL_ROOM]| $set1(v[a]);
            let (sub, add, mul) = ($sub, $add, $mul);
            let dx = sub(one(&s.px), lanes(&s.px));
            let dy = sub(one(&s.py), lanes(&s.py));
            let dvx = sub(one(&s.vx), lanes(&s.vx));
            let dvy = sub(one(&s.vy), lanes(&s.vy));
            let dmx = sub(one(&s.mx), lanes(&s.mx));
            let dmy = sub(one(&s.my), lanes(&s.my));
            let sxx = add(one(&s.sxx), lanes(&s.sxx));
            let sxy = add(one(&s.sxy), lanes(&s.sxy));
            let syy = add(one(&s.syy), lanes(&s.syy));
            let margin = add(one(&s.rho), lanes(&s.rho));
            // f64::min(g_a, g_b): the smaller, or the other one when one is NaN.
            // vminpd(x, y) gives y when x is NaN; a NaN g_a is then replaced by g_b.
            let (ga, gb) = (one(&s.gamma), lanes(&s.gamma));
            let gain = $blendv($min(gb, ga), gb, $cmp::<_CMP_UNORD_Q>(ga, ga));
            let zero = $set1(0.0);
            let two = $set1(2.0);
            let nonneg = |x: $v| $and($cmp::<_CMP_GT_OQ>(x, zero), x);
            // pair_scalars, operation by operation.
            let (dx2, dy2) = (mul(dx, dx), mul(dy, dy));
            let d2 = add(dx2, dy2);
            let h = sub(d2, mul(margin, margin));
            let m = add(mul(dx, dmx), mul(dy, dmy));
            let s2 = add(
                add(mul(dx2, sxx), mul(mul(mul(two, dx), dy), sxy)),
                mul(dy2, syy),
            );
            let cvar = sub(mul($sqrt(nonneg(s2)), $set1(k_alpha)), m);
            let closing = mul($set1(-2.0), add(mul(dx, dvx), mul(dy, dvy)));
            let gh = mul(gain, h);
            let bound = sub(gh, mul(two, cvar));
            let loss = nonneg(add(sub(add(closing, mul(two, cvar)), gh), $set1(c)));
            // within: the loss where d^2 <= reach^2, else 0.
            let loss = $and($cmp::<_CMP_LE_OQ>(d2, $set1(reach2)), loss);
            let (mut b_out, mut l_out) = (Lanes([0.0; LANES]), Lanes([0.0; LANES]));
            // SAFETY: each array holds LANES >= N f64, of which the store writes N.
            unsafe {
                $store(b_out.0.as_mut_ptr(), bound);
                $store(l_out.0.as_mut_ptr(), loss);
            }
            (b_out, l_out)
        }
    };
}

lane_pairs_simd!(
    /// [`lane_pairs`] as one 256-bit AVX vector of [`LANES`] pairs.
    lane_pairs_avx, __m256d, LANES, _mm256_loadu_pd, _mm256_storeu_pd, _mm256_set1_pd,
    _mm256_sub_pd, _mm256_add_pd, _mm256_mul_pd, _mm256_min_pd, _mm256_blendv_pd,
    _mm256_cmp_pd, _mm256_and_pd, _mm256_sqrt_pd
);

lane_pairs_simd!(
    /// The first two lanes of [`lane_pairs`] as one 128-bit vector (VEX-encoded), the
    /// others zero: for the last one or two pairs of an `a`, where a 256-bit vector
    /// would carry two or three padding lanes. On CPUs that execute a 256-bit operation
    /// as two 128-bit halves (AMD Zen 1) it costs half as much; elsewhere the same.
    lane_pairs_avx_half, __m128d, 2, _mm_loadu_pd, _mm_storeu_pd, _mm_set1_pd, _mm_sub_pd,
    _mm_add_pd, _mm_mul_pd, _mm_min_pd, _mm_blendv_pd, _mm_cmp_pd, _mm_and_pd, _mm_sqrt_pd
);

/// Pairs evaluated together by [`lane_pairs`].
const LANES: usize = 4;

/// One value per lane of [`lane_pairs`], aligned as a 256-bit vector: the vector store
/// never straddles a cache line, so the scalar loads after it are forwarded from it.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(32))]
struct Lanes([f64; LANES]);

/// The pairs `(a, b0 + l)`, `l < USED <= LANES`: each lane's `(b_ab, L_ab)` as
/// [`pair_scalars`] and [`within`] compute them from [`Small::pair`] (`b0` is kept at
/// most `SMALL_ROOM - LANES`), the lanes from `USED` on zeros; lanes past the visible
/// agents pair with [`PAD`]'s NaN position and have zero loss.
#[inline(always)]
fn lane_pairs_used<const USED: usize>(
    s: &Small,
    a: usize,
    b0: usize,
    (k_alpha, c, reach2): (f64, f64, f64),
) -> (Lanes, Lanes) {
    let b0 = b0.min(SMALL_ROOM - LANES);
    let (mut bound, mut loss) = (Lanes([0.0; LANES]), Lanes([0.0; LANES]));
    for l in 0..USED.min(LANES) {
        let p = s.pair(a, b0 + l);
        let (_, _, b, x) = pair_scalars(p, k_alpha, c);
        bound.0[l] = b;
        loss.0[l] = within(&p, reach2, x);
    }
    (bound, loss)
}

/// All [`LANES`] pairs `(a, b0 + l)` ([`lane_pairs_used`]).
#[inline(always)]
fn lane_pairs(s: &Small, a: usize, b0: usize, consts: (f64, f64, f64)) -> (Lanes, Lanes) {
    lane_pairs_used::<LANES>(s, a, b0, consts)
}

/// The first two pairs `(a, b0)`, `(a, b0 + 1)`, the other lanes zeros, as
/// [`lane_pairs_avx_half`] (the last one or two pairs of an `a`: the lanes read no slot
/// past slot `n`, the pad's).
#[inline(always)]
fn lane_pairs_two(s: &Small, a: usize, b0: usize, consts: (f64, f64, f64)) -> (Lanes, Lanes) {
    lane_pairs_used::<2>(s, a, b0, consts)
}

/// The body of [`small_losses`], inlined into its plain and its AVX build, with `pairs`
/// evaluating the lanes, and `tail` the last one or two pairs of an `a` (lanes from
/// the third on may be zeros: only lanes of visible agents are read).
#[inline(always)]
fn small_losses_lanes(
    s: &Small,
    n: usize,
    me: usize,
    consts: (f64, f64, f64),
    out: PerAgent,
    pairs: impl Fn(&Small, usize, usize, (f64, f64, f64)) -> (Lanes, Lanes),
    tail: impl Fn(&Small, usize, usize, (f64, f64, f64)) -> (Lanes, Lanes),
) {
    let n = n.min(SMALL);
    let k_alpha = consts.0;
    let PerAgent {
        risks,
        bounds,
        bounds2,
        losses,
    } = out;
    for a in 0..n {
        // R_a's sum in a register, not through memory: the pairs (j, a), j < a, were
        // added before, then (a, b) for b = a + 1, a + 2, ... one at a time. The lanes
        // past the visible agents hold 0 ([`PAD`]) and add nothing.
        let mut acc = risks[a];
        let mut b0 = a + 1;
        while b0 < n {
            // The last one or two pairs of this `a` by `tail` (its lanes from the
            // third on are zeros, past the visible agents like the padding's).
            let (Lanes(bound), Lanes(loss)) = &if n - b0 <= 2 {
                tail(s, a, b0, consts)
            } else {
                pairs(s, a, b0, consts)
            };
            let b0c = b0.min(SMALL_ROOM - LANES);
            for (r, l) in risks[b0c..b0c + LANES].iter_mut().zip(loss) {
                acc += l;
                *r += l;
            }
            if a == me {
                bounds[b0c..b0c + LANES].copy_from_slice(bound);
                losses[b0c..b0c + LANES].copy_from_slice(loss);
            } else if me >= b0 && me - b0 < LANES {
                bounds[a] = bound[me - b0];
                losses[a] = loss[me - b0];
            }
            b0 += LANES;
        }
        risks[a] = acc;
    }
    // The bound of each pair's condition, from the pair as the loop oriented it (a < b).
    for k in 0..n {
        if k != me {
            let g2 = s.gamma2[me].min(s.gamma2[k]);
            bounds2[k] = condition_bound(s.pair(me.min(k), me.max(k)), g2, k_alpha, bounds[k]);
        }
    }
}

/// The visible agents as flat arrays, so that the all-pairs loop streams through memory.
#[derive(Clone, Debug, Default)]
struct Flat {
    px: Vec<f64>,
    py: Vec<f64>,
    vx: Vec<f64>,
    vy: Vec<f64>,
    mx: Vec<f64>,
    my: Vec<f64>,
    sxx: Vec<f64>,
    sxy: Vec<f64>,
    syy: Vec<f64>,
    rho: Vec<f64>,
    gamma: Vec<f64>,
    /// `gamma2` of a double integrator, 0 for a single integrator.
    gamma2: Vec<f64>,
}

impl Flat {
    fn load(&mut self, agents: &[AgentObs], visible: &[usize]) {
        fn fill(v: &mut Vec<f64>, agents: &[AgentObs], visible: &[usize], f: fn(&AgentObs) -> f64) {
            v.clear();
            v.extend(visible.iter().map(|&k| f(&agents[k])));
        }
        fill(&mut self.px, agents, visible, |a| a.position.x);
        fill(&mut self.py, agents, visible, |a| a.position.y);
        fill(&mut self.vx, agents, visible, |a| a.velocity.x);
        fill(&mut self.vy, agents, visible, |a| a.velocity.y);
        fill(&mut self.mx, agents, visible, |a| a.spec.noise_mean.x);
        fill(&mut self.my, agents, visible, |a| a.spec.noise_mean.y);
        fill(&mut self.sxx, agents, visible, |a| a.spec.noise_cov[(0, 0)]);
        fill(&mut self.sxy, agents, visible, |a| a.spec.noise_cov[(0, 1)]);
        fill(&mut self.syy, agents, visible, |a| a.spec.noise_cov[(1, 1)]);
        fill(&mut self.rho, agents, visible, |a| a.spec.radius);
        fill(&mut self.gamma, agents, visible, |a| a.spec.gamma);
        fill(&mut self.gamma2, agents, visible, |a| {
            gamma2_or_zero(a.spec.dynamics)
        });
    }

    /// The bound of the pair `(me, k)`'s condition ([`condition_bound`]).
    #[inline(always)]
    fn bound_of(&self, p: PairInputs, me: usize, k: usize, k_alpha: f64, bound: f64) -> f64 {
        condition_bound(p, self.gamma2[me].min(self.gamma2[k]), k_alpha, bound)
    }

    /// Adds `L_ab` to `risks[a]` and `risks[b]` for every pair `a < b` closer than the
    /// interaction range (`reach2` = its square; infinite with full observation): the
    /// quadratic part of a decision with more than [`SMALL`] visible agents, written so
    /// that the compiler can keep it branch-free ([`small_losses`] below that).
    ///
    /// Also sets `bounds[k]` to `b_{me,k}`, `bounds2[k]` to the bound of the pair's
    /// condition (`b2_{me,k}` for two double integrators, else `b_{me,k}`) and
    /// `losses[k]` to `L_{me,k}` for every `k != me`.
    fn accumulate_losses(
        &self,
        (k_alpha, c, reach2): (f64, f64, f64),
        me: usize,
        (risks, bounds, bounds2, losses): (&mut [f64], &mut [f64], &mut [f64], &mut [f64]),
        row: &mut Vec<f64>,
    ) {
        let n = self.px.len();
        row.clear();
        row.resize(n, 0.0);
        for a in 0..n {
            let m = n - a - 1;
            // Equal-length tails: the indexing below needs no bounds checks and the
            // loop vectorizes.
            fn tail(v: &[f64], a: usize, m: usize) -> &[f64] {
                &v[a + 1..][..m]
            }
            let (px, py, vx, vy) = (
                tail(&self.px, a, m),
                tail(&self.py, a, m),
                tail(&self.vx, a, m),
                tail(&self.vy, a, m),
            );
            let (mx, my) = (tail(&self.mx, a, m), tail(&self.my, a, m));
            let (sxx, sxy, syy) = (
                tail(&self.sxx, a, m),
                tail(&self.sxy, a, m),
                tail(&self.syy, a, m),
            );
            let (rho, gamma) = (tail(&self.rho, a, m), tail(&self.gamma, a, m));
            let out = &mut risks[a + 1..][..m];
            let pair_losses = &mut row[..m];
            for j in 0..m {
                let p = PairInputs {
                    dx: self.px[a] - px[j],
                    dy: self.py[a] - py[j],
                    dvx: self.vx[a] - vx[j],
                    dvy: self.vy[a] - vy[j],
                    dmx: self.mx[a] - mx[j],
                    dmy: self.my[a] - my[j],
                    sxx: self.sxx[a] + sxx[j],
                    sxy: self.sxy[a] + sxy[j],
                    syy: self.syy[a] + syy[j],
                    margin: self.rho[a] + rho[j],
                    gain: self.gamma[a].min(gamma[j]),
                };
                let loss = pair_scalars(p, k_alpha, c).3;
                let loss = within(&p, reach2, loss);
                pair_losses[j] = loss;
                out[j] += loss;
            }
            // Four partial sums: no single chain of dependent additions.
            let mut lanes = [0.0; 4];
            for chunk in pair_losses.chunks(4) {
                for (lane, l) in lanes.iter_mut().zip(chunk) {
                    *lane += l;
                }
            }
            risks[a] += (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]);
        }
        for k in 0..n {
            if k != me {
                let p = self.pair(me, k);
                let (_, _, bound, loss) = pair_scalars(p, k_alpha, c);
                bounds[k] = bound;
                bounds2[k] = self.bound_of(p, me, k, k_alpha, bound);
                losses[k] = within(&p, reach2, loss);
            }
        }
    }

    /// The inputs of the pair `(a, b)`.
    #[inline(always)]
    fn pair(&self, a: usize, b: usize) -> PairInputs {
        PairInputs {
            dx: self.px[a] - self.px[b],
            dy: self.py[a] - self.py[b],
            dvx: self.vx[a] - self.vx[b],
            dvy: self.vy[a] - self.vy[b],
            dmx: self.mx[a] - self.mx[b],
            dmy: self.my[a] - self.my[b],
            sxx: self.sxx[a] + self.sxx[b],
            sxy: self.sxy[a] + self.sxy[b],
            syy: self.syy[a] + self.syy[b],
            margin: self.rho[a] + self.rho[b],
            gain: self.gamma[a].min(self.gamma[b]),
        }
    }
}

/// `loss` if the pair is within the interaction range (`reach2` = its square), else 0:
/// only interacting pairs count in any risk. The row test in [`constraints`] uses the
/// same expression on `d`, so both agents of a pair agree on whether it interacts.
#[inline(always)]
fn within(p: &PairInputs, reach2: f64, loss: f64) -> f64 {
    if p.dx * p.dx + p.dy * p.dy <= reach2 {
        loss
    } else {
        0.0
    }
}

/// One agent's decision with the exact solver (see [`decide_with`]).
pub fn decide(agents: &[AgentObs], me: usize, nominal: Vec2, params: &MethodParams) -> Decision {
    decide_with(
        agents,
        me,
        (nominal, &[]),
        params,
        Solver::Exact,
        &mut Workspace::default(),
    )
}

/// The road-edge rows of a lane agent whose lane has a `lateral_limit` `e_max`: with `n`
/// the lane's left normal at the closest centreline point and `e = n^T (x - c)` the
/// lateral offset, the barriers `e_max' - e >= 0` and `e_max' + e >= 0` as two rows of
/// its own command, where `e_max' = e_max - k_alpha s dt` keeps one step of lateral
/// position noise (`s^2 = n^T S n`, the noise moves the position by `eps dt` per step)
/// inside the edge at the method's confidence:
///
/// * single integrator (gain `gamma`): `n^T u <= gamma (e_max' - e)`,
///   `-n^T u <= gamma (e_max' + e)`;
/// * double integrator (second order on `psi1 = -n^T v + gamma1 (e_max' - e)`):
///   `n^T a <= gamma1 gamma2 (e_max' - e) - (gamma1 + gamma2) n^T v` and
///   `-n^T a <= gamma1 gamma2 (e_max' + e) + (gamma1 + gamma2) n^T v`.
///
/// (A continuous-time CVaR term like the pairwise rows' is not used: with white noise of
/// 0.5 m/s and alpha = 0.999 it alone exceeds a lane's width, and the two rows would
/// exclude each other.) `None` for an agent without a lane task or a lane without
/// edges. The decision keeps them hard in the first relaxation stage (see
/// [`decide_with`]).
pub fn lane_rows(
    mission: &dyn Mission,
    agent: &AgentObs,
    params: &MethodParams,
) -> Option<[HalfPlane; 2]> {
    let Some(Task::Lane { lane, .. }) = mission.task(agent.id) else {
        return None;
    };
    let lane = mission.lanes().get(*lane)?;
    let e_max = lane.lateral_limit?;
    let (_, closest, tangent) = lane.project(agent.position);
    let n = Vec2::new(-tangent.y, tangent.x);
    let e = n.dot(&(agent.position - closest));
    let spread = n.dot(&(agent.spec.noise_cov * n)).max(0.0).sqrt();
    let g1 = agent.spec.gamma;
    let dt = match agent.spec.dynamics {
        Dynamics::Single => mission.dt(),
        Dynamics::Double { dt, .. } => dt,
    };
    let e_max = (e_max - params.k_alpha() * spread * dt).max(0.0);
    let (upper, lower) = match agent.spec.dynamics {
        Dynamics::Single => (g1 * (e_max - e), g1 * (e_max + e)),
        Dynamics::Double { gamma2, .. } => {
            let lateral_v = n.dot(&agent.velocity);
            (
                g1 * gamma2 * (e_max - e) - (g1 + gamma2) * lateral_v,
                g1 * gamma2 * (e_max + e) + (g1 + gamma2) * lateral_v,
            )
        }
    };
    Some([HalfPlane { a: n, b: upper }, HalfPlane { a: -n, b: lower }])
}

/// One agent's decision: agent `agents[me]` filters its nominal command given what it
/// observes; `(nominal, own_rows)` are the nominal and the agent's own hard rows (road
/// edges, [`lane_rows`]), which no neighbour shares.
///
/// `agents` holds everyone the agent observes, itself included. The command is a
/// velocity for a single integrator and an acceleration for a double integrator. With a sensing range
/// `r_s`, the agent observes the agents within `r_s` and interacts with those within
/// `r_s / 2` (method.md, second edition, section 3): only pairs closer than `r_s / 2`
/// count in any risk, and it keeps a row only for its neighbours closer than `r_s / 2`.
/// The command is always finite and inside the agent's box.
pub fn decide_with(
    agents: &[AgentObs],
    me: usize,
    (nominal, own_rows): (Vec2, &[HalfPlane]),
    params: &MethodParams,
    solver: Solver,
    ws: &mut Workspace,
) -> Decision {
    let mut slot = MaybeUninit::uninit();
    decide_in_slot(
        agents,
        me,
        (nominal, own_rows),
        params,
        (solver, ws),
        &mut slot,
    );
    // SAFETY: decide_in_slot writes a whole `Decision` into the slot before anything
    // else, so it is initialized once it returns.
    unsafe { slot.assume_init() }
}

/// [`decide_with`]'s decision made in `slot`, which it first fills with a whole
/// `Decision` (an empty neighbour list, whose inline room is left unwritten), then
/// completes in place, the neighbours pushed straight into it.
///
/// A separate call (never inlined), so that the compiler hands it the caller's return
/// slot itself: `slot` is written only by this call before [`decide_with`] returns it,
/// so no copy is made. Made in a local and returned, the decision cost a 256-byte copy
/// of its neighbour list (432 bytes when the whole `Decision` was built first): 34-106 ns
/// per decision on a first-generation AMD EPYC, against the same decision made into a
/// reused `Decision` ([`decide_into`]; criterion's `decide/exact/6` against
/// `decide/exact_into/6`), which now costs the same.
#[inline(never)]
fn decide_in_slot(
    agents: &[AgentObs],
    me: usize,
    (nominal, own_rows): (Vec2, &[HalfPlane]),
    params: &MethodParams,
    (solver, ws): (Solver, &mut Workspace),
    slot: &mut MaybeUninit<Decision>,
) {
    let out = slot.write(Decision {
        command: Vec2::zeros(),
        nominal,
        risk: 0.0,
        neighbours: Neighbours::new(),
        status: QpStatus::Optimal,
        method: Some(*params),
        observed: Default::default(),
    });
    decide_parts(agents, me, (nominal, own_rows), params, (solver, ws), out);
}

/// [`decide_with`] into a caller's [`Decision`]: `out` is overwritten with the decision
/// [`decide_with`] returns (equal to it field by field), and its neighbour list keeps
/// its allocation, so that a caller deciding again and again with the same `out`
/// allocates nothing once the list has grown to its largest size.
pub fn decide_into(
    agents: &[AgentObs],
    me: usize,
    (nominal, own_rows): (Vec2, &[HalfPlane]),
    params: &MethodParams,
    (solver, ws): (Solver, &mut Workspace),
    out: &mut Decision,
) {
    decide_parts(agents, me, (nominal, own_rows), params, (solver, ws), out);
    out.nominal = nominal;
    out.method = Some(*params);
    out.observed = Default::default();
}

/// The decision's command, own risk, status and neighbours (the list cleared first),
/// written into `out` (its other fields left as they are): what [`decide_with`] and
/// [`decide_into`] put together.
///
/// On x86-64 CPUs with AVX (detected at run time) this is [`decide_parts_avx`]: the
/// same body, with everything it calls on the exact solver's path inlined, compiled for
/// AVX. Its scalar arithmetic is then encoded as three-operand VEX instructions (fewer
/// moves between registers) and the answer is the same to the last bit (no fused
/// multiply-add either way, every operation correctly rounded;
/// `the_avx_decision_equals_the_plain_one_bit_for_bit`).
#[inline(always)]
fn decide_parts(
    agents: &[AgentObs],
    me: usize,
    input: (Vec2, &[HalfPlane]),
    params: &MethodParams,
    (solver, ws): (Solver, &mut Workspace),
    out: &mut Decision,
) {
    let neighbours = &mut out.neighbours;
    let (command, risk, status) = 'decided: {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx") {
            // SAFETY: the CPU has AVX (checked just above), the one feature the callee
            // is compiled for.
            break 'decided unsafe {
                decide_parts_avx(agents, me, input, params, (solver, ws), neighbours)
            };
        }
        decide_body::<false>(agents, me, input, params, (solver, ws), neighbours)
    };
    out.command = command;
    out.risk = risk;
    out.status = status;
}

/// [`decide_body`] compiled for AVX (see [`decide_parts`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
fn decide_parts_avx(
    agents: &[AgentObs],
    me: usize,
    input: (Vec2, &[HalfPlane]),
    params: &MethodParams,
    (solver, ws): (Solver, &mut Workspace),
    neighbours: &mut Neighbours,
) -> (Vec2, f64, QpStatus) {
    decide_body::<true>(agents, me, input, params, (solver, ws), neighbours)
}

/// The body of [`decide_parts`]; `AVX` when it is compiled for AVX
/// ([`decide_parts_avx`]), so that the pair loop is inlined ([`small_losses_in`]).
#[inline(always)]
fn decide_body<const AVX: bool>(
    agents: &[AgentObs],
    me: usize,
    (nominal, own_rows): (Vec2, &[HalfPlane]),
    params: &MethodParams,
    (solver, ws): (Solver, &mut Workspace),
    neighbours: &mut Neighbours,
) -> (Vec2, f64, QpStatus) {
    let risk_me = constraints_into::<AVX>(agents, me, params, ws, neighbours);
    // The agent's own rows count as inside the buffer (bound -inf): the staged
    // relaxation keeps them hard in stage 1 and, in stage 2, they cost the most.
    for row in own_rows {
        ws.rows.push(*row);
        ws.unit.push(row);
        ws.row_bounds.push(f64::NEG_INFINITY);
    }
    let bx = command_box(&agents[me]);
    let exact = match solver {
        Solver::Exact if ws.unit.finite => qp::solve_exact_unit(nominal, &ws.unit.rows, bx),
        Solver::Exact => None,
        Solver::Clarabel => {
            let (outcome, x) = qp::solve_clarabel(&qp::agent_problem(nominal, &ws.rows, bx));
            (outcome == ClarabelOutcome::Solved).then(|| bx.clamp(Vec2::new(x[0], x[1])))
        }
    };
    let (command, status) = match (exact, params.relaxation) {
        (Some(u), _) => (u, QpStatus::Optimal),
        (None, Relaxation::Uniform) => (
            qp::solve_relaxed(nominal, &ws.rows, bx),
            QpStatus::RelaxedAll,
        ),
        (None, Relaxation::Staged) => {
            let (u, stage) = qp::solve_relaxed_staged(nominal, &ws.rows, &ws.row_bounds, bx);
            (
                u,
                match stage {
                    qp::RelaxStage::KeptBufferRows => QpStatus::Relaxed,
                    qp::RelaxStage::AllRows => QpStatus::RelaxedAll,
                },
            )
        }
    };
    (finite_or_zero(command, bx), risk_me, status)
}

/// Agent `agents[me]`'s risk evaluation and split constraints: returns its aggregated
/// risk and its neighbours (risk, share, bound, allowance), and leaves one row per
/// neighbour, same order, in [`Workspace::rows`].
///
/// The pair's condition is `-2 d_ij^T (q_i - q_j) <= B_ij` ([`risk::control_map`]: `q`
/// is the command, or a double integrator's next velocity in a pair with a single
/// integrator; `B` is `b_ij`, or `b2_ij` for two double integrators). Agent `i`'s row is
/// `-2 d_ij^T q_i <= w_ij B_ij + theta_ij` (the allowance) with `theta_ij` of the
/// [`Split`] for two single integrators and `theta_ij = 0` (the world split) for any pair
/// with a double integrator. For every split the two agents' rows of a pair sum to the
/// pair's row.
pub fn constraints(
    agents: &[AgentObs],
    me: usize,
    params: &MethodParams,
    ws: &mut Workspace,
) -> (f64, Neighbours) {
    let mut neighbours = Neighbours::new();
    let risk = constraints_into::<false>(agents, me, params, ws, &mut neighbours);
    (risk, neighbours)
}

/// [`constraints`] with the neighbours written into `neighbours` (cleared first);
/// returns the agent's aggregated risk. `AVX` as in [`decide_body`].
#[inline(always)]
fn constraints_into<const AVX: bool>(
    agents: &[AgentObs],
    me: usize,
    params: &MethodParams,
    ws: &mut Workspace,
    neighbours: &mut Neighbours,
) -> f64 {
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
    let me_v = match params.sensing_range {
        // Everyone visible: `visible` is 0..n, and `me` is its own place.
        None => me,
        Some(_) => ws.visible.iter().position(|&k| k == me).unwrap_or_default(),
    };
    let reach = params.interaction_range();
    let reach2 = reach * reach;
    let consts = (params.k_alpha(), params.c, reach2);
    ws.rows.clear();
    ws.unit.clear();
    ws.row_bounds.clear();
    if n <= SMALL {
        // Few agents: the plain double loop over fixed arrays (`Small`).
        let mut risks = [0.0; SMALL_ROOM];
        // Written for every k != me before they are read: kept in the workspace, not
        // zeroed per decision.
        let [bounds, bounds2, losses] = &mut ws.small_pairs;
        // The visible agents' references first: the fill's twelve passes then read
        // them from one small array, not each through `visible` and a bounds check.
        let slots = slots_of(ws.visible.iter().map(|&k| &agents[k]));
        ws.small.fill_in::<AVX>(&slots, n);
        small_losses_in::<AVX>(
            &ws.small,
            n,
            me_v,
            consts,
            PerAgent {
                risks: &mut risks,
                bounds,
                bounds2,
                losses,
            },
        );
        let per = (&risks[..n], &bounds[..n], &bounds2[..n], &losses[..n]);
        return neighbour_rows(
            (agents, me, params, reach2),
            (&ws.visible, me_v, per),
            (&mut ws.rows, &mut ws.row_bounds, &mut ws.unit, neighbours),
        );
    }
    for v in [
        &mut ws.risks,
        &mut ws.bounds,
        &mut ws.bounds2,
        &mut ws.losses,
    ] {
        v.clear();
        v.resize(n, 0.0);
    }
    ws.flat.load(agents, &ws.visible);
    // Every unordered pair once (L_ab = L_ba), and the bounds and losses of the pairs
    // with `me`.
    ws.flat.accumulate_losses(
        consts,
        me_v,
        (
            &mut ws.risks,
            &mut ws.bounds,
            &mut ws.bounds2,
            &mut ws.losses,
        ),
        &mut ws.row,
    );
    let per = (
        &ws.risks[..],
        &ws.bounds[..],
        &ws.bounds2[..],
        &ws.losses[..],
    );
    neighbour_rows(
        (agents, me, params, reach2),
        (&ws.visible, me_v, per),
        (&mut ws.rows, &mut ws.row_bounds, &mut ws.unit, neighbours),
    )
}

/// Per visible agent `k`: `(R_k, b_{me,k}, B_{me,k}, L_{me,k})`, as slices ([`PerAgent`]).
type PerAgentView<'a> = (&'a [f64], &'a [f64], &'a [f64], &'a [f64]);

/// The second half of [`constraints`]: from the risks and the pairs with `me` of the
/// visible agents (`visible[k]` is agent `k`'s index in `agents`, `me_v` is `me`'s
/// place among them), the share, allowance and row of every neighbour within the
/// interaction range (`reach2` = its square), pushed onto `rows` and `row_bounds`, and
/// its [`NeighbourShare`] onto `neighbours` (cleared first); returns `R_me`.
#[inline(always)]
fn neighbour_rows(
    (agents, me, params, reach2): (&[AgentObs], usize, &MethodParams, f64),
    (visible, me_v, (risks, bounds, bounds2, losses)): (&[usize], usize, PerAgentView),
    (rows, row_bounds, unit, neighbours): (
        &mut Vec<HalfPlane>,
        &mut Vec<f64>,
        &mut UnitRows,
        &mut Neighbours,
    ),
) -> f64 {
    let this = &agents[me];
    let n = visible.len();
    let risk_me = risks[me_v];
    neighbours.clear();
    // One allocation for a list past the inline room (else it would grow by doubling);
    // the workspace's rows keep their room from one decision to the next.
    if n.saturating_sub(1) > INLINE_NEIGHBOURS {
        neighbours.reserve(n - 1);
    }
    for k in 0..n {
        if k == me_v {
            continue;
        }
        let other = &agents[visible[k]];
        let d = this.position - other.position;
        // The same expression as the loss gate, so that both agents of a pair agree on
        // whether it interacts (`d` only flips sign).
        if d.x * d.x + d.y * d.y > reach2 {
            continue;
        }
        let w = risk::share(
            risk_me,
            risks[k],
            losses[k],
            params.allocation,
            params.share_gate,
        );
        let b = bounds2[k];
        let both_single = !this.spec.dynamics.is_double() && !other.spec.dynamics.is_double();
        let split = if both_single {
            params.split
        } else {
            Split::World
        };
        let allowance = match split {
            Split::World => w * b,
            Split::Relative => {
                w * (b + 2.0 * d.dot(&(this.velocity - other.velocity)))
                    - 2.0 * d.dot(&this.velocity)
            }
            Split::RelClip => {
                if b >= 0.0 {
                    let theta = -2.0 * d.dot(&((1.0 - w) * this.velocity + w * other.velocity));
                    // max/min rather than clamp: never a panic, whatever the input.
                    w * b + theta.max(-w * b).min((1.0 - w) * b)
                } else {
                    w * b
                }
            }
        };
        // -2 d^T (scale u_i + offset) <= allowance, in the agent's own command.
        let (scale, offset) = risk::control_map(this, &other.spec);
        let row = HalfPlane {
            a: -2.0 * scale * d,
            b: allowance + 2.0 * d.dot(&offset),
        };
        rows.push(row);
        unit.push(&row);
        // The staged relaxation keeps a row hard when its pair is inside the noise
        // buffer: `b_ij < 0` for the first-order bound. For a second-order row that is
        // still the first-order `b_ij` (`b2_ij` turns negative far apart, from the
        // closing speed alone).
        row_bounds.push(bounds[k]);
        neighbours.push(NeighbourShare {
            id: other.id,
            risk: risks[k],
            share: w,
            bound: b,
            allowance,
        });
    }
    risk_me
}

/// The last line of defence: a non-finite command becomes zero (clamped into the box),
/// and every command is clamped to the box.
fn finite_or_zero(u: Vec2, bx: Bounds) -> Vec2 {
    if u.x.is_finite() && u.y.is_finite() {
        bx.clamp_not_nan(u)
    } else {
        bx.clamp_not_nan(Vec2::zeros())
    }
}

/// What `agents[me]` senses with a sensing range `range`: the agents within it
/// (`|x_k - x_me|^2 <= range^2`, the decision's own test), itself included, in the same
/// order; `agents` itself without a range. Returns them and `me`'s index among them.
/// The nominal controller (its right-hand rule looks for a blocker) and the decision
/// then see the same agents, in-process ([`crate::neighbours::Grid`] finds the same
/// set) and in the agent node.
pub fn sensed(agents: Vec<AgentObs>, me: usize, range: Option<f64>) -> (Vec<AgentObs>, usize) {
    let Some(range) = range else {
        return (agents, me);
    };
    let Some(centre) = agents.get(me).map(|a| a.position) else {
        return (agents, me);
    };
    let r2 = range * range;
    let mut new_me = 0;
    let kept: Vec<AgentObs> = agents
        .into_iter()
        .enumerate()
        .filter(|(k, a)| *k == me || (a.position - centre).norm_squared() <= r2)
        .enumerate()
        .map(|(at, (k, a))| {
            if k == me {
                new_me = at;
            }
            a
        })
        .collect();
    (kept, new_me)
}

/// The per-agent policy: the scenario's nominal controller for `agents[me]`, filtered by
/// [`decide`]. Every decentralized decision in the product goes through here.
pub fn act(
    mission: &dyn Mission,
    params: &MethodParams,
    agents: &[AgentObs],
    me: usize,
) -> Decision {
    act_with(mission, params, agents, me, &mut Workspace::default())
}

/// [`act`] with a reusable [`Workspace`].
pub fn act_with(
    mission: &dyn Mission,
    params: &MethodParams,
    agents: &[AgentObs],
    me: usize,
    ws: &mut Workspace,
) -> Decision {
    let nominal = crate::nominal::nominal(mission, agents, me);
    let road = lane_rows(mission, &agents[me], params);
    let own: &[HalfPlane] = road.as_ref().map_or(&[], |r| &r[..]);
    decide_with(agents, me, (nominal, own), params, Solver::Exact, ws)
}

/// The own rows of one agent (road edges, [`lane_rows`]), if it has any.
pub type OwnRows = Option<[HalfPlane; 2]>;

/// The centralized baseline: one QP over all `2N` commands (velocities of single
/// integrators, accelerations of double integrators),
/// `min sum_i |u_i - ubar_i|^2` s.t. every pair's condition
/// `-2 d_ij^T (q_i - q_j) <= B_ij` (see [`constraints`]), every box and every agent's own
/// rows (`own[i]`; an empty slice: none) (method.md). When infeasible, the pairwise rows
/// are relaxed as in the per-agent case (by `params.relaxation`) and every decision
/// carries the stage.
///
/// Risks are reported for diagnostics; there are no shares. The centralized QP sees
/// everything: every pair has its row, whatever the sensing range.
pub fn centralized_decide(
    agents: &[AgentObs],
    nominals: &[Vec2],
    own: &[OwnRows],
    params: &MethodParams,
) -> Vec<Decision> {
    let n = agents.len();
    let mut problem = QpProblem::new(2 * n);
    for (i, nom) in nominals.iter().enumerate() {
        problem.targets[2 * i] = nom.x;
        problem.targets[2 * i + 1] = nom.y;
    }
    let mut risks = vec![0.0; n];
    // The normalized pair bound of every pair row, for the staged relaxation.
    let mut row_bounds = Vec::new();
    for a in 0..n {
        for b in a + 1..n {
            let t = pair_terms(&agents[a], &agents[b], params);
            risks[a] += t.loss;
            risks[b] += t.loss;
            let bound = risk::pair_bound(&agents[a], &agents[b], params);
            let (sa, oa) = risk::control_map(&agents[a], &agents[b].spec);
            let (sb, ob) = risk::control_map(&agents[b], &agents[a].spec);
            // -2 d^T (sa u_a + oa - sb u_b - ob) <= B, normalized by 2 |d| max(sa, sb).
            let rhs = bound + 2.0 * t.d.dot(&(oa - ob));
            let norm = 2.0 * t.d.norm() * sa.max(sb);
            if norm < 1e-14 {
                problem.push_row(&[], rhs);
                row_bounds.push(t.bound);
                continue;
            }
            let g = -2.0 * t.d / norm;
            problem.push_row(
                &[
                    (2 * a, sa * g.x),
                    (2 * a + 1, sa * g.y),
                    (2 * b, -sb * g.x),
                    (2 * b + 1, -sb * g.y),
                ],
                rhs / norm,
            );
            // Staged as in `constraints`: by the first-order bound.
            row_bounds.push(t.bound / norm);
        }
    }
    for (i, rows) in own.iter().enumerate().take(n) {
        for r in rows.iter().flatten() {
            problem.push_row(&[(2 * i, r.a.x), (2 * i + 1, r.a.y)], r.b);
            // Kept hard in stage 1 and costliest in stage 2, as in `decide_with`.
            row_bounds.push(f64::NEG_INFINITY);
        }
    }
    let pair_rows = problem.rhs.len();
    let boxes: Vec<Bounds> = agents.iter().map(command_box).collect();
    for (i, bx) in boxes.iter().enumerate() {
        qp::push_box(&mut problem, 2 * i, *bx);
    }
    let (mut outcome, mut x) = qp::solve_clarabel(&problem);
    let mut status = QpStatus::Optimal;
    if outcome != ClarabelOutcome::Solved {
        match params.relaxation {
            Relaxation::Uniform => {
                status = QpStatus::RelaxedAll;
                (outcome, x) = qp::solve_clarabel(&qp::relax_rows(&problem, pair_rows));
            }
            Relaxation::Staged => {
                // Stage 1: rows inside the buffer stay hard.
                let soft: Vec<(usize, f64)> = (0..pair_rows)
                    .filter(|&r| row_bounds[r] >= 0.0)
                    .map(|r| (r, qp::urgency_cost(row_bounds[r])))
                    .collect();
                status = QpStatus::Relaxed;
                (outcome, x) = qp::solve_clarabel(&qp::relax_rows_weighted(&problem, &soft));
                if outcome != ClarabelOutcome::Solved {
                    status = QpStatus::RelaxedAll;
                    let all: Vec<(usize, f64)> = (0..pair_rows)
                        .map(|r| (r, qp::urgency_cost(row_bounds[r])))
                        .collect();
                    (outcome, x) = qp::solve_clarabel(&qp::relax_rows_weighted(&problem, &all));
                }
            }
        }
    }
    (0..n)
        .map(|i| {
            let command = if outcome == ClarabelOutcome::Solved {
                finite_or_zero(Vec2::new(x[2 * i], x[2 * i + 1]), boxes[i])
            } else {
                boxes[i].clamp(nominals[i])
            };
            Decision {
                command,
                nominal: nominals[i],
                risk: risks[i],
                neighbours: Neighbours::new(),
                status,
                method: Some(*params),
                observed: Default::default(),
            }
        })
        .collect()
}

/// The centralized baseline with every agent's nominal from the scenario.
pub fn centralized(
    mission: &dyn Mission,
    params: &MethodParams,
    agents: &[AgentObs],
) -> Vec<Decision> {
    let nominals: Vec<Vec2> = (0..agents.len())
        .map(|i| crate::nominal::nominal(mission, agents, i))
        .collect();
    let own: Vec<OwnRows> = agents
        .iter()
        .map(|a| lane_rows(mission, a, params))
        .collect();
    centralized_decide(agents, &nominals, &own, params)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{AgentSpec, Mat2};
    use proptest::prelude::*;

    /// Up to [`SMALL`] agents with random states and specifications (double integrators
    /// among them), loaded into a [`Small`] as [`constraints_into`] loads them.
    fn small_scene() -> impl Strategy<Value = (Small, usize)> {
        scene_agents().prop_map(|agents| {
            let mut s = Small::default();
            s.fill_in::<false>(&slots_of(&agents), agents.len());
            (s, agents.len())
        })
    }

    /// Two to [`SMALL`] agents with random states and specifications, double
    /// integrators among them.
    fn scene_agents() -> impl Strategy<Value = Vec<AgentObs>> {
        let agent = (
            (-6.0..6.0f64, -6.0..6.0f64, -2.0..2.0f64, -2.0..2.0f64),
            (0.05..1.0f64, 0.1..5.0f64, -0.3..0.3f64, -0.3..0.3f64),
            (0.0..0.2f64, 0.0..0.2f64, -0.99..0.99f64, prop::bool::ANY),
        )
            .prop_map(
                |((x, y, vx, vy), (radius, gamma, mx, my), (sx, sy, r, di))| {
                    let xy = r * (sx * sy).sqrt();
                    AgentObs {
                        id: 0,
                        position: Vec2::new(x, y),
                        velocity: Vec2::new(vx, vy),
                        spec: AgentSpec {
                            radius,
                            gamma,
                            u_max: 1.0,
                            noise_mean: Vec2::new(mx, my),
                            noise_cov: Mat2::new(sx, xy, xy, sy),
                            dynamics: if di {
                                Dynamics::Double {
                                    a_max: 2.0,
                                    gamma2: 0.5 + gamma,
                                    dt: 0.1,
                                }
                            } else {
                                Dynamics::Single
                            },
                        },
                    }
                },
            );
        prop::collection::vec(agent, 2..=SMALL).prop_map(|mut agents| {
            for (k, a) in agents.iter_mut().enumerate() {
                a.id = k;
            }
            agents
        })
    }

    /// The four outputs of the small loop for `me`, with `run` choosing its build.
    fn run_small(
        s: &Small,
        n: usize,
        me: usize,
        consts: (f64, f64, f64),
        run: fn(&Small, usize, usize, (f64, f64, f64), PerAgent),
    ) -> [[f64; SMALL_ROOM]; 4] {
        // The risks start at zero (the loop adds into them); the pair outputs at NaN,
        // so that one the loop does not write for some k != me shows (the decision
        // keeps them in the workspace, from one decision to the next).
        let mut out = [
            [0.0; SMALL_ROOM],
            [f64::NAN; SMALL_ROOM],
            [f64::NAN; SMALL_ROOM],
            [f64::NAN; SMALL_ROOM],
        ];
        let [risks, bounds, bounds2, losses] = &mut out;
        run(
            s,
            n,
            me,
            consts,
            PerAgent {
                risks,
                bounds,
                bounds2,
                losses,
            },
        );
        out
    }

    fn plain(s: &Small, n: usize, me: usize, consts: (f64, f64, f64), out: PerAgent) {
        small_losses_lanes(s, n, me, consts, out, lane_pairs, lane_pairs_two);
    }

    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    proptest! {
        /// `R_k` is the sum of `L_kl` over `l` in increasing order, one pair at a time
        /// (the order every agent uses, so that two agents that see the same pairs get
        /// the same bits), and the pairs with `me` are `pair_scalars`' own.
        #[test]
        fn the_small_pair_loop_sums_each_risk_pair_by_pair_in_index_order(
            (s, n) in small_scene(),
            me_pick in 0usize..SMALL,
            k_alpha in 0.0..3.0f64,
            c in 0.0..0.5f64,
            reach in prop::option::of(0.5..8.0f64),
        ) {
            let me = me_pick % n;
            let reach2 = reach.map_or(f64::INFINITY, |r| r * r);
            let out = run_small(&s, n, me, (k_alpha, c, reach2), plain);
            #[allow(clippy::needless_range_loop)] // k indexes the four outputs and the pairs
            for k in 0..n {
                let mut r = 0.0;
                for l in 0..n {
                    if l != k {
                        let p = s.pair(k.min(l), k.max(l));
                        r += within(&p, reach2, pair_scalars(p, k_alpha, c).3);
                    }
                }
                prop_assert_eq!(out[0][k].to_bits(), r.to_bits(), "R_{}", k);
                if k != me {
                    let p = s.pair(me.min(k), me.max(k));
                    let (_, _, bound, loss) = pair_scalars(p, k_alpha, c);
                    let g2 = s.gamma2[me].min(s.gamma2[k]);
                    prop_assert_eq!(out[1][k].to_bits(), bound.to_bits());
                    prop_assert_eq!(
                        out[2][k].to_bits(),
                        condition_bound(p, g2, k_alpha, bound).to_bits()
                    );
                    prop_assert_eq!(out[3][k].to_bits(), within(&p, reach2, loss).to_bits());
                }
            }
        }

        /// The AVX build gives the plain build's bits (where the CPU has AVX).
        #[test]
        fn the_avx_pair_loop_equals_the_plain_one_bit_for_bit(
            (s, n) in small_scene(),
            me_pick in 0usize..SMALL,
            k_alpha in 0.0..3.0f64,
            c in 0.0..0.5f64,
            reach in prop::option::of(0.5..8.0f64),
        ) {
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx") {
                let me = me_pick % n;
                let consts = (k_alpha, c, reach.map_or(f64::INFINITY, |r| r * r));
                fn avx(s: &Small, n: usize, me: usize, consts: (f64, f64, f64), out: PerAgent) {
                    // SAFETY: only called where the CPU has AVX (checked above).
                    unsafe { small_losses_avx(s, n, me, consts, out) }
                }
                let (a, b) = (run_small(&s, n, me, consts, plain), run_small(&s, n, me, consts, avx));
                for q in 0..4 {
                    prop_assert_eq!(bits(&a[q][..n]), bits(&b[q][..n]), "output {}", q);
                }
            }
        }

        /// The AVX fill puts the plain fill's values in every slot the pair loop reads
        /// (where the CPU has AVX), the padding's included.
        #[test]
        fn the_avx_fill_equals_the_plain_one_slot_for_slot(agents in scene_agents()) {
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx") {
                let slots = slots_of(&agents);
                let n = agents.len();
                let (mut plain, mut avx) = (Small::default(), Small::default());
                plain.fill_in::<false>(&slots, n);
                avx.fill_in::<true>(&slots, n);
                let fields = |s: &Small| {
                    [
                        s.px, s.py, s.vx, s.vy, s.mx, s.my, s.sxx, s.sxy, s.syy, s.rho,
                        s.gamma, s.gamma2,
                    ]
                };
                for (f, (a, b)) in fields(&plain).iter().zip(fields(&avx).iter()).enumerate() {
                    prop_assert_eq!(bits(a), bits(b), "field {}", f);
                }
            }
        }

        /// The exact decision solves the rows it reports: its rows are normalized where
        /// they are made ([`UnitRows`]), and the command is [`qp::solve_exact`]'s answer
        /// for [`Workspace::rows`] and the box, to the last bit.
        #[test]
        fn the_exact_command_is_solve_exact_of_the_reported_rows(
            agents in scene_agents(),
            me_pick in 0usize..SMALL,
            nominal in (-2.0..2.0f64, -2.0..2.0f64),
            range in prop::option::of(1.0..8.0f64),
        ) {
            let me = me_pick % agents.len();
            let nominal = Vec2::new(nominal.0, nominal.1);
            let params = MethodParams::new(0.95, 0.1, crate::model::Allocation::Gated)
                .map_err(|e| TestCaseError::fail(e.to_string()))?
                .with_sensing_range(range);
            let mut ws = Workspace::default();
            let d = decide_with(&agents, me, (nominal, &[]), &params, Solver::Exact, &mut ws);
            let solved = qp::solve_exact(nominal, ws.rows(), command_box(&agents[me]));
            match d.status {
                QpStatus::Optimal => {
                    let u = solved.ok_or_else(|| TestCaseError::fail("optimal, yet no exact answer"))?;
                    prop_assert_eq!(bits(&[d.command.x, d.command.y]), bits(&[u.x, u.y]));
                }
                _ => prop_assert!(solved.is_none(), "relaxed, yet the rows have an exact answer"),
            }
        }

        /// The AVX build of the whole decision ([`decide_parts_avx`], what `decide_with`
        /// and `decide_into` run on a CPU with AVX) gives the plain build's decision, and
        /// leaves the same rows, row bounds and normalized rows, to the last bit.
        #[test]
        fn the_avx_decision_equals_the_plain_one_bit_for_bit(
            agents in scene_agents(),
            me_pick in 0usize..SMALL,
            nominal in (-2.0..2.0f64, -2.0..2.0f64),
            range in prop::option::of(1.0..8.0f64),
            paper in any::<bool>(),
            singles in any::<bool>(),
        ) {
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx") {
                let mut agents = agents;
                if singles {
                    // Only single integrators (random dynamics rarely give a scene
                    // without a double integrator).
                    for a in &mut agents {
                        a.spec.dynamics = Dynamics::Single;
                    }
                }
                let me = me_pick % agents.len();
                let nominal = Vec2::new(nominal.0, nominal.1);
                let params = if paper {
                    MethodParams::first_edition(0.95, 0.1)
                } else {
                    MethodParams::new(0.95, 0.1, crate::model::Allocation::Gated)
                };
                let params = params.map_err(|e| TestCaseError::fail(e.to_string()))?;
                let params = params.with_sensing_range(range);
                let input = (nominal, &[][..]);
                let mut ws = Workspace::default();
                // The plain body and the AVX one, each as the decision it makes.
                let as_decision = |(command, risk, status): (Vec2, f64, QpStatus), neighbours| Decision {
                    command,
                    nominal,
                    risk,
                    neighbours,
                    status,
                    method: Some(params),
                    observed: Default::default(),
                };
                let mut nb = Neighbours::new();
                let plain = decide_body::<false>(&agents, me, input, &params, (Solver::Exact, &mut ws), &mut nb);
                let plain = as_decision(plain, nb);
                let row_bits = |ws: &Workspace| -> Vec<u64> {
                    let rows = ws.rows().iter().chain(&ws.unit.rows);
                    let values: Vec<f64> = rows.flat_map(|r| [r.a.x, r.a.y, r.b]).collect();
                    bits(&values)
                };
                let plain_rows = (row_bits(&ws), bits(ws.row_bounds()), ws.unit.finite);
                let mut nb = Neighbours::new();
                // SAFETY: only called where the CPU has AVX (checked above).
                let avx = unsafe { decide_parts_avx(&agents, me, input, &params, (Solver::Exact, &mut ws), &mut nb) };
                let avx = as_decision(avx, nb);
                // The same rows, bounds and normalized rows.
                prop_assert_eq!((row_bits(&ws), bits(ws.row_bounds()), ws.unit.finite), plain_rows);
                // The public entry points (AVX on this CPU) give the same decision.
                let with = decide_with(&agents, me, input, &params, Solver::Exact, &mut ws);
                let mut into = with.clone();
                decide_into(&agents, me, input, &params, (Solver::Exact, &mut ws), &mut into);
                for d in [&avx, &with, &into] {
                    prop_assert_eq!(bits(&[d.command.x, d.command.y, d.risk]), bits(&[plain.command.x, plain.command.y, plain.risk]));
                    prop_assert_eq!(d.status, plain.status);
                    prop_assert_eq!(d.neighbours.len(), plain.neighbours.len());
                    for (x, y) in d.neighbours.iter().zip(&plain.neighbours) {
                        prop_assert_eq!(x.id, y.id);
                        prop_assert_eq!(bits(&[x.risk, x.share, x.bound, x.allowance]), bits(&[y.risk, y.share, y.bound, y.allowance]));
                    }
                }
            }
        }
    }
}
