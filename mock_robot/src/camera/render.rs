//! The renderer: inverse mapping from each pixel's ray to the scene.
//!
//! Anti-aliasing and blur are analytic. A pixel's value is the scene convolved with a
//! Gaussian whose variance is the defocus blur's plus 1/12 px² (the pixel's area), evaluated
//! with the signed distance of the pixel centre to each edge, in pixels. For a line or a
//! needle the coverage across it is the exact convolution of a strip with the Gaussian,
//! so the integral across a line equals its width and centroids are unbiased.
//! Distortion enters through the rays: each pixel's ray is the undistorted pixel
//! (computed once per rig), so every edge lands where the true lens puts it.

use nalgebra::{Isometry3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use hp_stereo::{Intrinsics, StereoFrame, StereoRig};

use super::photometric::{
    needle_radius, splitmix, value_noise, EyeLights, LightFrame, LightKind, NeedleCaster,
    Occluders, Photometry, Sensor,
};
use super::scene::{Checkerboard, Needle, Optics, Scene, TargetBlock};

const NOISE_BITS: u32 = 22;

/// Where [`phi`] is 0 or 1 to within 1e-17.
const PHI_SATURATES: f64 = 8.5;

/// Standard normal CDF, with |error| < 1.5e-7 (Abramowitz & Stegun 7.1.26), exactly
/// antisymmetric about 0 so edges are not biased.
#[inline]
pub fn phi(x: f64) -> f64 {
    // Past 8.5 σ the tail is below 1e-17: the polynomial would return 1.0 (or a value
    // that vanishes in any pixel) after an exp. Most pixels lie that far from every edge.
    if x > PHI_SATURATES {
        return 1.0;
    }
    if x < -PHI_SATURATES {
        return 0.0;
    }
    let z = x.abs() * std::f64::consts::FRAC_1_SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * z);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-z * z).exp();
    if x >= 0.0 {
        0.5 + 0.5 * erf
    } else {
        0.5 - 0.5 * erf
    }
}

/// Renders stereo frames of scenes for one rig. Building one precomputes every pixel's
/// ray for both eyes (~0.2 s for HD720); reuse it.
#[derive(Debug)]
pub struct Renderer {
    rig: StereoRig,
    rays: [Vec<[f32; 2]>; 2],
    noise: Vec<f32>,
}

/// One eye's view of the scene objects.
struct Eye<'a> {
    k: &'a Intrinsics,
    rays: &'a [[f32; 2]],
    width: usize,
    height: usize,
    /// Eye ← base.
    from_base: Isometry3<f64>,
    /// Eye ← left camera.
    from_camera: Isometry3<f64>,
    /// The effects, and the lights in this eye's frame when illumination is on.
    photometry: &'a Photometry,
    lights: Option<EyeLights>,
}

/// A rectangle of pixels, inclusive-exclusive.
#[derive(Debug, Clone, Copy)]
struct Roi {
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
}

impl Renderer {
    /// A renderer for `rig`.
    pub fn new(rig: &StereoRig) -> Renderer {
        let (w, h) = (rig.size.width as usize, rig.size.height as usize);
        let grid = |k: &Intrinsics| {
            let mut v = Vec::with_capacity(w * h);
            for y in 0..h {
                for x in 0..w {
                    let (nx, ny) = k.undistort_pixel(x as f64, y as f64);
                    v.push([nx as f32, ny as f32]);
                }
            }
            v
        };
        let mut rng = ChaCha8Rng::seed_from_u64(0x5eed_0fca_3e7a);
        let noise = (0..1usize << NOISE_BITS)
            .map(|_| {
                // Box–Muller.
                let u1: f64 = rng.gen_range(f64::MIN_POSITIVE..1.0);
                let u2: f64 = rng.gen();
                ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
            })
            .collect();
        Renderer {
            rig: *rig,
            rays: [grid(&rig.left), grid(&rig.right)],
            noise,
        }
    }

    /// The rig this renderer was built for.
    pub fn rig(&self) -> &StereoRig {
        &self.rig
    }

    /// Renders both eyes. The scene's rig must be this renderer's (else the frame is
    /// rendered with this renderer's rays and the scene's intrinsics would be ignored).
    pub fn render(&self, scene: &Scene) -> StereoFrame {
        let (w, h) = (self.rig.size.width as usize, self.rig.size.height as usize);
        let right_from_left = Isometry3::from_parts(
            self.rig.translation().into(),
            nalgebra::UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix(
                &self.rig.rotation_matrix(),
            )),
        );
        // The two eyes are independent: one thread each, the same pixels as one after the
        // other (the noise is seeded per eye).
        let (left, right) = std::thread::scope(|t| {
            let right = t.spawn(|| self.render_eye(scene, 1, &right_from_left));
            let left = self.render_eye(scene, 0, &right_from_left);
            let right = right
                .join()
                .unwrap_or_else(|_| self.render_eye(scene, 1, &right_from_left));
            (left, right)
        });
        StereoFrame {
            width: w as u32,
            height: h as u32,
            left,
            right,
            sequence: 0,
            timestamp_ns: 0,
        }
    }

    /// One eye (0 left, 1 right) of `scene`: the mean of the sub-frames over the exposure
    /// when the camera moves and motion blur is on, else the frame at the instant.
    fn render_eye(&self, scene: &Scene, i: usize, right_from_left: &Isometry3<f64>) -> Vec<u8> {
        let img = match (&scene.photometry.motion, scene.exposure_path.len()) {
            (Some(_), n) if n > 0 => {
                let mut sum: Vec<f32> = Vec::new();
                for pose in &scene.exposure_path {
                    let sub = self.shade_eye(scene, i, right_from_left, &pose.inverse());
                    if sum.is_empty() {
                        sum = sub;
                    } else {
                        sum.iter_mut().zip(&sub).for_each(|(a, b)| *a += b);
                    }
                }
                let k = 1.0 / n as f32;
                sum.iter_mut().for_each(|v| *v *= k);
                sum
            }
            _ => self.shade_eye(scene, i, right_from_left, &scene.base_from_camera.inverse()),
        };
        match &scene.photometry.sensor {
            None => self.finish(&img, &scene.optics, scene.noise_seed, i as u64),
            Some(sensor) => self.finish_sensor(&img, sensor, scene, i),
        }
    }

    /// The scene's light reaching one eye's pixels, before the sensor (grey levels).
    fn shade_eye(
        &self,
        scene: &Scene,
        i: usize,
        right_from_left: &Isometry3<f64>,
        cam_from_base: &Isometry3<f64>,
    ) -> Vec<f32> {
        let (w, h) = (self.rig.size.width as usize, self.rig.size.height as usize);
        let k = if i == 0 {
            &self.rig.left
        } else {
            &self.rig.right
        };
        let from_camera = if i == 0 {
            Isometry3::identity()
        } else {
            *right_from_left
        };
        let eye = Eye {
            k,
            rays: &self.rays[i],
            width: w,
            height: h,
            from_base: from_camera * cam_from_base,
            from_camera,
            photometry: &scene.photometry,
            lights: None,
        };
        let eye = Eye {
            lights: eye_lights(&eye, scene),
            ..eye
        };
        let mut img = vec![scene.optics.background_gray as f32; w * h];
        // Painter's order: far objects first.
        let mut items: Vec<(f64, Item)> = Vec::new();
        if let Some(b) = &scene.board {
            let c = eye.from_base * b.base_from_board * nalgebra::Point3::from(b.centre_board_m());
            items.push((c.z, Item::Board(b)));
        }
        for blk in &scene.blocks {
            let c = eye.from_base * blk.base_from_face * nalgebra::Point3::origin();
            items.push((c.z, Item::Block(blk)));
        }
        if let Some(n) = &scene.needle {
            // Keyed by its nearest end, the root at the flange: a needle touching a face
            // is in front of it, though its apex has the face's depth.
            let tip = eye.from_camera * nalgebra::Point3::from(n.tip_camera_m);
            let root = eye.from_camera
                * nalgebra::Point3::from(n.tip_camera_m + n.axis_camera * n.length_m);
            items.push((tip.z.min(root.z), Item::Needle(n)));
        }
        items.sort_by(|a, b| b.0.total_cmp(&a.0));
        for (_, item) in items {
            match item {
                Item::Board(b) => draw_board(&eye, b, &scene.optics, &mut img),
                Item::Block(b) => draw_block(&eye, b, &scene.optics, &mut img),
                Item::Needle(n) => draw_needle(&eye, n, &scene.optics, &mut img),
            }
        }
        img
    }

    /// Noise and quantisation. The noise is a seeded walk through a fixed table of
    /// normal deviates: deterministic per seed, cheap per frame.
    fn finish(&self, img: &[f32], optics: &Optics, seed: u64, eye: u64) -> Vec<u8> {
        // A contiguous window of the table at a seeded offset: streaming reads, and a
        // different deviate at every pixel from one frame to the next.
        let s = splitmix(seed ^ (eye.wrapping_mul(0x9e37_79b9_7f4a_7c15)));
        let mask = (1usize << NOISE_BITS) - 1;
        let offset = (s as usize) & mask;
        let sigma = optics.noise_dn as f32;
        let mut out = Vec::with_capacity(img.len());
        let mut i = 0;
        while i < img.len() {
            let start = (offset + i) & mask;
            let run = (mask + 1 - start).min(img.len() - i);
            let noise = &self.noise[start..start + run];
            out.extend(
                img[i..i + run]
                    .iter()
                    .zip(noise)
                    .map(|(&v, &n)| (v + sigma * n).round().clamp(0.0, 255.0) as u8),
            );
            i += run;
        }
        out
    }

    /// The sensor model: vignetting and flicker scale the signal, which becomes electrons
    /// with shot and read noise, clips at full well, and is converted to DN and clipped at
    /// 255. Deviates come from the table at offsets drawn from the photometric seed and the
    /// frame's noise seed, so a frame repeats.
    fn finish_sensor(&self, img: &[f32], sensor: &Sensor, scene: &Scene, eye: usize) -> Vec<u8> {
        let frame_seed = splitmix(scene.photometry.seed ^ splitmix(scene.noise_seed));
        // The flicker is one draw per frame, shared by both eyes.
        let mut frame_rng = ChaCha8Rng::seed_from_u64(frame_seed);
        let flicker = 1.0 + sensor.flicker * standard_normal(&mut frame_rng);
        let mut eye_rng = ChaCha8Rng::seed_from_u64(frame_seed ^ (eye as u64 + 1));
        let mask = (1usize << NOISE_BITS) - 1;
        let (shot_at, read_at) = (
            eye_rng.gen::<u64>() as usize & mask,
            eye_rng.gen::<u64>() as usize & mask,
        );
        // f32 inside the loop: a signal of 54 000 e⁻ keeps 0.004 e⁻ of resolution, far below
        // its shot noise, at half the cost of f64.
        let g = sensor.dn_per_e() as f32;
        let inv_g = 1.0 / g;
        let full_well = sensor.full_well_e as f32;
        let read = sensor.read_noise_e as f32;
        let flicker = flicker as f32;
        let half_n = sensor.vignetting_exponent / 2.0;
        let vignetting = half_n != 0.0;
        let half_int = (half_n.fract() == 0.0).then_some(half_n as i32);
        let half_n = half_n as f32;
        let rays = &self.rays[eye];
        let noise = &self.noise;
        let mut out = vec![0u8; img.len()];
        for (k, (o, (&v, ray))) in out.iter_mut().zip(img.iter().zip(rays)).enumerate() {
            let mut mean_dn = v * flicker;
            if vignetting {
                // cos² θ = 1/(1 + r²) for the ray (x, y, 1); an integer power is several
                // times cheaper than powf.
                let cos2 = 1.0 / (1.0 + ray[0] * ray[0] + ray[1] * ray[1]);
                mean_dn *= match half_int {
                    Some(2) => cos2 * cos2,
                    Some(n) => cos2.powi(n),
                    None => cos2.powf(half_n),
                };
            }
            let mean_e = (mean_dn * inv_g).max(0.0);
            let mut e = mean_e + read * noise[(read_at + k) & mask];
            if sensor.shot_noise {
                e += mean_e.sqrt() * noise[(shot_at + k) & mask];
            }
            *o = (e.clamp(0.0, full_well) * g).round().clamp(0.0, 255.0) as u8;
        }
        out
    }
}

/// One standard normal deviate (Box–Muller).
fn standard_normal(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.gen_range(f64::MIN_POSITIVE..1.0);
    let u2: f64 = rng.gen();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The lights in an eye's frame, with the needle and flange as shadow casters; `None`
/// when illumination is off and the needle is matt (nothing to light).
fn eye_lights(eye: &Eye, scene: &Scene) -> Option<EyeLights> {
    let p = &scene.photometry;
    let to_eye = |frame: LightFrame| match frame {
        LightFrame::Base => eye.from_base,
        LightFrame::Camera => eye.from_camera,
    };
    match &p.illumination {
        Some(ill) => {
            let lights = ill
                .lights
                .iter()
                .map(|l| {
                    let iso = to_eye(l.frame);
                    let kind = match l.kind {
                        LightKind::Directional { toward } => LightKind::Directional {
                            toward: (iso.rotation * toward).normalize(),
                        },
                        LightKind::Point {
                            position_m,
                            reference_m,
                        } => LightKind::Point {
                            position_m: (iso * nalgebra::Point3::from(position_m)).coords,
                            reference_m,
                        },
                    };
                    (kind, l.intensity)
                })
                .collect();
            let occluders = (ill.shadows).then(|| {
                let needle = scene.needle.map(|n| NeedleCaster {
                    tip: (eye.from_camera * nalgebra::Point3::from(n.tip_camera_m)).coords,
                    axis: (eye.from_camera.rotation * n.axis_camera).normalize(),
                    length_m: n.length_m,
                    radius_m: n.radius_m,
                    tip_length_m: n.tip_length_m,
                    tip_radius_m: p.needle.map_or(0.0, |f| f.tip_radius_m),
                });
                let flange =
                    needle.map(|n| (n.tip + n.axis * n.length_m, n.axis, ill.flange_radius_m));
                Occluders { needle, flange }
            });
            Some(EyeLights {
                ambient: ill.ambient,
                lights,
                occluders,
                penumbra_m: ill.penumbra_m,
            })
        }
        None => {
            // A highlight needs a light: without illumination, a lamp at the eye.
            let finish = p.needle?;
            if finish.specular <= 0.0 {
                return None;
            }
            Some(EyeLights {
                ambient: 1.0,
                lights: vec![(
                    LightKind::Directional {
                        toward: -Vector3::z(),
                    },
                    1.0,
                )],
                occluders: None,
                penumbra_m: 1e-4,
            })
        }
    }
}

enum Item<'a> {
    Board(&'a Checkerboard),
    Block(&'a TargetBlock),
    Needle(&'a Needle),
}

impl Eye<'_> {
    /// Bounding box of projected points (eye frame), grown by `margin` px and clipped.
    fn roi(&self, pts: &[Vector3<f64>], margin: f64) -> Option<Roi> {
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        let mut any = false;
        for p in pts {
            if p.z < 1e-3 || (p.x / p.z).abs() > 2.0 || (p.y / p.z).abs() > 2.0 {
                continue;
            }
            if let Some(q) = self.k.project(p) {
                any = true;
                x0 = x0.min(q.x);
                y0 = y0.min(q.y);
                x1 = x1.max(q.x);
                y1 = y1.max(q.y);
            }
        }
        if !any {
            return None;
        }
        let clip = |v: f64, hi: usize| v.clamp(0.0, hi as f64) as usize;
        let roi = Roi {
            x0: clip(x0 - margin, self.width),
            y0: clip(y0 - margin, self.height),
            x1: clip(x1 + margin + 1.0, self.width),
            y1: clip(y1 + margin + 1.0, self.height),
        };
        (roi.x1 > roi.x0 && roi.y1 > roi.y0).then_some(roi)
    }

    /// Pixels per metre along a plane direction at a plane point (eye frame).
    fn scale(&self, p: &Vector3<f64>, dir: &Vector3<f64>) -> f64 {
        let h = 1e-4;
        match (self.k.project(p), self.k.project(&(p + dir * h))) {
            (Some(a), Some(b)) => (b - a).norm() / h,
            _ => self.k.fx / p.z.max(1e-3),
        }
    }
}

/// A plane in an eye's frame: origin, in-plane axes, normal.
struct Plane {
    o: Vector3<f64>,
    ex: Vector3<f64>,
    ey: Vector3<f64>,
    n: Vector3<f64>,
}

impl Plane {
    fn new(eye_from_plane: &Isometry3<f64>) -> Plane {
        let r = eye_from_plane.rotation;
        Plane {
            o: eye_from_plane.translation.vector,
            ex: r * Vector3::x(),
            ey: r * Vector3::y(),
            n: r * Vector3::z(),
        }
    }

    /// Plane coordinates where the ray (x, y, 1) meets the plane, and the depth there.
    #[inline]
    fn hit(&self, ray: [f32; 2]) -> Option<(f64, f64, f64)> {
        let d = Vector3::new(ray[0] as f64, ray[1] as f64, 1.0);
        let denom = d.dot(&self.n);
        if denom.abs() < 1e-9 {
            return None;
        }
        let lambda = self.o.dot(&self.n) / denom;
        if lambda <= 0.0 {
            return None;
        }
        let q = d * lambda - self.o;
        Some((q.dot(&self.ex), q.dot(&self.ey), lambda))
    }

    /// [`Plane::hit`] on a face bowed back by `sag` at distance `a` from the origin
    /// (height `w = −sag·(u² + v²)/a²` along the normal): plane coordinates, depth, and
    /// the height, by two fixed-point steps from the flat hit (the bow is ≪ the depth).
    #[inline]
    fn hit_bowed(&self, ray: [f32; 2], sag: f64, a: f64) -> Option<(f64, f64, f64, f64)> {
        let (mut u, mut v, mut lambda) = self.hit(ray)?;
        let d = Vector3::new(ray[0] as f64, ray[1] as f64, 1.0);
        let (denom, on) = (d.dot(&self.n), self.o.dot(&self.n));
        let mut w = 0.0;
        for _ in 0..2 {
            w = -sag * (u * u + v * v) / (a * a);
            lambda = (on + w) / denom;
            let q = d * lambda - self.o;
            u = q.dot(&self.ex);
            v = q.dot(&self.ey);
        }
        Some((u, v, lambda, w))
    }
}

/// Coverage across a strip of half-width `half` at signed offset `t` (same units as σ).
#[inline]
fn strip(t: f64, half: f64, sigma: f64) -> f64 {
    phi((half - t) / sigma) - phi((-half - t) / sigma)
}

fn draw_block(eye: &Eye, b: &TargetBlock, optics: &Optics, img: &mut [f32]) {
    let pose = eye.from_base * b.base_from_face;
    let plane = Plane::new(&pose);
    if plane.n.dot(&plane.o) >= 0.0 {
        return; // face turned away
    }
    let a = b.size_m / 2.0;
    let corners: Vec<Vector3<f64>> = [(-a, -a), (a, -a), (a, a), (-a, a), (0.0, 0.0)]
        .iter()
        .map(|&(x, y)| plane.o + plane.ex * x + plane.ey * y)
        .collect();
    let sigma = optics.sigma_px(plane.o.z);
    let Some(roi) = eye.roi(&corners, 4.0 * sigma + 2.0) else {
        return;
    };
    // Pixels per metre along the face axes at the centre; depth ratio corrects elsewhere.
    let kx = eye.scale(&plane.o, &plane.ex);
    let ky = eye.scale(&plane.o, &plane.ey);
    let z0 = plane.o.z;
    let (l, mut hw) = (b.cross_half_length_m, b.line_width_m / 2.0);
    let print = eye.photometry.print;
    let mut line_gray = b.line_gray;
    if let Some(p) = &print {
        hw *= 1.0 + p.ink_spread;
        line_gray = b.face_gray - p.mark_contrast * (b.face_gray - b.line_gray);
    }
    let sag = print.map_or(0.0, |p| p.face_sag_m);
    for y in roi.y0..roi.y1 {
        for x in roi.x0..roi.x1 {
            let i = y * eye.width + x;
            let (u, v, z, w) = if sag != 0.0 {
                match plane.hit_bowed(eye.rays[i], sag, a) {
                    Some(hit) => hit,
                    None => continue,
                }
            } else {
                match plane.hit(eye.rays[i]) {
                    Some((u, v, z)) => (u, v, z, 0.0),
                    None => continue,
                }
            };
            let (sx, sy) = (kx * z0 / z / sigma, ky * z0 / z / sigma);
            let face = phi((a - u.abs()) * sx) * phi((a - v.abs()) * sy);
            if face <= 0.0 {
                continue;
            }
            let cross = match &b.tag {
                Some(tag) => tag.coverage(u, v, sx, sy),
                None => {
                    let line_x = strip(v * sy, hw * sy, 1.0) * phi((l - u.abs()) * sx);
                    let line_y = strip(u * sx, hw * sx, 1.0) * phi((l - v.abs()) * sy);
                    line_x + line_y - line_x * line_y
                }
            };
            let mut value = b.face_gray * (1.0 - cross) + line_gray * cross;
            if let Some(p) = &print {
                if p.texture != 0.0 {
                    let g = p.texture_grain_m;
                    value *= 1.0 + p.texture * value_noise(u / g, v / g, eye.photometry.seed);
                }
            }
            if let Some(lights) = &eye.lights {
                if eye.photometry.illumination.is_some() {
                    // The bowed face's normal tilts with the slope of its height.
                    let k = 2.0 * sag / (a * a);
                    let n = (plane.n + plane.ex * (k * u) + plane.ey * (k * v)).normalize();
                    let point = plane.o + plane.ex * u + plane.ey * v + plane.n * w;
                    value *= lights.irradiance(&point, &n);
                }
            }
            let p = &mut img[i];
            *p += (face * (value - *p as f64)) as f32;
        }
    }
}

fn draw_board(eye: &Eye, b: &Checkerboard, optics: &Optics, img: &mut [f32]) {
    let pose = eye.from_base * b.base_from_board;
    let plane = Plane::new(&pose);
    if plane.n.dot(&plane.o) >= 0.0 {
        return;
    }
    let (wx, wy) = (
        b.squares_x as f64 * b.square_m,
        b.squares_y as f64 * b.square_m,
    );
    let m = b.margin_m;
    let mut pts = Vec::new();
    for i in 0..=8 {
        for j in 0..=8 {
            let u = -m + (wx + 2.0 * m) * i as f64 / 8.0;
            let v = -m + (wy + 2.0 * m) * j as f64 / 8.0;
            pts.push(plane.o + plane.ex * u + plane.ey * v);
        }
    }
    let centre = plane.o + plane.ex * (wx / 2.0) + plane.ey * (wy / 2.0);
    let sigma = optics.sigma_px(centre.z);
    let Some(roi) = eye.roi(&pts, 4.0 * sigma + 2.0) else {
        return;
    };
    let kx = eye.scale(&centre, &plane.ex);
    let ky = eye.scale(&centre, &plane.ey);
    let z0 = centre.z;
    let sq = b.square_m;
    let square_wave = |c: f64, s: f64| {
        let q = c / sq;
        let k = q.floor();
        let frac = q - k;
        let d = frac.min(1.0 - frac) * sq * s;
        let sign = if (k as i64).rem_euclid(2) == 0 {
            1.0
        } else {
            -1.0
        };
        sign * (2.0 * phi(d) - 1.0)
    };
    for y in roi.y0..roi.y1 {
        for x in roi.x0..roi.x1 {
            let i = y * eye.width + x;
            let Some((u, v, z)) = plane.hit(eye.rays[i]) else {
                continue;
            };
            let (sx, sy) = (kx * z0 / z / sigma, ky * z0 / z / sigma);
            let board = phi((u + m) * sx)
                * phi((wx + m - u) * sx)
                * phi((v + m) * sy)
                * phi((wy + m - v) * sy);
            if board <= 1e-6 {
                continue;
            }
            let inside = phi(u * sx) * phi((wx - u) * sx) * phi(v * sy) * phi((wy - v) * sy);
            // +1 = light: the square at the origin is dark.
            let pattern = -square_wave(u, sx) * square_wave(v, sy);
            let checker = b.dark + (b.light - b.dark) * 0.5 * (1.0 + pattern);
            let mut value = inside * checker + (1.0 - inside) * b.light;
            if let Some(lights) = &eye.lights {
                if eye.photometry.illumination.is_some() {
                    value *= lights.irradiance(&(plane.o + plane.ex * u + plane.ey * v), &plane.n);
                }
            }
            let p = &mut img[i];
            *p += (board * (value - *p as f64)) as f32;
        }
    }
}

fn draw_needle(eye: &Eye, n: &Needle, optics: &Optics, img: &mut [f32]) {
    let tip = eye.from_camera * nalgebra::Point3::from(n.tip_camera_m);
    let tip = tip.coords;
    let axis = (eye.from_camera.rotation * n.axis_camera).normalize();
    let sigma = optics.sigma_px(tip.z);
    let steps = 64;
    let pts: Vec<Vector3<f64>> = (0..=steps)
        .map(|k| tip + axis * (n.length_m * k as f64 / steps as f64))
        .filter(|p| p.z > 0.005)
        .collect();
    let margin = n.radius_m * eye.k.fx
        / pts.iter().map(|p| p.z).fold(f64::MAX, f64::min).max(0.005)
        + 4.0 * sigma
        + 2.0;
    let Some(roi) = eye.roi(&pts, margin.min(200.0)) else {
        return;
    };
    let fpx = eye.k.fx;
    let finish = eye.photometry.needle;
    for y in roi.y0..roi.y1 {
        for x in roi.x0..roi.x1 {
            let i = y * eye.width + x;
            let r = eye.rays[i];
            let d = Vector3::new(r[0] as f64, r[1] as f64, 1.0);
            let d2 = d.norm_squared();
            // Closest approach of the ray t·d and the axis tip + s·axis.
            let b = d.dot(&axis);
            let c = d.dot(&tip);
            let e = axis.dot(&tip);
            let den = d2 - b * b;
            if den <= 1e-12 {
                continue;
            }
            let t = (c - b * e) / den;
            let s = (b * c - d2 * e) / den;
            if t <= 0.0 || s < 0.0 || s > n.length_m {
                continue;
            }
            let radius = match &finish {
                Some(f) if f.tip_radius_m > 0.0 => {
                    needle_radius(s, n.radius_m, n.tip_length_m, f.tip_radius_m)
                }
                _ => n.radius_m * (s / n.tip_length_m).min(1.0),
            };
            let dist = (d * t - (tip + axis * s)).norm();
            let z = t;
            let px = fpx / z / sigma;
            let cover = strip(dist * px, radius * px, 1.0);
            if cover <= 0.0 {
                continue;
            }
            let gray = match &eye.lights {
                None => n.gray,
                Some(lights) => {
                    // The surface the ray meets: off the axis by `dist` across, and toward
                    // the eye by the rest of the radius.
                    let on_axis = tip + axis * s;
                    let across = d * t - on_axis;
                    let to_eye = -on_axis - axis * (-on_axis).dot(&axis);
                    let r = radius.max(1e-9);
                    let c = (across.norm() / r).min(1.0);
                    let n_across = across.try_normalize(1e-15).unwrap_or_else(Vector3::zeros);
                    let n_eye = to_eye.try_normalize(1e-15).unwrap_or_else(Vector3::zeros);
                    let normal = (n_across * c + n_eye * (1.0 - c * c).sqrt())
                        .try_normalize(1e-15)
                        .unwrap_or(n_eye);
                    let point = on_axis + normal * r;
                    let diffuse = if eye.photometry.illumination.is_some() {
                        lights.diffuse(&point, &normal)
                    } else {
                        1.0
                    };
                    let spec = finish.map_or(0.0, |f| {
                        f.specular * lights.specular(&point, &normal, f.shininess)
                    });
                    n.gray * diffuse + 255.0 * spec
                }
            };
            let p = &mut img[i];
            *p += (cover * (gray - *p as f64)) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phi_is_accurate_and_antisymmetric() {
        assert!((phi(0.0) - 0.5).abs() < 1e-9);
        assert!((phi(1.0) - 0.841_344_746).abs() < 2e-7);
        assert!((phi(-1.96) - 0.024_997_895).abs() < 2e-7);
        for x in [0.1, 0.7, 2.5, 8.4, 8.6, 30.0] {
            assert!((phi(x) + phi(-x) - 1.0).abs() < 1e-15);
        }
        // The saturated tails join the polynomial without a step.
        for x in [PHI_SATURATES - 1e-9, PHI_SATURATES + 1e-9] {
            assert!((phi(x) - 1.0).abs() < 1e-16, "phi({x})");
            assert!(phi(-x).abs() < 1e-16, "phi(-{x})");
        }
    }
}
