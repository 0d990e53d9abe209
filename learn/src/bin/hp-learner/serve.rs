//! `hp-learner serve`: answers hpd's `reach/step` requests over iceoryx2.
//!
//! Loads the pretrained model once; every request runs the solver on a per-target copy of
//! it (the pretrained model never changes), on the thread that serves and the solver's
//! own strategy threads. Requests hpd abandoned (dropped, timed out, or hpd died)
//! are cancelled and dropped; every answer or drop is published as telemetry.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Args;
use hp_arm::{Arm, Isometry3, JointLimits, Resolution, Tool, Vector3};
use hp_ipc::{CancelFlag, Domain, StepRequest, StepResponse, StepServer, StepStatus, Wait};
use hp_learn::model::InverseModel;
use hp_learn::solver::{OnlineSettings, StepSolver, Strategy};

/// Options of `hp-learner serve`.
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// The pretrained model (safetensors, from `hp-learner pretrain`).
    #[arg(long)]
    model: PathBuf,
    /// iceoryx2 service prefix shared with hpd.
    #[arg(long, default_value = Domain::DEFAULT_PREFIX)]
    ipc_prefix: String,
    /// iceoryx2 root directory shared with hpd (default: iceoryx2's own).
    #[arg(long)]
    ipc_root: Option<PathBuf>,
    /// Poll for requests instead of sleeping on hpd's event: a step's round trip in tens of
    /// microseconds instead of hundreds, for one CPU kept busy all the time.
    #[arg(long)]
    busy_poll: bool,
}

/// What `serve` needs from a solver: one step per request. The learn crate's
/// [`StepSolver`] is the implementation; the trait keeps the IPC side independent of it.
pub trait StepCompute: Send + Sync + 'static {
    /// The response to a validated request; `cancel` is set when hpd abandoned it.
    fn compute(&self, request: &StepRequest, cancel: &CancelFlag) -> StepResponse;
}

/// [`StepSolver`] behind [`StepCompute`].
struct SolverCompute {
    solver: StepSolver,
}

impl StepCompute for SolverCompute {
    fn compute(&self, r: &StepRequest, cancel: &CancelFlag) -> StepResponse {
        let failed = |why: String| {
            tracing::warn!(
                reach = r.reach_id,
                iteration = r.iteration,
                "step failed: {why}"
            );
            StepResponse::no_motion(r, StepStatus::Failed)
        };
        let Some(strategy) = Strategy::from_code(r.strategy) else {
            return failed(format!("unknown strategy code {}", r.strategy));
        };
        let resolution = match Resolution::from_rad(r.resolution_rad) {
            Ok(res) => res,
            Err(e) => return failed(e.to_string()),
        };
        let dp = Vector3::new(r.dp[0], r.dp[1], r.dp[2]);
        // Candidates hpd's gate lets through as they are: inside the working ranges and
        // within one gated move of the arm. A move the gate cut would not go where the
        // solver predicted.
        let working = JointLimits::working_range();
        let limits = working
            .within_step_of(&r.q, r.max_step_rad)
            .unwrap_or(working);
        let outcome = self.solver.solve_within(
            &r.q,
            &dp,
            resolution,
            r.threshold_m,
            strategy,
            Duration::from_secs_f64(r.time_budget_s),
            &limits,
            cancel.as_atomic(),
        );
        match outcome {
            Ok(o) => StepResponse {
                reach_id: r.reach_id,
                iteration: r.iteration,
                status: if o.met_threshold {
                    StepStatus::Converged.code()
                } else {
                    StepStatus::BestEffort.code()
                },
                dq: o.dq,
                predicted_residual_m: o.predicted_residual_m,
                strategy_used: o.strategy_used.code(),
                solver_iterations: u32::try_from(o.iterations).unwrap_or(u32::MAX),
                compute_s: o.compute_time.as_secs_f64(),
            },
            Err(e) => failed(e.to_string()),
        }
    }
}

/// Runs the server until SIGTERM or SIGINT.
pub fn run(args: ServeArgs) -> Result<()> {
    let stop = hp_ipc::install_termination_handler().context("install signal handlers")?;
    let model = InverseModel::load(&args.model)
        .with_context(|| format!("load model {}", args.model.display()))?;
    let info = model.info();
    let t = info.tool_tip_m;
    let tool = Tool {
        flange_to_tip: Isometry3::translation(t[0], t[1], t[2]),
    };
    let arm = Arm::new(info.dh, tool);
    let solver = StepSolver::new(Arc::new(model), arm, OnlineSettings::default())
        .context("build the step solver")?;
    let domain = match &args.ipc_root {
        Some(root) => Domain::isolated(&args.ipc_prefix, root),
        None => Domain::new(&args.ipc_prefix),
    }
    .context("iceoryx2 domain")?;
    let wait = if args.busy_poll {
        Wait::BusyPoll
    } else {
        Wait::Events
    };
    let server = StepServer::new(&domain)
        .context("open reach/step")?
        .with_wait(wait);
    tracing::info!(prefix = %args.ipc_prefix, model = %args.model.display(), busy_poll = args.busy_poll, "serving reach/step");
    // One line on stdout when ready, for scripts and tests.
    println!("{{\"serving\":true,\"prefix\":{:?}}}", args.ipc_prefix);
    // And to systemd (Type=notify): hpd is ordered after a learner that serves, not one
    // that is still loading its model. A no-op outside systemd.
    let _ = sd_notify::notify(
        false,
        &[
            sd_notify::NotifyState::Ready,
            sd_notify::NotifyState::Status("serving reach/step"),
        ],
    );
    let compute = SolverCompute { solver };
    let stats = server
        .run(
            move |r: &StepRequest, c: &CancelFlag| compute.compute(r, c),
            stop,
        )
        .context("serve reach/step")?;
    tracing::info!(
        served = stats.served,
        dropped = stats.dropped,
        rejected = stats.rejected,
        "stopped"
    );
    Ok(())
}
