//! Joint velocity control: speedj (accelerate to a joint speed and hold it), servoj (track a
//! streamed joint target) and the stopj/stopl deceleration that ends either.

use hp_arm::Joints;

use super::motion::{MAX_JOINT_ACCELERATION, MAX_JOINT_SPEED};

/// What the joints are following.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DriveMode {
    /// speedj: this joint speed (rad/s), reached with this acceleration (rad/s², leading
    /// joint; all joints arrive together).
    Speed {
        /// Joint speeds (rad/s).
        target: Joints,
        /// Acceleration (rad/s²).
        accel: f64,
    },
    /// servoj: this joint target (rad, on the grid), approached as a first-order lag of
    /// time constant `tau` (s): lookahead_time × 300 / gain, so a larger gain follows
    /// more tightly.
    Servo {
        /// Joint target (rad).
        goal: Joints,
        /// Time constant (s).
        tau: f64,
    },
    /// stopj/stopl: decelerating to rest (rad/s², leading joint).
    Stop {
        /// Deceleration (rad/s²).
        decel: f64,
    },
}

/// A joint velocity drive under way.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drive {
    /// What it follows.
    pub mode: DriveMode,
    /// Joint speeds now (rad/s).
    pub qd: Joints,
}

/// The largest absolute element.
fn max_abs(v: &Joints) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
}

/// `v` changed towards `target` by at most `step` in the max norm, all elements arriving
/// together.
fn approach(v: &Joints, target: &Joints, step: f64) -> Joints {
    let delta: Joints = std::array::from_fn(|i| target[i] - v[i]);
    let m = max_abs(&delta);
    let k = if m <= step { 1.0 } else { step / m };
    std::array::from_fn(|i| v[i] + k * delta[i])
}

/// The servoj time constant of a lookahead time (s) and a gain.
pub fn servo_tau(lookahead_time: f64, gain: f64) -> f64 {
    lookahead_time * 300.0 / gain
}

impl Drive {
    /// Advances by `dt` from `q`; the new joints, and whether the drive has come to rest
    /// (a finished stop, or a servo at its goal).
    pub fn advance(&mut self, q: &Joints, dt: f64) -> (Joints, bool) {
        match self.mode {
            DriveMode::Speed { target, accel } => {
                let target = std::array::from_fn(|i| {
                    target[i].clamp(-MAX_JOINT_SPEED[i], MAX_JOINT_SPEED[i])
                });
                self.qd = approach(&self.qd, &target, accel.min(MAX_JOINT_ACCELERATION) * dt);
                (std::array::from_fn(|i| q[i] + self.qd[i] * dt), false)
            }
            DriveMode::Servo { goal, tau } => {
                let k = (dt / tau.max(dt)).min(1.0);
                let step: Joints = std::array::from_fn(|i| {
                    let limit = MAX_JOINT_SPEED[i] * dt;
                    ((goal[i] - q[i]) * k).clamp(-limit, limit)
                });
                let mut next: Joints = std::array::from_fn(|i| q[i] + step[i]);
                // Within a micro-radian the goal is reached: the arm stands on the grid.
                let arrived = next.iter().zip(&goal).all(|(a, b)| (a - b).abs() < 1e-6);
                if arrived {
                    next = goal;
                }
                self.qd = std::array::from_fn(|i| (next[i] - q[i]) / dt);
                (next, false)
            }
            DriveMode::Stop { decel } => {
                self.qd = approach(&self.qd, &[0.0; 6], decel.min(MAX_JOINT_ACCELERATION) * dt);
                let next = std::array::from_fn(|i| q[i] + self.qd[i] * dt);
                (next, max_abs(&self.qd) == 0.0)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speedj_accelerates_to_its_speed_and_stop_brings_it_to_rest() {
        let mut d = Drive {
            mode: DriveMode::Speed {
                target: [0.2, -0.1, 0.0, 0.0, 0.0, 0.05],
                accel: 0.5,
            },
            qd: [0.0; 6],
        };
        let mut q = [0.0; 6];
        for _ in 0..200 {
            q = d.advance(&q, 0.002).0;
        }
        // 0.2 rad/s at 0.5 rad/s² takes 0.4 s.
        assert!((d.qd[0] - 0.2).abs() < 1e-12 && (d.qd[1] + 0.1).abs() < 1e-12);
        d.mode = DriveMode::Stop { decel: 1.0 };
        let mut ticks = 0;
        loop {
            let (next, rest) = d.advance(&q, 0.002);
            q = next;
            ticks += 1;
            if rest {
                break;
            }
        }
        assert_eq!(ticks, 100, "0.2 rad/s at 1 rad/s² stops in 0.2 s");
    }

    #[test]
    fn servoj_converges_onto_its_goal_exactly() {
        let goal = [0.1, 0.0, -0.05, 0.0, 0.0, 0.0];
        let mut d = Drive {
            mode: DriveMode::Servo {
                goal,
                tau: servo_tau(0.1, 300.0),
            },
            qd: [0.0; 6],
        };
        let mut q = [0.0; 6];
        for _ in 0..2000 {
            q = d.advance(&q, 0.002).0;
        }
        assert_eq!(q, goal);
    }
}
