//! `hpctl camera snapshot` through the real binaries: hpd's camera on the mock (a cell
//! calibrated live), and a capture folder recorded by `hpreach-sim calib record-mock`.

#[allow(dead_code)] // each test binary uses part of the cell's helpers
mod util;

use std::path::Path;
use std::process::Command;

use hp_stereo::{CalibrationFile, StereoSection};
use serde_json::{json, Value};
use util::{json, nominal_tip, numbers, tip_of, Cell};

/// Needle down, the camera over the blocks' tops (as the stereo reaches use).
const Q_DEG: [f64; 6] = [-35.0, -125.0, -55.0, -90.0, 90.0, 135.0];

fn s(v: f64) -> String {
    format!("{v}")
}

/// A PNG's (width, height, colour type), decoded whole.
fn png(path: &Path) -> (u32, u32, png::ColorType) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut reader = png::Decoder::new(file).read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    (info.width, info.height, info.color_type)
}

fn files(frame: &Value) -> Vec<String> {
    frame["files"]
        .as_array()
        .expect("files")
        .iter()
        .map(|f| f.as_str().expect("a path").to_string())
        .collect()
}

#[test]
fn a_snapshot_through_hpd_measures_the_true_target_minus_tip_and_a_miss_names_the_eye() {
    let cell = Cell::start_stereo(1.0);
    let calibration = cell.dir.path().join("calibration.json");
    // A mark 52 mm from the needle's point, below and beside it: in view, clear of the needle.
    let tip = nominal_tip(&Q_DEG);
    let target = [tip[0] + 30.0, tip[1] - 30.0, tip[2] - 30.0];
    let placed = cell.mock(json!({"cmd": "place_target", "id": "a1", "position_mm": target}));
    assert_eq!(placed["ok"], true, "{placed}");
    let q: Vec<String> = Q_DEG.iter().map(|v| s(*v)).collect();
    let mut args = vec!["move-joints"];
    args.extend(q.iter().map(String::as_str));
    let moved = cell.hpctl(&args);
    assert!(moved.status.success(), "{moved:?}");

    let out_dir = cell.dir.path().join("snap");
    let (out, cal) = (out_dir.to_str().unwrap(), calibration.to_str().unwrap());
    let (x, y, z) = (s(target[0]), s(target[1]), s(target[2]));
    let snap = |near: [&str; 3]| {
        let mut a = vec![
            "camera",
            "snapshot",
            "--out",
            out,
            "--overlay",
            "--calibration",
            cal,
            "--json",
            "--near",
        ];
        a.extend(near);
        cell.hpctl(&a)
    };
    let run = snap([&x, &y, &z]);
    let r = json(&run);
    assert_eq!(run.status.code(), Some(0), "{r}");
    assert_eq!(r["ok"], true, "{r}");
    let frame = &r["frames"][0];
    let written = files(frame);
    assert_eq!(written.len(), 4, "{written:?}");
    for f in &written {
        let (w, h, colour) = png(Path::new(f));
        assert_eq!((w, h), (1280, 720), "{f}");
        let want = if f.ends_with("-overlay.png") {
            png::ColorType::Rgb
        } else {
            png::ColorType::Grayscale
        };
        assert_eq!(colour, want, "{f}");
    }
    // target − tip in the base frame against the mock's truth: within the 1-σ the
    // measurement claims (4 σ per axis, hand-eye uncertainty included), plus 0.05 mm for
    // what the live calibration got wrong beyond its own claim.
    let m = &frame["measurement"];
    let measured = numbers(&m["delta_base_mm"]);
    let sigma = m["sigma_base_mm"].as_f64().expect("σ");
    let true_tip = tip_of(&cell.truth());
    let truth: Vec<f64> = (0..3).map(|i| target[i] - true_tip[i]).collect();
    let err = (0..3)
        .map(|i| (measured[i] - truth[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    eprintln!(
        "snapshot: Δ {measured:?} mm, truth {truth:?} mm, error {err:.4} mm, σ {sigma:.4} mm"
    );
    assert!(sigma > 0.0 && sigma < 0.5, "σ {sigma} mm");
    assert!(
        err < 4.0 * sigma + 0.05,
        "measured {measured:?} mm, truth {truth:?} mm: {err:.4} mm off, σ {sigma:.4} mm"
    );
    // Here the needle's point is over a block's edge in the right eye: the calibrated
    // tip stands in, and the reply says so.
    let source = m["tip_source"].as_str().expect("a tip source");
    assert!(["live", "calibrated"].contains(&source), "{m}");
    assert!(
        m["epipolar_target_px"].as_f64().expect("row").abs() < 1.5,
        "{m}"
    );

    // Looked for 60 mm away: nothing there. Exit 1, the frames still written, the error
    // names the eye.
    std::fs::remove_dir_all(&out_dir).unwrap();
    let (fx, fy) = (s(target[0] - 60.0), s(target[1] - 60.0));
    let run = snap([&fx, &fy, &z]);
    let r = json(&run);
    assert_eq!(run.status.code(), Some(1), "{r}");
    assert_eq!(r["ok"], false, "{r}");
    let frame = &r["frames"][0];
    assert_eq!(files(frame).len(), 4, "{frame}");
    assert!(files(frame).iter().all(|f| Path::new(f).exists()));
    let errors = frame["errors"].to_string();
    assert!(
        errors.contains("left") || errors.contains("right"),
        "{errors}"
    );
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains("not seen"), "{stderr}");
}

#[test]
fn a_recorded_capture_folder_is_drawn_frame_by_frame_with_or_without_a_calibration() {
    let dir = tempfile::tempdir().unwrap();
    let capture = dir.path().join("tip");
    let rec = Command::new(util::bin("hpreach-sim"))
        .args(["calib", "record-mock", "tip", "--views", "3", "--dir"])
        .arg(&capture)
        .output()
        .unwrap();
    assert!(
        rec.status.success(),
        "{}",
        String::from_utf8_lossy(&rec.stderr)
    );
    // The mock's true rig as the calibration.
    let calibration = dir.path().join("calibration.json");
    CalibrationFile {
        stereo: Some(StereoSection {
            rig: hp_mock_robot::camera::Scene::camera_only().rig,
            rms_px: 0.0,
            views: 0,
            source: "the mock's rig".into(),
        }),
        ..CalibrationFile::default()
    }
    .save(&calibration)
    .unwrap();
    let out = dir.path().join("out");
    let snap = |extra: &[&str]| {
        Command::new(util::bin("hpctl"))
            .args(["camera", "snapshot", "--overlay", "--json", "--from"])
            .arg(&capture)
            .arg("--out")
            .arg(&out)
            .args(extra)
            .arg("--socket")
            .arg(dir.path().join("no-hpd.sock"))
            .output()
            .unwrap()
    };
    // Every frame: the needle is there, the mark is not (a tip capture shows the bare
    // table): exit 1, each frame written, the error naming the eye.
    let run = snap(&["--calibration", calibration.to_str().unwrap()]);
    let r = json(&run);
    assert_eq!(run.status.code(), Some(1), "{r}");
    let frames = r["frames"].as_array().expect("frames");
    assert_eq!(frames.len(), 3, "{r}");
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(f["name"], format!("{i:03}"));
        for p in files(f) {
            assert_eq!(png(Path::new(&p)).0, 1280, "{p}");
        }
        assert!(f["errors"].to_string().contains("left eye"), "{f}");
    }
    // One frame, no calibration: the eyes' own detections (the tip found in both),
    // and it says a calibration is needed to measure.
    std::fs::remove_dir_all(&out).unwrap();
    let run = snap(&["--frame", "1", "--config", "/nonexistent/hpd.toml"]);
    assert_eq!(
        run.status.code(),
        Some(2),
        "a configuration that is not there is refused"
    );
    let empty = dir.path().join("hpd.toml");
    std::fs::write(&empty, "").unwrap();
    let run = snap(&["--frame", "1", "--config", empty.to_str().unwrap()]);
    let r = json(&run);
    assert_eq!(run.status.code(), Some(1), "the mark is not there: {r}");
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains("no calibration"), "{stderr}");
    assert_eq!(r["frames"].as_array().map(Vec::len), Some(1), "{r}");
    assert_eq!(r["frames"][0]["name"], "001");
    let names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    let mut names = names;
    names.sort();
    assert_eq!(
        names,
        [
            "001-left-overlay.png",
            "001-left.png",
            "001-right-overlay.png",
            "001-right.png"
        ]
    );
    // A frame the folder does not have: refused, nothing written.
    let run = snap(&[
        "--frame",
        "9",
        "--calibration",
        calibration.to_str().unwrap(),
    ]);
    assert_eq!(run.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&run.stderr).contains("--frame 9"));
}
