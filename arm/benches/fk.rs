//! How fast the hot paths are: tip FK, the forward model, the Jacobian.
//! `cargo bench -p hp-arm --bench fk`

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use hp_arm::{Arm, ForwardModel, KinematicForwardModel, Resolution};

fn bench(c: &mut Criterion) {
    let arm = Arm::default();
    let q = [-0.7, -2.3, -0.8, -1.6, 1.5, 2.4];
    c.bench_function("tip_position", |b| {
        b.iter(|| arm.tip_position(black_box(&q)))
    });
    let fm = KinematicForwardModel::new(arm, Resolution::from_deg(0.01).unwrap());
    let dq = [0.01, -0.02, 0.03, 0.0, 0.05, -0.01];
    c.bench_function("forward_model", |b| {
        b.iter(|| fm.relative_motion(black_box(&q), black_box(&dq)))
    });
    c.bench_function("position_jacobian", |b| {
        b.iter(|| arm.position_jacobian(black_box(&q)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
