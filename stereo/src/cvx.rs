//! Small conversions between nalgebra / plain arrays and OpenCV matrices.

use nalgebra::{Matrix3, Vector3};
use opencv::core::{Mat, MatTraitConst, Point2d, Vector};

use crate::camera::Intrinsics;
use crate::Result;

/// A 3×3 f64 Mat.
pub fn mat33(m: &Matrix3<f64>) -> Result<Mat> {
    let rows = [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ];
    Ok(Mat::from_slice_2d(&rows)?)
}

/// A 3×1 f64 Mat.
pub fn mat31(v: &Vector3<f64>) -> Result<Mat> {
    Ok(Mat::from_slice_2d(&[[v.x], [v.y], [v.z]])?)
}

/// The 1×5 distortion Mat of an eye.
pub fn dist_mat(k: &Intrinsics) -> Result<Mat> {
    Ok(Mat::from_slice_2d(&[k.dist])?)
}

/// Element (r, c) of a Mat as f64, whatever its float depth.
pub fn at(m: &Mat, r: i32, c: i32) -> Result<f64> {
    Ok(if m.depth() == opencv::core::CV_32F {
        *m.at_2d::<f32>(r, c)? as f64
    } else {
        *m.at_2d::<f64>(r, c)?
    })
}

/// A 3×3 Mat into nalgebra.
pub fn matrix3(m: &Mat) -> Result<Matrix3<f64>> {
    let mut out = Matrix3::zeros();
    for r in 0..3 {
        for c in 0..3 {
            out[(r, c)] = at(m, r as i32, c as i32)?;
        }
    }
    Ok(out)
}

/// A 3×1 (or 1×3) Mat into nalgebra.
pub fn vector3(m: &Mat) -> Result<Vector3<f64>> {
    let get = |i: i32| {
        if m.rows() >= 3 {
            at(m, i, 0)
        } else {
            at(m, 0, i)
        }
    };
    Ok(Vector3::new(get(0)?, get(1)?, get(2)?))
}

/// Points as an OpenCV vector.
pub fn points2d(p: &[(f64, f64)]) -> Vector<Point2d> {
    p.iter().map(|&(x, y)| Point2d::new(x, y)).collect()
}

/// Intrinsics from a camera matrix and distortion Mat.
pub fn intrinsics(k: &Mat, d: &Mat) -> Result<Intrinsics> {
    let mut dist = [0.0; 5];
    let n = (d.rows() * d.cols()).min(5);
    for (i, v) in dist.iter_mut().enumerate().take(n as usize) {
        *v = if d.rows() == 1 {
            at(d, 0, i as i32)?
        } else {
            at(d, i as i32, 0)?
        };
    }
    Ok(Intrinsics {
        fx: at(k, 0, 0)?,
        fy: at(k, 1, 1)?,
        cx: at(k, 0, 2)?,
        cy: at(k, 1, 2)?,
        dist,
    })
}
