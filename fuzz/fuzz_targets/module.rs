//! A module file from arbitrary text: a module or a typed error.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(xml) = std::str::from_utf8(data) {
        let _ = dpik_model::modules::Module::from_str(xml, "fuzz.module.urdf");
    }
});
