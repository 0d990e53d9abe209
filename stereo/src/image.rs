//! A borrowed 8-bit grey image with bilinear sampling, and the coarse segmentation used to
//! find candidates before sub-pixel refinement.

/// A borrowed row-major 8-bit grey image.
#[derive(Debug, Clone, Copy)]
pub struct GrayView<'a> {
    /// Width (px).
    pub width: usize,
    /// Height (px).
    pub height: usize,
    /// width × height bytes.
    pub data: &'a [u8],
}

impl<'a> GrayView<'a> {
    /// A view; `None` when the buffer does not match the size.
    pub fn new(width: usize, height: usize, data: &'a [u8]) -> Option<Self> {
        (data.len() == width * height && width > 0 && height > 0).then_some(GrayView {
            width,
            height,
            data,
        })
    }

    /// Pixel (x, y), no bounds check beyond the slice's own.
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> f64 {
        self.data[y * self.width + x] as f64
    }

    /// Bilinear sample at (x, y), pixel centres at integer coordinates; `None` outside.
    #[inline]
    pub fn sample(&self, x: f64, y: f64) -> Option<f64> {
        if !(x >= 0.0 && y >= 0.0) {
            return None;
        }
        let (x0, y0) = (x as usize, y as usize);
        if x0 + 1 >= self.width || y0 + 1 >= self.height {
            return None;
        }
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let i = y0 * self.width + x0;
        let d = self.data;
        let top = d[i] as f64 * (1.0 - fx) + d[i + 1] as f64 * fx;
        let bot = d[i + self.width] as f64 * (1.0 - fx) + d[i + self.width + 1] as f64 * fx;
        Some(top * (1.0 - fy) + bot * fy)
    }
}

/// A downsampled image (mean of `factor`×`factor` blocks).
#[derive(Debug, Clone)]
pub struct Small {
    /// Width.
    pub width: usize,
    /// Height.
    pub height: usize,
    /// Block factor.
    pub factor: usize,
    /// Block means.
    pub data: Vec<u8>,
}

impl Small {
    /// Block-mean downsampling.
    pub fn from(img: &GrayView, factor: usize) -> Small {
        let (w, h) = (img.width / factor, img.height / factor);
        let mut acc = vec![0u32; w * h];
        for y in 0..h * factor {
            let row = &img.data[y * img.width..y * img.width + w * factor];
            let out = &mut acc[(y / factor) * w..(y / factor + 1) * w];
            for (x, chunk) in row.chunks_exact(factor).enumerate() {
                out[x] += chunk.iter().map(|&v| v as u32).sum::<u32>();
            }
        }
        let n = (factor * factor) as u32;
        Small {
            width: w,
            height: h,
            factor,
            data: acc.into_iter().map(|v| ((v + n / 2) / n) as u8).collect(),
        }
    }

    /// Median grey level (the background of a cell view).
    pub fn median(&self) -> u8 {
        let mut hist = [0usize; 256];
        for &v in &self.data {
            hist[v as usize] += 1;
        }
        let half = self.data.len() / 2;
        let mut acc = 0;
        for (v, n) in hist.iter().enumerate() {
            acc += n;
            if acc > half {
                return v as u8;
            }
        }
        255
    }

    /// Full-resolution coordinates of the centre of small pixel (x, y).
    pub fn to_full(&self, x: f64, y: f64) -> (f64, f64) {
        let f = self.factor as f64;
        (x * f + (f - 1.0) / 2.0, y * f + (f - 1.0) / 2.0)
    }
}

/// The grey level of what lies behind the features (the table) under every point of an
/// image: a smooth field, so that a face or a needle is told by its contrast with what is
/// around it rather than with one level for the whole image. Light falls off toward the
/// corners (vignetting), across the cell (a lamp beside the camera) and from frame to frame
/// (flicker); a single median made a face in a dim corner no brighter than the "background".
///
/// The exponential of a polynomial of degree 4 in the image coordinates (light's factors
/// add in its logarithm: cos⁴ θ is −2·ln(1 + r²)) fitted to the means of
/// `cell`×`cell` blocks of the downsampled image, by least squares repeated without the
/// blocks that stand out from the last fit (the faces, the needle, the marks): a cos⁴
/// vignetting and a lamp's fall-off are smooth, the features are not, and they cover a
/// minority of the image. (A morphological opening, the usual "rolling ball", flattens
/// the bright middle of a vignetted image by a quarter when wide enough for a near face.)
#[derive(Debug, Clone)]
pub struct Background {
    cols: usize,
    rows: usize,
    /// Full-resolution pixels per grid cell.
    cell_px: f64,
    /// Full-resolution coordinate of the centre of cell (0, 0).
    origin_px: f64,
    /// The fit at the cells' centres.
    values: Vec<f32>,
}

/// Terms of the background's polynomial: xⁱyʲ with i + j ≤ 4.
const BG_TERMS: usize = 15;

/// A block standing out from the fit by more than this fraction of it is left out of the
/// next fit.
const BG_OUTLIER: f64 = 0.08;

/// Fits of the background, the first with every block.
const BG_PASSES: usize = 5;

/// Rounds of the local correction of the fit.
const BG_LOCAL_PASSES: usize = 2;

/// Reach of the local correction (σ, blocks).
const BG_LOCAL_SIGMA: f64 = 2.0;

/// A Gaussian blur of σ `sigma` (cells), zero beyond the border.
fn gauss_2d(v: &[f64], cols: usize, rows: usize, sigma: f64) -> Vec<f64> {
    let r = (3.0 * sigma).ceil() as isize;
    let k: Vec<f64> = (-r..=r)
        .map(|i| (-0.5 * (i as f64 / sigma).powi(2)).exp())
        .collect();
    let pass = |src: &[f64], along_x: bool| {
        let mut out = vec![0.0; src.len()];
        for y in 0..rows as isize {
            for x in 0..cols as isize {
                let mut acc = 0.0;
                for (j, w) in (-r..=r).zip(&k) {
                    let (xx, yy) = if along_x { (x + j, y) } else { (x, y + j) };
                    if xx >= 0 && yy >= 0 && (xx as usize) < cols && (yy as usize) < rows {
                        acc += w * src[yy as usize * cols + xx as usize];
                    }
                }
                out[y as usize * cols + x as usize] = acc;
            }
        }
        out
    };
    pass(&pass(v, true), false)
}

fn bg_terms(u: f64, v: f64) -> [f64; BG_TERMS] {
    let mut t = [0.0; BG_TERMS];
    let mut k = 0;
    for d in 0..=4 {
        for j in 0..=d {
            t[k] = u.powi(d - j) * v.powi(j);
            k += 1;
        }
    }
    t
}

impl Background {
    /// The field under `small`, fitted to blocks of `cell` downsampled pixels.
    pub fn estimate(small: &Small, cell: usize) -> Self {
        let cell = cell.max(1);
        let (cols, rows) = ((small.width / cell).max(1), (small.height / cell).max(1));
        let mut acc = vec![0u32; cols * rows];
        let mut count = vec![0u32; cols * rows];
        for y in 0..small.height {
            let gy = (y / cell).min(rows - 1);
            let row = &small.data[y * small.width..(y + 1) * small.width];
            for (gx, chunk) in row.chunks(cell).enumerate() {
                let i = gy * cols + gx.min(cols - 1);
                acc[i] += chunk.iter().map(|&v| v as u32).sum::<u32>();
                count[i] += chunk.len() as u32;
            }
        }
        let means: Vec<f64> = acc
            .iter()
            .zip(&count)
            .map(|(&a, &n)| a as f64 / n.max(1) as f64)
            .collect();
        // Coordinates scaled to about ±1 keep the normal equations well conditioned.
        let half = 0.5 * cols.max(rows) as f64;
        let terms: Vec<[f64; BG_TERMS]> = (0..rows)
            .flat_map(|y| {
                (0..cols).map(move |x| {
                    bg_terms(
                        (x as f64 + 0.5 - 0.5 * cols as f64) / half,
                        (y as f64 + 0.5 - 0.5 * rows as f64) / half,
                    )
                })
            })
            .collect();
        let logs: Vec<f64> = means.iter().map(|m| m.max(1.0).ln()).collect();
        let median = {
            let mut m = means.clone();
            m.sort_by(f64::total_cmp);
            m[m.len() / 2]
        };
        let mut fit: Vec<f64> = vec![median; means.len()];
        let mut keep = vec![true; means.len()];
        for _ in 0..BG_PASSES {
            // The normal equations by plain loops (the upper triangle): a fifth of the
            // time of nalgebra's outer products unoptimised.
            let mut ata = [0.0f64; BG_TERMS * BG_TERMS];
            let mut atb = [0.0f64; BG_TERMS];
            let mut n = 0;
            for ((t, &m), _) in terms.iter().zip(&logs).zip(&keep).filter(|(_, k)| **k) {
                for i in 0..BG_TERMS {
                    let ti = t[i];
                    atb[i] += ti * m;
                    let row = &mut ata[i * BG_TERMS..(i + 1) * BG_TERMS];
                    for (a, tj) in row[i..].iter_mut().zip(&t[i..]) {
                        *a += ti * tj;
                    }
                }
                n += 1;
            }
            let ata = nalgebra::SMatrix::<f64, BG_TERMS, BG_TERMS>::from_fn(|i, j| {
                ata[i.min(j) * BG_TERMS + i.max(j)]
            });
            let atb = nalgebra::SVector::<f64, BG_TERMS>::from_column_slice(&atb);
            // Too few blocks of table left for 15 terms: keep the last fit.
            if n < 4 * BG_TERMS {
                break;
            }
            let Some(c) = ata.cholesky().map(|c| c.solve(&atb)) else {
                break;
            };
            fit = terms
                .iter()
                .map(|t| {
                    t.iter()
                        .zip(c.iter())
                        .map(|(a, b)| a * b)
                        .sum::<f64>()
                        .exp()
                })
                .collect();
            let next: Vec<bool> = means
                .iter()
                .zip(&fit)
                .map(|(&m, &f)| (m - f).abs() <= BG_OUTLIER * f.abs().max(1.0))
                .collect();
            if next == keep {
                break;
            }
            keep = next;
        }
        // What the polynomial misses (the corners of a cos⁴ fall-off, a lamp's spot): the
        // ratio of the table's blocks to the fit, smoothed over the table's blocks alone
        // (normalised convolution), corrects it; the blocks standing out are chosen again.
        let mut field = fit.clone();
        for _ in 0..BG_LOCAL_PASSES {
            let ratio: Vec<f64> = means
                .iter()
                .zip(&fit)
                .zip(&keep)
                .map(|((&m, &f), &k)| if k && f > 1e-6 { m / f } else { 0.0 })
                .collect();
            let weight: Vec<f64> = keep.iter().map(|&k| f64::from(u8::from(k))).collect();
            let (num, den) = (
                gauss_2d(&ratio, cols, rows, BG_LOCAL_SIGMA),
                gauss_2d(&weight, cols, rows, BG_LOCAL_SIGMA),
            );
            field = fit
                .iter()
                .zip(num.iter().zip(&den))
                .map(|(&f, (&n, &d))| if d > 0.05 { f * n / d } else { f })
                .collect();
            keep = means
                .iter()
                .zip(&field)
                .map(|(&m, &f)| (m - f).abs() <= BG_OUTLIER * f.abs().max(1.0))
                .collect();
        }
        let f = small.factor as f64;
        let c = cell as f64;
        Background {
            cols,
            rows,
            cell_px: c * f,
            origin_px: ((c - 1.0) / 2.0) * f + (f - 1.0) / 2.0,
            values: field.into_iter().map(|v| v.max(0.0) as f32).collect(),
        }
    }

    /// The background at full-resolution point (x, y), bilinear between cell centres and
    /// constant beyond the outer ones.
    pub fn at(&self, x: f64, y: f64) -> f64 {
        let gx = ((x - self.origin_px) / self.cell_px).clamp(0.0, (self.cols - 1) as f64);
        let gy = ((y - self.origin_px) / self.cell_px).clamp(0.0, (self.rows - 1) as f64);
        let (x0, y0) = (gx as usize, gy as usize);
        let (x1, y1) = ((x0 + 1).min(self.cols - 1), (y0 + 1).min(self.rows - 1));
        let (fx, fy) = (gx - x0 as f64, gy - y0 as f64);
        let v = |x: usize, y: usize| self.values[y * self.cols + x] as f64;
        let top = v(x0, y0) * (1.0 - fx) + v(x1, y0) * fx;
        let bot = v(x0, y1) * (1.0 - fx) + v(x1, y1) * fx;
        top * (1.0 - fy) + bot * fy
    }

    /// The field at every pixel of `small` (row-major): [`Self::at`] at each pixel's
    /// centre, the weights worked out once per row and column.
    pub fn on(&self, small: &Small) -> Vec<f32> {
        let f = small.factor as f64;
        let weights = |i: usize, n: usize| {
            let g = ((i as f64 * f + (f - 1.0) / 2.0 - self.origin_px) / self.cell_px)
                .clamp(0.0, (n - 1) as f64);
            let i0 = g as usize;
            (i0, (i0 + 1).min(n - 1), (g - i0 as f64) as f32)
        };
        let xs: Vec<(usize, usize, f32)> =
            (0..small.width).map(|x| weights(x, self.cols)).collect();
        let mut row = vec![0f32; self.cols];
        let mut out = Vec::with_capacity(small.width * small.height);
        for y in 0..small.height {
            let (y0, y1, fy) = weights(y, self.rows);
            let (a, b) = (
                &self.values[y0 * self.cols..(y0 + 1) * self.cols],
                &self.values[y1 * self.cols..(y1 + 1) * self.cols],
            );
            for ((r, &a), &b) in row.iter_mut().zip(a).zip(b) {
                *r = a + (b - a) * fy;
            }
            out.extend(
                xs.iter()
                    .map(|&(x0, x1, fx)| row[x0] + (row[x1] - row[x0]) * fx),
            );
        }
        out
    }

    /// The median of the field: one level for the whole image.
    pub fn median(&self) -> f64 {
        let mut v = self.values.clone();
        v.sort_by(f32::total_cmp);
        v[v.len() / 2] as f64
    }
}

/// A connected region of a mask with its moments.
#[derive(Debug, Clone)]
pub struct Blob {
    /// Pixel count.
    pub area: usize,
    /// Centroid (small-image coordinates).
    pub centroid: (f64, f64),
    /// Covariance of the pixel coordinates (xx, xy, yy).
    pub cov: (f64, f64, f64),
    /// Bounding box (x0, y0, x1, y1), inclusive.
    pub bbox: (usize, usize, usize, usize),
    /// True when the region touches the image border.
    pub touches_border: bool,
    /// The pixels (small-image coordinates).
    pub pixels: Vec<(u16, u16)>,
}

impl Blob {
    /// Major axis direction (unit) and the ratio of major to minor standard deviation.
    pub fn principal_axis(&self) -> ((f64, f64), f64) {
        let (xx, xy, yy) = self.cov;
        let tr = xx + yy;
        let det = xx * yy - xy * xy;
        let disc = (tr * tr / 4.0 - det).max(0.0).sqrt();
        let (l1, l2) = (tr / 2.0 + disc, (tr / 2.0 - disc).max(1e-9));
        let angle = 0.5 * (2.0 * xy).atan2(xx - yy);
        ((angle.cos(), angle.sin()), (l1 / l2).sqrt())
    }
}

/// 4-connected regions of `mask` with at least `min_area` pixels.
pub fn blobs(mask: &[bool], width: usize, height: usize, min_area: usize) -> Vec<Blob> {
    let mut seen = vec![false; mask.len()];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for start in 0..mask.len() {
        if !mask[start] || seen[start] {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let mut pixels = Vec::new();
        while let Some(i) = stack.pop() {
            let (x, y) = (i % width, i / width);
            pixels.push((x as u16, y as u16));
            let mut visit = |j: usize| {
                if mask[j] && !seen[j] {
                    seen[j] = true;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < width {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - width);
            }
            if y + 1 < height {
                visit(i + width);
            }
        }
        if pixels.len() < min_area {
            continue;
        }
        let n = pixels.len() as f64;
        let (mut sx, mut sy) = (0.0, 0.0);
        let mut bbox = (usize::MAX, usize::MAX, 0, 0);
        let mut touches = false;
        for &(x, y) in &pixels {
            let (x, y) = (x as usize, y as usize);
            sx += x as f64;
            sy += y as f64;
            bbox = (bbox.0.min(x), bbox.1.min(y), bbox.2.max(x), bbox.3.max(y));
            touches |= x == 0 || y == 0 || x + 1 == width || y + 1 == height;
        }
        let (mx, my) = (sx / n, sy / n);
        let (mut xx, mut xy, mut yy) = (0.0, 0.0, 0.0);
        for &(x, y) in &pixels {
            let (dx, dy) = (x as f64 - mx, y as f64 - my);
            xx += dx * dx;
            xy += dx * dy;
            yy += dy * dy;
        }
        out.push(Blob {
            area: pixels.len(),
            centroid: (mx, my),
            cov: (xx / n, xy / n, yy / n),
            bbox,
            touches_border: touches,
            pixels,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A table falling off as cos⁴ toward the corners, a bright face in a corner and a
    /// dark needle from the border: the background follows the table and ignores both.
    #[test]
    fn the_background_follows_the_falling_light_and_ignores_face_and_needle() {
        let (w, h) = (1280usize, 720usize);
        let table = |x: f64, y: f64| {
            let r2 = ((x - 640.0).powi(2) + (y - 360.0).powi(2)) / 700f64.powi(2);
            120.0 / (1.0 + r2).powi(2)
        };
        let mut data = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let (fx, fy) = (x as f64, y as f64);
                let mut v = table(fx, fy);
                if (150.0..400.0).contains(&fx) && (100.0..350.0).contains(&fy) {
                    v *= 1.8;
                }
                if (fx - fy - 500.0).abs() < 12.0 && fx > 800.0 {
                    v = 25.0;
                }
                data[y * w + x] = v.round() as u8;
            }
        }
        let img = GrayView::new(w, h, &data).unwrap();
        let small = Small::from(&img, 4);
        let bg = Background::estimate(&small, 8);
        let on = bg.on(&small);
        assert!((on[50 * small.width + 70] as f64 - bg.at(281.5, 201.5)).abs() < 1e-3);
        for (x, y) in [
            (270.0, 220.0),
            (1100.0, 590.0),
            (640.0, 360.0),
            (20.0, 700.0),
        ] {
            let (got, want) = (bg.at(x, y), table(x, y));
            assert!(
                (got - want).abs() < 0.06 * want + 1.0,
                "({x}, {y}): {got} vs {want}"
            );
        }
    }
}
