//! movel: the tool on a straight line (position linear, orientation slerped) under one
//! trapezoidal profile of the path length, with the joints from inverse kinematics at every
//! tick; stopl decelerates along the same line. With a blend radius the next line starts
//! when the tool comes within the radius of the waypoint, and the tool follows the sum of
//! the two, so it rounds the corner without stopping.

use hp_arm::{Isometry3, Joints};

use super::motion::Profile;

/// One movel under way.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearMove {
    start: Isometry3<f64>,
    goal: Isometry3<f64>,
    /// The joints the move ends at (on the joint grid).
    pub goal_q: Joints,
    profile: Profile,
    elapsed: f64,
    /// A stopl: (time, path position, speed, deceleration).
    stop: Option<(f64, f64, f64, f64)>,
}

/// The path length of a line: its translation (m), or for a pure rotation its angle (rad),
/// so that `a` and `v` are then angular.
fn path_length(start: &Isometry3<f64>, goal: &Isometry3<f64>) -> f64 {
    let d = (goal.translation.vector - start.translation.vector).norm();
    if d > 1e-6 {
        d
    } else {
        start.rotation.angle_to(&goal.rotation)
    }
}

impl LinearMove {
    /// Plans a line from `start` to `goal` (TCP poses), ending at `goal_q`, with tool
    /// acceleration `a` and speed `v` or, when `t > 0`, a duration.
    pub fn new(
        start: Isometry3<f64>,
        goal: Isometry3<f64>,
        goal_q: Joints,
        a: f64,
        v: f64,
        t: f64,
    ) -> Result<LinearMove, String> {
        for (name, value) in [("a", a), ("v", v)] {
            if !value.is_finite() || value <= 0.0 {
                return Err(format!("bad argument {name}={value}"));
            }
        }
        if !t.is_finite() || t < 0.0 {
            return Err(format!("bad argument t={t}"));
        }
        let length = path_length(&start, &goal);
        let profile = if t > 0.0 {
            Profile::timed(length, t)
        } else {
            Profile::new(length, a, v)
        };
        Ok(LinearMove {
            start,
            goal,
            goal_q,
            profile,
            elapsed: 0.0,
            stop: None,
        })
    }

    /// Advances by `dt`; the TCP pose now.
    pub fn advance(&mut self, dt: f64) -> Isometry3<f64> {
        self.elapsed += dt;
        let s = self.path_at(self.elapsed);
        let frac = if self.profile.distance > 0.0 {
            (s / self.profile.distance).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let translation = self
            .start
            .translation
            .vector
            .lerp(&self.goal.translation.vector, frac);
        let rotation = self.start.rotation.slerp(&self.goal.rotation, frac);
        Isometry3::from_parts(translation.into(), rotation)
    }

    fn path_at(&self, t: f64) -> f64 {
        match self.stop {
            None => self.profile.at(t).0,
            Some((t0, s0, v0, dec)) => {
                let dt = (t - t0).min(v0 / dec);
                (s0 + v0 * dt - 0.5 * dec * dt * dt).min(self.profile.distance)
            }
        }
    }

    /// Starts decelerating along the line (m/s², or rad/s² for a rotation).
    pub fn stop(&mut self, decel: f64) {
        if self.stop.is_none() {
            let (s, sd, _) = self.profile.at(self.elapsed);
            self.stop = Some((self.elapsed, s, sd, decel.max(1e-3)));
        }
    }

    /// Where the line starts (TCP pose).
    pub fn start_pose(&self) -> Isometry3<f64> {
        self.start
    }

    /// Where the line ends (TCP pose).
    pub fn goal_pose(&self) -> Isometry3<f64> {
        self.goal
    }

    /// Path left to the goal (m, or rad for a pure rotation).
    pub fn remaining(&self) -> f64 {
        self.profile.distance - self.path_at(self.elapsed)
    }

    /// Whether a stopl interrupted the move (it then ends off its goal).
    pub fn is_stopped(&self) -> bool {
        self.stop.is_some()
    }

    /// Whether the move has begun its final deceleration (or a stop).
    pub fn is_decelerating(&self) -> bool {
        self.stop.is_some() || self.elapsed >= self.profile.duration - self.profile.t_accel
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
    use hp_arm::UnitQuaternion;
    use nalgebra::Translation3;

    fn pose(x: f64, y: f64, z: f64) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::identity())
    }

    #[test]
    fn the_tool_stays_on_the_line_and_ends_at_the_goal() {
        let (a, b) = (pose(0.2, 0.0, 0.3), pose(0.2, 0.1, 0.2));
        let mut m = LinearMove::new(a, b, [0.0; 6], 1.2, 0.25, 0.0).unwrap();
        let dir = (b.translation.vector - a.translation.vector).normalize();
        while !m.is_done() {
            let p = m.advance(0.002).translation.vector - a.translation.vector;
            let off_line = (p - dir * p.dot(&dir)).norm();
            assert!(off_line < 1e-12, "{off_line}");
        }
        let end = m.advance(0.002);
        assert!((end.translation.vector - b.translation.vector).norm() < 1e-12);
    }

    #[test]
    fn stopl_ends_short_of_the_goal() {
        let (a, b) = (pose(0.2, 0.0, 0.3), pose(0.2, 0.3, 0.3));
        let mut m = LinearMove::new(a, b, [0.0; 6], 1.0, 0.25, 0.0).unwrap();
        for _ in 0..200 {
            m.advance(0.002);
        }
        m.stop(2.0);
        let mut last = a;
        while !m.is_done() {
            last = m.advance(0.002);
        }
        assert!(last.translation.y > 0.05 && last.translation.y < 0.3);
        assert!(m.is_stopped());
    }
}
