//! The two messages of a tick (ALGORITHM.md §5), one file per direction, and
//! the control plane between the operator's handle and each PCU
//! ([`control`]). The tick's messages are plain `#[repr(C)]` data of one
//! fixed size for any structure: no pointers, fit for zero-copy shared
//! memory; commands and reports have one fixed-size wire form each.

pub mod control;
mod coupled;
mod down;
mod status;
mod up;

pub use control::{Command, FromPcu, Injection, Report, TickDone};
pub use coupled::Coupled;
pub use down::Down;
pub use status::{DecodeError, FaultKind, PcuId, Status};
pub use up::{Cost, Up, UpFrame};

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
