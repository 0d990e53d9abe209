//! The network: a fully connected MLP with ReLU hidden layers and a scaled-sigmoid output
//! u = 2σ(z) − 1 ∈ (−1, 1), with its own forward, backward and Adam kernels (f32).
//!
//! Two paths share the weights:
//! - batched ([`Mlp::forward_batch`], [`Mlp::train_batch`]) for pretraining and batch
//!   inference, on `matrixmultiply`'s sgemm (threaded);
//! - batch 1 ([`Mlp::forward_one`], [`Mlp::train_one`]) for online learning: fused loops over
//!   preallocated buffers, no allocation, one pass over each weight row for backward + Adam.
//!   A general GEMM library spends most of a batch-1 step on overheads; these loops do not.
//!
//! The loss is the mean over the batch of Σ_j (u_j − t_j)², in the normalised output space.

use rand::Rng;

/// Everything one layer holds: weights (row-major, `n_out × n_in`) and biases.
#[derive(Debug, Clone, PartialEq)]
pub struct Layer {
    pub(crate) n_in: usize,
    pub(crate) n_out: usize,
    pub(crate) w: Vec<f32>,
    pub(crate) b: Vec<f32>,
}

/// A multilayer perceptron: ReLU on every hidden layer, u = 2σ(z) − 1 on the output.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    sizes: Vec<usize>,
    layers: Vec<Layer>,
}

/// Adam's constants. Defaults are the usual ones; the learning rate is the caller's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamSettings {
    /// Step size η.
    pub lr: f32,
    /// First-moment decay β1.
    pub beta1: f32,
    /// Second-moment decay β2.
    pub beta2: f32,
    /// Denominator guard ε.
    pub eps: f32,
}

impl AdamSettings {
    /// Adam with learning rate `lr` and the usual β1 = 0.9, β2 = 0.999, ε = 1e-8.
    pub fn with_lr(lr: f32) -> Self {
        AdamSettings {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// Adam's state for one network: the step count and both moments of every parameter.
#[derive(Debug, Clone)]
pub struct Adam {
    /// The constants; `lr` may be changed between steps (schedules).
    pub settings: AdamSettings,
    t: u32,
    m: Vec<Layer>,
    v: Vec<Layer>,
    /// Per layer and output row: whether the row's moments may be non-zero. A row whose
    /// moments are zero and whose gradient is zero gets an update of exactly zero, so the
    /// batch-1 kernel skips it (dead ReLU units on a fresh replica): same result, less memory
    /// traffic.
    touched: Vec<Vec<bool>>,
}

impl Adam {
    /// Fresh state (zero moments) for a network of `mlp`'s shape.
    pub fn new(mlp: &Mlp, settings: AdamSettings) -> Self {
        let zeros = mlp.zeros_like();
        Adam {
            settings,
            t: 0,
            m: zeros.clone(),
            v: zeros,
            touched: mlp.layers.iter().map(|l| vec![false; l.n_out]).collect(),
        }
    }

    /// Clears the moments and the step count, keeping the buffers (no allocation).
    pub fn reset(&mut self) {
        self.t = 0;
        for l in self.m.iter_mut().chain(self.v.iter_mut()) {
            l.w.fill(0.0);
            l.b.fill(0.0);
        }
        for t in &mut self.touched {
            t.fill(false);
        }
    }

    /// Number of steps taken.
    pub fn steps(&self) -> u32 {
        self.t
    }

    /// Advances the step count and returns (a, c) with the update a·m / (c·√v + ε):
    /// the bias-corrected Adam step written so that the kernels need no divisions by moments.
    fn advance(&mut self) -> StepScale {
        self.t = self.t.saturating_add(1);
        let s = &self.settings;
        let t = self.t as i32;
        let bc1 = 1.0 - s.beta1.powi(t);
        let bc2 = 1.0 - s.beta2.powi(t);
        StepScale {
            a: s.lr / bc1,
            c: 1.0 / bc2.sqrt(),
            beta1: s.beta1,
            beta2: s.beta2,
            eps: s.eps,
        }
    }

    /// One Adam step with the gradients in `grads`.
    fn apply(&mut self, mlp: &mut Mlp, grads: &[Layer]) {
        let k = self.advance();
        for t in &mut self.touched {
            t.fill(true);
        }
        for (((layer, g), m), v) in mlp
            .layers
            .iter_mut()
            .zip(grads)
            .zip(self.m.iter_mut())
            .zip(self.v.iter_mut())
        {
            adam_update(&k, &mut layer.w, &g.w, &mut m.w, &mut v.w);
            adam_update(&k, &mut layer.b, &g.b, &mut m.b, &mut v.b);
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct StepScale {
    a: f32,
    c: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
}

#[inline(always)]
fn adam_update(k: &StepScale, w: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    let (b1, b2) = (k.beta1, k.beta2);
    let (o1, o2) = (1.0 - b1, 1.0 - b2);
    for (((w, g), m), v) in w.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        let mi = b1 * *m + o1 * *g;
        let vi = b2 * *v + o2 * *g * *g;
        *m = mi;
        *v = vi;
        *w -= k.a * mi / (k.c * vi.sqrt() + k.eps);
    }
}

/// Below this magnitude a gradient, or a moment after its update, is taken as zero in the
/// batch-1 kernel. The moment of a weight whose gradient has turned zero decays by β1 per
/// step and becomes subnormal after some 700 steps (70 Algorithm 2 iterations of 10
/// epochs); arithmetic on subnormals takes a slow microcode path on x86 and made a step 3×
/// slower (1.39 ms against 0.41 ms measured). A moment under 1e-30 moves a weight by at
/// most lr·1e-30/ε = 1e-26 per step; a gradient under 1e-16 keeps (1 − β2)·g² normal.
const FLUSH_MOMENT: f32 = 1e-30;
const FLUSH_GRADIENT: f32 = 1e-16;

/// Adam on one weight row with gradient `scale · x` (one output unit's δ times the row's
/// inputs), moments and gradients flushed to zero below [`FLUSH_MOMENT`] and
/// [`FLUSH_GRADIENT`] so that no subnormal number enters the arithmetic.
#[inline(always)]
fn adam_update_flushed(
    k: &StepScale,
    w: &mut [f32],
    x: &[f32],
    scale: f32,
    m: &mut [f32],
    v: &mut [f32],
) {
    let (b1, b2) = (k.beta1, k.beta2);
    let (o1, o2) = (1.0 - b1, 1.0 - b2);
    let flush = |z: f32, tiny: f32| if z.abs() < tiny { 0.0 } else { z };
    for (((wi, mi), vi), xi) in w.iter_mut().zip(m.iter_mut()).zip(v.iter_mut()).zip(x) {
        let g = flush(scale * xi, FLUSH_GRADIENT);
        let mn = flush(b1 * *mi + o1 * g, FLUSH_MOMENT);
        let vn = flush(b2 * *vi + o2 * g * g, FLUSH_MOMENT);
        *mi = mn;
        *vi = vn;
        *wi -= k.a * mn / (k.c * vn.sqrt() + k.eps);
    }
}

/// Buffers for the batched path, sized for a largest batch.
#[derive(Debug, Clone)]
pub struct BatchWorkspace {
    capacity: usize,
    acts: Vec<Vec<f32>>,
    delta: Vec<f32>,
    delta_next: Vec<f32>,
    grads: Vec<Layer>,
}

impl BatchWorkspace {
    /// Buffers for batches of up to `capacity` rows through `mlp`.
    pub fn new(mlp: &Mlp, capacity: usize) -> Self {
        let widest = mlp.sizes.iter().copied().max().unwrap_or(0);
        BatchWorkspace {
            capacity,
            acts: mlp.sizes[1..]
                .iter()
                .map(|n| vec![0.0; n * capacity])
                .collect(),
            delta: vec![0.0; widest * capacity],
            delta_next: vec![0.0; widest * capacity],
            grads: mlp.zeros_like(),
        }
    }

    /// The largest batch these buffers hold.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// The gradients of the last [`Mlp::gradients_batch`] call.
    pub fn gradients(&self) -> &[Layer] {
        &self.grads
    }
}

/// Buffers for the batch-1 path: every activation and two gradient rows. Allocated once.
#[derive(Debug, Clone)]
pub struct OneWorkspace {
    acts: Vec<Vec<f32>>,
    delta: Vec<f32>,
    delta_next: Vec<f32>,
}

impl OneWorkspace {
    /// Buffers for single samples through `mlp`.
    pub fn new(mlp: &Mlp) -> Self {
        let widest = mlp.sizes.iter().copied().max().unwrap_or(0);
        OneWorkspace {
            acts: mlp.sizes[1..].iter().map(|n| vec![0.0; *n]).collect(),
            delta: vec![0.0; widest],
            delta_next: vec![0.0; widest],
        }
    }
}

impl Mlp {
    /// A network of layer widths `sizes` (input first), weights drawn He-uniform
    /// (hidden layers) and small uniform (output layer), biases zero.
    ///
    /// # Panics
    /// When `sizes` has fewer than two entries or a zero width: shapes are code constants.
    pub fn random<R: Rng + ?Sized>(sizes: &[usize], rng: &mut R) -> Self {
        assert!(sizes.len() >= 2 && sizes.iter().all(|s| *s > 0));
        let count = sizes.len() - 1;
        let layers = (0..count)
            .map(|l| {
                let (n_in, n_out) = (sizes[l], sizes[l + 1]);
                let bound = if l + 1 == count {
                    (1.0 / n_in as f32).sqrt()
                } else {
                    (6.0 / n_in as f32).sqrt()
                };
                Layer {
                    n_in,
                    n_out,
                    w: (0..n_in * n_out)
                        .map(|_| rng.gen_range(-bound..bound))
                        .collect(),
                    b: vec![0.0; n_out],
                }
            })
            .collect();
        Mlp {
            sizes: sizes.to_vec(),
            layers,
        }
    }

    /// A network from its layers; the shapes must chain (checked by the caller that read them).
    pub(crate) fn from_layers(layers: Vec<Layer>) -> Self {
        let mut sizes = vec![layers.first().map_or(0, |l| l.n_in)];
        sizes.extend(layers.iter().map(|l| l.n_out));
        Mlp { sizes, layers }
    }

    /// Layer widths, input first.
    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }

    /// The layers, input side first.
    pub fn layers(&self) -> &[Layer] {
        &self.layers
    }

    /// Number of trainable parameters.
    pub fn parameter_count(&self) -> usize {
        self.layers.iter().map(|l| l.w.len() + l.b.len()).sum()
    }

    /// Copies `other`'s parameters into `self` without allocating (same shape required).
    ///
    /// # Panics
    /// When the shapes differ: replicas are always made from the same model.
    pub fn copy_from(&mut self, other: &Mlp) {
        assert_eq!(
            self.sizes, other.sizes,
            "copy_from between different shapes"
        );
        for (a, b) in self.layers.iter_mut().zip(&other.layers) {
            a.w.copy_from_slice(&b.w);
            a.b.copy_from_slice(&b.b);
        }
    }

    fn zeros_like(&self) -> Vec<Layer> {
        self.layers
            .iter()
            .map(|l| Layer {
                n_in: l.n_in,
                n_out: l.n_out,
                w: vec![0.0; l.w.len()],
                b: vec![0.0; l.b.len()],
            })
            .collect()
    }

    fn n_in(&self) -> usize {
        self.sizes[0]
    }

    fn n_out(&self) -> usize {
        self.sizes[self.sizes.len() - 1]
    }

    /// Batched inference: `x` holds `batch` rows of inputs; returns `batch` rows of outputs u.
    ///
    /// # Panics
    /// When `x` does not hold `batch` rows or `batch` exceeds the workspace capacity.
    pub fn forward_batch<'w>(
        &self,
        x: &[f32],
        batch: usize,
        ws: &'w mut BatchWorkspace,
    ) -> &'w [f32] {
        assert!(batch <= ws.capacity && x.len() == batch * self.n_in());
        let count = self.layers.len();
        for (l, layer) in self.layers.iter().enumerate() {
            let (before, after) = ws.acts.split_at_mut(l);
            let input: &[f32] = if l == 0 { x } else { &before[l - 1] };
            let out = &mut after[0][..batch * layer.n_out];
            for row in out.chunks_exact_mut(layer.n_out) {
                row.copy_from_slice(&layer.b);
            }
            // out (batch × n_out) += input (batch × n_in) · Wᵀ
            gemm(
                batch,
                layer.n_in,
                layer.n_out,
                Mat::new(input, layer.n_in, 1),
                Mat::new(&layer.w, 1, layer.n_in),
                1.0,
                out,
                layer.n_out,
            );
            if l + 1 == count {
                out.iter_mut().for_each(|z| *z = scaled_sigmoid(*z));
            } else {
                out.iter_mut().for_each(|z| *z = z.max(0.0));
            }
        }
        &ws.acts[count - 1][..batch * self.n_out()]
    }

    /// Loss and parameter gradients of one batch (inputs `x`, targets `target` in u space),
    /// left in `ws.gradients()`. Returns the loss.
    ///
    /// # Panics
    /// When the slices do not hold `batch` rows or the batch exceeds the workspace.
    pub fn gradients_batch(
        &self,
        x: &[f32],
        target: &[f32],
        batch: usize,
        ws: &mut BatchWorkspace,
    ) -> f32 {
        assert!(target.len() == batch * self.n_out() && batch > 0);
        self.forward_batch(x, batch, ws);
        let count = self.layers.len();
        let n_out = self.n_out();
        let inv = 1.0 / batch as f32;
        let mut loss = 0.0f64;
        {
            let u = &ws.acts[count - 1][..batch * n_out];
            for ((d, u), t) in ws.delta[..batch * n_out].iter_mut().zip(u).zip(target) {
                let e = u - t;
                loss += f64::from(e * e);
                *d = e * (1.0 - u * u) * inv;
            }
        }
        for l in (0..count).rev() {
            let layer = &self.layers[l];
            let input: &[f32] = if l == 0 { x } else { &ws.acts[l - 1] };
            let delta = &ws.delta[..batch * layer.n_out];
            let g = &mut ws.grads[l];
            // dW (n_out × n_in) = deltaᵀ · input
            gemm(
                layer.n_out,
                batch,
                layer.n_in,
                Mat::new(delta, 1, layer.n_out),
                Mat::new(input, layer.n_in, 1),
                0.0,
                &mut g.w,
                layer.n_in,
            );
            g.b.fill(0.0);
            for row in delta.chunks_exact(layer.n_out) {
                g.b.iter_mut().zip(row).for_each(|(b, d)| *b += d);
            }
            if l > 0 {
                let dx = &mut ws.delta_next[..batch * layer.n_in];
                // dX (batch × n_in) = delta · W
                gemm(
                    batch,
                    layer.n_out,
                    layer.n_in,
                    Mat::new(delta, layer.n_out, 1),
                    Mat::new(&layer.w, layer.n_in, 1),
                    0.0,
                    dx,
                    layer.n_in,
                );
                let act = &ws.acts[l - 1][..batch * layer.n_in];
                dx.iter_mut()
                    .zip(act)
                    .for_each(|(d, a)| *d = if *a > 0.0 { *d } else { 0.0 });
                std::mem::swap(&mut ws.delta, &mut ws.delta_next);
            }
        }
        (loss * f64::from(inv)) as f32
    }

    /// One Adam step on one batch. Returns the loss before the step.
    pub fn train_batch(
        &mut self,
        adam: &mut Adam,
        x: &[f32],
        target: &[f32],
        batch: usize,
        ws: &mut BatchWorkspace,
    ) -> f32 {
        let loss = self.gradients_batch(x, target, batch, ws);
        adam.apply(self, &ws.grads);
        loss
    }

    /// Inference on one sample into `out` (u space). Allocation-free.
    ///
    /// # Panics
    /// When `x` or `out` have the wrong length.
    pub fn forward_one(&self, x: &[f32], out: &mut [f32], ws: &mut OneWorkspace) {
        assert!(x.len() == self.n_in() && out.len() == self.n_out());
        #[cfg(target_arch = "x86_64")]
        {
            if wide_vectors() {
                // SAFETY: the CPU has the features these variants are compiled for.
                unsafe { forward_one_avx512(self, x, ws) };
                out.copy_from_slice(&ws.acts[self.layers.len() - 1]);
                return;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                // SAFETY: as above.
                unsafe { forward_one_avx2(self, x, ws) };
                out.copy_from_slice(&ws.acts[self.layers.len() - 1]);
                return;
            }
        }
        self.forward_one_impl(x, ws);
        out.copy_from_slice(&ws.acts[self.layers.len() - 1]);
    }

    /// One fused Adam step on one sample (forward, backward and update in one pass over
    /// each weight row). Gives the same result as [`Mlp::train_batch`] with batch 1, except
    /// that gradients and moments too small to matter are flushed to zero (they would
    /// become subnormal numbers, which are slow). Returns the loss before the step.
    /// Allocation-free.
    ///
    /// # Panics
    /// When `x` or `target` have the wrong length.
    pub fn train_one(
        &mut self,
        adam: &mut Adam,
        x: &[f32],
        target: &[f32],
        ws: &mut OneWorkspace,
    ) -> f32 {
        self.train_one_from(adam, x, target, ws, 0)
    }

    /// [`Mlp::train_one`] updating only the layers from index `first` (0 = all) to the
    /// output; the layers before it stay fixed and backpropagation stops there.
    ///
    /// # Panics
    /// When `x` or `target` have the wrong length.
    pub fn train_one_from(
        &mut self,
        adam: &mut Adam,
        x: &[f32],
        target: &[f32],
        ws: &mut OneWorkspace,
        first: usize,
    ) -> f32 {
        assert!(x.len() == self.n_in() && target.len() == self.n_out());
        let first = first.min(self.layers.len() - 1);
        let k = adam.advance();
        #[cfg(target_arch = "x86_64")]
        {
            if wide_vectors() {
                // SAFETY: the CPU has the features these variants are compiled for.
                return unsafe { train_one_avx512(self, &k, adam, x, target, ws, first) };
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                // SAFETY: as above.
                return unsafe { train_one_avx2(self, &k, adam, x, target, ws, first) };
            }
        }
        self.train_one_impl(&k, adam, x, target, ws, first)
    }

    #[inline(always)]
    fn forward_one_impl(&self, x: &[f32], ws: &mut OneWorkspace) {
        let count = self.layers.len();
        for (l, layer) in self.layers.iter().enumerate() {
            let (before, after) = ws.acts.split_at_mut(l);
            let input: &[f32] = if l == 0 { x } else { &before[l - 1] };
            let out = &mut after[0];
            for ((o, row), b) in out
                .iter_mut()
                .zip(layer.w.chunks_exact(layer.n_in))
                .zip(&layer.b)
            {
                let z = b + dot(row, input);
                *o = if l + 1 == count {
                    scaled_sigmoid(z)
                } else {
                    z.max(0.0)
                };
            }
        }
    }

    #[inline(always)]
    fn train_one_impl(
        &mut self,
        k: &StepScale,
        adam: &mut Adam,
        x: &[f32],
        target: &[f32],
        ws: &mut OneWorkspace,
        first: usize,
    ) -> f32 {
        self.forward_one_impl(x, ws);
        let count = self.layers.len();
        let n_out = self.n_out();
        let mut loss = 0.0;
        for ((d, u), t) in ws.delta[..n_out]
            .iter_mut()
            .zip(&ws.acts[count - 1])
            .zip(target)
        {
            let e = u - t;
            loss += e * e;
            *d = e * (1.0 - u * u);
        }
        for l in (first..count).rev() {
            let layer = &mut self.layers[l];
            let (m, v) = (&mut adam.m[l], &mut adam.v[l]);
            let touched = &mut adam.touched[l];
            let input: &[f32] = if l == 0 { x } else { &ws.acts[l - 1] };
            let n_in = layer.n_in;
            let delta = &ws.delta[..layer.n_out];
            let dx = &mut ws.delta_next[..n_in];
            dx.fill(0.0);
            let propagate = l > first;
            for (o, &d) in delta.iter().enumerate() {
                if d == 0.0 && !touched[o] {
                    // Zero moments and zero gradient: Adam's update is exactly zero.
                    continue;
                }
                touched[o] = true;
                let span = o * n_in..(o + 1) * n_in;
                let w = &mut layer.w[span.clone()];
                let mw = &mut m.w[span.clone()];
                let vw = &mut v.w[span];
                if propagate {
                    // dX uses the weights before this step's update.
                    for (acc, wi) in dx.iter_mut().zip(w.iter()) {
                        *acc += d * wi;
                    }
                }
                adam_update_flushed(k, w, input, d, mw, vw);
            }
            adam_update_flushed(k, &mut layer.b, delta, 1.0, &mut m.b, &mut v.b);
            if propagate {
                let act = &ws.acts[l - 1];
                dx.iter_mut()
                    .zip(act)
                    .for_each(|(d, a)| *d = if *a > 0.0 { *d } else { 0.0 });
                std::mem::swap(&mut ws.delta, &mut ws.delta_next);
            }
        }
        loss
    }
}

/// u = 2σ(z) − 1 = tanh(z / 2): the output squashing, in (−1, 1).
#[inline(always)]
pub fn scaled_sigmoid(z: f32) -> f32 {
    2.0 / (1.0 + (-z).exp()) - 1.0
}

#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    const LANES: usize = 16;
    let mut acc = [0.0f32; LANES];
    let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..LANES {
            acc[k] += x[k] * y[k];
        }
    }
    let mut s = 0.0;
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s + acc.iter().sum::<f32>()
}

#[cfg(target_arch = "x86_64")]
fn wide_vectors() -> bool {
    std::arch::is_x86_feature_detected!("avx512f")
        && std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("fma")
}

// The batch-1 kernels compiled for wider vector units; the bodies are the same
// `#[inline(always)]` code, so every variant computes the same thing.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn forward_one_avx512(mlp: &Mlp, x: &[f32], ws: &mut OneWorkspace) {
    mlp.forward_one_impl(x, ws)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn forward_one_avx2(mlp: &Mlp, x: &[f32], ws: &mut OneWorkspace) {
    mlp.forward_one_impl(x, ws)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn train_one_avx512(
    mlp: &mut Mlp,
    k: &StepScale,
    adam: &mut Adam,
    x: &[f32],
    target: &[f32],
    ws: &mut OneWorkspace,
    first: usize,
) -> f32 {
    mlp.train_one_impl(k, adam, x, target, ws, first)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn train_one_avx2(
    mlp: &mut Mlp,
    k: &StepScale,
    adam: &mut Adam,
    x: &[f32],
    target: &[f32],
    ws: &mut OneWorkspace,
    first: usize,
) -> f32 {
    mlp.train_one_impl(k, adam, x, target, ws, first)
}

/// A read-only matrix view: a slice with row and column strides.
struct Mat<'a> {
    data: &'a [f32],
    rs: usize,
    cs: usize,
}

impl<'a> Mat<'a> {
    fn new(data: &'a [f32], rs: usize, cs: usize) -> Self {
        Mat { data, rs, cs }
    }

    fn covers(&self, rows: usize, cols: usize) -> bool {
        rows == 0 || cols == 0 || (rows - 1) * self.rs + (cols - 1) * self.cs < self.data.len()
    }
}

/// C (m × n, row-major, row stride `rsc`) = A (m × k) · B (k × n) + beta · C.
///
/// # Panics
/// When a view is too short for its shape (an internal shape bug, never input).
#[allow(clippy::too_many_arguments)]
fn gemm(m: usize, k: usize, n: usize, a: Mat, b: Mat, beta: f32, c: &mut [f32], rsc: usize) {
    assert!(a.covers(m, k) && b.covers(k, n));
    assert!(m == 0 || n == 0 || (m - 1) * rsc + n <= c.len());
    if m == 0 || n == 0 {
        return;
    }
    // SAFETY: the asserts above keep every index of A, B and C inside its slice; C does not
    // alias A or B (it is a distinct &mut).
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.data.as_ptr(),
            a.rs as isize,
            a.cs as isize,
            b.data.as_ptr(),
            b.rs as isize,
            b.cs as isize,
            beta,
            c.as_mut_ptr(),
            rsc as isize,
            1,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn small() -> (Mlp, Vec<f32>, Vec<f32>, usize) {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mlp = Mlp::random(&[5, 17, 9, 3], &mut rng);
        let batch = 4;
        let x: Vec<f32> = (0..batch * 5).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let t: Vec<f32> = (0..batch * 3).map(|_| rng.gen_range(-0.9..0.9)).collect();
        (mlp, x, t, batch)
    }

    fn loss_of(mlp: &Mlp, x: &[f32], t: &[f32], batch: usize) -> f64 {
        let mut ws = BatchWorkspace::new(mlp, batch);
        let u = mlp.forward_batch(x, batch, &mut ws);
        u.iter()
            .zip(t)
            .map(|(u, t)| f64::from(u - t).powi(2))
            .sum::<f64>()
            / batch as f64
    }

    #[test]
    fn gradients_match_finite_differences() {
        let (mlp, x, t, batch) = small();
        let mut ws = BatchWorkspace::new(&mlp, batch);
        mlp.gradients_batch(&x, &t, batch, &mut ws);
        let grads = ws.gradients().to_vec();
        let h = 1e-3f32;
        let mut checked = 0;
        for (l, g) in grads.iter().enumerate() {
            let weights = (0..g.w.len()).step_by(7).map(|i| (false, i));
            let biases = (0..g.b.len()).map(|i| (true, i));
            for (is_bias, idx) in weights.chain(biases) {
                let mut plus = mlp.clone();
                let mut minus = mlp.clone();
                let (p, mi, analytic) = if is_bias {
                    (
                        &mut plus.layers[l].b[idx],
                        &mut minus.layers[l].b[idx],
                        g.b[idx],
                    )
                } else {
                    (
                        &mut plus.layers[l].w[idx],
                        &mut minus.layers[l].w[idx],
                        g.w[idx],
                    )
                };
                *p += h;
                *mi -= h;
                let numeric = (loss_of(&plus, &x, &t, batch) - loss_of(&minus, &x, &t, batch))
                    / (2.0 * f64::from(h));
                let err = (numeric - f64::from(analytic)).abs();
                assert!(
                    err <= 1e-3 + 2e-2 * numeric.abs(),
                    "layer {l} idx {idx} bias {is_bias}: analytic {analytic} numeric {numeric}"
                );
                checked += 1;
            }
        }
        assert!(checked > 40);
    }

    #[test]
    fn fused_single_step_equals_batched_step() {
        let (mlp, x, t, _) = small();
        let mut a = mlp.clone();
        let mut b = mlp.clone();
        let mut adam_a = Adam::new(&a, AdamSettings::with_lr(1e-2));
        let mut adam_b = Adam::new(&b, AdamSettings::with_lr(1e-2));
        let mut ws_a = BatchWorkspace::new(&a, 1);
        let mut ws_b = OneWorkspace::new(&b);
        for step in 0..3 {
            let (xs, ts) = (&x[step * 5..step * 5 + 5], &t[step * 3..step * 3 + 3]);
            let la = a.train_batch(&mut adam_a, xs, ts, 1, &mut ws_a);
            let lb = b.train_one(&mut adam_b, xs, ts, &mut ws_b);
            assert!((la - lb).abs() < 1e-5, "loss {la} vs {lb}");
        }
        for (la, lb) in a.layers.iter().zip(&b.layers) {
            for (wa, wb) in la.w.iter().zip(&lb.w).chain(la.b.iter().zip(&lb.b)) {
                assert!((wa - wb).abs() < 1e-5, "{wa} vs {wb}");
            }
        }
        assert_ne!(a, mlp, "the steps changed nothing");
    }

    #[test]
    fn batch1_moments_never_become_subnormal() {
        let (mut mlp, x, t, _) = small();
        let mut adam = Adam::new(&mlp, AdamSettings::with_lr(1e-3));
        let mut ws = OneWorkspace::new(&mlp);
        for _ in 0..20 {
            mlp.train_one(&mut adam, &x[..5], &t[..3], &mut ws);
        }
        // Zero inputs: the first layer's gradients are zero from now on and its first
        // moments decay by β1 per step, through the subnormal range after 700-900 steps.
        let zeros = [0.0f32; 5];
        let mut nonzero = 0usize;
        for step in 0..1000 {
            mlp.train_one(&mut adam, &zeros, &t[..3], &mut ws);
            let (m, v) = (&adam.m[0].w, &adam.v[0].w);
            assert!(
                m.iter().chain(v).all(|z| !z.is_subnormal()),
                "subnormal moment after {step} steps"
            );
            if step == 100 {
                nonzero = m.iter().filter(|z| **z != 0.0).count();
            }
        }
        assert!(nonzero > 20, "the moments were zero before the decay");
        assert!(mlp.layers.iter().all(|l| l.w.iter().all(|w| w.is_finite())));
    }

    #[test]
    fn single_and_batched_inference_agree() {
        let (mlp, x, _, batch) = small();
        let mut ws = BatchWorkspace::new(&mlp, batch);
        let u = mlp.forward_batch(&x, batch, &mut ws).to_vec();
        let mut one = OneWorkspace::new(&mlp);
        let mut out = [0.0f32; 3];
        for r in 0..batch {
            mlp.forward_one(&x[r * 5..r * 5 + 5], &mut out, &mut one);
            for j in 0..3 {
                assert!((out[j] - u[r * 3 + j]).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn training_reduces_the_loss() {
        let (mut mlp, x, t, batch) = small();
        let mut adam = Adam::new(&mlp, AdamSettings::with_lr(1e-2));
        let mut ws = BatchWorkspace::new(&mlp, batch);
        let first = mlp.train_batch(&mut adam, &x, &t, batch, &mut ws);
        let mut last = first;
        for _ in 0..300 {
            last = mlp.train_batch(&mut adam, &x, &t, batch, &mut ws);
        }
        assert!(last < first * 0.05, "loss {first} -> {last}");
    }
}
