//! DEM physics tests. Each states the physics it checks; references are
//! Hertz theory, the energy integral of the field, or the force laws in
//! closed form, never values printed by this code.
#![allow(
    clippy::field_reassign_with_default,
    reason = "tests change one or two values of the default scene"
)]

use super::*;
use std::sync::atomic::AtomicBool;

const R: f64 = 5e-6;

/// A scene for a few particles placed by hand: vdW off, weak field, image
/// force off, unless a test changes them.
fn bare_scene() -> DemScene {
    let mut scene = DemScene::default();
    scene.material.hamaker_j = 0.0;
    scene.field.field_v_per_m = 1.0;
    scene.field.image_force = false;
    scene.run.time_step_fraction = 0.01;
    scene
}

fn mass() -> f64 {
    2500.0 * 4.0 / 3.0 * std::f64::consts::PI * R.powi(3)
}

/// Runs a two-body collision of spheres of radius `R`; returns (rebound
/// speed / impact speed, contact duration).
fn collide(
    scene: DemScene,
    positions: Vec<[f64; 3]>,
    velocities: Vec<[f64; 3]>,
    separation: impl Fn(&Simulation) -> f64,
) -> (f64, f64) {
    let radii = vec![R; positions.len()];
    collide_sized(scene, positions, radii, velocities, separation)
}

/// [`collide`] with the spheres' radii given.
fn collide_sized(
    scene: DemScene,
    positions: Vec<[f64; 3]>,
    radii: Vec<f64>,
    velocities: Vec<[f64; 3]>,
    separation: impl Fn(&Simulation) -> f64,
) -> (f64, f64) {
    let mut sim = Simulation::from_arrangement(scene, positions, radii).unwrap();
    sim.particles.velocity = velocities;
    let approach = |sim: &Simulation| -> f64 {
        let v = &sim.particles.velocity;
        if v.len() == 2 { v[1][0] - v[0][0] } else { v[0][1] }
    };
    let before = approach(&sim).abs();
    let (mut touching, mut start, mut end) = (false, 0.0, 0.0);
    for _ in 0..2_000_000 {
        sim.step().unwrap();
        let overlapping = separation(&sim) < 0.0;
        if overlapping && !touching {
            touching = true;
            start = sim.time_s;
        }
        if touching && !overlapping {
            end = sim.time_s;
            break;
        }
    }
    assert!(end > start, "the collision ended");
    (approach(&sim).abs() / before, end - start)
}

fn binary(restitution: f64, speed: f64) -> (f64, f64) {
    let mut scene = bare_scene();
    scene.material.restitution = restitution;
    let mid = 0.5 * scene.box_side_m();
    let gap = 0.05 * R;
    let positions = vec![[mid - R - gap, 1.0, mid], [mid + R + gap, 1.0, mid]];
    let velocities = vec![[0.5 * speed, 0.0, 0.0], [-0.5 * speed, 0.0, 0.0]];
    collide(scene, positions, velocities, |sim| {
        let p = &sim.particles.position;
        (p[1][0] - p[0][0]) - 2.0 * R
    })
}

/// The checks of a collision, `collision(restitution, speed)` giving
/// (restitution, contact duration): configured at 0.5 it rebounds at 0.5
/// (within 2 %); undamped it rebounds elastically and the contact lasts
/// Hertz's 2.868 (m*^2 / (R* Y*^2 v))^(1/5) (within 5 %).
fn assert_restitution_and_hertz_time(
    collision: impl Fn(f64, f64) -> (f64, f64),
    speed: f64,
    reduced_mass: f64,
    reduced_radius: f64,
) {
    let (e, _) = collision(0.5, speed);
    assert!((e - 0.5).abs() < 0.02 * 0.5, "restitution {e}");
    let (e1, duration) = collision(1.0, speed);
    assert!((e1 - 1.0).abs() < 0.02, "{e1}");
    let y_star = forces::effective_modulus(1e7, 0.29);
    let hertz = 2.868 * (reduced_mass.powi(2) / (reduced_radius * y_star * y_star * speed)).powf(0.2);
    assert!(
        (duration / hertz - 1.0).abs() < 0.05,
        "duration {duration:e} vs Hertz {hertz:e}"
    );
}

#[test]
fn head_on_collision_rebounds_with_the_restitution_and_lasts_the_hertz_time() {
    // Equal spheres: m* = m/2, R* = R/2.
    assert_restitution_and_hertz_time(binary, 0.1, 0.5 * mass(), 0.5 * R);
}

/// Spheres of radii R and 2 R (so masses m and 8 m) meeting head on at
/// `speed`, with no net momentum; returns (restitution, contact duration).
fn unequal_binary(restitution: f64, speed: f64) -> (f64, f64) {
    let mut scene = bare_scene();
    scene.material.restitution = restitution;
    let mid = 0.5 * scene.box_side_m();
    let gap = 0.05 * R;
    let positions = vec![[mid - R - gap, 3.0 * R, mid], [mid + 2.0 * R + gap, 3.0 * R, mid]];
    let velocities = vec![[speed * 8.0 / 9.0, 0.0, 0.0], [-speed / 9.0, 0.0, 0.0]];
    collide_sized(scene, positions, vec![R, 2.0 * R], velocities, |sim| {
        let p = &sim.particles.position;
        (p[1][0] - p[0][0]) - 3.0 * R
    })
}

/// A polydisperse scene's contacts take each pair's own reduced radius and
/// mass (the monodisperse ones share one set): between R and 2 R, R* = 2 R / 3
/// and m* = 8 m / 9. The restitution is that configured, as the damping is
/// solved per pair, and the undamped contact lasts the Hertz time for R*, m*.
#[test]
fn unequal_spheres_rebound_with_the_restitution_and_last_the_hertz_time_of_their_pair() {
    assert_restitution_and_hertz_time(unequal_binary, 0.1, 8.0 / 9.0 * mass(), 2.0 / 3.0 * R);
}

fn wall(restitution: f64, speed: f64) -> (f64, f64) {
    let mut scene = bare_scene();
    scene.material.restitution = restitution;
    let mid = 0.5 * scene.box_side_m();
    collide(scene, vec![[mid, 1.02 * R, mid]], vec![[0.0, -speed, 0.0]], |sim| {
        sim.particles.position[0][1] - R
    })
}

#[test]
fn wall_impact_rebounds_with_the_restitution_and_lasts_the_hertz_time() {
    // Sphere on the plate: m* = m, R* = R.
    assert_restitution_and_hertz_time(wall, 0.2, mass(), R);
}

#[test]
fn particle_pressed_on_the_plate_settles_at_the_hertz_overlap() {
    // A constant force F = q E (image force off) balances K delta^(3/2),
    // K = (4/3) Y* sqrt(R): delta = (F / K)^(2/3).
    let mut scene = bare_scene();
    scene.field.field_v_per_m = 1e6;
    scene.run.time_step_fraction = 0.1;
    let mid = 0.5 * scene.box_side_m();
    let mut sim = Simulation::from_arrangement(scene, vec![[mid, R, mid]], vec![R]).unwrap();
    for _ in 0..200_000 {
        sim.step().unwrap();
    }
    let force = forces::charge_per_field(R, 2.0) * 1e6 * 1e6;
    let stiffness = forces::hertz_stiffness(forces::effective_modulus(1e7, 0.29), R);
    let expected = (force / stiffness).powf(2.0 / 3.0);
    let overlap = R - sim.particles.position[0][1];
    assert!(
        (overlap / expected - 1.0).abs() < 0.01,
        "overlap {overlap:e} vs Hertz {expected:e}"
    );
    assert!(sim.max_speed_m_per_s < 1e-6);
}

#[test]
fn van_der_waals_at_minimum_separation_through_the_simulation() {
    // Two touching spheres (h < h_min) attract with Eq. 2.7 at h_min; a
    // sphere on the plate with the sphere-plane limit. Both are close to
    // Ha R / (12 h^2) and Ha R / (6 h^2) at h << R.
    let mut scene = bare_scene();
    scene.material.hamaker_j = 6.5e-20;
    scene.material.sliding_friction = 0.0;
    let mid = 0.5 * scene.box_side_m();
    let gap = 0.5e-9;
    let sim = Simulation::from_arrangement(
        scene.clone(),
        vec![[mid - R - 0.5 * gap, 1.0, mid], [mid + R + 0.5 * gap, 1.0, mid]],
        vec![R, R],
    )
    .unwrap();
    let h_min = 1e-9;
    let pull = sim.particles.force[0][0];
    assert!(
        (pull / forces::vdw_spheres(6.5e-20, R, R, h_min) - 1.0).abs() < 1e-9,
        "{pull:e}"
    );
    assert!((pull / (6.5e-20 * R / (12.0 * h_min * h_min)) - 1.0).abs() < 1e-3);
    let plate = Simulation::from_arrangement(scene, vec![[mid, R + 0.5e-9, mid]], vec![R]).unwrap();
    let field = forces::charge_per_field(R, 2.0) * 1.0;
    let pull = -(plate.particles.force[0][1] + field);
    assert!(
        (pull / (6.5e-20 * R / (6.0 * h_min * h_min)) - 1.0).abs() < 1e-3,
        "{pull:e}"
    );
}

#[test]
fn the_field_relative_cut_off_keeps_a_weak_field_pair_attracting() {
    // Two 10 um spheres 200 nm apart in 1e3 V/m. Eq. 2.7 there is about
    // 6.3e-13 N, some 150 times the field force q E = 4.2e-15 N, yet the
    // contact rule (1 % of the force at h_min: a gap of 10 nm) drops it.
    // Kept out to 5 % of q E, the pair attracts with Eq. 2.7 at 200 nm.
    let mut scene = bare_scene();
    scene.material.hamaker_j = 6.5e-20;
    scene.field.field_v_per_m = 1e3;
    let mid = 0.5 * scene.box_side_m();
    let gap = 200e-9;
    let placed = vec![[mid - R - 0.5 * gap, 1e-3, mid], [mid + R + 0.5 * gap, 1e-3, mid]];
    let pull = |scene: &DemScene| {
        let sim = Simulation::from_arrangement(scene.clone(), placed.clone(), vec![R, R]).unwrap();
        sim.particles.force[0][0]
    };
    assert_eq!(
        pull(&scene).to_bits(),
        0.0f64.to_bits(),
        "the contact rule cuts off at 10 nm"
    );
    scene.material.vdw_field_cutoff_fraction = 0.05;
    let field_force = forces::charge_per_field(R, 2.0) * 1e3 * 1e3;
    let expected = forces::vdw_spheres(6.5e-20, R, R, gap);
    assert!(expected > 100.0 * field_force);
    let reach = vdw_cutoff_gap(&scene);
    assert!(
        (forces::vdw_spheres(6.5e-20, R, R, reach) / (0.05 * field_force) - 1.0).abs() < 1e-9,
        "the cut-off gap {reach:e} m is where Eq. 2.7 is 5 % of q E"
    );
    let got = pull(&scene);
    assert!((got / expected - 1.0).abs() < 1e-9, "{got:e} against {expected:e}");
    // In a strong field (1e7 V/m: Eq. 2.7 at 10 nm is 7e-4 q E) the contact
    // rule already reaches further, and stays.
    scene.field.field_v_per_m = 1e7;
    assert_eq!(
        vdw_cutoff_gap(&scene).to_bits(),
        forces::vdw_cutoff(1e-9, 0.01).to_bits()
    );
}
#[test]
fn charged_particle_falls_as_the_energy_integral_of_coulomb_and_image_force() {
    // Alone, with q E plus the image force: (1/2) m v^2 = q E (y0 - y) + q^2/(16 pi eps0) (1/y - 1/y0).
    let mut scene = bare_scene();
    scene.field.field_v_per_m = 1e5;
    scene.field.image_force = true;
    scene.run.time_step_fraction = 0.2;
    let mid = 0.5 * scene.box_side_m();
    let y0 = 20.0 * R;
    let mut sim = Simulation::from_arrangement(scene, vec![[mid, y0, mid]], vec![R]).unwrap();
    let q = forces::charge_per_field(R, 2.0) * 1e5;
    let k = q * q / (16.0 * std::f64::consts::PI * forces::EPSILON_0);
    let mut checked = 0;
    while sim.particles.position[0][1] > 2.0 * R {
        sim.step().unwrap();
        let y = sim.particles.position[0][1];
        let v = sim.particles.velocity[0][1];
        let expected = (2.0 / mass() * (q * 1e5 * (y0 - y) + k * (1.0 / y - 1.0 / y0))).sqrt();
        if sim.steps.is_multiple_of(500) {
            assert!(
                (v.abs() / expected - 1.0).abs() < 1e-4,
                "at y = {y:e}: {v} vs {expected}"
            );
            assert!(v < 0.0, "towards the plate");
            checked += 1;
        }
    }
    assert!(checked > 10);
}

#[test]
fn energy_is_conserved_without_damping_friction_or_cohesion() {
    // 27 particles bounce on the plate and each other in a uniform field with
    // e = 1, mu_s = mu_r = 0, Ha = 0: velocity Verlet must not drift. Its
    // error per collision falls steeply with the step (measured 8e-4, 1e-4,
    // 1e-5 of the total over the same time at 0.2, 0.1, 0.05 t_R: the Hertz
    // force is not smooth at first touch), so the check runs at 0.05 t_R,
    // and a second run at 0.1 t_R must be worse (convergence, not luck).
    let drift_at = |fraction: f64| -> (f64, f64) {
        let mut scene = bare_scene();
        scene.material.restitution = 1.0;
        scene.material.sliding_friction = 0.0;
        scene.material.rolling_friction = 0.0;
        scene.field.field_v_per_m = 1e5;
        scene.run.time_step_fraction = fraction;
        scene.run.max_overlap_fraction = 0.9;
        let side = scene.box_side_m();
        let mut positions = Vec::new();
        for a in 0..3 {
            for b in 0..3 {
                for c in 0..3 {
                    positions.push([
                        (a as f64 + 0.5) * side / 3.0 + 0.3 * R * c as f64,
                        (3.0 + 3.0 * c as f64) * R,
                        (b as f64 + 0.5) * side / 3.0,
                    ]);
                }
            }
        }
        let radii = vec![R; positions.len()];
        let mut sim = Simulation::from_arrangement(scene, positions, radii).unwrap();
        let start = sim.conservative_energy();
        let scale: f64 = (0..sim.particles.len())
            .map(|i| forces::charge_per_field(R, 2.0) * 1e10 * sim.particles.position[i][1])
            .sum();
        let mut samples = Vec::new();
        for step in 0..100_000 {
            sim.step().unwrap();
            if step % 1000 == 999 {
                samples.push((sim.conservative_energy() - start) / scale);
            }
        }
        assert!(sim.kinetic_energy_j > 0.0, "still bouncing");
        let worst = samples.iter().fold(0.0f64, |m, s| m.max(s.abs()));
        let half = samples.len() / 2;
        let early: f64 = samples[..half].iter().sum::<f64>() / half as f64;
        let late: f64 = samples[half..].iter().sum::<f64>() / (samples.len() - half) as f64;
        (worst, (late - early).abs())
    };
    let (worst, drift) = drift_at(0.05);
    assert!(worst < 1e-4, "energy error {worst:e} of the field's energy");
    assert!(drift < 2e-5, "drift {drift:e}");
    let (coarse_worst, _) = drift_at(0.1);
    assert!(
        coarse_worst > worst,
        "the error falls with the step: {coarse_worst:e} vs {worst:e}"
    );
}

fn law_constants() -> Constants {
    let sim = Simulation::from_arrangement(bare_scene(), vec![[1e-5, 1.0, 1e-5]], vec![R]).unwrap();
    sim.constants
}

#[test]
fn tangential_force_reaches_the_coulomb_limit_at_xi_max() {
    // Eq. 2.5/2.6: |F_s| = mu_s |F_n| [1 - (1 - xi/xi_max)^(3/2)], reaching
    // mu_s |F_n| at xi = xi_max and staying there while sliding.
    let material = Material::default();
    let constants = law_constants();
    let ratio = (2.0 - 0.29) / (2.0 * (1.0 - 0.29));
    let overlap: f64 = 1e-8;
    let xi_max = 0.4 * ratio * overlap;
    let normal = [0.0, -1.0, 0.0];
    let dt = 1e-8;
    let stiffness = forces::hertz_stiffness(constants.effective_modulus_pa, R);
    let elastic = stiffness * overlap.powf(1.5);
    for (fraction, expected) in [(0.5, 1.0 - 0.5f64.powf(1.5)), (1.0, 1.0), (3.0, 1.0)] {
        // A stored tangential displacement of fraction * xi_max, at rest (no
        // slip, so neither dashpot acts).
        let mut history = [fraction * xi_max, 0.0, 0.0];
        let force = contact_law(
            [0.0; 3],
            normal,
            overlap,
            &PairConstants::new(R, mass(), constants.effective_modulus_pa, constants.damping_alpha),
            &mut history,
            dt,
            &material,
            &constants,
            ratio,
        );
        assert!((force.normal / elastic - 1.0).abs() < 1e-12);
        let magnitude = dot(force.tangential, force.tangential).sqrt();
        assert!(
            (magnitude / (0.4 * elastic) - expected).abs() < 1e-9,
            "{fraction}: {magnitude:e}"
        );
        assert!(force.tangential[0] < 0.0, "opposes the displacement");
        assert!(dot(history, history).sqrt() <= xi_max * (1.0 + 1e-12));
    }
    // Sliding fast, spring and dashpot together still stop at mu_s |F_n|.
    let mut history = [0.0; 3];
    let force = contact_law(
        [10.0, 0.0, 0.0],
        normal,
        overlap,
        &PairConstants::new(R, mass(), constants.effective_modulus_pa, constants.damping_alpha),
        &mut history,
        dt,
        &material,
        &constants,
        ratio,
    );
    let magnitude = dot(force.tangential, force.tangential).sqrt();
    assert!((magnitude / (0.4 * elastic) - 1.0).abs() < 1e-9);
}

/// One sphere of radius R settled on the plate in `scene` (50,000 steps),
/// then set rolling without slipping: v_x = 0.01 m/s, omega_z = -v_x / R.
fn rolling_on_the_plate(scene: DemScene) -> Simulation {
    let mid = 0.5 * scene.box_side_m();
    let mut sim = Simulation::from_arrangement(scene, vec![[mid, R, mid]], vec![R]).unwrap();
    for _ in 0..50_000 {
        sim.step().unwrap();
    }
    sim.particles.velocity[0] = [0.01, 0.0, 0.0];
    sim.particles.omega[0] = [0.0, 0.0, -0.01 / R];
    sim
}

#[test]
fn rolling_friction_stops_a_rolling_sphere_without_reversing() {
    let mut scene = bare_scene();
    scene.field.field_v_per_m = 1e6;
    scene.run.time_step_fraction = 0.1;
    let mut sim = rolling_on_the_plate(scene);
    // The centre may recoil only elastically once the roll stops: by at most
    // the tangential spring's reach xi_s,max = mu_s (2 - nu)/(2 (1 - nu)) delta,
    // delta the resting Hertz overlap.
    let force = forces::charge_per_field(R, 2.0) * 1e12;
    let delta = (force / forces::hertz_stiffness(forces::effective_modulus(1e7, 0.29), R)).powf(2.0 / 3.0);
    let xi_max = 0.4 * (2.0 - 0.29) / (2.0 * (1.0 - 0.29)) * delta;
    let start_x = sim.particles.position[0][0];
    let mut farthest: f64 = 0.0;
    let mut stopped_at = None;
    let mut calm = 0;
    for step in 0..2_000_000u64 {
        sim.step().unwrap();
        let w = sim.particles.omega[0][2];
        let travelled = sim.particles.position[0][0] - start_x;
        farthest = farthest.max(travelled);
        assert!(w <= 0.0, "the spin reversed at step {step}: {w}");
        assert!(
            farthest - travelled <= xi_max,
            "rolled back {:e} m at step {step}",
            farthest - travelled
        );
        let v = sim.particles.velocity[0][0];
        calm = if v.abs() < 1e-9 && w.abs() * R < 1e-9 {
            calm + 1
        } else {
            0
        };
        if calm == 1000 {
            stopped_at = Some(step);
            break;
        }
    }
    let stopped_at = stopped_at.expect("the sphere came to rest");
    // It stays at rest: no chatter.
    for _ in 0..20_000 {
        sim.step().unwrap();
        assert!(sim.particles.omega[0][2].abs() * R < 1e-9 && sim.particles.velocity[0][0].abs() < 1e-9);
    }
    assert!(stopped_at > 10 && farthest > 0.0);
}

/// Eq. 2.23's |F_n| in a cohesive contact at rest. A sphere held on the
/// plate by van der Waals alone carries that pull in its contact force,
/// F = Ha R / (6 h_min^2), and passes on no load. With the contact force as
/// the rolling load, a sphere rolling at v without slipping stops after
/// s = (1 + 2/5) m v^2 / (2 mu_r F): the torque mu_r R F does work mu_r F
/// per unit distance against the kinetic energy (1 + 2/5) m v^2 / 2. With
/// the net load (contact force less the pull) nothing resists it.
#[test]
fn the_rolling_load_is_the_contact_force_or_the_net_force() {
    let roll = |load: RollingLoad| -> (f64, f64) {
        let mut scene = bare_scene();
        scene.material.hamaker_j = 6.5e-20;
        scene.material.rolling_load = load;
        scene.run.time_step_fraction = 0.1;
        let mut sim = rolling_on_the_plate(scene);
        let start_x = sim.particles.position[0][0];
        // 200 us: twenty times what the contact load needs to stop it.
        let steps = (200e-6 / sim.dt()) as usize;
        for _ in 0..steps {
            sim.step().unwrap();
        }
        (sim.particles.position[0][0] - start_x, sim.particles.velocity[0][0])
    };
    let pull = 6.5e-20 * R / (6.0 * 1e-18);
    let stop = 1.4 * mass() * 0.01f64.powi(2) / (2.0 * 0.02 * pull);
    let (travelled, speed) = roll(RollingLoad::Contact);
    // The tangential spring could let the centre recoil by up to xi_s,max
    // (7 nm here, 8 % of s) once the roll has stopped; the spring holds only
    // the small force of the deceleration, so 2 % is ample.
    assert!(speed.abs() < 1e-6, "still moving at {speed} m/s");
    assert!(
        (travelled / stop - 1.0).abs() < 0.02,
        "stopped after {travelled:e} m, Eq. 2.23 with the contact force says {stop:e} m"
    );
    let (travelled, speed) = roll(RollingLoad::Net);
    assert!(speed > 0.99 * 0.01, "slowed to {speed} m/s");
    assert!(travelled > 0.99 * 0.01 * 200e-6, "rolled only {travelled:e} m");
}

#[test]
fn contacts_across_the_periodic_side_collide() {
    let scene = bare_scene();
    let side = scene.box_side_m();
    let gap = 0.05 * R;
    // Particle 0 just inside x = 0, particle 1 just inside x = side: they meet across the side.
    let positions = vec![[R + gap, 1.0, 0.5 * side], [side - R - gap, 1.0, 0.5 * side]];
    let mut sim = Simulation::from_arrangement(scene, positions, vec![R, R]).unwrap();
    sim.particles.velocity = vec![[-0.05, 0.0, 0.0], [0.05, 0.0, 0.0]];
    let mut touched = false;
    for _ in 0..200_000 {
        sim.step().unwrap();
        touched |= sim.particles.contacts[0] > 0;
        if touched && sim.particles.contacts[0] == 0 {
            break;
        }
    }
    assert!(touched, "they met across the periodic side");
    assert!(
        sim.particles.velocity[0][0] > 0.0 && sim.particles.velocity[1][0] < 0.0,
        "and rebounded"
    );
}

#[test]
fn too_large_a_time_step_is_caught() {
    let mut scene = DemScene::default();
    scene.particles = 50;
    scene.field.field_v_per_m = 1e6;
    scene.run.time_step_fraction = 1.0;
    assert!(matches!(Simulation::new(scene), Err(DemError::TimeStepTooLarge { .. })));
    let mut bad = DemScene::default();
    bad.run.time_step_fraction = 1.5;
    assert!(matches!(Simulation::new(bad), Err(DemError::Scene(_))));
}

#[test]
fn an_overlap_beyond_the_limit_stops_the_run_naming_step_and_particle() {
    let mut scene = DemScene::default();
    scene.particles = 100;
    scene.field.field_v_per_m = 1e6;
    scene.run.max_overlap_fraction = 0.01;
    let mut sim = Simulation::new(scene).unwrap();
    let cancel = AtomicBool::new(false);
    let error = sim.run(None, 1000, &cancel, &mut |_| {}, &mut Vec::new()).unwrap_err();
    let DemError::Unstable { step, reason, .. } = &error else {
        panic!("{error}")
    };
    assert!(*step > 0 && reason.contains("overlap"), "{error}");
}

/// 300 particles at E = 1e5 V/m after ten steps, with an overlap limit of
/// 0.5 % of a radius: the start of the failure tests below.
fn ten_quiet_steps_with_a_tight_overlap_limit() -> Simulation {
    let mut scene = DemScene::default();
    scene.particles = 300;
    scene.field.field_v_per_m = 1e5;
    scene.run.max_overlap_fraction = 0.005;
    let mut sim = Simulation::new(scene).unwrap();
    let status = sim
        .run(Some(10), 1000, &AtomicBool::new(false), &mut |_| {}, &mut Vec::new())
        .unwrap();
    assert_eq!(status, RunStatus::StepsDone);
    sim
}

/// A run that stops on an overlap leaves every particle as the failing
/// step found it, those still falling free included (a run steps them
/// apart from the shared state, and several steps ahead at a visit, see
/// `team::FreeSums`): the state is that of the same scene stepped one step
/// at a time to the same error. After ten quiet steps one particle of a
/// listed pair is sent at its partner, fast enough to overlap beyond the
/// limit at its first contact step, and then a third as fast and a tenth:
/// those fail some steps into the run, while free particles have stepped
/// ahead of the step that failed.
#[test]
fn a_failed_run_leaves_every_particle_where_the_failing_step_found_it() {
    let mut steps_into_the_run = Vec::new();
    for per_step in [0.02, 0.006, 0.002] {
        let disturbed = || {
            let mut sim = ten_quiet_steps_with_a_tight_overlap_limit();
            let list = &sim.neighbours;
            let row = (0..list.order.len())
                .find(|&a| list.offsets[a + 1] > list.offsets[a])
                .expect("a listed pair");
            let (i, j) = (
                list.order[row] as usize,
                list.order[list.partners[list.offsets[row]] as usize] as usize,
            );
            let (xi, xj) = (sim.particles.position[i], sim.particles.position[j]);
            let d = [xj[0] - xi[0], xj[1] - xi[1], xj[2] - xi[2]];
            let length = dot(d, d).sqrt();
            let speed = per_step * sim.particles.radius[i] / sim.constants.dt_s;
            sim.particles.velocity[i] = d.map(|c| c / length * speed);
            (sim, i, j)
        };
        let (mut run, i, j) = disturbed();
        let run_error = run
            .run(None, 1000, &AtomicBool::new(false), &mut |_| {}, &mut Vec::new())
            .unwrap_err();
        let free = run.neighbours.free.iter().filter(|&&f| f).count();
        assert!(free > 100, "{free} of 300 particles free when it failed");
        let (mut stepped, _, _) = disturbed();
        let step_error = loop {
            if let Err(e) = stepped.step() {
                break e;
            }
        };
        let DemError::Unstable { particle, reason, step } = &run_error else {
            panic!("{run_error}")
        };
        assert!(
            reason.contains("overlap") && (*particle == i || *particle == j),
            "{run_error}"
        );
        // The pair's overlap is found in the forces of the step that fails,
        // which the clock has not counted: the error names that step.
        assert_eq!(*step, run.steps + 1, "{run_error}");
        assert_eq!(run_error.to_string(), step_error.to_string());
        assert_eq!(bits(&run.particles.position), bits(&stepped.particles.position));
        assert_eq!(bits(&run.particles.velocity), bits(&stepped.particles.velocity));
        steps_into_the_run.push(step - 10);
    }
    // The first fails at the run's first step; the others must fail later
    // for the check to reach free particles that stepped ahead.
    assert_eq!(steps_into_the_run[0], 1, "{steps_into_the_run:?}");
    assert!(steps_into_the_run[1..].iter().all(|&s| s > 2), "{steps_into_the_run:?}");
}

/// A failure found after a step's particle pass (here the plate overlap)
/// hands back the state of the step that failed, as a run of single steps
/// does, however far into a segment it comes. A pass in a run keeps the
/// full-step state only when it may end the run (a report step, the step
/// limit, the time cap, a settling step), so a run that fails elsewhere
/// goes through its segment again keeping every pass: without that the
/// state handed back would be an earlier pass's. The lowest particle is
/// sent at the plate after ten quiet steps, at a speed that takes it there
/// some steps into the run, through an overlap far beyond the limit.
#[test]
fn a_failure_after_a_pass_hands_back_the_state_of_the_step_that_failed() {
    let disturbed = || {
        let mut sim = ten_quiet_steps_with_a_tight_overlap_limit();
        let p = &sim.particles;
        let lowest = (0..p.len())
            .min_by(|&a, &b| (p.position[a][1] - p.radius[a]).total_cmp(&(p.position[b][1] - p.radius[b])))
            .unwrap();
        let gap = p.position[lowest][1] - p.radius[lowest];
        let speed = gap / (8.5 * sim.constants.dt_s);
        sim.particles.velocity[lowest] = [0.0, -speed, 0.0];
        (sim, lowest)
    };
    let (mut stepped, _) = disturbed();
    let step_error = loop {
        if let Err(e) = stepped.step() {
            break e;
        }
    };
    // Untiled, and in tiles (see `team::Tiles`), whose pass has stepped
    // some particles before the pair pass's checks.
    for tile_from_pairs in [team::TILE_FROM_PAIRS, 0] {
        let (mut run, lowest) = disturbed();
        run.tile_from_pairs = tile_from_pairs;
        let run_error = run
            .run(None, 1000, &AtomicBool::new(false), &mut |_| {}, &mut Vec::new())
            .unwrap_err();
        let DemError::Unstable { particle, reason, step } = &run_error else {
            panic!("{run_error}")
        };
        assert!(reason.contains("overlap") && *particle == lowest, "{run_error}");
        assert!(*step > 12, "failed at step {step}, too early to be past a kept pass");
        assert_eq!(run_error.to_string(), step_error.to_string());
        assert_eq!(bits(&run.particles.position), bits(&stepped.particles.position));
        assert_eq!(bits(&run.particles.velocity), bits(&stepped.particles.velocity));
        assert_eq!(run.steps, stepped.steps);
        if tile_from_pairs == 0 {
            assert!(run.tiled_groups > 0, "the run went in tiles before it failed");
        }
    }
}

/// 100 particles after ten quiet steps at E = 1e5 V/m, with particle 37's
/// velocity then set to `velocity`: the way a wrong force law or a lost
/// digit would change a state, between two steps.
fn disturbed_after_ten_steps(velocity: impl Fn(&Simulation) -> [f64; 3]) -> (Simulation, DemError) {
    let mut scene = DemScene::default();
    scene.particles = 100;
    scene.field.field_v_per_m = 1e5;
    let mut sim = Simulation::new(scene).unwrap();
    let cancel = AtomicBool::new(false);
    let status = sim.run(Some(10), 1000, &cancel, &mut |_| {}, &mut Vec::new()).unwrap();
    assert_eq!(status, RunStatus::StepsDone);
    sim.particles.velocity[37] = velocity(&sim);
    let error = sim
        .run(Some(30), 1000, &cancel, &mut |_| {}, &mut Vec::new())
        .unwrap_err();
    (sim, error)
}

/// Energy that appears without a source stops the run at the step it
/// appears, naming the fastest particle. The budget is twice everything the
/// field, the image wells, every possible bond and the initial motion can
/// supply; ten times it is given to one particle, moving sideways. In the
/// step it is caught it moves less than half the overlap limit, so that it
/// cannot be an overlap that stops the run.
#[test]
fn energy_rising_without_a_source_stops_the_run_naming_step_and_particle() {
    let (sim, error) = disturbed_after_ten_steps(|sim| {
        let budget_j = 2.0 * (sim.constants.energy_budget_j + sim.initial_kinetic_j);
        let speed = (2.0 * 10.0 * budget_j / sim.particles.mass[37]).sqrt();
        [speed, 0.0, 0.0]
    });
    let speed = sim.particles.velocity[37][0];
    let step_m = speed * sim.constants.dt_s;
    let limit_m = sim.scene.run.max_overlap_fraction * sim.particles.radius[37];
    assert!(
        step_m < 0.5 * limit_m,
        "{step_m} m a step against an overlap limit of {limit_m} m"
    );
    let DemError::Unstable { step, particle, reason } = &error else {
        panic!("{error}")
    };
    assert_eq!((*step, *particle), (11, 37), "{error}");
    assert!(reason.contains("kinetic energy"), "{error}");
}

/// A velocity that is not a number stops the run at the next step, naming
/// the particle, instead of spreading through its neighbours' forces.
#[test]
fn a_state_that_is_not_a_number_stops_the_run_naming_step_and_particle() {
    let (_, error) = disturbed_after_ten_steps(|_| [f64::NAN, 0.0, 0.0]);
    let DemError::Unstable { step, particle, reason } = &error else {
        panic!("{error}")
    };
    assert_eq!((*step, *particle), (11, 37), "{error}");
    assert!(reason.contains("not a number"), "{error}");
}

/// 800 particles (enough for a team of three workers, see `team_size`) for
/// `steps` steps, by `run` or by single `step` calls.
/// How `small_run` gets there.
#[derive(Clone, Copy)]
enum Stepping {
    /// `run` with a step count.
    Run,
    /// `step`, one at a time.
    Single,
    /// `run` with the cancel flag already set, so it stops at its first
    /// report (`steps` is the report interval).
    Cancelled,
}

/// `f` on the 800-particle scene of the determinism tests (E = 1e5 V/m),
/// run on `threads` workers.
fn on_small_scene<T: Send>(threads: usize, f: impl FnOnce(&mut Simulation) -> T + Send) -> T {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        let mut scene = DemScene::default();
        scene.particles = 800;
        scene.field.field_v_per_m = 1e5;
        let mut sim = Simulation::new(scene).unwrap();
        f(&mut sim)
    })
}

/// Positions, velocities and spins after `steps` steps of an 800-particle
/// scene on `threads` workers.
fn small_run(threads: usize, steps: u64, stepping: Stepping) -> Vec<[f64; 3]> {
    on_small_scene(threads, |sim| {
        match stepping {
            Stepping::Single => {
                for _ in 0..steps {
                    sim.step().unwrap();
                }
            }
            Stepping::Run => {
                let status = sim
                    .run(Some(steps), 500, &AtomicBool::new(false), &mut |_| {}, &mut Vec::new())
                    .unwrap();
                assert_eq!(status, RunStatus::StepsDone);
            }
            Stepping::Cancelled => {
                let status = sim
                    .run(None, steps, &AtomicBool::new(true), &mut |_| {}, &mut Vec::new())
                    .unwrap();
                assert_eq!(status, RunStatus::Cancelled);
            }
        }
        assert_eq!(sim.steps, steps);
        assert!(sim.neighbours.builds > 1, "the run crossed list rebuilds");
        // A run takes its free particles' steps apart from the others (see
        // `team::free_chunk`); `step` never does, so comparing the two
        // checks that path, if the cloud has free particles to take it.
        let free = sim.neighbours.free.iter().filter(|&&f| f).count();
        assert!(free > 400, "{free} of 800 particles free at the end");
        let p = &sim.particles;
        [p.position.clone(), p.velocity.clone(), p.omega.clone()].concat()
    })
}

fn bits(positions: &[[f64; 3]]) -> Vec<[u64; 3]> {
    positions.iter().map(|p| p.map(f64::to_bits)).collect()
}

/// Runs `steps` steps, reporting every 50, to their end, and gives the
/// bits of the kinetic energy of each report.
fn run_energies(sim: &mut Simulation, steps: u64) -> Vec<u64> {
    let mut history = Vec::new();
    let status = sim
        .run(Some(steps), 50, &AtomicBool::new(false), &mut |_| {}, &mut history)
        .unwrap();
    assert_eq!(status, RunStatus::StepsDone);
    history.iter().map(|h| h.kinetic_energy_j.to_bits()).collect()
}

/// The bits of every particle's position, velocity and spin and of every
/// listed pair's tangential history.
fn state_and_histories(sim: &Simulation) -> Vec<[u64; 3]> {
    let p = &sim.particles;
    bits(
        &[
            p.position.clone(),
            p.velocity.clone(),
            p.omega.clone(),
            sim.neighbours.history.clone(),
        ]
        .concat(),
    )
}

#[test]
fn same_scene_seed_and_threads_give_bit_identical_runs() {
    for threads in [1, 2] {
        assert_eq!(
            bits(&small_run(threads, 3000, Stepping::Run)),
            bits(&small_run(threads, 3000, Stepping::Run)),
            "{threads} threads"
        );
    }
    // Every sum runs in pair order, whatever worker did what: even the
    // thread count does not change a bit (three workers on two cores too),
    // nor does stepping one step at a time (a run drifts each step ahead
    // of its stop decision; `step` does not).
    let one = bits(&small_run(1, 3000, Stepping::Run));
    assert_eq!(one, bits(&small_run(2, 3000, Stepping::Run)));
    assert_eq!(one, bits(&small_run(3, 3000, Stepping::Run)));
    assert_eq!(one, bits(&small_run(2, 3000, Stepping::Single)));
}

/// A block of 900 spheres in contact: four layers of 15 x 15 on a square
/// lattice a diameter apart across the box (so neighbours in a layer just
/// touch), layers 0.2 % of a diameter closer than touching, each sphere
/// moved by up to 0.1 % of a diameter, resting on the plate.
fn a_block_in_contact(hamaker_j: f64) -> Simulation {
    let mut scene = DemScene::default();
    scene.field.field_v_per_m = 1e5;
    scene.material.hamaker_j = hamaker_j;
    let d = scene.sizes.median_m();
    let per_side = scene.box_side_diameters.round() as usize;
    let spacing = scene.box_side_m() / per_side as f64;
    let mut state = 12345u64;
    let mut jitter = || {
        // A fixed sequence in [-1, 1) (a linear congruential generator).
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    };
    let mut positions = Vec::new();
    for layer in 0..4 {
        for a in 0..per_side {
            for b in 0..per_side {
                let y = d / 2.0 + layer as f64 * 0.998 * d;
                positions.push([
                    (a as f64 + 0.5) * spacing + 1e-3 * d * jitter(),
                    y + 1e-3 * d * jitter().abs(),
                    (b as f64 + 0.5) * spacing + 1e-3 * d * jitter(),
                ]);
            }
        }
    }
    scene.particles = positions.len();
    let radii = vec![d / 2.0; positions.len()];
    Simulation::from_arrangement(scene, positions, radii).unwrap()
}

/// A worker whose rows hold many pairs steps each group of its particles
/// as soon as the pair pass has done every pair of the group (see
/// `team::Tiles`), instead of after the whole pass. Each particle's step
/// and each pair's forces are the same operations on the same values
/// either way, so nothing may change by a bit: positions, velocities,
/// spins, contact histories and the reported energies, on one, two and
/// three workers, with and without cohesion. A block in contact makes
/// every group's pairs exert forces, so a group stepped a tile early (its
/// pairs then read a drifted position, or its gather last step's lines)
/// would change bits.
#[test]
fn a_pass_in_tiles_gives_the_bits_of_one_pass() {
    for hamaker_j in [0.0, 6.5e-20] {
        let run = |threads: usize, tile_from_pairs: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let mut sim = a_block_in_contact(hamaker_j);
                sim.tile_from_pairs = tile_from_pairs;
                let energies = run_energies(&mut sim, 1000);
                let touching = sim
                    .neighbours
                    .history
                    .iter()
                    .filter(|h| h.iter().any(|&c| c != 0.0))
                    .count();
                assert!(touching > 600, "{touching} pairs in contact at the end");
                let state = state_and_histories(&sim);
                (state, energies, sim.tiled_groups)
            })
        };
        for threads in [1, 2, 3] {
            let (whole, whole_energies, untiled) = run(threads, usize::MAX);
            assert_eq!(untiled, 0, "no tiles above every worker's pair count");
            let (tiled, tiled_energies, groups) = run(threads, 0);
            // 900 particles are 15 groups: most steps must step some early.
            assert!(
                groups > 1000,
                "{groups} groups stepped in tiles over 1000 steps on {threads} threads"
            );
            assert!(
                whole == tiled,
                "state differs in tiles, {threads} threads, Ha {hamaker_j} J"
            );
            assert_eq!(whole_energies, tiled_energies, "{threads} threads, Ha {hamaker_j} J");
        }
    }
}

/// A worker that waits at a barrier steps its free chunks' next block
/// ahead meanwhile (see `team::step_ahead_while_waiting`). A free particle
/// meets nothing, so its steps are the same operations on the same values
/// whenever they are taken, and a segment that ends inside a block (or at
/// its last step, with the next block already taken) takes the block's
/// steps again from its start: nothing may change by a bit, neither the
/// state nor the reported energies. With the blocks stepped ahead at every
/// barrier (not only while waiting, which depends on the timing), on one,
/// two and three workers, against one worker that never steps ahead.
#[test]
fn free_blocks_stepped_ahead_at_the_barriers_change_no_bit() {
    let run = |threads: usize, eagerly: bool| {
        on_small_scene(threads, |sim| {
            sim.step_ahead_eagerly = eagerly;
            let energies = run_energies(sim, 3000);
            assert!(sim.neighbours.builds > 5, "segments end inside blocks");
            (state_and_histories(sim), energies, sim.blocks_stepped_ahead)
        })
    };
    let (plain, plain_energies, none) = run(1, false);
    assert_eq!(none, 0, "one worker never waits, so steps nothing ahead");
    for threads in [1, 2, 3] {
        let (state, energies, blocks) = run(threads, true);
        assert!(blocks > 1000, "{blocks} blocks stepped ahead on {threads} threads");
        assert!(
            state == plain,
            "state differs with blocks stepped ahead, {threads} threads"
        );
        assert_eq!(energies, plain_energies, "{threads} threads");
    }
}

/// The kinetic energy a run reports every 100 steps (bits), on `threads`.
fn kinetic_history(threads: usize) -> Vec<u64> {
    on_small_scene(threads, |sim| {
        let mut history = Vec::new();
        sim.run(Some(3000), 100, &AtomicBool::new(false), &mut |_| {}, &mut history)
            .unwrap();
        history.iter().map(|h| h.kinetic_energy_j.to_bits()).collect()
    })
}

#[test]
fn the_kinetic_energy_is_summed_in_an_order_no_split_changes() {
    // The workers' particle ranges follow measured times, so they differ
    // from run to run and with the thread count; the energy is summed per
    // group of slots and then over the groups in order, so its every bit
    // stays (reports also from the segments that were split again).
    let one = kinetic_history(1);
    assert_eq!(one.len(), 30);
    assert_eq!(one, kinetic_history(2));
    assert_eq!(one, kinetic_history(3));
}

/// The run's record of its cost: every phase is measured, and together
/// they account for the wall time (each worker's passes and waits fill the
/// segments; builds and hand-overs lie between them), without counting
/// anything twice.
#[test]
fn the_timing_accounts_for_the_wall_time_of_a_run() {
    let threads = 2;
    let (timing, wall_s, builds) = on_small_scene(threads, |sim| {
        let before = sim.timing();
        let start = std::time::Instant::now();
        sim.run(Some(3000), 500, &AtomicBool::new(false), &mut |_| {}, &mut Vec::new())
            .unwrap();
        (
            sim.timing().since(&before),
            start.elapsed().as_secs_f64(),
            sim.neighbours.builds,
        )
    });
    assert!(builds > 1, "the run crossed list rebuilds");
    let StepTiming {
        neighbour_build_s,
        segment_setup_s,
        pair_pass_worker_s,
        particle_pass_worker_s,
        barrier_wait_worker_s,
        ..
    } = timing;
    // One thread's seconds against the wall; the passes' worker-seconds
    // against the workers' wall.
    let workers_wall_s = threads as f64 * wall_s;
    for (name, value, limit) in [
        ("neighbour build", neighbour_build_s, wall_s),
        ("segment set-up", segment_setup_s, wall_s),
        ("pair pass", pair_pass_worker_s, workers_wall_s),
        ("particle pass", particle_pass_worker_s, workers_wall_s),
    ] {
        assert!(value > 0.0 && value < limit, "{name}: {value} s against {limit} s");
    }
    assert!(barrier_wait_worker_s >= 0.0);
    let per_worker = (pair_pass_worker_s + particle_pass_worker_s + barrier_wait_worker_s) / threads as f64;
    let accounted = neighbour_build_s + segment_setup_s + per_worker;
    assert!(
        accounted <= 1.01 * wall_s && accounted >= 0.5 * wall_s,
        "the parts add to {accounted} s of a {wall_s} s run"
    );
}

/// The pairs of particles in contact at the simulation's positions,
/// counted over every pair (not from the list), with the minimum image
/// across the periodic sides.
fn overlapping_pairs(sim: &Simulation) -> u64 {
    let (x, r) = (&sim.particles.position, &sim.particles.radius);
    let (side_x, side_z) = (sim.constants.side_x_m, sim.constants.side_z_m);
    let mut count = 0;
    for i in 0..x.len() {
        for j in i + 1..x.len() {
            let d = [
                super::neighbours::periodic(x[j][0] - x[i][0], side_x),
                x[j][1] - x[i][1],
                super::neighbours::periodic(x[j][2] - x[i][2], side_z),
            ];
            count += u64::from(dot(d, d).sqrt() < r[i] + r[j]);
        }
    }
    count
}

/// The work a run reports is what its steps did: in a block of four
/// layers pressed together, stepped one step at a time, the touching
/// pair-steps are the pairs that overlap after each step (the positions
/// the step's forces were computed at), counted over all pairs; the
/// listed pair-steps are the pairs on the list each step used; and every
/// particle-step gathered pair forces (every particle touches another),
/// none on the free path (a step at a time has none).
#[test]
fn the_touching_pairs_counted_are_the_pairs_that_overlap_at_each_step() {
    let mut sim = a_block_in_contact(0.0);
    let before = sim.timing();
    let (mut overlapping, mut listed) = (0u64, 0u64);
    let steps = 20;
    for _ in 0..steps {
        sim.step().unwrap();
        overlapping += overlapping_pairs(&sim);
        listed += sim.neighbours.partners.len() as u64;
    }
    let work = sim.timing().since(&before);
    assert!(overlapping > 600 * steps, "{overlapping} pair-steps in contact");
    assert_eq!(work.touching_pair_steps, overlapping);
    assert_eq!(work.listed_pair_steps, listed);
    assert_eq!(work.gathered_particle_steps, 900 * steps);
    assert_eq!(work.free_particle_steps, 0);
}

/// Sixteen spheres 3.75 d apart, falling together far above the plate,
/// meet nothing: no pair is listed, no force is gathered, and every step
/// of every particle but the first of each segment between list builds
/// (which finds out that its chunk is free) is taken on the free path.
#[test]
fn a_cloud_that_meets_nothing_steps_on_the_free_path() {
    let scene = bare_scene();
    let side = scene.box_side_m();
    let positions: Vec<[f64; 3]> = (0..16)
        .map(|k| {
            [
                (k % 4) as f64 * 0.25 * side + 0.1 * side,
                200.0 * R,
                (k / 4) as f64 * 0.25 * side + 0.1 * side,
            ]
        })
        .collect();
    let n = positions.len() as u64;
    let mut sim = Simulation::from_arrangement(scene, positions, vec![R; n as usize]).unwrap();
    sim.particles.velocity = vec![[0.0, -0.2, 0.0]; n as usize];
    let (before, builds_before) = (sim.timing(), sim.neighbours.builds);
    let steps = 5000;
    sim.run(Some(steps), 1000, &AtomicBool::new(false), &mut |_| {}, &mut Vec::new())
        .unwrap();
    let work = sim.timing().since(&before);
    let segments = sim.neighbours.builds - builds_before + 1;
    assert!(
        sim.particles.position.iter().all(|p| p[1] > 100.0 * R),
        "still far above the plate"
    );
    assert_eq!((work.listed_pair_steps, work.touching_pair_steps), (0, 0));
    assert_eq!(work.gathered_particle_steps, 0);
    assert_eq!(work.free_particle_steps, n * (steps - segments));
}

/// The workers' split changes no bit: a run whose particles are split by
/// uneven speeds (a first split of 3:1, or 1:2:5 on three workers, then by
/// what each segment measures), and whose segments end every 40 steps
/// without a build to split again, ends with the state, the histories and
/// the kinetic energies of the same run on one worker. A block in contact
/// has every pair pushing, so a step in the wrong worker's hands, or a
/// segment's end that lost a carried state, would change bits.
#[test]
fn a_split_by_the_workers_speeds_gives_the_bits_of_one_worker() {
    for hamaker_j in [0.0, 6.5e-20] {
        let run = |threads: usize, speeds: Vec<f64>| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let mut sim = a_block_in_contact(hamaker_j);
                assert_eq!(sim.workers(), threads);
                sim.worker_speeds = speeds;
                sim.resplit_steps = 40;
                let energies = run_energies(&mut sim, 1000);
                let state = state_and_histories(&sim);
                (state, energies, sim.resplits)
            })
        };
        let (one, one_energies, one_resplits) = run(1, Vec::new());
        assert_eq!(one_resplits, 0, "one worker has nothing to split");
        for (threads, speeds) in [(2, vec![3.0, 1.0]), (3, vec![1.0, 2.0, 5.0])] {
            let (state, energies, resplits) = run(threads, speeds);
            assert!(resplits >= 10, "{resplits} resplits in 1000 steps on {threads} workers");
            assert!(state == one, "state differs on {threads} workers, Ha {hamaker_j} J");
            assert_eq!(energies, one_energies, "{threads} workers, Ha {hamaker_j} J");
        }
    }
    // A falling cloud: its free chunks step eight steps at a visit on their
    // own state, which a segment's end must catch up and hand back; a
    // resplit every 7 steps lands inside their blocks.
    let cloud = |threads: usize| {
        on_small_scene(threads, |sim| {
            sim.worker_speeds = vec![1.0, 3.0, 2.0][..sim.workers()].to_vec();
            sim.resplit_steps = 7;
            let energies = run_energies(sim, 2000);
            let free = sim.neighbours.free.iter().filter(|&&f| f).count();
            assert!(free > 400, "{free} of 800 particles free at the end");
            let p = &sim.particles;
            let state = bits(&[p.position.clone(), p.velocity.clone(), p.omega.clone()].concat());
            (state, energies, sim.resplits)
        })
    };
    let (one, one_energies, _) = cloud(1);
    for threads in [2, 3] {
        let (state, energies, resplits) = cloud(threads);
        assert!(resplits >= 20, "{resplits} resplits of the cloud on {threads} workers");
        assert!(state == one, "the cloud's state differs on {threads} workers");
        assert_eq!(energies, one_energies, "the cloud's energies on {threads} workers");
    }
}

#[test]
fn a_cancelled_run_leaves_the_state_of_its_last_full_step() {
    // The run has already drifted step 3001 when it sees the flag at its
    // report of step 3000; what it leaves must be step 3000 exactly.
    for threads in [1, 2] {
        assert_eq!(
            bits(&small_run(threads, 3000, Stepping::Cancelled)),
            bits(&small_run(threads, 3000, Stepping::Single)),
            "{threads} threads"
        );
    }
}

#[test]
fn a_short_run_deposits_particles_and_reports_progress() {
    let mut scene = DemScene::default();
    scene.particles = 200;
    scene.field.field_v_per_m = 1e6;
    let mut sim = Simulation::new(scene).unwrap();
    let (status, reports) = run_reporting(&mut sim, Some(20_000), 1000);
    assert_eq!(status, RunStatus::StepsDone);
    assert_eq!(reports.len(), 20);
    // Each report says how far the run is and what it waits for: the steps
    // asked for, and the settle test and the cap of the scene's run control.
    let last = reports[19];
    assert_eq!((last.steps, last.step_limit), (20_000, Some(20_000)));
    assert_eq!(last.settle_steps, 2000);
    assert_eq!(
        last.settle_speed_m_per_s.to_bits(),
        sim.constants.settle_speed.to_bits()
    );
    assert_eq!(last.max_time_s.to_bits(), sim.constants.max_time_s.to_bits());
    assert_eq!(sim.progress().calm_steps, last.calm_steps);
    assert!(sim.deposited > 0, "some particles reached the packing");
    assert!(
        sim.particles.position.iter().all(|p| p[1] > 0.0),
        "none through the plate"
    );
    // Cancelling stops at the next report.
    let cancel = AtomicBool::new(true);
    assert_eq!(
        sim.run(None, 10, &cancel, &mut |_| {}, &mut Vec::new()).unwrap(),
        RunStatus::Cancelled
    );
}

/// Runs `sim` (`steps` of them, or until it ends) and keeps every report,
/// one each `every` steps.
fn run_reporting(sim: &mut Simulation, steps: Option<u64>, every: u64) -> (RunStatus, Vec<Progress>) {
    let cancel = AtomicBool::new(false);
    let mut reports = Vec::new();
    let status = sim
        .run(steps, every, &cancel, &mut |p| reports.push(*p), &mut Vec::new())
        .unwrap();
    (status, reports)
}

#[test]
fn a_run_settles_once_every_particle_is_down_and_calm_for_the_settle_steps() {
    let mut scene = DemScene::default();
    scene.particles = 100;
    scene.run.settle_steps = 500;
    let mut sim = Simulation::new(scene).unwrap();
    let (status, reports) = run_reporting(&mut sim, None, 100);
    assert_eq!(status, RunStatus::Settled);
    assert_eq!(sim.deposited, 100);
    assert!(sim.max_speed_m_per_s < sim.constants.settle_speed);
    // The calm count is what the reports show: it runs only while every
    // particle is down and below the settle speed, and the run ends in the
    // step it reaches 500, so the last report (every 100 steps) has 401-500.
    let last = reports.last().unwrap();
    assert!((401..=500).contains(&last.calm_steps), "{}", last.calm_steps);
    assert_eq!(last.step_limit, None);
    for r in &reports {
        if r.calm_steps > 0 {
            assert!(r.deposited == r.particles && r.max_speed_m_per_s < r.settle_speed_m_per_s);
        }
    }
    assert!(
        reports.iter().any(|r| r.calm_steps == 0),
        "it was not calm from the start"
    );
}

#[test]
fn the_expected_time_waits_for_the_slowest_particles_to_come_down() {
    // The same start under a uniform field and under an elliptical one with
    // the default 5 % floor: the acceleration goes as E^2, so the fall under
    // the floor takes 1 / 0.05 = 20 times as long; the hold is the same.
    let mut scene = DemScene::default();
    scene.particles = 300;
    let uniform = Simulation::new(scene.clone()).unwrap();
    scene.field.shape = FieldShape::Elliptical;
    scene.field.arrangement_k = 0.4;
    scene.field.aspect_ratio = 2.0;
    let elliptical = Simulation::new(scene.clone()).unwrap();
    assert_eq!(
        weakest_field(&scene.field, scene.box_side_m()).to_bits(),
        (0.05 * scene.field.field_v_per_m).to_bits()
    );
    let hold = scene.run.settle_steps as f64 * uniform.constants.dt_s;
    let fall = uniform.constants.expected_time_s - hold;
    let slow_fall = elliptical.constants.expected_time_s - hold;
    assert!((slow_fall / fall - 20.0).abs() < 1e-9, "{}", slow_fall / fall);
    // Log-normal sizes: the largest sphere falls sqrt(R_max / R_median)
    // times as long as the median one, whose fall sets the cap.
    let mut sized = DemScene::default();
    sized.particles = 300;
    sized.sizes = SizeDistribution::LogNormal {
        median_m: 1e-5,
        geometric_std: 1.5,
    };
    let poly = Simulation::new(sized.clone()).unwrap();
    let largest = poly.particles.radius.iter().copied().fold(0.0, f64::max);
    let median_fall = poly.constants.max_time_s / sized.run.max_time_factor;
    let slowest = poly.constants.expected_time_s - sized.run.settle_steps as f64 * poly.constants.dt_s;
    assert!(
        (slowest / median_fall - (largest / 5e-6).sqrt()).abs() < 1e-9,
        "{}",
        slowest / median_fall
    );
    // Where some of the plate has no field, only the cap ends the run.
    scene.field.floor_fraction = 0.0;
    let unbounded = Simulation::new(scene).unwrap();
    assert_eq!(
        unbounded.constants.expected_time_s.to_bits(),
        unbounded.constants.max_time_s.to_bits()
    );
}

#[test]
fn a_time_cap_ends_the_run_as_not_settled() {
    let mut scene = DemScene::default();
    scene.particles = 100;
    scene.run.max_time_factor = 0.05;
    let mut sim = Simulation::new(scene).unwrap();
    let cancel = AtomicBool::new(false);
    let status = sim.run(None, 1000, &cancel, &mut |_| {}, &mut Vec::new()).unwrap();
    assert_eq!(status, RunStatus::NotSettled);
}

#[test]
fn field_shapes_follow_table_4_2() {
    let mut spec = FieldSpec {
        field_v_per_m: 1e6,
        shape: FieldShape::Elliptical,
        arrangement_k: 0.4,
        aspect_ratio: 2.0,
        corner_quarters: false,
        floor_fraction: 0.0,
        image_force: true,
    };
    let side = 1.0;
    // a = 0.4, b = 0.2 about the centre: E = (1 - dx^2/a^2 - dz^2/b^2) E_max.
    assert!((local_field(&spec, side, side, 0.5, 0.5) - 1e6).abs() < 1e-6);
    assert!((local_field(&spec, side, side, 0.7, 0.5) - 0.75e6).abs() < 1e-3);
    assert!((local_field(&spec, side, side, 0.5, 0.6) - 0.75e6).abs() < 1e-3);
    assert!(local_field(&spec, side, side, 0.95, 0.5).abs() < 1e-9);
    spec.corner_quarters = true;
    assert!(
        (local_field(&spec, side, side, 0.0, 0.0) - 1e6).abs() < 1e-6,
        "a quarter field at each corner"
    );
    spec.shape = FieldShape::Rectangular;
    assert!((local_field(&spec, side, side, 0.7, 0.5) - 0.5e6).abs() < 1e-3);
    spec.shape = FieldShape::Circular;
    assert!((local_field(&spec, side, side, 0.7, 0.5) - 0.75e6).abs() < 1e-3);
    spec.floor_fraction = 0.1;
    assert!((local_field(&spec, side, side, 0.5, 0.95) - 1e5).abs() < 1e-3);
}

/// A cloud that falls together does not move one particle relative to
/// another, so the list's test, which takes out the drift the particles
/// share (`team::ReferenceDrift`), keeps the list: sixteen spheres, one
/// chunk of free particles far apart, thrown at the plate at one speed
/// from 20 R. The plain test (half the skin of absolute travel) would
/// build it once for each half skin fallen; this one builds it a few
/// times, when the cloud comes within the plate's reach and as the
/// impacts part the particles' velocities. And the plate is still met:
/// each sphere rebounds with the configured restitution (within 2 %) and
/// none passes through it.
#[test]
fn a_cloud_falling_together_keeps_its_list_and_still_meets_the_plate() {
    let mut scene = bare_scene();
    scene.material.restitution = 0.5;
    scene.run.time_step_fraction = 0.02;
    let side = scene.box_side_m();
    let speed = 0.2;
    let height = 20.0 * R;
    let positions: Vec<[f64; 3]> = (0..16)
        .map(|k| {
            [
                (k % 4) as f64 * 0.25 * side + 0.1 * side,
                height,
                (k / 4) as f64 * 0.25 * side + 0.1 * side,
            ]
        })
        .collect();
    let n = positions.len();
    let mut sim = Simulation::from_arrangement(scene, positions, vec![R; n]).unwrap();
    sim.particles.velocity = vec![[0.0, -speed, 0.0]; n];
    let builds_before = sim.neighbours.builds;
    // The fall, the impact (a few Hertz times) and some way back up.
    let fall_time = (height - R) / speed;
    let steps = (1.3 * fall_time / sim.dt()) as u64;
    let cancel = AtomicBool::new(false);
    let status = sim
        .run(Some(steps), 1000, &cancel, &mut |_| {}, &mut Vec::new())
        .unwrap();
    assert_eq!(status, RunStatus::StepsDone);
    for (p, v) in sim.particles.position.iter().zip(&sim.particles.velocity) {
        assert!(p[1] > R, "above the plate: {:e} m", p[1]);
        let e = v[1] / speed;
        assert!((e - 0.5).abs() < 0.02 * 0.5, "rebound over impact speed {e}");
    }
    let plain = (height - R) / (0.5 * sim.constants.skin_m);
    let builds = sim.neighbours.builds - builds_before;
    assert!(
        (builds as f64) < 0.1 * plain,
        "{builds} builds, where the plain test needs {plain:.0}"
    );
}

/// Two spheres meeting head on while both are carried along y at 1 m/s,
/// ten times their closing speed, far above the plate: the contact sees
/// only their relative motion, so they rebound with the configured
/// restitution (within 2 %), as without the common motion; and the list,
/// which takes that motion out, is built a few times where the plain test
/// would build it once for each half skin travelled. Stepped one step at a
/// time (no drift ahead, no free chunks: the other path of the test).
#[test]
fn a_collision_carried_by_a_common_motion_keeps_its_list_and_its_restitution() {
    let mut scene = bare_scene();
    scene.material.restitution = 0.5;
    let mid = 0.5 * scene.box_side_m();
    let gap = 0.05 * R;
    let (closing, carried) = (0.1, 1.0);
    let positions = vec![[mid - R - gap, 1.0, mid], [mid + R + gap, 1.0, mid]];
    let mut sim = Simulation::from_arrangement(scene, positions, vec![R, R]).unwrap();
    sim.particles.velocity = vec![[0.5 * closing, -carried, 0.0], [-0.5 * closing, -carried, 0.0]];
    let builds_before = sim.neighbours.builds;
    let start_y = sim.particles.position[0][1];
    let (mut touched, mut parted) = (false, false);
    for _ in 0..2_000_000 {
        sim.step().unwrap();
        touched |= sim.particles.contacts[0] > 0;
        if touched && sim.particles.contacts[0] == 0 {
            parted = true;
            break;
        }
    }
    assert!(touched && parted, "they met and parted");
    let v = &sim.particles.velocity;
    let e = (v[1][0] - v[0][0]) / closing;
    assert!((e - 0.5).abs() < 0.02 * 0.5, "restitution {e}");
    let travelled = start_y - sim.particles.position[0][1];
    let plain = travelled / (0.5 * sim.constants.skin_m);
    let builds = sim.neighbours.builds - builds_before;
    assert!(plain > 10.0, "the common motion carried them {travelled:e} m");
    assert!(
        (builds as f64) < 0.25 * plain,
        "{builds} builds, where the plain test needs {plain:.0}"
    );
}

/// No force depends on when the list is built: a pair listed but apart
/// adds zeros, and every pair that can interact is listed whatever the
/// skin. So the same cohesive run with a skin four times the default's,
/// which builds its list far less often, leaves every particle with the
/// same bits; so does an adaptive skin, which builds it at other steps.
#[test]
fn when_the_list_is_built_changes_no_particle_bits() {
    let outcome = |skin_fraction: f64, adaptive: bool| {
        let mut scene = DemScene::default();
        scene.particles = 300;
        scene.field.field_v_per_m = 1e6;
        scene.run.skin_fraction = skin_fraction;
        scene.run.adaptive_skin = adaptive;
        let mut sim = Simulation::new(scene).unwrap();
        let cancel = AtomicBool::new(false);
        sim.run(Some(4000), 1000, &cancel, &mut |_| {}, &mut Vec::new())
            .unwrap();
        let bits = |a: &[[f64; 3]]| a.iter().flat_map(|v| v.map(f64::to_bits)).collect::<Vec<u64>>();
        (
            bits(&sim.particles.position),
            bits(&sim.particles.velocity),
            sim.neighbours.builds,
        )
    };
    let (x1, v1, builds1) = outcome(0.1, false);
    let (x4, v4, builds4) = outcome(0.4, false);
    let (xa, va, builds_adaptive) = outcome(0.1, true);
    assert!(builds4 < builds1, "{builds4} builds against {builds1}");
    assert_ne!(builds_adaptive, builds1, "the adaptive skin built at the same steps");
    assert!(x1 == x4 && v1 == v4, "the bits differ");
    assert!(x1 == xa && v1 == va, "the bits differ with the adaptive skin");
}

/// The adaptive skin's rule (`SkinRule`): a list should serve 200 steps,
/// so a sphere moving at a steady speed v, alone in the box, gets twice
/// the distance it covers in 200 steps, 400 v dt, as soon as one list has
/// measured its speed (the first list, built at rest, has the smallest
/// skin). A sphere at rest keeps the smallest skin, and one too fast for
/// the largest skin gets the largest.
#[test]
fn an_adaptive_skin_is_what_a_steady_sphere_covers_in_200_steps() {
    let scene = bare_scene();
    let largest = scene.run.skin_fraction * 2.0 * R;
    let mid = 0.5 * scene.box_side_m();
    let skin_after = |fraction_of_largest: f64| {
        let mut sim = Simulation::from_arrangement(scene.clone(), vec![[mid, 1.0, mid]], vec![R]).unwrap();
        let first = sim.constants.skin_m / largest;
        assert!(
            (first - 0.05).abs() < 1e-12,
            "the first list's skin: {first} of the largest"
        );
        let speed = fraction_of_largest * largest / (400.0 * sim.dt());
        sim.particles.velocity = vec![[speed, 0.0, 0.0]];
        sim.run(Some(2000), 1000, &AtomicBool::new(false), &mut |_| {}, &mut Vec::new())
            .unwrap();
        sim.constants.skin_m / largest
    };
    for (fraction, expected) in [(0.0, 0.05), (0.5, 0.5), (3.0, 1.0)] {
        let skin = skin_after(fraction);
        assert!(
            (skin - expected).abs() < 1e-9,
            "a sphere covering {fraction} of the largest skin in 400 steps: a skin of {skin} of it"
        );
    }
}

#[test]
fn a_collision_between_chunks_reaches_both_spheres_and_its_restitution() {
    // The particle pass skips the pair lines of a chunk that no pair
    // pushed or pulled this step (they are all zeros). Two spheres that
    // meet across the periodic z side sit at the two ends of the cell
    // order (z slab first), with 24 still spectators in the slabs between
    // them, so they land in different chunks: each must still feel the
    // contact, and the pair rebound at the configured restitution 0.5
    // (within 2 %) as a pair alone does.
    let scene = bare_scene();
    let side = scene.box_side_m();
    let gap = 0.05 * R;
    let mut positions = vec![[0.5 * side, 1.0, R + gap], [0.5 * side, 1.0, side - R - gap]];
    for ix in 0..6 {
        for iz in 0..4 {
            positions.push([
                (1.25 + 2.5 * ix as f64) * 2.0 * R,
                1.0,
                (3.0 + 2.5 * iz as f64) * 2.0 * R,
            ]);
        }
    }
    let radii = vec![R; positions.len()];
    let mut sim = Simulation::from_arrangement(scene, positions, radii).unwrap();
    let speed = 0.1;
    sim.particles.velocity[0] = [0.0, 0.0, -0.5 * speed];
    sim.particles.velocity[1] = [0.0, 0.0, 0.5 * speed];
    sim.step().unwrap();
    let rank = &sim.neighbours.rank;
    assert_ne!(
        rank[0] as usize / 16,
        rank[1] as usize / 16,
        "the pair spans two chunks"
    );
    let (mut touched, mut parted) = (false, false);
    for _ in 0..200_000 {
        sim.step().unwrap();
        let (a, b) = (sim.particles.contacts[0], sim.particles.contacts[1]);
        assert_eq!(a, b, "both spheres count the contact");
        touched |= a > 0;
        if touched && a == 0 {
            parted = true;
            break;
        }
    }
    assert!(touched && parted, "they met and parted");
    let v = &sim.particles.velocity;
    let rebound = v[0][2] - v[1][2];
    assert!(
        (rebound / speed - 0.5).abs() < 0.02 * 0.5,
        "restitution {}",
        rebound / speed
    );
    assert!(
        (v[0][2] + v[1][2]).abs() < 1e-9 * speed,
        "momentum is shared: {} and {}",
        v[0][2],
        v[1][2]
    );
}

/// Two spheres closing head on from a gap of 0.16 R, within the list's
/// skin, at a speed that closes it in 200.5 steps. Ballistic before the
/// impact (the field's pull over the run is below 1e-12 of the gap), they
/// touch first at step 201: a run must find the contact then, and end the
/// impact with the bits of stepping one step at a time. (A run that
/// passes over a pair apart until the particles may have moved far enough
/// to touch, as `data/bench/pair-skip.patch` does, meets its tightest case
/// here: head on, each sphere moves at exactly that bound, so a look one
/// step late misses the impact.) With an adaptive skin the first list's is
/// a twentieth of 0.1 d, so the pair is not listed at first: the
/// displacement test must build the list again in time.
#[test]
fn a_pair_apart_is_looked_at_again_in_time_for_its_impact() {
    for adaptive in [false, true] {
        a_pair_apart_is_looked_at_again_in_time(adaptive);
    }
}

fn a_pair_apart_is_looked_at_again_in_time(adaptive: bool) {
    let mut scene = bare_scene();
    scene.material.restitution = 0.5;
    scene.run.adaptive_skin = adaptive;
    let mid = 0.5 * scene.box_side_m();
    let gap = 0.16 * R;
    let positions = vec![[mid - R - 0.5 * gap, 1.0, mid], [mid + R + 0.5 * gap, 1.0, mid]];
    let fresh = || {
        let mut sim = Simulation::from_arrangement(scene.clone(), positions.clone(), vec![R, R]).unwrap();
        assert_eq!(
            gap < sim.constants.skin_m,
            !adaptive,
            "the pair is listed with the fixed skin only"
        );
        let closing = gap / (200.5 * sim.dt());
        sim.particles.velocity = vec![[0.5 * closing, 0.0, 0.0], [-0.5 * closing, 0.0, 0.0]];
        sim
    };
    let run = |steps: u64| {
        let mut sim = fresh();
        let status = sim
            .run(Some(steps), 1000, &AtomicBool::new(false), &mut |_| {}, &mut Vec::new())
            .unwrap();
        assert_eq!(status, RunStatus::StepsDone);
        sim
    };
    assert_eq!(run(200).particles.contacts[0], 0, "apart after 200 steps");
    assert_eq!(run(201).particles.contacts[0], 1, "touching after 201");
    let ran = run(260);
    let mut stepped = fresh();
    for _ in 0..260 {
        stepped.step().unwrap();
    }
    assert_eq!(stepped.particles.contacts[0], 1, "still touching at 260");
    assert_eq!(bits(&ran.particles.position), bits(&stepped.particles.position));
    assert_eq!(bits(&ran.particles.velocity), bits(&stepped.particles.velocity));
}

/// A list ended by a free sphere reaching the plate's reach, not by the
/// displacement test, has no displacement to measure (the test reports it
/// as infinite); no sphere had yet moved half the skin, so the rate taken
/// is that bound: half the skin over the steps served. A fixed skin is the
/// largest whatever the rate.
#[test]
fn a_list_ended_at_the_plate_takes_half_its_skin_as_the_distance_moved() {
    let rule = SkinRule {
        max_m: 1e-6,
        adaptive: true,
    };
    let skin = 2e-7;
    let from_bound = rule.next_skin(skin, f64::INFINITY, 50);
    assert!(
        (from_bound - 2.0 * (0.5 * skin / 50.0) * 200.0).abs() < 1e-20,
        "{from_bound}"
    );
    let measured = rule.next_skin(skin, (2e-8f64).powi(2), 100);
    assert!((measured - 2.0 * 2e-10 * 200.0).abs() < 1e-20, "{measured}");
    let at_rest = rule.next_skin(skin, 0.0, 100);
    assert!((at_rest - 0.05 * 1e-6).abs() < 1e-20, "{at_rest}");
    let fixed = SkinRule {
        adaptive: false,
        ..rule
    };
    assert_eq!(fixed.next_skin(skin, 0.0, 100).to_bits(), 1e-6f64.to_bits());
}
