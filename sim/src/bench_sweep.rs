//! `hpreach-sim bench stereo --sweep EFFECT`: the stereo bench run once per step of one
//! photometric effect, from off to past its realistic value, every other effect as
//! `--camera` and `--camera-set` set it (`--camera realistic`: all at the ZED Mini's
//! values). Each step also runs the same scenes without their target, so that its false
//! detections count both the wrong mark and a mark where none is.
//!
//! Printed as a table (`--json`: one object), drawn with `--plot` in the charts' style of
//! `hp_daemon::plot`: the detection rate and false detections above, the RMS and max error
//! of target − tip below.

use std::process::ExitCode;

use anyhow::{Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::json;

use hp_daemon::plot::{style, Chart, DrawResult};

use super::{stereo, BenchStereoArgs};

/// The effect a sweep steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Effect {
    /// Sensor noise: the analog gain with shot and read noise (0 = no noise; realistic 4).
    Noise,
    /// Light falling off toward the image corners: the vignetting exponent n of cosⁿ
    /// (realistic 4, the natural law of a thin lens).
    Light,
    /// The face turned from facing the camera (degrees).
    Angle,
    /// The lens's blur in focus (Gaussian σ, px; the mock's lens 0.5).
    Blur,
}

impl Effect {
    /// The steps, off first.
    pub fn values(self) -> &'static [f64] {
        match self {
            Effect::Noise => &[0.0, 1.0, 2.0, 4.0, 8.0, 16.0],
            Effect::Light => &[0.0, 2.0, 4.0, 6.0, 8.0, 12.0],
            Effect::Angle => &[0.0, 15.0, 30.0, 45.0, 60.0, 70.0],
            Effect::Blur => &[0.0, 0.5, 1.0, 2.0, 3.0, 4.0],
        }
    }

    /// What the value is, for the table's header and the chart's axis.
    pub fn axis(self) -> &'static str {
        match self {
            Effect::Noise => "sensor gain (shot + read noise; 0 = none, realistic 4)",
            Effect::Light => "vignetting exponent n of cos^n (0 = none, realistic 4)",
            Effect::Angle => "face slant from facing the camera (deg)",
            Effect::Blur => "lens blur in focus, sigma (px; the mock's lens 0.5)",
        }
    }

    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Effect::Noise => "noise",
            Effect::Light => "light",
            Effect::Angle => "angle",
            Effect::Blur => "blur",
        }
    }

    /// The bench's arguments at one step.
    fn apply(self, base: &BenchStereoArgs, value: f64) -> BenchStereoArgs {
        let mut a = base.clone_settings();
        match self {
            Effect::Noise if value == 0.0 => a
                .camera_set
                .extend(["shot_noise=false".into(), "read_noise_e=0".into()]),
            Effect::Noise => a.camera_set.push(format!("gain={value}")),
            Effect::Light => a.camera_set.push(format!("vignetting_exponent={value}")),
            Effect::Angle => a.slant_deg = Some(value),
            Effect::Blur => a.blur_px = Some(value),
        }
        a
    }
}

impl BenchStereoArgs {
    /// The same bench, printing nothing, not sweeping.
    fn clone_settings(&self) -> BenchStereoArgs {
        BenchStereoArgs {
            json: true,
            sweep: None,
            plot: None,
            quiet: true,
            ..self.clone()
        }
    }
}

/// One step's figures.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// The effect's value.
    pub value: f64,
    /// Share of frames with the target found (0..=1).
    pub detection_rate: f64,
    /// RMS error of target − tip (mm), NaN when nothing was measured.
    pub rms_mm: f64,
    /// Max error of target − tip (mm).
    pub max_mm: f64,
    /// Frames with the wrong mark, and frames of the target-free scenes with a mark.
    pub false_detections: u64,
    /// Frames run, with and without the target.
    pub frames: u64,
    /// Median processing time per frame pair (ms).
    pub p50_frame_ms: f64,
}

/// Runs the sweep and prints it; exit 0 once every step ran (a step's failures are
/// figures, not errors).
pub fn run(args: BenchStereoArgs) -> Result<ExitCode> {
    let Some(effect) = args.sweep else {
        anyhow::bail!("no --sweep effect");
    };
    if let Some(p) = &args.plot {
        hp_daemon::plot::Format::of(p)?;
    }
    let steps = sweep(&args, effect)?;
    let title = format!(
        "stereo bench, sweep of {}: camera {}{}, range {} mm, {} scenes x {} frames",
        effect.name(),
        args.camera,
        if args.camera_set.is_empty() {
            String::new()
        } else {
            format!(" + {}", args.camera_set.join(", "))
        },
        if args.contact {
            "contact".to_string()
        } else {
            format!("{}", args.range_mm)
        },
        args.scenes,
        args.frames
    );
    if args.json {
        let rows: Vec<_> = steps
            .iter()
            .map(|s| {
                json!({
                    "value": s.value, "target_detection_rate": s.detection_rate,
                    "rms_error_mm": s.rms_mm, "max_error_mm": s.max_mm,
                    "false_detections": s.false_detections, "frames": s.frames,
                    "p50_frame_ms": s.p50_frame_ms,
                })
            })
            .collect();
        println!(
            "{}",
            json!({
                "sweep": effect.name(), "axis": effect.axis(), "camera": args.camera,
                "camera_set": args.camera_set, "range_mm": args.range_mm,
                "contact": args.contact, "scenes": args.scenes, "frames": args.frames,
                "steps": rows,
            })
        );
    } else {
        println!("{title}");
        println!("  {}", effect.axis());
        println!(
            "  {:>8} {:>10} {:>9} {:>9} {:>16} {:>9}",
            "value", "detected", "RMS mm", "max mm", "false/frames", "p50 ms"
        );
        for s in &steps {
            println!(
                "  {:>8} {:>9.1}% {:>9.4} {:>9.4} {:>16} {:>9.2}",
                hp_daemon::plot::short(s.value),
                s.detection_rate * 100.0,
                s.rms_mm,
                s.max_mm,
                format!("{}/{}", s.false_detections, s.frames),
                s.p50_frame_ms
            );
        }
    }
    if let Some(path) = &args.plot {
        let chart = SweepChart {
            title,
            axis: effect.axis().to_string(),
            steps,
        };
        hp_daemon::plot::save(&chart, path)
            .with_context(|| format!("--plot {}", path.display()))?;
        if !args.json {
            println!("  plot: {}", path.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Every step of `effect`: the bench with its target, then without.
pub fn sweep(args: &BenchStereoArgs, effect: Effect) -> Result<Vec<Step>> {
    effect
        .values()
        .iter()
        .map(|&value| {
            let step = effect.apply(args, value);
            let (_, seen) = stereo(step).with_context(|| format!("{} {value}", effect.name()))?;
            let mut empty = effect.apply(args, value);
            empty.no_target = true;
            let (_, none) = stereo(empty).with_context(|| format!("{} {value}", effect.name()))?;
            let num = |r: &serde_json::Value, k: &str| r[k].as_f64().unwrap_or(f64::NAN);
            let count = |r: &serde_json::Value, k: &str| r[k].as_u64().unwrap_or(0);
            Ok(Step {
                value,
                detection_rate: num(&seen, "target_detection_rate"),
                rms_mm: num(&seen, "rms_error_mm"),
                max_mm: num(&seen, "max_error_mm"),
                false_detections: count(&seen, "false_detections")
                    + count(&none, "false_detections"),
                frames: count(&seen, "frames_attempted") + count(&none, "frames_attempted"),
                p50_frame_ms: num(&seen, "p50_frame_ms"),
            })
        })
        .collect()
}

/// The sweep as a chart: detection and false detections over the effect, and the error.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepChart {
    /// The image's title.
    pub title: String,
    /// The effect's axis label.
    pub axis: String,
    /// The steps.
    pub steps: Vec<Step>,
}

impl SweepChart {
    fn x_range(&self) -> std::ops::Range<f64> {
        let hi = self.steps.iter().map(|s| s.value).fold(0.0, f64::max);
        let pad = 0.04 * hi.max(1e-6);
        -pad..hi + pad
    }
}

impl Chart for SweepChart {
    fn size(&self) -> (u32, u32) {
        (1000, 760)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        root.fill(&WHITE)?;
        let root = root.titled(&self.title, style::title())?;
        let (top, bottom) = root.split_vertically(360);
        let xr = self.x_range();
        let mut chart = ChartBuilder::on(&top)
            .caption("frames with the target found", style::caption())
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d(xr.clone(), 0.0..105.0)?;
        chart
            .configure_mesh()
            .light_line_style(WHITE.mix(0.0))
            .x_desc(self.axis.as_str())
            .y_desc("detected (%)")
            .x_label_formatter(&|v| hp_daemon::plot::short(*v))
            .y_label_formatter(&|v| format!("{v:.0}"))
            .label_style(style::label())
            .draw()?;
        let detected: Vec<(f64, f64)> = self
            .steps
            .iter()
            .map(|s| (s.value, s.detection_rate * 100.0))
            .collect();
        chart
            .draw_series(LineSeries::new(
                detected.clone(),
                style::MEASURED.stroke_width(2),
            ))?
            .label("target found (% of frames)")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], style::MEASURED));
        chart.draw_series(
            detected
                .iter()
                .map(|p| Circle::new(*p, 4, style::MEASURED.filled())),
        )?;
        let falses: Vec<(f64, f64)> = self
            .steps
            .iter()
            .map(|s| {
                (
                    s.value,
                    100.0 * s.false_detections as f64 / s.frames.max(1) as f64,
                )
            })
            .collect();
        chart
            .draw_series(LineSeries::new(
                falses.clone(),
                style::LIMIT.stroke_width(2),
            ))?
            .label("false detections (% of frames, with and without a target)")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], style::LIMIT));
        chart.draw_series(
            falses
                .iter()
                .map(|p| Cross::new(*p, 5, style::LIMIT.stroke_width(2))),
        )?;
        hp_daemon::plot::legend(&mut chart, SeriesLabelPosition::LowerLeft)?;

        let finite = |v: f64| v.is_finite().then_some(v);
        let top_mm = self
            .steps
            .iter()
            .filter_map(|s| finite(s.max_mm))
            .fold(0.0, f64::max)
            .max(0.01)
            * 1.15;
        let mut chart = ChartBuilder::on(&bottom)
            .caption(
                "error of target - tip (mm), scenes measured in every frame",
                style::caption(),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d(xr, 0.0..top_mm)?;
        chart
            .configure_mesh()
            .light_line_style(WHITE.mix(0.0))
            .x_desc(self.axis.as_str())
            .y_desc("error (mm)")
            .x_label_formatter(&|v| hp_daemon::plot::short(*v))
            .y_label_formatter(&|v| hp_daemon::plot::short(*v))
            .label_style(style::label())
            .draw()?;
        for (name, colour, pick) in [
            (
                "RMS",
                style::MEASURED,
                (|s: &Step| s.rms_mm) as fn(&Step) -> f64,
            ),
            ("max", style::PREDICTED, |s: &Step| s.max_mm),
        ] {
            let pts: Vec<(f64, f64)> = self
                .steps
                .iter()
                .filter_map(|s| finite(pick(s)).map(|v| (s.value, v)))
                .collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))?
                .label(name)
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            chart.draw_series(pts.iter().map(|p| Circle::new(*p, 4, colour.filled())))?;
        }
        hp_daemon::plot::legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

    fn chart() -> SweepChart {
        let step = |value: f64, rate: f64, rms: f64| Step {
            value,
            detection_rate: rate,
            rms_mm: rms,
            max_mm: 2.0 * rms,
            false_detections: 0,
            frames: 20,
            p50_frame_ms: 3.0,
        };
        SweepChart {
            title: "sweep".into(),
            axis: Effect::Noise.axis().into(),
            steps: vec![
                step(0.0, 1.0, 0.01),
                step(4.0, 1.0, 0.02),
                step(16.0, 0.5, f64::NAN),
            ],
        }
    }

    #[test]
    fn every_effect_starts_off_and_passes_its_realistic_value() {
        for (e, realistic) in [
            (Effect::Noise, 4.0),
            (Effect::Light, 4.0),
            (Effect::Angle, 60.0),
            (Effect::Blur, 0.5),
        ] {
            let v = e.values();
            assert_eq!(v[0], 0.0, "{e:?}");
            assert!(v.windows(2).all(|w| w[0] < w[1]), "{e:?}");
            assert!(*v.last().unwrap() > realistic, "{e:?}");
        }
    }

    #[test]
    fn the_svg_has_a_point_per_step_and_skips_a_step_without_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let svg = dir.path().join("sweep.svg");
        save_and_read(&chart(), &svg);
        let text = std::fs::read_to_string(&svg).unwrap();
        // Detection: 3 circles; RMS and max: 2 each (the last step measured nothing).
        assert_eq!(text.matches("<circle").count(), 3 + 2 + 2, "{text}");
        assert!(text.contains("false detections"));
    }

    fn save_and_read(c: &SweepChart, path: &Path) {
        hp_daemon::plot::save(c, path).unwrap();
        assert!(std::fs::metadata(path).unwrap().len() > 1000);
    }
}
