//! Any text as the daemon's config file: parsed and validated, an error names the key or line,
//! never a panic.
#![no_main]
use boatland::daemon::DaemonConfig;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Err(e) = DaemonConfig::from_toml_str(text, "fuzz.toml") {
        assert!(!e.to_string().is_empty());
    }
});
