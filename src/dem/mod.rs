//! Discrete element simulation of dust-cake formation (thesis Chapters 3-4,
//! physics.md section 3). Pure: no I/O; progress goes to a callback and a
//! flag cancels.
//!
//! - Soft spheres, Newton's laws for translation and rotation, velocity
//!   Verlet (half kick, drift, forces, half kick).
//! - Forces ([`forces`]): Hertz normal with Tsuji/LIGGGHTS damping solved
//!   for the restitution, tangential 2.5/2.6 with history, rolling friction
//!   2.23, van der Waals 2.7 with h_min and a cut-off, Coulomb plus image
//!   force with the Pauthenier charge at the local field; the plate y = 0
//!   is a sphere of infinite radius and mass of the same material.
//! - Eq. 2.5 is elastic below the sliding limit; LIGGGHTS's tangential
//!   dashpot is added so resting contacts do not ring (see `contact_law`).
//! - Rolling friction acts as a bounded deceleration of the spin: each half
//!   kick lowers |omega| by at most `dt/2 sum(mu_r R |F_n|) / I` and never
//!   past zero, so the torque cannot flip sign step to step at rest.
//! - Parallel on a team of worker threads ([`team`]) that live for a
//!   segment of steps and meet at spin barriers: each worker computes the
//!   pairs of its own slots (the neighbour list's cell order, so a worker's
//!   slots are one region of the box), then each particle gathers its pairs
//!   in a fixed order (rows as i, the transpose as j, both sorted by particle
//!   number), adds the plate and the field, and takes its half kicks.
//!   No sum depends on who computed what: the same scene and seed give
//!   bit-identical runs on any thread count.

pub mod forces;
pub mod init;
mod lanes;
pub mod neighbours;
pub mod scene;
mod team;

use std::sync::atomic::AtomicBool;

use crate::units::{LENGTH_DISPLAY, Pretty, Si};
use neighbours::{Geometry, NeighbourList, periodic};
pub use scene::{DemScene, DemSceneError, FieldShape, FieldSpec, Material, RollingLoad, RunControl, SizeDistribution};

/// Why a run stopped with an error.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DemError {
    /// The scene is not usable.
    #[error(transparent)]
    Scene(#[from] DemSceneError),
    /// The initial arrangement could not be placed.
    #[error("cannot place {particles} particles without overlap at solid fraction {solid_fraction}: {reason}")]
    Placement {
        /// Particles asked for.
        particles: usize,
        /// Initial solid fraction.
        solid_fraction: f64,
        /// What went wrong.
        reason: String,
    },
    /// The time step cannot resolve a collision.
    #[error(
        "the time step {} resolves a collision in only {steps_per_collision:.1} steps (at least 5 are needed); lower run.time_step_fraction", Si(*.dt_s, "s")
    )]
    TimeStepTooLarge {
        /// The time step.
        dt_s: f64,
        /// Steps per Hertz contact at the fastest expected impact.
        steps_per_collision: f64,
    },
    /// The periodic box is too narrow for the largest particles.
    #[error(
        "the periodic box side {} is less than {}, twice as far as two particles can interact (the largest diameter {} plus the van der Waals and neighbour reach {}), so a pair would meet through more than one image; raise box_side_diameters or narrow the size distribution",
        Pretty(*.side_m, LENGTH_DISPLAY), Pretty(2.0 * (*.largest_m + *.reach_m), LENGTH_DISPLAY),
        Pretty(*.largest_m, LENGTH_DISPLAY), Pretty(*.reach_m, LENGTH_DISPLAY)
    )]
    BoxTooSmall {
        /// The box side [m].
        side_m: f64,
        /// The largest diameter [m].
        largest_m: f64,
        /// The van der Waals cut-off plus the neighbour skin [m].
        reach_m: f64,
    },
    /// The run went unstable (at step 0: the starting arrangement was
    /// unusable, as forces are first taken on it).
    #[error("{}", describe_unstable(*.step, *.particle, .reason))]
    Unstable {
        /// Step number.
        step: u64,
        /// Particle index.
        particle: usize,
        /// What was seen.
        reason: String,
    },
}

/// The periodic box must be at least twice as wide as the farthest two
/// particles can interact (two of the largest, touching, plus the neighbour
/// reach): each pair is then taken once, at its nearest image, and no sphere
/// meets its own image.
fn check_box(side_m: f64, max_radius_m: f64, reach_m: f64) -> Result<(), DemError> {
    if side_m < 2.0 * (2.0 * max_radius_m + reach_m) {
        return Err(DemError::BoxTooSmall {
            side_m,
            largest_m: 2.0 * max_radius_m,
            reach_m,
        });
    }
    Ok(())
}

/// [`DemError::Unstable`] in words. At step 0 nothing has moved yet, so the
/// fault is in the starting positions (an initial file with a particle
/// through the plate or two through each other), not in the run.
fn describe_unstable(step: u64, particle: usize, reason: &str) -> String {
    if step == 0 {
        format!("the starting arrangement cannot be run: at particle {particle} (counting from 0), {reason}")
    } else {
        format!("the run went unstable at step {step}, particle {particle}: {reason}")
    }
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RunStatus {
    /// Every particle in contact and at rest.
    Settled,
    /// The simulated-time cap came first.
    NotSettled,
    /// Cancelled through the flag.
    Cancelled,
    /// A fixed number of steps was asked for and done.
    StepsDone,
}

impl RunStatus {
    /// Kebab-case name.
    pub fn name(self) -> &'static str {
        match self {
            RunStatus::Settled => "settled",
            RunStatus::NotSettled => "not-settled",
            RunStatus::Cancelled => "cancelled",
            RunStatus::StepsDone => "steps-done",
        }
    }
}

/// Progress of a run, for a callback.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Steps done.
    pub steps: u64,
    /// Simulated time [s].
    pub simulated_time_s: f64,
    /// Particles in contact with the packing or the plate.
    pub deposited: usize,
    /// All particles.
    pub particles: usize,
    /// Kinetic energy (translation and rotation) [J].
    pub kinetic_energy_j: f64,
    /// Fastest particle [m/s].
    pub max_speed_m_per_s: f64,
    /// Fraction of the expected simulated time done (a rough ETA basis:
    /// the expected time is the free-fall time of the top particle under
    /// the weakest field in the box, plus the settling hold, and at most the
    /// cap). It says when the cloud should be down, not when the
    /// packing will be still: the validation grid's runs ended at 0.84 to
    /// 1.8 times the expected time with the default settle test (1 %), and
    /// at 1.1 to 4 times, one not at all by 2.7, with 0.1 %; only
    /// `max_time_s` bounds a run.
    pub expected_fraction: f64,
    /// The steps asked for, when the run is of a fixed number of steps.
    pub step_limit: Option<u64>,
    /// Speed the fastest particle must stay below to count as calm [m/s].
    pub settle_speed_m_per_s: f64,
    /// Steps in a row so far with every particle deposited and calm.
    pub calm_steps: u64,
    /// Calm steps in a row that end the run as settled.
    pub settle_steps: u64,
    /// Simulated time at which the run ends as not settled [s].
    pub max_time_s: f64,
}

/// One sample of the run's history.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct HistorySample {
    /// Simulated time [s].
    pub time_s: f64,
    /// Kinetic energy [J].
    pub kinetic_energy_j: f64,
    /// Fastest particle [m/s].
    pub max_speed_m_per_s: f64,
    /// Particles in contact.
    pub deposited: usize,
}

/// A contact of the final packing.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Contact {
    /// Smaller particle index.
    pub i: usize,
    /// Larger particle index.
    pub j: usize,
    /// Overlap [m].
    pub overlap_m: f64,
    /// Normal contact force magnitude [N].
    pub normal_force_n: f64,
    /// Tangential force magnitude [N].
    pub tangential_force_n: f64,
}

/// The particle store: one vector per quantity.
#[derive(Debug, Clone, Default)]
pub struct Particles {
    /// Centre positions [m]; x and z wrapped into the box.
    pub position: Vec<[f64; 3]>,
    /// Velocities [m/s].
    pub velocity: Vec<[f64; 3]>,
    /// Angular velocities [rad/s].
    pub omega: Vec<[f64; 3]>,
    /// Radii [m].
    pub radius: Vec<f64>,
    /// Masses [kg].
    pub mass: Vec<f64>,
    /// 1 / mass.
    pub inverse_mass: Vec<f64>,
    /// 1 / moment of inertia (solid sphere, 2/5 m R^2).
    pub inverse_inertia: Vec<f64>,
    /// Saturation charge per unit field q/E [C m/V].
    pub charge_per_field: Vec<f64>,
    /// Force of the last evaluation [N].
    pub force: Vec<[f64; 3]>,
    /// Torque of the last evaluation [N m].
    pub torque: Vec<[f64; 3]>,
    /// Sum of `mu_r R |F_n|` over contacts [N m].
    pub rolling: Vec<f64>,
    /// Contacts of the last evaluation (with the plate counting one).
    pub contacts: Vec<u32>,
    /// Tangential history of each particle's contact with the plate.
    pub wall_history: Vec<[f64; 3]>,
}

impl Particles {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.position.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }
}

/// Derived constants of a scene.
#[derive(Debug, Clone, Copy)]
pub struct Constants {
    /// Time step [s].
    pub dt_s: f64,
    /// Effective modulus Y* [Pa].
    pub effective_modulus_pa: f64,
    /// Damping constant alpha of the Tsuji form.
    pub damping_alpha: f64,
    /// Effective shear modulus G* = G / (2 (2 - nu)) of two like bodies [Pa].
    pub effective_shear_modulus_pa: f64,
    /// Van der Waals cut-off separation [m].
    pub vdw_cutoff_m: f64,
    /// Verlet skin of the current neighbour list [m].
    pub skin_m: f64,
    /// Characteristic impact speed `sqrt(2 a_E 10 d)` [m/s].
    pub characteristic_speed: f64,
    /// Settling speed [m/s].
    pub settle_speed: f64,
    /// Simulated-time cap [s].
    pub max_time_s: f64,
    /// Expected simulated time: the free fall of the top particle under the
    /// weakest field, plus the settling hold, at most the cap [s].
    pub expected_time_s: f64,
    /// Box sides [m].
    pub side_x_m: f64,
    /// Box side along z [m].
    pub side_z_m: f64,
    /// Energy the field can release, an upper bound on kinetic energy [J].
    pub energy_budget_j: f64,
    /// The pair constants shared by every pair, when all particles are alike.
    pub uniform_pair: Option<PairConstants>,
    /// The constants of every particle against the plate, when all are alike.
    pub uniform_wall: Option<PairConstants>,
}

/// A half kick of translation and rotation; rolling friction (2.23) as a
/// bounded deceleration of the spin that stops at zero.
#[allow(clippy::too_many_arguments)]
#[inline]
fn kick(
    v: &mut [f64; 3],
    w: &mut [f64; 3],
    f: &[f64; 3],
    t: &[f64; 3],
    inverse_mass: f64,
    inverse_inertia: f64,
    rolling: f64,
    half: f64,
) {
    kick_linear(v, f, inverse_mass, half);
    for k in 0..3 {
        w[k] += half * t[k] * inverse_inertia;
    }
    // Computed for every particle and selected, not branched on, so that a
    // loop of kicks vectorises (see `team::particle_pass`); a particle with
    // no rolling resistance keeps its spin exactly.
    let spin = dot(*w, *w).sqrt();
    let slow = half * rolling * inverse_inertia;
    let rolled = if spin <= slow {
        [0.0; 3]
    } else {
        scale(*w, (spin - slow) / spin)
    };
    *w = if rolling > 0.0 { rolled } else { *w };
}

/// The velocity part of [`kick`].
#[inline(always)]
fn kick_linear(v: &mut [f64; 3], f: &[f64; 3], inverse_mass: f64, half: f64) {
    for k in 0..3 {
        v[k] += half * f[k] * inverse_mass;
    }
}

#[cfg(test)]
fn add(a: &mut [f64; 3], b: [f64; 3]) {
    a[0] += b[0];
    a[1] += b[1];
    a[2] += b[2];
}
#[inline]
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
#[inline]
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline]
fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// The van der Waals cut-off gap of a scene [m], 0 without cohesion: where
/// the force has fallen to `vdw_cutoff_fraction` of its value at h_min, or,
/// with `vdw_field_cutoff_fraction` set and when that is further, where Eq.
/// 2.7 for two median spheres has fallen to that fraction of the field force
/// q E on one of them at the scene's field.
pub fn vdw_cutoff_gap(scene: &DemScene) -> f64 {
    let material = &scene.material;
    if material.hamaker_j <= 0.0 {
        return 0.0;
    }
    let contact_rule = forces::vdw_cutoff(material.minimum_separation_m, material.vdw_cutoff_fraction);
    if material.vdw_field_cutoff_fraction <= 0.0 {
        return contact_rule;
    }
    let radius = 0.5 * scene.sizes.median_m();
    let field = scene.field.field_v_per_m;
    let field_force = forces::charge_per_field(radius, material.dielectric_constant) * field * field;
    forces::vdw_gap_for_force(
        material.hamaker_j,
        radius,
        material.vdw_field_cutoff_fraction * field_force,
        contact_rule,
    )
}

/// The local imposed field at (x, z) [V/m] (Table 4.2, Eq. 4.4).
pub fn local_field(spec: &FieldSpec, side_x: f64, side_z: f64, x: f64, z: f64) -> f64 {
    let e_max = spec.field_v_per_m;
    if spec.shape == FieldShape::Uniform {
        return e_max;
    }
    let a = spec.arrangement_k * side_x;
    let b = match spec.shape {
        FieldShape::Circular => a,
        _ => spec.arrangement_k * side_z / spec.aspect_ratio,
    };
    let shape = |dx: f64, dz: f64| -> f64 {
        let fraction = match spec.shape {
            FieldShape::Circular => 1.0 - (dx * dx + dz * dz) / (a * a),
            FieldShape::Rectangular => 1.0 - (dx.abs() / a).max(dz.abs() / b),
            FieldShape::Elliptical => 1.0 - dx * dx / (a * a) - dz * dz / (b * b),
            FieldShape::Uniform => 1.0,
        };
        fraction.max(0.0)
    };
    let centre = shape(x - 0.5 * side_x, z - 0.5 * side_z);
    let corners = if spec.corner_quarters {
        // The nearest corner's field: a quarter of it lies in the box.
        let dx = if x < 0.5 * side_x { x } else { x - side_x };
        let dz = if z < 0.5 * side_z { z } else { z - side_z };
        shape(dx, dz)
    } else {
        0.0
    };
    e_max * centre.max(corners).max(spec.floor_fraction)
}

/// The weakest imposed field over the plate [V/m]: the least of
/// [`local_field`] on a 129 x 129 grid of the box (its edges included).
pub fn weakest_field(spec: &FieldSpec, side_m: f64) -> f64 {
    if spec.shape == FieldShape::Uniform {
        return spec.field_v_per_m;
    }
    const SAMPLES: usize = 129;
    let at = |k: usize| side_m * k as f64 / (SAMPLES - 1) as f64;
    (0..SAMPLES)
        .flat_map(|i| (0..SAMPLES).map(move |k| (i, k)))
        .map(|(i, k)| local_field(spec, side_m, side_m, at(i), at(k)))
        .fold(f64::INFINITY, f64::min)
}

/// A DEM simulation in progress.
pub struct Simulation {
    /// The scene.
    pub scene: DemScene,
    /// Derived constants.
    pub constants: Constants,
    /// The particles.
    pub particles: Particles,
    /// The neighbour list.
    pub neighbours: NeighbourList,
    geometry: Geometry,
    /// Steps taken.
    pub steps: u64,
    /// Simulated time [s].
    pub time_s: f64,
    /// Kinetic energy after the last step [J].
    pub kinetic_energy_j: f64,
    /// Fastest particle after the last step [m/s].
    pub max_speed_m_per_s: f64,
    /// Particles in contact after the last step.
    pub deposited: usize,
    /// Kinetic energy when the run started (given velocities count as a source).
    initial_kinetic_j: f64,
    /// Consecutive steps at rest (run control).
    calm_steps: u64,
    chunks: usize,
    timing: StepTiming,
    /// The common drift since the list was built (see [`team::ReferenceDrift`]).
    reference_drift: team::ReferenceDrift,
    /// The pairs in a worker's rows from which its passes go in tiles (see
    /// `team::Tiles`); tests lower it to check that tiling changes no bit.
    tile_from_pairs: usize,
    /// Groups of particles stepped in tiles so far (see `team::Tiles`).
    tiled_groups: u64,
    /// Whether the workers step their free chunks ahead at every barrier
    /// (see `team::Team::step_ahead_eagerly`); tests set it.
    step_ahead_eagerly: bool,
    /// Free chunks' blocks stepped ahead at the barriers so far.
    blocks_stepped_ahead: u64,
    /// How each list's skin is chosen.
    skin_rule: SkinRule,
    /// The step from whose drift on the current list serves (0 for the
    /// first list, built before the drift of step 1).
    list_from_step: u64,
    /// Each worker's speed in its last segment's particle pass, relative to
    /// the others' (estimated cost a nanosecond), by which the next segment
    /// splits the particles (see `team::run_segment`); empty until measured.
    worker_speeds: Vec<f64>,
    /// Each worker's copies, kept across segments (see [`team::Own::kinematics`]).
    worker_buffers: Vec<team::WorkerBuffers>,
    /// Segments ended to split the particles anew, and after how many
    /// steps without a build (see [`RESPLIT_STEPS`]; tests lower it).
    resplits: u64,
    resplit_steps: u64,
}

/// Steps after which a segment that no list build has ended ends anyway,
/// so that the workers' split follows their speeds (see
/// `team::run_segment`): on the benchmark bed a list can serve for
/// thousands of steps. A segment's start and end cost about 0.2 ms
/// (`segment_setup_s` over the benchmark fall's 590 segments), against
/// 256 steps of 0.2-0.4 ms each on that bed.
const RESPLIT_STEPS: u64 = 256;

/// Segments shorter than this many steps do not measure the workers'
/// speeds: their clock reads and the first pass weigh too much.
const SPEED_FROM_STEPS: u64 = 8;

/// How a neighbour list's skin is chosen ([`RunControl::adaptive_skin`]).
///
/// Why: the skin trades the pairs every step screens against how often the
/// list is built, and the best trade moves by a factor of twenty within one
/// run. On the benchmark bed (N = 3500, at rest, 2 threads) a skin of 0.005 d
/// instead of 0.1 d ran 22-35 % more particle-steps a second in two sweeps
/// (5 builds in 5000 steps instead of 1; 8,024 touching pairs, 13,276
/// listed at 0.1 d and 9,325 at 0.005 d: a pair apart cost about 41 ns a
/// step), while the falling cloud ran as fast from 0.05 d to 0.2 d (381
/// builds in 50,000 steps at 0.1 d) and slowed at 0.02 d (1,869 builds).
/// Records in `data/bench/dem-timing.txt`.
///
/// The rule: a list should serve about [`SkinRule::TARGET_STEPS`] steps, so
/// its skin is twice the distance the fastest particle (less the common
/// drift) covers in that many steps at the rate measured under the last
/// list, between a twentieth of the scene's skin and all of it. A first list,
/// built with the particles at rest, has the smallest. Every input is a count or a
/// position, never a clock, so the skins (and with them the order of the
/// particles' slots, which the kinetic energy's sum follows) are the same
/// on every run of a scene. A rate that rises is caught by the displacement
/// test itself, which builds again as soon as a particle has moved half of
/// whatever skin the list has.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SkinRule {
    /// The largest skin (the scene's) [m].
    pub max_m: f64,
    /// Whether the skin adapts; if not, every list has `max_m`.
    pub adaptive: bool,
}

impl SkinRule {
    /// Steps a list should serve: a build costs the team about as much as
    /// 20 screened pairs a particle (about 1.6 ms at N = 3500 on 2 threads,
    /// 381 builds in the benchmark fall), so at one build in 200 steps the
    /// builds are a few per cent of the steps.
    pub const TARGET_STEPS: f64 = 200.0;
    /// The smallest skin as a fraction of the largest.
    pub const MIN_FRACTION: f64 = 0.05;

    /// The skin [m] for a list whose particles move at most `rate` metres a
    /// step relative to their common drift.
    pub fn skin_for_rate(&self, rate_m_per_step: f64) -> f64 {
        if !self.adaptive {
            return self.max_m;
        }
        let wanted = 2.0 * rate_m_per_step * Self::TARGET_STEPS;
        wanted.clamp(Self::MIN_FRACTION * self.max_m, self.max_m)
    }

    /// The skin of the next list when the current one, of skin `skin_m`,
    /// served `steps` drifts and ended with the largest squared displacement
    /// `moved_sq` (infinite when a free particle reached the plate: then
    /// no particle had yet moved half the skin, an upper bound).
    pub fn next_skin(&self, skin_m: f64, moved_sq: f64, steps: u64) -> f64 {
        let moved = if moved_sq.is_finite() {
            moved_sq.sqrt()
        } else {
            0.5 * skin_m
        };
        self.skin_for_rate(moved / steps.max(1) as f64)
    }
}

/// What a team needs to choose the skin of the list it builds as its
/// segment ends (see [`SkinRule`]).
#[derive(Debug, Clone, Copy)]
pub(crate) struct SkinChoice {
    pub rule: SkinRule,
    /// The current list's skin [m].
    pub skin_m: f64,
    /// The step from whose drift on the current list serves.
    pub list_from_step: u64,
    /// The van der Waals cut-off, the rest of a list's reach [m].
    pub vdw_cutoff_m: f64,
}

impl SkinChoice {
    /// The next list's reach [m] when the segment ends after `steps` steps
    /// (the drift of step `steps + 1` done) with the largest squared
    /// displacement `moved_sq`.
    pub fn next_reach(&self, moved_sq: f64, steps: u64) -> f64 {
        let served = (steps + 1).saturating_sub(self.list_from_step);
        self.vdw_cutoff_m + self.rule.next_skin(self.skin_m, moved_sq, served)
    }
}

/// Where a simulation's wall time went, for speed work and for the run's
/// record (see [`Simulation::timing`]). The passes are summed over the
/// worker threads (worker-seconds); the rest is one thread's.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct StepTiming {
    /// Building the neighbour list (every build, the first included) [s].
    pub neighbour_build_s: f64,
    /// Handing the state to the workers and back around each segment
    /// between builds [s].
    pub segment_setup_s: f64,
    /// The pair pass, summed over the workers [worker-s].
    pub pair_pass_worker_s: f64,
    /// The particle pass (gather, plate, field, kicks, drift) and run
    /// control, summed over the workers [worker-s].
    pub particle_pass_worker_s: f64,
    /// Waiting at the barriers for the slowest worker, summed over the
    /// workers [worker-s]: the cost of an uneven split.
    pub barrier_wait_worker_s: f64,
    /// What the passes worked on, summed over the steps (a segment that
    /// failed and went again counted twice): listed pairs, each screened
    /// every step...
    pub listed_pair_steps: u64,
    /// ...of which touching, each put through the contact law...
    pub touching_pair_steps: u64,
    /// ...and particle-steps taken on the free path (a chunk of particles
    /// that can meet nothing before the next build steps on its own
    /// state, a block of steps at a time)...
    pub free_particle_steps: u64,
    /// ...or in a chunk that gathered pair forces. The rest of the
    /// particle-steps gathered nothing (every pair of their chunk apart).
    pub gathered_particle_steps: u64,
}

impl StepTiming {
    /// The time spent since `earlier` was taken from the same simulation.
    pub fn since(&self, earlier: &StepTiming) -> StepTiming {
        StepTiming {
            neighbour_build_s: self.neighbour_build_s - earlier.neighbour_build_s,
            segment_setup_s: self.segment_setup_s - earlier.segment_setup_s,
            pair_pass_worker_s: self.pair_pass_worker_s - earlier.pair_pass_worker_s,
            particle_pass_worker_s: self.particle_pass_worker_s - earlier.particle_pass_worker_s,
            barrier_wait_worker_s: self.barrier_wait_worker_s - earlier.barrier_wait_worker_s,
            listed_pair_steps: self.listed_pair_steps - earlier.listed_pair_steps,
            touching_pair_steps: self.touching_pair_steps - earlier.touching_pair_steps,
            free_particle_steps: self.free_particle_steps - earlier.free_particle_steps,
            gathered_particle_steps: self.gathered_particle_steps - earlier.gathered_particle_steps,
        }
    }
}

impl Simulation {
    /// Places the particles and prepares the run. Forces are evaluated
    /// once so the first half kick has them.
    pub fn new(scene: DemScene) -> Result<Simulation, DemError> {
        scene.validate()?;
        // The largest sphere the distribution can draw, before placing any.
        let reach = vdw_cutoff_gap(&scene) + scene.run.skin_fraction * scene.sizes.median_m();
        check_box(scene.box_side_m(), 0.5 * scene.sizes.bounds_m().1, reach)?;
        let (positions, radii) = init::arrange(&scene)?;
        Simulation::from_arrangement(scene, positions, radii)
    }

    /// A simulation of particles at given positions (at rest), for tests
    /// and imported arrangements.
    pub fn from_arrangement(
        scene: DemScene,
        positions: Vec<[f64; 3]>,
        radii: Vec<f64>,
    ) -> Result<Simulation, DemError> {
        scene.validate()?;
        let material = scene.material;
        let n = positions.len();
        let side = scene.box_side_m();
        let min_radius = radii.iter().copied().fold(f64::INFINITY, f64::min);
        let max_radius = radii.iter().copied().fold(0.0, f64::max);
        let dt_s = scene.run.time_step_fraction
            * forces::rayleigh_time(
                min_radius,
                material.density_kg_per_m3,
                material.youngs_modulus_pa,
                material.poisson_ratio,
            );
        let effective_modulus_pa = forces::effective_modulus(material.youngs_modulus_pa, material.poisson_ratio);
        let vdw_cutoff_m = vdw_cutoff_gap(&scene);
        let median = scene.sizes.median_m();
        let skin_rule = SkinRule {
            max_m: scene.run.skin_fraction * median,
            adaptive: scene.run.adaptive_skin,
        };
        check_box(side, max_radius, vdw_cutoff_m + skin_rule.max_m)?;
        // The particles start at rest.
        let skin_m = skin_rule.skin_for_rate(0.0);
        let mut particles = Particles::default();
        for (&p, &r) in positions.iter().zip(&radii) {
            let mass = material.density_kg_per_m3 * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
            particles
                .position
                .push([p[0].rem_euclid(side), p[1], p[2].rem_euclid(side)]);
            particles.velocity.push([0.0; 3]);
            particles.omega.push([0.0; 3]);
            particles.radius.push(r);
            particles.mass.push(mass);
            particles.inverse_mass.push(1.0 / mass);
            particles.inverse_inertia.push(1.0 / (0.4 * mass * r * r));
            particles
                .charge_per_field
                .push(forces::charge_per_field(r, material.dielectric_constant));
        }
        particles.force = vec![[0.0; 3]; n];
        particles.torque = vec![[0.0; 3]; n];
        particles.rolling = vec![0.0; n];
        particles.contacts = vec![0; n];
        particles.wall_history = vec![[0.0; 3]; n];

        // Characteristic speeds and times from the clean field on the median particle.
        let r_med = 0.5 * median;
        let mass_med = material.density_kg_per_m3 * 4.0 / 3.0 * std::f64::consts::PI * r_med.powi(3);
        let e = scene.field.field_v_per_m;
        let acceleration = forces::charge_per_field(r_med, material.dielectric_constant) * e * e / mass_med;
        let characteristic_speed = (2.0 * acceleration * 10.0 * median).sqrt();
        let top = positions.iter().map(|p| p[1]).fold(0.0, f64::max);
        let fall_time = (2.0 * top.max(median) / acceleration).sqrt();
        // The cloud is down when its slowest particles are: the acceleration
        // q E^2 / m goes as E^2 / R, so under the weakest field the fall
        // takes E_max / E_min times as long (20 under the default 5 % floor
        // of a non-uniform field), and for the largest sphere sqrt(R_max /
        // R_median) times (1.8 at the 3-sigma end of a GSD of 1.5). Where
        // some field is zero, nothing but the cap ends the run.
        let weakest = weakest_field(&scene.field, side);
        let largest = particles.radius.iter().copied().fold(r_med, f64::max);
        let slowest_fall = if weakest > 0.0 {
            fall_time * e / weakest * (largest / r_med).sqrt()
        } else {
            f64::INFINITY
        };
        let expected_time_s =
            (slowest_fall + scene.run.settle_steps as f64 * dt_s).min(scene.run.max_time_factor * fall_time);
        // The fastest impact: free fall from the top (physics.md: about
        // 2.5e-6 E m/s after 100 d). Five steps per Hertz contact is the least
        // that resolves it; the thesis's 1e6 V/m at 0.2 t_R gives about ten.
        let impact_speed = (2.0 * acceleration * top.max(median)).sqrt();
        let collision = forces::hertz_duration(
            0.5 * mass_med,
            0.5 * r_med,
            effective_modulus_pa,
            impact_speed.max(1e-12),
        );
        if collision / dt_s < 5.0 {
            return Err(DemError::TimeStepTooLarge {
                dt_s,
                steps_per_collision: collision / dt_s,
            });
        }
        // Energy budget: the field's work from each particle's height, the
        // image force's well, and every possible van der Waals bond.
        let mut energy_budget_j = 0.0;
        for i in 0..n {
            let q = particles.charge_per_field[i] * e;
            energy_budget_j +=
                q * e * positions[i][1] + q * q / (16.0 * std::f64::consts::PI * forces::EPSILON_0 * radii[i]);
            if material.hamaker_j > 0.0 {
                energy_budget_j += 12.0 * material.hamaker_j * radii[i] / (6.0 * material.minimum_separation_m);
            }
        }
        let damping_alpha = forces::damping_for_restitution(material.restitution);
        let alike = particles.radius.windows(2).all(|w| w[0].to_bits() == w[1].to_bits());
        let (uniform_pair, uniform_wall) = match (alike, particles.radius.first(), particles.mass.first()) {
            (true, Some(&r), Some(&m)) => (
                Some(PairConstants::new(
                    r * r / (r + r),
                    m * m / (m + m),
                    effective_modulus_pa,
                    damping_alpha,
                )),
                Some(PairConstants::new(r, m, effective_modulus_pa, damping_alpha)),
            ),
            _ => (None, None),
        };
        let constants = Constants {
            dt_s,
            effective_modulus_pa,
            damping_alpha,
            effective_shear_modulus_pa: material.youngs_modulus_pa
                / (2.0 * (1.0 + material.poisson_ratio))
                / (2.0 * (2.0 - material.poisson_ratio)),
            vdw_cutoff_m,
            skin_m,
            characteristic_speed,
            settle_speed: scene.run.settle_speed_fraction * characteristic_speed,
            max_time_s: scene.run.max_time_factor * fall_time,
            expected_time_s,
            side_x_m: side,
            side_z_m: side,
            energy_budget_j: energy_budget_j.max(f64::MIN_POSITIVE),
            uniform_pair,
            uniform_wall,
        };
        let geometry = Geometry {
            side_x: side,
            side_z: side,
            reach: vdw_cutoff_m + skin_m,
            max_radius,
        };
        let chunks = rayon::current_num_threads().max(1);
        let mut simulation = Simulation {
            scene,
            constants,
            particles,
            neighbours: NeighbourList::default(),
            geometry,
            steps: 0,
            time_s: 0.0,
            kinetic_energy_j: 0.0,
            max_speed_m_per_s: 0.0,
            deposited: 0,
            initial_kinetic_j: 0.0,
            calm_steps: 0,
            chunks,
            timing: StepTiming::default(),
            reference_drift: team::ReferenceDrift::default(),
            tile_from_pairs: team::TILE_FROM_PAIRS,
            tiled_groups: 0,
            step_ahead_eagerly: false,
            blocks_stepped_ahead: 0,
            skin_rule,
            list_from_step: 0,
            worker_speeds: Vec::new(),
            worker_buffers: Vec::new(),
            resplits: 0,
            resplit_steps: RESPLIT_STEPS,
        };
        let build = std::time::Instant::now();
        simulation.neighbours.rebuild(
            &simulation.particles.position,
            &simulation.particles.radius,
            &geometry,
            chunks,
        );
        simulation.timing.neighbour_build_s += build.elapsed().as_secs_f64();
        simulation.reference_drift = team::ReferenceDrift::of(0, &simulation.particles.velocity);
        simulation.advance(team::Goal::Initial, None)?;
        Ok(simulation)
    }

    /// Where the wall time of every step so far went (and the first
    /// neighbour list's build).
    pub fn timing(&self) -> StepTiming {
        self.timing
    }

    /// The time step [s].
    pub fn dt(&self) -> f64 {
        self.constants.dt_s
    }

    /// One velocity-Verlet step: half kick and drift, the neighbour list if
    /// a particle has moved half the skin (less the drift they share, see
    /// [`team::ReferenceDrift`]), forces, half kick.
    pub fn step(&mut self) -> Result<(), DemError> {
        self.advance(team::Goal::OneStep, None).map(|_| ())
    }

    /// The worker threads a step runs on: the pool's, but no more than one
    /// per 256 particles, as a team for a few hundred costs more in barriers
    /// than it saves.
    pub fn workers(&self) -> usize {
        self.team_size()
    }

    /// Worker threads for this many particles: a team for a few hundred
    /// particles costs more in barriers than it saves.
    fn team_size(&self) -> usize {
        self.chunks.min(self.particles.len() / 256).max(1)
    }

    /// Steps towards `goal` in segments between neighbour-list rebuilds
    /// (each segment on one team of workers, see [`team`]).
    fn advance(
        &mut self,
        goal: team::Goal,
        mut reporter: Option<team::Reporter<'_>>,
    ) -> Result<Option<RunStatus>, DemError> {
        let initial = matches!(goal, team::Goal::Initial);
        if self.steps == 0 && !initial {
            self.initial_kinetic_j = self.kinetic_energy_j_now();
        }
        let mut start = if initial {
            team::Start::Forces
        } else {
            team::Start::Drift
        };
        let mut clock = team::Clock {
            steps: self.steps,
            time_s: self.time_s,
            calm_steps: self.calm_steps,
            kinetic_energy_j: self.kinetic_energy_j,
            max_speed_m_per_s: self.max_speed_m_per_s,
            deposited: self.deposited,
        };
        // A segment's passes keep their full-step state only when they may
        // end the run (see `team::Team::keep_every_pass`); one that fails
        // goes again from its start, keeping every pass, so that the
        // failed state handed back is the one of the step that failed.
        let mut keep_every_pass = false;
        loop {
            let setup = std::time::Instant::now();
            let history_before = reporter.as_ref().map(|r| r.history.len());
            let threads = self.team_size();
            let n = self.particles.len();
            let order = &self.neighbours.order;
            let p = &mut self.particles;
            let kinematics = team::Kinematics::new(order, &p.position, &p.velocity, &p.omega);
            let records = team::PairRecords::new(&self.neighbours.history);
            let mut slotted = Slotted::gather(order, p);
            let mut owns = Vec::with_capacity(threads);
            // A team whose workers step in tiles (see `team::Tiles`) keeps the
            // even split of the estimated cost: there most of a worker's
            // particles step inside its pair pass, and on the benchmark bed at
            // N = 28000 the split by speed gave 0.976 (18 ABBA pairs of 1500
            // steps, 6 above 1; thirty-third session).
            let listed_pairs = self.neighbours.offsets.last().copied().unwrap_or(0);
            let split_by_speed = threads > 1 && listed_pairs / threads < self.tile_from_pairs;
            let weights = if split_by_speed && self.worker_speeds.len() == threads {
                self.worker_speeds.clone()
            } else {
                vec![1.0; threads]
            };
            let ranges = team::particle_ranges(&self.neighbours, n, &weights);
            // The workers' copies of the kinematics and pair lines, kept from
            // segment to segment: allocated afresh each time (a fall has
            // hundreds of segments), their pages were faulted in again on
            // both threads at once (thirty-sixth session).
            let mut buffers = std::mem::take(&mut self.worker_buffers);
            buffers.resize_with(threads, Default::default);
            {
                let (mut force, mut torque) = (&mut slotted.force[..], &mut slotted.torque[..]);
                let (mut rolling, mut contacts) = (&mut slotted.rolling[..], &mut slotted.contacts[..]);
                let mut wall_history = &mut slotted.wall_history[..];
                for (range, buffer) in ranges.iter().cloned().zip(buffers.iter_mut()) {
                    let len = range.len();
                    let (f, f_rest) = force.split_at_mut(len);
                    let (t, t_rest) = torque.split_at_mut(len);
                    let (r, r_rest) = rolling.split_at_mut(len);
                    let (c, c_rest) = contacts.split_at_mut(len);
                    let (w, w_rest) = wall_history.split_at_mut(len);
                    owns.push(team::Own {
                        range,
                        force: f,
                        torque: t,
                        rolling: r,
                        contacts: c,
                        wall_history: w,
                        kinematics: &mut buffer.kinematics,
                        lines: &mut buffer.lines,
                    });
                    (force, torque, rolling, contacts, wall_history) = (f_rest, t_rest, r_rest, c_rest, w_rest);
                }
            }
            let shared = team::Team {
                kinematics: &kinematics,
                pairs: &records,
                list: &self.neighbours,
                radius: &slotted.radius,
                mass: &slotted.mass,
                inverse_mass: &slotted.inverse_mass,
                inverse_inertia: &slotted.inverse_inertia,
                charge_per_field: &slotted.charge_per_field,
                material: self.scene.material,
                constants: self.constants,
                field: self.scene.field,
                settle_steps: self.scene.run.settle_steps,
                max_overlap_fraction: self.scene.run.max_overlap_fraction,
                kinetic_budget_j: 2.0 * (self.constants.energy_budget_j + self.initial_kinetic_j),
                list_stale: self.neighbours.reference.len() != n,
                drift: self.reference_drift,
                threads,
                keep_every_pass,
                tile_from_pairs: self.tile_from_pairs,
                step_ahead_eagerly: self.step_ahead_eagerly,
                resplit_at_step: if split_by_speed {
                    clock.steps.saturating_add(self.resplit_steps)
                } else {
                    u64::MAX
                },
            };
            self.timing.segment_setup_s += setup.elapsed().as_secs_f64();
            let skin = SkinChoice {
                rule: self.skin_rule,
                skin_m: self.constants.skin_m,
                list_from_step: self.list_from_step,
                vdw_cutoff_m: self.constants.vdw_cutoff_m,
            };
            let prebuild = team::Prebuild::new(self.geometry, skin, threads);
            let steps_before = clock.steps;
            let (end, after, times, particle_ns) = team::run_segment(
                shared,
                owns,
                start,
                goal,
                clock,
                reporter.as_mut().map(|r| team::Reporter {
                    cancel: r.cancel,
                    progress: &mut *r.progress,
                    history: &mut *r.history,
                }),
                Some(&prebuild),
            );
            self.worker_buffers = buffers;
            let handback = std::time::Instant::now();
            self.timing.pair_pass_worker_s += times.pair_ns as f64 * 1e-9;
            self.timing.particle_pass_worker_s += times.particle_ns as f64 * 1e-9;
            self.timing.barrier_wait_worker_s += times.wait_ns as f64 * 1e-9;
            self.timing.neighbour_build_s += times.build_ns as f64 * 1e-9;
            self.timing.listed_pair_steps += times.listed_pair_steps;
            self.timing.touching_pair_steps += times.touching_pair_steps;
            self.timing.free_particle_steps += times.free_particle_steps;
            self.timing.gathered_particle_steps += times.gathered_particle_steps;
            self.tiled_groups += times.tiled_groups;
            self.blocks_stepped_ahead += times.blocks_stepped_ahead;
            if split_by_speed && after.steps >= steps_before + SPEED_FROM_STEPS && particle_ns.len() == threads {
                self.worker_speeds = measured_speeds(&self.neighbours, &ranges, &particle_ns, &self.worker_speeds);
            }
            if end.failed() && !keep_every_pass {
                // Nothing of the segment is handed back yet: the particles,
                // the list's histories and the clock are still its start's.
                keep_every_pass = true;
                if let (Some(r), Some(len)) = (reporter.as_mut(), history_before) {
                    r.history.truncate(len);
                }
                continue;
            }
            keep_every_pass = false;
            clock = after;
            let order = &self.neighbours.order;
            kinematics.store_into(order, &mut p.position, &mut p.velocity, &mut p.omega);
            slotted.scatter(order, p);
            records.store_history_into(&mut self.neighbours.history);
            self.steps = clock.steps;
            self.time_s = clock.time_s;
            self.calm_steps = clock.calm_steps;
            self.kinetic_energy_j = clock.kinetic_energy_j;
            self.max_speed_m_per_s = clock.max_speed_m_per_s;
            self.deposited = clock.deposited;
            self.timing.segment_setup_s += handback.elapsed().as_secs_f64();
            match end {
                team::End::Rebuild { moved_sq } => {
                    let build = std::time::Instant::now();
                    match prebuild.take() {
                        Some((plan, rows)) => self.neighbours.finish(plan, rows),
                        None => {
                            // The team built nothing (a list that did not know
                            // every particle): the same choice of skin here.
                            self.geometry.reach = skin.next_reach(moved_sq, self.steps);
                            self.neighbours.rebuild(
                                &self.particles.position,
                                &self.particles.radius,
                                &self.geometry,
                                self.chunks,
                            )
                        }
                    }
                    self.geometry.reach = self.neighbours.reach;
                    self.constants.skin_m = self.neighbours.reach - self.constants.vdw_cutoff_m;
                    // Its reference positions are those after the drift of
                    // step `steps + 1`.
                    self.list_from_step = self.steps + 1;
                    self.timing.neighbour_build_s += build.elapsed().as_secs_f64();
                    // A segment ends for a build after the drift of the
                    // step after the last it counted.
                    self.reference_drift = team::ReferenceDrift::of(self.steps + 1, &self.particles.velocity);
                    start = team::Start::Forces;
                }
                team::End::Resplit => {
                    self.resplits += 1;
                    start = team::Start::Forces;
                }
                team::End::Done(status) => return Ok(status),
                team::End::Failed(error) => return Err(error),
                team::End::EnergyBudget {
                    step,
                    kinetic_j,
                    budget_j,
                } => {
                    let p = &self.particles;
                    let particle = (0..p.len())
                        .max_by(|&a, &b| {
                            dot(p.velocity[a], p.velocity[a]).total_cmp(&dot(p.velocity[b], p.velocity[b]))
                        })
                        .unwrap_or(0);
                    return Err(DemError::Unstable {
                        step,
                        particle,
                        reason: format!(
                            "kinetic energy {} exceeds twice all the energy the field, cohesion and the initial motion can supply ({}); the fastest particle is named",
                            Si(kinetic_j, "J"),
                            Si(budget_j, "J")
                        ),
                    });
                }
            }
        }
    }
    /// Runs until settled, the time cap, the step count, or cancellation.
    /// `progress` is called every `report_every` steps.
    pub fn run(
        &mut self,
        fixed_steps: Option<u64>,
        report_every: u64,
        cancel: &AtomicBool,
        progress: &mut dyn FnMut(&Progress),
        history: &mut Vec<HistorySample>,
    ) -> Result<RunStatus, DemError> {
        self.calm_steps = 0;
        let goal = team::Goal::Run {
            fixed_steps,
            report_every: report_every.max(1),
        };
        let reporter = team::Reporter {
            cancel,
            progress,
            history,
        };
        let status = self.advance(goal, Some(reporter))?;
        Ok(status.unwrap_or(RunStatus::StepsDone))
    }

    /// The current progress.
    pub fn progress(&self) -> Progress {
        Progress {
            steps: self.steps,
            simulated_time_s: self.time_s,
            deposited: self.deposited,
            particles: self.particles.len(),
            kinetic_energy_j: self.kinetic_energy_j,
            max_speed_m_per_s: self.max_speed_m_per_s,
            expected_fraction: (self.time_s / self.constants.expected_time_s).min(1.0),
            step_limit: None,
            settle_speed_m_per_s: self.constants.settle_speed,
            calm_steps: self.calm_steps,
            settle_steps: self.scene.run.settle_steps,
            max_time_s: self.constants.max_time_s,
        }
    }

    /// The contacts of the current state (pairs only; plate contacts are
    /// counted in `particles.contacts`).
    pub fn contacts(&self) -> Vec<Contact> {
        let p = &self.particles;
        let list = &self.neighbours;
        let k = self.constants;
        let material = self.scene.material;
        let mut out = Vec::new();
        // Rows by particle number, partners ascending: contacts in (i, j) order.
        for (i, &a) in list.rank.iter().enumerate() {
            let a = a as usize;
            for pair in list.offsets[a]..list.offsets[a + 1] {
                let j = list.order[list.partners[pair] as usize] as usize;
                let d = [
                    periodic(p.position[j][0] - p.position[i][0], k.side_x_m),
                    p.position[j][1] - p.position[i][1],
                    periodic(p.position[j][2] - p.position[i][2], k.side_z_m),
                ];
                let distance = dot(d, d).sqrt();
                let overlap = p.radius[i] + p.radius[j] - distance;
                if overlap <= 0.0 {
                    continue;
                }
                let reduced_radius = p.radius[i] * p.radius[j] / (p.radius[i] + p.radius[j]);
                let elastic =
                    forces::hertz_stiffness(k.effective_modulus_pa, reduced_radius) * overlap * overlap.sqrt();
                let h = list.history[pair];
                let xi_max = material.sliding_friction * (2.0 - material.poisson_ratio)
                    / (2.0 * (1.0 - material.poisson_ratio))
                    * overlap;
                let tangential = if xi_max > 0.0 {
                    let x = (dot(h, h).sqrt() / xi_max).min(1.0);
                    material.sliding_friction * elastic * (1.0 - (1.0 - x).powf(1.5))
                } else {
                    0.0
                };
                out.push(Contact {
                    i,
                    j,
                    overlap_m: overlap,
                    normal_force_n: elastic,
                    tangential_force_n: tangential,
                });
            }
        }
        out
    }

    /// Total mechanical energy of a conservative run (no damping, no
    /// friction, no cohesion): kinetic, Hertz elastic, and the field's
    /// potential `q E y - q^2 / (16 pi eps0 y)` (uniform field) [J].
    pub fn conservative_energy(&self) -> f64 {
        let p = &self.particles;
        let k = self.constants;
        let e = self.scene.field.field_v_per_m;
        let mut energy = self.kinetic_energy_j_now();
        for i in 0..p.len() {
            let q = p.charge_per_field[i] * e;
            let y = p.position[i][1];
            energy += q * e * y;
            if self.scene.field.image_force {
                energy -= q * q / (16.0 * std::f64::consts::PI * forces::EPSILON_0 * y.max(0.5 * p.radius[i]));
            }
            let wall_overlap = p.radius[i] - y;
            if wall_overlap > 0.0 {
                energy += 0.4 * forces::hertz_stiffness(k.effective_modulus_pa, p.radius[i]) * wall_overlap.powf(2.5);
            }
        }
        for c in self.contacts() {
            let reduced = p.radius[c.i] * p.radius[c.j] / (p.radius[c.i] + p.radius[c.j]);
            energy += 0.4 * forces::hertz_stiffness(k.effective_modulus_pa, reduced) * c.overlap_m.powf(2.5);
        }
        energy
    }

    fn kinetic_energy_j_now(&self) -> f64 {
        let p = &self.particles;
        (0..p.len())
            .map(|i| {
                0.5 * p.mass[i] * dot(p.velocity[i], p.velocity[i])
                    + 0.5 * dot(p.omega[i], p.omega[i]) / p.inverse_inertia[i]
            })
            .sum()
    }
}

/// What a contact law needs of a pair of bodies that does not change while
/// they touch. A monodisperse scene has one set for every pair and one for
/// every particle on the plate ([`Constants::uniform_pair`]), which saves
/// two square roots and two divisions a contact; computed either way, the
/// values are the same bits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairConstants {
    /// `R_i R_j / (R_i + R_j)` (the radius, against the plate) [m].
    pub reduced_radius: f64,
    /// `m_i m_j / (m_i + m_j)` (the mass, against the plate) [kg].
    pub reduced_mass: f64,
    /// Hertz stiffness `K` [N/m^(3/2)].
    pub stiffness: f64,
    /// `alpha sqrt(m* K)`, the damping prefactor [kg/(s m^(1/4))].
    pub damping: f64,
}

impl PairConstants {
    /// The set for a pair of reduced radius and mass.
    pub fn new(reduced_radius: f64, reduced_mass: f64, effective_modulus_pa: f64, damping_alpha: f64) -> PairConstants {
        let stiffness = forces::hertz_stiffness(effective_modulus_pa, reduced_radius);
        PairConstants {
            reduced_radius,
            reduced_mass,
            stiffness,
            damping: damping_alpha * (reduced_mass * stiffness).sqrt(),
        }
    }

    /// Two particles.
    #[inline]
    pub fn of_pair(ri: f64, rj: f64, mi: f64, mj: f64, constants: &Constants) -> PairConstants {
        constants.uniform_pair.unwrap_or_else(|| {
            PairConstants::new(
                ri * rj / (ri + rj),
                mi * mj / (mi + mj),
                constants.effective_modulus_pa,
                constants.damping_alpha,
            )
        })
    }

    /// A particle and the plate.
    #[inline]
    pub fn of_wall(r: f64, m: f64, constants: &Constants) -> PairConstants {
        constants
            .uniform_wall
            .unwrap_or_else(|| PairConstants::new(r, m, constants.effective_modulus_pa, constants.damping_alpha))
    }
}

/// The per-particle arrays in the neighbour list's slot order, for one
/// segment of steps: the properties read by every worker and the state
/// each worker owns for its slots.
struct Slotted {
    radius: Vec<f64>,
    mass: Vec<f64>,
    inverse_mass: Vec<f64>,
    inverse_inertia: Vec<f64>,
    charge_per_field: Vec<f64>,
    force: Vec<[f64; 3]>,
    torque: Vec<[f64; 3]>,
    rolling: Vec<f64>,
    contacts: Vec<u32>,
    wall_history: Vec<[f64; 3]>,
}

impl Slotted {
    fn gather(order: &[u32], p: &Particles) -> Slotted {
        fn pick<T: Copy>(order: &[u32], values: &[T]) -> Vec<T> {
            order.iter().map(|&i| values[i as usize]).collect()
        }
        Slotted {
            radius: pick(order, &p.radius),
            mass: pick(order, &p.mass),
            inverse_mass: pick(order, &p.inverse_mass),
            inverse_inertia: pick(order, &p.inverse_inertia),
            charge_per_field: pick(order, &p.charge_per_field),
            force: pick(order, &p.force),
            torque: pick(order, &p.torque),
            rolling: pick(order, &p.rolling),
            contacts: pick(order, &p.contacts),
            wall_history: pick(order, &p.wall_history),
        }
    }

    /// Writes the per-slot state back by particle number.
    fn scatter(&self, order: &[u32], p: &mut Particles) {
        for (a, &i) in order.iter().enumerate() {
            let i = i as usize;
            p.force[i] = self.force[a];
            p.torque[i] = self.torque[a];
            p.rolling[i] = self.rolling[a];
            p.contacts[i] = self.contacts[a];
            p.wall_history[i] = self.wall_history[a];
        }
    }
}

/// The normal force (repulsive positive) and the tangential force on i.
#[cfg(test)]
struct ContactForce {
    normal: f64,
    tangential: [f64; 3],
}

/// The workers' speeds in a segment's two passes, each its range's
/// estimated cost over its time, relative to their mean, and averaged with
/// the last segment's (`previous`, when there is one for as many workers)
/// so that one noisy segment moves the split only halfway. A worker with
/// no particles or no time keeps the previous speeds (or none).
fn measured_speeds(
    list: &NeighbourList,
    ranges: &[std::ops::Range<usize>],
    particle_ns: &[u64],
    previous: &[f64],
) -> Vec<f64> {
    let speeds: Vec<f64> = ranges
        .iter()
        .zip(particle_ns)
        .map(|(range, &ns)| team::range_cost(list, range.clone()) as f64 / ns as f64)
        .collect();
    if speeds.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return previous.to_vec();
    }
    let mean = speeds.iter().sum::<f64>() / speeds.len() as f64;
    let relative = speeds.iter().map(|s| s / mean);
    if previous.len() == speeds.len() {
        relative
            .zip(previous)
            .map(|(now, before)| 0.5 * (now + before))
            .collect()
    } else {
        relative.collect()
    }
}

/// The contact law of one contact, scalar: the reference the batched law
/// of [`lanes`] is tested against (the runs use only the batches).
#[cfg(test)]
#[allow(clippy::too_many_arguments)]
fn contact_law(
    relative_velocity: [f64; 3],
    normal: [f64; 3],
    overlap: f64,
    pair: &PairConstants,
    history: &mut [f64; 3],
    dt: f64,
    material: &Material,
    constants: &Constants,
    tangent_ratio: f64,
) -> ContactForce {
    // relative_velocity: i's contact point relative to the other body's.
    let (reduced_radius, reduced_mass, stiffness) = (pair.reduced_radius, pair.reduced_mass, pair.stiffness);
    let root = overlap.sqrt();
    // Approach speed along the normal (from i towards the other): positive when closing.
    let closing = dot(relative_velocity, normal);
    let damping = pair.damping * root.sqrt();
    // Not clamped at zero, as in LIGGGHTS (see forces): magnitudes use |F_n|.
    let normal_force = stiffness * overlap * root + damping * closing;
    // Tangential (2.5, 2.6): the history is kept in the current tangent plane
    // with its length, then advanced by the tangential slip of this step.
    let slip = {
        let along = dot(relative_velocity, normal);
        [
            relative_velocity[0] - along * normal[0],
            relative_velocity[1] - along * normal[1],
            relative_velocity[2] - along * normal[2],
        ]
    };
    if material.sliding_friction <= 0.0 {
        *history = [0.0; 3];
        return ContactForce {
            normal: normal_force,
            tangential: [0.0; 3],
        };
    }
    let old_length = dot(*history, *history).sqrt();
    let along = dot(*history, normal);
    let mut projected = [
        history[0] - along * normal[0],
        history[1] - along * normal[1],
        history[2] - along * normal[2],
    ];
    let projected_length = dot(projected, projected).sqrt();
    if projected_length > 0.0 {
        projected = scale(projected, old_length / projected_length);
    }
    let mut xi = [
        projected[0] + slip[0] * dt,
        projected[1] + slip[1] * dt,
        projected[2] + slip[2] * dt,
    ];
    let xi_max = material.sliding_friction * tangent_ratio * overlap;
    let length = dot(xi, xi).sqrt();
    if length > xi_max {
        // Gross sliding: the spring stays at its limit.
        xi = scale(xi, xi_max / length);
    }
    *history = xi;
    let length = length.min(xi_max);
    if xi_max <= 0.0 {
        return ContactForce {
            normal: normal_force,
            tangential: [0.0; 3],
        };
    }
    let length = length.max(f64::MIN_POSITIVE);
    let limit = material.sliding_friction * normal_force.abs();
    let remaining = 1.0 - length / xi_max;
    let magnitude = limit * (1.0 - remaining * remaining.sqrt());
    let mut tangential = scale(xi, -magnitude / length);
    // Eq. 2.5 dissipates nothing below the sliding limit, so a resting
    // contact would ring forever; as LIGGGHTS's `tangential history` does,
    // add a dashpot -gamma_t v_t with gamma_t = 2 sqrt(5/6) |beta| sqrt(S_t m*),
    // S_t = 8 G* sqrt(R* xi_n), i.e. alpha sqrt(2/3 S_t m*), and keep the total
    // within the Coulomb limit.
    let shear_stiffness = 8.0 * constants.effective_shear_modulus_pa * (reduced_radius * overlap).sqrt();
    let dashpot = constants.damping_alpha * (2.0 / 3.0 * shear_stiffness * reduced_mass).sqrt();
    tangential = [
        tangential[0] - dashpot * slip[0],
        tangential[1] - dashpot * slip[1],
        tangential[2] - dashpot * slip[2],
    ];
    let total = dot(tangential, tangential).sqrt();
    if total > limit && total > 0.0 {
        tangential = scale(tangential, limit / total);
    }
    ContactForce {
        normal: normal_force,
        tangential,
    }
}

/// The law of one pair, as the pair pass evaluated it before the batches
/// of [`lanes`]; kept as the reference their test compares against.
#[cfg(test)]
#[allow(clippy::too_many_arguments)]
fn pair_contact(
    [vi, vj]: [[f64; 3]; 2],
    [wi, wj]: [[f64; 3]; 2],
    [ri, rj]: [f64; 2],
    pair: &PairConstants,
    normal: [f64; 3],
    overlap: f64,
    history: &mut [f64; 3],
    dt: f64,
    material: &Material,
    constants: &Constants,
    tangent_ratio: f64,
) -> ContactForce {
    // i's contact point (x_i + R_i n) relative to j's (x_j - R_j n):
    // v_i - v_j + (R_i w_i + R_j w_j) x n.
    let spin = [
        ri * wi[0] + rj * wj[0],
        ri * wi[1] + rj * wj[1],
        ri * wi[2] + rj * wj[2],
    ];
    let turn = cross(spin, normal);
    let relative = [
        vi[0] - vj[0] + turn[0],
        vi[1] - vj[1] + turn[1],
        vi[2] - vj[2] + turn[2],
    ];
    contact_law(
        relative,
        normal,
        overlap,
        pair,
        history,
        dt,
        material,
        constants,
        tangent_ratio,
    )
}

/// The law of a particle on the plate, as the particle pass evaluated it
/// before the plate's batches; kept as the reference their test compares
/// against.
#[cfg(test)]
#[allow(clippy::too_many_arguments)]
fn wall_contact(
    velocity: [f64; 3],
    omega: [f64; 3],
    radius: f64,
    pair: &PairConstants,
    normal: [f64; 3],
    overlap: f64,
    history: &mut [f64; 3],
    dt: f64,
    material: &Material,
    constants: &Constants,
    tangent_ratio: f64,
) -> ContactForce {
    let turn = cross(scale(omega, radius), normal);
    let relative = [velocity[0] + turn[0], velocity[1] + turn[1], velocity[2] + turn[2]];
    contact_law(
        relative,
        normal,
        overlap,
        pair,
        history,
        dt,
        material,
        constants,
        tangent_ratio,
    )
}

#[cfg(test)]
mod tests;
