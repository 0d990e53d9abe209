//! `hpctl target print`: the cross mark the detector finds (`hp_stereo::detect`), drawn at
//! true scale on an A4 page as SVG or PDF, with a scale bar to check the printer and the
//! limits the detector needs.
//!
//! The geometry is the mock world's mark (`hp_mock_robot::world`, default world): two dark
//! lines crossing at the centre of a light square face, each arm `arm_mm` long from the
//! centre (8 mm) and `line_mm` wide (1 mm), the face 5 arms across (the mock's 40 mm
//! block top), on a mid-grey surround: the detector looks for a face brighter than the
//! image's median and for the dark lines on it, as the mock renders face 215, lines 40 and
//! table 120 of 255.
//!
//! `--kind tag` prints an AprilTag 36h11 instead (`--tag-id`, `--tag-size-mm` the black
//! square's edge): its cells come from OpenCV's own dictionary (`hp_stereo::TagBitmap`,
//! aruco's `drawMarker`), the detector's, on a white face with a two-cell quiet zone, the
//! id printed under it.
//!
//! One list of shapes in millimetres from the page's top-left corner is written either way:
//! SVG as text with mm user units, PDF with `pdf-writer` in points.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::Args;

/// A4 (mm).
pub const PAGE_MM: (f64, f64) = (210.0, 297.0);
/// Points per millimetre.
const PT_PER_MM: f64 = 72.0 / 25.4;
/// The face's side in arms: the mock's 40 mm face for 8 mm arms.
const FACE_PER_ARM: f64 = 5.0;
/// The scale bar's length (mm).
const SCALE_MM: f64 = 50.0;

/// `hpctl target print`.
#[derive(Debug, Clone, Args)]
pub struct PrintArgs {
    /// The file to write: `.svg` or `.pdf`.
    #[arg(long)]
    pub out: PathBuf,
    /// The target's name, printed under the mark.
    #[arg(long)]
    pub name: Option<String>,
    /// Length of each arm of the cross from its centre (mm); the mock world's is 8.
    #[arg(long, default_value_t = 8.0)]
    pub arm_mm: f64,
    /// Width of the cross's lines (mm); the mock world's is 1.
    #[arg(long, default_value_t = 1.0)]
    pub line_mm: f64,
    /// The mark: "cross" or "tag" (a fiducial tag, `--tag-id`, `--tag-size-mm`).
    #[arg(long, default_value = "cross")]
    pub kind: String,
    /// The tag's family.
    #[arg(long, default_value = "apriltag_36h11")]
    pub tag_family: String,
    /// The tag's id in its family (with --kind tag).
    #[arg(long)]
    pub tag_id: Option<u32>,
    /// The tag's black square edge (mm; with --kind tag).
    #[arg(long, default_value_t = 20.0)]
    pub tag_size_mm: f64,
}

/// The mark to print.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Mark {
    /// The cross: arm and line (mm).
    Cross { arm_mm: f64, line_mm: f64 },
    /// A tag of `size_mm`.
    Tag {
        family: hp_stereo::TagFamily,
        id: u32,
        size_mm: f64,
        bitmap: hp_stereo::TagBitmap,
    },
}

impl Mark {
    /// The mark of the arguments, checked.
    fn from_args(a: &PrintArgs) -> Result<Mark> {
        match a.kind.as_str() {
            "cross" => {
                if a.tag_id.is_some() {
                    bail!("--tag-id is for --kind tag");
                }
                check(a.arm_mm, a.line_mm)?;
                Ok(Mark::Cross {
                    arm_mm: a.arm_mm,
                    line_mm: a.line_mm,
                })
            }
            "tag" => {
                let family: hp_stereo::TagFamily = a
                    .tag_family
                    .parse()
                    .map_err(|e| anyhow::anyhow!("--tag-family: {e}"))?;
                let id = a
                    .tag_id
                    .context("--kind tag needs --tag-id (the id names the target)")?;
                if id >= family.codes() {
                    bail!(
                        "--tag-id {id} is not a code of {family} (0 to {})",
                        family.codes() - 1
                    );
                }
                let size = a.tag_size_mm;
                if !(size.is_finite() && (5.0..=120.0).contains(&size)) {
                    bail!("--tag-size-mm must be in 5..=120 (mm: the black square, with its quiet zone on A4), got {size}");
                }
                let bitmap = hp_stereo::TagBitmap::new(family, id)
                    .with_context(|| format!("tag {id} of {family}"))?;
                Ok(Mark::Tag {
                    family,
                    id,
                    size_mm: size,
                    bitmap,
                })
            }
            other => bail!("--kind {other:?} must be \"cross\" or \"tag\""),
        }
    }

    /// The white face's side (mm).
    fn face_mm(&self) -> f64 {
        match self {
            Mark::Cross { arm_mm, .. } => FACE_PER_ARM * arm_mm,
            Mark::Tag {
                size_mm, bitmap, ..
            } => size_mm * (bitmap.cells as f64 + 4.0) / bitmap.cells as f64,
        }
    }
}

/// One shape, millimetres from the page's top-left corner; grey 0 is black, 1 white.
#[derive(Debug, Clone, PartialEq)]
enum Shape {
    /// A filled square or rectangle.
    Rect {
        x: f64,
        y: f64,
        w: f64,
        h: f64,
        gray: f64,
    },
    /// A straight line with butt ends: exactly as long as from one end to the other.
    Line {
        from: (f64, f64),
        to: (f64, f64),
        width: f64,
    },
    /// A line of text, its baseline starting at (x, y), `size` mm high.
    Text {
        x: f64,
        y: f64,
        size: f64,
        text: String,
    },
}

/// The page: the mark centred in its surround, the scale bar, the name and the limits.
fn page(name: Option<&str>, mark: &Mark) -> Vec<Shape> {
    let (w, _) = PAGE_MM;
    let face = mark.face_mm();
    let surround = (3.0 * face).clamp(face + 40.0, w - 20.0);
    let (cx, cy) = (w / 2.0, 25.0 + surround / 2.0);
    let mut s = vec![
        Shape::Text {
            x: 15.0,
            y: 15.0,
            size: 5.0,
            text: format!(
                "hpreach target mark{}",
                name.map(|n| format!(": {n}")).unwrap_or_default()
            ),
        },
        Shape::Rect {
            x: cx - surround / 2.0,
            y: cy - surround / 2.0,
            w: surround,
            h: surround,
            gray: 0.47,
        },
        Shape::Rect {
            x: cx - face / 2.0,
            y: cy - face / 2.0,
            w: face,
            h: face,
            gray: 1.0,
        },
    ];
    match *mark {
        Mark::Cross { arm_mm, line_mm } => {
            s.push(Shape::Line {
                from: (cx - arm_mm, cy),
                to: (cx + arm_mm, cy),
                width: line_mm,
            });
            s.push(Shape::Line {
                from: (cx, cy - arm_mm),
                to: (cx, cy + arm_mm),
                width: line_mm,
            });
        }
        Mark::Tag {
            size_mm, bitmap, ..
        } => {
            // Each row's runs of black cells as one rectangle: no seams inside a run.
            let n = bitmap.cells as i64;
            let cell = size_mm / n as f64;
            let (x0, y0) = (cx - size_mm / 2.0, cy - size_mm / 2.0);
            for r in 0..n {
                let mut c = 0;
                while c < n {
                    if !bitmap.is_black(r, c) {
                        c += 1;
                        continue;
                    }
                    let start = c;
                    while c < n && bitmap.is_black(r, c) {
                        c += 1;
                    }
                    s.push(Shape::Rect {
                        x: x0 + start as f64 * cell,
                        y: y0 + r as f64 * cell,
                        w: (c - start) as f64 * cell,
                        h: cell,
                        gray: 0.0,
                    });
                }
            }
        }
    }
    // The scale bar: 50 mm with a tick every 10 mm, the ends taller.
    let (x0, y0) = (15.0, cy + surround / 2.0 + 18.0);
    s.push(Shape::Line {
        from: (x0, y0),
        to: (x0 + SCALE_MM, y0),
        width: 0.3,
    });
    for k in 0..=5 {
        let x = x0 + 10.0 * k as f64;
        let tall = if k == 0 || k == 5 { 4.0 } else { 2.5 };
        s.push(Shape::Line {
            from: (x, y0 - tall),
            to: (x, y0),
            width: 0.3,
        });
    }
    s.push(Shape::Text {
        x: x0 + SCALE_MM + 5.0,
        y: y0,
        size: 3.5,
        text: format!(
            "{SCALE_MM:.0} mm: check this bar with a ruler (print at 100 %, no fit to page)"
        ),
    });
    let mut y = y0 + 14.0;
    let mut line = |text: String, size: f64| {
        s.push(Shape::Text {
            x: 15.0,
            y,
            size,
            text,
        });
        y += size * 1.6;
    };
    if let Some(n) = name {
        line(format!("target {n}"), 6.0);
    }
    match *mark {
        Mark::Cross { arm_mm, line_mm } => {
            line(
                format!(
                    "cross: arms {arm_mm:.1} mm from the centre, lines {line_mm:.2} mm wide; face {face:.0} mm square"
                ),
                3.5,
            );
            for text in LIMITS {
                line(text.to_string(), 3.2);
            }
        }
        Mark::Tag {
            family,
            id,
            size_mm,
            ..
        } => {
            line(
                format!(
                    "tag: {family} id {id}, black square {size_mm:.1} mm (edge to edge); face {face:.1} mm square"
                ),
                3.5,
            );
            for text in TAG_LIMITS {
                line(text.to_string(), 3.2);
            }
        }
    }
    s
}

/// What the tag detector needs, under the tag.
const TAG_LIMITS: [&str; 4] = [
    "The detector needs: the whole tag and its white quiet zone inside both views, its black square",
    "at least 24 px across in each eye, matt print (no glare on the black), the sheet flat.",
    "The id names the target: give every tag in view its own id (`hpctl target add NAME --tag-id ID`).",
    "The target point is the tag's centre; its corners also give the face's normal.",
];

/// What the detector needs, under the mark.
const LIMITS: [&str; 6] = [
    "The detector needs: the white face brighter than most of the image by 40 of 255 grey levels",
    "(keep the grey surround, or lay the sheet on a darker surface) and the lines dark on it;",
    "the face at least 300 px in area in each eye (18 px across: 40 mm up to 1.5 m at the ZED Mini's HD720),",
    "the whole face and its surround inside both views; the face seen less than 70 deg off its normal",
    "(it refuses faces beyond about 85 deg, and some views from 70 deg on are not found).",
    "Teach it: put the needle on the cross, `hpctl target add NAME --here` (the camera measures the mark).",
];

/// Checks the mark's numbers: positive, finite, the lines thinner than the arms, the face
/// on the page.
fn check(arm_mm: f64, line_mm: f64) -> Result<()> {
    if !(arm_mm.is_finite() && (2.0..=30.0).contains(&arm_mm)) {
        bail!("--arm-mm must be in 2..=30 (mm: the face is {FACE_PER_ARM} arms across and must fit on A4), got {arm_mm}");
    }
    if !(line_mm.is_finite() && (0.1..=arm_mm / 2.0).contains(&line_mm)) {
        bail!(
            "--line-mm must be from 0.1 mm to half the arm ({:.2} mm), got {line_mm}",
            arm_mm / 2.0
        );
    }
    Ok(())
}

fn f(v: f64) -> String {
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.to_string()
    }
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The page as SVG, 1 user unit = 1 mm.
fn svg(shapes: &[Shape]) -> String {
    let (w, h) = PAGE_MM;
    let mut out = format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}mm\" height=\"{}mm\" viewBox=\"0 0 {} {}\">\n<rect x=\"0\" y=\"0\" width=\"{}\" height=\"{}\" fill=\"#ffffff\"/>\n",
        f(w), f(h), f(w), f(h), f(w), f(h)
    );
    for s in shapes {
        match s {
            Shape::Rect { x, y, w, h, gray } => {
                let g = (gray * 255.0).round() as u8;
                out += &format!(
                    "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"#{g:02x}{g:02x}{g:02x}\"/>\n",
                    f(*x), f(*y), f(*w), f(*h)
                );
            }
            Shape::Line { from, to, width } => {
                out += &format!(
                    "<line x1=\"{}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" stroke=\"#000000\" stroke-width=\"{}\" stroke-linecap=\"butt\"/>\n",
                    f(from.0), f(from.1), f(to.0), f(to.1), f(*width)
                );
            }
            Shape::Text { x, y, size, text } => {
                out += &format!(
                    "<text x=\"{}\" y=\"{}\" font-family=\"Helvetica, Arial, sans-serif\" font-size=\"{}\">{}</text>\n",
                    f(*x), f(*y), f(*size), xml_escape(text)
                );
            }
        }
    }
    out += "</svg>\n";
    out
}

/// The page as a one-page PDF (A4 in points), Helvetica for the text.
fn pdf(shapes: &[Shape]) -> Vec<u8> {
    use pdf_writer::{Content, Finish, Name, Pdf, Rect, Ref, Str};
    let (w, h) = PAGE_MM;
    let (catalog, tree, page_id, font, contents) = (
        Ref::new(1),
        Ref::new(2),
        Ref::new(3),
        Ref::new(4),
        Ref::new(5),
    );
    let font_name = Name(b"F1");
    let mut doc = Pdf::new();
    doc.catalog(catalog).pages(tree);
    doc.pages(tree).kids([page_id]).count(1);
    let mut page = doc.page(page_id);
    page.media_box(Rect::new(
        0.0,
        0.0,
        (w * PT_PER_MM) as f32,
        (h * PT_PER_MM) as f32,
    ));
    page.parent(tree);
    page.contents(contents);
    page.resources().fonts().pair(font_name, font);
    page.finish();
    doc.type1_font(font).base_font(Name(b"Helvetica"));
    // Millimetres from the top-left corner to points from the bottom-left one.
    let x = |v: f64| (v * PT_PER_MM) as f32;
    let y = |v: f64| ((h - v) * PT_PER_MM) as f32;
    let mut c = Content::new();
    for s in shapes {
        match s {
            Shape::Rect {
                x: rx,
                y: ry,
                w: rw,
                h: rh,
                gray,
            } => {
                c.set_fill_gray(*gray as f32);
                c.rect(x(*rx), y(ry + rh), x(*rw), x(*rh));
                c.fill_nonzero();
            }
            Shape::Line { from, to, width } => {
                c.set_stroke_gray(0.0);
                c.set_line_width(x(*width));
                c.set_line_cap(pdf_writer::types::LineCapStyle::ButtCap);
                c.move_to(x(from.0), y(from.1));
                c.line_to(x(to.0), y(to.1));
                c.stroke();
            }
            Shape::Text {
                x: tx,
                y: ty,
                size,
                text,
            } => {
                c.set_fill_gray(0.0);
                c.begin_text();
                c.set_font(font_name, x(*size));
                c.next_line(x(*tx), y(*ty));
                // The standard encoding is ASCII's printable range: anything else is '?'.
                let ascii: Vec<u8> = text
                    .bytes()
                    .map(|b| if (0x20..0x7f).contains(&b) { b } else { b'?' })
                    .collect();
                c.show(Str(&ascii));
                c.end_text();
            }
        }
    }
    doc.stream(contents, &c.finish());
    doc.finish()
}

/// The format of `out`, by its extension.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Format {
    Svg,
    Pdf,
}

fn format_of(out: &Path) -> Result<Format> {
    match out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("svg") => Ok(Format::Svg),
        Some("pdf") => Ok(Format::Pdf),
        _ => bail!("--out {}: the file must end in .svg or .pdf", out.display()),
    }
}

/// `hpctl target print`.
pub fn print(args: PrintArgs) -> Result<ExitCode> {
    let mark = Mark::from_args(&args)?;
    if let Some(n) = &args.name {
        hp_daemon::targets::check_name(n)?;
    }
    let format = format_of(&args.out)?;
    let shapes = page(args.name.as_deref(), &mark);
    let bytes = match format {
        Format::Svg => svg(&shapes).into_bytes(),
        Format::Pdf => pdf(&shapes),
    };
    std::fs::write(&args.out, bytes).with_context(|| format!("write {}", args.out.display()))?;
    let what = match mark {
        Mark::Cross { arm_mm, line_mm } => {
            format!("the cross {arm_mm:.1} mm arms, {line_mm:.2} mm lines")
        }
        Mark::Tag {
            family,
            id,
            size_mm,
            ..
        } => format!("{family} tag {id}, {size_mm:.1} mm black square"),
    };
    println!(
        "wrote {}: A4, {what}, at true scale with a {SCALE_MM:.0} mm scale bar",
        args.out.display(),
    );
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The `name="value"` attributes of every `<tag .../>` element, as numbers where they are.
    fn elements(svg: &str, tag: &str) -> Vec<std::collections::HashMap<String, String>> {
        svg.split('<')
            .filter(|e| e.starts_with(&format!("{tag} ")))
            .map(|e| {
                let mut attrs = std::collections::HashMap::new();
                let mut rest = &e[tag.len()..];
                while let Some(eq) = rest.find("=\"") {
                    let key = rest[..eq].trim().to_string();
                    let after = &rest[eq + 2..];
                    let end = after.find('"').expect("closing quote");
                    attrs.insert(key, after[..end].to_string());
                    rest = &after[end + 1..];
                }
                attrs
            })
            .collect()
    }

    fn num(a: &std::collections::HashMap<String, String>, k: &str) -> f64 {
        a[k].parse().unwrap_or_else(|_| panic!("{k} = {:?}", a[k]))
    }

    #[test]
    fn the_svg_page_is_a4_and_its_lines_are_true_to_scale() {
        for (arm, line) in [(8.0, 1.0), (12.5, 0.6)] {
            let text = svg(&page(
                Some("b1"),
                &Mark::Cross {
                    arm_mm: arm,
                    line_mm: line,
                },
            ));
            let root = &elements(&text, "svg")[0];
            assert_eq!(
                (root["width"].as_str(), root["height"].as_str()),
                ("210mm", "297mm")
            );
            assert_eq!(root["viewBox"], "0 0 210 297");
            let lines: Vec<(f64, f64)> = elements(&text, "line")
                .iter()
                .map(|l| {
                    let len = (num(l, "x2") - num(l, "x1")).hypot(num(l, "y2") - num(l, "y1"));
                    assert_eq!(l["stroke-linecap"], "butt");
                    (len, num(l, "stroke-width"))
                })
                .collect();
            // The cross: two lines of 2 arms, `line` wide, at right angles through one point.
            let cross: Vec<_> = lines
                .iter()
                .filter(|(_, w)| (*w - line).abs() < 1e-9)
                .collect();
            assert_eq!(cross.len(), 2, "{lines:?}");
            for (len, _) in &cross {
                assert!((len - 2.0 * arm).abs() < 1e-3, "{len} for arm {arm}");
            }
            // The scale bar: 50 mm, and ticks 10 mm apart.
            assert!(
                lines.iter().any(|(len, _)| (len - 50.0).abs() < 1e-3),
                "{lines:?}"
            );
            let ticks: Vec<f64> = elements(&text, "line")
                .iter()
                .filter(|l| num(l, "x1") == num(l, "x2") && num(l, "stroke-width") == 0.3)
                .map(|l| num(l, "x1"))
                .collect();
            assert_eq!(ticks.len(), 6, "{ticks:?}");
            for pair in ticks.windows(2) {
                assert!((pair[1] - pair[0] - 10.0).abs() < 1e-3, "{ticks:?}");
            }
            // The face: white, 5 arms square, the cross at its centre.
            let face = elements(&text, "rect")
                .into_iter()
                .find(|r| r["fill"] == "#ffffff" && r["x"] != "0")
                .expect("the face");
            assert!((num(&face, "width") - 5.0 * arm).abs() < 1e-3);
            assert!(text.contains("target b1"), "{text}");
        }
    }

    #[test]
    fn the_pdf_is_one_a4_page_in_points() {
        let bytes = pdf(&page(
            Some("b1"),
            &Mark::Cross {
                arm_mm: 8.0,
                line_mm: 1.0,
            },
        ));
        assert!(bytes.starts_with(b"%PDF-"), "{:?}", &bytes[..8]);
        let text = String::from_utf8_lossy(&bytes);
        let at = text.find("/MediaBox").expect("a MediaBox");
        let inner = &text[at..];
        let (open, close) = (inner.find('[').unwrap(), inner.find(']').unwrap());
        let b: Vec<f64> = inner[open + 1..close]
            .split_whitespace()
            .map(|v| v.parse().unwrap())
            .collect();
        assert_eq!(b.len(), 4);
        assert_eq!((b[0], b[1]), (0.0, 0.0));
        assert!(
            (b[2] - 595.276).abs() < 0.01 && (b[3] - 841.89).abs() < 0.01,
            "{b:?}"
        );
        assert_eq!(
            text.matches("/Type /Page").count() - text.matches("/Type /Pages").count(),
            1,
            "one page"
        );
        assert!(text.contains("/Count 1"), "one page in the tree");
        assert!(text.contains("(target b1) Tj"), "the name is on the page");
    }

    fn tag_args(id: Option<u32>, size: f64) -> PrintArgs {
        PrintArgs {
            out: "t.svg".into(),
            name: Some("t7".into()),
            arm_mm: 8.0,
            line_mm: 1.0,
            kind: "tag".into(),
            tag_family: "apriltag_36h11".into(),
            tag_id: id,
            tag_size_mm: size,
        }
    }

    /// The printed tag, rasterised from its SVG rectangles at 10 px per cell, decodes with
    /// OpenCV's aruco to its id, and its black square is `--tag-size-mm` across.
    #[test]
    fn the_tag_page_is_true_to_scale_and_decodes_to_its_id() {
        let mark = Mark::from_args(&tag_args(Some(42), 24.0)).unwrap();
        let text = svg(&page(Some("t7"), &mark));
        assert!(text.contains("id 42"), "{text}");
        let black: Vec<(f64, f64, f64, f64)> = elements(&text, "rect")
            .iter()
            .filter(|r| r["fill"] == "#000000")
            .map(|r| (num(r, "x"), num(r, "y"), num(r, "width"), num(r, "height")))
            .collect();
        let x0 = black.iter().map(|b| b.0).fold(f64::MAX, f64::min);
        let x1 = black.iter().map(|b| b.0 + b.2).fold(f64::MIN, f64::max);
        let y0 = black.iter().map(|b| b.1).fold(f64::MAX, f64::min);
        let y1 = black.iter().map(|b| b.1 + b.3).fold(f64::MIN, f64::max);
        assert!((x1 - x0 - 24.0).abs() < 1e-3 && (y1 - y0 - 24.0).abs() < 1e-3);
        // Rasterise: 3 mm (one cell) = 10 px, a two-cell white margin.
        let px_per_mm = 10.0 / 3.0;
        let side = 120usize;
        let mut img = vec![255u8; side * side];
        for (bx, by, bw, bh) in &black {
            let to = |v: f64, o: f64| ((v - o) * px_per_mm + 20.0).round() as usize;
            for y in to(*by, y0)..to(by + bh, y0) {
                for x in to(*bx, x0)..to(bx + bw, x0) {
                    img[y * side + x] = 0;
                }
            }
        }
        let view = hp_stereo::image::GrayView::new(side, side, &img).unwrap();
        let found = hp_stereo::tag::detect_tags(
            &view,
            hp_stereo::TagFamily::AprilTag36h11,
            &hp_stereo::tag::TagDetectorConfig::default(),
        )
        .unwrap();
        assert_eq!(found.iter().map(|d| d.id).collect::<Vec<_>>(), vec![42]);
        let pdf = pdf(&page(Some("t7"), &mark));
        assert!(String::from_utf8_lossy(&pdf).contains("id 42"));
    }

    #[test]
    fn bad_tag_arguments_are_refused_naming_the_flag() {
        let e = Mark::from_args(&tag_args(None, 20.0))
            .unwrap_err()
            .to_string();
        assert!(e.contains("--tag-id"), "{e}");
        let e = Mark::from_args(&tag_args(Some(587), 20.0))
            .unwrap_err()
            .to_string();
        assert!(e.contains("--tag-id 587"), "{e}");
        let e = Mark::from_args(&tag_args(Some(1), 2.0))
            .unwrap_err()
            .to_string();
        assert!(e.contains("--tag-size-mm"), "{e}");
        let mut a = tag_args(Some(1), 20.0);
        a.tag_family = "qr".into();
        let e = Mark::from_args(&a).unwrap_err().to_string();
        assert!(e.contains("--tag-family"), "{e}");
        a.kind = "circle".into();
        let e = Mark::from_args(&a).unwrap_err().to_string();
        assert!(e.contains("--kind"), "{e}");
    }

    #[test]
    fn bad_numbers_and_names_are_refused() {
        assert!(check(8.0, 1.0).is_ok());
        for (a, w) in [
            (0.0, 1.0),
            (f64::NAN, 1.0),
            (8.0, 5.0),
            (8.0, 0.0),
            (40.0, 1.0),
        ] {
            let e = check(a, w).unwrap_err().to_string();
            assert!(e.contains("--arm-mm") || e.contains("--line-mm"), "{e}");
        }
        assert!(format_of(Path::new("mark.png")).is_err());
        assert_eq!(format_of(Path::new("m.PDF")).unwrap(), Format::Pdf);
    }
}
