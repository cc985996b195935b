//! The contact law of [`super::contact_law`] evaluated for [`LANES`] pairs
//! at once, so that its square roots and divisions run in vector registers.
//!
//! Why: the scalar law is one long chain of about ten square roots and six
//! divisions a contact, each waiting for the last (perf on the benchmark
//! bed put most of the pair pass's samples on the compares right after a
//! square root). Eight independent contacts side by side keep the divider
//! busy instead of waiting on it.
//!
//! Every lane performs exactly the IEEE operations of the scalar law, in
//! the same order; its branches become selects between values both
//! computed. The results are therefore the same bits (a test below checks
//! it against the scalar law on random contacts, sliding and sticking).
//! Values in the lanes not selected may be infinite or NaN; they are
//! discarded, never stored.

#[cfg(test)]
use super::ContactForce;
use super::{Constants, Material, PairConstants};

/// Pairs evaluated together: eight doubles fill an AVX-512 register (two
/// AVX2 ones).
pub(super) const LANES: usize = 8;

type Lane = [f64; LANES];

/// The inputs of a batch of contacts, one lane each.
#[derive(Clone, Copy)]
pub(super) struct ContactInputs {
    /// `v_i - v_j` [m/s].
    pub velocity_difference: [Lane; 3],
    /// `R_i w_i + R_j w_j` [m/s] (for the plate, `R w`).
    pub spin: [Lane; 3],
    /// Unit normal from i towards j.
    pub normal: [Lane; 3],
    /// Overlap [m], positive.
    pub overlap: Lane,
    pub reduced_radius: Lane,
    pub reduced_mass: Lane,
    pub stiffness: Lane,
    pub damping: Lane,
    /// The tangential spring before this step [m].
    pub history: [Lane; 3],
}

impl Default for ContactInputs {
    fn default() -> Self {
        // Benign values for unused lanes: a small contact at rest.
        ContactInputs {
            velocity_difference: [[0.0; LANES]; 3],
            spin: [[0.0; LANES]; 3],
            normal: [[1.0; LANES], [0.0; LANES], [0.0; LANES]],
            overlap: [1e-9; LANES],
            reduced_radius: [1e-6; LANES],
            reduced_mass: [1e-12; LANES],
            stiffness: [1.0; LANES],
            damping: [1.0; LANES],
            history: [[0.0; LANES]; 3],
        }
    }
}

/// What a batch gives back, one lane each.
#[derive(Clone, Copy)]
pub(super) struct ContactOutputs {
    /// Normal force, repulsive positive [N].
    pub normal_force: Lane,
    /// Tangential force on i [N].
    pub tangential: [Lane; 3],
    /// The tangential spring after this step [m].
    pub history: [Lane; 3],
}

impl Default for ContactOutputs {
    fn default() -> Self {
        ContactOutputs {
            normal_force: [0.0; LANES],
            tangential: [[0.0; LANES]; 3],
            history: [[0.0; LANES]; 3],
        }
    }
}

/// The scalar law's constants for a batch.
#[derive(Clone, Copy)]
pub(super) struct LawConstants {
    pub dt: f64,
    pub sliding_friction: f64,
    pub tangent_ratio: f64,
    pub effective_shear_modulus_pa: f64,
    pub damping_alpha: f64,
}

impl LawConstants {
    pub(super) fn new(dt: f64, material: &Material, constants: &Constants, tangent_ratio: f64) -> LawConstants {
        LawConstants {
            dt,
            sliding_friction: material.sliding_friction,
            tangent_ratio,
            effective_shear_modulus_pa: constants.effective_shear_modulus_pa,
            damping_alpha: constants.damping_alpha,
        }
    }
}

#[inline(always)]
fn select(condition: bool, a: f64, b: f64) -> f64 {
    if condition { a } else { b }
}

/// [`super::pair_contact`] (and through it [`super::contact_law`]) for every
/// lane. With no sliding friction the scalar law returns before the
/// tangential part; so does this, for the whole batch.
#[inline(never)]
pub(super) fn pair_contacts(input: &ContactInputs, law: &LawConstants, out: &mut ContactOutputs) {
    if law.sliding_friction <= 0.0 {
        for l in 0..LANES {
            out.normal_force[l] = normal_part(input, l).normal_force;
            for k in 0..3 {
                out.tangential[k][l] = 0.0;
                out.history[k][l] = 0.0;
            }
        }
        return;
    }
    let dt = law.dt;
    let mu = law.sliding_friction;
    // The law in three loops over the lanes, so that the two divisions
    // needed only by some contacts (the spring cut back to its limit when
    // sliding, and the force cut back to the Coulomb limit) are left out
    // for a batch in which no lane needs them: the divider is the law's
    // bottleneck. Each lane still performs the scalar law's operations.
    // The later loops compare again instead of keeping each lane's answer
    // in an array of bools: kept, the bed ran about 4 % slower (interleaved,
    // both orders), the masks going through memory.
    let mut slip = [[0.0; LANES]; 3];
    let mut xi = [[0.0; LANES]; 3];
    let mut xi_max = [0.0; LANES];
    let mut length = [0.0; LANES];
    let mut normal_force = [0.0; LANES];
    let mut overlap = [0.0; LANES];
    let mut any_sliding = false;
    for l in 0..LANES {
        let NormalPart {
            n,
            rel,
            closing,
            overlap: overlap_l,
            normal_force: normal_force_l,
        } = normal_part(input, l);
        let slip_l = [
            rel[0] - closing * n[0],
            rel[1] - closing * n[1],
            rel[2] - closing * n[2],
        ];
        let h = [input.history[0][l], input.history[1][l], input.history[2][l]];
        let old_length = (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt();
        let along = h[0] * n[0] + h[1] * n[1] + h[2] * n[2];
        let p = [h[0] - along * n[0], h[1] - along * n[1], h[2] - along * n[2]];
        let projected_length = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        let rescale = old_length / projected_length;
        let rescaled = projected_length > 0.0;
        let p = [
            select(rescaled, p[0] * rescale, p[0]),
            select(rescaled, p[1] * rescale, p[1]),
            select(rescaled, p[2] * rescale, p[2]),
        ];
        let xi_l = [p[0] + slip_l[0] * dt, p[1] + slip_l[1] * dt, p[2] + slip_l[2] * dt];
        let xi_max_l = mu * law.tangent_ratio * overlap_l;
        let length_l = (xi_l[0] * xi_l[0] + xi_l[1] * xi_l[1] + xi_l[2] * xi_l[2]).sqrt();
        any_sliding |= length_l > xi_max_l;
        for k in 0..3 {
            slip[k][l] = slip_l[k];
            xi[k][l] = xi_l[k];
        }
        xi_max[l] = xi_max_l;
        length[l] = length_l;
        normal_force[l] = normal_force_l;
        overlap[l] = overlap_l;
    }
    if any_sliding {
        for l in 0..LANES {
            let sliding = length[l] > xi_max[l];
            let cut = xi_max[l] / length[l];
            for row in xi.iter_mut() {
                row[l] = select(sliding, row[l] * cut, row[l]);
            }
        }
    }
    let mut total = [0.0; LANES];
    let mut limit = [0.0; LANES];
    let mut any_capped = false;
    for l in 0..LANES {
        let xi_l = [xi[0][l], xi[1][l], xi[2][l]];
        let length = length[l].min(xi_max[l]);
        let length = length.max(f64::MIN_POSITIVE);
        let limit_l = mu * normal_force[l].abs();
        let remaining = 1.0 - length / xi_max[l];
        let magnitude = limit_l * (1.0 - remaining * remaining.sqrt());
        let factor = -magnitude / length;
        let shear_stiffness = 8.0 * law.effective_shear_modulus_pa * (input.reduced_radius[l] * overlap[l]).sqrt();
        let dashpot = law.damping_alpha * (2.0 / 3.0 * shear_stiffness * input.reduced_mass[l]).sqrt();
        let t = [
            xi_l[0] * factor - dashpot * slip[0][l],
            xi_l[1] * factor - dashpot * slip[1][l],
            xi_l[2] * factor - dashpot * slip[2][l],
        ];
        let total_l = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
        // No spring at all (xi_max <= 0): no tangential force.
        let spring = xi_max[l] > 0.0;
        any_capped |= spring && total_l > limit_l && total_l > 0.0;
        out.normal_force[l] = normal_force[l];
        for k in 0..3 {
            out.history[k][l] = xi_l[k];
            out.tangential[k][l] = select(spring, t[k], 0.0);
        }
        total[l] = total_l;
        limit[l] = limit_l;
    }
    if any_capped {
        for l in 0..LANES {
            let capped = xi_max[l] > 0.0 && total[l] > limit[l] && total[l] > 0.0;
            let cap = limit[l] / total[l];
            for row in out.tangential.iter_mut() {
                row[l] = select(capped, row[l] * cap, row[l]);
            }
        }
    }
}

/// One lane's contact-point velocity and normal force.
struct NormalPart {
    n: [f64; 3],
    rel: [f64; 3],
    closing: f64,
    overlap: f64,
    normal_force: f64,
}

#[inline(always)]
fn normal_part(input: &ContactInputs, l: usize) -> NormalPart {
    let n = [input.normal[0][l], input.normal[1][l], input.normal[2][l]];
    let s = [input.spin[0][l], input.spin[1][l], input.spin[2][l]];
    let dv = [
        input.velocity_difference[0][l],
        input.velocity_difference[1][l],
        input.velocity_difference[2][l],
    ];
    // pair_contact: the contact point's velocity, (v_i - v_j) + s x n.
    let turn = [
        s[1] * n[2] - s[2] * n[1],
        s[2] * n[0] - s[0] * n[2],
        s[0] * n[1] - s[1] * n[0],
    ];
    let rel = [dv[0] + turn[0], dv[1] + turn[1], dv[2] + turn[2]];
    // contact_law, line by line.
    let overlap = input.overlap[l];
    let root = overlap.sqrt();
    let closing = rel[0] * n[0] + rel[1] * n[1] + rel[2] * n[2];
    let damping = input.damping[l] * root.sqrt();
    NormalPart {
        n,
        rel,
        closing,
        overlap,
        normal_force: input.stiffness[l] * overlap * root + damping * closing,
    }
}

/// The batch's constants for one lane's pair.
#[inline]
pub(super) fn set_pair_constants(input: &mut ContactInputs, lane: usize, pair: &PairConstants) {
    input.reduced_radius[lane] = pair.reduced_radius;
    input.reduced_mass[lane] = pair.reduced_mass;
    input.stiffness[lane] = pair.stiffness;
    input.damping[lane] = pair.damping;
}

/// The scalar law, through the lanes: the force of one contact.
#[cfg(test)]
fn one(input: &ContactInputs, lane: usize, law: &LawConstants) -> (ContactForce, [f64; 3]) {
    let mut out = ContactOutputs::default();
    pair_contacts(input, law, &mut out);
    (
        ContactForce {
            normal: out.normal_force[lane],
            tangential: [
                out.tangential[0][lane],
                out.tangential[1][lane],
                out.tangential[2][lane],
            ],
        },
        [out.history[0][lane], out.history[1][lane], out.history[2][lane]],
    )
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Law constants of a small test contact, with damping `alpha`.
    pub(in crate::dem) fn constants(alpha: f64) -> Constants {
        Constants {
            dt_s: 1e-8,
            effective_modulus_pa: 5.5e6,
            damping_alpha: alpha,
            effective_shear_modulus_pa: 2.2e6,
            vdw_cutoff_m: 0.0,
            skin_m: 1e-6,
            characteristic_speed: 1.0,
            settle_speed: 1e-3,
            max_time_s: 1.0,
            expected_time_s: 1.0,
            side_x_m: 1e-4,
            side_z_m: 1e-4,
            energy_budget_j: 1.0,
            uniform_pair: None,
            uniform_wall: None,
        }
    }

    fn unit(rng: &mut ChaCha8Rng) -> [f64; 3] {
        loop {
            let v: [f64; 3] = [
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            ];
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            if l > 0.1 && l < 1.0 {
                return [v[0] / l, v[1] / l, v[2] / l];
            }
        }
    }

    /// The batched law is an optimisation only: every lane must give the
    /// scalar law's bits, whether the contact sticks, slides, has no
    /// history yet or a history out of its plane, and with friction off.
    #[test]
    fn every_lane_gives_the_bits_of_the_scalar_contact_law() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for &friction in &[0.4, 0.0] {
            let material = Material {
                sliding_friction: friction,
                ..Material::default()
            };
            let constants = constants(0.8);
            let tangent_ratio = 1.17;
            let law = LawConstants::new(constants.dt_s, &material, &constants, tangent_ratio);
            // Batches in which no lane slides (every fifth round: slow,
            // with no or a small history) take the law's path without the
            // sliding cut; the others have sliding lanes. Both are counted.
            let (mut batches_sticking, mut batches_sliding) = (0, 0);
            for round in 0..400 {
                let all_stick = round % 5 == 4;
                let mut input = ContactInputs::default();
                let mut expected = Vec::new();
                let mut any_slides = false;
                for lane in 0..LANES {
                    let (ri, rj) = (rng.random_range(1e-6..1e-5), rng.random_range(1e-6..1e-5));
                    let (mi, mj) = (rng.random_range(1e-14..1e-11), rng.random_range(1e-14..1e-11));
                    let pair = PairConstants::new(
                        ri * rj / (ri + rj),
                        mi * mj / (mi + mj),
                        constants.effective_modulus_pa,
                        constants.damping_alpha,
                    );
                    let normal = unit(&mut rng);
                    let overlap = rng.random_range(1e-10..1e-7);
                    let speed = if all_stick { 1e-6 } else { [1e-6, 1e-3, 1.0][round % 3] };
                    let vi = unit(&mut rng).map(|c| c * speed);
                    let vj = unit(&mut rng).map(|c| c * speed * rng.random_range(0.0..1.0));
                    let wi = unit(&mut rng).map(|c| c * speed / ri);
                    let wj = unit(&mut rng).map(|c| c * speed / rj);
                    // Histories: none, small (sticking), large (sliding), off-plane.
                    let history = match if all_stick { lane % 2 } else { (round + lane) % 4 } {
                        0 => [0.0; 3],
                        1 => unit(&mut rng).map(|c| c * 1e-12),
                        2 => unit(&mut rng).map(|c| c * 1e-6),
                        _ => normal.map(|c| c * 1e-9),
                    };
                    let mut scalar_history = history;
                    let force = super::super::pair_contact(
                        [vi, vj],
                        [wi, wj],
                        [ri, rj],
                        &pair,
                        normal,
                        overlap,
                        &mut scalar_history,
                        constants.dt_s,
                        &material,
                        &constants,
                        tangent_ratio,
                    );
                    // A sliding spring ends at its limit, xi_max.
                    let xi_max = friction * tangent_ratio * overlap;
                    let length = scalar_history.iter().map(|c| c * c).sum::<f64>().sqrt();
                    any_slides |= friction > 0.0 && length >= xi_max * (1.0 - 1e-9);
                    expected.push((force, scalar_history));
                    for k in 0..3 {
                        input.velocity_difference[k][lane] = vi[k] - vj[k];
                        input.spin[k][lane] = ri * wi[k] + rj * wj[k];
                        input.normal[k][lane] = normal[k];
                        input.history[k][lane] = history[k];
                    }
                    input.overlap[lane] = overlap;
                    set_pair_constants(&mut input, lane, &pair);
                }
                for (lane, (force, history)) in expected.iter().enumerate() {
                    let (got, got_history) = one(&input, lane, &law);
                    assert_eq!(got.normal.to_bits(), force.normal.to_bits(), "normal, lane {lane}");
                    for k in 0..3 {
                        assert_eq!(
                            got.tangential[k].to_bits(),
                            force.tangential[k].to_bits(),
                            "tangential {k}, lane {lane}, round {round}, friction {friction}"
                        );
                        assert_eq!(
                            got_history[k].to_bits(),
                            history[k].to_bits(),
                            "history {k}, lane {lane}"
                        );
                    }
                }
                if friction > 0.0 {
                    if any_slides {
                        batches_sliding += 1;
                    } else {
                        batches_sticking += 1;
                    }
                }
            }
            if friction > 0.0 {
                assert!(batches_sticking > 0, "no batch without a sliding lane was tested");
                assert!(batches_sliding > 0, "no batch with a sliding lane was tested");
            }
        }
    }
}
