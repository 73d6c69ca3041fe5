//! The part a worker process is given (postcard, on its standard input or
//! over Zenoh) from arbitrary bytes: decoded and its PCUs built, or an
//! error, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = dpik_runtime::runtime::check_worker_part(data);
});
