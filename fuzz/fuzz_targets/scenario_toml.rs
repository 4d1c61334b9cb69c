//! Arbitrary UTF-8 text through the parser and, when it is accepted, the controller
//! (see `tests/support/fuzz_checks.rs` for the properties).
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../../tests/support/fuzz_checks.rs"]
mod fuzz_checks;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        fuzz_checks::scenario_toml(text);
    }
});
