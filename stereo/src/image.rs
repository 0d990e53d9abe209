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
