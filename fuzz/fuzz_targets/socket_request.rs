//! Any line on the control socket: a request or an error reply, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(line) = std::str::from_utf8(data) else { return };
    if let Err(e) = boatland::daemon::socket::parse(line) {
        assert!(!e.is_empty());
    }
});
