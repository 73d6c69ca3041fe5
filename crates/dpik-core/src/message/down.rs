//! Parent → child: the parent link's pose and twist.

use super::status::Status;
use crate::error::all_finite;
use crate::kinematics::Pose;
use crate::screw::Twist;
use nalgebra::{Matrix3, Rotation3, Translation3, Vector3};

/// The **down** message (ALGORITHM.md §5): tick number, status, the tick's
/// period, the sender's link world pose (for the next tick) and its spatial
/// twist `V` this tick (angular-first, world-aligned, rad/s and m/s).
/// 176 bytes, always.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C)]
pub struct Down {
    /// The tick this message belongs to (the pose-only pass before tick 1 is tick 0).
    pub tick: u64,
    /// Flags and fault.
    pub status: Status,
    /// Integration period of the tick (s); 0 for a velocity-only tick.
    pub dt: f64,
    /// Rotation of the link frame in the world (column-major 3×3).
    pub rotation: Matrix3<f64>,
    /// Origin of the link frame in the world (m).
    pub translation: Vector3<f64>,
    /// The link's spatial twist `[ω; v_o]`.
    pub twist: Twist,
}

impl Down {
    /// Bytes on the wire.
    pub const SIZE: usize = core::mem::size_of::<Down>();

    /// A message for `tick`.
    #[inline]
    pub fn new(tick: u64, status: Status, dt: f64, pose: &Pose, twist: &Twist) -> Down {
        Down {
            tick,
            status,
            dt,
            rotation: *pose.rotation.matrix(),
            translation: pose.translation.vector,
            twist: *twist,
        }
    }

    /// What the handle gives the root to open a tick's down pass
    /// ([`crate::Pcu::down`]): the tick's period `dt` (s; 0 for a
    /// velocity-only tick). The root numbers the tick itself.
    pub fn period(dt: f64) -> Down {
        Down::new(0, Status::OK, dt, &Pose::identity(), &Twist::zeros())
    }

    /// The pose-only message of the pass that precedes the first tick.
    pub fn pose_only(tick: u64, pose: &Pose) -> Down {
        let status = Status {
            flags: Status::POSE_ONLY,
            ..Status::OK
        };
        Down::new(tick, status, 0.0, pose, &Twist::zeros())
    }

    /// The link pose carried.
    #[inline]
    pub fn pose(&self) -> Pose {
        Pose::from_parts(
            Translation3::from(self.translation),
            Rotation3::from_matrix_unchecked(self.rotation),
        )
    }

    /// True if every number is finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        self.dt.is_finite()
            && all_finite(self.rotation.as_slice())
            && all_finite(self.translation.as_slice())
            && all_finite(self.twist.as_slice())
    }
}
