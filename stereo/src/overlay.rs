//! The detection drawn on the eyes: what [`Evidence`] holds, in colour on a copy of each
//! raw image, with the measurement written in the corner. For `hpctl camera snapshot`
//! and anything else a person looks at (a recording's frames).
//!
//! | what | how |
//! | --- | --- |
//! | bright regions searched | thin cyan boxes; the search circle (a hint) in cyan |
//! | cross candidates | orange rings; red where refinement refused one |
//! | points found on the two lines | small yellow dots |
//! | the lines fitted to them | green |
//! | the chosen mark centre | a magenta cross |
//! | the needle tip | red when the live tip was used, dim red when it was not; the calibrated tip a blue diamond |
//! | the rectified rows | the other eye's mark row in light green, its tip row in pink |
//!
//! Text uses OpenCV's Hershey fonts (ASCII only): "1-sigma", "-" for minus.

use std::path::Path;

use opencv::core::{Mat, Point, Scalar, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};

use crate::detect::LineFit;
use crate::evidence::{EpipolarRows, Evidence};
use crate::{write_atomically, Eye, Result, StereoError, StereoFrame};

/// Colours (BGR) of the overlay, named for the tests and the legend.
pub mod colour {
    /// Bright regions searched and the search circle.
    pub const SEARCH: [f64; 3] = [255.0, 255.0, 0.0];
    /// Cross candidates (rings that crossed four dark arms).
    pub const CANDIDATE: [f64; 3] = [0.0, 140.0, 255.0];
    /// A candidate refinement refused.
    pub const REFUSED: [f64; 3] = [0.0, 0.0, 200.0];
    /// Points found on the mark's lines.
    pub const LINE_POINTS: [f64; 3] = [0.0, 230.0, 255.0];
    /// The lines fitted to them.
    pub const LINE_FIT: [f64; 3] = [0.0, 210.0, 0.0];
    /// The chosen mark centre.
    pub const CENTRE: [f64; 3] = [255.0, 0.0, 255.0];
    /// The live needle tip (used).
    pub const TIP_LIVE: [f64; 3] = [0.0, 0.0, 255.0];
    /// The live needle tip found but not used.
    pub const TIP_UNUSED: [f64; 3] = [80.0, 80.0, 160.0];
    /// The calibrated tip.
    pub const TIP_CALIBRATED: [f64; 3] = [255.0, 120.0, 0.0];
    /// The mark's rectified row from the other eye.
    pub const TARGET_ROW: [f64; 3] = [140.0, 255.0, 140.0];
    /// The tip's rectified row from the other eye.
    pub const TIP_ROW: [f64; 3] = [200.0, 130.0, 255.0];
    /// Text.
    pub const TEXT: [f64; 3] = [255.0, 255.0, 255.0];
    /// Text about a failure.
    pub const ERROR: [f64; 3] = [80.0, 80.0, 255.0];
}

fn scalar(c: [f64; 3]) -> Scalar {
    Scalar::new(c[0], c[1], c[2], 0.0)
}

fn pt(p: (f64, f64)) -> Point {
    Point::new(p.0.round() as i32, p.1.round() as i32)
}

/// One eye of `frame` as an 8-bit grey image (the plain snapshot).
pub fn gray(frame: &StereoFrame, eye: Eye) -> Result<Mat> {
    let data = frame.eye(eye);
    let (w, h) = (frame.width as usize, frame.height as usize);
    if data.len() != w * h {
        return Err(StereoError::NoFrame(format!(
            "the {eye} eye has {} bytes for {w}x{h}",
            data.len()
        )));
    }
    Ok(Mat::new_rows_cols_with_data(h as i32, w as i32, data)?.try_clone()?)
}

/// Writes `img` as a PNG, atomically (temporary file, then rename).
pub fn write_png(img: &Mat, path: &Path) -> Result<()> {
    let mut buf: Vector<u8> = Vector::new();
    if !imgcodecs::imencode(".png", img, &mut buf, &Vector::new())? {
        return Err(StereoError::NoFrame(format!(
            "OpenCV could not encode {} as PNG",
            path.display()
        )));
    }
    write_atomically(path, buf.as_slice())
}

/// Both eyes of `frame` in colour with `evidence` drawn on them; `caption` (the frame's
/// name) heads the corner text.
pub fn draw(frame: &StereoFrame, evidence: &Evidence, caption: &str) -> Result<[Mat; 2]> {
    let left = draw_eye(frame, evidence, Eye::Left, caption)?;
    let right = draw_eye(frame, evidence, Eye::Right, caption)?;
    Ok([left, right])
}

/// Line width and font scale for an image `h` px high (tuned at 720).
struct Pen {
    scale: f64,
}

impl Pen {
    fn width(&self, w: f64) -> i32 {
        (w * self.scale).round().max(1.0) as i32
    }

    fn len(&self, l: f64) -> i32 {
        (l * self.scale).round().max(2.0) as i32
    }

    /// Light text on a dark outline, readable on any background.
    fn text(&self, img: &mut Mat, s: &str, at: Point, c: [f64; 3]) -> Result<()> {
        for (colour, t) in [([0.0; 3], 4.0), (c, 1.5)] {
            imgproc::put_text(
                img,
                s,
                at,
                imgproc::FONT_HERSHEY_SIMPLEX,
                0.6 * self.scale,
                scalar(colour),
                self.width(t),
                imgproc::LINE_AA,
                false,
            )?;
        }
        Ok(())
    }

    fn polyline(&self, img: &mut Mat, pts: &[(f64, f64)], c: [f64; 3], w: f64) -> Result<()> {
        for pair in pts.windows(2) {
            imgproc::line(
                img,
                pt(pair[0]),
                pt(pair[1]),
                scalar(c),
                self.width(w),
                imgproc::LINE_AA,
                0,
            )?;
        }
        Ok(())
    }

    fn marker(
        &self,
        img: &mut Mat,
        p: (f64, f64),
        c: [f64; 3],
        kind: i32,
        size: f64,
    ) -> Result<()> {
        imgproc::draw_marker(
            img,
            pt(p),
            scalar(c),
            kind,
            self.len(size),
            self.width(2.0),
            imgproc::LINE_8,
        )?;
        Ok(())
    }
}

fn draw_eye(frame: &StereoFrame, ev: &Evidence, eye: Eye, caption: &str) -> Result<Mat> {
    let i = match eye {
        Eye::Left => 0,
        Eye::Right => 1,
    };
    let grey = gray(frame, eye)?;
    let mut img = Mat::default();
    imgproc::cvt_color(&grey, &mut img, imgproc::COLOR_GRAY2BGR, 0)?;
    let pen = Pen {
        scale: f64::from(frame.height.max(1)) / 720.0,
    };
    let t = &ev.trace;
    // The search: the hint's circle, the bright regions, the candidate rings.
    let cross = &t.cross[i];
    if let Some((c, r)) = cross.hint {
        imgproc::circle(
            &mut img,
            pt(c),
            r.round() as i32,
            scalar(colour::SEARCH),
            pen.width(1.0),
            imgproc::LINE_8,
            0,
        )?;
    }
    for &(x0, y0, x1, y1) in &cross.faces {
        imgproc::rectangle_points(
            &mut img,
            pt((x0, y0)),
            pt((x1, y1)),
            scalar(colour::SEARCH),
            pen.width(1.0),
            imgproc::LINE_8,
            0,
        )?;
    }
    for (k, &(c, r)) in cross.rings.iter().enumerate() {
        let refused = matches!(cross.refined.get(k), Some(Err(_)));
        let c_ = if refused {
            colour::REFUSED
        } else {
            colour::CANDIDATE
        };
        imgproc::circle(
            &mut img,
            pt(c),
            r.round().max(3.0) as i32,
            scalar(c_),
            pen.width(1.5),
            imgproc::LINE_8,
            0,
        )?;
    }
    // The tip search's coarse candidates: a short stroke toward the point.
    for &(p, d) in &t.tip[i].candidates {
        let back = (p.0 - 25.0 * pen.scale * d.0, p.1 - 25.0 * pen.scale * d.1);
        pen.polyline(&mut img, &[back, p], colour::CANDIDATE, 1.5)?;
    }
    // The rectified rows of the other eye's detections.
    let rows = |r: &Option<EpipolarRows>| r.as_ref().map(|r| r.rows[i].clone());
    if let Some(row) = rows(&ev.target_rows) {
        pen.polyline(&mut img, &row, colour::TARGET_ROW, 1.0)?;
    }
    if let Some(row) = rows(&ev.tip_rows) {
        pen.polyline(&mut img, &row, colour::TIP_ROW, 1.0)?;
    }
    // The chosen mark: its line points, the lines fitted, the centre.
    if let Some(chosen) = &t.chosen {
        let c = &chosen[i];
        // The points found, then the lines fitted to them on top, a little longer.
        for &p in c.lines.iter().flatten() {
            imgproc::circle(
                &mut img,
                pt(p),
                1,
                scalar(colour::LINE_POINTS),
                -1,
                imgproc::LINE_8,
                0,
            )?;
        }
        for line in &c.lines {
            if let Some(fit) = LineFit::fit(line) {
                let span = line
                    .iter()
                    .map(|p| (p.0 - fit.point.0) * fit.dir.0 + (p.1 - fit.point.1) * fit.dir.1)
                    .fold((f64::MAX, f64::MIN), |a, s| (a.0.min(s), a.1.max(s)));
                let more = 20.0 * pen.scale;
                let at = |s: f64| (fit.point.0 + s * fit.dir.0, fit.point.1 + s * fit.dir.1);
                imgproc::line(
                    &mut img,
                    pt(at(span.0 - more)),
                    pt(at(span.1 + more)),
                    scalar(colour::LINE_FIT),
                    1,
                    imgproc::LINE_8,
                    0,
                )?;
            }
        }
        pen.marker(
            &mut img,
            c.centre,
            colour::CENTRE,
            imgproc::MARKER_CROSS,
            28.0,
        )?;
    }
    // The tip: calibrated, then live on top.
    if let Some(cal) = ev.calibrated_tip_px {
        pen.marker(
            &mut img,
            cal[i],
            colour::TIP_CALIBRATED,
            imgproc::MARKER_DIAMOND,
            18.0,
        )?;
    }
    if let Some(tip) = &t.live_tip[i] {
        let c = if t.live_tip_used || t.chosen.is_none() {
            colour::TIP_LIVE
        } else {
            colour::TIP_UNUSED
        };
        let back = (tip.tip.0 - 60.0 * tip.axis.0, tip.tip.1 - 60.0 * tip.axis.1);
        pen.polyline(&mut img, &[back, tip.tip], c, 1.0)?;
        pen.marker(&mut img, tip.tip, c, imgproc::MARKER_TILTED_CROSS, 18.0)?;
    }
    // The corner: what was measured.
    let line_h = (24.0 * pen.scale).round() as i32;
    let mut y = line_h;
    let x = (10.0 * pen.scale).round() as i32;
    let mut say = |img: &mut Mat, s: &str, c: [f64; 3]| -> Result<()> {
        pen.text(img, s, Point::new(x, y), c)?;
        y += line_h;
        Ok(())
    };
    say(&mut img, &format!("{eye} eye - {caption}"), colour::TEXT)?;
    for line in corner_lines(ev) {
        say(&mut img, &line.0, line.1)?;
    }
    for (what, err) in [("mark", &t.cross_error[i]), ("tip", &t.tip_error[i])] {
        if let Some(e) = err {
            say(&mut img, &format!("{what} ({eye}): {e}"), colour::ERROR)?;
        }
    }
    // The legend along the bottom.
    let h = frame.height as i32;
    let legend = [
        ("searched", colour::SEARCH),
        ("candidates", colour::CANDIDATE),
        ("refused", colour::REFUSED),
        ("line points", colour::LINE_POINTS),
        ("fitted lines", colour::LINE_FIT),
        ("mark centre", colour::CENTRE),
        ("tip", colour::TIP_LIVE),
        ("calibrated tip", colour::TIP_CALIBRATED),
        ("mark row", colour::TARGET_ROW),
        ("tip row", colour::TIP_ROW),
    ];
    let mut lx = x;
    for (name, c) in legend {
        pen.text(&mut img, name, Point::new(lx, h - line_h / 2), c)?;
        let size = imgproc::get_text_size(
            name,
            imgproc::FONT_HERSHEY_SIMPLEX,
            0.6 * pen.scale,
            pen.width(1.5),
            &mut 0,
        )?;
        lx += size.width + (14.0 * pen.scale) as i32;
    }
    Ok(img)
}

/// The measurement in words: target − tip, its 1-σ, the tip's source, the rows.
fn corner_lines(ev: &Evidence) -> Vec<(String, [f64; 3])> {
    let mut out = Vec::new();
    match &ev.measurement {
        Ok(m) => {
            let d = m.delta_camera_m * 1e3;
            let s = m
                .delta_cov_camera_m2
                .diagonal()
                .map(|v| v.max(0.0).sqrt() * 1e3);
            out.push((
                format!(
                    "target - tip (camera): [{:.3}, {:.3}, {:.3}] mm, |d| {:.3} mm",
                    d.x,
                    d.y,
                    d.z,
                    d.norm()
                ),
                colour::TEXT,
            ));
            out.push((
                format!(
                    "1-sigma: {:.4} mm (x {:.4}, y {:.4}, z {:.4})",
                    m.sigma_m() * 1e3,
                    s.x,
                    s.y,
                    s.z
                ),
                colour::TEXT,
            ));
            out.push((format!("tip: {}", m.tip_source), colour::TEXT));
        }
        Err(e) => out.push((format!("no measurement: {e}"), colour::ERROR)),
    }
    let row = |what: &str, r: &Option<EpipolarRows>| {
        r.as_ref()
            .map(|r| format!("{what} {:+.3} px", r.error_px))
            .unwrap_or_else(|| format!("{what} -"))
    };
    out.push((
        format!(
            "epipolar (left row - right row): {}, {}",
            row("mark", &ev.target_rows),
            row("tip", &ev.tip_rows)
        ),
        colour::TEXT,
    ));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::{CrossDetection, CrossTrace, TipDetection};
    use crate::measure::DetectionTrace;

    fn frame(w: u32, h: u32) -> StereoFrame {
        StereoFrame {
            width: w,
            height: h,
            left: vec![120; (w * h) as usize],
            right: vec![120; (w * h) as usize],
            sequence: 0,
            timestamp_ns: 0,
        }
    }

    /// A cross of two lines through `c`, 40 points each.
    fn cross(c: (f64, f64)) -> CrossDetection {
        let a = (0..40)
            .map(|k| (c.0 - 40.0 + 2.0 * k as f64, c.1))
            .collect();
        let b = (0..40)
            .map(|k| (c.0, c.1 - 40.0 + 2.0 * k as f64))
            .collect();
        CrossDetection {
            centre: c,
            lines: [a, b],
        }
    }

    fn pixel(img: &Mat, p: (i32, i32)) -> [f64; 3] {
        let v = img.at_2d::<opencv::core::Vec3b>(p.1, p.0).unwrap();
        [f64::from(v[0]), f64::from(v[1]), f64::from(v[2])]
    }

    #[test]
    fn the_drawn_centre_and_tip_have_their_colours_and_the_pngs_decode_at_the_eye_size() {
        let (w, h) = (640, 360);
        let f = frame(w, h);
        let centres = [(300.0, 200.0), (260.0, 200.0)];
        let tips = [(420.0, 120.0), (380.0, 120.0)];
        let trace = DetectionTrace {
            cross: [0, 1].map(|i| CrossTrace {
                faces: vec![(
                    centres[i].0 - 60.0,
                    centres[i].1 - 60.0,
                    centres[i].0 + 60.0,
                    centres[i].1 + 60.0,
                )],
                rings: vec![(centres[i], 15.0)],
                refined: vec![Ok(cross(centres[i]))],
                ..Default::default()
            }),
            chosen: Some([cross(centres[0]), cross(centres[1])]),
            live_tip: [0, 1].map(|i| {
                Some(TipDetection {
                    tip: tips[i],
                    axis: (0.0, 1.0),
                    sigma_along_px: 0.1,
                    sigma_across_px: 0.05,
                })
            }),
            live_tip_used: true,
            ..Default::default()
        };
        let ev = Evidence {
            size: (w, h),
            trace,
            target_rows: None,
            tip_rows: None,
            calibrated_tip_px: None,
            measurement: Err(StereoError::NoFrame("a drawing test".into())),
        };
        let [l, r] = draw(&f, &ev, "test").unwrap();
        for (img, i) in [(&l, 0), (&r, 1)] {
            let c = centres[i];
            assert_eq!(pixel(img, (c.0 as i32, c.1 as i32)), colour::CENTRE);
            // Beyond the centre's marker: the first point of the horizontal line (its dot
            // is 3 px across, the line fitted 1 px over it) and the fit drawn past it.
            let (x, y) = (c.0 as i32 - 40, c.1 as i32);
            assert_eq!(pixel(img, (x, y + 1)), colour::LINE_POINTS);
            assert_eq!(pixel(img, (x, y)), colour::LINE_FIT);
            assert_eq!(pixel(img, (x - 5, y)), colour::LINE_FIT);
            let t = tips[i];
            assert_eq!(pixel(img, (t.0 as i32, t.1 as i32)), colour::TIP_LIVE);
            // Away from everything drawn the image is the frame's grey.
            assert_eq!(pixel(img, (c.0 as i32 + 100, c.1 as i32 + 100)), [120.0; 3]);
        }
        let dir = tempfile::tempdir().unwrap();
        for (img, name, c) in [(&l, "left.png", centres[0]), (&r, "right.png", centres[1])] {
            let path = dir.path().join(name);
            write_png(img, &path).unwrap();
            let back = imgcodecs::imread(path.to_str().unwrap(), imgcodecs::IMREAD_COLOR).unwrap();
            assert_eq!((back.cols(), back.rows()), (w as i32, h as i32));
            assert_eq!(pixel(&back, (c.0 as i32, c.1 as i32)), colour::CENTRE);
        }
        // The plain eye decodes as grey at the eye size.
        let plain = dir.path().join("plain.png");
        write_png(&gray(&f, Eye::Left).unwrap(), &plain).unwrap();
        let back = imgcodecs::imread(plain.to_str().unwrap(), imgcodecs::IMREAD_UNCHANGED).unwrap();
        assert_eq!(
            (back.cols(), back.rows(), back.channels()),
            (w as i32, h as i32, 1)
        );
        // No temporary file is left beside them.
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert!(names.iter().all(|n| !n.contains(".tmp")), "{names:?}");
    }

    #[test]
    fn a_failed_detection_still_shows_the_search_and_says_why() {
        let (w, h) = (640, 360);
        let f = frame(w, h);
        let trace = DetectionTrace {
            cross: [
                CrossTrace {
                    faces: vec![(100.0, 100.0, 200.0, 200.0)],
                    rings: vec![((150.0, 150.0), 20.0)],
                    refined: vec![Err("only 3 points on line 1".into())],
                    ..Default::default()
                },
                CrossTrace::default(),
            ],
            cross_error: [Some("refused".into()), Some("not seen".into())],
            ..Default::default()
        };
        let ev = Evidence {
            size: (w, h),
            trace,
            target_rows: None,
            tip_rows: None,
            calibrated_tip_px: None,
            measurement: Err(StereoError::NoFrame("no".into())),
        };
        let [l, _] = draw(&f, &ev, "failed").unwrap();
        // The searched box's edge and the refused ring (its rightmost pixel) are drawn.
        assert_eq!(pixel(&l, (100, 160)), colour::SEARCH);
        assert_eq!(pixel(&l, (170, 150)), colour::REFUSED);
    }
}
