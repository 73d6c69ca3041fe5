//! What arrives over Zenoh from arbitrary bytes: a sample between workers
//! (header, then a command, up or down frame) and a worker's round of
//! reports to the handle each decode or give an error, never a panic.
#![no_main]

use dpik_transport::zenoh::{decode_reports, decode_sample};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = decode_sample(data);
    let mut reports = Vec::new();
    if decode_reports(data, &mut reports).is_ok() {
        assert!(!reports.is_empty(), "a round of reports holds at least one");
    }
});
