//! Per-test isolation: every test gets its own iceoryx2 root directory and prefix.

#![allow(dead_code)]

use std::sync::atomic::{AtomicU32, Ordering};

use hp_ipc::Domain;

static COUNTER: AtomicU32 = AtomicU32::new(0);

/// An isolated domain and the temp dir that holds its files (removed on drop).
pub struct TestDomain {
    pub domain: Domain,
    pub dir: tempfile::TempDir,
    pub prefix: String,
}

pub fn isolated(name: &str) -> TestDomain {
    let dir = tempfile::tempdir().expect("temp dir");
    let prefix = format!(
        "t{}-{}-{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed),
        name
    );
    let domain = Domain::isolated(&prefix, dir.path()).expect("domain");
    TestDomain {
        domain,
        dir,
        prefix,
    }
}
