//! URDF import from arbitrary text: a structure or a typed error, never a
//! panic, a hang or a stack overflow.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(xml) = std::str::from_utf8(data) {
        if let Ok(s) = dpik_model::Structure::from_urdf_str(xml) {
            // What a loaded structure is used for first: its network.
            let _ = s.network();
            let _ = s.broken_mimics();
        }
    }
});
