//! The two messages of a tick (ALGORITHM.md §5), one file per direction, and
//! the control plane between the operator's handle and each PCU
//! ([`control`]). The tick's messages are plain `#[repr(C)]` data of one
//! fixed size for any structure: no pointers, fit for zero-copy shared
//! memory; commands and reports have one fixed-size wire form each.

pub mod control;
mod coupled;
mod down;
mod up;

pub use control::{Command, FromPcu, Injection, Report, TickDone};
pub use coupled::Coupled;
pub use down::Down;
pub use up::{Cost, Up, UpFrame};

/// A frame that does not decode: an unknown tag or a malformed variant.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DecodeError {
    /// The frame's tag.
    pub tag: u32,
    /// What is wrong.
    pub what: &'static str,
}

impl core::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "malformed frame (tag {}): {}", self.tag, self.what)
    }
}

impl core::error::Error for DecodeError {}

use crate::quadratic::Form;

/// A PCU's address on the network, given by whoever wires the structure
/// (a bus address on a real modular robot).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(transparent)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PcuId(pub u32);

/// What went wrong, as carried in a message's [`Status`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
#[non_exhaustive]
pub enum FaultKind {
    /// No fault.
    None = 0,
    /// A received message held NaN or ±∞.
    NonFinite = 1,
    /// A received message carried another tick number than expected.
    TickMismatch = 2,
    /// Asked to compute before the first pose pass reached the PCU.
    NoPose = 3,
    /// A neighbour's message did not come within the deadline (runtime).
    Timeout = 4,
    /// A PCU's thread panicked (runtime).
    Panicked = 5,
    /// A received up message carried its cost in another form than the
    /// receiver's (ALGORITHM.md §3a: one network, one form).
    WrongForm = 6,
    /// A code this build does not know.
    Unknown = u32::MAX,
}

impl FaultKind {
    /// The kind of a wire code.
    pub fn from_code(code: u32) -> FaultKind {
        match code {
            0 => FaultKind::None,
            1 => FaultKind::NonFinite,
            2 => FaultKind::TickMismatch,
            3 => FaultKind::NoPose,
            4 => FaultKind::Timeout,
            5 => FaultKind::Panicked,
            6 => FaultKind::WrongForm,
            _ => FaultKind::Unknown,
        }
    }
}

impl core::fmt::Display for FaultKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            FaultKind::None => "no fault",
            FaultKind::NonFinite => "non-finite numbers in a received message",
            FaultKind::TickMismatch => "a message of the wrong tick",
            FaultKind::NoPose => "no pose received yet",
            FaultKind::Timeout => "a neighbour's message did not come in time",
            FaultKind::Panicked => "the PCU's thread panicked",
            FaultKind::WrongForm => "an up message in another form than the receiver's",
            FaultKind::Unknown => "an unknown fault",
        })
    }
}

/// Status flags carried by every message of a tick: a fault travels with
/// the messages, naming the first PCU that raised it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct Status {
    /// Bit flags ([`Status::POSE_ONLY`]).
    pub flags: u32,
    /// A [`FaultKind`] code, 0 for none.
    pub fault: u32,
    /// The PCU that raised the fault.
    pub pcu: u32,
    /// Zero; keeps the layout 8-byte aligned.
    pub reserved: u32,
}

impl Status {
    /// A down message that carries only the pose (the pass before the first tick).
    pub const POSE_ONLY: u32 = 1;
    /// A down message whose pose equals the one in the sender's previous
    /// down message: a receiver whose own position did not change either
    /// need not recompute its frame (the result would be the same).
    pub const POSE_UNCHANGED: u32 = 2;
    /// A coupled message whose cost is in square-root form (ALGORITHM.md
    /// §3a, §9); without it, in the information form. (An up message's
    /// cost says its form itself: [`Cost`].)
    pub const SQUARE_ROOT: u32 = 4;
    /// Nothing to report.
    pub const OK: Status = Status {
        flags: 0,
        fault: 0,
        pcu: 0,
        reserved: 0,
    };

    /// A fault raised by `pcu`.
    pub fn fault(kind: FaultKind, pcu: PcuId) -> Status {
        Status {
            flags: 0,
            fault: kind as u32,
            pcu: pcu.0,
            reserved: 0,
        }
    }

    /// True if some PCU raised a fault.
    pub fn is_fault(&self) -> bool {
        self.fault != 0
    }

    /// The fault carried, if any, with the PCU that raised it.
    pub fn fault_kind(&self) -> Option<(FaultKind, PcuId)> {
        self.is_fault()
            .then(|| (FaultKind::from_code(self.fault), PcuId(self.pcu)))
    }

    /// True on a pose-only down message.
    pub fn is_pose_only(&self) -> bool {
        self.flags & Status::POSE_ONLY != 0
    }

    /// True if the pose equals the sender's previous one
    /// ([`Status::POSE_UNCHANGED`]).
    pub fn is_pose_unchanged(&self) -> bool {
        self.flags & Status::POSE_UNCHANGED != 0
    }

    /// The form of a coupled message's cost ([`Status::SQUARE_ROOT`]).
    pub fn form(&self) -> Form {
        if self.flags & Status::SQUARE_ROOT != 0 {
            Form::SquareRoot
        } else {
            Form::Information
        }
    }

    /// This status with [`Status::SQUARE_ROOT`] set for `form`.
    pub fn with_form(mut self, form: Form) -> Status {
        match form {
            Form::SquareRoot => self.flags |= Status::SQUARE_ROOT,
            Form::Information => self.flags &= !Status::SQUARE_ROOT,
        }
        self
    }

    /// This status with [`Status::POSE_UNCHANGED`] set or cleared.
    pub fn with_pose_unchanged(mut self, unchanged: bool) -> Status {
        if unchanged {
            self.flags |= Status::POSE_UNCHANGED;
        } else {
            self.flags &= !Status::POSE_UNCHANGED;
        }
        self
    }
}

/// True if no entry is NaN or ±∞. A branch-free fold (no short circuit, no
/// serial float adds), so that it vectorizes.
#[inline]
pub(crate) fn all_finite(xs: &[f64]) -> bool {
    xs.iter()
        .fold(0u64, |bad, x| bad | u64::from(!x.is_finite()))
        == 0
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, size_of};

    // Message sizes are constants of the code, not of the structure (ALGORITHM.md §7).
    const _: () = assert!(size_of::<Up>() == Up::SIZE && Up::SIZE == 264);
    const _: () = assert!(size_of::<Down>() == Down::SIZE && Down::SIZE == 176);
    const _: () = assert!(align_of::<Up>() == 8 && align_of::<Down>() == 8);

    #[test]
    fn message_sizes_are_fixed() {
        assert_eq!(size_of::<Up>(), 264);
        assert_eq!(size_of::<Down>(), 176);
        assert_eq!(size_of::<Status>(), 16);
    }

    #[test]
    fn an_up_message_round_trips_through_its_frame_and_a_bad_form_is_refused() {
        use crate::{Factor, Form, Quadratic};
        let mut q = Quadratic::ZERO;
        q.gamma = 1.5;
        q.r[2] = -0.25;
        let mut f = Factor::ZERO;
        f.rho = 0.75;
        f.z[4] = 2.0;
        for cost in [Cost::Information(q), Cost::SquareRoot(f)] {
            let up = Up {
                tick: 42,
                status: Status::fault(FaultKind::Timeout, PcuId(7)),
                cost,
            };
            assert_eq!(Up::from_frame(&up.to_frame()), Ok(up));
        }
        let mut frame = Up::empty(3, Form::SquareRoot).to_frame();
        frame.0[3] = 9;
        let e = Up::from_frame(&frame).unwrap_err();
        assert_eq!(e.tag, 9);
    }

    #[test]
    fn fault_codes_round_trip() {
        for k in [
            FaultKind::None,
            FaultKind::NonFinite,
            FaultKind::TickMismatch,
            FaultKind::NoPose,
            FaultKind::Timeout,
            FaultKind::Panicked,
            FaultKind::WrongForm,
        ] {
            assert_eq!(FaultKind::from_code(k as u32), k);
        }
        assert_eq!(FaultKind::from_code(77), FaultKind::Unknown);
    }
}
