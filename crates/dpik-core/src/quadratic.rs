//! The value function each PCU passes up (ALGORITHM.md §3) and the policy it
//! keeps for the way down (§4).

use crate::error::all_finite;
use crate::screw::{Screw, Twist};
use nalgebra::{Matrix6, Vector3, Vector6};

/// A symmetric 6×6 matrix stored as its 21-number upper triangle, row by row:
/// `(0,0) (0,1) … (0,5) (1,1) … (5,5)`.
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(transparent)]
pub struct Sym6(pub [f64; 21]);

/// Start of each row of a packed 6×6 upper triangle (of a [`Sym6`] or a
/// [`crate::Tri6`]).
pub(crate) const ROW: [usize; 6] = [0, 6, 11, 15, 18, 20];

impl Sym6 {
    /// The zero matrix.
    pub const ZERO: Sym6 = Sym6([0.0; 21]);

    /// Entry `(i, j)`, either triangle.
    #[inline]
    pub fn get(&self, i: usize, j: usize) -> f64 {
        let (a, b) = if i <= j { (i, j) } else { (j, i) };
        self.0[ROW[a] + b - a]
    }

    /// `P x`.
    #[inline]
    pub fn mul_vec(&self, x: &Vector6<f64>) -> Vector6<f64> {
        let a = &self.0;
        let mut y = [0.0; 6];
        let mut k = 0;
        for i in 0..6 {
            y[i] += a[k] * x[i];
            k += 1;
            for j in i + 1..6 {
                y[i] += a[k] * x[j];
                y[j] += a[k] * x[i];
                k += 1;
            }
        }
        Vector6::from(y)
    }

    /// `P(i, j) += x` (and so `P(j, i)`), for `i ≤ j`.
    #[inline]
    pub fn add(&mut self, i: usize, j: usize, x: f64) {
        self.0[ROW[i] + j - i] += x;
    }

    /// `P += c x xᵀ`.
    #[inline]
    pub fn add_outer(&mut self, c: f64, x: &Vector6<f64>) {
        let mut k = 0;
        for i in 0..6 {
            let ci = c * x[i];
            for j in i..6 {
                self.0[k] += ci * x[j];
                k += 1;
            }
        }
    }

    /// The trace.
    #[inline]
    pub fn trace(&self) -> f64 {
        ROW.iter().map(|&k| self.0[k]).sum()
    }

    /// The full matrix.
    pub fn to_matrix(&self) -> Matrix6<f64> {
        Matrix6::from_fn(|i, j| self.get(i, j))
    }

    /// The upper triangle of `m` (its lower triangle is not read).
    pub fn from_matrix(m: &Matrix6<f64>) -> Sym6 {
        let mut s = Sym6::ZERO;
        let mut k = 0;
        for i in 0..6 {
            for j in i..6 {
                s.0[k] = m[(i, j)];
                k += 1;
            }
        }
        s
    }
}

/// Which form of the value function a network's up messages carry: the
/// information form `(P, r, γ)` of ALGORITHM.md §3 ([`Quadratic`]) or the
/// square-root form `(R, z, ρ)` of §3a ([`crate::Factor`]). One network uses
/// one form for all its PCUs; the up message's status says which.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Form {
    /// `(P, r, γ)`: the cheaper tick, exact where every joint is damped
    /// ([`Form::SQUARE_ROOT_BELOW`]).
    #[default]
    Information,
    /// `(R, z, ρ)`: exact without damping too.
    SquareRoot,
}

impl Form {
    /// The smallest μ at which the information form is used: below it, on
    /// any joint, a network passes its messages in square-root form. The
    /// information form squares the conditioning of the tick's least-squares
    /// problem (ALGORITHM.md §3a); with every μ_i at least this, the tests
    /// hold it to the oracle at 1e-9 (README, "Numerics").
    pub const SQUARE_ROOT_BELOW: f64 = 1e-6;

    /// The form for a network whose joints have the dampings `mu`:
    /// square-root if some μ_i is below [`Form::SQUARE_ROOT_BELOW`].
    pub fn for_damping(mu: impl IntoIterator<Item = f64>) -> Form {
        if mu.into_iter().any(|m| m < Form::SQUARE_ROOT_BELOW) {
            Form::SquareRoot
        } else {
            Form::Information
        }
    }
}

/// Below this fraction of `‖s‖² · scale`, an undamped joint's `sᵀ P s` is taken
/// as zero: the joint cannot move the downstream cost (ALGORITHM.md §3, the
/// `den = 0` case). `scale` is the sum of the traces of the task quadratics
/// downstream, so the test stays relative to the tasks' own size after the
/// elimination has cancelled most of `P`. Used only where `μ = 0`.
pub const RANK_TOLERANCE: f64 = 1e-12;

/// The cost of everything downstream of a body as a function of that body's
/// spatial twist `V` (angular-first, world-aligned):
/// `C(V) = Vᵀ P V − 2 rᵀ V + γ` (ALGORITHM.md §3).
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct Quadratic {
    /// `P`, symmetric PSD.
    pub p: Sym6,
    /// `r`.
    pub r: Vector6<f64>,
    /// `γ`: at the root (`V = 0`), the optimal cost of the tick.
    pub gamma: f64,
    /// Size of the task terms folded in (sum of their `trace P_t`), for rank
    /// decisions relative to the tasks; not part of `C`.
    pub scale: f64,
}

/// What a joint keeps from its elimination: `q̇ = k0 − kᵀ V_parent` (ALGORITHM.md §4).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Policy {
    /// Feedback on the parent's twist, `k_i = P s / den`.
    pub k: Vector6<f64>,
    /// Feed-forward, `k0_i = sᵀ r / den`.
    pub k0: f64,
}

impl Policy {
    /// A joint that does not move: `k = 0, k0 = 0`.
    pub const STILL: Policy = Policy {
        k: Vector6::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        k0: 0.0,
    };

    /// A joint held at `q̇ = value` whatever its parent's twist (at a
    /// bound, ALGORITHM.md §12): `k = 0, k0 = value`.
    pub const fn held(value: f64) -> Policy {
        Policy {
            k: Vector6::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
            k0: value,
        }
    }

    /// `q̇_i = k0_i − k_iᵀ V_parent` (ALGORITHM.md §4); rad/s or m/s.
    #[inline]
    pub fn apply(&self, v_parent: &Twist) -> f64 {
        self.k0 - self.k.dot(v_parent)
    }
}

impl Default for Quadratic {
    fn default() -> Self {
        Quadratic::ZERO
    }
}

impl Quadratic {
    /// No cost at all.
    pub const ZERO: Quadratic = Quadratic {
        p: Sym6::ZERO,
        r: Vector6::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        gamma: 0.0,
        scale: 0.0,
    };

    /// `C(V)`.
    pub fn cost(&self, v: &Twist) -> f64 {
        v.dot(&self.p.mul_vec(v)) - 2.0 * self.r.dot(v) + self.gamma
    }

    /// Adds one task row: `b` is a row of `B = H X(p)`, `w` its weight, `theta`
    /// its desired value. `P += w b bᵀ, r += w θ b, γ += w θ²` (ALGORITHM.md §3,
    /// a task's contribution with diagonal `W`, summed row by row).
    #[inline]
    pub fn add_row(&mut self, b: &Vector6<f64>, w: f64, theta: f64) {
        self.p.add_outer(w, b);
        self.r += (w * theta) * b;
        self.gamma += w * theta * theta;
        self.scale += w * b.norm_squared();
    }

    /// Adds the three angular rows `h = [e_i; 0]` of a task (an orientation
    /// task, the first half of a pose task): `B` rows `[e_i; 0]` whatever
    /// the tool point, so `P_ωω += diag(w)`, `r_ω += w ∘ θ`, `γ += Σ w θ²`
    /// (ALGORITHM.md §3, the closed form of three [`Quadratic::add_row`]s;
    /// θ in rad/s).
    #[inline]
    pub fn add_angular_rows(&mut self, w: &[f64; 3], theta: &[f64; 3]) {
        for i in 0..3 {
            self.p.add(i, i, w[i]);
            self.r[i] += w[i] * theta[i];
            self.gamma += w[i] * theta[i] * theta[i];
            self.scale += w[i];
        }
    }

    /// Adds the three linear rows `h = [0; e_i]` of a task whose tool point
    /// is `p` (world, m; a position task, the second half of a pose task):
    /// `B` rows `[u_i; e_i]` with `u_i = p × e_i`, so, with `C = diag(w)`,
    /// `P_ωω += Σ w_i u_i u_iᵀ`, `P_ωv += [p]× C`, `P_vv += C`,
    /// `r_ω += p × (C θ)`, `r_v += C θ`, `γ += Σ w θ²` (ALGORITHM.md §3, the
    /// closed form of three [`Quadratic::add_row`]s; θ in m/s).
    #[inline]
    pub fn add_linear_rows(&mut self, p: &Vector3<f64>, w: &[f64; 3], theta: &[f64; 3]) {
        let u = [
            Vector3::new(0.0, p.z, -p.y),
            Vector3::new(-p.z, 0.0, p.x),
            Vector3::new(p.y, -p.x, 0.0),
        ];
        for a in 0..3 {
            for b in a..3 {
                let ab =
                    w[0] * u[0][a] * u[0][b] + w[1] * u[1][a] * u[1][b] + w[2] * u[2][a] * u[2][b];
                self.p.add(a, b, ab);
            }
            // P_ωv: row a, column 3 + i holds w_i u_i[a].
            for i in 0..3 {
                self.p.add(a, 3 + i, w[i] * u[i][a]);
            }
            self.p.add(3 + a, 3 + a, w[a]);
        }
        let ct = Vector3::new(w[0] * theta[0], w[1] * theta[1], w[2] * theta[2]);
        let top = p.cross(&ct);
        for i in 0..3 {
            self.r[i] += top[i];
            self.r[3 + i] += ct[i];
            self.gamma += ct[i] * theta[i];
            self.scale += w[i] * (u[i].norm_squared() + 1.0);
        }
    }

    /// The Y-node combine: `P = Σ P_k, r = Σ r_k, γ = Σ γ_k` (ALGORITHM.md §3).
    #[inline]
    pub fn add(&mut self, other: &Quadratic) {
        for (a, b) in self.p.0.iter_mut().zip(other.p.0.iter()) {
            *a += *b;
        }
        self.r += other.r;
        self.gamma += other.gamma;
        self.scale += other.scale;
    }

    /// Joint elimination (ALGORITHM.md §3), in place: minimizes over `q̇` the
    /// cost `C(V + s q̇) + μ q̇²`, leaving in `self` the cost as a function of
    /// `V` and returning the policy that attains it.
    ///
    /// `Ps = P s; den = μ + sᵀPs; σ = sᵀ r`, keeps `k = Ps/den, k0 = σ/den`,
    /// leaves `P − Ps Psᵀ/den, r − Ps σ/den, γ − σ²/den`. Where `μ = 0` and
    /// `sᵀPs` is negligible against the tasks ([`RANK_TOLERANCE`]), the joint
    /// cannot move the cost: it keeps [`Policy::STILL`] and leaves `self` as is.
    ///
    /// `None` if the cost held a NaN or ±∞ (a received message's fault): the
    /// check rides on what the elimination computes, since `P s` multiplies
    /// every entry of `P` (NaN·0 and ∞·0 are NaN), `sᵀr` every entry of `r`,
    /// and `k`, `k0`, `γ'` and the scale are summed once; where the
    /// elimination stops early, every number is checked.
    #[inline]
    pub fn eliminate(&mut self, s: &Screw, mu: f64) -> Option<Policy> {
        // No task downstream (scale 0: every row had w ‖b‖² = 0, so P = 0 and
        // r = 0): the elimination would change nothing and give k = 0, k0 = 0.
        if self.scale == 0.0 {
            return self.is_finite().then_some(Policy::STILL);
        }
        let s = s.twist();
        let ps = self.p.mul_vec(s);
        let sps = s.dot(&ps);
        if mu == 0.0 && sps <= RANK_TOLERANCE * s.norm_squared() * self.scale {
            return self.is_finite().then_some(Policy::STILL);
        }
        let inv = 1.0 / (mu + sps);
        let sigma = s.dot(&self.r);
        let k0 = sigma * inv;
        self.p.add_outer(-inv, &ps);
        self.r -= ps * k0;
        self.gamma -= sigma * k0;
        let policy = Policy { k: ps * inv, k0 };
        (policy.k.sum() + k0 + self.gamma + self.scale)
            .is_finite()
            .then_some(policy)
    }

    /// A joint's pull on this cost: `sᵀ P s`, how much its `q̇` can change
    /// it (ALGORITHM.md §10's `a_k`).
    #[inline]
    pub fn pull(&self, s: &Screw) -> f64 {
        let s = s.twist();
        s.dot(&self.p.mul_vec(s))
    }

    /// Substitutes a joint's policy `q̇ = k0 − kᵀ V` into the cost of its
    /// link's twist `V + s q̇`, leaving the cost of its parent's twist `V`
    /// (ALGORITHM.md §10, a level below the one that eliminated the joint):
    /// with `M = I − s kᵀ`, `m = s k0`: `P ← MᵀPM`, `r ← Mᵀ(r − P m)`,
    /// `γ ← mᵀPm − 2 rᵀm + γ`. The scale stays: it is the level's tasks'.
    #[inline]
    pub fn substitute(&mut self, s: &Screw, policy: &Policy) {
        let s = s.twist();
        let u = self.p.mul_vec(s);
        let c = s.dot(&u);
        let sr = s.dot(&self.r);
        let (k, k0) = (&policy.k, policy.k0);
        let mut at = 0;
        for i in 0..6 {
            for j in i..6 {
                self.p.0[at] += c * k[i] * k[j] - u[i] * k[j] - k[i] * u[j];
                at += 1;
            }
        }
        self.r -= u * k0 + k * (sr - c * k0);
        self.gamma += k0 * (c * k0 - 2.0 * sr);
    }

    /// Adds a joint's damping `μ q̇²` under its policy, `μ (k0 − kᵀ V)²`
    /// (ALGORITHM.md §10: the lowest level's, where a higher one eliminated
    /// the joint), its `μ (‖k‖² + 1)` added to the scale (a cost with rows
    /// in it has a scale, so that the lowest level's rank decision has one).
    #[inline]
    pub fn add_damping(&mut self, mu: f64, policy: &Policy) {
        self.scale += mu * (policy.k.norm_squared() + 1.0);
        self.p.add_outer(mu, &policy.k);
        self.r += policy.k * (mu * policy.k0);
        self.gamma += mu * policy.k0 * policy.k0;
    }

    /// True if every number is finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        all_finite(&self.p.0)
            && all_finite(self.r.as_slice())
            && (self.gamma + self.scale).is_finite()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn spd() -> Quadratic {
        let mut q = Quadratic::ZERO;
        let rows = [
            Vector6::new(1.0, 0.2, -0.3, 0.5, 0.0, 1.0),
            Vector6::new(0.0, 1.0, 0.4, -0.2, 0.7, 0.1),
            Vector6::new(0.3, -0.1, 1.0, 0.0, 0.2, -0.6),
        ];
        for (i, b) in rows.iter().enumerate() {
            q.add_row(b, 1.0 + i as f64, 0.5 - i as f64);
        }
        q
    }

    #[test]
    fn packed_product_matches_full_matrix() {
        let q = spd();
        let x = Vector6::new(0.3, -1.0, 2.0, 0.1, 0.0, -0.4);
        let full = q.p.to_matrix() * x;
        assert!((q.p.mul_vec(&x) - full).norm() < 1e-14);
        assert_eq!(Sym6::from_matrix(&q.p.to_matrix()), q.p);
        assert!((q.p.trace() - q.p.to_matrix().trace()).abs() < 1e-14);
    }

    #[test]
    fn closed_forms_of_the_usual_rows_equal_row_by_row_sums() {
        let p = Vector3::new(0.3, -1.2, 0.7);
        let (w, th) = ([0.5, 2.0, 1.5], [0.1, -0.4, 0.9]);
        let mut closed = spd();
        closed.add_angular_rows(&w, &th);
        closed.add_linear_rows(&p, &w, &th);
        let mut rows = spd();
        for i in 0..3 {
            let mut b = Vector6::zeros();
            b[i] = 1.0;
            rows.add_row(&b, w[i], th[i]);
        }
        for i in 0..3 {
            let mut h = Vector3::zeros();
            h[i] = 1.0;
            let top = p.cross(&h);
            let b = Vector6::new(top.x, top.y, top.z, h.x, h.y, h.z);
            rows.add_row(&b, w[i], th[i]);
        }
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-14 * (1.0 + b.abs());
        assert!(
            closed.p.0.iter().zip(&rows.p.0).all(|(a, b)| close(*a, *b)),
            "{closed:?} {rows:?}"
        );
        assert!(closed
            .r
            .iter()
            .zip(rows.r.iter())
            .all(|(a, b)| close(*a, *b)));
        assert!(close(closed.gamma, rows.gamma) && close(closed.scale, rows.scale));
    }

    #[test]
    fn elimination_attains_the_minimum_over_qdot() {
        // For any parent twist V, C'(V) = min over q̇ of C(V + s q̇) + μ q̇², and the
        // policy's q̇ attains it.
        let q = spd();
        let s = Screw::revolute(&Vector3::new(0.0, 0.0, 1.0), &Vector3::new(0.2, -0.1, 0.0));
        let mu = 0.01;
        let mut after = q;
        let pol = after.eliminate(&s, mu).unwrap();
        let v = Vector6::new(0.1, 0.2, -0.3, 0.4, -0.5, 0.6);
        let qd = pol.apply(&v);
        let at = |x: f64| q.cost(&(v + s.twist() * x)) + mu * x * x;
        assert!((after.cost(&v) - at(qd)).abs() < 1e-12);
        // The minimum: both neighbours cost more.
        assert!(at(qd + 1e-4) > at(qd) && at(qd - 1e-4) > at(qd));
    }

    #[test]
    fn a_joint_with_no_task_downstream_skips_exactly_what_elimination_would_do() {
        let mut q = Quadratic::ZERO;
        q.gamma = 0.7; // a task row with b = 0 adds only to γ
        let s = Screw::revolute(&Vector3::new(0.0, 0.0, 1.0), &Vector3::new(0.2, -0.1, 0.0));
        let mut skipped = q;
        assert_eq!(skipped.eliminate(&s, 1e-3), Some(Policy::STILL));
        assert_eq!(skipped, q);
        // The general formulas give the same numbers.
        q.scale = f64::MIN_POSITIVE;
        let mut full = q;
        let pol = full.eliminate(&s, 1e-3).unwrap();
        assert_eq!((pol.k, pol.k0), (Policy::STILL.k, Policy::STILL.k0));
        assert_eq!((full.p, full.r, full.gamma), (q.p, q.r, q.gamma));
    }

    #[test]
    fn a_non_finite_number_anywhere_fails_the_elimination() {
        let s = Screw::revolute(&Vector3::new(0.0, 0.0, 1.0), &Vector3::zeros());
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            for at in 0..29 {
                for mu in [0.0, 1e-3] {
                    let mut q = spd();
                    match at {
                        0..=20 => q.p.0[at] = bad,
                        21..=26 => q.r[at - 21] = bad,
                        27 => q.gamma = bad,
                        _ => q.scale = bad,
                    }
                    assert_eq!(q.eliminate(&s, mu), None, "{bad} at {at}, μ = {mu}");
                }
            }
        }
    }

    #[test]
    fn undamped_joint_that_cannot_move_the_cost_passes_it_on() {
        // Only angular rows: a prismatic joint does not change the cost.
        let mut q = Quadratic::ZERO;
        q.add_row(&Vector6::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.0), 1.0, 2.0);
        let s = Screw::prismatic(&Vector3::new(1.0, 0.0, 0.0));
        let mut after = q;
        let pol = after.eliminate(&s, 0.0);
        assert_eq!(after, q);
        assert_eq!(pol, Some(Policy::STILL));
    }
}
