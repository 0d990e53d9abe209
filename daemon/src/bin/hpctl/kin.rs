//! `hpctl kin`: the arm model offline — forward kinematics, the minimum displacement of a
//! resolution, and the paper's Table II. Degrees and millimetres at this edge, SI inside.

use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use hp_arm::{
    joints_from_deg, max_relative_distance, Arm, JointLimits, KinematicForwardModel, Resolution,
    RobotModel, Tool, Vector3, DEFAULT_LEVER_M, DEFAULT_NEEDLE_LENGTH_M,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::json;

/// `hpctl kin …`
#[derive(Debug, Subcommand)]
pub enum KinCommand {
    /// Flange and needle-tip position for six joint angles (degrees), in the base frame (mm).
    Fk(FkArgs),
    /// The end effector's smallest step for a joint resolution: resolution × lever.
    MinDisplacement(MinDisplacementArgs),
    /// The paper's Table II: the largest tip motion of one step of ±1°, ±5°, ±10° per joint
    /// over sampled working-range configurations.
    Table2(Table2Args),
}

/// Arguments of `hpctl kin fk`.
#[derive(Debug, Args)]
pub struct FkArgs {
    /// Joint angles in degrees, base first: Q1 Q2 Q3 Q4 Q5 Q6.
    #[arg(num_args = 6, value_names = ["Q1", "Q2", "Q3", "Q4", "Q5", "Q6"], allow_negative_numbers = true, required = true)]
    q_deg: Vec<f64>,
    #[command(flatten)]
    model: ModelArgs,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// The kinematic model to use.
#[derive(Debug, Args)]
pub struct ModelArgs {
    /// Robot model: ur3 or ur3e.
    #[arg(long, default_value = "ur3")]
    model: RobotModel,
    /// Length of the axial needle on the flange, in millimetres.
    #[arg(long, default_value_t = DEFAULT_NEEDLE_LENGTH_M * 1e3, allow_negative_numbers = true)]
    tool_mm: f64,
}

impl ModelArgs {
    fn arm(&self) -> Result<Arm> {
        if !self.tool_mm.is_finite() || !(0.0..=1000.0).contains(&self.tool_mm) {
            bail!(
                "--tool-mm {} is invalid: the needle length must be between 0 and 1000 mm",
                self.tool_mm
            );
        }
        Ok(Arm::new(
            self.model.nominal_dh(),
            Tool::needle(self.tool_mm * 1e-3),
        ))
    }
}

/// Arguments of `hpctl kin min-displacement`.
#[derive(Debug, Args)]
pub struct MinDisplacementArgs {
    /// Joint resolution in degrees (e.g. 1, 0.1, 0.01).
    #[arg(long, allow_negative_numbers = true)]
    resolution: f64,
    /// Lever of the minimum displacement in millimetres (wrist 2 to the needle tip).
    #[arg(long, default_value_t = DEFAULT_LEVER_M * 1e3, allow_negative_numbers = true)]
    lever_mm: f64,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Arguments of `hpctl kin table2`.
#[derive(Debug, Args)]
pub struct Table2Args {
    /// Number of sampled (configuration, step) pairs per range.
    #[arg(long, default_value_t = 100_000)]
    samples: usize,
    /// Seed of the sampler.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Joint resolution the steps execute on, in degrees.
    #[arg(long, default_value_t = 0.01, allow_negative_numbers = true)]
    resolution: f64,
    #[command(flatten)]
    model: ModelArgs,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

/// Runs one `hpctl kin` command.
pub fn run(cmd: KinCommand) -> Result<ExitCode> {
    match cmd {
        KinCommand::Fk(args) => fk(args),
        KinCommand::MinDisplacement(args) => min_displacement(args),
        KinCommand::Table2(args) => table2(args),
    }
}

/// Millimetres, rounded to the nanometre so printed values read cleanly.
fn mm(v: Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z].map(|m| (m * 1e9).round() / 1e6)
}

fn fk(args: FkArgs) -> Result<ExitCode> {
    let q_deg: [f64; 6] = args
        .q_deg
        .as_slice()
        .try_into()
        .with_context(|| format!("expected 6 joint angles, got {}", args.q_deg.len()))?;
    let q = joints_from_deg(&q_deg);
    JointLimits::hardware()
        .check(&q)
        .context("joint angles refused")?;
    let arm = args.model.arm()?;
    let flange = mm(arm.flange_position(&q));
    let tip = mm(arm.tip_position(&q));
    if args.json {
        println!(
            "{}",
            json!({
                "model": args.model.model.name(),
                "tool_mm": args.model.tool_mm,
                "q_deg": q_deg,
                "flange_mm": flange,
                "tip_mm": tip,
            })
        );
    } else {
        println!(
            "flange  x {:10.3} mm  y {:10.3} mm  z {:10.3} mm",
            flange[0], flange[1], flange[2]
        );
        println!(
            "tip     x {:10.3} mm  y {:10.3} mm  z {:10.3} mm  ({} mm needle, {})",
            tip[0], tip[1], tip[2], args.model.tool_mm, args.model.model
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn min_displacement(args: MinDisplacementArgs) -> Result<ExitCode> {
    let resolution = Resolution::from_deg(args.resolution).context("--resolution refused")?;
    if !args.lever_mm.is_finite() || args.lever_mm <= 0.0 || args.lever_mm > 2000.0 {
        bail!(
            "--lever-mm {} is invalid: it must be a positive length up to 2000 mm",
            args.lever_mm
        );
    }
    let d_mm = resolution.min_displacement_m(args.lever_mm * 1e-3) * 1e3;
    if args.json {
        println!(
            "{}",
            json!({
                "resolution_deg": args.resolution,
                "lever_mm": args.lever_mm,
                "min_displacement_mm": d_mm,
            })
        );
    } else {
        println!(
            "minimum displacement at {}°: {:.4} mm (lever {} mm)",
            args.resolution, d_mm, args.lever_mm
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// The paper's Table II figures (cm), printed beside ours.
const TABLE2_PAPER_CM: [(f64, f64); 3] = [(1.0, 2.09), (5.0, 10.45), (10.0, 22.26)];

fn table2(args: Table2Args) -> Result<ExitCode> {
    if args.samples == 0 || args.samples > 100_000_000 {
        bail!("--samples {} is invalid: use 1 to 100000000", args.samples);
    }
    let resolution = Resolution::from_deg(args.resolution).context("--resolution refused")?;
    let fm = KinematicForwardModel::new(args.model.arm()?, resolution);
    let limits = JointLimits::working_range();
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let rows: Vec<(f64, f64, f64)> = TABLE2_PAPER_CM
        .iter()
        .map(|&(range_deg, paper_cm)| {
            let d =
                max_relative_distance(&mut rng, &fm, &limits, range_deg.to_radians(), args.samples);
            (range_deg, d * 1e3, paper_cm * 10.0)
        })
        .collect();
    if args.json {
        let rows: Vec<_> = rows
            .iter()
            .map(|(r, d, p)| json!({"range_deg": r, "max_relative_distance_mm": d, "paper_mm": p}))
            .collect();
        println!(
            "{}",
            json!({"samples": args.samples, "seed": args.seed, "resolution_deg": args.resolution, "rows": rows})
        );
    } else {
        println!("range     max relative distance   paper (Table II)");
        for (r, d, p) in rows {
            println!("{:<8}  {d:10.2} mm           {p:8.2} mm", format!("±{r}°"));
        }
        println!("({} samples per range, seed {})", args.samples, args.seed);
    }
    Ok(ExitCode::SUCCESS)
}
