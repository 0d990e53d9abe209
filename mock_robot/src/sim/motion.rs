//! Joint motion: synchronised trapezoidal movej profiles and stopj decelerations.
//!
//! All joints move on one path parameter `s` from 0 to `D` (the largest joint distance), so
//! they start and stop together, as a UR movej does. The profile is closed form, so the
//! position at any controller tick is exact and the move ends exactly on its goal.

use hp_arm::Joints;

/// Joint speed limits of a UR3/UR3e (rad/s): 180°/s for base, shoulder, elbow, 360°/s wrists.
pub const MAX_JOINT_SPEED: Joints = [
    std::f64::consts::PI,
    std::f64::consts::PI,
    std::f64::consts::PI,
    2.0 * std::f64::consts::PI,
    2.0 * std::f64::consts::PI,
    2.0 * std::f64::consts::PI,
];

/// The largest joint acceleration the mock executes (rad/s²), as ur_rtde's host-side limit.
pub const MAX_JOINT_ACCELERATION: f64 = 40.0;

/// A scalar trapezoidal (or triangular) profile over a distance `d`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Profile {
    /// Distance (rad, of the leading joint).
    pub distance: f64,
    /// Acceleration and deceleration (rad/s²).
    pub accel: f64,
    /// Peak speed (rad/s).
    pub peak_speed: f64,
    /// Time spent accelerating (= decelerating), s.
    pub t_accel: f64,
    /// Total duration, s.
    pub duration: f64,
}

impl Profile {
    /// The fastest profile over `distance` with acceleration `a` and speed limit `v`
    /// (both positive and finite).
    pub fn new(distance: f64, a: f64, v: f64) -> Profile {
        if distance <= 0.0 {
            return Profile {
                distance: 0.0,
                accel: a,
                peak_speed: 0.0,
                t_accel: 0.0,
                duration: 0.0,
            };
        }
        if distance <= v * v / a {
            // Triangular: never reaches v.
            let t_accel = (distance / a).sqrt();
            Profile {
                distance,
                accel: a,
                peak_speed: a * t_accel,
                t_accel,
                duration: 2.0 * t_accel,
            }
        } else {
            let t_accel = v / a;
            Profile {
                distance,
                accel: a,
                peak_speed: v,
                t_accel,
                duration: distance / v + t_accel,
            }
        }
    }

    /// A profile lasting `duration` (movej's `t`): one third accelerating, one third
    /// cruising, one third decelerating.
    pub fn timed(distance: f64, duration: f64) -> Profile {
        if distance <= 0.0 || duration <= 0.0 {
            return Profile::new(distance, 1.0, 1.0);
        }
        let v = 1.5 * distance / duration;
        let t_accel = duration / 3.0;
        Profile {
            distance,
            accel: v / t_accel,
            peak_speed: v,
            t_accel,
            duration,
        }
    }

    /// Position (0..=distance), speed and acceleration at time `t` since the start.
    pub fn at(&self, t: f64) -> (f64, f64, f64) {
        if self.distance == 0.0 || t >= self.duration {
            return (self.distance, 0.0, 0.0);
        }
        let t = t.max(0.0);
        let a = self.accel;
        let ta = self.t_accel;
        if t < ta {
            (0.5 * a * t * t, a * t, a)
        } else if t <= self.duration - ta {
            let s_a = 0.5 * a * ta * ta;
            (s_a + self.peak_speed * (t - ta), self.peak_speed, 0.0)
        } else {
            let r = self.duration - t;
            (self.distance - 0.5 * a * r * r, a * r, -a)
        }
    }
}

/// One joint-space move from `start` along `direction` (unit in the max norm) over a profile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// Where the move started (rad).
    pub start: Joints,
    /// Where it ends (rad).
    pub goal: Joints,
    /// Per-joint share of the path parameter: goal − start divided by the distance.
    direction: Joints,
    /// The path profile.
    pub profile: Profile,
    /// Time since the move started (s).
    pub elapsed: f64,
    /// When a stopj decelerates the move: (time of the stop, s at the stop, speed, decel).
    stop: Option<(f64, f64, f64, f64)>,
}

/// Why a movej cannot be planned.
#[derive(Debug, Clone, PartialEq)]
pub enum PlanError {
    /// a, v or t not finite, a or v not positive, t negative.
    BadArgument(&'static str, f64),
}

impl Motion {
    /// Plans a movej from `start` to `goal` with acceleration `a`, speed `v` (of the leading
    /// joint) or, when `t > 0`, a duration; clamped to the joints' speed and acceleration
    /// limits so that no joint exceeds [`MAX_JOINT_SPEED`].
    pub fn movej(start: Joints, goal: Joints, a: f64, v: f64, t: f64) -> Result<Motion, PlanError> {
        if !a.is_finite() || a <= 0.0 {
            return Err(PlanError::BadArgument("a", a));
        }
        if !v.is_finite() || v <= 0.0 {
            return Err(PlanError::BadArgument("v", v));
        }
        if !t.is_finite() || t < 0.0 {
            return Err(PlanError::BadArgument("t", t));
        }
        let delta: Joints = std::array::from_fn(|i| goal[i] - start[i]);
        let distance = delta.iter().fold(0.0f64, |m, d| m.max(d.abs()));
        let direction: Joints = if distance > 0.0 {
            delta.map(|d| d / distance)
        } else {
            [0.0; 6]
        };
        // The leading-joint speed that keeps every joint within its own limit.
        let mut v_cap = f64::INFINITY;
        for i in 0..6 {
            if direction[i].abs() > 0.0 {
                v_cap = v_cap.min(MAX_JOINT_SPEED[i] / direction[i].abs());
            }
        }
        let fastest = Profile::new(distance, a.min(MAX_JOINT_ACCELERATION), v.min(v_cap));
        let profile = if t > 0.0 {
            let timed = Profile::timed(distance, t);
            if timed.peak_speed <= v_cap && timed.accel <= MAX_JOINT_ACCELERATION {
                timed
            } else {
                Profile::new(distance, MAX_JOINT_ACCELERATION, v_cap)
            }
        } else {
            fastest
        };
        Ok(Motion {
            start,
            goal,
            direction,
            profile,
            elapsed: 0.0,
            stop: None,
        })
    }

    /// Starts decelerating now with `decel` (rad/s², of the leading joint).
    pub fn stop(&mut self, decel: f64) {
        if self.stop.is_some() {
            return;
        }
        let (s, sd, _) = self.profile.at(self.elapsed);
        self.stop = Some((
            self.elapsed,
            s,
            sd,
            decel.clamp(1e-3, MAX_JOINT_ACCELERATION),
        ));
    }

    /// Advances by `dt`; returns (position, speed, acceleration) of every joint.
    pub fn advance(&mut self, dt: f64) -> (Joints, Joints, Joints) {
        self.elapsed += dt;
        let (s, sd, sdd) = self.path_at(self.elapsed);
        let q = std::array::from_fn(|i| {
            if self.is_done() && self.stop.is_none() {
                self.goal[i]
            } else {
                self.start[i] + self.direction[i] * s
            }
        });
        let qd = std::array::from_fn(|i| self.direction[i] * sd);
        let qdd = std::array::from_fn(|i| self.direction[i] * sdd);
        (q, qd, qdd)
    }

    fn path_at(&self, t: f64) -> (f64, f64, f64) {
        match self.stop {
            None => self.profile.at(t),
            Some((t0, s0, v0, dec)) => {
                let t_stop = v0 / dec;
                let dt = (t - t0).min(t_stop);
                let s = (s0 + v0 * dt - 0.5 * dec * dt * dt).min(self.profile.distance);
                if t - t0 >= t_stop {
                    (s, 0.0, 0.0)
                } else {
                    (s, v0 - dec * dt, -dec)
                }
            }
        }
    }

    /// Whether the move has begun its final deceleration (or a stop): where a following move
    /// blends in.
    pub fn is_decelerating(&self) -> bool {
        self.stop.is_some() || self.elapsed >= self.profile.duration - self.profile.t_accel
    }

    /// Whether a stopj interrupted the move (it then ends off its goal).
    pub fn is_stopped(&self) -> bool {
        self.stop.is_some()
    }

    /// Whether the move (or its stop) has come to rest.
    pub fn is_done(&self) -> bool {
        match self.stop {
            None => self.elapsed >= self.profile.duration,
            Some((t0, _, v0, dec)) => self.elapsed - t0 >= v0 / dec,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trapezoid_reaches_goal_within_limits() {
        let start = [0.0; 6];
        let goal = [1.0, -0.5, 0.2, 0.0, 0.0, 0.3];
        let mut m = Motion::movej(start, goal, 1.4, 1.05, 0.0).unwrap();
        let dt = 0.002;
        let mut prev = start;
        let mut max_speed: f64 = 0.0;
        let mut steps = 0;
        while !m.is_done() {
            let (q, qd, _) = m.advance(dt);
            for i in 0..6 {
                let v = (q[i] - prev[i]) / dt;
                max_speed = max_speed.max(v.abs());
                assert!(qd[i].abs() <= 1.05 + 1e-9);
            }
            prev = q;
            steps += 1;
            assert!(steps < 100_000);
        }
        let (q, qd, _) = m.advance(dt);
        assert_eq!(q, goal);
        assert!(qd.iter().all(|v| *v == 0.0));
        assert!(max_speed <= 1.05 + 1e-6, "max speed {max_speed}");
        // 1 rad at 1.4 rad/s², 1.05 rad/s: 1/1.05 + 1.05/1.4 = 1.702 s.
        assert!((m.profile.duration - 1.7024).abs() < 1e-3);
    }

    #[test]
    fn short_move_is_triangular() {
        let p = Profile::new(0.01, 1.4, 1.05);
        assert!(p.peak_speed < 1.05);
        assert!((p.duration - 2.0 * (0.01f64 / 1.4).sqrt()).abs() < 1e-12);
        assert_eq!(p.at(p.duration).0, 0.01);
        let (s_mid, _, _) = p.at(p.duration / 2.0);
        assert!((s_mid - 0.005).abs() < 1e-12);
    }

    #[test]
    fn speed_is_capped_by_the_joint_limits() {
        let goal = [3.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let m = Motion::movej([0.0; 6], goal, 40.0, 100.0, 0.0).unwrap();
        assert!((m.profile.peak_speed - std::f64::consts::PI).abs() < 1e-12);
    }

    #[test]
    fn bad_arguments_are_refused() {
        assert!(Motion::movej([0.0; 6], [1.0; 6], 0.0, 1.0, 0.0).is_err());
        assert!(Motion::movej([0.0; 6], [1.0; 6], 1.0, f64::NAN, 0.0).is_err());
        assert!(Motion::movej([0.0; 6], [1.0; 6], 1.0, 1.0, -1.0).is_err());
    }

    #[test]
    fn timed_move_lasts_its_time() {
        let m = Motion::movej([0.0; 6], [0.5; 6], 1.0, 1.0, 2.0).unwrap();
        assert!((m.profile.duration - 2.0).abs() < 1e-12);
        assert!((m.profile.at(2.0).0 - 0.5).abs() < 1e-12);
        assert!((m.profile.at(1.0).0 - 0.25).abs() < 1e-12);
    }

    #[test]
    fn deceleration_begins_one_acceleration_time_before_the_end() {
        let mut m = Motion::movej([0.0; 6], [1.0; 6], 1.0, 0.5, 0.0).unwrap();
        // 0.5 s accelerating, 1.5 s cruising, 0.5 s decelerating.
        m.advance(1.9);
        assert!(!m.is_decelerating());
        m.advance(0.11);
        assert!(m.is_decelerating() && !m.is_done());
    }

    #[test]
    fn stop_decelerates_to_rest_before_the_goal() {
        let mut m = Motion::movej([0.0; 6], [2.0; 6], 1.0, 1.0, 0.0).unwrap();
        for _ in 0..500 {
            m.advance(0.002);
        }
        m.stop(2.0);
        let mut last = [0.0; 6];
        while !m.is_done() {
            last = m.advance(0.002).0;
        }
        assert!(last[0] < 2.0 && last[0] > 0.5);
    }
}
