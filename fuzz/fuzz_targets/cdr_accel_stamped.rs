//! Arbitrary bytes through the CDR decoder and the input checks (see
//! `tests/support/fuzz_checks.rs` for the properties).
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../../tests/support/fuzz_checks.rs"]
mod fuzz_checks;

fuzz_target!(|data: &[u8]| fuzz_checks::cdr_accel_stamped(data));
