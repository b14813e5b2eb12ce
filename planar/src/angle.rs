//! Angle wrapping to the one convention of this workspace: (-pi, pi].

use std::f64::consts::PI;

/// Wraps an angle (radians) to (-pi, pi]. An angle already in (-pi, pi] is
/// returned unchanged, bit for bit; non-finite input is returned as is.
pub fn wrap_angle(a: f64) -> f64 {
    if !a.is_finite() {
        return a;
    }
    if a > -PI && a <= PI {
        return a;
    }
    let two_pi = 2.0 * PI;
    let mut r = a - two_pi * libm::floor((a + PI) / two_pi);
    // r is now in [-pi, pi); map -pi to pi so the interval is (-pi, pi].
    if r <= -PI {
        r += two_pi;
    }
    if r > PI {
        r -= two_pi;
    }
    r
}

/// Wraps an angle (radians) to (-pi, pi], like [`wrap_angle`], but computed
/// as `fmod(a + pi, 2 pi) - pi` for every input: an angle already in range
/// goes through `a + pi - pi` and may change in its last bits. Non-finite
/// input gives NaN.
///
/// The simulator and the ENM training rays are defined with these bits (their
/// recorded outputs depend on them); new code should use [`wrap_angle`].
pub fn wrap_angle_shifted(a: f64) -> f64 {
    let mut r = libm::fmod(a + PI, 2.0 * PI);
    if r <= 0.0 {
        r += 2.0 * PI;
    }
    r - PI
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shifted_wrap_lands_in_range_a_whole_number_of_turns_away() {
        for k in -20..=20 {
            let a = k as f64 * 0.7;
            let w = wrap_angle_shifted(a);
            assert!(w > -PI - 1e-12 && w <= PI + 1e-12);
            let turns = (a - w) / (2.0 * PI);
            assert!((turns - turns.round()).abs() < 1e-9);
        }
        assert!((wrap_angle_shifted(PI) - PI).abs() < 1e-12);
        assert!((wrap_angle_shifted(-PI) - PI).abs() < 1e-12);
    }

    #[test]
    fn wrap_maps_multiples_of_pi_and_keeps_angles_in_range() {
        // An odd multiple of pi wraps to +pi: the interval is (-pi, pi].
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert_eq!(wrap_angle(-PI), PI);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-15);
        assert!((wrap_angle(7.0) - (7.0 - 2.0 * PI)).abs() < 1e-12);
        for i in -1000..1000 {
            let w = wrap_angle(f64::from(i) * 0.05);
            assert!(w > -PI && w <= PI, "{i}: {w}");
        }
    }

    #[test]
    fn the_two_wraps_agree_up_to_rounding() {
        for i in -4000..4000 {
            let a = f64::from(i) * 0.0123;
            let d = wrap_angle(a) - wrap_angle_shifted(a);
            assert!(d.abs() < 1e-12, "{a}: {d}");
        }
    }
}
