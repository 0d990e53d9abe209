//! The safety gate: every motion passes [`SafetyGate::check`] before a byte goes to the
//! robot. The executor takes only an [`ApprovedMove`], which only the gate can make, so an
//! unchecked motion does not compile.
//!
//! A refusal is a [`SafetyError`] naming the [`Rule`]; nothing moves.

use std::time::{Duration, Instant};

use hp_arm::{Joint, JointLimits, Joints, Resolution};
use hp_rtde::{RobotMode, RuntimeState, SafetyMode};

use crate::limits::{CartesianLimits, PathClearance};

/// A move has arrived when every joint reads back within this of its target (rad): far
/// below the finest grid step. The robot waits for it; the gate allows for it, since it
/// measures a move from the joints read back, which sit this far off the grid.
pub const ARRIVED_TOLERANCE_RAD: f64 = 1e-4;

/// The rules of the gate, in the order they are checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Rule {
    /// There is a recent robot state.
    FreshState,
    /// The robot is powered and running.
    RobotRunning,
    /// Safety mode is NORMAL.
    SafetyNormal,
    /// The program state is one of the known values.
    ProgramStateKnown,
    /// Every target value is a finite number.
    FiniteTarget,
    /// The target is inside the hardware limits (±360°).
    HardwareLimits,
    /// The target is inside the working ranges of Table I.
    WorkingRange,
    /// No joint moves more than the step limit (10°) in one motion.
    StepLimit,
    /// Speed within its limit.
    SpeedLimit,
    /// Acceleration within its limit.
    AccelerationLimit,
    /// The target lies on the resolution grid.
    OnGrid,
    /// Every part of the tool stays on the allowed side of every safety plane (the table),
    /// along the whole path.
    SafetyPlane,
    /// The needle tip stays inside the keep-in box, along the whole path.
    KeepIn,
    /// No part of the tool enters a keep-out box (the needle only at the target's face),
    /// along the whole path.
    KeepOut,
}

impl Rule {
    /// Every rule, in the order they are checked.
    pub const ALL: [Rule; 14] = [
        Rule::FreshState,
        Rule::RobotRunning,
        Rule::SafetyNormal,
        Rule::ProgramStateKnown,
        Rule::FiniteTarget,
        Rule::HardwareLimits,
        Rule::WorkingRange,
        Rule::StepLimit,
        Rule::SpeedLimit,
        Rule::AccelerationLimit,
        Rule::OnGrid,
        Rule::SafetyPlane,
        Rule::KeepIn,
        Rule::KeepOut,
    ];

    /// A stable name, for logs, the journal and hpctl.
    pub fn name(self) -> &'static str {
        match self {
            Rule::FreshState => "fresh-state",
            Rule::RobotRunning => "robot-running",
            Rule::SafetyNormal => "safety-mode-normal",
            Rule::ProgramStateKnown => "program-state-known",
            Rule::FiniteTarget => "finite-target",
            Rule::HardwareLimits => "hardware-limits",
            Rule::WorkingRange => "working-range",
            Rule::StepLimit => "step-limit",
            Rule::SpeedLimit => "speed-limit",
            Rule::AccelerationLimit => "acceleration-limit",
            Rule::OnGrid => "on-grid",
            Rule::SafetyPlane => "safety-plane",
            Rule::KeepIn => "keep-in",
            Rule::KeepOut => "keep-out",
        }
    }
}

/// A refused motion: the rule and what broke it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("rule {}: {detail}", rule.name())]
pub struct SafetyError {
    /// The rule broken.
    pub rule: Rule,
    /// The values, in words.
    pub detail: String,
}

fn refuse(rule: Rule, detail: impl Into<String>) -> SafetyError {
    SafetyError {
        rule,
        detail: detail.into(),
    }
}

/// What the gate knows of the robot right now (from the RTDE stream).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiveState {
    /// Actual joint positions (rad).
    pub q: Joints,
    /// RTDE robot_mode.
    pub robot_mode: RobotMode,
    /// RTDE safety_mode.
    pub safety_mode: SafetyMode,
    /// RTDE runtime_state.
    pub runtime_state: RuntimeState,
    /// When the sample arrived.
    pub received: Instant,
}

/// The largest blend radius a path may ask for (m): a UR controller refuses radii that
/// overlap, and hpd's legs are centimetres long.
pub const MAX_BLEND_RADIUS_M: f64 = 0.02;

/// A motion the gate approved: joint target (and waypoints before it), speed and
/// acceleration. Only [`SafetyGate::check`] and [`SafetyGate::check_path`] make one.
#[derive(Debug, Clone, PartialEq)]
pub struct ApprovedMove {
    from: Joints,
    target: Joints,
    via: Vec<Joints>,
    blend_radii_m: Vec<f64>,
    speed_rad_s: f64,
    acceleration_rad_s2: f64,
    clearance: Option<PathClearance>,
}

impl ApprovedMove {
    /// How close the path came to each Cartesian limit, when the gate has them.
    pub fn clearance(&self) -> Option<&PathClearance> {
        self.clearance.as_ref()
    }

    /// The waypoints before the target, each passed with the blend radius of
    /// [`ApprovedMove::blend_radii_m`] at the same index (empty for a single move).
    pub fn via(&self) -> &[Joints] {
        &self.via
    }

    /// Blend radius at each waypoint of [`ApprovedMove::via`] (m, tool space; 0 stops).
    pub fn blend_radii_m(&self) -> &[f64] {
        &self.blend_radii_m
    }

    /// Where the arm was when the move was approved (rad).
    pub fn from(&self) -> &Joints {
        &self.from
    }

    /// The joint target (rad), on the grid.
    pub fn target(&self) -> &Joints {
        &self.target
    }

    /// Joint speed (rad/s).
    pub fn speed_rad_s(&self) -> f64 {
        self.speed_rad_s
    }

    /// Joint acceleration (rad/s²).
    pub fn acceleration_rad_s2(&self) -> f64 {
        self.acceleration_rad_s2
    }
}

/// The limits the gate enforces.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyGate {
    /// Table I working ranges.
    pub working: JointLimits,
    /// Hardware limits.
    pub hardware: JointLimits,
    /// Largest per-joint move of one motion (rad).
    pub max_step_rad: f64,
    /// Highest joint speed (rad/s).
    pub max_speed_rad_s: f64,
    /// Highest joint acceleration (rad/s²).
    pub max_acceleration_rad_s2: f64,
    /// The grid targets must lie on.
    pub resolution: Resolution,
    /// How old a state may be.
    pub max_state_age: Duration,
    /// Where the tool may go (safety planes, keep-in and keep-out boxes), checked along
    /// every path; `None`: joint rules only.
    pub cartesian: Option<CartesianLimits>,
}

impl SafetyGate {
    /// Tolerance of the grid check (rad): far below the finest step, above float noise.
    pub const GRID_TOLERANCE_RAD: f64 = 1e-9;
    /// Tolerance of the step check (rad), for float noise in q + Δq.
    pub const STEP_TOLERANCE_RAD: f64 = 1e-9;

    /// The gate of a configuration.
    pub fn from_config(m: &crate::config::MotionConfig) -> Self {
        SafetyGate {
            working: JointLimits::working_range(),
            hardware: JointLimits::hardware(),
            max_step_rad: m.max_step_rad.min(10f64.to_radians()),
            max_speed_rad_s: m.max_speed_rad_s,
            max_acceleration_rad_s2: m.max_acceleration_rad_s2,
            resolution: m.resolution,
            max_state_age: Duration::from_millis(500),
            cartesian: None,
        }
    }

    /// The same gate with Cartesian limits.
    pub fn with_limits(&self, limits: CartesianLimits) -> Self {
        SafetyGate {
            cartesian: Some(limits),
            ..self.clone()
        }
    }

    /// The same gate on another grid (a reach may ask for its own resolution).
    pub fn with_resolution(&self, resolution: Resolution) -> Self {
        SafetyGate {
            resolution,
            ..self.clone()
        }
    }

    /// The gate of one step of a recovery home with the arm at `q`, possibly outside the
    /// working ranges (a raw script or the pendant put it there): the same gate and the
    /// same rules, with each working range widened just enough to hold `q` (so a step may
    /// start out there and move in, never further out than the arm already is), the step
    /// limit cut to `max_step_rad` and the speed and acceleration limits to the ones given.
    /// Derived anew before every step, it narrows as the arm comes in and is the plain gate
    /// (slower) once the arm is inside. Outside the hardware limits there is no recovery
    /// by program: that is refused, nothing moves.
    pub fn for_recovery_from(
        &self,
        q: &Joints,
        max_step_rad: f64,
        max_speed_rad_s: f64,
        max_acceleration_rad_s2: f64,
    ) -> Result<SafetyGate, SafetyError> {
        self.hardware.check(q).map_err(|e| {
            refuse(
                Rule::HardwareLimits,
                format!(
                    "the arm is outside the hardware limits ({e}); no program may move it: \
                     move it back by hand (free drive on the pendant)"
                ),
            )
        })?;
        let lower: Joints = std::array::from_fn(|i| self.working.lower()[i].min(q[i]));
        let upper: Joints = std::array::from_fn(|i| self.working.upper()[i].max(q[i]));
        let working = JointLimits::new(lower, upper)
            .map_err(|e| refuse(Rule::WorkingRange, format!("recovery ranges: {e}")))?;
        Ok(SafetyGate {
            working,
            max_step_rad: self.max_step_rad.min(max_step_rad),
            max_speed_rad_s: self.max_speed_rad_s.min(max_speed_rad_s),
            max_acceleration_rad_s2: self.max_acceleration_rad_s2.min(max_acceleration_rad_s2),
            ..self.clone()
        })
    }

    /// The largest per-joint move a step planner may propose (rad): the step limit less the
    /// arrival tolerance, since the gate measures the move from the joints read back.
    pub fn step_room_rad(&self) -> f64 {
        self.max_step_rad - ARRIVED_TOLERANCE_RAD
    }

    /// Checks one motion from the live state to `target`; every rule, in [`Rule`] order.
    pub fn check(
        &self,
        live: Option<&LiveState>,
        target: &Joints,
        speed_rad_s: f64,
        acceleration_rad_s2: f64,
        now: Instant,
    ) -> Result<ApprovedMove, SafetyError> {
        self.check_path(live, &[*target], &[], speed_rad_s, acceleration_rad_s2, now)
    }

    /// Checks one motion through `waypoints` from the live state, blended at each inner
    /// waypoint with the radius `blend_radii_m[k]` (m, tool space, as a movej's `r`; missing
    /// radii are 0, a stop). Every waypoint passes every rule, the step limit measured from
    /// the waypoint before it, so a blended path is no longer a move than its legs; with
    /// [`SafetyGate::cartesian`] limits, every leg and blend is proven clear of them along
    /// its whole length ([`CartesianLimits::check_path`]).
    pub fn check_path(
        &self,
        live: Option<&LiveState>,
        waypoints: &[Joints],
        blend_radii_m: &[f64],
        speed_rad_s: f64,
        acceleration_rad_s2: f64,
        now: Instant,
    ) -> Result<ApprovedMove, SafetyError> {
        let live = live.ok_or_else(|| refuse(Rule::FreshState, "no robot state received yet"))?;
        self.check_state(live, now)?;
        let Some(last) = waypoints.last() else {
            return Err(refuse(Rule::FiniteTarget, "a motion without a target"));
        };
        let n = waypoints.len();
        let at = |k: usize| {
            if n == 1 {
                String::new()
            } else {
                format!("waypoint {} of {n}: ", k + 1)
            }
        };
        let mut from = live.q;
        for (k, target) in waypoints.iter().enumerate() {
            self.check_target(&from, target)
                .map_err(|e| refuse(e.rule, format!("{}{}", at(k), e.detail)))?;
            from = *target;
        }
        self.check_speeds(speed_rad_s, acceleration_rad_s2)?;
        for (k, target) in waypoints.iter().enumerate() {
            self.check_grid(target)
                .map_err(|e| refuse(e.rule, format!("{}{}", at(k), e.detail)))?;
        }
        let inner = n - 1;
        if let Some(r) = blend_radii_m
            .iter()
            .find(|r| !(r.is_finite() && (0.0..=MAX_BLEND_RADIUS_M).contains(*r)))
        {
            return Err(refuse(
                Rule::FiniteTarget,
                format!("blend radius {r} m is outside [0, {MAX_BLEND_RADIUS_M}] m"),
            ));
        }
        let blend_radii_m: Vec<f64> = (0..inner)
            .map(|k| blend_radii_m.get(k).copied().unwrap_or(0.0))
            .collect();
        let clearance = self
            .cartesian
            .as_ref()
            .map(|c| c.check_path(&live.q, waypoints, &blend_radii_m))
            .transpose()?;
        Ok(ApprovedMove {
            from: live.q,
            target: *last,
            via: waypoints[..inner].to_vec(),
            blend_radii_m,
            speed_rad_s,
            acceleration_rad_s2,
            clearance,
        })
    }

    /// The robot's own state: fresh, running, NORMAL, a known program state.
    fn check_state(&self, live: &LiveState, now: Instant) -> Result<(), SafetyError> {
        let age = now.saturating_duration_since(live.received);
        if age > self.max_state_age {
            return Err(refuse(
                Rule::FreshState,
                format!(
                    "the latest robot state is {:.3} s old (limit {:.3} s)",
                    age.as_secs_f64(),
                    self.max_state_age.as_secs_f64()
                ),
            ));
        }
        if live.robot_mode != RobotMode::Running {
            return Err(refuse(
                Rule::RobotRunning,
                format!(
                    "robot mode is {} ({}: {}), not 7 (RUNNING); `hpctl recover` says what to do",
                    live.robot_mode.value(),
                    live.robot_mode.word().unwrap_or("unknown"),
                    live.robot_mode.describe()
                ),
            ));
        }
        if live.safety_mode != SafetyMode::Normal {
            return Err(refuse(
                Rule::SafetyNormal,
                format!(
                    "safety mode is {} ({}: {}), not 1 (NORMAL); `hpctl recover` says what to do",
                    live.safety_mode.value(),
                    live.safety_mode.word().unwrap_or("unknown"),
                    live.safety_mode.describe()
                ),
            ));
        }
        if let RuntimeState::Unknown(v) = live.runtime_state {
            return Err(refuse(
                Rule::ProgramStateKnown,
                format!("runtime state {v} is not a known program state"),
            ));
        }
        Ok(())
    }

    /// One target from `from`: finite, inside the limits, within one step.
    fn check_target(&self, from: &Joints, target: &Joints) -> Result<(), SafetyError> {
        for j in Joint::ALL {
            let v = target[j.index()];
            if !v.is_finite() {
                return Err(refuse(Rule::FiniteTarget, format!("{j} target is {v}")));
            }
        }
        self.hardware
            .check(target)
            .map_err(|e| refuse(Rule::HardwareLimits, e.to_string()))?;
        self.working
            .check(target)
            .map_err(|e| refuse(Rule::WorkingRange, e.to_string()))?;
        for j in Joint::ALL {
            let i = j.index();
            let step = (target[i] - from[i]).abs();
            if step > self.max_step_rad + Self::STEP_TOLERANCE_RAD {
                return Err(refuse(
                    Rule::StepLimit,
                    format!(
                        "{j} would move {:.4}° (limit {:.4}° per motion)",
                        step.to_degrees(),
                        self.max_step_rad.to_degrees()
                    ),
                ));
            }
        }
        Ok(())
    }

    fn check_speeds(&self, speed_rad_s: f64, acceleration_rad_s2: f64) -> Result<(), SafetyError> {
        if !speed_rad_s.is_finite() || speed_rad_s <= 0.0 || speed_rad_s > self.max_speed_rad_s {
            return Err(refuse(
                Rule::SpeedLimit,
                format!(
                    "speed {:.4}°/s is outside (0, {:.4}]°/s",
                    speed_rad_s.to_degrees(),
                    self.max_speed_rad_s.to_degrees()
                ),
            ));
        }
        if !acceleration_rad_s2.is_finite()
            || acceleration_rad_s2 <= 0.0
            || acceleration_rad_s2 > self.max_acceleration_rad_s2
        {
            return Err(refuse(
                Rule::AccelerationLimit,
                format!(
                    "acceleration {:.4}°/s² is outside (0, {:.4}]°/s²",
                    acceleration_rad_s2.to_degrees(),
                    self.max_acceleration_rad_s2.to_degrees()
                ),
            ));
        }
        Ok(())
    }

    fn check_grid(&self, target: &Joints) -> Result<(), SafetyError> {
        for j in Joint::ALL {
            let v = target[j.index()];
            if (v - self.resolution.quantize_angle(v)).abs() > Self::GRID_TOLERANCE_RAD {
                return Err(refuse(
                    Rule::OnGrid,
                    format!(
                        "{j} target {:.6}° is not on the {} grid",
                        v.to_degrees(),
                        self.resolution
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Waypoints from `from` to `to`, each joint moving at most the step limit per segment,
    /// every waypoint on the grid (the last is `to`). For long moves (home, coarse approach),
    /// each segment still passes [`SafetyGate::check`] on its own.
    pub fn segments(&self, from: &Joints, to: &Joints) -> Vec<Joints> {
        let largest = (0..6).map(|i| (to[i] - from[i]).abs()).fold(0.0, f64::max);
        if !largest.is_finite() || largest > 4.0 * std::f64::consts::PI {
            // Beyond anything inside the ±360° hardware limits: one "segment" to the target,
            // which the gate then refuses by name.
            return vec![*to];
        }
        // Segment length a grid multiple that stays below the limit. Rounding each waypoint
        // to the grid can add up to one grid step per segment, and the arm arrives within
        // the arrival tolerance of a waypoint, not on it (less than the finest step): at
        // one grid step short of the limit, a segment of the full 10° from an arrival a
        // hair short of its waypoint was refused.
        let s = self.resolution.step_rad();
        let room = (self.max_step_rad - 2.0 * s).max(s);
        let n = ((largest / room) - 1e-12).ceil().max(1.0) as usize;
        (1..=n)
            .map(|k| {
                if k == n {
                    *to
                } else {
                    let t = k as f64 / n as f64;
                    let q: Joints = std::array::from_fn(|i| from[i] + (to[i] - from[i]) * t);
                    // Round towards `from` so that no segment exceeds the limit.
                    std::array::from_fn(|i| {
                        let s = self.resolution.step_rad();
                        let k = q[i] / s;
                        let k = if to[i] >= from[i] {
                            k.floor()
                        } else {
                            k.ceil()
                        };
                        k * s
                    })
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hp_arm::joints_from_deg;

    fn gate() -> SafetyGate {
        SafetyGate::from_config(&crate::Config::default().motion)
    }

    fn live(q_deg: Joints) -> LiveState {
        LiveState {
            q: joints_from_deg(&q_deg),
            robot_mode: RobotMode::Running,
            safety_mode: SafetyMode::Normal,
            runtime_state: RuntimeState::Stopped,
            received: Instant::now(),
        }
    }

    const HOME: Joints = [-45.0, -135.0, -45.0, -90.0, 90.0, 135.0];

    fn check(l: Option<&LiveState>, target_deg: Joints) -> Result<ApprovedMove, SafetyError> {
        gate().check(l, &joints_from_deg(&target_deg), 0.5, 1.0, Instant::now())
    }

    fn rule(r: Result<ApprovedMove, SafetyError>) -> Rule {
        r.expect_err("the gate must refuse").rule
    }

    #[test]
    fn a_small_move_on_the_grid_passes() {
        let l = live(HOME);
        let mut t = HOME;
        t[0] += 3.0;
        t[4] -= 10.0;
        let m = check(Some(&l), t).unwrap();
        assert_eq!(m.target(), &joints_from_deg(&t));
    }

    #[test]
    fn no_state_or_a_stale_state_is_refused() {
        assert_eq!(rule(check(None, HOME)), Rule::FreshState);
        let mut l = live(HOME);
        l.received = Instant::now() - Duration::from_secs(2);
        assert_eq!(rule(check(Some(&l), HOME)), Rule::FreshState);
    }

    #[test]
    fn robot_mode_safety_mode_and_program_state_are_checked() {
        let mut l = live(HOME);
        l.robot_mode = RobotMode::Idle;
        let e = check(Some(&l), HOME).unwrap_err();
        assert_eq!(e.rule, Rule::RobotRunning);
        assert!(e.to_string().contains("IDLE"), "{e}");
        let mut l = live(HOME);
        l.safety_mode = SafetyMode::ProtectiveStop;
        let e = check(Some(&l), HOME).unwrap_err();
        assert_eq!(e.rule, Rule::SafetyNormal);
        assert!(e.to_string().contains("PROTECTIVE_STOP"), "{e}");
        let mut l = live(HOME);
        l.runtime_state = RuntimeState::Unknown(17);
        assert_eq!(rule(check(Some(&l), HOME)), Rule::ProgramStateKnown);
    }

    #[test]
    fn non_finite_targets_are_refused() {
        let l = live(HOME);
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut t = joints_from_deg(&HOME);
            t[2] = bad;
            let e = gate()
                .check(Some(&l), &t, 0.5, 1.0, Instant::now())
                .unwrap_err();
            assert_eq!(e.rule, Rule::FiniteTarget);
            assert!(e.detail.contains("elbow"), "{e}");
        }
    }

    #[test]
    fn hardware_limits_then_working_ranges() {
        let l = live(HOME);
        let mut t = HOME;
        t[0] = 400.0;
        assert_eq!(rule(check(Some(&l), t)), Rule::HardwareLimits);
        let mut t = HOME;
        t[0] = 1e308;
        assert_eq!(rule(check(Some(&l), t)), Rule::HardwareLimits);
        // Inside ±360° but outside Table I (base [−90, 0]°).
        let l = live([-85.0, -135.0, -45.0, -90.0, 90.0, 135.0]);
        let mut t = HOME;
        t[0] = -95.0;
        let e = check(Some(&l), t).unwrap_err();
        assert_eq!(e.rule, Rule::WorkingRange);
        assert!(e.detail.contains("base"), "{e}");
    }

    #[test]
    fn a_recovery_gate_lets_the_arm_in_from_outside_and_never_further_out() {
        let g = gate();
        // Base at -110° (working range [-90, 0]°), wrist 3 at 200° ([90, 180]°).
        let out = [-110.0, -135.0, -45.0, -90.0, 90.0, 200.0];
        let l = live(out);
        let slow = 10f64.to_radians();
        let r = g
            .for_recovery_from(&l.q, 5f64.to_radians(), slow, slow)
            .unwrap();
        let step = |t: Joints| r.check(Some(&l), &joints_from_deg(&t), slow, slow, Instant::now());
        // The plain gate refuses a step inward that still ends outside; the recovery one lets it.
        let mut inward = out;
        inward[0] += 5.0;
        inward[5] -= 5.0;
        assert_eq!(rule(check(Some(&l), inward)), Rule::WorkingRange);
        step(inward).expect("a step inward passes");
        // Further out: refused by name.
        let mut outward = out;
        outward[0] -= 1.0;
        assert_eq!(rule(step(outward)), Rule::WorkingRange);
        // Slowly and in small steps only.
        let mut big = out;
        big[0] += 6.0;
        assert_eq!(rule(step(big)), Rule::StepLimit);
        assert_eq!(
            rule(r.check(
                Some(&l),
                &joints_from_deg(&inward),
                2.0 * slow,
                slow,
                Instant::now()
            )),
            Rule::SpeedLimit
        );
        // Every other rule still holds: the robot's state.
        let mut stopped = l;
        stopped.safety_mode = SafetyMode::ProtectiveStop;
        assert_eq!(
            rule(r.check(
                Some(&stopped),
                &joints_from_deg(&inward),
                slow,
                slow,
                Instant::now()
            )),
            Rule::SafetyNormal
        );
        // Inside the working ranges it is the plain gate.
        let inside = g
            .for_recovery_from(&joints_from_deg(&HOME), 5f64.to_radians(), slow, slow)
            .unwrap();
        assert_eq!(inside.working, g.working);
        // Outside the hardware limits no program may move the arm.
        let mut beyond = joints_from_deg(&out);
        beyond[5] = 370f64.to_radians();
        let e = g.for_recovery_from(&beyond, 0.1, slow, slow).unwrap_err();
        assert_eq!(e.rule, Rule::HardwareLimits);
        assert!(e.detail.contains("by hand"), "{e}");
    }

    #[test]
    fn more_than_ten_degrees_per_joint_is_refused() {
        let l = live(HOME);
        let mut t = HOME;
        t[3] += 11.0;
        let e = check(Some(&l), t).unwrap_err();
        assert_eq!(e.rule, Rule::StepLimit);
        assert!(e.detail.contains("wrist 1"), "{e}");
        let mut t = HOME;
        t[3] += 10.0;
        assert!(check(Some(&l), t).is_ok(), "exactly 10° is allowed");
    }

    #[test]
    fn speed_and_acceleration_limits() {
        let g = gate();
        let l = live(HOME);
        let t = joints_from_deg(&HOME);
        for bad in [0.0, -1.0, f64::NAN, g.max_speed_rad_s * 1.01] {
            let e = g.check(Some(&l), &t, bad, 1.0, Instant::now()).unwrap_err();
            assert_eq!(e.rule, Rule::SpeedLimit);
        }
        for bad in [0.0, f64::INFINITY, g.max_acceleration_rad_s2 * 1.01] {
            let e = g.check(Some(&l), &t, 0.5, bad, Instant::now()).unwrap_err();
            assert_eq!(e.rule, Rule::AccelerationLimit);
        }
    }

    #[test]
    fn targets_off_the_grid_are_refused() {
        let l = live(HOME);
        let mut t = HOME;
        t[5] += 0.5;
        let e = check(Some(&l), t).unwrap_err();
        assert_eq!(e.rule, Rule::OnGrid);
        assert!(e.detail.contains("wrist 3"), "{e}");
        // The same target passes on a 0.1° grid.
        let fine = gate().with_resolution(Resolution::from_deg(0.1).unwrap());
        assert!(fine
            .check(Some(&l), &joints_from_deg(&t), 0.5, 1.0, Instant::now())
            .is_ok());
    }

    #[test]
    fn long_moves_split_into_gated_grid_segments() {
        let g = gate();
        let from = joints_from_deg(&[-10.0, -100.0, -10.0, -50.0, 50.0, 100.0]);
        let to = joints_from_deg(&HOME);
        let segs = g.segments(&from, &to);
        assert_eq!(segs.last(), Some(&to));
        let mut at = from;
        for s in &segs {
            let l = LiveState {
                q: at,
                ..live(HOME)
            };
            g.check(Some(&l), s, 0.5, 1.0, Instant::now()).unwrap();
            at = *s;
        }
        assert!(segs.len() >= 4, "{} segments", segs.len());
    }

    #[test]
    fn segments_of_a_non_finite_move_are_one_the_gate_refuses() {
        let g = gate();
        let from = joints_from_deg(&HOME);
        for bad in [f64::NAN, f64::INFINITY] {
            let mut to = from;
            to[1] = bad;
            let segs = g.segments(&from, &to);
            assert_eq!(segs.len(), 1);
            let e = g
                .check_path(Some(&live(HOME)), &segs, &[], 0.5, 1.0, Instant::now())
                .unwrap_err();
            assert_eq!(e.rule, Rule::FiniteTarget);
        }
    }

    #[test]
    fn a_path_passes_leg_by_leg_and_names_the_waypoint_that_breaks_a_rule() {
        let g = gate();
        let l = live(HOME);
        let legs: Vec<Joints> = [8.0, 16.0, 24.0]
            .iter()
            .map(|d| {
                let mut t = HOME;
                t[0] += d;
                joints_from_deg(&t)
            })
            .collect();
        let mv = g
            .check_path(Some(&l), &legs, &[0.01, 0.01], 0.5, 1.0, Instant::now())
            .expect("every leg is within the step limit");
        assert_eq!(mv.via(), &legs[..2]);
        assert_eq!(mv.target(), &legs[2]);
        assert_eq!(mv.blend_radii_m(), &[0.01, 0.01]);
        // Time-optimal: one rest-to-rest move when it blends, three when it stops at each
        // waypoint (the reach's motion figure is measured against the path it was given).
        use crate::reach::motion::optimal_path_s;
        let one = hp_arm::movej_min_s(&joints_from_deg(&HOME), &legs[2], 0.5, 1.0);
        assert!((optimal_path_s(&mv, 0.5, 1.0) - one).abs() < 1e-12);
        let stops = g
            .check_path(Some(&l), &legs, &[0.0, 0.0], 0.5, 1.0, Instant::now())
            .expect("the same path with stops");
        let eight = hp_arm::movej_min_s(&joints_from_deg(&HOME), &legs[0], 0.5, 1.0);
        assert!((optimal_path_s(&stops, 0.5, 1.0) - 3.0 * eight).abs() < 1e-9);
        assert!(3.0 * eight > one);
        // The same end as one move is 24°: refused.
        assert_eq!(
            rule(g.check(Some(&l), &legs[2], 0.5, 1.0, Instant::now())),
            Rule::StepLimit
        );
        // A leg of 16° in the middle is named.
        let long = [legs[0], legs[2]];
        let e = g
            .check_path(Some(&l), &long, &[], 0.5, 1.0, Instant::now())
            .unwrap_err();
        assert_eq!(e.rule, Rule::StepLimit);
        assert!(e.detail.starts_with("waypoint 2 of 2"), "{e}");
        for bad in [f64::NAN, -0.001, 0.5] {
            let e = g
                .check_path(Some(&l), &legs, &[bad, 0.0], 0.5, 1.0, Instant::now())
                .unwrap_err();
            assert!(e.detail.contains("blend radius"), "{e}");
        }
        assert!(g
            .check_path(Some(&l), &[], &[], 0.5, 1.0, Instant::now())
            .is_err());
    }

    /// The arm arrives near each waypoint, not on it: every next segment still passes from
    /// wherever within the arrival tolerance it stopped short, at every resolution and for
    /// every length of move up to three step limits (on the grid at both ends).
    #[test]
    fn segments_pass_from_arrivals_off_the_grid() {
        for deg in [1.0, 0.1, 0.01] {
            let resolution = Resolution::from_deg(deg).unwrap();
            let g = gate().with_resolution(resolution);
            let from = resolution.quantize(&joints_from_deg(&[
                -60.0, -150.0, -60.0, -100.0, 60.0, 100.0,
            ]));
            let share = [1.0, 0.7, 0.5, 0.3, 0.9, 0.0];
            let steps = (3.0 * g.max_step_rad / resolution.step_rad()).round() as usize;
            for k in 1..=steps {
                let d = k as f64 * resolution.step_rad();
                let to = resolution.quantize(&std::array::from_fn(|i| from[i] + d * share[i]));
                let mut at = from;
                for s in g.segments(&from, &to) {
                    let l = LiveState {
                        q: at,
                        ..live(HOME)
                    };
                    g.check(Some(&l), &s, 0.5, 1.0, Instant::now())
                        .unwrap_or_else(|e| panic!("{deg}°, a move of {k} steps: {e}"));
                    at = std::array::from_fn(|i| {
                        s[i] - (to[i] - from[i]).signum() * ARRIVED_TOLERANCE_RAD
                    });
                }
            }
        }
    }
}

/// Whatever numbers reach the gate (a user's, a file's, a bug's), it answers; it never
/// panics, and what it approves is finite, on the grid and within one step of the arm.
#[cfg(test)]
mod properties {
    use super::*;
    use proptest::prelude::*;

    fn any_angle() -> impl Strategy<Value = f64> {
        prop_oneof![
            -7.0f64..7.0,
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(1e308),
            Just(-1e-320),
            any::<f64>(),
        ]
    }

    fn any_joints() -> impl Strategy<Value = Joints> {
        proptest::array::uniform6(any_angle())
    }

    proptest! {
        #[test]
        fn the_gate_never_panics_and_approves_only_what_it_may(
            from in any_joints(),
            to in any_joints(),
            step_deg in prop_oneof![0.001f64..10.0, any::<f64>()],
            speed in any::<f64>(),
            acceleration in any::<f64>(),
        ) {
            let mut g = SafetyGate::from_config(&crate::Config::default().motion);
            if let Ok(r) = Resolution::from_deg(step_deg) {
                g = g.with_resolution(r);
            }
            let live = LiveState {
                q: from,
                robot_mode: RobotMode::Running,
                safety_mode: SafetyMode::Normal,
                runtime_state: RuntimeState::Stopped,
                received: Instant::now(),
            };
            let legs = g.segments(&from, &to);
            prop_assert!(!legs.is_empty() && legs.len() <= 1000, "{} legs", legs.len());
            if let Ok(mv) = g.check_path(Some(&live), &legs, &[], speed, acceleration, Instant::now()) {
                let mut at = from;
                for q in mv.via().iter().chain([mv.target()]) {
                    for i in 0..6 {
                        prop_assert!(q[i].is_finite());
                        prop_assert!((q[i] - at[i]).abs() <= g.max_step_rad + 1e-9);
                    }
                    at = *q;
                }
            }
            let _ = g.check(Some(&live), &to, speed, acceleration, Instant::now());
        }
    }
}
