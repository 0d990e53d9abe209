//! Criterion benches of the online path: one batch-1 training step (forward, backward, Adam)
//! of the 9→1024→512→256→128→6 network, and one whole reach per strategy.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use hp_arm::{Arm, KinematicForwardModel, Resolution, DEFAULT_LEVER_M};
use hp_learn::bench;
use hp_learn::encoding::ARCHITECTURE;
use hp_learn::mlp::{Adam, AdamSettings, Mlp, OneWorkspace};
use hp_learn::model::InverseModel;
use hp_learn::solver::{OnlineSettings, StepSolver, Strategy};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn online_step(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut mlp = Mlp::random(&ARCHITECTURE, &mut rng);
    let mut adam = Adam::new(&mlp, AdamSettings::with_lr(1e-4));
    let mut ws = OneWorkspace::new(&mlp);
    let x = [0.1f32, -0.2, 0.3, 0.4, -0.5, 0.6, 0.2, -0.1, 0.05];
    let t = [0.1f32, 0.0, -0.2, 0.3, 0.05, -0.1];
    c.bench_function("online_train_step_batch1", |b| {
        b.iter(|| mlp.train_one(&mut adam, &x, &t, &mut ws))
    });
    c.bench_function("online_train_step_batch1_last3_layers", |b| {
        b.iter(|| mlp.train_one_from(&mut adam, &x, &t, &mut ws, 2))
    });
    let mut out = [0.0f32; 6];
    c.bench_function("inference_batch1", |b| {
        b.iter(|| mlp.forward_one(&x, &mut out, &mut ws))
    });
}

fn whole_reach(c: &mut Criterion) {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/ur3_needle.safetensors");
    let model = match InverseModel::load(&path) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("whole_reach skipped: {e}");
            return;
        }
    };
    let arm = Arm::default();
    let Ok(solver) = StepSolver::new(Arc::new(model), arm, OnlineSettings::default()) else {
        return;
    };
    let cancel = AtomicBool::new(false);
    let mut group = c.benchmark_group("whole_reach");
    group.sample_size(20);
    for deg in [1.0, 0.1, 0.01] {
        let Ok(res) = Resolution::from_deg(deg) else {
            return;
        };
        let fm = KinematicForwardModel::new(arm, res);
        let targets = bench::targets(&fm, 16, 3);
        let threshold = res.min_displacement_m(DEFAULT_LEVER_M);
        for strategy in [Strategy::Parallel, Strategy::ParallelLattice] {
            let mut i = 0;
            group.bench_function(format!("{strategy}_{deg}deg"), |b| {
                b.iter(|| {
                    let t = &targets[i % targets.len()];
                    i += 1;
                    solver.solve(
                        &t.q,
                        &t.dp,
                        res,
                        threshold,
                        strategy,
                        Duration::from_secs(2),
                        &cancel,
                    )
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, online_step, whole_reach);
criterion_main!(benches);
