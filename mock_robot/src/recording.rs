//! Calibration recordings of the simulated cell, made without hpd: the frames and flange
//! poses that `hpctl calib stereo`, `handeye` and `tip` read from a capture folder, with the
//! mock's truth behind them (the ZED Mini at HD720 on its nominal mount, the default
//! needle). `hpreach-sim calib record-mock` writes them to a folder; tests of the
//! calibration commands make their folders with them.

use hp_stereo::{StereoFrame, StereoRig};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};

use crate::camera::{
    default_hand_eye, hand_eye_scenes, stereo_calibration_scenes, Renderer, Scene,
};

/// What to record.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RecordKind {
    /// Checkerboard pairs for `calib stereo`.
    Stereo,
    /// Board views with flange poses for `calib handeye`.
    Handeye,
    /// Still frames of the needle for `calib tip`.
    Tip,
    /// Flange poses about a fixed tip for the pivot calibration of `calib tip`.
    Pivot,
}

/// One recorded entry, as a capture folder holds it: a frame, the flange pose in the base
/// frame, or both.
pub type Entry = (Option<StereoFrame>, Option<Isometry3<f64>>);

/// `views` entries of `kind` (views, frames or poses), seeded. Frames are rendered one at
/// a time as the entries are read, so a long recording is never all in memory.
pub fn record(kind: RecordKind, views: usize, seed: u64) -> Box<dyn Iterator<Item = Entry>> {
    let rig = StereoRig::zed_mini_hd720();
    let he = default_hand_eye();
    match kind {
        RecordKind::Pivot => {
            // The tip in a divot at a fixed point while the flange turns about it; the
            // reported poses carry ±0.02 mm of repeatability noise (e-Series datasheet).
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let pivot = Vector3::new(0.3, 0.1, 0.02);
            let tip = Vector3::new(0.0, 0.0, hp_arm::DEFAULT_NEEDLE_LENGTH_M);
            Box::new((0..views).map(move |k| {
                let a = k as f64 * 0.63 + seed as f64;
                let rot = UnitQuaternion::from_euler_angles(0.5 * a.sin(), 0.4 * a.cos(), a)
                    * UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
                let noise = Vector3::from_fn(|_, _| rng.gen_range(-2e-5..2e-5));
                let pose =
                    Isometry3::from_parts(Translation3::from(pivot - rot * tip + noise), rot);
                (None, Some(pose))
            }))
        }
        kind => {
            let renderer = Renderer::new(&rig);
            let scenes: Vec<(Option<Isometry3<f64>>, Scene)> = match kind {
                RecordKind::Stereo => stereo_calibration_scenes(&rig, views, seed)
                    .into_iter()
                    .map(|s| (None, s))
                    .collect(),
                RecordKind::Handeye => hand_eye_scenes(&rig, &he, views, seed)
                    .into_iter()
                    .map(|(f, s)| (Some(f), s))
                    .collect(),
                _ => (0..views)
                    .map(|k| {
                        let mut s = Scene::from_flange(
                            rig,
                            &he.inverse(),
                            &he,
                            hp_arm::DEFAULT_NEEDLE_LENGTH_M,
                        );
                        s.noise_seed = seed * 1000 + k as u64;
                        (None, s)
                    })
                    .collect(),
            };
            Box::new(
                scenes
                    .into_iter()
                    .map(move |(pose, scene)| (Some(renderer.render(&scene)), pose)),
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_kind_gives_what_its_calibration_reads() {
        for (kind, frames, poses) in [
            (RecordKind::Stereo, true, false),
            (RecordKind::Handeye, true, true),
            (RecordKind::Tip, true, false),
            (RecordKind::Pivot, false, true),
        ] {
            let entries: Vec<Entry> = record(kind, 2, 1).collect();
            assert_eq!(entries.len(), 2, "{kind:?}");
            for (f, p) in &entries {
                assert_eq!((f.is_some(), p.is_some()), (frames, poses), "{kind:?}");
            }
        }
        // Pivot poses keep the tip at one point, within the repeatability noise.
        let tip = Vector3::new(0.0, 0.0, hp_arm::DEFAULT_NEEDLE_LENGTH_M);
        for (_, p) in record(RecordKind::Pivot, 5, 3) {
            let at = p.unwrap().transform_point(&tip.into()).coords;
            assert!((at - Vector3::new(0.3, 0.1, 0.02)).norm() < 1e-4, "{at:?}");
        }
    }
}
