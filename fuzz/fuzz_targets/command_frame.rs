//! A command frame from arbitrary bytes (what shared memory or Zenoh may
//! carry): a command or a decode error; a decoded command encodes to a
//! frame that decodes to it again.
#![no_main]

use dpik_core::message::control::CommandFrame;
use dpik_core::Command;
use libfuzzer_sys::fuzz_target;

#[path = "frame.rs"]
mod frame;

fuzz_target!(|data: &[u8]| {
    let frame: CommandFrame = frame::frame_of(data);
    if let Ok(cmd) = Command::decode(&frame) {
        let again = Command::decode(&cmd.encode()).expect("an encoded command decodes");
        assert!(same(&again, &cmd), "{cmd:?} -> {again:?}");
    }
});

/// Equal, NaN for NaN (a frame may carry NaN where a number goes).
fn same(a: &Command, b: &Command) -> bool {
    format!("{a:?}") == format!("{b:?}")
}
