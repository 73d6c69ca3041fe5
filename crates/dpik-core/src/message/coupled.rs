//! The message of a relative task's coupled paths (ALGORITHM.md §9), in
//! every direction it travels.

use super::status::Status;
use crate::error::all_finite;
use crate::kinematics::Pose;
use crate::levels::MAX_LEVELS;
use crate::quadratic::Form;
use crate::screw::Twist;
use crate::wide::{Map, Wide};
use nalgebra::{Matrix3, Rotation3, Translation3, Vector3};

/// The **coupled** message of a relative task (ALGORITHM.md §9), beside the
/// usual up and down messages on the edges of its coupled paths only. One
/// fixed size per level (§10: a network uses the first `L` costs, and a
/// frame of `L` levels is the message's first [`Coupled::wire_size`]`(L)`
/// bytes); which fields a hop fills depends on where it goes:
///
/// - up the a-path: the cost of `(V, V_b)` ([`Wide`]);
/// - down the b-path (the coupling pass): the a-path's cost of `(V_c, V_b)`;
/// - up the b-path: the cost of `(V, V_c)`, the map `V_b = G V + F V_c + f`
///   and `b`'s world pose;
/// - down either path: the other end's twist (`V_b` on the a-path, `V_c`
///   on the b-path) and, on the a-path, `b`'s pose.
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct Coupled {
    /// The tick this message belongs to.
    pub tick: u64,
    /// Flags ([`Status::SQUARE_ROOT`] for the cost's form) and fault.
    pub status: Status,
    /// `V_b = G V + F V_c + f` (up the b-path).
    pub map: Map,
    /// `b`'s world pose: rotation (column-major) and origin (m).
    pub rotation: Matrix3<f64>,
    /// See `rotation`.
    pub translation: Vector3<f64>,
    /// On the way down: the other end's spatial twist `[ω; v_o]`.
    pub twist: Twist,
    /// The cost of each level, highest first (up, and the coupling pass);
    /// last, so that a frame of fewer levels is a prefix of the message.
    pub cost: [Wide; MAX_LEVELS],
}

impl Coupled {
    /// Bytes on the wire of a message of one level.
    pub const SIZE: usize = Coupled::wire_size(1);

    /// Bytes on the wire of a message of `levels` levels: every field but
    /// the levels past them.
    pub const fn wire_size(levels: usize) -> usize {
        core::mem::size_of::<Coupled>() - (MAX_LEVELS - levels) * core::mem::size_of::<Wide>()
    }

    /// Its first `levels` levels' bytes, for a transport.
    pub fn bytes(&self, levels: usize) -> &[u8] {
        &bytemuck::bytes_of(self)[..Coupled::wire_size(levels)]
    }

    /// Its first `levels` levels as words (its bytes, eight at a time in
    /// this machine's order), for a transport of words.
    pub fn words(&self, levels: usize) -> &[u64] {
        bytemuck::cast_slice(self.bytes(levels))
    }

    /// The message of `words` (as [`Coupled::words`] gave them), if they are
    /// as many as a number of levels takes.
    pub fn from_words(words: &[u64]) -> Option<Coupled> {
        Coupled::from_bytes(bytemuck::cast_slice(words))
    }

    /// The message of `bytes` (as [`Coupled::bytes`] gave them; the levels
    /// past them are zero), if they are as many as a number of levels takes.
    pub fn from_bytes(bytes: &[u8]) -> Option<Coupled> {
        let levels = (1..=MAX_LEVELS).find(|&l| Coupled::wire_size(l) == bytes.len())?;
        let mut msg: Coupled = bytemuck::Zeroable::zeroed();
        bytemuck::bytes_of_mut(&mut msg)[..Coupled::wire_size(levels)].copy_from_slice(bytes);
        Some(msg)
    }
}

// No padding (Wide and Map are Pod): every byte on the wire is a field's.
const _: () = assert!(
    core::mem::size_of::<Coupled>()
        == 8 + 16
            + MAX_LEVELS * core::mem::size_of::<Wide>()
            + core::mem::size_of::<Map>()
            + 8 * (9 + 3 + 6)
);

impl Coupled {
    /// A message with a zero cost in `form`, the identity map, `b` at the
    /// world origin, no twist.
    pub fn empty(tick: u64, form: Form) -> Coupled {
        Coupled {
            tick,
            status: Status::OK.with_form(form),
            map: Map::identity(),
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
            twist: Twist::zeros(),
            cost: [Wide::ZERO; MAX_LEVELS],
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
        self.cost[0].c = f64::NAN;
    }

    /// True if every number is finite (of the first `levels` costs).
    pub fn is_finite(&self, levels: usize) -> bool {
        self.cost[..levels.min(MAX_LEVELS)]
            .iter()
            .all(Wide::is_finite)
            && self.map.is_finite()
            && all_finite(self.rotation.as_slice())
            && all_finite(self.translation.as_slice())
            && all_finite(self.twist.as_slice())
    }
}
