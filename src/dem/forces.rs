//! Force laws of physics.md section 3 (thesis Table 3.1), as pure functions.
//!
//! Normal contact: Hertz, `F = K xi^(3/2)` with `K = (4/3) Y* sqrt(Rbar)` and
//! `Y* = Y / (2 (1 - nu^2))` for two bodies of the same material, which is the
//! thesis's `(2/3) Y' sqrt(Rbar) xi^(3/2)` with `Y' = Y/(1 - nu^2)`.
//! Damping: the Tsuji/LIGGGHTS form `F_d = -alpha sqrt(m* K) xi^(1/4) v_n`
//! (LIGGGHTS writes `2 sqrt(5/6) beta sqrt(S_n m*)`, `S_n = 2 Y* sqrt(R* xi)`,
//! which is `alpha = sqrt(5) |beta|`). With this form the restitution depends
//! on alpha only; instead of LIGGGHTS's `beta = ln e / sqrt(ln^2 e + pi^2)`
//! alpha is solved from the dimensionless Hertz-Tsuji collision so the
//! restitution is exactly the one asked for. As in LIGGGHTS the normal force
//! is not clamped at zero, so damping may pull briefly at the end of a
//! contact; with that, the solved alpha equals LIGGGHTS's `sqrt(5) |beta|`
//! (checked in a test), and the bench's measured 0.48-0.50 for 0.5 is the
//! time discretisation.

/// Vacuum permittivity [F/m] (Table 3.2).
pub const EPSILON_0: f64 = 8.854e-12;

/// The effective modulus Y* of two bodies of one material [Pa].
pub fn effective_modulus(youngs_modulus_pa: f64, poisson_ratio: f64) -> f64 {
    youngs_modulus_pa / (2.0 * (1.0 - poisson_ratio * poisson_ratio))
}

/// The Hertz stiffness `K = (4/3) Y* sqrt(Rbar)` [N/m^(3/2)].
pub fn hertz_stiffness(effective_modulus_pa: f64, reduced_radius_m: f64) -> f64 {
    4.0 / 3.0 * effective_modulus_pa * reduced_radius_m.sqrt()
}

/// The dimensionless Hertz-Tsuji collision `s'' = -s^(3/2) - alpha s^(1/4) s'`
/// from `s = 0, s' = 1` (force not clamped, as in LIGGGHTS). Returns the
/// restitution (rebound speed) and the contact duration, both scaled: the
/// real duration is the scaled one times `X / v0` with
/// `X = (m* v0^2 / K)^(2/5)`.
pub fn scaled_collision(alpha: f64) -> (f64, f64) {
    // RK4 with a small fixed step; the contact lasts about 3.2 scaled units.
    let dt = 2e-4;
    let accel = |s: f64, v: f64| {
        let s = s.max(0.0);
        -(s * s.sqrt()) - alpha * s.sqrt().sqrt() * v
    };
    let (mut s, mut v, mut t) = (0.0f64, 1.0f64, 0.0f64);
    loop {
        let (k1s, k1v) = (v, accel(s, v));
        let (k2s, k2v) = (v + 0.5 * dt * k1v, accel(s + 0.5 * dt * k1s, v + 0.5 * dt * k1v));
        let (k3s, k3v) = (v + 0.5 * dt * k2v, accel(s + 0.5 * dt * k2s, v + 0.5 * dt * k2v));
        let (k4s, k4v) = (v + dt * k3v, accel(s + dt * k3s, v + dt * k3v));
        let s_next = s + dt / 6.0 * (k1s + 2.0 * k2s + 2.0 * k3s + k4s);
        let v_next = v + dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
        if s_next <= 0.0 && t > 0.0 {
            // Interpolate the crossing of s = 0 linearly within the step.
            let fraction = s / (s - s_next);
            return (-(v + fraction * (v_next - v)), t + fraction * dt);
        }
        s = s_next;
        v = v_next;
        t += dt;
        if t > 100.0 {
            // Overdamped: the force reaches zero with the spheres still touching.
            return (-v.min(0.0), t);
        }
    }
}

/// The damping constant alpha that gives restitution `e` (bisection on
/// [`scaled_collision`], monotone in alpha).
pub fn damping_for_restitution(restitution: f64) -> f64 {
    if restitution >= 1.0 {
        return 0.0;
    }
    let (mut low, mut high) = (0.0f64, 8.0f64);
    for _ in 0..60 {
        let mid = 0.5 * (low + high);
        if scaled_collision(mid).0 > restitution {
            low = mid;
        } else {
            high = mid;
        }
    }
    0.5 * (low + high)
}

/// The Rayleigh time `pi R sqrt(rho / G) / (0.1631 nu + 0.8766)`, `G = Y / (2 (1 + nu))` [s].
pub fn rayleigh_time(radius_m: f64, density: f64, youngs_modulus_pa: f64, poisson_ratio: f64) -> f64 {
    let shear = youngs_modulus_pa / (2.0 * (1.0 + poisson_ratio));
    std::f64::consts::PI * radius_m * (density / shear).sqrt() / (0.1631 * poisson_ratio + 0.8766)
}

/// Undamped Hertz contact duration `2.868 (m*^2 / (R* Y*^2 v0))^(1/5)` [s].
pub fn hertz_duration(reduced_mass: f64, reduced_radius_m: f64, effective_modulus_pa: f64, impact_speed: f64) -> f64 {
    2.868
        * (reduced_mass * reduced_mass
            / (reduced_radius_m * effective_modulus_pa * effective_modulus_pa * impact_speed))
            .powf(0.2)
}

/// Van der Waals attraction between two spheres at surface separation `h`,
/// Eq. 2.7 (magnitude, N). For `h << R` and equal spheres it is `Ha R / (12 h^2)`.
pub fn vdw_spheres(hamaker: f64, ri: f64, rj: f64, h: f64) -> f64 {
    let a = h * h + 2.0 * ri * h + 2.0 * rj * h;
    let b = a + 4.0 * ri * rj;
    hamaker / 6.0 * 64.0 * ri.powi(3) * rj.powi(3) * (h + ri + rj) / (a * a * b * b)
}

/// Eq. 2.7 in the limit of the second radius to infinity: a sphere and the
/// plate, `(Ha/6) 4 R^3 / (h^2 (h + 2R)^2)`, which is `Ha R / (6 h^2)` for `h << R`.
pub fn vdw_sphere_plate(hamaker: f64, r: f64, h: f64) -> f64 {
    let g = h + 2.0 * r;
    hamaker / 6.0 * 4.0 * r.powi(3) / (h * h * g * g)
}

/// The separation beyond which van der Waals is dropped: where the
/// near-contact `1/h^2` law has fallen to `fraction` of its value at
/// `h_min`. The full law falls faster, so this keeps at least that much.
pub fn vdw_cutoff(minimum_separation: f64, fraction: f64) -> f64 {
    minimum_separation / fraction.sqrt()
}

/// The gap [m] at which Eq. 2.7 for two spheres of radius `r` has fallen to
/// `force` [N], searched outwards from `from_gap`; `from_gap` itself when
/// the force there is no more than `force` already. Eq. 2.7 falls
/// monotonically with the gap, so bracketing by doublings and bisecting in
/// log space finds the one crossing (to a relative 1e-12).
pub fn vdw_gap_for_force(hamaker: f64, r: f64, force: f64, from_gap: f64) -> f64 {
    if force.is_nan() || force <= 0.0 || vdw_spheres(hamaker, r, r, from_gap) <= force {
        return from_gap;
    }
    let (mut near, mut far) = (from_gap, 2.0 * from_gap);
    while vdw_spheres(hamaker, r, r, far) > force {
        near = far;
        far *= 2.0;
    }
    while far / near > 1.0 + 1e-12 {
        let middle = (near * far).sqrt();
        if vdw_spheres(hamaker, r, r, middle) > force {
            near = middle;
        } else {
            far = middle;
        }
    }
    far
}

/// The Pauthenier saturation charge per unit field, Eq. 2.9:
/// `q / E = 4 pi eps0 [2 (kp - 1)/(kp + 2) + 1] R^2` [C per V/m].
/// (Eq. 3.6 prints 16 pi eps0 d^2, sixteen times more: a typo, physics.md.)
pub fn charge_per_field(radius_m: f64, dielectric_constant: f64) -> f64 {
    let kp = dielectric_constant;
    4.0 * std::f64::consts::PI * EPSILON_0 * (2.0 * (kp - 1.0) / (kp + 2.0) + 1.0) * radius_m * radius_m
}

/// The image force towards the plate `q^2 / (16 pi eps0 h_d^2)`, Eq. 3.5 [N].
pub fn image_force(charge: f64, height_m: f64) -> f64 {
    charge * charge / (16.0 * std::f64::consts::PI * EPSILON_0 * height_m * height_m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undamped_scaled_collision_is_elastic_and_lasts_the_hertz_time() {
        let (e, duration) = scaled_collision(0.0);
        assert!((e - 1.0).abs() < 1e-6, "{e}");
        // Hertz: t = 2.868 (m*^2/(R* Y*^2 v0))^(1/5) = 3.2180 (m*/(K v0^(1/2)))^(2/5)... in scaled
        // units X/v0 = (m* / K)^(2/5) v0^(-1/5), so the scaled duration is 2.868 * (16/9)^(1/5) = 3.2180.
        assert!(
            (duration - 2.868 * (16.0f64 / 9.0).powf(0.2)).abs() < 2e-3,
            "{duration}"
        );
    }

    #[test]
    fn damping_is_solved_for_the_restitution() {
        for e in [0.3, 0.5, 0.8, 0.95] {
            let alpha = damping_for_restitution(e);
            assert!((scaled_collision(alpha).0 - e).abs() < 1e-6, "e = {e}");
        }
        // LIGGGHTS's beta = ln e / sqrt(ln^2 e + pi^2) gives alpha = sqrt(5) |beta|;
        // without clamping, that is the exact solution (checked independently
        // in Python too: e = 0.50000002 for alpha = 0.481769).
        for e in [0.3f64, 0.5, 0.8] {
            let beta: f64 = e.ln() / (e.ln().powi(2) + std::f64::consts::PI.powi(2)).sqrt();
            let liggghts = 5f64.sqrt() * beta.abs();
            assert!((damping_for_restitution(e) / liggghts - 1.0).abs() < 1e-4, "e = {e}");
        }
    }

    #[test]
    fn vdw_limits_at_small_separation() {
        let (ha, r, h) = (6.5e-20, 5e-6, 1e-9);
        let equal = vdw_spheres(ha, r, r, h);
        assert!((equal / (ha * r / (12.0 * h * h)) - 1.0).abs() < 1e-3, "{equal}");
        let plate = vdw_sphere_plate(ha, r, h);
        assert!((plate / (ha * r / (6.0 * h * h)) - 1.0).abs() < 1e-3);
        // The plate is the infinite-radius limit of Eq. 2.7.
        let huge = vdw_spheres(ha, r, 1e3, 1e-8);
        assert!((huge / vdw_sphere_plate(ha, r, 1e-8) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn the_gap_for_a_force_is_where_eq_2_7_equals_it() {
        // Equal 1 um spheres, Ha = 6.5e-20 J: the force at the gap found
        // equals the target (Eq. 2.7 evaluated directly), and far from
        // contact the gap obeys the large-gap limit of Eq. 2.7,
        // F -> (32/3) Ha R^6 / h^7 (h >> R), so a target 2^7 times smaller
        // doubles the gap there.
        let (ha, r) = (6.5e-20, 0.5e-6);
        for target in [1e-12, 1e-15, 1e-18] {
            let gap = vdw_gap_for_force(ha, r, target, 1e-9);
            let force = vdw_spheres(ha, r, r, gap);
            assert!(
                (force / target - 1.0).abs() < 1e-9,
                "target {target}: force {force} at {gap}"
            );
        }
        let far = vdw_gap_for_force(ha, r, 1e-22, 1e-9);
        let farther = vdw_gap_for_force(ha, r, 1e-22 / 128.0, 1e-9);
        assert!(far > 20.0 * r, "{far}");
        assert!((farther / far - 2.0).abs() < 0.1, "{}", farther / far);
        // A target above the force at the starting gap keeps the start.
        assert_eq!(vdw_gap_for_force(ha, r, 1.0, 1e-8).to_bits(), 1e-8f64.to_bits());
        assert_eq!(vdw_gap_for_force(ha, r, 0.0, 1e-8).to_bits(), 1e-8f64.to_bits());
    }

    #[test]
    fn pauthenier_charge_and_benchmark_acceleration() {
        // shared/bench/liggghts: a = qE/m = 4.5 eps0 E^2 / (rho R) at E = 1e5 V/m,
        // R = 5 um, rho = 2500 kg/m^3, kp = 2: 31.8744 m/s^2 with Table 3.2's
        // eps0 = 8.854e-12 (the deck's 31.875076 uses eps0 = 8.8541878e-12,
        // 2e-5 more).
        let r: f64 = 5e-6;
        let mass = 2500.0 * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
        let a = charge_per_field(r, 2.0) * 1e5 * 1e5 / mass;
        assert!((a / (4.5 * EPSILON_0 * 1e10 / (2500.0 * r)) - 1.0).abs() < 1e-12, "{a}");
        assert!((a / 31.875076 - 1.0).abs() < 3e-5);
    }

    #[test]
    fn rayleigh_time_matches_the_benchmark_deck() {
        // in.liggghts: t_R = 4.31793e-7 s for R = 5 um, rho 2500, Y 1e7, nu 0.29.
        let t = rayleigh_time(5e-6, 2500.0, 1e7, 0.29);
        assert!((t / 4.31793e-7 - 1.0).abs() < 1e-5, "{t}");
    }
}
