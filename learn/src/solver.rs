//! One reach step: online iterative learning (Algorithm 2) on a per-target copy of the
//! pretrained model, forward simulation (mental rollouts through the forward model), the
//! paper's strategies, and lattice refinement.
//!
//! The daemon calls [`StepSolver::solve`] once per fine-loop iteration with the *measured*
//! Δp; every call starts from a fresh replica of the pretrained weights (model replication),
//! so the pretrained model never changes.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use hp_arm::{Arm, ForwardModel, JointLimits, Joints, KinematicForwardModel, Resolution, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::encoding::{INPUT_WIDTH, OUTPUT_WIDTH};
use crate::lattice::{Lattice, LatticeSettings};
use crate::mlp::{Adam, AdamSettings, Mlp, OneWorkspace};
use crate::model::InverseModel;
use crate::LearnError;

/// How a step is computed: the one type hpd and hp-learner share, with its wire code.
pub use hp_ipc::Strategy;

/// The knobs of online learning (Algorithm 2) and forward simulation. A knob missing from a
/// stored copy takes its default.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct OnlineSettings {
    /// Learning rate of online iterative learning (paper: 0.0001).
    pub lr: f32,
    /// Maximum number of iterations T per step, over all rounds (paper's T: 200).
    pub iterations: usize,
    /// Epochs E of training on each new embodied sample (paper: 10).
    pub epochs: usize,
    /// Index of the first layer online learning updates (0 = every layer, as the paper).
    /// Updating only the last layers (2 = the last three, 23 % of the weights) makes a step
    /// cheaper; measured at 0.01° it gives about the same success and compute time.
    pub first_trainable_layer: usize,
    /// Algorithm 2 iterations in one round of Strategies 1 and 2 before a forward
    /// simulation moves the mental state (the paper does not say; 5 measured best of
    /// 1, 2, 3, 5, 8 at 0.01°: fewer moves the state before learning has settled, more
    /// spends long on targets where the state is poor).
    pub round_iterations: usize,
    /// Mental steps of Strategy 2's initial forward simulation.
    pub initial_simulation_steps: usize,
    /// A forward simulation of Strategies 1 and 2 moves the mental state only to a point at
    /// most this many times farther from the target than the state it leaves (infinite =
    /// always). Without a bound the mental state can run away along the self-motion
    /// manifold (measured: hundreds of mm from the target after a few dozen rounds at
    /// 0.01°, the network saturated) and the rest of the budget is lost; with 1 (descent
    /// only) it stalls where no proposal is better and success drops. 3 measured best of
    /// 1, 1.5, 3, 10 and ∞ at 0.01° (parallel: 100 % success, worst 0.029 mm, against
    /// 99.0 % and 0.044 mm unbounded).
    pub simulation_max_growth: f64,
    /// Iterations (Algorithm 2 iterations and forward-simulation steps) a branch keeps
    /// running after its first candidate below the threshold, keeping the candidate with
    /// the lowest forward-model-predicted residual. 0 is the paper's early return. The
    /// first candidate below the threshold is any point under it, so with an early return
    /// the mean error sits just under the threshold (2.0 mm of 2.91 at 1°); the search
    /// goes on in the "virtual brain" only, so it costs compute time and no motion.
    /// 20 measured (parallel, 200 targets, seed 1): mean 2.00 → 1.55 mm at 1°,
    /// 0.021 → 0.017 mm at 0.01° (12: 1.66 mm and 0.018 mm).
    pub polish_iterations: usize,
    /// The polish ends early once the best predicted residual is at most this fraction
    /// of the threshold: a candidate that good is not worth more compute. 0.6 measured
    /// (1°, 0.01°, seed 1): mean 1.55 mm and 0.0173 mm with 17 and 41 iterations per
    /// target, against 1.52 mm and 0.0171 mm with 21 and 45 iterations for 0.5.
    pub polish_goal_fraction: f64,
    /// The lattice search of [`Strategy::ParallelLattice`].
    pub lattice: LatticeSettings,
    /// Limits every proposed configuration must respect.
    pub limits: JointLimits,
}

impl Default for OnlineSettings {
    fn default() -> Self {
        OnlineSettings {
            lr: 0.0001,
            iterations: 200,
            epochs: 10,
            first_trainable_layer: 0,
            round_iterations: 5,
            initial_simulation_steps: 3,
            simulation_max_growth: 3.0,
            polish_iterations: 20,
            polish_goal_fraction: 0.6,
            lattice: LatticeSettings::default(),
            limits: JointLimits::hardware(),
        }
    }
}

/// The answer to one step request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    /// The move to command (rad); `q + dq` is on the grid, so it is exactly what will run.
    pub dq: Joints,
    /// ‖Δp_target − FM(q, dq)‖ with the model kinematics (m).
    pub predicted_residual_m: f64,
    /// The strategy whose candidate was returned (for parallel: the winning branch).
    pub strategy_used: Strategy,
    /// Iterations spent (Algorithm 2 iterations and forward-simulation steps).
    pub iterations: usize,
    /// Wall time of the call.
    pub compute_time: Duration,
    /// Whether the predicted residual is below the threshold.
    pub met_threshold: bool,
    /// The predicted residual of the first candidate below the threshold (for parallel:
    /// of the branch that met it first), the answer without the polish; `None` when the
    /// threshold was not met.
    pub first_met_residual_m: Option<f64>,
}

/// A per-target copy of the pretrained network with its optimiser and buffers.
struct Replica {
    mlp: Mlp,
    adam: Adam,
    ws: OneWorkspace,
}

/// Computes reach steps. `Send + Sync`; share it behind an `Arc` and call
/// [`StepSolver::solve`] from any thread.
pub struct StepSolver {
    model: Arc<InverseModel>,
    arm: Arm,
    settings: OnlineSettings,
    pool: Mutex<Vec<Replica>>,
}

impl std::fmt::Debug for StepSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StepSolver")
            .field("settings", &self.settings)
            .finish_non_exhaustive()
    }
}

/// Best candidate of one reach and its bookkeeping.
struct Reach<'a> {
    fm: KinematicForwardModel,
    limits: &'a JointLimits,
    target: Vector3<f64>,
    threshold: f64,
    best_q: Joints,
    best_residual: f64,
    iterations: usize,
    max_iterations: usize,
    polish_iterations: usize,
    polish_goal: f64,
    /// Iteration count, residual and time of the first candidate below the threshold.
    first_met: Option<(usize, f64, Instant)>,
    deadline: Instant,
    stop: &'a AtomicBool,
    cancel: &'a AtomicBool,
}

impl Reach<'_> {
    /// Scores the grid point the controller would execute for s + dq; returns it and its
    /// residual.
    fn consider(&mut self, s: &Joints, dq: &Joints) -> (Joints, f64) {
        let q = self.fm.executed(s, dq);
        let r = (self.target - self.fm.arm().tip_position(&q)).norm();
        if r < self.best_residual && self.limits.contains(&q) {
            self.best_residual = r;
            self.best_q = q;
            if self.first_met.is_none() && r < self.threshold {
                self.first_met = Some((self.iterations, r, Instant::now()));
                // The first to meet the threshold cancels the other branch (it polishes alone).
                self.stop.store(true, Ordering::Relaxed);
            }
        }
        (q, r)
    }

    /// Whether the threshold is met and the polish after it is over.
    fn polished(&self) -> bool {
        match self.first_met {
            Some((at, _, _)) => {
                self.best_residual <= self.polish_goal
                    || self.iterations >= at.saturating_add(self.polish_iterations)
            }
            None => false,
        }
    }

    fn done(&self) -> bool {
        self.polished()
            || self.iterations >= self.max_iterations
            // A stop from the other branch, once it met the threshold; this one, had it met
            // the threshold too, polishes on.
            || (self.first_met.is_none() && self.stop.load(Ordering::Relaxed))
            || self.cancel.load(Ordering::Relaxed)
            || Instant::now() >= self.deadline
    }
}

/// The answer of one strategy.
struct Found {
    q: Joints,
    residual: f64,
    strategy: Strategy,
    iterations: usize,
    /// Residual and time of the first candidate below the threshold.
    first_met: Option<(f64, Instant)>,
}

impl Found {
    fn of(reach: &Reach, strategy: Strategy) -> Self {
        Found {
            q: reach.best_q,
            residual: reach.best_residual,
            strategy,
            iterations: reach.iterations,
            first_met: reach.first_met.map(|(_, r, t)| (r, t)),
        }
    }
}

impl StepSolver {
    /// A solver using `model` (kept unchanged), whose forward model is `arm`'s kinematics.
    ///
    /// # Errors
    /// [`LearnError::Mismatch`] when the model was trained for other kinematics.
    pub fn new(
        model: Arc<InverseModel>,
        arm: Arm,
        settings: OnlineSettings,
    ) -> Result<Self, LearnError> {
        model.check_kinematics(&arm)?;
        Ok(StepSolver {
            model,
            arm,
            settings,
            pool: Mutex::new(Vec::new()),
        })
    }

    /// The settings.
    pub fn settings(&self) -> &OnlineSettings {
        &self.settings
    }

    /// The pretrained model.
    pub fn model(&self) -> &InverseModel {
        &self.model
    }

    fn take_replica(&self) -> Replica {
        let reused = self.pool.lock().ok().and_then(|mut p| p.pop());
        match reused {
            Some(mut r) => {
                r.mlp.copy_from(self.model.mlp());
                r.adam.reset();
                r.adam.settings = AdamSettings::with_lr(self.settings.lr);
                r
            }
            None => {
                let mlp = self.model.mlp().clone();
                let adam = Adam::new(&mlp, AdamSettings::with_lr(self.settings.lr));
                let ws = OneWorkspace::new(&mlp);
                Replica { mlp, adam, ws }
            }
        }
    }

    fn give_back(&self, r: Replica) {
        if let Ok(mut p) = self.pool.lock() {
            if p.len() < 8 {
                p.push(r);
            }
        }
    }

    /// Computes the move from `q` towards the relative target `dp_target` (target − tip,
    /// base frame, m) on `resolution`'s grid.
    ///
    /// Returns once the predicted residual is below `threshold_m` and the polish
    /// ([`OnlineSettings::polish_iterations`]) is over, or with the best move found when the
    /// iteration budget or `time_budget` is spent or `cancel` is set.
    /// Any finite q (also off the grid or outside the working range) and any finite Δp,
    /// zero included, are accepted; `dq = 0` is always a candidate.
    ///
    /// # Errors
    /// [`LearnError::NotFinite`] for NaN or infinite inputs, [`LearnError::Invalid`] for a
    /// negative threshold.
    #[allow(clippy::too_many_arguments)]
    pub fn solve(
        &self,
        q: &Joints,
        dp_target: &Vector3<f64>,
        resolution: Resolution,
        threshold_m: f64,
        strategy: Strategy,
        time_budget: Duration,
        cancel: &AtomicBool,
    ) -> Result<StepOutcome, LearnError> {
        self.solve_within(
            q,
            dp_target,
            resolution,
            threshold_m,
            strategy,
            time_budget,
            &self.settings.limits,
            cancel,
        )
    }

    /// [`StepSolver::solve`] with every candidate inside `limits` instead of the settings'
    /// limits: the joint box hpd's safety gate lets through from `q` (working ranges and
    /// the largest move per joint), so that the move returned is the move executed.
    #[allow(clippy::too_many_arguments)]
    pub fn solve_within(
        &self,
        q: &Joints,
        dp_target: &Vector3<f64>,
        resolution: Resolution,
        threshold_m: f64,
        strategy: Strategy,
        time_budget: Duration,
        limits: &JointLimits,
        cancel: &AtomicBool,
    ) -> Result<StepOutcome, LearnError> {
        let started = Instant::now();
        for v in q {
            if !v.is_finite() {
                return Err(LearnError::NotFinite {
                    what: "joint position",
                    value: *v,
                });
            }
        }
        for v in dp_target.iter() {
            if !v.is_finite() {
                return Err(LearnError::NotFinite {
                    what: "relative position",
                    value: *v,
                });
            }
        }
        if !threshold_m.is_finite() || threshold_m < 0.0 {
            return Err(LearnError::Invalid {
                what: "threshold (m)",
                value: threshold_m.to_string(),
                rule: "must be finite and non-negative",
            });
        }
        let deadline = started
            .checked_add(time_budget)
            .unwrap_or(started + Duration::from_secs(3600));
        let fm = KinematicForwardModel::new(self.arm, resolution);
        let target = self.arm.tip_position(q) + dp_target;
        let stop = AtomicBool::new(false);
        let new_reach = |stop| {
            let mut r = Reach {
                fm,
                limits,
                target,
                threshold: threshold_m,
                best_q: fm.executed(q, &[0.0; 6]),
                best_residual: f64::INFINITY,
                iterations: 0,
                max_iterations: self.settings.iterations,
                // The lattice search supersedes the polish, and starts worse from a
                // polished candidate (1°, seed 1: mean 0.53 mm against 0.45 mm).
                polish_iterations: if strategy == Strategy::ParallelLattice {
                    0
                } else {
                    self.settings.polish_iterations
                },
                polish_goal: threshold_m * self.settings.polish_goal_fraction,
                first_met: None,
                deadline,
                stop,
                cancel,
            };
            r.consider(q, &[0.0; 6]);
            r
        };
        let found = match strategy {
            Strategy::Parallel | Strategy::ParallelLattice => {
                let mut found = self.parallel(q, &new_reach, &stop);
                if strategy == Strategy::ParallelLattice {
                    let lattice = Lattice {
                        arm: &self.arm,
                        resolution,
                        limits,
                        target,
                    };
                    let mut rng = ChaCha8Rng::seed_from_u64(0x01a7_71ce);
                    let goal = threshold_m * self.settings.lattice.goal_fraction;
                    let refined = lattice.refine(
                        &found.q,
                        &self.settings.lattice,
                        goal,
                        deadline,
                        cancel,
                        &mut rng,
                    );
                    found.iterations += 1;
                    if refined.residual_m < found.residual {
                        found.q = refined.q;
                        found.residual = refined.residual_m;
                        found.strategy = Strategy::ParallelLattice;
                    }
                    // The grid around the arm's own pose: a short move predicts better
                    // than a long one through the null space with the same residual.
                    let here = fm.executed(q, &[0.0; 6]);
                    let near = lattice.refine(
                        &here,
                        &self.settings.lattice,
                        goal,
                        deadline,
                        cancel,
                        &mut rng,
                    );
                    let cost = |c: &Joints| {
                        let travel: f64 = (0..6).map(|i| (c[i] - q[i]).abs()).sum();
                        self.settings.lattice.move_cost_m_per_rad * travel
                    };
                    if near.residual_m + cost(&near.q) < found.residual + cost(&found.q) {
                        found.q = near.q;
                        found.residual = near.residual_m;
                        found.strategy = Strategy::ParallelLattice;
                    }
                }
                found
            }
            single => {
                let mut reach = new_reach(&stop);
                let mut rep = self.take_replica();
                self.run(single, q, &mut reach, &mut rep);
                self.give_back(rep);
                Found::of(&reach, single)
            }
        };
        let dq: Joints = std::array::from_fn(|i| found.q[i] - q[i]);
        Ok(StepOutcome {
            dq,
            predicted_residual_m: found.residual,
            strategy_used: found.strategy,
            iterations: found.iterations,
            compute_time: started.elapsed(),
            met_threshold: found.residual < threshold_m,
            first_met_residual_m: found.first_met.map(|(r, _)| r),
        })
    }

    /// Strategies 1 and 2 on two threads with their own replicas. The first branch to meet
    /// the threshold stops the other (through `stop`, see [`Reach::consider`]) and polishes;
    /// the candidate with the lowest predicted residual of both is kept.
    fn parallel<'a, F>(&self, q: &Joints, new_reach: &F, stop: &'a AtomicBool) -> Found
    where
        F: Fn(&'a AtomicBool) -> Reach<'a> + Sync,
    {
        let branch = |s: Strategy| {
            let mut reach = new_reach(stop);
            let mut rep = self.take_replica();
            self.run(s, q, &mut reach, &mut rep);
            self.give_back(rep);
            Found::of(&reach, s)
        };
        let (a, b) = std::thread::scope(|sc| {
            let other = sc.spawn(|| branch(Strategy::Strategy2));
            let a = branch(Strategy::Strategy1);
            let b = other.join();
            (a, b)
        });
        // A panicking branch is a bug; the other branch's answer still stands.
        let Ok(b) = b else { return a };
        let iterations = a.iterations + b.iterations;
        // The earliest candidate below the threshold of either branch.
        let first_met = match (a.first_met, b.first_met) {
            (Some(x), Some(y)) => Some(if x.1 <= y.1 { x } else { y }),
            (x, y) => x.or(y),
        };
        let mut pick = if a.residual <= b.residual { a } else { b };
        pick.iterations = iterations;
        pick.first_met = first_met;
        pick
    }

    fn run(&self, strategy: Strategy, q: &Joints, reach: &mut Reach, rep: &mut Replica) {
        let mut state = *q;
        match strategy {
            Strategy::BaselineNoUpdate => {
                while !reach.done() {
                    if !self.simulate(&mut state, reach, rep, f64::INFINITY) {
                        break;
                    }
                }
            }
            Strategy::Basic => {
                self.online(&state, reach, rep, usize::MAX);
            }
            Strategy::Strategy1 | Strategy::Strategy2 => {
                let growth = self.settings.simulation_max_growth;
                if strategy == Strategy::Strategy2 {
                    for _ in 0..self.settings.initial_simulation_steps {
                        if reach.done() || !self.simulate(&mut state, reach, rep, growth) {
                            break;
                        }
                    }
                }
                while !reach.done() {
                    self.online(&state, reach, rep, self.settings.round_iterations.max(1));
                    if reach.done() {
                        break;
                    }
                    self.simulate(&mut state, reach, rep, growth);
                }
            }
            Strategy::Parallel | Strategy::ParallelLattice => {}
        }
    }

    fn encode(&self, s: &Joints, dp: &Vector3<f64>, x: &mut [f32; INPUT_WIDTH]) {
        self.model.normalisation().encode_input(s, dp, x);
    }

    fn infer(&self, rep: &mut Replica, s: &Joints, dp: &Vector3<f64>) -> Joints {
        let mut x = [0.0f32; INPUT_WIDTH];
        let mut u = [0.0f32; OUTPUT_WIDTH];
        self.encode(s, dp, &mut x);
        rep.mlp.forward_one(&x, &mut u, &mut rep.ws);
        self.model.normalisation().decode_output(&u)
    }

    /// One forward-simulation step: IM proposes a move from the mental state, the FM says
    /// where it lands, and the mental state moves there unless that is more than
    /// `max_growth` times farther from the target. Returns false when the state did not move.
    fn simulate(
        &self,
        state: &mut Joints,
        reach: &mut Reach,
        rep: &mut Replica,
        max_growth: f64,
    ) -> bool {
        let remaining = reach.target - reach.fm.arm().tip_position(state);
        let dq = self.infer(rep, state, &remaining);
        let (next, r) = reach.consider(state, &dq);
        reach.iterations += 1;
        if !reach.limits.contains(&next) || r > max_growth * remaining.norm() {
            return false;
        }
        let moved = next.iter().zip(state.iter()).any(|(a, b)| a != b);
        *state = next;
        moved
    }

    /// Algorithm 2 at mental state `s` for at most `rounds` iterations. The parameters go on
    /// from the last iteration, not the paper's θ_best: restoring θ_best (the parameters of
    /// the round's best candidate) measured worse at 0.01° (98.0 % against 99.0 % success).
    fn online(&self, s: &Joints, reach: &mut Reach, rep: &mut Replica, rounds: usize) {
        let remaining = reach.target - reach.fm.arm().tip_position(s);
        let norm = *self.model.normalisation();
        let mut dq = self.infer(rep, s, &remaining);
        let mut x = [0.0f32; INPUT_WIDTH];
        let mut t = [0.0f32; OUTPUT_WIDTH];
        let mut u = [0.0f32; OUTPUT_WIDTH];
        for _ in 0..rounds {
            if reach.done() {
                break;
            }
            // The embodied sample: where dq really goes from s.
            let reached = reach.fm.relative_motion(s, &dq);
            norm.encode_input(s, &reached, &mut x);
            norm.encode_target(&dq, &mut t);
            for _ in 0..self.settings.epochs {
                rep.mlp.train_one_from(
                    &mut rep.adam,
                    &x,
                    &t,
                    &mut rep.ws,
                    self.settings.first_trainable_layer,
                );
            }
            norm.encode_input(s, &remaining, &mut x);
            rep.mlp.forward_one(&x, &mut u, &mut rep.ws);
            dq = norm.decode_output(&u);
            reach.consider(s, &dq);
            reach.iterations += 1;
        }
    }
}
