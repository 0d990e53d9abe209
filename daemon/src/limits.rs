//! The Cartesian half of the safety gate: where the tool may go. Safety planes (the table),
//! a keep-in box for the needle tip and keep-out boxes (the blocks), checked for every
//! motion along its whole joint path, not only at its end.
//!
//! # The tool
//! The tool is a set of [`Part`]s fixed to the flange: the needle tip (a point), points
//! along the needle back to the flange (`limits.needle_step_mm` apart), and spheres that
//! bound the flange and the camera (`limits.spheres`). Every part stays on the allowed side
//! of every plane and outside every keep-out box; the tip also stays in the keep-in box.
//!
//! # The target's face
//! A reach's target is on a block's face: the needle (its tip and its points, not the
//! spheres) may enter a keep-out box within `limits.target_radius_mm` of a reach target
//! that lies within that distance of the box, and no deeper than `limits.face_depth_mm`
//! below the box's surface. A needle that comes down along its axis onto the mark stays in
//! that allowance; a needle that sweeps sideways through the block, or a camera that
//! touches it, does not. A tip that already sits in such an allowance (after a reach) may
//! move out of it the same way: where the tip starts counts as a target.
//!
//! # Along the path: the sampling argument
//! A movej moves the joints along the straight line from one waypoint to the next; a blend
//! at a waypoint `w` between legs `P → w` and `w → N` stays in the joint-space
//! parallelogram `w + u (P − w) + v (N − w)`, `u, v ∈ [0, 1]` (the controller superposes
//! the end of one leg with the start of the next). [`CartesianLimits::check_path`] proves
//! every such segment and parallelogram, with this bound:
//!
//! Turning joint `i` by `δ` moves any point fixed to the flange along a circle about the
//! joint's axis, by at most `rᵢ |δ|`, where `rᵢ` is the point's distance from the axis.
//! That distance is at most `Rᵢ = Σ_{k ≥ i} √(aₖ² + dₖ²) + |p|` (the DH translations after
//! the axis, and the point's offset `p` in the flange frame), whatever the joints are.
//! Moving the joints one after the other, for any two configurations
//! `|x(q) − x(q')| ≤ Σᵢ Rᵢ |qᵢ − q'ᵢ|`. Every clearance the gate computes (a signed
//! distance to a plane or a box, less a sphere's radius, or the allowance at the target)
//! changes by at most the distance its point moves. So over a cell of the path around a
//! sample `q_c` whose joints differ from `q_c` by at most `δᵢ`, the clearance is at least
//! `clearance(q_c) − h` with `h = Σᵢ Rᵢ δᵢ`. The gate bisects each segment (and
//! parallelogram) until every cell either has `clearance(q_c) ≥ h` (no point of it crosses
//! any limit) or `h ≤ margin` with `clearance(q_c) ≥ 0` (no point of it crosses a limit
//! by more than `limits.margin_mm`); a sample with a negative clearance is a refusal. The
//! step is thus derived from the bound, not guessed, and it is fine only near a limit.

use hp_arm::{joints_sub, Arm, Joints, Vector3};
use serde::{Deserialize, Serialize};

use crate::config::{BoxSpec, LimitsConfig};
use crate::safety::{Rule, SafetyError};

/// The most samples one path may take to prove before the gate gives up and refuses (a
/// path that grazes a limit over metres): far more than any path of hpd's needs.
pub const MAX_SAMPLES: usize = 400_000;

/// A box in the base frame, turned about the base z axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Cuboid {
    /// Its name, in refusals.
    pub name: String,
    centre: Vector3<f64>,
    half: Vector3<f64>,
    cos_yaw: f64,
    sin_yaw: f64,
}

impl Cuboid {
    /// The box of a configuration entry.
    pub fn from_spec(b: &BoxSpec) -> Self {
        Cuboid {
            name: b.name.clone(),
            centre: Vector3::from(b.center_m),
            half: Vector3::from(b.size_m) / 2.0,
            cos_yaw: b.yaw_rad.cos(),
            sin_yaw: b.yaw_rad.sin(),
        }
    }

    /// Signed distance of `p` from the box's surface (m): positive outside, negative
    /// inside. It changes by at most the distance `p` moves (what the sampling needs).
    pub fn signed_distance(&self, p: &Vector3<f64>) -> f64 {
        let d = p - self.centre;
        let local = Vector3::new(
            self.cos_yaw * d.x + self.sin_yaw * d.y,
            -self.sin_yaw * d.x + self.cos_yaw * d.y,
            d.z,
        );
        let q = local.abs() - self.half;
        let outside = q.map(|v| v.max(0.0)).norm();
        let inside = q.x.max(q.y).max(q.z).min(0.0);
        outside + inside
    }
}

/// A plane whose allowed side is `normal · p ≥ offset`.
#[derive(Debug, Clone, PartialEq)]
struct Plane {
    name: String,
    normal: Vector3<f64>,
    offset: f64,
}

/// A part of the tool: a point (radius 0) or a sphere fixed to the flange.
#[derive(Debug, Clone, PartialEq)]
pub struct Part {
    /// Its name, in refusals: `tip`, `needle 20 mm`, `sphere camera-left`.
    pub name: String,
    /// Centre in the flange frame (m).
    pub at_flange: Vector3<f64>,
    /// Radius (m); 0 for a point.
    pub radius_m: f64,
    /// Part of the needle: it may enter a keep-out box at the target.
    pub needle: bool,
}

/// Which limit a clearance is to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Limit {
    Plane(usize),
    KeepIn,
    KeepOut(usize),
}

/// The smallest clearance of the tool at one configuration, and what it is.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Worst {
    clearance_m: f64,
    part: usize,
    limit: Limit,
    point: Vector3<f64>,
}

/// How close one limit came along a checked path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LimitClearance {
    /// The rule (`safety-plane`, `keep-in`, `keep-out`).
    pub rule: String,
    /// The limit's name.
    pub limit: String,
    /// The smallest clearance of any part at any sample (mm).
    pub closest_mm: f64,
    /// The part that came closest.
    pub part: String,
}

/// What proving a path took.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PathClearance {
    /// Configurations evaluated.
    pub samples: usize,
    /// Per limit, how close the tool came.
    pub limits: Vec<LimitClearance>,
}

/// Where the needle may enter one keep-out box: near a target on its face.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Allowance {
    keep_out: usize,
    target: Vector3<f64>,
}

/// The Cartesian limits of a cell with the arm model whose tool they bound.
#[derive(Debug, Clone, PartialEq)]
pub struct CartesianLimits {
    arm: Arm,
    planes: Vec<Plane>,
    keep_in: Option<Cuboid>,
    keep_out: Vec<Cuboid>,
    parts: Vec<Part>,
    margin_m: f64,
    approach_m: f64,
    target_radius_m: f64,
    face_depth_m: f64,
    /// `Rᵢ` of the sampling argument (m per rad).
    lever_m: [f64; 6],
    /// Reach targets whose faces the needle may touch.
    targets: Vec<Vector3<f64>>,
}

impl CartesianLimits {
    /// The limits of a (validated) configuration for the tool of `arm`.
    pub fn new(config: &LimitsConfig, arm: Arm) -> Self {
        let mut c = CartesianLimits {
            arm,
            planes: config
                .planes
                .iter()
                .map(|p| {
                    let n = Vector3::from(p.normal);
                    let n = n / n.norm();
                    Plane {
                        name: p.name.clone(),
                        normal: n,
                        offset: p.offset_m,
                    }
                })
                .collect(),
            keep_in: config.keep_in.as_ref().map(Cuboid::from_spec),
            keep_out: config.keep_out.iter().map(Cuboid::from_spec).collect(),
            parts: Vec::new(),
            margin_m: config.margin_m,
            approach_m: config.approach_m,
            target_radius_m: config.target_radius_m,
            face_depth_m: config.face_depth_m,
            lever_m: [0.0; 6],
            targets: Vec::new(),
        };
        let tip = arm.tool().tip_offset();
        let mut parts = vec![Part {
            name: "tip".into(),
            at_flange: tip,
            radius_m: 0.0,
            needle: true,
        }];
        let n = (tip.norm() / config.needle_step_m).ceil() as usize;
        for k in 1..n {
            let back = tip.norm() * k as f64 / n as f64;
            parts.push(Part {
                name: format!("needle {:.0} mm", back * 1e3),
                at_flange: tip * (1.0 - k as f64 / n as f64),
                radius_m: 0.0,
                needle: true,
            });
        }
        parts.extend(config.spheres.iter().map(|s| Part {
            name: format!("sphere {}", s.name),
            at_flange: Vector3::from(s.center_m),
            radius_m: s.radius_m,
            needle: false,
        }));
        c.parts = parts;
        c.lever_m = c.lever_bound();
        c
    }

    /// The same limits for another model of the arm (the calibrated needle).
    pub fn with_arm(&self, arm: Arm) -> Self {
        let mut c = self.clone();
        c.arm = arm;
        let tip = c.arm.tool().tip_offset();
        let old = self.arm.tool().tip_offset();
        for p in c.parts.iter_mut().filter(|p| p.needle) {
            // A needle point keeps its fraction of the way from the flange to the tip.
            let f = if old.norm() > 0.0 {
                p.at_flange.norm() / old.norm()
            } else {
                1.0
            };
            p.at_flange = tip * f;
        }
        c.lever_m = c.lever_bound();
        c
    }

    /// The same limits with extra keep-out boxes (a reach's own: they only add limits).
    pub fn with_keep_out(&self, boxes: &[BoxSpec]) -> Self {
        let mut c = self.clone();
        c.keep_out.extend(boxes.iter().map(Cuboid::from_spec));
        c
    }

    /// The same limits with `target` as a reach target: the needle may arrive on its face.
    pub fn with_target(&self, target: Vector3<f64>) -> Self {
        let mut c = self.clone();
        c.targets.push(target);
        c
    }

    /// The parts of the tool.
    pub fn parts(&self) -> &[Part] {
        &self.parts
    }

    /// The most a point may cross a limit between samples (m).
    pub fn margin_m(&self) -> f64 {
        self.margin_m
    }

    /// How far above a face target the coarse approach stops before it comes down (m).
    pub fn approach_m(&self) -> f64 {
        self.approach_m
    }

    /// `Rᵢ`: the bound on any part's distance from joint i's axis (m), in every
    /// configuration (see the module's argument).
    pub fn lever_m(&self) -> &[f64; 6] {
        &self.lever_m
    }

    fn lever_bound(&self) -> [f64; 6] {
        let dh = self.arm.dh();
        let reach = self
            .parts
            .iter()
            .map(|p| p.at_flange.norm())
            .fold(0.0, f64::max);
        std::array::from_fn(|i| (i..6).map(|k| dh.a[k].hypot(dh.d[k])).sum::<f64>() + reach)
    }

    /// Whether the target lies on (or within the allowance of) a keep-out box's face:
    /// then the approach comes down onto it along the needle.
    pub fn target_on_a_face(&self, target: &Vector3<f64>) -> Option<&str> {
        self.keep_out
            .iter()
            .find(|b| b.signed_distance(target) <= self.target_radius_m)
            .map(|b| b.name.as_str())
    }

    /// The allowances of a check: every reach target near a keep-out box, and the tip at
    /// `from` if it sits in a box no deeper than the face depth (it may leave).
    fn allowances(&self, from: &Joints) -> Vec<Allowance> {
        let tip = self.arm.tip_position(from);
        let mut out = Vec::new();
        for (k, b) in self.keep_out.iter().enumerate() {
            for t in &self.targets {
                let d = b.signed_distance(t);
                if d <= self.target_radius_m && d >= -self.face_depth_m {
                    out.push(Allowance {
                        keep_out: k,
                        target: *t,
                    });
                }
            }
            let d = b.signed_distance(&tip);
            if d < 0.0 && d >= -self.face_depth_m {
                out.push(Allowance {
                    keep_out: k,
                    target: tip,
                });
            }
        }
        out
    }

    /// The smallest clearance of every part to every limit at `q` (m; negative: crossed),
    /// with the per-limit minima folded into `stats`.
    fn evaluate(&self, q: &Joints, allow: &[Allowance], stats: &mut Stats) -> Worst {
        stats.samples += 1;
        let flange = self.arm.flange_pose(q);
        let mut worst = Worst {
            clearance_m: f64::INFINITY,
            part: 0,
            limit: Limit::KeepIn,
            point: Vector3::zeros(),
        };
        for (pi, part) in self.parts.iter().enumerate() {
            let x = flange.transform_point(&part.at_flange.into()).coords;
            let mut note = |limit: Limit, c: f64, stats: &mut Stats| {
                stats.note(limit, c, pi);
                if c < worst.clearance_m {
                    worst = Worst {
                        clearance_m: c,
                        part: pi,
                        limit,
                        point: x,
                    };
                }
            };
            for (k, p) in self.planes.iter().enumerate() {
                let c = p.normal.dot(&x) - p.offset - part.radius_m;
                note(Limit::Plane(k), c, stats);
            }
            if pi == 0 {
                if let Some(b) = &self.keep_in {
                    note(Limit::KeepIn, -b.signed_distance(&x), stats);
                }
            }
            for (k, b) in self.keep_out.iter().enumerate() {
                let d = b.signed_distance(&x);
                let mut c = d - part.radius_m;
                if part.needle {
                    for a in allow.iter().filter(|a| a.keep_out == k) {
                        let inside_allowance = (self.target_radius_m - (x - a.target).norm())
                            .min(d + self.face_depth_m);
                        c = c.max(inside_allowance);
                    }
                }
                note(Limit::KeepOut(k), c, stats);
            }
        }
        worst
    }

    /// Proves a path of joint-interpolated legs from `from` through `waypoints`, with a
    /// blend at inner waypoint k when `blend_radii_m[k] > 0`: every waypoint, every leg and
    /// every blend's parallelogram (see the module's argument). The refusal names the
    /// rule, the part, the point (mm) and the limit.
    pub fn check_path(
        &self,
        from: &Joints,
        waypoints: &[Joints],
        blend_radii_m: &[f64],
    ) -> Result<PathClearance, SafetyError> {
        let allow = self.allowances(from);
        let mut stats = Stats::new(self);
        let n = waypoints.len();
        let at = |k: usize| {
            if n == 1 {
                "the target".to_string()
            } else if k + 1 == n {
                format!("waypoint {n} of {n} (the target)")
            } else {
                format!("waypoint {} of {n}", k + 1)
            }
        };
        // The target first: a target that crosses a limit is named as such, whatever the
        // way to it would meet first.
        let order = n.checked_sub(1).into_iter().chain(0..n.saturating_sub(1));
        for k in order {
            let w = self.evaluate(&waypoints[k], &allow, &mut stats);
            if w.clearance_m < 0.0 {
                return Err(self.refusal(&at(k), &w));
            }
        }
        let mut prev = *from;
        for (k, q) in waypoints.iter().enumerate() {
            let g = joints_sub(q, &prev);
            self.prove(&prev, &[g], &allow, &mut stats)
                .map_err(|e| self.named(e, &format!("the leg to {}", at(k))))?;
            prev = *q;
        }
        for k in 0..n.saturating_sub(1) {
            if blend_radii_m.get(k).is_none_or(|r| *r <= 0.0) {
                continue;
            }
            let before = if k == 0 { *from } else { waypoints[k - 1] };
            let w = waypoints[k];
            let gens = [joints_sub(&before, &w), joints_sub(&waypoints[k + 1], &w)];
            self.prove(&w, &gens, &allow, &mut stats)
                .map_err(|e| self.named(e, &format!("the blend at {}", at(k))))?;
        }
        Ok(stats.report(self))
    }

    /// Whether the tool at `q` (a reach's goal) is clear of every limit, with the arm at
    /// `from` now; the refusal names the part, the point and the limit.
    pub fn check_target(&self, from: &Joints, q: &Joints) -> Result<(), SafetyError> {
        let allow = self.allowances(from);
        let w = self.evaluate(q, &allow, &mut Stats::new(self));
        if w.clearance_m < 0.0 {
            return Err(self.refusal("the target", &w));
        }
        Ok(())
    }

    /// Whether the blend at inner waypoint `k` of a path from `from` stays clear (a planner
    /// that would blend there asks first, and stops at the waypoint otherwise).
    pub fn blend_clear(&self, from: &Joints, waypoints: &[Joints], k: usize) -> bool {
        if k + 1 >= waypoints.len() {
            return false;
        }
        let allow = self.allowances(from);
        let mut stats = Stats::new(self);
        let before = if k == 0 { *from } else { waypoints[k - 1] };
        let w = waypoints[k];
        let gens = [joints_sub(&before, &w), joints_sub(&waypoints[k + 1], &w)];
        self.prove(&w, &gens, &allow, &mut stats).is_ok()
    }

    /// Bisects the cell `origin + Σ tₖ gₖ`, `tₖ ∈ [0, 1]`, until every piece is proven.
    fn prove(
        &self,
        origin: &Joints,
        gens: &[Joints],
        allow: &[Allowance],
        stats: &mut Stats,
    ) -> Result<(), Unproven> {
        let m = gens.len();
        // The Cartesian length of each generator by the bound (m).
        let len: Vec<f64> = gens
            .iter()
            .map(|g| (0..6).map(|i| self.lever_m[i] * g[i].abs()).sum())
            .collect();
        let mut stack = vec![([0.0f64; 2], [1.0f64; 2])];
        while let Some((lo, hi)) = stack.pop() {
            if stats.samples > MAX_SAMPLES {
                return Err(Unproven::TooMany);
            }
            let q: Joints = std::array::from_fn(|i| {
                origin[i]
                    + (0..m)
                        .map(|k| gens[k][i] * (lo[k] + hi[k]) / 2.0)
                        .sum::<f64>()
            });
            let h: f64 = (0..m).map(|k| len[k] * (hi[k] - lo[k]) / 2.0).sum();
            let w = self.evaluate(&q, allow, stats);
            if w.clearance_m < 0.0 {
                return Err(Unproven::Crossed(w));
            }
            if w.clearance_m >= h || h <= self.margin_m {
                continue;
            }
            let k = (0..m)
                .max_by(|a, b| {
                    (len[*a] * (hi[*a] - lo[*a])).total_cmp(&(len[*b] * (hi[*b] - lo[*b])))
                })
                .unwrap_or(0);
            let mid = (lo[k] + hi[k]) / 2.0;
            let (mut hi1, mut lo2) = (hi, lo);
            hi1[k] = mid;
            lo2[k] = mid;
            // The far half first on the stack: the near half is proven first, so the first
            // crossing found along a leg is the earliest.
            stack.push((lo2, hi));
            stack.push((lo, hi1));
        }
        Ok(())
    }

    fn named(&self, e: Unproven, at: &str) -> SafetyError {
        match e {
            Unproven::Crossed(w) => self.refusal(at, &w),
            Unproven::TooMany => SafetyError {
                rule: Rule::KeepOut,
                detail: format!(
                    "{at}: not proven clear of the limits within {MAX_SAMPLES} samples \
                     (it runs along a limit); move away from it first"
                ),
            },
        }
    }

    fn refusal(&self, at: &str, w: &Worst) -> SafetyError {
        let part = &self.parts[w.part];
        let p = w.point * 1e3;
        let by_mm = -w.clearance_m * 1e3;
        let (rule, limit) = match w.limit {
            Limit::Plane(k) => {
                let pl = &self.planes[k];
                let n = pl.normal;
                (
                    Rule::SafetyPlane,
                    format!(
                        "beyond safety plane '{}' ({:.3}x + {:.3}y + {:.3}z ≥ {:.1} mm)",
                        pl.name,
                        n.x,
                        n.y,
                        n.z,
                        pl.offset * 1e3
                    ),
                )
            }
            Limit::KeepIn => (
                Rule::KeepIn,
                format!(
                    "outside the keep-in box '{}'",
                    self.keep_in.as_ref().map_or("", |b| b.name.as_str())
                ),
            ),
            Limit::KeepOut(k) => (
                Rule::KeepOut,
                format!("inside the keep-out box '{}'", self.keep_out[k].name),
            ),
        };
        let sphere = if part.radius_m > 0.0 {
            format!(" (radius {:.1} mm)", part.radius_m * 1e3)
        } else {
            String::new()
        };
        SafetyError {
            rule,
            detail: format!(
                "{at}: the {}{sphere} at ({:.1}, {:.1}, {:.1}) mm would be {by_mm:.1} mm {limit}",
                part.name, p.x, p.y, p.z
            ),
        }
    }
}

/// Why a piece of path is not proven.
enum Unproven {
    Crossed(Worst),
    TooMany,
}

/// Samples and per-limit minima of one check.
struct Stats {
    samples: usize,
    /// Per limit (planes, keep-in, keep-outs): the smallest clearance and its part.
    closest: Vec<(f64, usize)>,
    planes: usize,
}

impl Stats {
    fn new(c: &CartesianLimits) -> Self {
        Stats {
            samples: 0,
            closest: vec![(f64::INFINITY, 0); c.planes.len() + 1 + c.keep_out.len()],
            planes: c.planes.len(),
        }
    }

    fn index(&self, l: Limit) -> usize {
        match l {
            Limit::Plane(k) => k,
            Limit::KeepIn => self.planes,
            Limit::KeepOut(k) => self.planes + 1 + k,
        }
    }

    fn note(&mut self, l: Limit, c: f64, part: usize) {
        let i = self.index(l);
        if c < self.closest[i].0 {
            self.closest[i] = (c, part);
        }
    }

    fn report(&self, c: &CartesianLimits) -> PathClearance {
        let mut limits = Vec::new();
        let mut push = |rule: Rule, name: &str, l: Limit| {
            let (v, part) = self.closest[self.index(l)];
            if v.is_finite() {
                limits.push(LimitClearance {
                    rule: rule.name().into(),
                    limit: name.into(),
                    closest_mm: v * 1e3,
                    part: c.parts[part].name.clone(),
                });
            }
        };
        for (k, p) in c.planes.iter().enumerate() {
            push(Rule::SafetyPlane, &p.name, Limit::Plane(k));
        }
        if let Some(b) = &c.keep_in {
            push(Rule::KeepIn, &b.name, Limit::KeepIn);
        }
        for (k, b) in c.keep_out.iter().enumerate() {
            push(Rule::KeepOut, &b.name, Limit::KeepOut(k));
        }
        PathClearance {
            samples: self.samples,
            limits,
        }
    }
}

#[cfg(test)]
mod tests;
