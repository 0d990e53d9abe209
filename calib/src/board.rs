//! Checkerboard corners: `findChessboardCornersSB`, then `cornerSubPix`.

use opencv::calib3d;
use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, TermCriteria_Type, Vector};
use opencv::imgproc;
use serde::{Deserialize, Serialize};

use crate::Result;

/// The calibration board: inner corners and square size.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BoardSpec {
    /// Inner corners along a row (OpenCV's pattern width).
    pub inner_cols: u32,
    /// Inner corners along a column.
    pub inner_rows: u32,
    /// Side of a square (m).
    pub square_m: f64,
}

impl Default for BoardSpec {
    /// The mock cell's board: 10 × 7 squares of 8 mm (9 × 6 inner corners).
    fn default() -> Self {
        BoardSpec {
            inner_cols: 9,
            inner_rows: 6,
            square_m: 0.008,
        }
    }
}

impl BoardSpec {
    /// Inner corners in the board frame (m), in OpenCV's row-major order. The first
    /// corner is one square in from the pattern's outer corner on both axes.
    pub fn object_points(&self) -> Vector<Point3f> {
        (1..=self.inner_rows)
            .flat_map(|j| (1..=self.inner_cols).map(move |i| (i, j)))
            .map(|(i, j)| {
                Point3f::new(
                    (i as f64 * self.square_m) as f32,
                    (j as f64 * self.square_m) as f32,
                    0.0,
                )
            })
            .collect()
    }

    /// Number of inner corners.
    pub fn len(&self) -> usize {
        (self.inner_cols * self.inner_rows) as usize
    }

    /// True for a board without corners.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Finds the board's inner corners in one 8-bit grey image, refined to sub-pixel.
/// `None` when the board is not (fully) visible.
pub fn find_corners(
    width: u32,
    height: u32,
    data: &[u8],
    board: &BoardSpec,
) -> Result<Option<Vector<Point2f>>> {
    let img = Mat::new_rows_cols_with_data(height as i32, width as i32, data)?;
    let pattern = Size::new(board.inner_cols as i32, board.inner_rows as i32);
    // The search is slow on big images (~0.6 s at HD720): search at half size when the
    // image is large, then refine at full size with cornerSubPix.
    let scale = if width > 800 { 2 } else { 1 };
    let mut corners: Vector<Point2f> = Vector::new();
    let found = if scale == 1 {
        calib3d::find_chessboard_corners_sb(
            &img,
            pattern,
            &mut corners,
            calib3d::CALIB_CB_NORMALIZE_IMAGE | calib3d::CALIB_CB_ACCURACY,
        )?
    } else {
        let mut small = Mat::default();
        imgproc::resize(
            &img,
            &mut small,
            Size::new((width / 2) as i32, (height / 2) as i32),
            0.0,
            0.0,
            imgproc::INTER_AREA,
        )?;
        let mut c: Vector<Point2f> = Vector::new();
        let ok = calib3d::find_chessboard_corners_sb(
            &small,
            pattern,
            &mut c,
            calib3d::CALIB_CB_NORMALIZE_IMAGE,
        )?;
        // A small-image pixel centre i maps to full-image 2i + 0.5.
        corners = c
            .iter()
            .map(|p| Point2f::new(2.0 * p.x + 0.5, 2.0 * p.y + 0.5))
            .collect();
        ok
    };
    if !found || corners.len() != board.len() {
        return Ok(None);
    }
    // Window: half the smallest corner spacing, at most 5 px (11 × 11).
    let mut spacing = f32::MAX;
    for k in 1..corners.len() {
        if k % board.inner_cols as usize == 0 {
            continue;
        }
        let (a, b) = (corners.get(k - 1)?, corners.get(k)?);
        spacing = spacing.min(((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt());
    }
    let half = ((spacing * 0.4) as i32).clamp(2, 5);
    let criteria = TermCriteria::new(
        TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
        100,
        1e-4,
    )?;
    imgproc::corner_sub_pix(
        &img,
        &mut corners,
        Size::new(half, half),
        Size::new(-1, -1),
        criteria,
    )?;
    Ok(Some(corners))
}
