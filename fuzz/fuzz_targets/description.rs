//! A module's answer to "describe yourself" (postcard of its file, plug and
//! host, over Zenoh) from arbitrary bytes: a module, or why not, never a
//! panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = dpik_runtime::runtime::discovery::decode_description(data, "fuzzed");
});
