//! Spatial twists and joint screws (ALGORITHM.md §1).

use nalgebra::{Vector3, Vector6};

/// A spatial twist `[ω; v_o]`: **angular-first**, world-aligned, referred to the
/// world origin (`v_o` is the velocity of the body point passing through the
/// origin). rad/s and m/s.
pub type Twist = Vector6<f64>;

/// The unit twist of a 1-DoF joint, spatial, angular-first (ALGORITHM.md §1):
/// the body twist added by `q̇ = 1`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Screw(pub Vector6<f64>);

impl Screw {
    /// The zero screw (a joint that moves nothing).
    pub const ZERO: Screw = Screw(Vector6::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0));

    /// Revolute joint with unit axis `k` (world axes) through point `p` (world, m):
    /// `s = [k; p × k]` (ALGORITHM.md §1).
    #[inline]
    pub fn revolute(k: &Vector3<f64>, p: &Vector3<f64>) -> Screw {
        let v = p.cross(k);
        Screw(Vector6::new(k.x, k.y, k.z, v.x, v.y, v.z))
    }

    /// Prismatic joint with unit axis `k` (world axes): `s = [0; k]` (ALGORITHM.md §1).
    #[inline]
    pub fn prismatic(k: &Vector3<f64>) -> Screw {
        Screw(Vector6::new(0.0, 0.0, 0.0, k.x, k.y, k.z))
    }

    /// The screw as a twist per unit joint velocity.
    #[inline]
    pub fn twist(&self) -> &Twist {
        &self.0
    }
}

/// The twist `V` (spatial, angular-first) seen at world point `p`:
/// `X(p) V = [ω; v_o + ω × p]` (ALGORITHM.md §1, `X(p) = [[I, 0], [−[p]×, I]]`).
#[inline]
pub fn twist_at(p: &Vector3<f64>, v: &Twist) -> Twist {
    let w = Vector3::new(v[0], v[1], v[2]);
    let lin = Vector3::new(v[3], v[4], v[5]) + w.cross(p);
    Vector6::new(w.x, w.y, w.z, lin.x, lin.y, lin.z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn twist_at_moves_linear_velocity_by_omega_cross_p() {
        // Pure rotation about z through the origin: the point (1,0,0) moves along +y.
        let v = Vector6::new(0.0, 0.0, 1.0, 0.0, 0.0, 0.0);
        let at = twist_at(&Vector3::new(1.0, 0.0, 0.0), &v);
        assert_eq!(at, Vector6::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0));
    }

    #[test]
    fn revolute_screw_has_zero_velocity_on_its_axis() {
        let k = Vector3::new(0.0, 0.6, 0.8);
        let p = Vector3::new(0.3, -1.0, 2.0);
        let s = Screw::revolute(&k, &p);
        // Points on the axis do not move.
        let on_axis = p + 2.5 * k;
        let at = twist_at(&on_axis, s.twist());
        assert!(at.fixed_rows::<3>(3).norm() < 1e-15);
    }

    #[test]
    fn inverse_transfer_is_transfer_by_minus_p() {
        let v = Vector6::new(0.1, -0.2, 0.3, 1.0, 2.0, -3.0);
        let p = Vector3::new(0.5, 0.25, -2.0);
        let back = twist_at(&(-p), &twist_at(&p, &v));
        assert!((back - v).norm() < 1e-15);
    }
}
