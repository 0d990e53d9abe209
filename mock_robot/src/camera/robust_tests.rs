//! Replays of frames of the realistic camera (`Photometry::realistic`) where the cross
//! detector found nothing before it judged contrast against the local background: each a
//! seeded reach scene of the stereo bench (`hpreach-sim bench stereo --camera realistic`),
//! rendered again and measured, the error of target − tip bounded.

use hp_stereo::{MeasureConfig, StereoMeasurer, StereoRig};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::world::CameraSpec;

/// The bench's scene `index` of seed `seed` at 100 mm (its placements drawn in order), the
/// face slanted by `slant_deg`, rendered through the realistic camera with `set` on top:
/// the scene and the true target − tip (camera frame).
fn bench_scene(seed: u64, index: usize, slant_deg: f64, set: &[&str]) -> (Scene, Vector3<f64>) {
    let rig = StereoRig::zed_mini_hd720();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let settings: Vec<String> = set.iter().map(|s| s.to_string()).collect();
    let spec = CameraSpec::from_settings(Some("realistic"), &settings).unwrap();
    let mut photometry = spec.photometry().unwrap();
    photometry.seed = seed;
    for k in 0.. {
        let (mut scene, truth) = reach_scene(&rig, 0.100, &mut rng);
        if slant_deg > 0.0 {
            slant_faces(&mut scene, slant_deg.to_radians(), &mut rng);
        }
        if k == index {
            scene.photometry = photometry;
            return (scene, truth);
        }
    }
    unreachable!()
}

/// Measures `frames` frames of the scene (noise seeds as the bench's) and returns the
/// error of target − tip (m), failing the test with the detector's error. The bound of 0.2 mm
/// is some 3 times the worst of the bench with 5 frames; the wrong mark, or the rounded
/// point taken for a sharp one (0.95 mm), is far past it.
fn measured_error(scene: &mut Scene, truth: &Vector3<f64>, seed: u64, index: usize) -> f64 {
    let renderer = Renderer::new(&scene.rig);
    let measurer = StereoMeasurer::new(&scene.rig, MeasureConfig::default()).unwrap();
    let dets: Vec<_> = (0..3)
        .map(|f| {
            scene.noise_seed = seed.wrapping_mul(1_000_003) + (index * 1000 + f) as u64;
            let frame = renderer.render(scene);
            measurer
                .detect(&frame)
                .unwrap_or_else(|e| panic!("scene {index} frame {f}: {e}"))
        })
        .collect();
    let m = measurer.measure_detections(&dets).unwrap();
    (m.delta_camera_m - truth).norm()
}

/// Scenes 0 and 6 of the realistic bench (seed 1), face-on: in the dim light 200 mm
/// from the camera's lamp the face is only 1.15–1.2 times its table, which the corners'
/// fall-off makes darker than the middle; against one median no face was found (0 % of
/// frames), and the needle's rounded point put the apex 0.95 mm ahead of the real end.
#[test]
fn dim_faces_under_vignetting_are_measured() {
    for index in [0, 6] {
        let (mut scene, truth) = bench_scene(1, index, 0.0, &[]);
        let err = measured_error(&mut scene, &truth, 1, index);
        assert!(
            err < 0.2e-3,
            "scene {index}: target − tip {err} m from the truth"
        );
    }
}

/// Scene 0 at a 60° slant: the face turned from the lights is no brighter than the table
/// and only its mark stands out; the mark alone is searched for, and measured.
#[test]
fn a_face_turned_60_degrees_from_its_lights_is_measured_by_its_mark() {
    let (mut scene, truth) = bench_scene(1, 0, 60.0, &[]);
    let err = measured_error(&mut scene, &truth, 1, 0);
    assert!(err < 0.2e-3, "target − tip {err} m from the truth");
}

/// Vignetting alone (every other effect off but the sensor's) gave 0 % before.
#[test]
fn vignetting_alone_does_not_hide_the_face() {
    let rig = StereoRig::zed_mini_hd720();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (mut scene, truth) = reach_scene(&rig, 0.100, &mut rng);
    let spec = CameraSpec::from_settings(None, &["vignetting_exponent=4".to_string()]).unwrap();
    scene.photometry = spec.photometry().unwrap();
    let err = measured_error(&mut scene, &truth, 3, 0);
    assert!(err < 0.2e-3, "target − tip {err} m from the truth");
}
