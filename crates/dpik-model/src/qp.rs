//! The tick as a constrained QP, centralized (ALGORITHM.md §12): §2's cost
//! subject to joint velocity bounds `l_i ≤ q̇_i ≤ u_i` and rows
//! `aᵀ q̇ ≥ b`, solved by a real QP solver (Clarabel, an interior-point
//! method), its active set then solved exactly and the optimum checked by
//! its KKT conditions. It is the reference a distributed active set is held
//! to. With tasks at several priority levels (ALGORITHM.md §10), the
//! lexicographic QP by a cascade: each level's QP under the constraints
//! and, as equalities, the higher levels' optimal rows.

use crate::error::{Error, Result};
use crate::structure::Structure;
use crate::tasks::TaskSpec;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector};

/// One inequality row `aᵀ q̇ ≥ b` (`a` in the order of `q`).
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// Its coefficients, one per joint.
    pub a: DVector<f64>,
    /// Its bound.
    pub b: f64,
}

/// What a tick's q̇ must satisfy: a box per joint (rad/s or m/s; infinite
/// where a side is free) and rows.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Constraints {
    /// `l_i`, one per joint.
    pub lower: Vec<f64>,
    /// `u_i`, one per joint.
    pub upper: Vec<f64>,
    /// The rows.
    pub rows: Vec<Row>,
}

impl Constraints {
    /// No bound and no row, for `dof` joints.
    pub fn free(dof: usize) -> Constraints {
        Constraints {
            lower: vec![f64::NEG_INFINITY; dof],
            upper: vec![f64::INFINITY; dof],
            rows: Vec::new(),
        }
    }
}

/// Which bound of a joint holds it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    /// `q̇_i = l_i`.
    Lower,
    /// `q̇_i = u_i`.
    Upper,
}

/// The optimum of a constrained tick.
#[derive(Clone, Debug)]
pub struct QpSolution {
    /// `q̇*` in the order of `q`.
    pub qdot: DVector<f64>,
    /// The optimal cost (§2's: weighted task residual plus damping; with
    /// several levels, summed over them).
    pub cost: f64,
    /// Each priority level's optimal cost, level 1 first (the lowest's
    /// with the damping).
    pub costs: Vec<f64>,
    /// Each joint's active bound, if any: `q̇_i` within `1e-9 · (1 +
    /// max |q̇|)` of it.
    pub active: Vec<Option<Side>>,
    /// Each joint's bound multiplier `∂f/∂q̇_i − (Aᵀλ)_i`: ≥ 0 at a lower
    /// bound, ≤ 0 at an upper one, 0 where free.
    pub bound_multipliers: DVector<f64>,
    /// Each row's multiplier `λ_j ≥ 0` (0 where inactive).
    pub row_multipliers: DVector<f64>,
    /// The worst violation of the KKT conditions (primal feasibility, the
    /// multipliers' signs, stationarity), relative to the cost's scale.
    pub kkt: f64,
}

/// The tick's optimum at `q` under `c`: `min ‖W^½(θ̄ − H J q̇)‖² + Σ μ_i
/// q̇_i²` subject to `l ≤ q̇ ≤ u` and `aᵀ q̇ ≥ b` for every row. Fails on
/// tasks at several levels, vectors of the wrong length, a damping that
/// is negative or not a number, a bound or row that is not a number (or
/// `l_i > u_i`), and an infeasible QP, naming it.
pub fn solve(
    s: &Structure,
    q: &[f64],
    tasks: &[TaskSpec],
    mu: &[f64],
    c: &Constraints,
) -> Result<QpSolution> {
    let n = s.dof();
    let fail = |message: String| Error::Qp { message };
    for (what, got) in [
        ("damping", mu.len()),
        ("lower bounds", c.lower.len()),
        ("upper bounds", c.upper.len()),
    ] {
        if got != n {
            return Err(Error::Dimension {
                what,
                expected: n,
                got,
            });
        }
    }
    for (i, name) in s.joint_names().iter().enumerate() {
        if !(mu[i].is_finite() && mu[i] >= 0.0) {
            return Err(fail(format!(
                "joint '{name}': damping {} is not finite and ≥ 0",
                mu[i]
            )));
        }
        let (l, u) = (c.lower[i], c.upper[i]);
        if l.is_nan() || u.is_nan() || l > u || l == f64::INFINITY || u == f64::NEG_INFINITY {
            return Err(fail(format!(
                "joint '{name}': bounds [{l}, {u}] are not an interval"
            )));
        }
    }
    for (j, r) in c.rows.iter().enumerate() {
        if r.a.len() != n || !r.b.is_finite() || r.a.iter().any(|x| !x.is_finite()) {
            return Err(fail(format!(
                "row {j}: {} coefficients and bound {} (expected {n} finite coefficients and a finite bound)",
                r.a.len(),
                r.b
            )));
        }
    }
    let levels = crate::tasks::levels(tasks);
    let (mut held, mut sol) = (c.clone(), None);
    let mut equalities = 0;
    for level in 1..=levels as u32 {
        let at = || tasks.iter().filter(move |t| t.task.priority() == level);
        let zero = vec![0.0; n];
        let damping = if level as usize == levels { mu } else { &zero };
        let x = one_level(s, q, at(), damping, &held, equalities)?;
        let (a, _) = crate::oracle::stack(s, q, at())?;
        // A level with no task holds nothing.
        if (level as usize) < levels && a.nrows() > 0 {
            // The level's optimal rows, held: `A_k q̇ = A_k q̇*_k` (its
            // residual is unique at the optimum, its minimizers are not),
            // as the independent directions of `A_k` (its right singular
            // vectors above the PCUs' rank rule, relative to `‖A_k‖²_F`):
            // a rank-deficient level's rows as they are would leave the
            // solver dependent equalities.
            let scale = a.norm_squared();
            let svd = a.svd(false, true);
            let vt = svd.v_t.unwrap_or_else(|| DMatrix::zeros(0, n));
            let kept: Vec<usize> = (0..svd.singular_values.len())
                .filter(|&i| {
                    let sv = svd.singular_values[i];
                    scale > 0.0 && sv * sv > dpik_core::RANK_TOLERANCE * scale
                })
                .collect();
            let rows = kept.iter().map(|&i| {
                let v = vt.row(i).transpose();
                let b = v.dot(&x.qdot);
                Row { a: v, b }
            });
            held.rows.splice(equalities..equalities, rows);
            equalities += kept.len();
        }
        sol = Some(x);
    }
    let mut sol = sol.ok_or_else(|| fail("no task".into()))?;
    sol.costs = crate::oracle::costs_at(s, q, tasks, mu, sol.qdot.as_slice())?;
    sol.cost = sol.costs.iter().sum();
    sol.row_multipliers = sol
        .row_multipliers
        .rows(equalities, c.rows.len())
        .into_owned();
    Ok(sol)
}

/// One level's QP under `c`, whose first `equalities` rows are equalities
/// (`aᵀ q̇ = b`, their multipliers of either sign).
fn one_level<'a>(
    s: &Structure,
    q: &[f64],
    tasks: impl Iterator<Item = &'a TaskSpec> + Clone,
    mu: &[f64],
    c: &Constraints,
    equalities: usize,
) -> Result<QpSolution> {
    let n = s.dof();
    let fail = |message: String| Error::Qp { message };
    let (a, b) = crate::oracle::stack(s, q, tasks)?;
    // f(x) = xᵀ H x − 2 gᵀ x + bᵀ b.
    let mut h = a.transpose() * &a;
    for i in 0..n {
        h[(i, i)] += mu[i];
    }
    let g = a.transpose() * &b;
    let cost = |x: &DVector<f64>| (x.transpose() * &h * x)[0] - 2.0 * g.dot(x) + b.dot(&b);

    // Clarabel's form: min ½ xᵀ P x + pᵀ x, G x + s = h, s = 0 for the
    // equalities, s ≥ 0 for the rest.
    let mut rows: Vec<(Vec<f64>, f64)> = Vec::new();
    for r in &c.rows[..equalities] {
        rows.push((r.a.iter().map(|x| -x).collect(), -r.b));
    }
    for i in 0..n {
        let mut e = vec![0.0; n];
        if c.upper[i].is_finite() {
            e[i] = 1.0;
            rows.push((e.clone(), c.upper[i]));
        }
        if c.lower[i].is_finite() {
            e[i] = -1.0;
            rows.push((e, -c.lower[i]));
        }
    }
    for r in &c.rows[equalities..] {
        rows.push((r.a.iter().map(|x| -x).collect(), -r.b));
    }
    // Clarabel's point and multipliers (bound multipliers ν = z_lower −
    // z_upper, row multipliers λ = z_row), where it ran.
    let mut clarabel: Option<(DVector<f64>, DVector<f64>)> = None;
    let x0 = if rows.is_empty() {
        (h.clone().cholesky().map(|ch| ch.solve(&g))).unwrap_or_else(|| {
            h.clone()
                .svd(true, true)
                .solve(&g, 1e-14)
                .unwrap_or(g.clone() * 0.0)
        })
    } else {
        let p: Vec<Vec<f64>> = (0..n)
            .map(|i| {
                (0..n)
                    .map(|j| if j >= i { 2.0 * h[(i, j)] } else { 0.0 })
                    .collect()
            })
            .collect();
        let pm = CscMatrix::from(p.iter().map(|r| r.iter()));
        let gm = CscMatrix::from(rows.iter().map(|(r, _)| r.iter()));
        let hv: Vec<f64> = rows.iter().map(|(_, h)| *h).collect();
        let pv: Vec<f64> = g.iter().map(|x| -2.0 * x).collect();
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(400)
            .tol_gap_abs(1e-12)
            .tol_gap_rel(1e-12)
            .tol_feas(1e-12)
            .tol_ktratio(1e-10)
            .build()
            .map_err(|e| fail(format!("Clarabel's settings: {e}")))?;
        let cones = [
            SupportedConeT::ZeroConeT(equalities),
            SupportedConeT::NonnegativeConeT(rows.len() - equalities),
        ];
        let mut solver = DefaultSolver::new(&pm, &pv, &gm, &hv, &cones, settings)
            .map_err(|e| fail(format!("Clarabel refused the problem: {e:?}")))?;
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {}
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                return Err(fail("no velocity satisfies every bound and row".into()))
            }
            other => return Err(fail(format!("Clarabel stopped: {other:?}"))),
        }
        let z = &solver.solution.z;
        let mut nu = DVector::zeros(n);
        let mut k = equalities;
        for i in 0..n {
            if c.upper[i].is_finite() {
                nu[i] -= z[k];
                k += 1;
            }
            if c.lower[i].is_finite() {
                nu[i] += z[k];
                k += 1;
            }
        }
        let mut lambda = DVector::from_column_slice(&z[k..]);
        lambda = lambda.insert_rows(0, equalities, 0.0);
        lambda
            .rows_mut(0, equalities)
            .copy_from_slice(&z[..equalities]);
        clarabel = Some((nu, lambda));
        DVector::from_vec(solver.solution.x.clone())
    };

    // The active set at Clarabel's point, solved exactly; where that point
    // was not precise enough to tell (a bound within its slack that is not
    // held, or one held that is not), a few exchanges: a bound or row the exact solution violates is held, one
    // whose multiplier has the wrong sign is let go.
    let scale = 1.0 + x0.amax();
    let slack = 1e-6 * scale;
    let mut active: Vec<Option<Side>> = (0..n)
        .map(|i| {
            if c.lower[i] == c.upper[i] || x0[i] <= c.lower[i] + slack {
                Some(Side::Lower)
            } else if x0[i] >= c.upper[i] - slack {
                Some(Side::Upper)
            } else {
                None
            }
        })
        .collect();
    let row_tol = |j: usize| slack * (1.0 + c.rows[j].a.amax());
    let mut on: Vec<usize> = (0..c.rows.len())
        .filter(|&j| j < equalities || c.rows[j].a.dot(&x0) <= c.rows[j].b + row_tol(j))
        .collect();
    let unit = 1.0 + 2.0 * g.amax() + 2.0 * h.amax() * scale;
    let mut exchanges = 0;
    let (x, bound_multipliers, row_multipliers) = loop {
        let (x, lambda) = equality(&h, &g, c, &active, &on, &x0);
        let mut row_multipliers = DVector::zeros(c.rows.len());
        for (k, &j) in on.iter().enumerate() {
            row_multipliers[j] = lambda[k];
        }
        let mut nu = 2.0 * (&h * &x - &g);
        for (j, r) in c.rows.iter().enumerate() {
            nu -= &r.a * row_multipliers[j];
        }
        // The worst violation, exchanged alone: (size, joint or row, what).
        let mut worst: Option<(f64, Exchange)> = None;
        let mut consider = |size: f64, e: Exchange| {
            if size > 0.0 && worst.is_none_or(|(w, _)| size > w) {
                worst = Some((size, e));
            }
        };
        for i in 0..n {
            let fixed = c.lower[i] == c.upper[i];
            match active[i] {
                None => {
                    consider((x[i] - c.upper[i]) / scale, Exchange::Hold(i, Side::Upper));
                    consider((c.lower[i] - x[i]) / scale, Exchange::Hold(i, Side::Lower));
                }
                Some(Side::Lower) if !fixed => consider(-nu[i] / unit, Exchange::Free(i)),
                Some(Side::Upper) if !fixed => consider(nu[i] / unit, Exchange::Free(i)),
                Some(_) => {}
            }
        }
        for (j, r) in c.rows.iter().enumerate().skip(equalities) {
            if on.contains(&j) {
                consider(-row_multipliers[j] / unit, Exchange::Release(j));
            } else {
                consider((r.b - r.a.dot(&x)) / (1.0 + r.a.amax()), Exchange::Keep(j));
            }
        }
        let changed = match worst {
            Some((size, e)) if size > 1e-13 => {
                match e {
                    Exchange::Hold(i, side) => active[i] = Some(side),
                    Exchange::Free(i) => active[i] = None,
                    Exchange::Keep(j) => on.push(j),
                    Exchange::Release(j) => on.retain(|&k| k != j),
                }
                true
            }
            _ => false,
        };
        exchanges += 1;
        if !changed || exchanges > 4 * (n + c.rows.len()) {
            break (x, nu, row_multipliers);
        }
    };
    let kkt = |x: &DVector<f64>, nu: &DVector<f64>, lambda: &DVector<f64>| {
        kkt_residual(c, equalities, x, nu, lambda, unit)
    };
    let mut best = (
        kkt(&x, &bound_multipliers, &row_multipliers),
        x,
        bound_multipliers,
        row_multipliers,
    );
    if let Some((nu, lambda)) = clarabel {
        // Where the exchanges did not settle (rows of one face nearly
        // dependent), Clarabel's own point may be the more exact.
        let at = kkt(&x0, &nu, &lambda);
        if at < best.0 {
            best = (at, x0.clone(), nu, lambda);
        }
    }
    let (worst, x, mut bound_multipliers, row_multipliers) = best;
    let active: Vec<Option<Side>> = (0..n).map(|i| at_bound(c, &x, i)).collect();
    for i in 0..n {
        if active[i].is_none() {
            bound_multipliers[i] = 0.0;
        }
    }
    Ok(QpSolution {
        cost: cost(&x),
        costs: Vec::new(),
        qdot: x,
        active,
        bound_multipliers,
        row_multipliers,
        kkt: worst,
    })
}

/// The bound joint `i` sits at in `x`, if any: within `1e-9 · (1 + max
/// |x|)` of it (the lower where both are).
fn at_bound(c: &Constraints, x: &DVector<f64>, i: usize) -> Option<Side> {
    let t = 1e-9 * (1.0 + x.amax());
    if (x[i] - c.lower[i]).abs() <= t {
        Some(Side::Lower)
    } else if (c.upper[i] - x[i]).abs() <= t {
        Some(Side::Upper)
    } else {
        None
    }
}

/// The worst violation of the KKT conditions at `x` with bound
/// multipliers `nu` (`∂f/∂q̇_i − (Aᵀλ)_i`) and row multipliers `lambda`:
/// bounds and rows met, `ν_i ≥ 0` where `q̇_i` sits at its lower bound,
/// `≤ 0` at its upper ([`at_bound`]; either sign where both bounds are
/// one), `0` between, `λ_j ≥ 0` and `0` off its row's boundary (the
/// first `equalities` rows met exactly, their `λ_j` of either sign);
/// multipliers relative to `unit`, distances to the solution's scale.
fn kkt_residual(
    c: &Constraints,
    equalities: usize,
    x: &DVector<f64>,
    nu: &DVector<f64>,
    lambda: &DVector<f64>,
    unit: f64,
) -> f64 {
    let scale = 1.0 + x.amax();
    let t = 1e-9 * scale;
    let mut worst = 0.0f64;
    for i in 0..x.len() {
        let (l, u, m) = (c.lower[i], c.upper[i], nu[i] / unit);
        worst = worst
            .max((l - x[i]).max(0.0) / scale)
            .max((x[i] - u).max(0.0) / scale);
        worst = worst.max(match at_bound(c, x, i) {
            Some(_) if (u - l).abs() <= t => 0.0,
            Some(Side::Lower) => (-m).max(0.0),
            Some(Side::Upper) => m.max(0.0),
            None => m.abs(),
        });
    }
    for (j, r) in c.rows.iter().enumerate() {
        let size = 1.0 + r.a.amax();
        let gap = (r.a.dot(x) - r.b) / size;
        let l = lambda[j] / unit;
        if j < equalities {
            worst = worst.max(gap.abs());
            continue;
        }
        worst = worst.max((-gap).max(0.0)).max((-l).max(0.0));
        if gap > t {
            worst = worst.max(l.abs() * gap.min(1.0));
        }
    }
    worst
}

/// One change of the working set.
#[derive(Clone, Copy)]
enum Exchange {
    /// A free joint held at a bound.
    Hold(usize, Side),
    /// A held joint let go.
    Free(usize),
    /// A row held as an equality.
    Keep(usize),
    /// A held row let go.
    Release(usize),
}

/// The equality-constrained optimum nearest `x0`: joints of `active` held
/// at their bounds, rows `on` held as equalities; `q̇` and the rows'
/// multipliers. Where the optimum is not unique (a joint no task moves,
/// undamped), the minimum-norm correction of `x0` keeps its choice there,
/// which meets the rows that are not held.
fn equality(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    c: &Constraints,
    active: &[Option<Side>],
    on: &[usize],
    x0: &DVector<f64>,
) -> (DVector<f64>, DVector<f64>) {
    let n = h.nrows();
    let mut x = x0.clone();
    for i in 0..n {
        match active[i] {
            Some(Side::Lower) => x[i] = c.lower[i],
            Some(Side::Upper) => x[i] = c.upper[i],
            None => {}
        }
    }
    let free: Vec<usize> = (0..n).filter(|&i| active[i].is_none()).collect();
    let (f, m) = (free.len(), on.len());
    // The residual of the KKT system at (x, λ = 0), then its minimum-norm
    // correction:
    // [2 H_FF  −R_Fᵀ] [δx_F]   [2 g_F − 2 (H x)_F]
    // [R_F       0  ] [ λ  ] = [c − R x          ]
    let mut k = DMatrix::zeros(f + m, f + m);
    let mut rhs = DVector::zeros(f + m);
    let hx = h * &x;
    for (a, &i) in free.iter().enumerate() {
        for (b, &j) in free.iter().enumerate() {
            k[(a, b)] = 2.0 * h[(i, j)];
        }
        rhs[a] = 2.0 * (g[i] - hx[i]);
    }
    for (r, &j) in on.iter().enumerate() {
        let row = &c.rows[j];
        for (a, &i) in free.iter().enumerate() {
            k[(f + r, a)] = row.a[i];
            k[(a, f + r)] = -row.a[i];
        }
        rhs[f + r] = row.b - row.a.dot(&x);
    }
    if f + m == 0 {
        // Every joint at a bound and no row held: nothing to solve.
        return (x, DVector::zeros(0));
    }
    let tol = 1e-13 * (1.0 + k.amax());
    let sol = k
        .svd(true, true)
        .solve(&rhs, tol)
        .unwrap_or_else(|_| DVector::zeros(f + m));
    for (a, &i) in free.iter().enumerate() {
        x[i] += sol[a];
    }
    (x, sol.rows(f, m).into_owned())
}
