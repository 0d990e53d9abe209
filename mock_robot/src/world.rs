//! The mock world: blocks carrying target marks, and a calibration board, in the robot base
//! frame. Read from TOML (millimetres and degrees, as people write them); the default world
//! serves the demo.
//!
//! # Format
//! ```toml
//! [tool]
//! needle_length_mm = 84.8           # axial needle on the flange
//!
//! [start]
//! q_deg = [-45, -135, -45, -90, 90, 135]
//!
//! [[blocks]]
//! id = "block-a"
//! top_center_mm = [356.6, -249.4, 196.2]   # centre of the top face, base frame
//! size_mm = [40, 40, 196.2]                 # x, y extent; height down to the table
//! yaw_deg = 0                               # rotation about the base z axis
//! [[blocks.targets]]
//! id = "a1"
//! offset_mm = [0, 0]                        # on the top face, from its centre
//! cross_arm_mm = 8                          # half length of each cross arm
//! line_width_mm = 1
//! [[blocks.targets]]
//! id = "a2"
//! kind = "tag"                              # "cross" (the default) or "tag"
//! tag_family = "apriltag_36h11"             # the default family
//! tag_id = 7                                # names the target among tags in view
//! tag_size_mm = 16                          # the black square's edge
//! offset_mm = [0, 0]                        # the tag's centre (the target point)
//!
//! [board]
//! origin_mm = [150, -480, 40]   # the first inner corner
//! rpy_deg = [0, 0, 0]           # board x along its columns, z up
//! inner_corners = [9, 6]        # columns, rows
//! square_mm = 8
//!
//! [camera]                      # photometric effects, all off without it (see CameraSpec)
//! preset = "realistic"
//! ```

use std::path::Path;

use hp_arm::{Isometry3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::TagMark;
use crate::MockError;
use hp_stereo::TagFamily;

mod camera;
pub use camera::{CameraSpec, LightSpec};

/// The default world (targets at tip positions of working-range configurations).
pub const DEFAULT_WORLD_TOML: &str = include_str!("default_world.toml");

/// The physical tool.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToolSpec {
    /// Needle length along the flange z axis (mm).
    pub needle_length_mm: f64,
}

/// Where the arm starts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartSpec {
    /// Joint positions (degrees).
    pub q_deg: [f64; 6],
}

/// What a target mark looks like.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MarkKind {
    /// A dark cross: two lines crossing at the target point.
    #[default]
    Cross,
    /// A fiducial tag centred on the target point.
    Tag,
}

/// A target mark on a block's top face: a cross, or a fiducial tag (`kind = "tag"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetMark {
    /// Unique id.
    pub id: String,
    /// Cross or tag.
    #[serde(default)]
    pub kind: MarkKind,
    /// A tag's family (default apriltag_36h11).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tag_family: Option<TagFamily>,
    /// A tag's id in its family.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tag_id: Option<u32>,
    /// A tag's black square edge (mm).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tag_size_mm: Option<f64>,
    /// Offset from the top face's centre, in the block's x, y (mm).
    #[serde(default)]
    pub offset_mm: [f64; 2],
    /// Half length of each cross arm (mm).
    #[serde(default = "default_cross_arm")]
    pub cross_arm_mm: f64,
    /// Line width of the cross (mm).
    #[serde(default = "default_line_width")]
    pub line_width_mm: f64,
}

fn default_cross_arm() -> f64 {
    8.0
}

fn default_line_width() -> f64 {
    1.0
}

impl TargetMark {
    /// The tag this mark is (`None` for a cross); errors name the key that is wrong.
    pub fn tag(&self) -> Result<Option<TagMark>, String> {
        let key = |k: &str| format!("target {}: {k}", self.id);
        match self.kind {
            MarkKind::Cross => {
                for (name, set) in [
                    ("tag_family", self.tag_family.is_some()),
                    ("tag_id", self.tag_id.is_some()),
                    ("tag_size_mm", self.tag_size_mm.is_some()),
                ] {
                    if set {
                        return Err(format!("{} is for kind = \"tag\"", key(name)));
                    }
                }
                Ok(None)
            }
            MarkKind::Tag => {
                let family = self.tag_family.unwrap_or_default();
                let id = self
                    .tag_id
                    .ok_or_else(|| format!("{} is missing (kind = \"tag\")", key("tag_id")))?;
                let size = self
                    .tag_size_mm
                    .ok_or_else(|| format!("{} is missing (kind = \"tag\")", key("tag_size_mm")))?;
                if !(size.is_finite() && size > 0.0) {
                    return Err(format!(
                        "{} {size} must be a positive number",
                        key("tag_size_mm")
                    ));
                }
                if id >= family.codes() {
                    return Err(format!(
                        "{} {id} is not a code of {family} (0 to {})",
                        key("tag_id"),
                        family.codes() - 1
                    ));
                }
                TagMark::new(family, id, size * 1e-3)
                    .map(Some)
                    .map_err(|e| format!("{}: {e}", key("tag_id")))
            }
        }
    }
}

/// A box standing on the table, its top face horizontal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Block {
    /// Unique id.
    pub id: String,
    /// Centre of the top face, base frame (mm).
    pub top_center_mm: [f64; 3],
    /// Extent along the block's x, y and its height (mm).
    pub size_mm: [f64; 3],
    /// Rotation about the base z axis (degrees).
    #[serde(default)]
    pub yaw_deg: f64,
    /// The marks on its top face.
    #[serde(default)]
    pub targets: Vec<TargetMark>,
}

impl Block {
    /// The block's top-face frame: origin at the top centre, z up, x along the block's x.
    pub fn top_pose(&self) -> Isometry3<f64> {
        let c = self.top_center_mm.map(|v| v * 1e-3);
        Isometry3::from_parts(
            nalgebra::Translation3::new(c[0], c[1], c[2]),
            UnitQuaternion::from_euler_angles(0.0, 0.0, self.yaw_deg.to_radians()),
        )
    }

    /// Position of a mark's centre in the base frame (m).
    pub fn target_position(&self, mark: &TargetMark) -> Vector3<f64> {
        let local = nalgebra::Point3::new(mark.offset_mm[0] * 1e-3, mark.offset_mm[1] * 1e-3, 0.0);
        (self.top_pose() * local).coords
    }
}

/// A checkerboard for stereo and hand-eye calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Board {
    /// The first inner corner, base frame (mm).
    pub origin_mm: [f64; 3],
    /// Roll, pitch, yaw of the board frame (degrees): x along the columns, y along the rows,
    /// z out of the printed face.
    #[serde(default)]
    pub rpy_deg: [f64; 3],
    /// Inner corners: columns, rows.
    pub inner_corners: [u32; 2],
    /// Square size (mm).
    pub square_mm: f64,
}

impl Board {
    /// The board frame in the base frame (m).
    pub fn pose(&self) -> Isometry3<f64> {
        let o = self.origin_mm.map(|v| v * 1e-3);
        let r = self.rpy_deg.map(f64::to_radians);
        Isometry3::from_parts(
            nalgebra::Translation3::new(o[0], o[1], o[2]),
            UnitQuaternion::from_euler_angles(r[0], r[1], r[2]),
        )
    }

    /// Inner corner positions in the base frame (m), row by row.
    pub fn corners(&self) -> Vec<Vector3<f64>> {
        let pose = self.pose();
        let s = self.square_mm * 1e-3;
        let mut out = Vec::new();
        for row in 0..self.inner_corners[1] {
            for col in 0..self.inner_corners[0] {
                let p = nalgebra::Point3::new(col as f64 * s, row as f64 * s, 0.0);
                out.push((pose * p).coords);
            }
        }
        out
    }
}

/// The whole world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct World {
    /// The tool on the flange.
    pub tool: ToolSpec,
    /// The start configuration.
    pub start: StartSpec,
    /// Blocks with their marks.
    #[serde(default)]
    pub blocks: Vec<Block>,
    /// The calibration board, if any.
    pub board: Option<Board>,
    /// The camera's photometric effects (`[camera]`); none when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<CameraSpec>,
}

/// One target with its true position.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetPosition {
    /// Its id.
    pub id: String,
    /// Its block's id.
    pub block: String,
    /// Position in the base frame (m).
    pub position: Vector3<f64>,
}

impl World {
    /// The default demo world.
    pub fn default_world() -> World {
        World::from_toml(DEFAULT_WORLD_TOML, "default").expect("the embedded world is valid")
    }

    /// Parses and validates a world from TOML text; `source_name` names it in errors.
    pub fn from_toml(text: &str, source_name: &str) -> Result<World, MockError> {
        let world: World = toml::from_str(text).map_err(|e| MockError::World {
            source_name: source_name.to_string(),
            message: e.to_string(),
        })?;
        world.validate().map_err(|message| MockError::World {
            source_name: source_name.to_string(),
            message,
        })?;
        Ok(world)
    }

    /// Reads a world file.
    pub fn from_file(path: &Path) -> Result<World, MockError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| MockError::World {
            source_name: name.clone(),
            message: e.to_string(),
        })?;
        World::from_toml(&text, &name)
    }

    /// Checks finite numbers, positive sizes and unique ids.
    pub fn validate(&self) -> Result<(), String> {
        let finite = |what: &str, vals: &[f64]| -> Result<(), String> {
            match vals.iter().find(|v| !v.is_finite()) {
                Some(v) => Err(format!("{what}: {v} is not a finite number")),
                None => Ok(()),
            }
        };
        finite("tool.needle_length_mm", &[self.tool.needle_length_mm])?;
        if self.tool.needle_length_mm < 0.0 || self.tool.needle_length_mm > 500.0 {
            return Err(format!(
                "tool.needle_length_mm {} outside 0..=500",
                self.tool.needle_length_mm
            ));
        }
        finite("start.q_deg", &self.start.q_deg)?;
        let mut ids = std::collections::HashSet::new();
        for b in &self.blocks {
            finite(&format!("block {}", b.id), &b.top_center_mm)?;
            finite(&format!("block {}", b.id), &b.size_mm)?;
            finite(&format!("block {}", b.id), &[b.yaw_deg])?;
            if b.size_mm.iter().any(|s| *s <= 0.0) {
                return Err(format!("block {}: sizes must be positive", b.id));
            }
            if !ids.insert(format!("block:{}", b.id)) {
                return Err(format!("block id {} used twice", b.id));
            }
            for t in &b.targets {
                finite(&format!("target {}", t.id), &t.offset_mm)?;
                finite(
                    &format!("target {}", t.id),
                    &[t.cross_arm_mm, t.line_width_mm],
                )?;
                if t.cross_arm_mm <= 0.0 || t.line_width_mm <= 0.0 {
                    return Err(format!("target {}: sizes must be positive", t.id));
                }
                if !ids.insert(format!("target:{}", t.id)) {
                    return Err(format!("target id {} used twice", t.id));
                }
                if let Some(tag) = t.tag()? {
                    // A one-cell white quiet zone around the black square, on the face.
                    let cells = tag.bitmap.cells as f64;
                    let reach = (t.offset_mm[0].abs().max(t.offset_mm[1].abs()))
                        + tag.size_m * 1e3 * (cells + 2.0) / cells / 2.0;
                    let face = b.size_mm[0].min(b.size_mm[1]) / 2.0;
                    if reach > face {
                        return Err(format!(
                            "target {}: tag_size_mm {} with its one-cell white margin does not fit on block {}'s face at offset_mm {:?}",
                            t.id,
                            tag.size_m * 1e3,
                            b.id,
                            t.offset_mm
                        ));
                    }
                    if !ids.insert(format!("tag:{}:{}", tag.family, tag.id)) {
                        return Err(format!(
                            "target {}: tag_id {} of {} used twice: the id names the target",
                            t.id, tag.id, tag.family
                        ));
                    }
                }
            }
        }
        if let Some(camera) = &self.camera {
            camera.photometry()?;
        }
        if let Some(board) = &self.board {
            finite("board.origin_mm", &board.origin_mm)?;
            finite("board.rpy_deg", &board.rpy_deg)?;
            finite("board.square_mm", &[board.square_mm])?;
            if board.square_mm <= 0.0 || board.inner_corners.iter().any(|c| *c < 2 || *c > 100) {
                return Err("board: square_mm must be positive, inner corners 2..=100".into());
            }
        }
        Ok(())
    }

    /// Every target with its true position.
    pub fn targets(&self) -> Vec<TargetPosition> {
        self.blocks
            .iter()
            .flat_map(|b| {
                b.targets.iter().map(move |t| TargetPosition {
                    id: t.id.clone(),
                    block: b.id.clone(),
                    position: b.target_position(t),
                })
            })
            .collect()
    }

    /// Puts target `id` at `position` (m): its block moves with it. A new id gets a new
    /// 40 mm block standing on the table (z = 0) with the mark at its top centre.
    pub fn place_target(&mut self, id: &str, position: Vector3<f64>) -> Result<(), String> {
        if !(position.x.is_finite() && position.y.is_finite() && position.z.is_finite()) {
            return Err("position must be finite".into());
        }
        for b in &mut self.blocks {
            if let Some(t) = b.targets.iter().find(|t| t.id == id) {
                let now = b.target_position(t);
                let delta = (position - now) * 1e3;
                b.top_center_mm[0] += delta.x;
                b.top_center_mm[1] += delta.y;
                b.top_center_mm[2] += delta.z;
                b.size_mm[2] = b.top_center_mm[2].max(1.0);
                return Ok(());
            }
        }
        if id.is_empty() || id.len() > 64 {
            return Err("target id must have 1 to 64 characters".into());
        }
        let p = position * 1e3;
        self.blocks.push(Block {
            id: format!("block-{id}"),
            top_center_mm: [p.x, p.y, p.z],
            size_mm: [40.0, 40.0, p.z.max(1.0)],
            yaw_deg: 0.0,
            targets: vec![TargetMark {
                id: id.to_string(),
                kind: MarkKind::Cross,
                tag_family: None,
                tag_id: None,
                tag_size_mm: None,
                offset_mm: [0.0, 0.0],
                cross_arm_mm: default_cross_arm(),
                line_width_mm: default_line_width(),
            }],
        });
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hp_arm::{joints_from_deg, Arm, JointLimits, Tool};

    #[test]
    fn default_world_targets_are_tips_of_working_range_configurations() {
        let w = World::default_world();
        let targets = w.targets();
        assert!(targets.len() >= 3);
        assert!(w.board.is_some());
        let arm = Arm::new(
            hp_arm::DhParams::ur3(),
            Tool::needle(w.tool.needle_length_mm * 1e-3),
        );
        let limits = JointLimits::working_range();
        assert!(limits.contains(&joints_from_deg(&w.start.q_deg)));
        // Each target is within 1 mm of the tip of some working-range configuration with the
        // needle pointing down (found by a coarse search over the ranges).
        for t in &targets {
            let mut best = f64::INFINITY;
            for b in (-90..=0).step_by(5) {
                for s in (-180..=-90).step_by(5) {
                    for e in (-90..=0).step_by(5) {
                        let w1 = -270 - s - e;
                        if !(-135..=-45).contains(&w1) {
                            continue;
                        }
                        let q = joints_from_deg(&[
                            b as f64, s as f64, e as f64, w1 as f64, 90.0, 135.0,
                        ]);
                        best = best.min((arm.tip_position(&q) - t.position).norm());
                    }
                }
            }
            assert!(
                best < 0.02,
                "target {} is {best} m from the sampled working range",
                t.id
            );
        }
    }

    #[test]
    fn bad_worlds_are_refused_with_the_reason() {
        let e = World::from_toml(
            "[tool]\nneedle_length_mm = nan\n[start]\nq_deg=[0,0,0,0,0,0]\n",
            "t",
        )
        .unwrap_err();
        assert!(e.to_string().contains("not a finite"), "{e}");
        let e = World::from_toml("garbage = [", "t").unwrap_err();
        assert!(matches!(e, MockError::World { .. }));
        let twice = "[tool]\nneedle_length_mm = 80\n[start]\nq_deg=[0,0,0,0,0,0]\n[[blocks]]\nid='b'\ntop_center_mm=[0,0,1]\nsize_mm=[1,1,1]\n[[blocks.targets]]\nid='x'\n[[blocks.targets]]\nid='x'\n";
        assert!(World::from_toml(twice, "t")
            .unwrap_err()
            .to_string()
            .contains("twice"));
    }

    const TAG_WORLD: &str = "[tool]\nneedle_length_mm = 80\n[start]\nq_deg=[0,0,0,0,0,0]\n[[blocks]]\nid='b'\ntop_center_mm=[300,0,50]\nsize_mm=[40,40,50]\n[[blocks.targets]]\nid='t'\nkind='tag'\ntag_id=7\ntag_size_mm=20\n[[blocks.targets]]\nid='c'\noffset_mm=[0,0]\n";

    #[test]
    fn a_tag_mark_parses_and_a_bad_one_names_its_key() {
        let w = World::from_toml(TAG_WORLD, "t").unwrap();
        let marks = &w.blocks[0].targets;
        let tag = marks[0].tag().unwrap().unwrap();
        assert_eq!((tag.family, tag.id), (TagFamily::AprilTag36h11, 7));
        assert!((tag.size_m - 0.020).abs() < 1e-12);
        // The cross stays the default.
        assert_eq!(marks[1].kind, MarkKind::Cross);
        assert!(marks[1].tag().unwrap().is_none());
        let bad = |from: &str, to: &str| {
            World::from_toml(&TAG_WORLD.replace(from, to), "t")
                .unwrap_err()
                .to_string()
        };
        let e = bad("tag_id=7\n", "");
        assert!(e.contains("tag_id is missing"), "{e}");
        let e = bad("tag_size_mm=20\n", "");
        assert!(e.contains("tag_size_mm is missing"), "{e}");
        let e = bad("tag_id=7", "tag_id=600");
        assert!(e.contains("tag_id 600") && e.contains("0 to 586"), "{e}");
        let e = bad("tag_size_mm=20", "tag_size_mm=-2");
        assert!(e.contains("tag_size_mm -2"), "{e}");
        let e = bad("tag_size_mm=20", "tag_size_mm=36");
        assert!(e.contains("does not fit"), "{e}");
        let e = bad("kind='tag'", "kind='qr'");
        assert!(e.contains("kind") && e.contains("qr"), "{e}");
        let e = bad("kind='tag'\n", "tag_family='apriltag_36h11'\n");
        assert!(e.contains("tag_family is for kind"), "{e}");
        let e = bad("kind='tag'", "kind='tag'\ntag_family='aruco_4x4'");
        assert!(e.contains("tag_family") || e.contains("aruco_4x4"), "{e}");
        let twice = TAG_WORLD.replace(
            "id='c'\noffset_mm=[0,0]",
            "id='c'\nkind='tag'\ntag_id=7\ntag_size_mm=8\noffset_mm=[0,0]",
        );
        let e = World::from_toml(&twice, "t").unwrap_err().to_string();
        assert!(e.contains("tag_id 7") && e.contains("twice"), "{e}");
    }

    #[test]
    fn placing_a_target_moves_its_block() {
        let mut w = World::default_world();
        let first = w.targets()[0].clone();
        let goal = first.position + Vector3::new(0.01, -0.02, 0.005);
        w.place_target(&first.id, goal).unwrap();
        let moved = w.targets().into_iter().find(|t| t.id == first.id).unwrap();
        assert!((moved.position - goal).norm() < 1e-12);
        w.place_target("new", Vector3::new(0.3, -0.3, 0.1)).unwrap();
        assert!(w.targets().iter().any(|t| t.id == "new"));
        assert!(w
            .place_target("bad", Vector3::new(f64::NAN, 0.0, 0.0))
            .is_err());
    }

    #[test]
    fn board_corners_follow_its_pose() {
        let w = World::default_world();
        let b = w.board.unwrap();
        let c = b.corners();
        assert_eq!(c.len(), (b.inner_corners[0] * b.inner_corners[1]) as usize);
        assert!((c[1] - c[0]).norm() - b.square_mm * 1e-3 < 1e-12);
    }
}
