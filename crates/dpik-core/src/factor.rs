//! The value function in square-root form (ALGORITHM.md §3a): the cost
//! downstream of a body as `‖R V − z‖² + ρ`, kept and updated by orthogonal
//! transformations only, so that no direction of the cost is lost to the
//! cancellation that `P − Ps Psᵀ/den` suffers (§3).

use crate::error::all_finite;
use crate::quadratic::{Policy, RANK_TOLERANCE, ROW};
use crate::screw::{Screw, Twist};
use nalgebra::{Matrix6, SMatrix, Vector6};

/// A 6×6 upper triangular matrix stored as its 21-number upper triangle, row
/// by row: `(0,0) (0,1) … (0,5) (1,1) … (5,5)` (the layout of
/// [`crate::Sym6`]).
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(transparent)]
pub struct Tri6(pub [f64; 21]);

impl Tri6 {
    /// The zero matrix.
    pub const ZERO: Tri6 = Tri6([0.0; 21]);

    /// Entry `(i, j)`: 0 below the diagonal.
    #[inline]
    pub fn get(&self, i: usize, j: usize) -> f64 {
        if i <= j {
            self.0[ROW[i] + j - i]
        } else {
            0.0
        }
    }

    /// Row `i` from its diagonal on: `(i,i) … (i,5)`.
    #[inline]
    fn row(&self, i: usize) -> &[f64] {
        &self.0[ROW[i]..ROW[i] + 6 - i]
    }

    /// `R x`.
    #[inline]
    pub fn mul_vec(&self, x: &Vector6<f64>) -> Vector6<f64> {
        Vector6::from_fn(|i, _| {
            self.row(i)
                .iter()
                .zip(&x.as_slice()[i..])
                .map(|(a, b)| a * b)
                .sum()
        })
    }

    /// The full matrix.
    pub fn to_matrix(&self) -> Matrix6<f64> {
        Matrix6::from_fn(|i, j| self.get(i, j))
    }
}

/// The cost of everything downstream of a body as a function of that body's
/// spatial twist `V` (angular-first, world-aligned), in square-root form:
/// `C(V) = ‖R V − z‖² + ρ` with `R` upper triangular (ALGORITHM.md §3a;
/// `P = RᵀR`, `r = Rᵀz`, `γ = zᵀz + ρ` of [`crate::Quadratic`]). The same
/// numbers in the same places as a `Quadratic`: the up message carries
/// either, and its status says which.
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct Factor {
    /// `R`, upper triangular.
    pub r: Tri6,
    /// `z`.
    pub z: Vector6<f64>,
    /// `ρ`: what no twist can remove.
    pub rho: f64,
    /// Size of the task terms folded in (sum of `‖W^½ H X(p)‖²_F`, the
    /// `trace P_t` of the information form), for rank decisions relative to
    /// the tasks; not part of `C`.
    pub scale: f64,
}

impl Default for Factor {
    fn default() -> Self {
        Factor::ZERO
    }
}

/// One row `[a | b]` of a least-squares system `‖A V − b‖²`: six
/// coefficients on `V` and the right-hand side.
pub type Row = [f64; 7];

impl Factor {
    /// No cost at all.
    pub const ZERO: Factor = Factor {
        r: Tri6::ZERO,
        z: Vector6::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        rho: 0.0,
        scale: 0.0,
    };

    /// `C(V) = ‖R V − z‖² + ρ`.
    pub fn cost(&self, v: &Twist) -> f64 {
        (self.r.mul_vec(v) - self.z).norm_squared() + self.rho
    }

    /// `C(0) = ‖z‖² + ρ`: at the root (`V = 0`), the optimal cost of the tick
    /// (ALGORITHM.md §3a).
    #[inline]
    pub fn at_rest(&self) -> f64 {
        self.z.norm_squared() + self.rho
    }

    /// Folds the rows `[a | b]` of `‖A V − b‖²` into the factor: the system
    /// `[R z; A b]` is made upper triangular again by one Householder
    /// reflection per column (ALGORITHM.md §3a: a task's rows, a Y node's
    /// other factors); what is left of the rows' right-hand sides, which
    /// no `V` can reach, adds its square to `ρ`. `rows` is consumed as
    /// scratch. `triangular`: row `k` is zero left of column `k` (the rows
    /// of another factor), so that columns of zeros cost nothing.
    #[inline]
    fn fold(&mut self, rows: &mut [Row], triangular: bool) {
        for j in 0..6 {
            // The rows that can be non-zero in column j.
            let live = if triangular {
                rows.len().min(j + 1)
            } else {
                rows.len()
            };
            let live = &mut rows[..live];
            let sigma: f64 = live.iter().map(|row| row[j] * row[j]).sum();
            if sigma == 0.0 {
                continue;
            }
            let d = ROW[j];
            let alpha = self.r.0[d];
            let norm = libm::sqrt(alpha * alpha + sigma);
            // R(j,j) becomes β = −sign(α) ‖·‖: no cancellation in α − β.
            let beta = if alpha > 0.0 { -norm } else { norm };
            let v0 = alpha - beta;
            // The reflection I − 2 v vᵀ / vᵀv with v = (v0, rows' column j).
            let f = 2.0 / (v0 * v0 + sigma);
            for c in j + 1..7 {
                let top = if c < 6 {
                    self.r.0[d + c - j]
                } else {
                    self.z[j]
                };
                let dot = v0 * top + live.iter().map(|row| row[c] * row[j]).sum::<f64>();
                let g = f * dot;
                let top = top - g * v0;
                if c < 6 {
                    self.r.0[d + c - j] = top;
                } else {
                    self.z[j] = top;
                }
                for row in live.iter_mut() {
                    row[c] -= g * row[j];
                }
            }
            self.r.0[d] = beta;
            for row in live.iter_mut() {
                row[j] = 0.0;
            }
        }
        self.rho += rows.iter().map(|row| row[6] * row[6]).sum::<f64>();
    }

    /// Adds a task's rows (ALGORITHM.md §3a): `rows[k] = [√w_k b_k | √w_k θ_k]`
    /// with `b_k` a row of `B = H X(p)`; `scale` grows by `Σ w_k ‖b_k‖²`.
    #[inline]
    pub fn add_rows(&mut self, rows: &mut [Row]) {
        self.scale += rows
            .iter()
            .map(|row| row[..6].iter().map(|x| x * x).sum::<f64>())
            .sum::<f64>();
        self.fold(rows, false);
    }

    /// The rows of one task row `b` (of `B = H X(p)`), weight `w` and desired
    /// value `theta`, ready for [`Factor::add_rows`]: `[√w b | √w θ]`.
    #[inline]
    pub fn row(b: &Vector6<f64>, w: f64, theta: f64) -> Row {
        let s = libm::sqrt(w);
        [
            s * b[0],
            s * b[1],
            s * b[2],
            s * b[3],
            s * b[4],
            s * b[5],
            s * theta,
        ]
    }

    /// The Y-node combine in square-root form (ALGORITHM.md §3a): folds
    /// `other`'s rows `[R_k z_k]` into this factor; the ρ's and scales add.
    /// A factor with no task rows in it yet (scale 0: `R = 0, z = 0`) takes
    /// `other`'s numbers as they are, so that a branch with no task changes
    /// no bit of its sibling's factor, whichever comes first (the
    /// sequential executor skips such branches, the runtime does not).
    #[inline]
    pub fn add(&mut self, other: &Factor) {
        if self.scale == 0.0 {
            *self = Factor {
                rho: self.rho + other.rho,
                ..*other
            };
            return;
        }
        let mut rows = [[0.0; 7]; 6];
        for (i, row) in rows.iter_mut().enumerate() {
            row[i..6].copy_from_slice(other.r.row(i));
            row[6] = other.z[i];
        }
        self.rho += other.rho;
        self.scale += other.scale;
        self.fold(&mut rows, true);
    }

    /// Joint elimination in square-root form (ALGORITHM.md §3a), in place:
    /// minimizes over `q̇` the cost `‖R (V + s q̇) − z‖² + μ q̇² + ρ`, leaving
    /// in `self` the cost as a function of `V` and returning the policy that
    /// attains it.
    ///
    /// With `a = R s`, the 7-row system `[√μ | 0ᵀ | 0; a | R | z]` (columns
    /// `q̇ | V | rhs`) is rotated so that its first column becomes
    /// `(d, 0, …, 0)`: Givens rotations of row 0 with the rows of `R` from
    /// the last up, which keep `R` upper triangular. Row 0 then reads
    /// `[d | gᵀ | η]`: `d² = μ + sᵀPs` (the `den` of §3), `k = g/d`,
    /// `k0 = η/d`; the other rows are the new `[R | z]`; `ρ` is unchanged.
    /// The rotations' radii `r_i = (μ + Σ_{j≥i} a_j²)^½` are taken from
    /// partial sums, so the six square roots do not wait on each other.
    /// Where `μ = 0` and `d²` is negligible against the tasks
    /// ([`RANK_TOLERANCE`], as in §3), the joint cannot move the cost: it
    /// keeps [`Policy::STILL`] and leaves `self` as is.
    ///
    /// `None` if the factor held a NaN or ±∞ (a received message's fault;
    /// every number is checked first).
    #[inline]
    pub fn eliminate(&mut self, s: &Screw, mu: f64) -> Option<Policy> {
        if !self.is_finite() {
            return None;
        }
        if self.scale == 0.0 {
            return Some(Policy::STILL);
        }
        let s = s.twist();
        let a = self.r.mul_vec(s);
        // Partial sums from the last row up: sums[i] = μ + Σ_{j≥i} a_j².
        let mut sums = [0.0; 7];
        sums[6] = mu;
        for i in (0..6).rev() {
            sums[i] = sums[i + 1] + a[i] * a[i];
        }
        if mu == 0.0 && sums[0] <= RANK_TOLERANCE * s.norm_squared() * self.scale {
            return Some(Policy::STILL);
        }
        let radius = sums.map(libm::sqrt);
        // Row 0: g (its V part) and η.
        let mut g = [0.0; 6];
        let mut eta = 0.0;
        for i in (0..6).rev() {
            if radius[i] == 0.0 {
                continue;
            }
            let inv = 1.0 / radius[i];
            let (c, sn) = (radius[i + 1] * inv, a[i] * inv);
            let row = &mut self.r.0[ROW[i]..ROW[i] + 6 - i];
            for (gj, rj) in g[i..].iter_mut().zip(row.iter_mut()) {
                let (top, low) = (*gj, *rj);
                *gj = c * top + sn * low;
                *rj = c * low - sn * top;
            }
            let (top, low) = (eta, self.z[i]);
            eta = c * top + sn * low;
            self.z[i] = c * low - sn * top;
        }
        let inv = 1.0 / radius[0];
        Some(Policy {
            k: Vector6::from(g) * inv,
            k0: eta * inv,
        })
    }

    /// A joint's pull on this cost, `‖R s‖²` (`sᵀ P s` of the information
    /// form; ALGORITHM.md §10).
    #[inline]
    pub fn pull(&self, s: &Screw) -> f64 {
        self.r.mul_vec(s.twist()).norm_squared()
    }

    /// Substitutes a joint's policy `q̇ = k0 − kᵀ V` into the cost of its
    /// link's twist `V + s q̇` (ALGORITHM.md §10, square-root form):
    /// `‖R (V + s q̇) − z‖² = ‖(R − a kᵀ) V − (z − a k0)‖²` with `a = R s`,
    /// made upper triangular again by Householder reflections (six rows
    /// stay six: `ρ` does not change).
    pub fn substitute(&mut self, s: &Screw, policy: &Policy) {
        let mut m = SMatrix::<f64, 6, 7>::zeros();
        self.substituted(s, policy, &mut m);
        triangularize(&mut m, 6);
        self.take_rows(&m);
    }

    /// [`Factor::substitute`] and [`Factor::add_damping`] in one
    /// triangularization: the six substituted rows and the damping row
    /// `[√μ kᵀ | √μ k0]`, seven rows made six (the seventh's remainder adds
    /// its square to `ρ`), the scale as `add_damping`'s.
    pub fn substitute_damped(&mut self, s: &Screw, policy: &Policy, mu: f64) {
        let mut m = SMatrix::<f64, 7, 7>::zeros();
        self.substituted(s, policy, &mut m);
        let w = libm::sqrt(mu);
        for j in 0..6 {
            m[(6, j)] = w * policy.k[j];
        }
        m[(6, 6)] = w * policy.k0;
        triangularize(&mut m, 6);
        self.take_rows(&m);
        self.rho += m[(6, 6)] * m[(6, 6)];
        self.scale += mu * (policy.k.norm_squared() + 1.0);
    }

    /// Rows 0..6 of `m`: `[R − a kᵀ | z − a k0]`, `a = R s`.
    fn substituted<const R: usize>(&self, s: &Screw, policy: &Policy, m: &mut SMatrix<f64, R, 7>) {
        let a = self.r.mul_vec(s.twist());
        for i in 0..6 {
            for j in i..6 {
                m[(i, j)] = self.r.get(i, j);
            }
            for j in 0..6 {
                m[(i, j)] -= a[i] * policy.k[j];
            }
            m[(i, 6)] = self.z[i] - a[i] * policy.k0;
        }
    }

    /// `R` and `z` from the upper-triangular rows 0..6 of `m`.
    fn take_rows<const R: usize>(&mut self, m: &SMatrix<f64, R, 7>) {
        for i in 0..6 {
            for j in i..6 {
                self.r.0[ROW[i] + j - i] = m[(i, j)];
            }
            self.z[i] = m[(i, 6)];
        }
    }

    /// Adds a joint's damping `μ q̇²` under its policy, `‖√μ (kᵀ V − k0)‖²`
    /// (ALGORITHM.md §10: the lowest level's, where a higher one eliminated
    /// the joint): one row folded in, its `μ (‖k‖² + 1)` added to the
    /// scale (a cost with rows in it has a scale, so that the lowest level's
    /// rank decision has one).
    pub fn add_damping(&mut self, mu: f64, policy: &Policy) {
        let w = libm::sqrt(mu);
        let k = &policy.k;
        let mut row = [[
            w * k[0],
            w * k[1],
            w * k[2],
            w * k[3],
            w * k[4],
            w * k[5],
            w * policy.k0,
        ]];
        self.scale += mu * (k.norm_squared() + 1.0);
        self.fold(&mut row, false);
    }

    /// True if every number is finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        all_finite(&self.r.0)
            && all_finite(self.z.as_slice())
            && (self.rho + self.scale).is_finite()
    }
}

/// Makes the first `cols` columns of `a` upper triangular by one Householder
/// reflection per column, applied to every column (zeros set exactly).
pub(crate) fn triangularize<const R: usize, const C: usize>(
    a: &mut SMatrix<f64, R, C>,
    cols: usize,
) {
    for j in 0..cols.min(R) {
        let sigma: f64 = (j + 1..R).map(|i| a[(i, j)] * a[(i, j)]).sum();
        if sigma == 0.0 {
            continue;
        }
        let alpha = a[(j, j)];
        let norm = libm::sqrt(alpha * alpha + sigma);
        let beta = if alpha > 0.0 { -norm } else { norm };
        let v0 = alpha - beta;
        let f = 2.0 / (v0 * v0 + sigma);
        for c in j + 1..C {
            let dot = v0 * a[(j, c)] + (j + 1..R).map(|i| a[(i, c)] * a[(i, j)]).sum::<f64>();
            let g = f * dot;
            a[(j, c)] -= g * v0;
            for i in j + 1..R {
                a[(i, c)] -= g * a[(i, j)];
            }
        }
        a[(j, j)] = beta;
        for i in j + 1..R {
            a[(i, j)] = 0.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::quadratic::Quadratic;
    use nalgebra::Vector3;

    fn rows() -> [(Vector6<f64>, f64, f64); 4] {
        [
            (Vector6::new(1.0, 0.2, -0.3, 0.5, 0.0, 1.0), 1.0, 0.5),
            (Vector6::new(0.0, 1.0, 0.4, -0.2, 0.7, 0.1), 2.0, -0.5),
            (Vector6::new(0.3, -0.1, 1.0, 0.0, 0.2, -0.6), 3.0, -1.5),
            (Vector6::new(0.1, 0.1, 0.0, 1.0, -0.2, 0.3), 0.5, 0.25),
        ]
    }

    /// The same rows in both forms.
    fn both() -> (Quadratic, Factor) {
        let mut q = Quadratic::ZERO;
        let mut f = Factor::ZERO;
        for (b, w, th) in rows() {
            q.add_row(&b, w, th);
            f.add_rows(&mut [Factor::row(&b, w, th)]);
        }
        (q, f)
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-13 * (1.0 + b.abs())
    }

    #[test]
    fn a_factor_holds_the_quadratic_of_its_rows() {
        let (q, f) = both();
        let r = f.r.to_matrix();
        assert!(((r.transpose() * r) - q.p.to_matrix()).norm() < 1e-13);
        assert!((r.transpose() * f.z - q.r).norm() < 1e-13);
        assert!(close(f.z.norm_squared() + f.rho, q.gamma));
        assert!(close(f.scale, q.scale));
        let v = Vector6::new(0.3, -1.0, 2.0, 0.1, 0.0, -0.4);
        assert!(close(f.cost(&v), q.cost(&v)));
        // Six dense rows fold as one call and as six.
        let mut one = Factor::ZERO;
        let mut many: [Row; 4] = rows().map(|(b, w, th)| Factor::row(&b, w, th));
        one.add_rows(&mut many);
        assert!(close(one.cost(&v), f.cost(&v)));
    }

    #[test]
    fn merging_factors_adds_their_costs() {
        let (_, f) = both();
        let mut g = Factor::ZERO;
        // A linear row at p = (0.2, 0.5, -1): b = [p × e_y; e_y]; an angular row [e_z; 0].
        let linear = Vector6::new(1.0, 0.0, 0.2, 0.0, 1.0, 0.0);
        g.add_rows(&mut [Factor::row(&linear, 2.0, 0.3)]);
        let angular = Vector6::new(0.0, 0.0, 1.0, 0.0, 0.0, 0.0);
        g.add_rows(&mut [Factor::row(&angular, 0.7, -0.1)]);
        let mut sum = f;
        sum.add(&g);
        for v in [
            Vector6::zeros(),
            Vector6::new(0.3, -1.0, 2.0, 0.1, 0.0, -0.4),
            Vector6::new(-0.7, 0.1, 0.0, 1.0, 0.5, 0.2),
        ] {
            assert!(close(sum.cost(&v), f.cost(&v) + g.cost(&v)));
        }
        assert!((0..6).all(|i| (0..i).all(|j| sum.r.get(i, j) == 0.0)));
    }

    #[test]
    fn elimination_gives_the_policy_and_cost_of_the_information_form() {
        let (q, f) = both();
        let s = Screw::revolute(&Vector3::new(0.0, 0.6, 0.8), &Vector3::new(0.2, -0.1, 0.3));
        for mu in [0.0, 1e-3, 0.5] {
            let (mut qa, mut fa) = (q, f);
            let pq = qa.eliminate(&s, mu).unwrap();
            let pf = fa.eliminate(&s, mu).unwrap();
            assert!(
                (pq.k - pf.k).norm() < 1e-12 && close(pq.k0, pf.k0),
                "{pq:?} {pf:?}"
            );
            let v = Vector6::new(0.1, 0.2, -0.3, 0.4, -0.5, 0.6);
            assert!(close(fa.cost(&v), qa.cost(&v)));
            assert!(close(fa.at_rest(), qa.gamma));
        }
    }

    #[test]
    fn an_undamped_joint_that_cannot_move_the_cost_passes_it_on() {
        let mut f = Factor::ZERO;
        let angular = Vector6::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        f.add_rows(&mut [Factor::row(&angular, 1.0, 2.0)]);
        let before = f;
        let pol = f.eliminate(&Screw::prismatic(&Vector3::new(1.0, 0.0, 0.0)), 0.0);
        assert_eq!((f, pol), (before, Some(Policy::STILL)));
    }
}
