//! Fuzz target: `hp_rtde::fuzz_entry::dashboard_text` never panics; its corpus is replayed by
//! `cargo test -p hp-rtde --test corpus` from `rtde/tests/corpus/dashboard_reply/`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    hp_rtde::fuzz_entry::dashboard_text(data);
});
