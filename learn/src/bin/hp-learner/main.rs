//! `hp-learner`: pretrains the inverse model, benchmarks it against the paper's tables, and
//! serves reach steps to `hpd`.

mod serve;

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use hp_arm::{Arm, KinematicForwardModel, Resolution};
use hp_learn::bench;
use hp_learn::model::InverseModel;
use hp_learn::pretrain::{self, DrlSettings, EmsslSettings, Progress};
use hp_learn::solver::{OnlineSettings, StepSolver, Strategy};
use indicatif::{ProgressBar, ProgressStyle};

#[derive(Parser)]
#[command(
    name = "hp-learner",
    version,
    about = "hpreach's inverse model: pretraining, benchmarks, reach steps"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Pretrain the inverse model with EMSSL (Algorithm 1) and write it atomically.
    Pretrain(PretrainArgs),
    /// Benchmarks that reproduce the paper's tables.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Serve reach steps to hpd over iceoryx2 (reach/step), until SIGTERM.
    Serve(serve::ServeArgs),
}

#[derive(Args)]
struct PretrainArgs {
    /// Size of the unlabelled training set.
    #[arg(long)]
    samples: Option<usize>,
    /// Iterations T of sampling + training.
    #[arg(long)]
    iterations: Option<usize>,
    /// Epochs E per iteration.
    #[arg(long)]
    epochs: Option<usize>,
    /// Seed of data and weights.
    #[arg(long)]
    seed: Option<u64>,
    /// Final learning rate of the cosine decay.
    #[arg(long)]
    lr_final: Option<f32>,
    /// Initial learning rate.
    #[arg(long)]
    lr: Option<f32>,
    /// Training batch size.
    #[arg(long)]
    batch: Option<usize>,
    /// Samples relabelled per iteration.
    #[arg(long)]
    relabel: Option<usize>,
    /// Initial exploration noise (rad).
    #[arg(long)]
    noise: Option<f64>,
    /// Noise decay per iteration (rad).
    #[arg(long)]
    noise_decay: Option<f64>,
    /// Output model file (safetensors).
    #[arg(long)]
    out: PathBuf,
    /// Held-out samples to measure the result on (0 = skip).
    #[arg(long, default_value_t = 40_000)]
    heldout: usize,
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Table IV: DRL and EMSSL precision on 40,000 held-out samples.
    Pretrain(BenchPretrainArgs),
    /// Tables V-VII: every strategy on random targets one ±10° step away.
    Strategies(BenchStrategiesArgs),
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ThresholdKind {
    /// The minimum displacement: resolution × lever (Tables V and VII).
    Full,
    /// Half of it (Table VI).
    Half,
}

#[derive(Args)]
struct BenchStrategiesArgs {
    /// Joint resolution (degrees).
    #[arg(long)]
    resolution: f64,
    /// Number of targets.
    #[arg(long, default_value_t = 200)]
    targets: usize,
    /// Seed of the targets.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Success threshold.
    #[arg(long, value_enum, default_value_t = ThresholdKind::Full)]
    threshold: ThresholdKind,
    /// Model file.
    #[arg(long, default_value = DEFAULT_MODEL)]
    model: PathBuf,
    /// Only these strategies (comma-separated names); default all.
    #[arg(long, value_delimiter = ',')]
    strategies: Vec<String>,
    /// First layer online learning updates (0 = all, as the paper).
    #[arg(long)]
    first_trainable_layer: Option<usize>,
    /// Online learning rate.
    #[arg(long)]
    online_lr: Option<f32>,
    /// Epochs E of online training per embodied sample.
    #[arg(long)]
    online_epochs: Option<usize>,
    /// Algorithm 2 iterations per round before a forward simulation.
    #[arg(long)]
    round_iterations: Option<usize>,
    /// Iterations a branch keeps searching after its first candidate below the threshold
    /// (0 = return at once, as the paper).
    #[arg(long)]
    polish_iterations: Option<usize>,
    /// The polish ends once the residual is at most this fraction of the threshold.
    #[arg(long)]
    polish_goal_fraction: Option<f64>,
    /// A forward simulation moves the mental state at most this many times farther from
    /// the target (inf = always).
    #[arg(long)]
    simulation_max_growth: Option<f64>,
    /// Walk points of the lattice search of parallel+lattice.
    #[arg(long)]
    lattice_seeds: Option<usize>,
    /// Time budget per target (ms).
    #[arg(long, default_value_t = 2000)]
    time_budget_ms: u64,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct BenchPretrainArgs {
    /// Measure this EMSSL model instead of training one.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
    /// Seed of the data.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// The shipped model, found from the source tree this binary was built from.
const DEFAULT_MODEL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/models/ur3_needle.safetensors");

fn progress_bar(total: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(total);
    let style = ProgressStyle::with_template(
        "{msg} [{elapsed_precise}] {wide_bar} {pos}/{len} batches, ETA {eta}",
    )
    .unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style);
    bar.set_message(what.to_string());
    bar.enable_steady_tick(Duration::from_millis(500));
    bar
}

fn on_progress(bar: &ProgressBar) -> impl FnMut(Progress) + '_ {
    move |p: Progress| {
        if p.done.checked_rem(16) == Some(0) || p.done == p.total {
            bar.set_length(p.total);
            bar.set_position(p.done);
            bar.set_message(format!("iteration {} loss {:.2e}", p.iteration, p.loss));
        }
    }
}

fn pretrain_cmd(args: PretrainArgs) -> Result<()> {
    let mut s = EmsslSettings::default();
    if let Some(v) = args.samples {
        s.samples = v;
    }
    if let Some(v) = args.iterations {
        s.iterations = v;
    }
    if let Some(v) = args.epochs {
        s.epochs = v;
    }
    if let Some(v) = args.seed {
        s.seed = v;
    }
    if let Some(v) = args.lr_final {
        s.lr_final = v;
    }
    if let Some(v) = args.lr {
        s.lr = v;
    }
    if let Some(v) = args.batch {
        s.training_batch = v;
    }
    if let Some(v) = args.relabel {
        s.relabel_per_iteration = v;
    }
    if let Some(v) = args.noise {
        s.noise_std_rad = v;
    }
    if let Some(v) = args.noise_decay {
        s.noise_decay = v;
    }
    s.validate().context("pretraining settings")?;
    let arm = Arm::default();
    let bar = progress_bar(1, "EMSSL");
    let mut model = pretrain::pretrain_emssl(&arm, &s, on_progress(&bar))?;
    bar.finish_and_clear();
    eprintln!("trained in {:.1} s", model.info().train_s);
    if args.heldout > 0 {
        let fm = KinematicForwardModel::new(arm, Resolution::from_deg(s.resolution_deg)?);
        let test = pretrain::paper_samples(&fm, args.heldout, s.seed, pretrain::HELDOUT_STREAM);
        let st = pretrain::evaluate(&model, &fm, &test, s.threads);
        eprintln!(
            "held-out precision ({} samples): mean {:.3} mm, median {:.3} mm, worst {:.3} mm",
            st.count, st.mean_mm, st.median_mm, st.worst_mm
        );
        model.info_mut().heldout_mean_mm = Some(st.mean_mm);
    }
    model
        .save(&args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    eprintln!("wrote {}", args.out.display());
    Ok(())
}

fn bench_pretrain(args: BenchPretrainArgs) -> Result<()> {
    let arm = Arm::default();
    let emssl = EmsslSettings {
        seed: args.seed,
        ..EmsslSettings::default()
    };
    let fm = KinematicForwardModel::new(arm, Resolution::from_deg(emssl.resolution_deg)?);
    let test = pretrain::paper_samples(&fm, 40_000, args.seed, pretrain::HELDOUT_STREAM);
    let mut rows = Vec::new();
    let drl_settings = DrlSettings {
        seed: args.seed,
        ..DrlSettings::default()
    };
    let bar = progress_bar(1, "DRL");
    let drl = pretrain::pretrain_drl(&arm, &drl_settings, on_progress(&bar))?;
    bar.finish_and_clear();
    rows.push((
        "DRL",
        pretrain::evaluate(&drl, &fm, &test, emssl.threads),
        drl.info().train_s,
    ));
    let model = match &args.model {
        Some(path) => {
            InverseModel::load(path).with_context(|| format!("loading {}", path.display()))?
        }
        None => {
            let bar = progress_bar(1, "EMSSL");
            let m = pretrain::pretrain_emssl(&arm, &emssl, on_progress(&bar))?;
            bar.finish_and_clear();
            m
        }
    };
    rows.push((
        "EMSSL",
        pretrain::evaluate(&model, &fm, &test, emssl.threads),
        model.info().train_s,
    ));
    if args.json {
        let rows: Vec<_> = rows
            .iter()
            .map(|(m, s, t)| {
                serde_json::json!({"method": m, "mean_mm": s.mean_mm, "median_mm": s.median_mm,
                    "worst_mm": s.worst_mm, "train_s": t})
            })
            .collect();
        println!("{}", serde_json::json!({ "rows": rows }));
    } else {
        println!(
            "Table IV: precision on {} held-out samples at 0.01°",
            test.len()
        );
        println!(
            "{:<8} {:>9} {:>10} {:>9} {:>9}",
            "method", "mean_mm", "median_mm", "worst_mm", "train_s"
        );
        for (m, s, t) in &rows {
            println!(
                "{:<8} {:>9.3} {:>10.3} {:>9.3} {:>9.1}",
                m, s.mean_mm, s.median_mm, s.worst_mm, t
            );
        }
    }
    Ok(())
}

fn bench_strategies(args: BenchStrategiesArgs) -> Result<()> {
    let resolution = Resolution::from_deg(args.resolution).context("--resolution")?;
    let arm = Arm::default();
    let model = InverseModel::load(&args.model)
        .with_context(|| format!("loading {}", args.model.display()))?;
    let mut online = OnlineSettings::default();
    if let Some(v) = args.first_trainable_layer {
        online.first_trainable_layer = v;
    }
    if let Some(v) = args.online_lr {
        online.lr = v;
    }
    if let Some(v) = args.online_epochs {
        online.epochs = v;
    }
    if let Some(v) = args.round_iterations {
        online.round_iterations = v;
    }
    if let Some(v) = args.simulation_max_growth {
        online.simulation_max_growth = v;
    }
    if let Some(v) = args.lattice_seeds {
        online.lattice.seeds = v;
    }
    if let Some(v) = args.polish_iterations {
        online.polish_iterations = v;
    }
    if let Some(v) = args.polish_goal_fraction {
        online.polish_goal_fraction = v;
    }
    let solver = StepSolver::new(std::sync::Arc::new(model), arm, online)?;
    let min_disp = resolution.min_displacement_m(hp_arm::DEFAULT_LEVER_M);
    let threshold = match args.threshold {
        ThresholdKind::Full => min_disp,
        ThresholdKind::Half => 0.5 * min_disp,
    };
    let strategies: Vec<Strategy> = if args.strategies.is_empty() {
        Strategy::ALL.to_vec()
    } else {
        args.strategies
            .iter()
            .map(|s| s.parse::<Strategy>())
            .collect::<Result<_, _>>()?
    };
    let fm = KinematicForwardModel::new(arm, resolution);
    let targets = bench::targets(&fm, args.targets, args.seed);
    let budget = Duration::from_millis(args.time_budget_ms);
    let bar = ProgressBar::new((targets.len() * strategies.len()) as u64);
    if let Ok(style) =
        ProgressStyle::with_template("{msg} [{elapsed_precise}] {wide_bar} {pos}/{len}, ETA {eta}")
    {
        bar.set_style(style);
    }
    let mut rows = Vec::new();
    for s in strategies {
        bar.set_message(s.name());
        rows.push(bench::run(
            &solver,
            resolution,
            &targets,
            threshold,
            s,
            budget,
            || bar.inc(1),
        )?);
    }
    bar.finish_and_clear();
    if args.json {
        let out = serde_json::json!({
            "resolution_deg": args.resolution,
            "threshold_mm": threshold * 1000.0,
            "targets": targets.len(),
            "rows": rows,
        });
        println!("{out}");
    } else {
        println!(
            "resolution {}°, threshold {:.4} mm, {} targets (seed {})",
            args.resolution,
            threshold * 1000.0,
            targets.len(),
            args.seed
        );
        println!(
            "{:<19} {:>9} {:>10} {:>9} {:>8} {:>11} {:>9} {:>7}",
            "strategy",
            "mean_mm",
            "median_mm",
            "worst_mm",
            "success",
            "median_ms",
            "p99_ms",
            "iters"
        );
        for r in &rows {
            println!(
                "{:<19} {:>9.4} {:>10.4} {:>9.4} {:>7.1}% {:>11.2} {:>9.2} {:>7.1}",
                r.strategy,
                r.mean_mm,
                r.median_mm,
                r.worst_mm,
                r.success_rate * 100.0,
                r.median_compute_s * 1000.0,
                r.p99_compute_s * 1000.0,
                r.mean_iterations
            );
        }
    }
    Ok(())
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Pretrain(a) => pretrain_cmd(a),
        Command::Bench(BenchCommand::Pretrain(a)) => bench_pretrain(a),
        Command::Bench(BenchCommand::Strategies(a)) => bench_strategies(a),
        Command::Serve(a) => serve::run(a),
    }
}
