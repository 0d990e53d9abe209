//! Where a reach's time goes: moving, measuring, computing, waiting.
//!
//! Each iteration line of the journal carries the time spent since the line before it (the
//! move that brought the arm to this pose, the measurement here, the step computed from
//! here); `reach_end` carries the totals, so the lines add up to the reach.

use std::time::Instant;

use serde::{Deserialize, Serialize};

/// Seconds by phase.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PhaseTimes {
    /// The arm moving: from sending a move until the controller says it ended (s).
    pub moving_s: f64,
    /// The camera (or the model in blind mode): grabbing and measuring (s).
    pub measuring_s: f64,
    /// Planning: the step source's answer, and hpd's own inverse kinematics (s).
    pub computing_s: f64,
    /// Waiting: the gate's checks and the arm settling after a move ends (s).
    pub waiting_s: f64,
}

impl PhaseTimes {
    /// The four phases together (s); the rest of a reach's time is hpd's own bookkeeping
    /// (the journal's fsync, progress lines).
    pub fn sum_s(&self) -> f64 {
        self.moving_s + self.measuring_s + self.computing_s + self.waiting_s
    }
}

impl std::ops::AddAssign for PhaseTimes {
    fn add_assign(&mut self, o: PhaseTimes) {
        self.moving_s += o.moving_s;
        self.measuring_s += o.measuring_s;
        self.computing_s += o.computing_s;
        self.waiting_s += o.waiting_s;
    }
}

/// One of the phases, to charge time to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// See [`PhaseTimes::measuring_s`].
    Measuring,
    /// See [`PhaseTimes::computing_s`].
    Computing,
    /// See [`PhaseTimes::waiting_s`].
    Waiting,
}

/// The running account of a reach: what the current iteration has spent, and the totals.
#[derive(Debug, Clone, Default)]
pub struct PhaseClock {
    open: PhaseTimes,
    total: PhaseTimes,
    /// The time-optimal duration of the moves made (s).
    optimal_motion_s: f64,
}

impl PhaseClock {
    /// Charges the time since `since` to `phase`.
    pub fn charge(&mut self, phase: Phase, since: Instant) {
        let mut t = PhaseTimes::default();
        *match phase {
            Phase::Measuring => &mut t.measuring_s,
            Phase::Computing => &mut t.computing_s,
            Phase::Waiting => &mut t.waiting_s,
        } = since.elapsed().as_secs_f64();
        self.add(t);
    }

    /// Adds the times of a move (or several), and the time-optimal duration of its path.
    pub fn add_motion(&mut self, times: PhaseTimes, optimal_s: f64) {
        self.add(times);
        self.optimal_motion_s += optimal_s;
    }

    fn add(&mut self, t: PhaseTimes) {
        self.open += t;
        self.total += t;
    }

    /// The times since the last call (an iteration's line), and a fresh start.
    pub fn take(&mut self) -> PhaseTimes {
        std::mem::take(&mut self.open)
    }

    /// The totals of the reach so far.
    pub fn total(&self) -> PhaseTimes {
        self.total
    }

    /// The time-optimal duration of the moves made so far (s).
    pub fn optimal_motion_s(&self) -> f64 {
        self.optimal_motion_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_iteration_takes_what_it_spent_and_the_totals_keep_everything() {
        let mut c = PhaseClock::default();
        c.add_motion(
            PhaseTimes {
                moving_s: 1.0,
                waiting_s: 0.25,
                ..PhaseTimes::default()
            },
            0.8,
        );
        let first = c.take();
        assert_eq!(first.moving_s, 1.0);
        assert_eq!(first.waiting_s, 0.25);
        c.add_motion(
            PhaseTimes {
                moving_s: 0.5,
                ..PhaseTimes::default()
            },
            0.4,
        );
        c.charge(Phase::Computing, Instant::now());
        let second = c.take();
        assert_eq!(second.moving_s, 0.5);
        assert_eq!(second.waiting_s, 0.0);
        assert_eq!(c.take(), PhaseTimes::default());
        assert_eq!(c.total().moving_s, 1.5);
        assert_eq!(c.total().waiting_s, 0.25);
        assert!((c.optimal_motion_s() - 1.2).abs() < 1e-12);
    }
}
