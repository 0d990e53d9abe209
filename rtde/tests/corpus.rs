//! Replays the committed fuzz corpus (`tests/corpus/<target>/`, seeds plus what the fuzzers
//! found) through the same entry points the fuzz targets call.

use std::path::Path;

fn replay(target: &str, f: fn(&[u8])) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/corpus")
        .join(target);
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let data = std::fs::read(&path).unwrap();
        f(&data);
        n += 1;
    }
    assert!(n > 0, "empty corpus {}", dir.display());
}

#[test]
fn rtde_corpus() {
    replay("rtde_decode", hp_rtde::fuzz_entry::rtde_stream);
}

#[test]
fn primary_corpus() {
    replay("primary_decode", hp_rtde::fuzz_entry::primary_stream);
}

#[test]
fn dashboard_corpus() {
    replay("dashboard_reply", hp_rtde::fuzz_entry::dashboard_text);
}
