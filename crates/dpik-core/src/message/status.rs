//! What every message of a tick carries beside its numbers: its status
//! (flags, and a fault naming the PCU that raised it), and what a frame
//! that does not decode is.

use crate::quadratic::Form;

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
    /// A received message of another phase of the tick than the receiver
    /// was at (a cost where a sweep's reduction was due, ALGORITHM.md §12,
    /// or a decision whose numbers are none).
    WrongPhase = 7,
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
            7 => FaultKind::WrongPhase,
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
            FaultKind::WrongPhase => "a message of another phase of the tick than the receiver's",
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
    /// cost says its form itself: [`crate::Cost`].)
    pub const SQUARE_ROOT: u32 = 4;
    /// An up or coupled message from a subtree with a joint whose `q̇` is
    /// bounded (ALGORITHM.md §12): a moving tick then needs its sweeps.
    /// (Bit 8 is a coupled message's live map, `pcu/coupled.rs`.)
    pub const BOUNDED: u32 = 16;
    /// An up or coupled message from a subtree with a joint held at a bound
    /// (ALGORITHM.md §12): its cost counts on that joint's fixed `q̇`.
    pub const HELD: u32 = 32;
    /// A down message of a sweep (ALGORITHM.md §12): every joint computes
    /// the `q̇` of the working set's optimum and its part of the reduction,
    /// and nothing moves.
    pub const SWEEP: u32 = 64;
    /// An up message that carries a sweep's reduction ([`crate::Sweep`]),
    /// not a cost.
    pub const REDUCE: u32 = 128;
    /// A down message that carries the root's decision after a sweep
    /// ([`crate::Decision`]): the iterate steps, the working set changes,
    /// and the next up pass follows.
    pub const DECIDE: u32 = 256;
    /// Out of sweeps: on a decision, its last (no up pass follows; the
    /// tick's closing message does), on the closing message, every joint
    /// moves at the feasible iterate that decision stepped it to, not at
    /// the last sweep's `q̇`.
    pub const ITERATE: u32 = 512;
    /// A tick's closing message right after a sweep whose `q̇` is the
    /// optimum (ALGORITHM.md §12): every joint moves at it. Without it (or
    /// [`Status::ITERATE`]) a joint moves at its policy's `q̇`.
    pub const SWEPT: u32 = 1024;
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

    /// True on a sweep's down message ([`Status::SWEEP`]).
    pub fn is_sweep(&self) -> bool {
        self.flags & Status::SWEEP != 0
    }

    /// True on a decision's down message ([`Status::DECIDE`]).
    pub fn is_decision(&self) -> bool {
        self.flags & Status::DECIDE != 0
    }

    /// True on a reduction's up message ([`Status::REDUCE`]).
    pub fn is_reduction(&self) -> bool {
        self.flags & Status::REDUCE != 0
    }

    /// True on a tick's last decision (out of sweeps, [`Status::ITERATE`]):
    /// the closing message follows it, no up pass.
    pub fn is_last_decision(&self) -> bool {
        self.is_decision() && self.flags & Status::ITERATE != 0
    }

    /// True on a down message of the tick's sweeps (a sweep or a decision):
    /// nothing moves, no tick ends.
    pub fn is_in_sweeps(&self) -> bool {
        self.flags & (Status::SWEEP | Status::DECIDE) != 0
    }

    /// The flags of an up pass that every PCU passes on from all its
    /// children ([`Status::BOUNDED`], [`Status::HELD`]), of `other` added.
    pub fn carry(&mut self, other: Status) {
        self.flags |= other.flags & (Status::BOUNDED | Status::HELD);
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
