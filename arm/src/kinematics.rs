//! Forward kinematics and the position Jacobian, as pure functions of q.
//!
//! The hot path works on plain 3×4 arrays with the link twists' sines and cosines
//! precomputed: the learner and the lattice search call it millions of times.

use nalgebra::{Isometry3, Matrix3, Matrix3x6, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::{DhParams, Joints, Tool};

/// A rigid 3×4 transform [R | p], row-major.
type Frame = [[f64; 4]; 3];

const IDENTITY: Frame = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
];

/// A kinematic model: a DH table and a tool. Cheap to copy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arm {
    dh: DhParams,
    tool: Tool,
    cos_alpha: [f64; 6],
    sin_alpha: [f64; 6],
    tip: [f64; 3],
}

impl Arm {
    /// A model of `dh` carrying `tool`.
    pub fn new(dh: DhParams, tool: Tool) -> Self {
        let t = tool.tip_offset();
        Arm {
            dh,
            tool,
            cos_alpha: dh.alpha.map(f64::cos),
            sin_alpha: dh.alpha.map(f64::sin),
            tip: [t.x, t.y, t.z],
        }
    }

    /// The DH table.
    pub fn dh(&self) -> &DhParams {
        &self.dh
    }

    /// The tool.
    pub fn tool(&self) -> &Tool {
        &self.tool
    }

    /// The same arm with another tool.
    pub fn with_tool(&self, tool: Tool) -> Arm {
        Arm::new(self.dh, tool)
    }

    /// Frame i in the base frame after link i (0-based), for every link.
    fn chain(&self, q: &Joints, frames: &mut [Frame; 6]) {
        let mut t = IDENTITY;
        for (i, frame) in frames.iter_mut().enumerate() {
            t = compose(&t, &self.link(i, q[i]));
            *frame = t;
        }
    }

    #[inline(always)]
    fn link(&self, i: usize, q: f64) -> Frame {
        let (st, ct) = (q + self.dh.theta[i]).sin_cos();
        let (ca, sa) = (self.cos_alpha[i], self.sin_alpha[i]);
        let (a, d) = (self.dh.a[i], self.dh.d[i]);
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
        ]
    }

    #[inline(always)]
    fn flange_frame(&self, q: &Joints) -> Frame {
        let mut t = self.link(0, q[0]);
        for (i, qi) in q.iter().enumerate().skip(1) {
            t = compose(&t, &self.link(i, *qi));
        }
        t
    }

    /// Flange pose in the base frame.
    pub fn flange_pose(&self, q: &Joints) -> Isometry3<f64> {
        to_isometry(&self.flange_frame(q))
    }

    /// Tool tip pose in the base frame.
    pub fn tip_pose(&self, q: &Joints) -> Isometry3<f64> {
        self.flange_pose(q) * self.tool.flange_to_tip
    }

    /// The direction the tool points (the tip frame's z axis, along an axial needle), base
    /// frame: what a reach that holds the needle pointing down constrains.
    pub fn tip_axis(&self, q: &Joints) -> Vector3<f64> {
        let t = self.flange_frame(q);
        let z = self.tool.flange_to_tip.rotation * Vector3::z();
        Vector3::new(
            t[0][0] * z.x + t[0][1] * z.y + t[0][2] * z.z,
            t[1][0] * z.x + t[1][1] * z.y + t[1][2] * z.z,
            t[2][0] * z.x + t[2][1] * z.y + t[2][2] * z.z,
        )
    }

    /// Flange centre in the base frame (m).
    pub fn flange_position(&self, q: &Joints) -> Vector3<f64> {
        let t = self.flange_frame(q);
        Vector3::new(t[0][3], t[1][3], t[2][3])
    }

    /// Tool tip position in the base frame (m): the hot path of the forward model.
    #[inline]
    pub fn tip_position(&self, q: &Joints) -> Vector3<f64> {
        let t = self.flange_frame(q);
        apply(&t, &self.tip)
    }

    /// The joint axes in the base frame, as columns: the angular velocity of the flange (and
    /// of the tool) per unit rate of each joint.
    pub(crate) fn joint_axes(&self, q: &Joints) -> Matrix3x6<f64> {
        let mut frames = [IDENTITY; 6];
        self.chain(q, &mut frames);
        let mut axes = Matrix3x6::zeros();
        axes.set_column(0, &Vector3::z());
        for i in 1..6 {
            let f = &frames[i - 1];
            axes.set_column(i, &Vector3::new(f[0][2], f[1][2], f[2][2]));
        }
        axes
    }

    /// The 3×6 position Jacobian of the tool tip, d(tip)/dq, in the base frame.
    pub fn position_jacobian(&self, q: &Joints) -> Matrix3x6<f64> {
        let mut frames = [IDENTITY; 6];
        self.chain(q, &mut frames);
        let tip = apply(&frames[5], &self.tip);
        let mut jac = Matrix3x6::zeros();
        for i in 0..6 {
            // Joint i turns about z of frame i-1 (frame -1 = base).
            let (z, o) = if i == 0 {
                (Vector3::z(), Vector3::zeros())
            } else {
                let f = &frames[i - 1];
                (
                    Vector3::new(f[0][2], f[1][2], f[2][2]),
                    Vector3::new(f[0][3], f[1][3], f[2][3]),
                )
            };
            jac.set_column(i, &z.cross(&(tip - o)));
        }
        jac
    }
}

impl Default for Arm {
    /// A nominal UR3 with the default needle.
    fn default() -> Self {
        Arm::new(DhParams::ur3(), Tool::default())
    }
}

#[inline(always)]
fn compose(a: &Frame, b: &Frame) -> Frame {
    let mut out = [[0.0; 4]; 3];
    for r in 0..3 {
        for c in 0..4 {
            out[r][c] = a[r][0] * b[0][c] + a[r][1] * b[1][c] + a[r][2] * b[2][c];
        }
        out[r][3] += a[r][3];
    }
    out
}

#[inline(always)]
fn apply(t: &Frame, p: &[f64; 3]) -> Vector3<f64> {
    Vector3::new(
        t[0][0] * p[0] + t[0][1] * p[1] + t[0][2] * p[2] + t[0][3],
        t[1][0] * p[0] + t[1][1] * p[1] + t[1][2] * p[2] + t[1][3],
        t[2][0] * p[0] + t[2][1] * p[1] + t[2][2] * p[2] + t[2][3],
    )
}

fn to_isometry(t: &Frame) -> Isometry3<f64> {
    let r = Matrix3::new(
        t[0][0], t[0][1], t[0][2], t[1][0], t[1][1], t[1][2], t[2][0], t[2][1], t[2][2],
    );
    Isometry3::from_parts(
        Translation3::new(t[0][3], t[1][3], t[2][3]),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
    )
}

impl Arm {
    /// Distance of the tool tip from the wrist 2 axis (m). For an axial tool it is the same in
    /// every configuration (d6 + needle length), which makes it the lever of the minimum
    /// displacement: 166.7 mm for a UR3 with the default needle.
    pub fn wrist2_lever_m(&self) -> f64 {
        let q = [0.0; 6];
        let mut frames = [IDENTITY; 6];
        self.chain(&q, &mut frames);
        let f = &frames[3];
        let axis = Vector3::new(f[0][2], f[1][2], f[2][2]);
        let origin = Vector3::new(f[0][3], f[1][3], f[2][3]);
        let r = apply(&frames[5], &self.tip) - origin;
        (r - axis * axis.dot(&r)).norm()
    }
}
