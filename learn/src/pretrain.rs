//! Pretraining: Algorithm 1 (EMSSL, relative position) and the DRL baseline, plus the
//! precision measurement of Table IV.
//!
//! EMSSL never uses the sampled moves as labels: each iteration the current model proposes a
//! move for every (q, Δp) of the unlabelled set, exploration noise is added, the forward model
//! says where the tip really goes, and the model trains on those self-made, exact pairs
//! ((q, FM(q, Δq)) → Δq). DRL regresses the sampled moves directly, which averages over the
//! many moves that reach the same Δp and so loses precision.

use std::time::Instant;

use hp_arm::{
    sample_relative, Arm, ForwardModel, JointLimits, Joints, KinematicForwardModel, RelativeSample,
    Resolution, Vector3,
};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::encoding::{Normalisation, ARCHITECTURE, DQ_MAX_RAD, INPUT_WIDTH, OUTPUT_WIDTH};
use crate::mlp::{Adam, AdamSettings, BatchWorkspace, Mlp};
use crate::model::{InverseModel, ModelInfo};
use crate::LearnError;

/// The knobs of Algorithm 1 (Table III). Defaults are the paper's values except where the
/// field's doc says otherwise and why.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EmsslSettings {
    /// Size of the unlabelled set U (paper: 100,000).
    pub samples: usize,
    /// Maximum number of iterations T of sampling + training. The paper runs 200; the
    /// default here is 20, because 200 iterations × 10 epochs over 100k samples is ~100×
    /// the compute this 2-core machine has in the 10-minute budget.
    pub iterations: usize,
    /// Unlabelled samples drawn from U and relabelled per iteration. Default: all of U, as
    /// the paper's Algorithm 1 (one pass of inference batches over U).
    pub relabel_per_iteration: usize,
    /// Epochs E over the freshly labelled set per iteration. Paper: 10; default 1, for the
    /// same budget reason: with exact forward-model labels, fresh labels every iteration are
    /// worth more than re-reading the same ones ten times.
    pub epochs: usize,
    /// Adam learning rate η at the start. Paper: 0.0015; default 0.003, which converges
    /// faster in the short schedule (measured with 20k samples × 20 iterations: 3.90 mm at
    /// 0.003 against 4.46 mm at 0.0015).
    pub lr: f32,
    /// Learning rate at the end of training, reached by cosine decay from `lr`. Not in the
    /// paper (which gives one rate); the decay is what turns the short schedule into
    /// millimetre precision. Set it equal to `lr` for the paper's constant rate.
    pub lr_final: f32,
    /// Batch size of IM inference while sampling, M_R (paper: 512).
    pub inference_batch: usize,
    /// Batch size of training, M_T (paper: 128).
    pub training_batch: usize,
    /// Threads computing the forward model, K (paper: 6). Default: the machine's cores.
    pub threads: usize,
    /// Standard deviation of the Gaussian exploration noise added to the proposed moves, rad
    /// (paper: 0.07).
    pub noise_std_rad: f64,
    /// Noise decay per iteration, subtracted from the standard deviation; the noise never
    /// goes below zero. Paper: 0.001, which takes the noise to zero after 70 of its 200
    /// iterations. Default 0.01: the same shape (zero after the first 35 % of the run) for
    /// the 20 iterations here. Late noise costs precision: its null-space part makes labels
    /// that no function of (q, Δp) can fit.
    pub noise_decay: f64,
    /// Joint resolution of the forward model the data come from (degrees). Default 0.01°,
    /// the UR3's own resolution, as in the paper's Table IV.
    pub resolution_deg: f64,
    /// Seed of the data and the initial weights.
    pub seed: u64,
}

impl Default for EmsslSettings {
    fn default() -> Self {
        EmsslSettings {
            samples: 100_000,
            iterations: 20,
            relabel_per_iteration: 100_000,
            epochs: 1,
            lr: 0.003,
            lr_final: 0.00003,
            inference_batch: 512,
            training_batch: 128,
            threads: std::thread::available_parallelism().map_or(2, |n| n.get()),
            noise_std_rad: 0.07,
            noise_decay: 0.01,
            resolution_deg: 0.01,
            seed: 1,
        }
    }
}

impl EmsslSettings {
    /// Checks every knob; the error names the first bad one.
    pub fn validate(&self) -> Result<(), LearnError> {
        let bad = |what: &'static str, value: String, rule: &'static str| {
            Err(LearnError::Invalid { what, value, rule })
        };
        if self.samples == 0 || self.relabel_per_iteration == 0 {
            return bad("samples", self.samples.to_string(), "must be at least 1");
        }
        if self.iterations == 0 || self.epochs == 0 {
            return bad(
                "iterations/epochs",
                format!("{}/{}", self.iterations, self.epochs),
                "must be at least 1",
            );
        }
        if !(self.lr.is_finite()
            && self.lr > 0.0
            && self.lr_final.is_finite()
            && self.lr_final > 0.0)
        {
            return bad(
                "learning rate",
                format!("{} → {}", self.lr, self.lr_final),
                "must be positive",
            );
        }
        if self.inference_batch == 0 || self.training_batch == 0 || self.threads == 0 {
            return bad(
                "batch sizes/threads",
                format!(
                    "{}/{}/{}",
                    self.inference_batch, self.training_batch, self.threads
                ),
                "must be at least 1",
            );
        }
        let noise_ok = self.noise_std_rad.is_finite()
            && self.noise_std_rad >= 0.0
            && self.noise_decay.is_finite()
            && self.noise_decay >= 0.0;
        if !noise_ok {
            return bad(
                "noise",
                format!("{} / {}", self.noise_std_rad, self.noise_decay),
                "must be finite and non-negative",
            );
        }
        Resolution::from_deg(self.resolution_deg).map_err(|_| LearnError::Invalid {
            what: "resolution_deg",
            value: self.resolution_deg.to_string(),
            rule: "must be in (0, 10]",
        })?;
        Ok(())
    }

    /// The exploration noise of iteration `t` (0-based).
    pub fn noise_at(&self, t: usize) -> f64 {
        (self.noise_std_rad - self.noise_decay * t as f64).max(0.0)
    }
}

/// What a pretraining run reports while it works.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Training batches done.
    pub done: u64,
    /// Training batches in the whole run.
    pub total: u64,
    /// Iteration (1-based) in progress.
    pub iteration: usize,
    /// Mean loss of the last iteration's batches.
    pub loss: f32,
}

/// Precision figures of a model on a sample set, millimetres.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PrecisionStats {
    /// Mean of ‖Δp − FM(q, IM(q, Δp))‖.
    pub mean_mm: f64,
    /// Median.
    pub median_mm: f64,
    /// Largest.
    pub worst_mm: f64,
    /// Number of samples.
    pub count: usize,
}

/// The data sets of Table IV: `train` samples and `heldout` samples from independent
/// streams of `seed`, with q in the working range and Δq uniform in ±10°.
pub fn paper_samples(
    fm: &KinematicForwardModel,
    count: usize,
    seed: u64,
    stream: u64,
) -> Vec<RelativeSample> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    let limits = JointLimits::working_range();
    (0..count)
        .map(|_| sample_relative(&mut rng, fm, &limits, DQ_MAX_RAD))
        .collect()
}

/// Stream of the training (unlabelled) set.
pub const TRAIN_STREAM: u64 = 1;
/// Stream of the held-out set.
pub const HELDOUT_STREAM: u64 = 2;

/// Batched IM inference for many (q, Δp) pairs: the moves (rad).
pub fn infer_all(
    model: &InverseModel,
    q: &[Joints],
    dp: &[Vector3<f64>],
    batch: usize,
) -> Vec<Joints> {
    let norm = model.normalisation();
    let batch = batch.max(1);
    let mut ws = BatchWorkspace::new(model.mlp(), batch);
    let mut x = vec![0.0f32; batch * INPUT_WIDTH];
    let mut out = Vec::with_capacity(q.len());
    for (qc, dc) in q.chunks(batch).zip(dp.chunks(batch)) {
        let n = qc.len();
        for (r, (qq, dd)) in qc.iter().zip(dc).enumerate() {
            norm.encode_input(qq, dd, &mut x[r * INPUT_WIDTH..(r + 1) * INPUT_WIDTH]);
        }
        let u = model.mlp().forward_batch(&x[..n * INPUT_WIDTH], n, &mut ws);
        out.extend(u.chunks_exact(OUTPUT_WIDTH).map(|u| norm.decode_output(u)));
    }
    out
}

/// FM(q_i, dq_i) for every pair, on `threads` threads.
pub fn fm_all<F: ForwardModel>(
    fm: &F,
    q: &[Joints],
    dq: &[Joints],
    threads: usize,
) -> Vec<Vector3<f64>> {
    let mut out = vec![Vector3::zeros(); q.len()];
    let chunk = q.len().div_ceil(threads.max(1)).max(1);
    std::thread::scope(|s| {
        for ((o, qc), dc) in out
            .chunks_mut(chunk)
            .zip(q.chunks(chunk))
            .zip(dq.chunks(chunk))
        {
            s.spawn(move || {
                for ((o, q), d) in o.iter_mut().zip(qc).zip(dc) {
                    *o = fm.relative_motion(q, d);
                }
            });
        }
    });
    out
}

/// Table IV's measure: the precision of `model` on `samples` through `fm`.
pub fn evaluate(
    model: &InverseModel,
    fm: &KinematicForwardModel,
    samples: &[RelativeSample],
    threads: usize,
) -> PrecisionStats {
    let q: Vec<Joints> = samples.iter().map(|s| s.q).collect();
    let dp: Vec<Vector3<f64>> = samples.iter().map(|s| s.dp).collect();
    let dq = infer_all(model, &q, &dp, 512);
    let reached = fm_all(fm, &q, &dq, threads);
    let mut errors: Vec<f64> = reached
        .iter()
        .zip(&dp)
        .map(|(r, d)| (d - r).norm() * 1000.0)
        .collect();
    stats_mm(&mut errors)
}

/// Mean, median and worst of `errors_mm` (reordered in place).
pub fn stats_mm(errors_mm: &mut [f64]) -> PrecisionStats {
    if errors_mm.is_empty() {
        return PrecisionStats {
            mean_mm: f64::NAN,
            median_mm: f64::NAN,
            worst_mm: f64::NAN,
            count: 0,
        };
    }
    errors_mm.sort_by(f64::total_cmp);
    let n = errors_mm.len();
    let median = if n % 2 == 1 {
        errors_mm[n / 2]
    } else {
        0.5 * (errors_mm[n / 2 - 1] + errors_mm[n / 2])
    };
    PrecisionStats {
        mean_mm: errors_mm.iter().sum::<f64>() / n as f64,
        median_mm: median,
        worst_mm: errors_mm[n - 1],
        count: n,
    }
}

/// Trains on fixed (x, target) rows for `epochs`, with cosine learning-rate decay over the
/// run's `total_batches`; `done` counts batches across calls.
#[allow(clippy::too_many_arguments)]
fn train_epochs(
    mlp: &mut Mlp,
    adam: &mut Adam,
    ws: &mut BatchWorkspace,
    x: &[f32],
    t: &[f32],
    epochs: usize,
    schedule: (f32, f32, u64),
    done: &mut u64,
    rng: &mut ChaCha8Rng,
    mut on_batch: impl FnMut(u64, f32),
) -> f32 {
    let rows = t.len() / OUTPUT_WIDTH;
    let batch = ws.capacity();
    let mut order: Vec<usize> = (0..rows).collect();
    let mut bx = vec![0.0f32; batch * INPUT_WIDTH];
    let mut bt = vec![0.0f32; batch * OUTPUT_WIDTH];
    let (lr0, lr1, total) = schedule;
    let mut loss_sum = 0.0f64;
    let mut loss_n = 0usize;
    for _ in 0..epochs {
        order.shuffle(rng);
        for idx in order.chunks(batch) {
            let n = idx.len();
            for (r, &i) in idx.iter().enumerate() {
                bx[r * INPUT_WIDTH..(r + 1) * INPUT_WIDTH]
                    .copy_from_slice(&x[i * INPUT_WIDTH..(i + 1) * INPUT_WIDTH]);
                bt[r * OUTPUT_WIDTH..(r + 1) * OUTPUT_WIDTH]
                    .copy_from_slice(&t[i * OUTPUT_WIDTH..(i + 1) * OUTPUT_WIDTH]);
            }
            let frac = (*done as f64 / total.max(1) as f64).min(1.0);
            let cos = 0.5 * (1.0 + (std::f64::consts::PI * frac).cos());
            adam.settings.lr = lr1 + (lr0 - lr1) * cos as f32;
            let loss =
                mlp.train_batch(adam, &bx[..n * INPUT_WIDTH], &bt[..n * OUTPUT_WIDTH], n, ws);
            loss_sum += f64::from(loss);
            loss_n += 1;
            *done += 1;
            on_batch(*done, loss);
        }
    }
    (loss_sum / loss_n.max(1) as f64) as f32
}

/// Algorithm 1: EMSSL pretraining of an inverse model for `arm` with `settings`.
/// `progress` is called after every training batch.
pub fn pretrain_emssl(
    arm: &Arm,
    settings: &EmsslSettings,
    mut progress: impl FnMut(Progress),
) -> Result<InverseModel, LearnError> {
    settings.validate()?;
    let started = Instant::now();
    let resolution =
        Resolution::from_deg(settings.resolution_deg).map_err(|_| LearnError::Invalid {
            what: "resolution_deg",
            value: settings.resolution_deg.to_string(),
            rule: "must be in (0, 10]",
        })?;
    let fm = KinematicForwardModel::new(*arm, resolution);
    let unlabelled = paper_samples(&fm, settings.samples, settings.seed, TRAIN_STREAM);
    let q_all: Vec<Joints> = unlabelled.iter().map(|s| s.q).collect();
    let dp_all: Vec<Vector3<f64>> = unlabelled.iter().map(|s| s.dp).collect();

    let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
    let mlp = Mlp::random(&ARCHITECTURE, &mut rng);
    let mut info = ModelInfo::new("EMSSL", arm, settings.resolution_deg, settings.seed);
    info.settings_json = serde_json::to_string(settings).unwrap_or_default();
    let mut model = InverseModel::new(mlp, info)?;
    let norm: Normalisation = *model.normalisation();
    let mut adam = Adam::new(model.mlp(), AdamSettings::with_lr(settings.lr));
    let mut ws = BatchWorkspace::new(model.mlp(), settings.training_batch);

    let n = settings.relabel_per_iteration.min(settings.samples);
    let per_epoch = n.div_ceil(settings.training_batch) as u64;
    let total = per_epoch * (settings.epochs * settings.iterations) as u64;
    let mut done = 0u64;
    let mut x = vec![0.0f32; n * INPUT_WIDTH];
    let mut t = vec![0.0f32; n * OUTPUT_WIDTH];
    let mut last_loss = f32::NAN;
    let mut pool: Vec<usize> = (0..settings.samples).collect();
    for it in 0..settings.iterations {
        // Data sampling: a draw from U, IM batch inference, exploration noise, FM in parallel.
        pool.shuffle(&mut rng);
        let draw = &pool[..n];
        let q: Vec<Joints> = draw.iter().map(|&i| q_all[i]).collect();
        let dp_target: Vec<Vector3<f64>> = draw.iter().map(|&i| dp_all[i]).collect();
        let mut dq = infer_all(&model, &q, &dp_target, settings.inference_batch);
        let sigma = settings.noise_at(it);
        if sigma > 0.0 {
            let noise = Normal::new(0.0, sigma).map_err(|_| LearnError::Invalid {
                what: "noise",
                value: sigma.to_string(),
                rule: "must be finite and non-negative",
            })?;
            for d in dq.iter_mut() {
                for v in d.iter_mut() {
                    *v = (*v + noise.sample(&mut rng)).clamp(-DQ_MAX_RAD, DQ_MAX_RAD);
                }
            }
        }
        let dp_reached = fm_all(&fm, &q, &dq, settings.threads);
        for i in 0..n {
            norm.encode_input(
                &q[i],
                &dp_reached[i],
                &mut x[i * INPUT_WIDTH..(i + 1) * INPUT_WIDTH],
            );
            norm.encode_target(&dq[i], &mut t[i * OUTPUT_WIDTH..(i + 1) * OUTPUT_WIDTH]);
        }
        // Model training on the self-labelled set.
        let iteration = it + 1;
        last_loss = train_epochs(
            model.mlp_mut(),
            &mut adam,
            &mut ws,
            &x,
            &t,
            settings.epochs,
            (settings.lr, settings.lr_final, total),
            &mut done,
            &mut rng,
            |d, _| {
                progress(Progress {
                    done: d,
                    total,
                    iteration,
                    loss: last_loss,
                })
            },
        );
        tracing::debug!(iteration, loss = last_loss, sigma, "EMSSL iteration done");
    }
    model.info_mut().train_s = started.elapsed().as_secs_f64();
    Ok(model)
}

/// The knobs of the DRL baseline: direct regression of the sampled moves.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DrlSettings {
    /// Training samples (as EMSSL: 100,000).
    pub samples: usize,
    /// Epochs over them; default: as many passes as EMSSL's default makes.
    pub epochs: usize,
    /// Learning rate at the start and at the end (cosine decay), as EMSSL.
    pub lr: f32,
    /// Final learning rate.
    pub lr_final: f32,
    /// Training batch size.
    pub training_batch: usize,
    /// Forward-model resolution of the data (degrees).
    pub resolution_deg: f64,
    /// Seed.
    pub seed: u64,
}

impl Default for DrlSettings {
    fn default() -> Self {
        let e = EmsslSettings::default();
        DrlSettings {
            samples: e.samples,
            epochs: e.iterations * e.epochs,
            lr: e.lr,
            lr_final: e.lr_final,
            training_batch: e.training_batch,
            resolution_deg: e.resolution_deg,
            seed: e.seed,
        }
    }
}

/// The DRL baseline of Table IV: supervised regression of (q, Δp) → the sampled Δq.
pub fn pretrain_drl(
    arm: &Arm,
    settings: &DrlSettings,
    mut progress: impl FnMut(Progress),
) -> Result<InverseModel, LearnError> {
    if settings.samples == 0 || settings.epochs == 0 || settings.training_batch == 0 {
        return Err(LearnError::Invalid {
            what: "DRL settings",
            value: format!("{settings:?}"),
            rule: "samples, epochs and batch must be at least 1",
        });
    }
    let started = Instant::now();
    let resolution =
        Resolution::from_deg(settings.resolution_deg).map_err(|_| LearnError::Invalid {
            what: "resolution_deg",
            value: settings.resolution_deg.to_string(),
            rule: "must be in (0, 10]",
        })?;
    let fm = KinematicForwardModel::new(*arm, resolution);
    let data = paper_samples(&fm, settings.samples, settings.seed, TRAIN_STREAM);
    let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
    let mlp = Mlp::random(&ARCHITECTURE, &mut rng);
    let mut info = ModelInfo::new("DRL", arm, settings.resolution_deg, settings.seed);
    info.settings_json = serde_json::to_string(settings).unwrap_or_default();
    let mut model = InverseModel::new(mlp, info)?;
    let norm = *model.normalisation();
    let n = data.len();
    let mut x = vec![0.0f32; n * INPUT_WIDTH];
    let mut t = vec![0.0f32; n * OUTPUT_WIDTH];
    for (i, s) in data.iter().enumerate() {
        // The label is the move the controller executed (on the grid).
        let executed = fm.executed(&s.q, &s.dq);
        let dq: Joints = std::array::from_fn(|j| executed[j] - s.q[j]);
        norm.encode_input(&s.q, &s.dp, &mut x[i * INPUT_WIDTH..(i + 1) * INPUT_WIDTH]);
        norm.encode_target(&dq, &mut t[i * OUTPUT_WIDTH..(i + 1) * OUTPUT_WIDTH]);
    }
    let mut adam = Adam::new(model.mlp(), AdamSettings::with_lr(settings.lr));
    let mut ws = BatchWorkspace::new(model.mlp(), settings.training_batch);
    let total = (n.div_ceil(settings.training_batch) * settings.epochs) as u64;
    let mut done = 0;
    let mut last = f32::NAN;
    for e in 0..settings.epochs {
        last = train_epochs(
            model.mlp_mut(),
            &mut adam,
            &mut ws,
            &x,
            &t,
            1,
            (settings.lr, settings.lr_final, total),
            &mut done,
            &mut rng,
            |d, _| {
                progress(Progress {
                    done: d,
                    total,
                    iteration: e + 1,
                    loss: last,
                })
            },
        );
    }
    model.info_mut().train_s = started.elapsed().as_secs_f64();
    Ok(model)
}
