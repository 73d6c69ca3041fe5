//! The centralized reference solver (ALGORITHM.md §2, §7): what every
//! distributed tick is held to, from the whole stacked Jacobian.
//!
//! [`solve`] is the oracle of the tests: the structure's own forward kinematics
//! and geometric Jacobian (a code path independent of the PCUs'), and the
//! weighted damped least squares
//! `min ‖W^½(θ̄ − H J q̇)‖² + Σ μ_i q̇_i²` solved by a Householder QR of the
//! augmented system `[W^½ H J; diag √μ] q̇ ≈ [W^½ θ̄; 0]` (no normal equations,
//! so no squared condition number), or by a complete orthogonal
//! decomposition where some `μ_i = 0`. With tasks at several priority
//! levels (ALGORITHM.md §10) it is the lexicographic least squares by
//! successive null-space projections ([`solve`]'s doc has the rank rule).
//!
//! [`Centralized`] is the fastest centralized route we can write from the
//! same state, for the benchmark: forward kinematics, stacked Jacobian and a
//! Cholesky factorization of the smaller normal system.

use crate::error::{Error, Result};
use crate::structure::Structure;
use crate::tasks::TaskSpec;
use dpik_core::{JointModel, Pose, Screw, Task};
use nalgebra::{DMatrix, DVector, Vector3, Vector6};

/// The optimum of one tick.
#[derive(Clone, Debug)]
pub struct Solution {
    /// `q̇*` in the order of `q` (rad/s or m/s).
    pub qdot: DVector<f64>,
    /// The optimal cost: weighted task residual plus damping (summed over
    /// the levels).
    pub cost: f64,
    /// Each priority level's optimal cost, level 1 first: its tasks'
    /// weighted residual, the lowest level's with the damping.
    pub costs: Vec<f64>,
    /// The stacked, weighted task Jacobian `W^½ H J` (rows × dof).
    pub jacobian: DMatrix<f64>,
}

/// The stacked system of the tasks at `q`: rows `W^½ H_t J_t` and `W^½ θ̄_t`.
pub(crate) fn stack<'a>(
    s: &Structure,
    q: &[f64],
    tasks: impl Iterator<Item = &'a TaskSpec> + Clone,
) -> Result<(DMatrix<f64>, DVector<f64>)> {
    let rows: usize = tasks.clone().map(|t| t.task.rows()).sum();
    let mut a = DMatrix::zeros(rows, s.dof());
    let mut b = DVector::zeros(rows);
    let mut at = 0;
    for spec in tasks {
        let task = &spec.task;
        let tool_pose = s.link_pose(q, &spec.link)? * task.tool();
        let mut jac = s.jacobian(q, &spec.link, task.tool())?;
        let theta = match &spec.relative_to {
            None => task.desired(&tool_pose),
            // ALGORITHM.md §9: the rows H X(p) (J_a − J_b), both at a's
            // tool point; a hold asks for the relative twist 0.
            Some(b) => {
                let p = tool_pose.translation.vector;
                jac -= s.jacobian_at_point(q, b, &p)?;
                if spec.hold {
                    Vector6::zeros()
                } else {
                    task.relative_desired(&s.link_pose(q, b)?, &tool_pose)
                }
            }
        };
        for i in 0..task.rows() {
            let w = task.weights()[i].sqrt();
            let h = task.selection().row(i);
            let row = h.transpose() * &jac;
            a.row_mut(at).copy_from(&(row * w));
            b[at] = w * theta[i];
            at += 1;
        }
    }
    Ok((a, b))
}

/// The centralized optimum of one tick at configuration `q`, with each
/// task's `θ̄` from its reference at `q`, and damping `mu` (one per joint):
/// Householder QR of `[W^½HJ; diag √μ]` where every μ > 0, else the
/// minimum-norm minimizer by a complete orthogonal decomposition (with
/// μ = 0 the minimizer is not unique; the minimum is).
///
/// With tasks at `L > 1` priority levels (ALGORITHM.md §10), the
/// lexicographic least squares with the damping at the lowest level, by
/// successive null-space projections: `x = 0`, `N = I`; for each strict
/// level `k < L`, `z` the minimum-norm minimizer of `‖A_k N z − (b_k − A_k
/// x)‖²` (`A_k`, `b_k` the level's stacked rows), `x ← x + N z`, `N ← N ·
/// null(A_k N)`; then the lowest level with `diag √μ` rows over the same
/// `N`. The rank rule is the PCUs' in its centralized form: a direction
/// counts where its squared magnitude (a pivot of the QR with column
/// pivoting) exceeds [`dpik_core::RANK_TOLERANCE`] times the level's scale
/// `‖A_k‖²_F`.
pub fn solve(s: &Structure, q: &[f64], tasks: &[TaskSpec], mu: &[f64]) -> Result<Solution> {
    if mu.len() != s.dof() {
        return Err(Error::Dimension {
            what: "damping",
            expected: s.dof(),
            got: mu.len(),
        });
    }
    let levels = crate::tasks::levels(tasks);
    let (jw, bw) = stack(s, q, tasks.iter())?;
    let n = s.dof();
    // The strict levels, each within the freedom of those above.
    let mut x = DVector::zeros(n);
    let mut null = DMatrix::identity(n, n);
    let mut costs = Vec::with_capacity(levels);
    for level in 1..levels {
        let (a, b) = stack(
            s,
            q,
            tasks.iter().filter(|t| t.task.priority() as usize == level),
        )?;
        let tol = dpik_core::RANK_TOLERANCE * a.norm_squared();
        let an = &a * &null;
        let residual = &b - &a * &x;
        if null.ncols() > 0 && an.nrows() > 0 {
            let (z, _) = least_squares(an.clone(), &residual, Some(tol));
            x += &null * z;
            null = &null * null_space(&an, tol);
        }
        costs.push((&a * &x - &b).norm_squared());
    }
    // The lowest level, with the damping rows √μ_j e_jᵀ (only where
    // μ_j > 0: a row of zeros adds nothing), over what is left.
    let (a, b) = if levels == 1 {
        (jw.clone(), bw.clone())
    } else {
        stack(
            s,
            q,
            tasks
                .iter()
                .filter(|t| t.task.priority() as usize == levels),
        )?
    };
    let m = a.nrows();
    let damped: Vec<usize> = (0..n).filter(|&j| mu[j] > 0.0).collect();
    let mut full = DMatrix::zeros(m + damped.len(), n);
    full.view_mut((0, 0), (m, n)).copy_from(&a);
    for (row, &j) in damped.iter().enumerate() {
        full[(m + row, j)] = mu[j].sqrt();
    }
    let mut rhs = DVector::zeros(m + damped.len());
    rhs.rows_mut(0, m).copy_from(&b);
    let qdot = if levels == 1 {
        let (qdot, cost) = lowest_solve(full, &rhs, damped.len() == n, None);
        costs.push(cost);
        qdot
    } else {
        let target = &rhs - &full * &x;
        // The PCUs' rank rule where μ = 0: RANK_TOLERANCE of the scale.
        let tol = dpik_core::RANK_TOLERANCE * full.norm_squared();
        let (z, _) = lowest_solve(&full * &null, &target, damped.len() == n, Some(tol));
        let qdot = x + &null * z;
        costs.push((&full * &qdot - &rhs).norm_squared());
        qdot
    };
    Ok(Solution {
        qdot,
        cost: costs.iter().sum(),
        costs,
        jacobian: jw,
    })
}

/// Each priority level's cost at joint velocities `qdot` (the order of
/// `q`), level 1 first: its tasks' weighted residual `‖W^½(θ̄ − H J q̇)‖²`,
/// the lowest level's plus `Σ μ_i q̇_i²` — what [`solve`] minimizes, level
/// by level, to judge a `q̇` found otherwise.
pub fn costs_at(
    s: &Structure,
    q: &[f64],
    tasks: &[TaskSpec],
    mu: &[f64],
    qdot: &[f64],
) -> Result<Vec<f64>> {
    for (what, got) in [("damping", mu.len()), ("joint velocities", qdot.len())] {
        if got != s.dof() {
            return Err(Error::Dimension {
                what,
                expected: s.dof(),
                got,
            });
        }
    }
    let levels = crate::tasks::levels(tasks);
    let x = DVector::from_column_slice(qdot);
    (1..=levels)
        .map(|level| {
            let (a, b) = stack(
                s,
                q,
                tasks.iter().filter(|t| t.task.priority() as usize == level),
            )?;
            let damping: f64 = if level == levels {
                mu.iter().zip(qdot).map(|(m, v)| m * v * v).sum()
            } else {
                0.0
            };
            Ok((&a * &x - &b).norm_squared() + damping)
        })
        .collect()
}

/// The lowest level's least squares `‖A x − b‖²`, `A` holding the damping
/// rows: by Householder QR where they make `A` of full column rank (every
/// joint damped), else [`least_squares`] (at `tol`, if given).
fn lowest_solve(
    a: DMatrix<f64>,
    b: &DVector<f64>,
    full_rank: bool,
    tol: Option<f64>,
) -> (DVector<f64>, f64) {
    if a.ncols() == 0 {
        (DVector::zeros(0), b.norm_squared())
    } else if full_rank {
        let qr = a.clone().qr();
        let qtb = qr.q().transpose() * b;
        let x = qr
            .r()
            .solve_upper_triangular(&qtb)
            .expect("R has full rank: the damping rows do"); // ok: μ > 0
        let cost = (&a * &x - b).norm_squared();
        (x, cost)
    } else {
        least_squares(a, b, tol)
    }
}

/// An orthonormal basis of the null space of `a` (m × r), r × (r − rank),
/// with the rank of [`least_squares`] at tolerance `tol`: from the
/// Householder QR with column pivoting of `[aᵀ 0]` (r × (m + r), so that
/// its `Q` is square), the columns of `Q` beyond the rank.
fn null_space(a: &DMatrix<f64>, tol: f64) -> DMatrix<f64> {
    let (m, r) = a.shape();
    let mut padded = DMatrix::zeros(r, m + r);
    padded.view_mut((0, 0), (r, m)).copy_from(&a.transpose());
    let qr = padded.col_piv_qr();
    let rank = rank_of(&qr.r(), Some(tol));
    qr.q().columns(rank, r - rank).into_owned()
}

/// The rank of an upper-triangular `R` from a pivoted QR: the leading
/// diagonal entries with `R_ii² > tol`, or, without a tolerance, `|R_ii| >
/// 1e-12 |R_00|`.
fn rank_of(r: &DMatrix<f64>, tol: Option<f64>) -> usize {
    let first = r.get((0, 0)).map_or(0.0, |x| x.abs());
    let keep = |d: f64| match tol {
        Some(t) => d * d > t,
        None => d.abs() > 1e-12 * first,
    };
    (0..r.nrows().min(r.ncols()))
        .take_while(|&i| keep(r[(i, i)]))
        .count()
}

/// The minimum-norm minimizer of `‖A x − b‖²` where `A` may be
/// rank-deficient, and the minimum, by a complete orthogonal decomposition:
/// Householder QR with column pivoting, `A P = Q [R₁₁ R₁₂; 0 0]` with the
/// rank where `R`'s diagonal stays above 1e-12 of its first entry, then the
/// QR of `[R₁₁ R₁₂]ᵀ = Z T`, so that `x = P Z T⁻ᵀ (Qᵀb)₁`; the minimum is
/// `‖(Qᵀb)` beyond the rank`‖²` (no cancellation); with a tolerance, the
/// rank is where `R_ii² > tol` ([`rank_of`]). Not nalgebra 0.35's SVD,
/// whose singular values are wrong for some matrices (nalgebra #1172; the
/// unit test below is one).
fn least_squares(a: DMatrix<f64>, b: &DVector<f64>, tol: Option<f64>) -> (DVector<f64>, f64) {
    let n = a.ncols();
    let qr = a.col_piv_qr();
    let r = qr.r();
    let rank = rank_of(&r, tol);
    let mut qtb = b.clone();
    qr.q_tr_mul(&mut qtb);
    let mut x = DVector::zeros(n);
    if rank > 0 {
        let zt = r.rows(0, rank).transpose().qr();
        let w = zt
            .r()
            .transpose()
            .solve_lower_triangular(&qtb.rows(0, rank))
            .expect("T has the nonzero diagonal of a full-rank R₁₁"); // ok: above the rank tolerance
        x = zt.q() * w;
    }
    qr.p().inv_permute_rows(&mut x);
    (x, qtb.rows(rank, qtb.len() - rank).norm_squared())
}

/// The best centralized route from the same state, for comparison: forward
/// kinematics by the same [`JointModel`] code the PCUs use, the stacked
/// Jacobian (columns `B_t s_j` for the joints on each task's path), and
/// weighted DLS through a Cholesky factorization of the smaller normal system:
/// `(J M⁻¹ Jᵀ + W⁻¹) y = θ̄, q̇ = M⁻¹ Jᵀ y` when there are fewer task rows than
/// joints (and every μ, w > 0), else `(Jᵀ W J + M) q̇ = Jᵀ W θ̄`. All buffers
/// are allocated once.
pub struct Centralized {
    models: Vec<JointModel>,
    parent_body: Vec<usize>,
    mu: Vec<f64>,
    tasks: Vec<(usize, Task)>,
    paths: Vec<Vec<usize>>,
    /// The joints on some task's path to the root, parents first: the only
    /// ones whose frames the step needs.
    moved: Vec<usize>,
    poses: Vec<Pose>,
    screws: Vec<Screw>,
    /// Jᵀ, dof × rows: row j holds joint j's column of J, contiguous per task row.
    jt: DMatrix<f64>,
    scaled: DMatrix<f64>,
    weights: Vec<f64>,
    theta: DVector<f64>,
    normal: DMatrix<f64>,
    rhs: DVector<f64>,
    qdot: DVector<f64>,
    small: bool,
}

impl Centralized {
    /// Prepares the route for a structure, its tasks and damping.
    pub fn new(s: &Structure, tasks: &[TaskSpec], mu: &[f64]) -> Result<Centralized> {
        if mu.len() != s.dof() {
            return Err(Error::Dimension {
                what: "damping",
                expected: s.dof(),
                got: mu.len(),
            });
        }
        let placed: Vec<(usize, Task)> = tasks
            .iter()
            .enumerate()
            .map(|(i, t)| t.on_body(i, s))
            .collect::<Result<_>>()?;
        let rows: usize = placed.iter().map(|(_, t)| t.rows()).sum();
        let weights: Vec<f64> = placed
            .iter()
            .flat_map(|(_, t)| t.weights().to_vec())
            .collect();
        let n = s.dof();
        let small = rows <= n && mu.iter().all(|&x| x > 0.0) && weights.iter().all(|&w| w > 0.0);
        let k = if small { rows } else { n };
        let paths: Vec<Vec<usize>> = placed.iter().map(|(b, _)| s.path_to_root(*b)).collect();
        let mut moved: Vec<usize> = paths.iter().flatten().copied().collect();
        moved.sort_unstable();
        moved.dedup();
        Ok(Centralized {
            models: s.joints().iter().map(|j| j.model).collect(),
            parent_body: s.joints().iter().map(|j| j.parent_body).collect(),
            mu: mu.to_vec(),
            paths,
            moved,
            tasks: placed,
            poses: vec![Pose::identity(); n + 1],
            screws: vec![Screw::ZERO; n],
            jt: DMatrix::zeros(n, rows),
            scaled: DMatrix::zeros(n, rows),
            weights,
            theta: DVector::zeros(rows),
            normal: DMatrix::zeros(k, k),
            rhs: DVector::zeros(k),
            qdot: DVector::zeros(n),
            small,
        })
    }

    /// Sets task `index`'s desired velocity `θ̄`.
    pub fn set_velocity_target(&mut self, index: usize, theta: &[f64]) -> Result<()> {
        let count = self.tasks.len();
        let (_, task) = self
            .tasks
            .get_mut(index)
            .ok_or(Error::NoSuchTask { index, count })?;
        task.set_velocity(theta).map_err(|source| Error::Task {
            index,
            link: String::new(),
            source,
        })
    }

    /// The first part of [`Centralized::step`]: the world frame and screw of
    /// every joint on a task's path, and the pose of the link it carries, at
    /// `q` (one per joint; the same code as the joint PCUs'). Alone, it is
    /// the floor that any route needing every joint's screw each tick pays.
    pub fn forward_kinematics(&mut self, q: &[f64]) {
        for &j in &self.moved {
            let frame = self.models[j].joint_frame(&self.poses[self.parent_body[j]]);
            self.screws[j] = self.models[j].screw(&frame);
            self.poses[j + 1] = self.models[j].link_pose(&frame, q[j]);
        }
    }

    /// The stacked Jacobian `Jᵀ` (`jt`, joint × row) and the targets `θ̄`
    /// of every task row at `q`, after [`Centralized::forward_kinematics`].
    fn stack_rows(&mut self, q: &[f64]) {
        self.forward_kinematics(q);
        let mut at = 0;
        for ((body, task), path) in self.tasks.iter().zip(&self.paths) {
            let tool = task.tool_pose(&self.poses[*body]);
            let p = tool.translation.vector;
            let theta = task.desired(&tool);
            for i in 0..task.rows() {
                let h = task.selection().row(i);
                let hv = Vector3::new(h[3], h[4], h[5]);
                let top = p.cross(&hv);
                let b = Vector6::new(h[0] + top.x, h[1] + top.y, h[2] + top.z, h[3], h[4], h[5]);
                for &j in path {
                    self.jt[(j, at)] = b.dot(self.screws[j].twist());
                }
                self.theta[at] = theta[i];
                at += 1;
            }
        }
    }

    /// One centralized step at `q`: returns `q̇*`, or `None` if the normal
    /// matrix is not positive definite.
    #[allow(clippy::needless_range_loop)] // joint j indexes five parallel arrays
    pub fn step(&mut self, q: &[f64]) -> Option<&[f64]> {
        let n = self.models.len();
        self.stack_rows(q);
        let at = self.theta.len();
        if self.small {
            // N = J M⁻¹ Jᵀ + W⁻¹; y = N⁻¹ θ̄; q̇ = M⁻¹ Jᵀ y.
            for c in 0..at {
                for j in 0..n {
                    self.scaled[(j, c)] = self.jt[(j, c)] / self.mu[j];
                }
            }
            for a in 0..at {
                for c in a..at {
                    let v = self.scaled.column(a).dot(&self.jt.column(c));
                    self.normal[(a, c)] = v;
                    self.normal[(c, a)] = v;
                }
                self.normal[(a, a)] += 1.0 / self.weights[a];
            }
            self.rhs.copy_from(&self.theta);
            if !cholesky_solve(&mut self.normal, &mut self.rhs) {
                return None;
            }
            self.qdot.gemv(1.0, &self.scaled, &self.rhs, 0.0);
        } else {
            // (Jᵀ W J + M) q̇ = Jᵀ W θ̄.
            for c in 0..at {
                for j in 0..n {
                    self.scaled[(j, c)] = self.jt[(j, c)] * self.weights[c];
                }
            }
            for j in 0..n {
                for l in j..n {
                    let mut v = 0.0;
                    for c in 0..at {
                        v += self.scaled[(j, c)] * self.jt[(l, c)];
                    }
                    self.normal[(j, l)] = v;
                    self.normal[(l, j)] = v;
                }
                self.normal[(j, j)] += self.mu[j];
            }
            self.rhs.gemv(1.0, &self.scaled, &self.theta, 0.0);
            if !cholesky_solve(&mut self.normal, &mut self.rhs) {
                return None;
            }
            self.qdot.copy_from(&self.rhs);
        }
        Some(self.qdot.as_slice())
    }
}

/// The centralized hierarchy (ALGORITHM.md §10) from the same state, for
/// comparison: [`Centralized`]'s forward kinematics and stacked rows, then
/// the cascade of [`solve`] — each strict level's minimum-norm least
/// squares within the null space the levels above leave (Householder QR
/// with column pivoting, its rank rule), the lowest with the damping rows
/// — on dense matrices.
pub struct Cascade {
    central: Centralized,
    /// Per priority level, highest first: its rows in the stack.
    levels: Vec<Vec<usize>>,
    qdot: Vec<f64>,
}

impl Cascade {
    /// Prepares the route for a structure, its tasks (at their levels) and
    /// damping.
    pub fn new(s: &Structure, tasks: &[TaskSpec], mu: &[f64]) -> Result<Cascade> {
        let central = Centralized::new(s, tasks, mu)?;
        let mut levels = vec![Vec::new(); crate::tasks::levels(tasks)];
        let mut at = 0;
        for t in tasks {
            for _ in 0..t.task.rows() {
                levels[t.task.priority() as usize - 1].push(at);
                at += 1;
            }
        }
        Ok(Cascade {
            central,
            levels,
            qdot: vec![0.0; s.dof()],
        })
    }

    /// Sets task `index`'s desired velocity `θ̄`.
    pub fn set_velocity_target(&mut self, index: usize, theta: &[f64]) -> Result<()> {
        self.central.set_velocity_target(index, theta)
    }

    /// One step at `q`: the lexicographic `q̇*`.
    pub fn step(&mut self, q: &[f64]) -> &[f64] {
        let c = &mut self.central;
        c.stack_rows(q);
        let n = c.models.len();
        let rows = |c: &Centralized, level: &[usize]| {
            let mut a = DMatrix::zeros(level.len(), n);
            let mut b = DVector::zeros(level.len());
            for (i, &r) in level.iter().enumerate() {
                let w = c.weights[r].sqrt();
                for j in 0..n {
                    a[(i, j)] = w * c.jt[(j, r)];
                }
                b[i] = w * c.theta[r];
            }
            (a, b)
        };
        let mut x = DVector::zeros(n);
        let mut null = DMatrix::identity(n, n);
        let (lowest, strict) = self.levels.split_last().expect("one level at least"); // ok: levels() ≥ 1
        for level in strict {
            let (a, b) = rows(c, level);
            if null.ncols() == 0 || a.nrows() == 0 {
                continue;
            }
            let tol = dpik_core::RANK_TOLERANCE * a.norm_squared();
            let an = &a * &null;
            let (z, _) = least_squares(an.clone(), &(b - &a * &x), Some(tol));
            x += &null * z;
            null = &null * null_space(&an, tol);
        }
        let (a, b) = rows(c, lowest);
        let m = a.nrows();
        let mut full = DMatrix::zeros(m + n, n);
        full.view_mut((0, 0), (m, n)).copy_from(&a);
        let mut rhs = DVector::zeros(m + n);
        rhs.rows_mut(0, m).copy_from(&b);
        for j in 0..n {
            full[(m + j, j)] = c.mu[j].sqrt();
        }
        let damped = c.mu.iter().all(|&m| m > 0.0);
        let target = &rhs - &full * &x;
        let tol = (!damped).then(|| dpik_core::RANK_TOLERANCE * full.norm_squared());
        let (z, _) = lowest_solve(&full * &null, &target, damped, tol);
        let qdot = x + &null * z;
        self.qdot.copy_from_slice(qdot.as_slice());
        &self.qdot
    }
}

/// Solves `A x = b` in place for symmetric positive definite `A` (its lower
/// triangle becomes the Cholesky factor, `b` becomes `x`). False if `A` is
/// not positive definite.
fn cholesky_solve(a: &mut DMatrix<f64>, b: &mut DVector<f64>) -> bool {
    let n = a.nrows();
    for j in 0..n {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= a[(j, k)] * a[(j, k)];
        }
        if d <= 0.0 || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        a[(j, j)] = d;
        for i in j + 1..n {
            let mut v = a[(i, j)];
            for k in 0..j {
                v -= a[(i, k)] * a[(j, k)];
            }
            a[(i, j)] = v / d;
        }
    }
    for i in 0..n {
        let mut v = b[i];
        for k in 0..i {
            v -= a[(i, k)] * b[k];
        }
        b[i] = v / a[(i, i)];
    }
    for i in (0..n).rev() {
        let mut v = b[i];
        for k in i + 1..n {
            v -= a[(k, i)] * b[k];
        }
        b[i] = v / a[(i, i)];
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rank_deficient_least_squares_reaches_the_minimum() {
        // All ones, 3 × 5: rank one, range spanned by (1, 1, 1). nalgebra
        // 0.35's SVD with singular vectors returns σ₁ = 4.54 here, not √15.
        let a = DMatrix::from_element(3, 5, 1.0);
        let b = DVector::from_vec(vec![1.0, 2.0, 3.0]);
        let (x, cost) = least_squares(a.clone(), &b, None);
        // The projection of b is (2, 2, 2): the residual (−1, 0, 1).
        assert!((cost - 2.0).abs() < 1e-14, "cost {cost}");
        // The minimum-norm minimizer: x = 0.4 everywhere (A x = 2).
        assert!(x.iter().all(|v| (v - 0.4).abs() < 1e-14), "{x}");
        assert!(((&a * &x - &b).norm_squared() - cost).abs() < 1e-14);
        // Full rank, tall: the usual solution; no rows: zero.
        let a = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 2.0, 1.0, 1.0]);
        let (x, cost) = least_squares(a.clone(), &b, None);
        let normal = (a.transpose() * &a).try_inverse().unwrap() * a.transpose() * &b;
        assert!(
            (&x - &normal).norm() < 1e-14 && ((&a * &x - &b).norm_squared() - cost).abs() < 1e-14
        );
        let (x, cost) = least_squares(DMatrix::zeros(0, 3), &DVector::zeros(0), None);
        assert_eq!((x, cost), (DVector::zeros(3), 0.0));
    }
}
