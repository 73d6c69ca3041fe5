//! The message of a relative task's coupled paths (ALGORITHM.md §9), in
//! every direction it travels.

use super::status::Status;
use crate::error::all_finite;
use crate::kinematics::Pose;
use crate::quadratic::Form;
use crate::screw::Twist;
use crate::wide::{Map, Wide};
use nalgebra::{Matrix3, Rotation3, Translation3, Vector3};

/// The **coupled** message of a relative task (ALGORITHM.md §9), beside the
/// usual up and down messages on the edges of its coupled paths only. One
/// fixed size; which fields a hop fills depends on where it goes:
///
/// - up the a-path: the cost of `(V, V_b)` ([`Wide`]);
/// - down the b-path (the coupling pass): the a-path's cost of `(V_c, V_b)`;
/// - up the b-path: the cost of `(V, V_c)`, the map `V_b = G V + F V_c + f`
///   and `b`'s world pose;
/// - down either path: the other end's twist (`V_b` on the a-path, `V_c`
///   on the b-path) and, on the a-path, `b`'s pose.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C)]
pub struct Coupled {
    /// The tick this message belongs to.
    pub tick: u64,
    /// Flags ([`Status::SQUARE_ROOT`] for the cost's form) and fault.
    pub status: Status,
    /// The cost (up, and the coupling pass).
    pub cost: Wide,
    /// `V_b = G V + F V_c + f` (up the b-path).
    pub map: Map,
    /// `b`'s world pose: rotation (column-major) and origin (m).
    pub rotation: Matrix3<f64>,
    /// See `rotation`.
    pub translation: Vector3<f64>,
    /// On the way down: the other end's spatial twist `[ω; v_o]`.
    pub twist: Twist,
}

impl Coupled {
    /// Bytes on the wire.
    pub const SIZE: usize = core::mem::size_of::<Coupled>();
}

// No padding (Wide and Map are Pod): every byte on the wire is a field's.
const _: () = assert!(
    Coupled::SIZE
        == 8 + 16 + core::mem::size_of::<Wide>() + core::mem::size_of::<Map>() + 8 * (9 + 3 + 6)
);

impl Coupled {
    /// A message with a zero cost in `form`, the identity map, `b` at the
    /// world origin, no twist.
    pub fn empty(tick: u64, form: Form) -> Coupled {
        Coupled {
            tick,
            status: Status::OK.with_form(form),
            cost: Wide::ZERO,
            map: Map::identity(),
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
            twist: Twist::zeros(),
        }
    }

    /// A message carrying only a fault.
    pub fn fault(tick: u64, status: Status) -> Coupled {
        Coupled {
            status,
            ..Coupled::empty(tick, Form::Information)
        }
    }

    /// `b`'s pose carried.
    pub fn pose(&self) -> Pose {
        Pose::from_parts(
            Translation3::from(self.translation),
            Rotation3::from_matrix_unchecked(self.rotation),
        )
    }

    /// Sets `b`'s pose carried.
    pub fn set_pose(&mut self, pose: &Pose) {
        self.rotation = *pose.rotation.matrix();
        self.translation = pose.translation.vector;
    }

    /// Makes the cost non-finite (a fault injected for tests of the fault
    /// path).
    pub fn poison(&mut self) {
        self.cost.c = f64::NAN;
    }

    /// True if every number is finite.
    pub fn is_finite(&self) -> bool {
        self.cost.is_finite()
            && self.map.is_finite()
            && all_finite(self.rotation.as_slice())
            && all_finite(self.translation.as_slice())
            && all_finite(self.twist.as_slice())
    }
}
