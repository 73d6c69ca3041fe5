//! The cost on the coupled paths of a relative task (ALGORITHM.md §9): a
//! quadratic in `x = (V, V_o)`, the body's spatial twist and the other
//! end's (`V_b` on the a-path, `V_c` on the b-path), both angular-first in
//! world axes, in either form of §3/§3a; and the affine map
//! `V_b = G V + F V_c + f` the b-path carries up.

// Index loops over matrix entries read as the math does.
#![allow(clippy::needless_range_loop)]

use crate::cost::Cost;
use crate::error::all_finite;
use crate::factor::{triangularize, Factor, Row, Tri6};
use crate::quadratic::{Form, Policy, Quadratic, Sym6, RANK_TOLERANCE, ROW};
use crate::screw::{Screw, Twist};
use nalgebra::{Matrix6, SMatrix, SVector, Vector6};

/// Size of `x = (V, V_o)`.
pub const WIDE: usize = 12;

/// A 12×12 matrix.
pub type Mat12 = SMatrix<f64, WIDE, WIDE>;
/// A 12-vector `(V, V_o)`.
pub type Vec12 = SVector<f64, WIDE>;

/// The cost of everything on one side of a coupled path as a function of
/// `x = (V, V_o)` (ALGORITHM.md §9): `xᵀ P x − 2 rᵀ x + γ` in the
/// information form, `‖R x − z‖² + ρ` in square-root form (`R` upper
/// triangular). Which form is the message's ([`crate::Status::SQUARE_ROOT`]).
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct Wide {
    /// `P` (symmetric) or `R` (upper triangular, zeros below).
    pub m: Mat12,
    /// `r` or `z`.
    pub v: Vec12,
    /// `γ` or `ρ`.
    pub c: f64,
    /// Size of the task terms folded in, as [`Quadratic::scale`].
    pub scale: f64,
}

/// The twist of body `b` as the b-path's policies make it (ALGORITHM.md §9
/// step 3): `V_b = G V + F V_c + f`, `V` the twist of the body the message
/// reaches, `V_c` the common ancestor's.
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct Map {
    /// `G`.
    pub g: Matrix6<f64>,
    /// `F`.
    pub f: Matrix6<f64>,
    /// `f`.
    pub offset: Vector6<f64>,
}

impl Map {
    /// At `b` itself: `G = I, F = 0, f = 0`.
    pub fn identity() -> Map {
        Map {
            g: Matrix6::identity(),
            f: Matrix6::zeros(),
            offset: Vector6::zeros(),
        }
    }

    /// Through a b-path joint of screw `s` whose policy is
    /// `q̇ = k0 − k₁ᵀ V_parent − k₂ᵀ V_c` (ALGORITHM.md §9 step 3):
    /// `G' = G (I − s k₁ᵀ)`, `F' = F − G s k₂ᵀ`, `f' = f + G s k0`.
    pub fn through(&mut self, s: &Twist, policy: &Policy, k2: &Twist) {
        let gs = self.g * s;
        self.g -= gs * policy.k.transpose();
        self.f -= gs * k2.transpose();
        self.offset += gs * policy.k0;
    }

    /// `V_b = (G + F) V_c + f` at the common ancestor, whose twist is `v_c`.
    pub fn predict(&self, v_c: &Twist) -> Twist {
        (self.g + self.f) * v_c + self.offset
    }

    /// True if every number is finite.
    pub fn is_finite(&self) -> bool {
        all_finite(self.g.as_slice())
            && all_finite(self.f.as_slice())
            && all_finite(self.offset.as_slice())
    }
}

impl Wide {
    /// No cost at all (either form).
    pub const ZERO: Wide = Wide {
        m: Mat12::from_array_storage(nalgebra::ArrayStorage([[0.0; WIDE]; WIDE])),
        v: Vec12::from_array_storage(nalgebra::ArrayStorage([[0.0; WIDE]])),
        c: 0.0,
        scale: 0.0,
    };

    /// The cost at `x` in `form`.
    pub fn cost(&self, form: Form, x: &Vec12) -> f64 {
        match form {
            Form::Information => x.dot(&(self.m * x)) - 2.0 * self.v.dot(x) + self.c,
            Form::SquareRoot => (self.m * x - self.v).norm_squared() + self.c,
        }
    }

    /// True if every number is finite.
    pub fn is_finite(&self) -> bool {
        all_finite(self.m.as_slice())
            && all_finite(self.v.as_slice())
            && (self.c + self.scale).is_finite()
    }

    /// Folds rows `[A | b]` (13 numbers each, at most 6) into a square-root
    /// cost (ALGORITHM.md §3a): the rows left below the twelve add their
    /// right-hand sides' squares to `ρ`.
    fn fold(&mut self, rows: &[[f64; WIDE + 1]]) {
        let mut a = SMatrix::<f64, 18, 13>::zeros();
        for i in 0..WIDE {
            for j in 0..WIDE {
                a[(i, j)] = self.m[(i, j)];
            }
            a[(i, WIDE)] = self.v[i];
        }
        for (k, row) in rows.iter().take(6).enumerate() {
            for j in 0..=WIDE {
                a[(WIDE + k, j)] = row[j];
            }
        }
        triangularize(&mut a, WIDE);
        for i in 0..WIDE {
            for j in 0..WIDE {
                self.m[(i, j)] = a[(i, j)];
            }
            self.v[i] = a[(i, WIDE)];
        }
        self.c += (WIDE..18).map(|i| a[(i, WIDE)] * a[(i, WIDE)]).sum::<f64>();
    }

    /// Adds a 6-dim cost of `V`, the first slot (ALGORITHM.md §9: everything
    /// on the path that is not the relative task): in the information form
    /// `P₁₁ += P, r₁ += r`; in square-root form its rows `[R 0 | z]` folded.
    pub fn add_first(&mut self, form: Form, six: &Cost) {
        match (form, six) {
            (Form::Information, Cost::Information(q)) => {
                for i in 0..6 {
                    for j in 0..6 {
                        self.m[(i, j)] += q.p.get(i, j);
                    }
                    self.v[i] += q.r[i];
                }
                self.c += q.gamma;
                self.scale += q.scale;
            }
            (_, Cost::SquareRoot(f)) => {
                let mut rows = [[0.0; WIDE + 1]; 6];
                for (i, row) in rows.iter_mut().enumerate() {
                    for j in i..6 {
                        row[j] = f.r.get(i, j);
                    }
                    row[WIDE] = f.z[i];
                }
                self.fold(&rows);
                self.c += f.rho;
                self.scale += f.scale;
            }
            // The caller passes the cost in its own form.
            (Form::SquareRoot, Cost::Information(_)) => {}
        }
    }

    /// Adds a relative task's terms `‖θ̄ − B V + B V_o‖²_W` (ALGORITHM.md §9
    /// step 1), from its terms in `V` alone: `[[P, −P], [−P, P]]`, `(r, −r)`,
    /// `γ` (information form, `relative`), or its rows `[√w b | √w θ]`
    /// made `[√w b | −√w b | √w θ]` (square-root form, `rows`).
    pub fn add_relative(&mut self, form: Form, relative: &Quadratic, rows: &[Row]) {
        match form {
            Form::Information => {
                for i in 0..6 {
                    for j in 0..6 {
                        let p = relative.p.get(i, j);
                        self.m[(i, j)] += p;
                        self.m[(i, 6 + j)] -= p;
                        self.m[(6 + i, j)] -= p;
                        self.m[(6 + i, 6 + j)] += p;
                    }
                    self.v[i] += relative.r[i];
                    self.v[6 + i] -= relative.r[i];
                }
                self.c += relative.gamma;
                self.scale += relative.scale;
            }
            Form::SquareRoot => {
                let mut wide = [[0.0; WIDE + 1]; 6];
                for (w, row) in wide.iter_mut().zip(rows) {
                    for j in 0..6 {
                        w[j] = row[j];
                        w[6 + j] = -row[j];
                    }
                    w[WIDE] = row[6];
                    self.scale += row[..6].iter().map(|x| x * x).sum::<f64>();
                }
                self.fold(&wide[..rows.len().min(6)]);
            }
        }
    }

    /// Joint elimination on a coupled path (ALGORITHM.md §9 steps 1 and 3,
    /// §3/§3a with `s` padded to `(s, 0)`): minimizes over `q̇` the cost at
    /// `(V + s q̇, V_o)` plus `μ q̇²`, leaving the cost of `(V, V_o)` and
    /// returning the policy `q̇ = k0 − k₁ᵀ V − k₂ᵀ V_o` as `(k₁, k0)` and `k₂`.
    /// Where `μ = 0` and the joint cannot move the cost ([`RANK_TOLERANCE`]),
    /// [`Policy::STILL`] and the cost unchanged. `None` on a non-finite number.
    pub fn eliminate(&mut self, form: Form, s: &Screw, mu: f64) -> Option<(Policy, Twist)> {
        if !self.is_finite() {
            return None;
        }
        let still = Some((Policy::STILL, Twist::zeros()));
        if self.scale == 0.0 {
            return still;
        }
        let s = s.twist();
        let tol = RANK_TOLERANCE * s.norm_squared() * self.scale;
        let out = match form {
            Form::Information => {
                let ps: Vec12 = self.m.fixed_columns::<6>(0) * s;
                let sps = s.dot(&ps.fixed_rows::<6>(0));
                if mu == 0.0 && sps <= tol {
                    return still;
                }
                let inv = 1.0 / (mu + sps);
                let sigma = s.dot(&self.v.fixed_rows::<6>(0));
                let k0 = sigma * inv;
                self.m -= (ps * ps.transpose()) * inv;
                self.v -= ps * k0;
                self.c -= sigma * k0;
                let k = ps * inv;
                (
                    Policy {
                        k: k.fixed_rows::<6>(0).into_owned(),
                        k0,
                    },
                    k.fixed_rows::<6>(6).into_owned(),
                )
            }
            Form::SquareRoot => {
                let a: Vec12 = self.m.fixed_columns::<6>(0) * s;
                if mu == 0.0 && a.norm_squared() <= tol {
                    return still;
                }
                // Columns q̇ | x | rhs; row 0 the damping row [√μ | 0 | 0].
                let mut sys = SMatrix::<f64, 13, 14>::zeros();
                sys[(0, 0)] = libm::sqrt(mu);
                for i in 0..WIDE {
                    sys[(i + 1, 0)] = a[i];
                    for j in i..WIDE {
                        sys[(i + 1, j + 1)] = self.m[(i, j)];
                    }
                    sys[(i + 1, WIDE + 1)] = self.v[i];
                }
                triangularize(&mut sys, WIDE + 1);
                let d = sys[(0, 0)];
                if d == 0.0 {
                    return still;
                }
                for i in 0..WIDE {
                    for j in 0..WIDE {
                        self.m[(i, j)] = sys[(i + 1, j + 1)];
                    }
                    self.v[i] = sys[(i + 1, WIDE + 1)];
                }
                let k = Vec12::from_fn(|j, _| sys[(0, j + 1)] / d);
                (
                    Policy {
                        k: k.fixed_rows::<6>(0).into_owned(),
                        k0: sys[(0, WIDE + 1)] / d,
                    },
                    k.fixed_rows::<6>(6).into_owned(),
                )
            }
        };
        (out.0.k.sum() + out.0.k0 + out.1.sum() + self.c)
            .is_finite()
            .then_some(out)
    }

    /// A joint's pull on this cost, its `s` padded to `(s, 0)`: `sᵀ P₁₁ s`,
    /// or `‖R[:, :6] s‖²` in square-root form (ALGORITHM.md §10's `a_k`).
    pub fn pull(&self, form: Form, s: &Screw) -> f64 {
        let a: Vec12 = self.m.fixed_columns::<6>(0) * s.twist();
        match form {
            Form::Information => s.twist().dot(&a.fixed_rows::<6>(0)),
            Form::SquareRoot => a.norm_squared(),
        }
    }

    /// Substitutes a joint's policy `q̇ = k0 − k₁ᵀ V − k₂ᵀ V_o` into the cost
    /// of `(V + s q̇, V_o)`, leaving the cost of `(V, V_o)` (ALGORITHM.md
    /// §10 on a coupled path): with `ŝ = (s, 0)`, `k = (k₁, k₂)`, as
    /// [`Quadratic::substitute`] in 12 dimensions, or in square-root form
    /// `[R − (R ŝ) kᵀ | z − (R ŝ) k0]` made triangular again.
    pub fn substitute(&mut self, form: Form, s: &Screw, policy: &Policy, k2: &Twist) {
        let k = Vec12::from_fn(|i, _| if i < 6 { policy.k[i] } else { k2[i - 6] });
        let k0 = policy.k0;
        let u: Vec12 = self.m.fixed_columns::<6>(0) * s.twist();
        match form {
            Form::Information => {
                let c = s.twist().dot(&u.fixed_rows::<6>(0));
                let sr = s.twist().dot(&self.v.fixed_rows::<6>(0));
                self.m += (k * k.transpose()) * c - u * k.transpose() - k * u.transpose();
                self.v -= u * k0 + k * (sr - c * k0);
                self.c += k0 * (c * k0 - 2.0 * sr);
            }
            Form::SquareRoot => {
                let mut a = SMatrix::<f64, WIDE, 13>::zeros();
                for i in 0..WIDE {
                    for j in 0..WIDE {
                        a[(i, j)] = self.m[(i, j)] - u[i] * k[j];
                    }
                    a[(i, WIDE)] = self.v[i] - u[i] * k0;
                }
                triangularize(&mut a, WIDE);
                for i in 0..WIDE {
                    for j in 0..WIDE {
                        self.m[(i, j)] = a[(i, j)];
                    }
                    self.v[i] = a[(i, WIDE)];
                }
            }
        }
    }

    /// Adds a joint's damping `μ q̇²` under its policy on a coupled path,
    /// `μ (k0 − k₁ᵀ V − k₂ᵀ V_o)²` (ALGORITHM.md §10: the lowest level's),
    /// its `μ (‖k‖² + 1)` added to the scale as in [`Quadratic::add_damping`].
    pub fn add_damping(&mut self, form: Form, mu: f64, policy: &Policy, k2: &Twist) {
        let k = Vec12::from_fn(|i, _| if i < 6 { policy.k[i] } else { k2[i - 6] });
        self.scale += mu * (k.norm_squared() + 1.0);
        match form {
            Form::Information => {
                self.m += (k * k.transpose()) * mu;
                self.v += k * (mu * policy.k0);
                self.c += mu * policy.k0 * policy.k0;
            }
            Form::SquareRoot => {
                let w = libm::sqrt(mu);
                let mut row = [0.0; WIDE + 1];
                for i in 0..WIDE {
                    row[i] = w * k[i];
                }
                row[WIDE] = w * policy.k0;
                self.fold(&[row]);
            }
        }
    }

    /// The cost of `(V_o, V)` from the cost of `(V, V_o)` (ALGORITHM.md §9
    /// step 3, at `b`): the blocks swapped; in square-root form `R`'s column
    /// blocks swapped, then made triangular again.
    pub fn swap(&mut self, form: Form) {
        let mut m = Mat12::zeros();
        let perm = |j: usize| if j < 6 { j + 6 } else { j - 6 };
        match form {
            Form::Information => {
                for i in 0..WIDE {
                    for j in 0..WIDE {
                        m[(i, j)] = self.m[(perm(i), perm(j))];
                    }
                }
                self.m = m;
                let v = self.v;
                for i in 0..WIDE {
                    self.v[i] = v[perm(i)];
                }
            }
            Form::SquareRoot => {
                let mut a = SMatrix::<f64, WIDE, 13>::zeros();
                for i in 0..WIDE {
                    for j in 0..WIDE {
                        a[(i, j)] = self.m[(i, perm(j))];
                    }
                    a[(i, WIDE)] = self.v[i];
                }
                triangularize(&mut a, WIDE);
                for i in 0..WIDE {
                    for j in 0..WIDE {
                        self.m[(i, j)] = a[(i, j)];
                    }
                    self.v[i] = a[(i, WIDE)];
                }
            }
        }
    }

    /// The 6-dim cost of `V` where `V_o = V` (ALGORITHM.md §9 step 3, at the
    /// common ancestor): `Tᵀ P T` with `T = [I; I]`, `r₁ + r₂`; in
    /// square-root form the QR of `[R[:, :6] + R[:, 6:] | z]`, the rows past
    /// six adding to `ρ`.
    pub fn collapse(&self, form: Form) -> Cost {
        match form {
            Form::Information => {
                let p = Matrix6::from_fn(|i, j| {
                    self.m[(i, j)]
                        + self.m[(i, 6 + j)]
                        + self.m[(6 + i, j)]
                        + self.m[(6 + i, 6 + j)]
                });
                Cost::Information(Quadratic {
                    p: Sym6::from_matrix(&p),
                    r: Vector6::from_fn(|i, _| self.v[i] + self.v[6 + i]),
                    gamma: self.c,
                    scale: self.scale,
                })
            }
            Form::SquareRoot => {
                let mut a = SMatrix::<f64, WIDE, 7>::zeros();
                for i in 0..WIDE {
                    for j in 0..6 {
                        a[(i, j)] = self.m[(i, j)] + self.m[(i, 6 + j)];
                    }
                    a[(i, 6)] = self.v[i];
                }
                triangularize(&mut a, 6);
                let mut r = Tri6([0.0; 21]);
                for i in 0..6 {
                    for j in i..6 {
                        r.0[ROW[i] + j - i] = a[(i, j)];
                    }
                }
                Cost::SquareRoot(Factor {
                    r,
                    z: Vector6::from_fn(|i, _| a[(i, 6)]),
                    rho: self.c + (6..WIDE).map(|i| a[(i, 6)] * a[(i, 6)]).sum::<f64>(),
                    scale: self.scale,
                })
            }
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A number in [−1, 1) from a small deterministic generator.
    pub(crate) fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64) / ((1u64 << 53) as f64) * 2.0 - 1.0
    }

    fn random_rows(seed: &mut u64, m: usize) -> ([Row; 6], Quadratic) {
        let mut rows = [[0.0; 7]; 6];
        let mut q = Quadratic::ZERO;
        for row in rows.iter_mut().take(m) {
            let b = Vector6::from_fn(|_, _| lcg(seed));
            let theta = lcg(seed);
            *row = Factor::row(&b, 1.0, theta);
            q.add_row(&b, 1.0, theta);
        }
        (rows, q)
    }

    /// Both forms hold the same cost through every operation.
    #[test]
    fn the_forms_agree_through_every_operation() {
        let mut seed = 7;
        for _ in 0..50 {
            let (rows, q) = random_rows(&mut seed, 5);
            let (rows2, q2) = random_rows(&mut seed, 6);
            let mut f2 = Factor::ZERO;
            f2.add_rows(&mut rows2.clone());
            let (mut p, mut r) = (Wide::ZERO, Wide::ZERO);
            p.add_relative(Form::Information, &q, &[]);
            r.add_relative(Form::SquareRoot, &Quadratic::ZERO, &rows[..5]);
            p.add_first(Form::Information, &Cost::Information(q2));
            r.add_first(Form::SquareRoot, &Cost::SquareRoot(f2));
            let x = Vec12::from_fn(|_, _| lcg(&mut seed));
            let check = |p: &Wide, r: &Wide, x: &Vec12| {
                let (a, b) = (p.cost(Form::Information, x), r.cost(Form::SquareRoot, x));
                assert!((a - b).abs() <= 1e-10 * (1.0 + a.abs()), "{a} vs {b}");
            };
            check(&p, &r, &x);
            let s = Screw::revolute(
                &nalgebra::Vector3::new(lcg(&mut seed), lcg(&mut seed), 1.0).normalize(),
                &nalgebra::Vector3::new(lcg(&mut seed), lcg(&mut seed), lcg(&mut seed)),
            );
            let (kp, k2p) = p.eliminate(Form::Information, &s, 0.1).unwrap();
            let (kr, k2r) = r.eliminate(Form::SquareRoot, &s, 0.1).unwrap();
            assert!((kp.k - kr.k).norm() + (kp.k0 - kr.k0).abs() + (k2p - k2r).norm() < 1e-9);
            check(&p, &r, &x);
            p.swap(Form::Information);
            r.swap(Form::SquareRoot);
            check(&p, &r, &x);
            let v = x.fixed_rows::<6>(0).into_owned();
            let (cp, cr) = (p.collapse(Form::Information), r.collapse(Form::SquareRoot));
            let (a, b) = (cp.cost(&v), cr.cost(&v));
            assert!((a - b).abs() <= 1e-10 * (1.0 + a.abs()));
            let mut x2 = x;
            for i in 0..6 {
                x2[6 + i] = x2[i];
            }
            assert!((a - p.cost(Form::Information, &x2)).abs() <= 1e-10 * (1.0 + a.abs()));
        }
    }

    /// The eliminated cost is the minimum over q̇ of the cost before.
    #[test]
    fn elimination_minimizes_over_the_joint() {
        let mut seed = 11;
        let (rows, q) = random_rows(&mut seed, 6);
        let mut w = Wide::ZERO;
        w.add_relative(Form::Information, &q, &rows);
        let s = Screw::revolute(
            &nalgebra::Vector3::z(),
            &nalgebra::Vector3::new(0.3, 0.1, 0.0),
        );
        let before = w;
        let (policy, k2) = w.eliminate(Form::Information, &s, 0.05).unwrap();
        let x = Vec12::from_fn(|_, _| lcg(&mut seed));
        let v = x.fixed_rows::<6>(0).into_owned();
        let vo = x.fixed_rows::<6>(6).into_owned();
        let qd = policy.apply(&v) - k2.dot(&vo);
        let at = |qd: f64| {
            let mut m = x;
            for i in 0..6 {
                m[i] += s.twist()[i] * qd;
            }
            before.cost(Form::Information, &m) + 0.05 * qd * qd
        };
        let best = at(qd);
        assert!((best - w.cost(Form::Information, &x)).abs() < 1e-9 * (1.0 + best));
        assert!(at(qd + 1e-3) > best && at(qd - 1e-3) > best);
    }

    #[test]
    fn the_map_follows_the_policy() {
        let mut map = Map::identity();
        let s = Twist::new(0.0, 0.0, 1.0, 0.2, 0.0, 0.0);
        let p = Policy {
            k: Twist::new(0.1, 0.2, 0.3, 0.0, 0.1, 0.0),
            k0: 0.5,
        };
        let k2 = Twist::new(0.0, 0.4, 0.0, 0.0, 0.0, 0.2);
        map.through(&s, &p, &k2);
        let (v, vc) = (
            Twist::new(1.0, 0.0, 0.5, 0.0, 0.2, 0.1),
            Twist::new(0.3, 0.2, 0.1, 0.0, 0.0, 1.0),
        );
        let qd = p.apply(&v) - k2.dot(&vc);
        let vb = v + s * qd;
        let predicted = map.g * v + map.f * vc + map.offset;
        assert!((vb - predicted).norm() < 1e-14);
    }
}
