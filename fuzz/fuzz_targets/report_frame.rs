//! A report frame from arbitrary bytes: a report or a decode error; a
//! decoded report encodes to a frame that decodes to it again.
#![no_main]

use dpik_core::message::control::ReportFrame;
use dpik_core::FromPcu;
use libfuzzer_sys::fuzz_target;

#[path = "frame.rs"]
mod frame;

fuzz_target!(|data: &[u8]| {
    let frame: ReportFrame = frame::frame_of(data);
    if let Ok(report) = FromPcu::decode(&frame) {
        let again = FromPcu::decode(&report.encode()).expect("an encoded report decodes");
        assert_eq!(format!("{again:?}"), format!("{report:?}"));
    }
});
