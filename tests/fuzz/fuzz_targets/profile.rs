//! Arbitrary text as a deployment profile: refused with an error or accepted, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = mial::config::Profile::parse(text, std::path::Path::new("fuzz.toml"));
    }
});
