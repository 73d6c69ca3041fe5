//! The two messages of a tick (ALGORITHM.md §5), one file per direction, and
//! the control plane between the operator's handle and each PCU
//! ([`control`]). The tick's messages are plain `#[repr(C)]` data of one
//! fixed size for any structure: no pointers, fit for zero-copy shared
//! memory; commands and reports have one fixed-size wire form each.

pub mod control;
mod coupled;
mod down;
mod status;
mod sweep;
mod up;

pub use control::{Command, FromPcu, Injection, Report, TickDone};
pub use coupled::Coupled;
pub use down::Down;
pub use status::{DecodeError, FaultKind, PcuId, Status};
pub use sweep::{
    Change, Decision, Kkt, Prices, Reduction, RowId, Sweep, MAX_ROWS, ROW_RANK_TOLERANCE,
};
pub use up::{Cost, Up, UpFrame};

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, size_of};

    // Message sizes are constants of the code, not of the structure (ALGORITHM.md §7):
    // per priority level (§10), the same for any structure.
    const _: () = assert!(Up::SIZE == 264 && Up::wire_size(2) == 264 + 240);
    const _: () = assert!(size_of::<Up>() == Up::wire_size(crate::MAX_LEVELS));
    const _: () = assert!(size_of::<Down>() == Down::SIZE && Down::SIZE == 176);
    const _: () = assert!(align_of::<Up>() == 8 && align_of::<Down>() == 8);
    const _: () = assert!(size_of::<Coupled>() == Coupled::wire_size(crate::MAX_LEVELS));

    #[test]
    fn message_sizes_are_fixed() {
        assert_eq!(Up::SIZE, 264);
        assert_eq!(size_of::<Down>(), 176);
        assert_eq!(size_of::<Status>(), 16);
    }

    #[test]
    fn an_up_message_round_trips_through_its_words_and_a_bad_one_is_refused() {
        use crate::{Factor, Form, Quadratic, MAX_LEVELS};
        let mut q = Quadratic::ZERO;
        q.gamma = 1.5;
        q.r[2] = -0.25;
        let mut f = Factor::ZERO;
        f.rho = 0.75;
        f.z[4] = 2.0;
        for cost in [Cost::Information(q), Cost::SquareRoot(f)] {
            for levels in 1..=MAX_LEVELS {
                let mut up = Up::empty(42, cost.form());
                up.status = Status::fault(FaultKind::Timeout, PcuId(7));
                up.cost[levels - 1] = cost;
                let mut words = [0; Up::words(MAX_LEVELS)];
                up.write_words(levels, &mut words[..Up::words(levels)]);
                assert_eq!(Up::from_words(&words[..Up::words(levels)]), Ok(up));
            }
        }
        let frame = Up::empty(3, Form::SquareRoot).to_frame();
        assert_eq!(Up::from_words(&frame), Ok(Up::empty(3, Form::SquareRoot)));
        let mut bad = frame;
        bad[3] = 9;
        assert_eq!(Up::from_words(&bad).unwrap_err().tag, 9);
        // A level in another form, a length that is no number of levels.
        let mut mixed = frame;
        mixed[3 + 30] = 0;
        assert!(Up::from_words(&mixed).is_err());
        assert!(Up::from_words(&frame[..40]).is_err());
        assert!(Up::from_words(&[]).is_err());
    }

    #[test]
    fn a_coupled_message_of_some_levels_is_a_prefix_of_its_bytes() {
        use crate::{Form, MAX_LEVELS};
        let mut c = Coupled::empty(5, Form::SquareRoot);
        c.cost[0].c = 2.5;
        c.cost[1].v[3] = -1.0;
        let two = Coupled::from_bytes(c.bytes(2)).expect("two levels");
        assert_eq!(
            (two.cost[0], two.cost[1], two.tick),
            (c.cost[0], c.cost[1], 5)
        );
        assert_eq!(two.cost[2..], [crate::Wide::ZERO; MAX_LEVELS - 2]);
        assert!(Coupled::from_bytes(&c.bytes(2)[1..]).is_none());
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
            FaultKind::WrongPhase,
        ] {
            assert_eq!(FaultKind::from_code(k as u32), k);
        }
        assert_eq!(FaultKind::from_code(77), FaultKind::Unknown);
    }
}
