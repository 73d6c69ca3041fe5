//! Strict priorities (ALGORITHM.md §10): a network's tasks in `L` levels
//! (1 the highest), one cost per level in every message, and the rule by
//! which a joint is eliminated from them.
//!
//! The rule, the same in both forms and on a relative task's coupled paths:
//!
//! - The joint's pull on level `k` is `a_k = sᵀ P_k s` (`‖R_k s‖²`).
//! - It is eliminated by the highest level it can move: the first `k < L`
//!   with `a_k > RANK_TOLERANCE · scale_k · ‖s‖²` (`scale_k`: the level's
//!   own scale, summed up the tree, never reduced; §3's rank rule), exactly,
//!   without damping; else by the lowest, `L`, with its damping `μ`, as a
//!   one-level network.
//! - Near-singular (`a_k < SINGULAR_BELOW · scale_k · ‖s‖²`), the joint
//!   reports the level: its gains `k = P s / a_k`, `k0 = sᵀ r / a_k` may
//!   then exceed `1/√(SINGULAR_BELOW)` = 1000 per unit of the level's size
//!   (up to `1/√(RANK_TOLERANCE)` = 1e6), and the tick stays exact.
//! - Every lower level gets the joint's policy substituted, the lowest also
//!   the joint's damping `μ (k0 − kᵀ V)²`; levels above `k` are left as
//!   they are (the joint cannot move them).
//!
//! The tick is the exact lexicographic optimum. No damping of a strict
//! level bounds its gains without giving that up: measured on Talos
//! (feet, hands, head at random configurations), the arms' shoulder joints
//! pull on the hands' level by 1e-10 to 1e-6 of its scale in most ticks
//! (a weak pivot of the elimination order that the next joint covers),
//! and damping that pivot made the shoulders' neighbours move up to 30×
//! faster than the exact optimum (598 against 20 rad/s), while a random
//! tree whose level truly was near-singular kept its 1.5e5 rad/s. A
//! bound needs the level's conditioning as a whole, which no PCU sees.
//!
//! The rank rule needs the square-root form: in the information form a
//! level the distal joints already met keeps a pull of rounding, up to
//! 4e-11 of its scale (measured on random trees), above `RANK_TOLERANCE`;
//! in the square-root form it is about 1e-29.
//!
//! With one level the rule is §3's (or §3a's) elimination itself.

use crate::cost::Cost;
use crate::quadratic::{Form, Policy, RANK_TOLERANCE};
use crate::screw::{Screw, Twist};
use crate::wide::Wide;

/// The most priority levels a network may have.
pub const MAX_LEVELS: usize = 4;

/// Below this fraction of `scale_k · ‖s‖²`, a joint's pull `a_k` on a
/// strict level is near-singular and reported: its gains for the level may
/// then exceed `1/√(1e-6) = 1000` per unit of the level's size, the bound
/// dpik's default damping (`μ = 1e-6` against tasks of unit size) gives
/// the lowest level.
pub const SINGULAR_BELOW: f64 = 1e-6;

/// The levels of a mask of them (bit `k − 1` for level `k`), in order.
pub fn listed(mask: u8) -> impl Iterator<Item = u32> {
    (1..=MAX_LEVELS as u32).filter(move |l| mask & (1 << (l - 1)) != 0)
}

/// The tick's optimal cost over every level: the sum of the levels' `γ_k`
/// (with one level, its own, bit for bit).
pub fn total(gammas: &[f64]) -> f64 {
    match gammas {
        [one] => *one,
        all => all.iter().sum(),
    }
}

/// One level's cost, as the rule eliminates a joint from it.
pub(crate) trait Level {
    /// What the joint keeps: its policy (and, on a coupled path, its
    /// feedback on the other end's twist).
    type Policy: Copy;
    /// `a_k`.
    fn pull(&self, form: Form, s: &Screw) -> f64;
    /// The level's tasks' scale.
    fn scale(&self) -> f64;
    /// §3/§3a's elimination with damping `mu`; `None` on a non-finite number.
    fn eliminate(&mut self, form: Form, s: &Screw, mu: f64) -> Option<Self::Policy>;
    /// The policy substituted.
    fn substitute(&mut self, form: Form, s: &Screw, policy: &Self::Policy);
    /// `μ q̇²` under the policy added.
    fn add_damping(&mut self, form: Form, mu: f64, policy: &Self::Policy);
    /// The policy substituted and `μ q̇²` under it added.
    fn substitute_damped(&mut self, form: Form, s: &Screw, policy: &Self::Policy, mu: f64) {
        self.substitute(form, s, policy);
        self.add_damping(form, mu, policy);
    }
    /// Every number finite.
    fn is_finite(&self) -> bool;
    /// The policy of a joint held at `q̇ = value`.
    fn fixed(value: f64) -> Self::Policy;
}

/// Eliminates a joint of screw `s` and damping `mu` from `levels` (the
/// network's levels, highest first) by the rule of this module, in place;
/// returns its policy and the level it found near-singular (bit `k − 1`
/// for level `k`; 0 for none), `None` if a cost held a non-finite number.
/// With one level: §3's elimination, the same operations.
pub(crate) fn eliminate<C: Level + Copy>(
    levels: &mut [C],
    form: Form,
    s: &Screw,
    mu: f64,
) -> Option<(C::Policy, u8)> {
    let (lowest, strict) = levels.split_last_mut()?;
    if strict.is_empty() {
        return Some((lowest.eliminate(form, s, mu)?, 0));
    }
    let (p, near) = match eliminating(strict, form, s) {
        None => (lowest.eliminate(form, s, mu)?, 0),
        Some((k, near)) => {
            let (level, below) = strict[k..].split_first_mut()?;
            let p = level.eliminate(form, s, 0.0)?;
            substitute(below, lowest, form, s, &p, mu);
            (p, near)
        }
    };
    levels.iter().all(C::is_finite).then_some((p, near))
}

/// The policy [`eliminate`] would give a joint of screw `s` and damping
/// `mu`, and the level it would find near-singular, the levels left as
/// they are (only the level that would eliminate it is eliminated, on a
/// copy); `None` if that level held a non-finite number.
fn free_policy<C: Level + Copy>(
    levels: &[C],
    form: Form,
    s: &Screw,
    mu: f64,
) -> Option<(C::Policy, u8)> {
    let (lowest, strict) = levels.split_last()?;
    let (mut level, mu, near) = match eliminating(strict, form, s) {
        None => (*lowest, mu, 0),
        Some((k, near)) => (*strict.get(k)?, 0.0, near),
    };
    Some((level.eliminate(form, s, mu)?, near))
}

/// The strict level that eliminates a joint of screw `s` by the rule of
/// this module, `k` from 0, and the bit `1 << k` where the joint's pull on
/// it is near-singular; none where the lowest level eliminates it.
fn eliminating<C: Level>(strict: &[C], form: Form, s: &Screw) -> Option<(usize, u8)> {
    let (k, a, scale) = moved(strict, form, s)?;
    let ss = s.twist().norm_squared();
    let near = if a < SINGULAR_BELOW * ss * scale {
        1 << k
    } else {
        0
    };
    Some((k, near))
}

/// The highest strict level a joint of screw `s` can move, by the rule of
/// this module: `(k, a_k, scale_k)` (`k` from 0), none if it moves only
/// the lowest.
fn moved<C: Level>(strict: &[C], form: Form, s: &Screw) -> Option<(usize, f64, f64)> {
    let ss = s.twist().norm_squared();
    strict.iter().enumerate().find_map(|(k, c)| {
        let (a, scale) = (c.pull(form, s), c.scale());
        (scale > 0.0 && a > RANK_TOLERANCE * ss * scale).then_some((k, a, scale))
    })
}

/// A joint's policy substituted into `below` (the levels under the one
/// that eliminated it) and into `lowest` with its damping `μ q̇²`; a level
/// with nothing in it yet (scale 0: no row at all) stays nothing (the
/// substitution would only cost time).
fn substitute<C: Level>(
    below: &mut [C],
    lowest: &mut C,
    form: Form,
    s: &Screw,
    p: &C::Policy,
    mu: f64,
) {
    for c in below {
        if c.scale() > 0.0 {
            c.substitute(form, s, p);
        }
    }
    match (lowest.scale() > 0.0, mu > 0.0) {
        (true, true) => lowest.substitute_damped(form, s, p, mu),
        (true, false) => lowest.substitute(form, s, p),
        (false, true) => lowest.add_damping(form, mu, p),
        (false, false) => {}
    }
}

/// The curvature of the cost a joint of screw `s` and damping `mu` is
/// eliminated from, by the rule of this module, in its own `q̇`: `a_k` of
/// the highest strict level it moves, else `a_L + μ` of the lowest. A
/// joint held at a bound (ALGORITHM.md §12) scales its multiplier by it.
pub(crate) fn curvature<C: Level>(levels: &[C], form: Form, s: &Screw, mu: f64) -> f64 {
    let Some((lowest, strict)) = levels.split_last() else {
        return mu;
    };
    match moved(strict, form, s) {
        Some((_, a, _)) => a,
        None => lowest.pull(form, s) + mu,
    }
}

/// A joint of screw `s` and damping `mu` held at `q̇ = value` (a bound,
/// ALGORITHM.md §12) substituted into every level, the lowest with `μ q̇²`;
/// false if a cost held a non-finite number.
fn fix<C: Level>(levels: &mut [C], form: Form, s: &Screw, value: f64, mu: f64) -> bool {
    let p = C::fixed(value);
    if let Some((lowest, strict)) = levels.split_last_mut() {
        substitute(strict, lowest, form, s, &p, mu);
    }
    levels.iter().all(C::is_finite)
}

/// What a joint held at a bound keeps for its multiplier (ALGORITHM.md
/// §12): the policy it would follow if free, and the curvature of its cost
/// in its own `q̇`.
pub(crate) struct Held<P> {
    pub(crate) free: P,
    pub(crate) curvature: f64,
    /// A strict level eliminates it: its multiplier is not its own
    /// policy's (with collision rows at level 1, ALGORITHM.md §12, it
    /// needs the rows' multipliers).
    pub(crate) strict: bool,
}

/// A joint of screw `s` and damping `mu` held at `q̇ = value` (a bound,
/// ALGORITHM.md §12), in place: every level gets the fixed `q̇` substituted
/// (the lowest with `μ q̇²`); returns the fixed policy, what the joint
/// keeps for its multiplier (its elimination from the levels as they
/// came, by the rule of this module) and the level it found near-singular,
/// `None` if a cost held a non-finite number.
pub(crate) fn hold<C: Level + Copy>(
    levels: &mut [C],
    form: Form,
    s: &Screw,
    value: f64,
    mu: f64,
) -> Option<(C::Policy, Held<C::Policy>, u8)> {
    let curvature = curvature(levels, form, s, mu);
    let strict = (levels.split_last()).is_some_and(|(_, strict)| moved(strict, form, s).is_some());
    let (p, near) = free_policy(levels, form, s, mu)?;
    let fixed = fix(levels, form, s, value, mu);
    let held = Held {
        free: p,
        curvature,
        strict,
    };
    fixed.then_some((C::fixed(value), held, near))
}

impl Level for Cost {
    type Policy = Policy;

    fn pull(&self, _: Form, s: &Screw) -> f64 {
        match self {
            Cost::Information(q) => q.pull(s),
            Cost::SquareRoot(f) => f.pull(s),
        }
    }

    fn scale(&self) -> f64 {
        match self {
            Cost::Information(q) => q.scale,
            Cost::SquareRoot(f) => f.scale,
        }
    }

    fn eliminate(&mut self, _: Form, s: &Screw, mu: f64) -> Option<Policy> {
        match self {
            Cost::Information(q) => q.eliminate(s, mu),
            Cost::SquareRoot(f) => f.eliminate(s, mu),
        }
    }

    fn substitute(&mut self, _: Form, s: &Screw, policy: &Policy) {
        match self {
            Cost::Information(q) => q.substitute(s, policy),
            Cost::SquareRoot(f) => f.substitute(s, policy),
        }
    }

    fn add_damping(&mut self, _: Form, mu: f64, policy: &Policy) {
        match self {
            Cost::Information(q) => q.add_damping(mu, policy),
            Cost::SquareRoot(f) => f.add_damping(mu, policy),
        }
    }

    fn substitute_damped(&mut self, _: Form, s: &Screw, policy: &Policy, mu: f64) {
        match self {
            Cost::Information(q) => {
                q.substitute(s, policy);
                q.add_damping(mu, policy);
            }
            Cost::SquareRoot(f) => f.substitute_damped(s, policy, mu),
        }
    }

    fn is_finite(&self) -> bool {
        Cost::is_finite(self)
    }

    fn fixed(value: f64) -> Policy {
        Policy::held(value)
    }
}

impl Level for Wide {
    type Policy = (Policy, Twist);

    fn pull(&self, form: Form, s: &Screw) -> f64 {
        Wide::pull(self, form, s)
    }

    fn scale(&self) -> f64 {
        self.scale
    }

    fn eliminate(&mut self, form: Form, s: &Screw, mu: f64) -> Option<(Policy, Twist)> {
        Wide::eliminate(self, form, s, mu)
    }

    fn substitute(&mut self, form: Form, s: &Screw, (policy, k2): &(Policy, Twist)) {
        Wide::substitute(self, form, s, policy, k2)
    }

    fn add_damping(&mut self, form: Form, mu: f64, (policy, k2): &(Policy, Twist)) {
        Wide::add_damping(self, form, mu, policy, k2)
    }

    fn is_finite(&self) -> bool {
        Wide::is_finite(self)
    }

    fn fixed(value: f64) -> (Policy, Twist) {
        (Policy::held(value), Twist::zeros())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factor::Factor;
    use crate::quadratic::Quadratic;
    use crate::wide::tests::lcg;
    use crate::wide::Vec12;
    use nalgebra::{Vector3, Vector6};

    /// A cost of `m` random rows in both forms.
    fn costs(seed: &mut u64, m: usize) -> (Quadratic, Factor) {
        let (mut q, mut f) = (Quadratic::ZERO, Factor::ZERO);
        for _ in 0..m {
            let b = Vector6::from_fn(|_, _| lcg(seed));
            let (w, theta) = (0.5 + lcg(seed).abs(), lcg(seed));
            q.add_row(&b, w, theta);
            f.add_rows(&mut [Factor::row(&b, w, theta)]);
        }
        (q, f)
    }

    fn screw(seed: &mut u64) -> Screw {
        Screw::revolute(
            &Vector3::new(lcg(seed), lcg(seed), 1.0).normalize(),
            &Vector3::new(lcg(seed), lcg(seed), lcg(seed)),
        )
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-10 * (1.0 + a.abs().max(b.abs()))
    }

    /// A policy substituted, and the damping added, are the cost of the
    /// child's twist the policy makes, plus `μ q̇²` (ALGORITHM.md §10).
    #[test]
    fn a_substituted_policy_is_the_cost_of_the_twist_it_makes_in_every_form() {
        let mut seed = 11;
        for _ in 0..40 {
            let (q, f) = costs(&mut seed, 4);
            let s = screw(&mut seed);
            let p = Policy {
                k: Vector6::from_fn(|_, _| lcg(&mut seed)),
                k0: lcg(&mut seed),
            };
            let mu = 0.3;
            let (mut q2, mut f2) = (q, f);
            q2.substitute(&s, &p);
            q2.add_damping(mu, &p);
            f2.substitute(&s, &p);
            f2.add_damping(mu, &p);
            let v = Vector6::from_fn(|_, _| lcg(&mut seed));
            let qdot = p.apply(&v);
            let want = q.cost(&(v + s.twist() * qdot)) + mu * qdot * qdot;
            assert!(close(q2.cost(&v), want), "{} vs {want}", q2.cost(&v));
            assert!(close(f2.cost(&v), want), "{} vs {want}", f2.cost(&v));
            let mut f3 = f;
            f3.substitute_damped(&s, &p, mu);
            assert!(close(f3.cost(&v), want), "{} vs {want}", f3.cost(&v));
            assert_eq!(f3.scale, f2.scale);
            let added = mu * (p.k.norm_squared() + 1.0);
            assert_eq!((q2.scale, f2.scale), (q.scale + added, f.scale + added));
            // On a coupled path: (V, V_o), q̇ = k0 − k₁ᵀV − k₂ᵀV_o.
            let k2 = Vector6::from_fn(|_, _| lcg(&mut seed));
            for (form, six) in [
                (Form::Information, Cost::Information(q)),
                (Form::SquareRoot, Cost::SquareRoot(f)),
            ] {
                let mut w = Wide::ZERO;
                w.add_first(form, &six);
                let mut w2 = w;
                w2.substitute(form, &s, &p, &k2);
                w2.add_damping(form, mu, &p, &k2);
                let x = Vec12::from_fn(|_, _| lcg(&mut seed));
                let (va, vo) = (x.fixed_rows::<6>(0).into_owned(), x.fixed_rows::<6>(6));
                let qdot = p.apply(&va) - k2.dot(&vo);
                let mut moved = x;
                for i in 0..6 {
                    moved[i] += s.twist()[i] * qdot;
                }
                let want = w.cost(form, &moved) + mu * qdot * qdot;
                assert!(close(w2.cost(form, &x), want), "{form:?}");
            }
        }
    }

    /// One level: the rule is §3's elimination, bit for bit.
    #[test]
    fn with_one_level_the_rule_is_the_elimination_itself() {
        let mut seed = 3;
        for mu in [0.0, 1e-6, 0.2] {
            let (q, f) = costs(&mut seed, 5);
            let s = screw(&mut seed);
            let (mut a, mut b) = ([Cost::Information(q)], q);
            let pa = eliminate(&mut a, Form::Information, &s, mu).map(|(p, _)| p);
            let pb = b.eliminate(&s, mu);
            assert_eq!((pa, a[0]), (pb, Cost::Information(b)));
            let (mut a, mut b) = ([Cost::SquareRoot(f)], f);
            let pa = eliminate(&mut a, Form::SquareRoot, &s, mu).map(|(p, _)| p);
            assert_eq!((pa, a[0]), (b.eliminate(&s, mu), Cost::SquareRoot(b)));
        }
    }

    /// Two levels: the joint serves the higher level it can move, exactly
    /// where it is well conditioned (level 1's cost after the elimination
    /// is its minimum over `q̇` given `V`), and the lower one gets the policy.
    #[test]
    fn the_highest_level_a_joint_can_move_eliminates_it() {
        let mut seed = 5;
        for _ in 0..30 {
            let (q1, f1) = costs(&mut seed, 3);
            let (q2, f2) = costs(&mut seed, 3);
            let s = screw(&mut seed);
            let mu = 1e-3;
            for (form, mut levels) in [
                (
                    Form::Information,
                    [Cost::Information(q1), Cost::Information(q2)],
                ),
                (
                    Form::SquareRoot,
                    [Cost::SquareRoot(f1), Cost::SquareRoot(f2)],
                ),
            ] {
                let before = levels;
                let (p, _) = eliminate(&mut levels, form, &s, mu).expect("finite");
                let v = Vector6::from_fn(|_, _| lcg(&mut seed));
                let qdot = p.apply(&v);
                let at = |c: &Cost, x: f64| c.cost(&(v + s.twist() * x));
                // Level 1: minimized over q̇ (no damping), its value kept.
                assert!(close(levels[0].cost(&v), at(&before[0], qdot)));
                assert!(at(&before[0], qdot + 1e-4) > at(&before[0], qdot));
                assert!(at(&before[0], qdot - 1e-4) > at(&before[0], qdot));
                // Level 2: the policy substituted, the damping added.
                let want = at(&before[1], qdot) + mu * qdot * qdot;
                assert!(close(levels[1].cost(&v), want), "{form:?}");
            }
        }
    }

    /// A joint that cannot move level 1 is the lowest level's, and level 1
    /// is left as it is.
    #[test]
    fn a_joint_that_cannot_move_a_level_leaves_it_as_it_is() {
        let mut seed = 9;
        let s = screw(&mut seed);
        // Level 1 sees only the directions orthogonal to s: P s = 0.
        let mut q1 = Quadratic::ZERO;
        for _ in 0..3 {
            let b = Vector6::from_fn(|_, _| lcg(&mut seed));
            let b = b - s.twist() * (b.dot(s.twist()) / s.twist().norm_squared());
            q1.add_row(&b, 1.0, lcg(&mut seed));
        }
        let (q2, _) = costs(&mut seed, 4);
        let mut levels = [Cost::Information(q1), Cost::Information(q2)];
        let mut lowest = q2;
        let p = eliminate(&mut levels, Form::Information, &s, 1e-3);
        assert_eq!(p, lowest.eliminate(&s, 1e-3).map(|p| (p, 0)));
        assert_eq!(levels, [Cost::Information(q1), Cost::Information(lowest)]);
    }
}
