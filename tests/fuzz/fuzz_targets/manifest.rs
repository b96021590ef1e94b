//! Arbitrary text as a bundle manifest: refused with an error or accepted, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = mial::bundle::Manifest::parse(std::path::Path::new("fuzz"), text);
    }
});
