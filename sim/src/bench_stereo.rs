//! `hpreach-sim bench stereo`: the stereo pipeline on frames of the simulated ZED Mini with
//! known truth. Each scene puts one target block `--range-mm` from the needle tip (in a
//! random direction that keeps it in both views); each measurement averages `--frames`
//! still frames. Reported: RMS and max error of the target − tip vector, and the
//! processing time per frame pair (detection in both eyes, rectification of the points,
//! triangulation; rendering excluded), single-threaded.

use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use hp_mock_robot::camera::{reach_scene, Renderer};
use hp_stereo::{Feature, MeasureConfig, StereoMeasurer, StereoRig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::json;

/// `hpreach-sim bench …`
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Accuracy and speed of the stereo measurement on mock renders.
    Stereo(BenchStereoArgs),
}

/// Arguments of `hpreach-sim bench stereo`.
#[derive(Debug, Args)]
pub struct BenchStereoArgs {
    /// Distance from the needle tip to the target (mm).
    #[arg(long, default_value_t = 100.0)]
    range_mm: f64,
    /// Still frames averaged per measurement.
    #[arg(long, default_value_t = 10)]
    frames: usize,
    /// Scenes (target placements), one measurement each.
    #[arg(long, default_value_t = 20)]
    scenes: usize,
    /// Seed of the placements and the noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Measure with this calibration file's stereo section instead of the mock's true
    /// rig (e.g. one made by `hpctl calib stereo` from `hpreach-sim calib record-mock stereo`).
    #[arg(long)]
    calib: Option<std::path::PathBuf>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// Runs `hpreach-sim bench …`.
pub fn run(cmd: BenchCommand) -> Result<ExitCode> {
    match cmd {
        BenchCommand::Stereo(a) => stereo(a),
    }
}

fn stereo(args: BenchStereoArgs) -> Result<ExitCode> {
    if !args.range_mm.is_finite() || !(20.0..=250.0).contains(&args.range_mm) {
        bail!("--range-mm {} must be between 20 and 250", args.range_mm);
    }
    if args.frames == 0 || args.frames > 1000 || args.scenes == 0 || args.scenes > 10_000 {
        bail!("--frames must be 1..=1000 and --scenes 1..=10000");
    }
    let rig = StereoRig::zed_mini_hd720();
    let renderer = Renderer::new(&rig);
    let (measurer, calibration) = match &args.calib {
        None => (
            StereoMeasurer::new(&rig, MeasureConfig::default())
                .context("rectifying the mock rig")?,
            "true mock rig".to_string(),
        ),
        Some(path) => {
            let file = hp_stereo::CalibrationFile::load(path)
                .with_context(|| format!("reading {}", path.display()))?;
            (
                StereoMeasurer::from_calibration(&file, MeasureConfig::default())
                    .with_context(|| format!("using {}", path.display()))?,
                path.display().to_string(),
            )
        }
    };
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let mut errors = Vec::new();
    let mut times = Vec::new();
    let mut render_times = Vec::new();
    let mut failures = Vec::new();
    for k in 0..args.scenes {
        let (mut scene, truth) = reach_scene(&rig, args.range_mm * 1e-3, &mut rng);
        let mut dets = Vec::with_capacity(args.frames);
        let mut failed = None;
        for f in 0..args.frames {
            scene.noise_seed = args.seed.wrapping_mul(1_000_003) + (k * 1000 + f) as u64;
            let t = Instant::now();
            let frame = renderer.render(&scene);
            render_times.push(t.elapsed().as_secs_f64() * 1e3);
            let t = Instant::now();
            let det = measurer.detect(&frame).and_then(|d| {
                measurer.triangulate(Feature::Target, &d.target)?;
                if let Some(tip) = &d.tip {
                    measurer.triangulate(Feature::Tip, tip)?;
                }
                Ok(d)
            });
            times.push(t.elapsed().as_secs_f64() * 1e3);
            match det {
                Ok(d) => dets.push(d),
                Err(e) => {
                    failed = Some(e.to_string());
                    break;
                }
            }
        }
        if let Some(e) = failed {
            failures.push(format!("scene {k}: {e}"));
            continue;
        }
        match measurer.measure_detections(&dets) {
            Ok(m) => errors.push((m.delta_camera_m - truth).norm() * 1e3),
            Err(e) => failures.push(format!("scene {k}: {e}")),
        }
    }
    times.sort_by(f64::total_cmp);
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len().max(1) as f64).sqrt();
    let max = errors.iter().copied().fold(0.0, f64::max);
    let (p50, p99) = (percentile(&times, 0.5), percentile(&times, 0.99));
    render_times.sort_by(f64::total_cmp);
    let render_p50 = percentile(&render_times, 0.5);
    if args.json {
        println!(
            "{}",
            json!({
                "rms_error_mm": rms, "max_error_mm": max,
                "p50_frame_ms": p50, "p99_frame_ms": p99, "p50_render_ms": render_p50,
                "range_mm": args.range_mm, "frames": args.frames, "scenes": args.scenes,
                "measured": errors.len(), "failures": failures,
                "resolution": "HD720", "calibration": calibration,
            })
        );
    } else {
        println!(
            "stereo bench, HD720, range {} mm, {} scenes x {} frames, calibration: {calibration}",
            args.range_mm, args.scenes, args.frames
        );
        println!(
            "  target-tip error: RMS {rms:.4} mm, max {max:.4} mm over {} measurements",
            errors.len()
        );
        println!("  processing per frame pair: p50 {p50:.2} ms, p99 {p99:.2} ms");
        println!("  mock rendering per frame pair: p50 {render_p50:.2} ms");
        for f in &failures {
            println!("  failed: {f}");
        }
    }
    Ok(if failures.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_refuses_bad_ranges_and_runs_a_tiny_case() {
        let args = |range_mm| BenchStereoArgs {
            range_mm,
            frames: 2,
            scenes: 1,
            seed: 2,
            calib: None,
            json: true,
        };
        assert!(stereo(args(f64::NAN)).is_err());
        assert!(stereo(args(5.0)).is_err());
        assert_eq!(stereo(args(100.0)).unwrap(), ExitCode::SUCCESS);
    }
}
