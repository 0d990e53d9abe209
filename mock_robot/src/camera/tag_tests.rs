//! Tests of the tag target on rendered frames: the renderer's tag decodes with OpenCV's
//! aruco, its corners land where the projection puts them, and the stereo measurement of a
//! tag target holds its truth within its σ.

use hp_stereo::image::GrayView;
use hp_stereo::tag::{detect_tags, TagDetectorConfig};
use hp_stereo::{
    Eye, MeasureConfig, StereoError, StereoMeasurer, StereoRig, TagFamily, TagTarget, TargetKind,
};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};

use super::*;

const FAMILY: TagFamily = TagFamily::AprilTag36h11;

/// A block carrying tag `id` of `size_m` at `centre_base`, its face turned toward
/// `camera_base`, then tilted by `slant_rad` about its x axis and spun by `spin_rad`.
fn tag_block(
    centre_base: Vector3<f64>,
    camera_base: &Vector3<f64>,
    id: u32,
    size_m: f64,
    spin_rad: f64,
    slant_rad: f64,
) -> TargetBlock {
    let mut b = TargetBlock::at(centre_base).facing(camera_base, spin_rad);
    b.base_from_face.rotation *= UnitQuaternion::from_axis_angle(&Vector3::x_axis(), slant_rad);
    b.size_m = 1.5 * size_m;
    b.tag = Some(TagMark::new(FAMILY, id, size_m).unwrap());
    b
}

/// The default cell (camera at the base origin, the needle on) with tags at these
/// camera-frame centres.
fn cell_with_tags(tags: &[(Vector3<f64>, u32, f64)], slant_rad: f64) -> Scene {
    let mut scene = Scene::camera_only();
    let cam = scene.base_from_camera.translation.vector;
    for (k, (c, id, size)) in tags.iter().enumerate() {
        let b = tag_block(
            scene.to_base(c),
            &cam,
            *id,
            *size,
            0.4 + k as f64,
            slant_rad,
        );
        scene.blocks.push(b);
    }
    scene
}

/// A tag 100 mm beyond the needle's tip along its axis, as the stereo bench puts targets.
fn tag_ahead_of_the_tip(scene: &Scene) -> Vector3<f64> {
    let n = scene.needle.unwrap();
    n.tip_camera_m - n.axis_camera * 0.1 + Vector3::new(0.0, -0.012, 0.0)
}

fn tag_config(id: Option<u32>) -> MeasureConfig {
    MeasureConfig {
        target: TargetKind::Tag(TagTarget::centre(FAMILY, id, 0.016)),
        ..MeasureConfig::default()
    }
}

/// The corners of block `b`'s tag projected into one eye (raw px).
fn true_corners(scene: &Scene, b: &TargetBlock, eye: Eye) -> [(f64, f64); 4] {
    let tag = b.tag.unwrap();
    let rig = &scene.rig;
    tag.corners_face_m().map(|c| {
        let cam = scene.to_camera(&(b.base_from_face * nalgebra::Point3::from(c)).coords);
        let (l, r) = rig.project_both(&cam).unwrap();
        match eye {
            Eye::Left => (l.x, l.y),
            Eye::Right => (r.x, r.y),
        }
    })
}

#[test]
fn the_rendered_tag_decodes_to_its_id_with_sub_pixel_corners() {
    let rig = StereoRig::zed_mini_hd720();
    let renderer = Renderer::new(&rig);
    let measurer = StereoMeasurer::new(&rig, MeasureConfig::default()).unwrap();
    let rect = measurer.rectifier();
    // Worst corner errors (px) up to 30° of slant and at 55°, and aruco's own.
    let (mut worst_refined, mut worst_slanted, mut worst_aruco): (f64, f64, f64) = (0.0, 0.0, 0.0);
    for (k, (id, slant_deg)) in [(0u32, 0.0), (17, 30.0), (586, 55.0)]
        .into_iter()
        .enumerate()
    {
        let mut scene = cell_with_tags(&[], 0.0);
        let c = tag_ahead_of_the_tip(&scene);
        let cam = scene.base_from_camera.translation.vector;
        let b = tag_block(
            scene.to_base(&c),
            &cam,
            id,
            0.016,
            0.3 * k as f64,
            f64::to_radians(slant_deg),
        );
        scene.blocks.push(b);
        scene.noise_seed = 11 + k as u64;
        let frame = renderer.render(&scene);
        for (eye, data) in [(Eye::Left, &frame.left), (Eye::Right, &frame.right)] {
            let view = GrayView::new(1280, 720, data).unwrap();
            let found = detect_tags(&view, FAMILY, &TagDetectorConfig::default()).unwrap();
            assert_eq!(
                found.iter().map(|d| d.id).collect::<Vec<_>>(),
                vec![id],
                "{eye}"
            );
            let det = &found[0];
            // Compare in rectified pixels, where the edges are straight lines.
            let truth = rect
                .rectify_points(eye, &true_corners(&scene, &b, eye))
                .unwrap();
            let fits: Vec<_> = det
                .edges
                .iter()
                .map(|e| {
                    hp_stereo::detect::LineFit::fit(&rect.rectify_points(eye, e).unwrap()).unwrap()
                })
                .collect();
            let aruco = rect.rectify_points(eye, &det.corners).unwrap();
            for j in 0..4 {
                let p = fits[(j + 3) % 4].intersect(&fits[j]).unwrap();
                let t = truth[j];
                let e = (p.0 - t.0).hypot(p.1 - t.1);
                if slant_deg <= 30.0 {
                    worst_refined = worst_refined.max(e);
                } else {
                    worst_slanted = worst_slanted.max(e);
                }
                worst_aruco = worst_aruco.max((aruco[j].0 - t.0).hypot(aruco[j].1 - t.1));
            }
        }
    }
    eprintln!(
        "worst corner error: edge lines {worst_refined:.4} px (55°: {worst_slanted:.4} px), \
         aruco cornerSubPix {worst_aruco:.4} px"
    );
    // Measured: 0.042 px up to 30°, 0.11 px at 55° (its short edges hold few points);
    // aruco's cornerSubPix corners 0.14–1.4 px.
    assert!(worst_refined < 0.05, "corners off by {worst_refined} px");
    assert!(
        worst_slanted < 0.15,
        "corners at 55° off by {worst_slanted} px"
    );
}

#[test]
fn a_stereo_measurement_of_a_tag_holds_the_truth_within_its_sigma() {
    let mut scene = cell_with_tags(&[], 0.0);
    let c = tag_ahead_of_the_tip(&scene);
    let cam = scene.base_from_camera.translation.vector;
    let b = tag_block(scene.to_base(&c), &cam, 123, 0.016, 0.7, 40f64.to_radians());
    let true_normal =
        scene.base_from_camera.inverse().rotation * (b.base_from_face.rotation * Vector3::z());
    scene.blocks.push(b);
    let renderer = Renderer::new(&scene.rig);
    let measurer = StereoMeasurer::new(&scene.rig, tag_config(Some(123))).unwrap();
    let frames: Vec<_> = (0..5)
        .map(|k| {
            scene.noise_seed = 300 + k;
            renderer.render(&scene)
        })
        .collect();
    let m = measurer.measure(&frames).unwrap();
    let tip = scene.needle.unwrap().tip_camera_m;
    let e = m.delta_camera_m - (c - tip);
    let d2 = e.dot(&(m.delta_cov_camera_m2.try_inverse().unwrap() * e));
    eprintln!(
        "tag target-tip error {:.4} mm, σ {:.4} mm, d² {d2:.2}; target alone {:.4} mm (σ {:.4}), tip alone {:.4} mm (σ {:.4})",
        e.norm() * 1e3,
        m.sigma_m() * 1e3,
        (m.target.position_m - c).norm() * 1e3,
        m.target.cov_m2.trace().sqrt() * 1e3,
        (m.tip.position_m - tip).norm() * 1e3,
        m.tip.cov_m2.trace().sqrt() * 1e3,
    );
    assert_eq!(m.tag_id, Some(123));
    // Inside the 3-σ ellipsoid (d² < 14.16 for 3 degrees of freedom); the tag's point
    // alone inside its own and within 0.02 mm (the live tip's error dominates the vector).
    assert!(d2 < 14.16, "error {e:?} outside 3 σ (d² {d2})");
    let et = m.target.position_m - c;
    let dt2 = et.dot(&(m.target.cov_m2.try_inverse().unwrap() * et));
    assert!(dt2 < 14.16, "tag error {et:?} outside 3 σ (d² {dt2})");
    assert!(et.norm() < 0.02e-3, "tag error {} mm", et.norm() * 1e3);
    let n = m.target_normal.unwrap();
    let angle = n.dot(&true_normal).clamp(-1.0, 1.0).acos().to_degrees();
    eprintln!("normal error {angle:.3} deg");
    assert!(angle < 1.0, "normal off by {angle} deg");
}

#[test]
fn an_offset_target_lies_on_the_tag_plane_along_its_axes() {
    let mut scene = cell_with_tags(&[], 0.0);
    let c = tag_ahead_of_the_tip(&scene);
    let cam = scene.base_from_camera.translation.vector;
    let b = tag_block(scene.to_base(&c), &cam, 5, 0.016, 1.1, 25f64.to_radians());
    scene.blocks.push(b);
    let offset = [0.004, -0.003];
    let want_base = b.base_from_face * nalgebra::Point3::new(offset[0], offset[1], 0.0);
    let want = scene.to_camera(&want_base.coords);
    let mut target = TagTarget::centre(FAMILY, Some(5), 0.016);
    target.offset_m = offset;
    let cfg = MeasureConfig {
        target: TargetKind::Tag(target),
        ..MeasureConfig::default()
    };
    let measurer = StereoMeasurer::new(&scene.rig, cfg).unwrap();
    let frame = Renderer::new(&scene.rig).render(&scene);
    let m = measurer.measure_frame(&frame).unwrap();
    let err = (m.target.position_m - want).norm();
    eprintln!("offset target error {:.4} mm", err * 1e3);
    assert!(err < 0.05e-3, "offset target off by {} mm", err * 1e3);
    // An offset needs the tag's size.
    target.size_m = 0.0;
    let cfg = MeasureConfig {
        target: TargetKind::Tag(target),
        ..MeasureConfig::default()
    };
    let e = StereoMeasurer::new(&scene.rig, cfg)
        .unwrap()
        .measure_frame(&frame)
        .unwrap_err();
    assert!(e.to_string().contains("tag size"), "{e}");
}

#[test]
fn two_tags_in_view_are_told_apart_by_id() {
    let scene0 = cell_with_tags(&[], 0.0);
    let c = tag_ahead_of_the_tip(&scene0);
    let (a, b) = (
        c + Vector3::new(-0.018, 0.0, 0.0),
        c + Vector3::new(0.018, 0.0, 0.0),
    );
    let scene = cell_with_tags(&[(a, 3, 0.014), (b, 9, 0.014)], 0.0);
    let frame = Renderer::new(&scene.rig).render(&scene);
    for (id, want) in [(3, a), (9, b)] {
        let measurer = StereoMeasurer::new(&scene.rig, tag_config(Some(id))).unwrap();
        let m = measurer.measure_frame(&frame).unwrap();
        assert_eq!(m.tag_id, Some(id));
        let err = (m.target.position_m - want).norm();
        assert!(err < 0.1e-3, "tag {id} off by {} mm", err * 1e3);
    }
    // Without an id the two are ambiguous, and the error names them.
    let e = StereoMeasurer::new(&scene.rig, tag_config(None))
        .unwrap()
        .measure_frame(&frame)
        .unwrap_err();
    assert!(matches!(e, StereoError::TagIds { .. }), "{e}");
    let text = e.to_string();
    assert!(
        text.contains('3') && text.contains('9') && text.contains("tag id"),
        "{text}"
    );
    // An id not in view is not seen (never another tag taken for it).
    let e = StereoMeasurer::new(&scene.rig, tag_config(Some(4)))
        .unwrap()
        .measure_frame(&frame)
        .unwrap_err();
    assert!(
        matches!(
            e,
            StereoError::NotSeen {
                feature: hp_stereo::Feature::Tag,
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn a_frame_with_no_tag_reports_none() {
    // The cross and the needle, and a checkerboard: no tag anywhere.
    let mut scene = Scene::camera_only();
    let c = tag_ahead_of_the_tip(&scene);
    let cam = scene.base_from_camera.translation.vector;
    scene
        .blocks
        .push(TargetBlock::at(scene.to_base(&c)).facing(&cam, 0.3));
    let board_pose = scene.base_from_camera
        * Isometry3::from_parts(
            nalgebra::Translation3::new(-0.06, -0.05, 0.22),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        );
    scene.board = Some(Checkerboard::new(board_pose));
    let renderer = Renderer::new(&scene.rig);
    let measurer = StereoMeasurer::new(&scene.rig, tag_config(None)).unwrap();
    for seed in 0..3 {
        scene.noise_seed = 50 + seed;
        let frame = renderer.render(&scene);
        for data in [&frame.left, &frame.right] {
            let view = GrayView::new(1280, 720, data).unwrap();
            let found = detect_tags(&view, FAMILY, &TagDetectorConfig::default()).unwrap();
            assert!(
                found.is_empty(),
                "false tags {:?}",
                found.iter().map(|d| d.id).collect::<Vec<_>>()
            );
        }
        let e = measurer.measure_frame(&frame).unwrap_err();
        assert!(
            matches!(
                e,
                StereoError::NotSeen {
                    feature: hp_stereo::Feature::Tag,
                    ..
                }
            ),
            "{e}"
        );
    }
}

#[test]
fn a_world_with_a_tag_mark_renders_the_tag() {
    let text = "[tool]\nneedle_length_mm = 84.8\n[start]\nq_deg=[0,0,0,0,0,0]\n[[blocks]]\nid='b'\ntop_center_mm=[0,0,0]\nsize_mm=[40,40,10]\n[[blocks.targets]]\nid='t'\nkind='tag'\ntag_id=31\ntag_size_mm=20\n";
    let world = crate::world::World::from_toml(text, "t").unwrap();
    // The flange 150 mm above the tag, looking down at it (the camera's optical axis
    // along the flange's).
    let he = default_hand_eye();
    let camera_down = Isometry3::from_parts(
        nalgebra::Translation3::new(0.0, 0.0, 0.15),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
    );
    let flange = camera_down * he.inverse();
    let scene = crate::camera_link::scene(&world, &flange, 1);
    assert!(scene.blocks[0].tag.is_some());
    let frame = Renderer::new(&scene.rig).render(&scene);
    let view = GrayView::new(1280, 720, &frame.left).unwrap();
    let found = detect_tags(&view, FAMILY, &TagDetectorConfig::default()).unwrap();
    assert_eq!(found.iter().map(|d| d.id).collect::<Vec<_>>(), vec![31]);
}
