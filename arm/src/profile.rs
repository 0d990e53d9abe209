//! The time-optimal joint move: what a movej at the configured speed and acceleration
//! cannot beat, the reference a reach's motion time is measured against.

use crate::Joints;

/// The shortest time (s) to travel `distance` (rad) from rest to rest with acceleration
/// `a` (rad/s²) and a speed limit `v` (rad/s): a trapezoid, or a triangle when the move is
/// too short to reach `v`. Zero for a non-positive distance or non-positive limits.
pub fn rest_to_rest_s(distance: f64, v: f64, a: f64) -> f64 {
    if !(distance > 0.0 && v > 0.0 && a > 0.0) {
        return 0.0;
    }
    if distance <= v * v / a {
        2.0 * (distance / a).sqrt()
    } else {
        distance / v + v / a
    }
}

/// The shortest time (s) of a synchronised joint move from `from` to `to` (every joint
/// starts and stops together, as a movej does): the leading joint's [`rest_to_rest_s`].
pub fn movej_min_s(from: &Joints, to: &Joints, v: f64, a: f64) -> f64 {
    let leading = (0..6).map(|i| (to[i] - from[i]).abs()).fold(0.0, f64::max);
    rest_to_rest_s(leading, v, a)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_moves_are_triangles_and_long_ones_trapezoids() {
        // v²/a = 0.5 rad: below it the speed limit is never reached.
        let (v, a) = (1.0, 2.0);
        assert!((rest_to_rest_s(0.5, v, a) - 1.0).abs() < 1e-12);
        assert!((rest_to_rest_s(0.125, v, a) - 0.5).abs() < 1e-12);
        assert!((rest_to_rest_s(2.0, v, a) - 2.5).abs() < 1e-12);
        // Continuous at the corner, growing with distance.
        assert!((rest_to_rest_s(0.5 + 1e-9, v, a) - 1.0).abs() < 1e-6);
        assert_eq!(rest_to_rest_s(0.0, v, a), 0.0);
        assert_eq!(rest_to_rest_s(1.0, f64::NAN, a), 0.0);
    }

    #[test]
    fn a_movej_takes_the_time_of_its_leading_joint() {
        let from = [0.0; 6];
        let to = [0.1, -2.0, 0.3, 0.0, 0.0, 0.0];
        assert_eq!(
            movej_min_s(&from, &to, 1.0, 2.0),
            rest_to_rest_s(2.0, 1.0, 2.0)
        );
    }
}
