//! Fuzz target: `hp_rtde::fuzz_entry::primary_stream` never panics; its corpus is replayed by
//! `cargo test -p hp-rtde --test corpus` from `rtde/tests/corpus/primary_decode/`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    hp_rtde::fuzz_entry::primary_stream(data);
});
