//! The step loop on a team of worker threads that live for a whole segment
//! of steps (until the neighbour list must be rebuilt, the workers' split
//! is redone, see [`run_segment`], or the run stops) and
//! meet at spin barriers between the phases of a step.
//!
//! Why not one rayon region per phase: on this project's 2-core virtual
//! machines a rayon fork-join costs 30-45 us (a sleeping worker has to be
//! woken, and the owner often finishes the whole region alone before it
//! arrives), against 100-400 us of work per phase at N = 3500. The second
//! thread then bought 10-20 % instead of nearly 2x. A spin barrier costs
//! about a microsecond.
//!
//! Data that one worker writes and others read in a later phase (each
//! pair's history and output, and the positions, velocities and spins of
//! the particles that another worker's pairs name) lives in atomics with
//! relaxed loads and stores, which are plain moves on x86-64; the
//! barrier's acquire/release orders them. Data a worker alone touches (its
//! particles' forces, torques, rolling sums, contact counts and plate
//! histories, and its own copy of the kinematics, see [`Own::kinematics`])
//! it owns or is handed as `&mut` slices. No `unsafe`.
//!
//! Every sum is taken in a fixed order that does not depend on which worker
//! did what: each pair is computed alone, and each particle gathers its
//! pairs in ascending pair order. The result is bit-identical on any number
//! of threads and to the rayon version this replaced, and whether or not a
//! worker steps its particles in tiles of its pair pass (see [`Tiles`]).

use std::ops::Range;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, AtomicUsize, Ordering};

use super::lanes;
use super::neighbours::{AS_PARTNER, Geometry, NeighbourList, Plan, Rows, periodic, wrap};
use super::{
    Constants, DemError, FieldShape, FieldSpec, HistorySample, Material, Progress, RollingLoad, RunStatus, cross, dot,
    forces, kick, kick_linear, local_field, scale,
};

/// Words per particle in the kinematics: position, velocity, spin.
const KINEMATIC_WORDS: usize = 9;
const RELAXED: Ordering = Ordering::Relaxed;

/// Position, velocity and spin of every particle, shared by the workers:
/// how a segment's state comes in and goes back, and how a worker's
/// particles that another worker's pairs name reach that worker (see
/// [`Own::kinematics`]).
pub(super) struct Kinematics {
    words: Vec<[AtomicU64; KINEMATIC_WORDS]>,
}

impl Kinematics {
    /// The state of the particles `order` names, in that order (slots).
    pub(super) fn new(order: &[u32], position: &[[f64; 3]], velocity: &[[f64; 3]], omega: &[[f64; 3]]) -> Kinematics {
        let words = order
            .iter()
            .map(|&i| {
                let i = i as usize;
                let (x, v, w) = (position[i], velocity[i], omega[i]);
                let values = [x[0], x[1], x[2], v[0], v[1], v[2], w[0], w[1], w[2]];
                values.map(|value| AtomicU64::new(value.to_bits()))
            })
            .collect();
        Kinematics { words }
    }

    #[inline]
    fn get(&self, i: usize, field: usize) -> [f64; 3] {
        let words = &self.words[i];
        let base = 3 * field;
        [
            f64::from_bits(words[base].load(RELAXED)),
            f64::from_bits(words[base + 1].load(RELAXED)),
            f64::from_bits(words[base + 2].load(RELAXED)),
        ]
    }

    /// Slot `i`'s words, as plain values.
    #[inline]
    fn words_of(&self, i: usize) -> [f64; KINEMATIC_WORDS] {
        let words = &self.words[i];
        std::array::from_fn(|k| f64::from_bits(words[k].load(RELAXED)))
    }

    /// Sets slot `i`'s words.
    #[inline]
    fn set_words(&self, i: usize, values: &[f64; KINEMATIC_WORDS]) {
        for (word, v) in self.words[i].iter().zip(values) {
            word.store(v.to_bits(), RELAXED);
        }
    }

    #[inline]
    pub(super) fn position(&self, i: usize) -> [f64; 3] {
        self.get(i, 0)
    }

    /// Copies the state back into vectors by particle number.
    pub(super) fn store_into(
        &self,
        order: &[u32],
        position: &mut [[f64; 3]],
        velocity: &mut [[f64; 3]],
        omega: &mut [[f64; 3]],
    ) {
        for (a, &i) in order.iter().enumerate() {
            let i = i as usize;
            position[i] = self.get(a, 0);
            velocity[i] = self.get(a, 1);
            omega[i] = self.get(a, 2);
        }
    }
}

/// The kinematics as a worker's pair pass reads them: its copy
/// ([`Own::kinematics`]), in which its own particles are current and the
/// other workers' particles that its rows name were refreshed at the pass's
/// start.
struct KinView<'a> {
    words: &'a [[f64; KINEMATIC_WORDS]],
}

impl KinView<'_> {
    #[inline(always)]
    fn get(&self, i: usize, field: usize) -> [f64; 3] {
        let words = &self.words[i];
        [words[3 * field], words[3 * field + 1], words[3 * field + 2]]
    }

    #[inline(always)]
    fn position(&self, i: usize) -> [f64; 3] {
        self.get(i, 0)
    }
    #[inline(always)]
    fn velocity(&self, i: usize) -> [f64; 3] {
        self.get(i, 1)
    }
    #[inline(always)]
    fn omega(&self, i: usize) -> [f64; 3] {
        self.get(i, 2)
    }

    /// Asks the cache for slot `i`'s words (72 bytes, so up to two lines;
    /// see [`prefetch`]).
    #[inline(always)]
    fn prefetch(&self, i: usize) {
        if let Some(words) = self.words.get(i) {
            prefetch(&words[0]);
            prefetch(&words[KINEMATIC_WORDS - 1]);
        }
    }
}

/// One pair's output words: force on i (3), `n x F_t` (3), `|F_n|` for
/// the rolling friction, flags (bit 0 active, bit 1 touching). One cache
/// line, so the gather of a partner's pair touches one line.
#[repr(align(64))]
#[derive(Default)]
struct OutputLine([AtomicU64; 8]);

/// A hint to the cache that `value`'s line will be read soon. Where the
/// target has no such instruction (or no safe wrapper of it), nothing.
#[inline(always)]
fn prefetch<T>(value: &T) {
    #[cfg(all(target_arch = "x86_64", target_feature = "sse"))]
    safe_arch::prefetch_t0(value);
    #[cfg(not(all(target_arch = "x86_64", target_feature = "sse")))]
    let _ = value;
}

/// The active and touching flags in a line's flags word.
const ACTIVE_FLAG: u64 = 1;
const TOUCHING_FLAG: u64 = 2;

/// One pair's output words as plain values, the flags word's bits the
/// eighth: a worker's copy of the lines (see [`Own::lines`]). Aligned, so
/// that a line is one cache line.
#[repr(align(64))]
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Line([f64; 8]);

impl Line {
    /// The line a segment starts from: touching, so that the first pass
    /// takes each pair's stored history (see [`PairRecords::new`]).
    const TOUCHING: Line = Line([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, f64::from_bits(TOUCHING_FLAG)]);
    /// A pair that exerts nothing: every word zero, so that the gather reads
    /// it as it reads any pair, without a branch or a select (a mispredicted
    /// branch in a packing). Adding its zeros changes no sum: the sums start
    /// at +0 and so can never be -0, the one value that adding +0 would
    /// change.
    const SILENT: Line = Line([0.0; 8]);

    #[inline(always)]
    fn flags(&self) -> u64 {
        self.0[7].to_bits()
    }

    #[inline(always)]
    fn of(out: &PairOutput) -> Line {
        let flags = if out.active { ACTIVE_FLAG } else { 0 } | if out.touching { TOUCHING_FLAG } else { 0 };
        Line([
            out.force_i[0],
            out.force_i[1],
            out.force_i[2],
            out.twist[0],
            out.twist[1],
            out.twist[2],
            out.normal_abs,
            f64::from_bits(flags),
        ])
    }
}

/// Each listed pair's contact history and what it contributes.
///
/// A pair's history counts only while it touches: the history a touching
/// pair starts a step from is the stored one if the pair touched at the
/// last step (its line's flags say so), else zero. So the pair pass writes
/// no history for a pair apart (most listed pairs, in a dilute cloud or a
/// packing), and the stored history is cleared only when the segment hands
/// it back.
pub(super) struct PairRecords {
    history: Vec<[AtomicU64; 3]>,
    output: Vec<OutputLine>,
}

/// One pair's contribution, as the gather reads it.
struct PairOutput {
    force_i: [f64; 3],
    /// `n x F_t`; the torque on i is this times R_i, on j times R_j.
    twist: [f64; 3],
    /// `|F_n|` when touching, else zero.
    normal_abs: f64,
    active: bool,
    touching: bool,
}

impl PairRecords {
    /// Records whose histories are `history`, each to be used as it is:
    /// the lines say touching. (The pair pass writes every line before
    /// the gather reads any.)
    pub(super) fn new(history: &[[f64; 3]]) -> PairRecords {
        let line = || {
            let line = OutputLine::default();
            line.0[7].store(TOUCHING_FLAG, RELAXED);
            line
        };
        PairRecords {
            history: history.iter().map(|h| h.map(|v| AtomicU64::new(v.to_bits()))).collect(),
            output: (0..history.len()).map(|_| line()).collect(),
        }
    }

    /// The history a touching pair starts this step from.
    #[inline]
    fn history(&self, pair: usize, touched_before: bool) -> [f64; 3] {
        let h = &self.history[pair];
        let word = |k: usize| {
            if touched_before {
                f64::from_bits(h[k].load(RELAXED))
            } else {
                0.0
            }
        };
        [word(0), word(1), word(2)]
    }

    /// Whether the pair touched at the last step (read before its line is
    /// written this step).
    #[inline]
    fn touched_before(&self, pair: usize) -> bool {
        self.output[pair].0[7].load(RELAXED) & TOUCHING_FLAG != 0
    }

    /// The flags word of the pair's line as the last step left it: zero
    /// for a silent pair, whose other seven words are zero too.
    #[inline]
    fn flags(&self, pair: usize) -> u64 {
        self.output[pair].0[7].load(RELAXED)
    }

    #[inline]
    fn set_history(&self, pair: usize, value: [f64; 3]) {
        for (word, v) in self.history[pair].iter().zip(value) {
            word.store(v.to_bits(), RELAXED);
        }
    }

    #[cfg(test)]
    fn set_silent(&self, pair: usize) {
        self.publish(pair, &Line::SILENT);
    }

    #[cfg(test)]
    fn set_output(&self, pair: usize, out: &PairOutput) {
        self.publish(pair, &Line::of(out));
    }

    /// Sets the pair's shared line to a worker's `line`.
    #[inline]
    fn publish(&self, pair: usize, line: &Line) {
        for (word, v) in self.output[pair].0.iter().zip(line.0) {
            word.store(v.to_bits(), RELAXED);
        }
    }

    /// The pair's shared line.
    #[inline]
    fn line(&self, pair: usize) -> Line {
        let words = &self.output[pair].0;
        Line(std::array::from_fn(|k| f64::from_bits(words[k].load(RELAXED))))
    }

    /// Copies the histories back, zero for the pairs apart.
    pub(super) fn store_history_into(&self, history: &mut [[f64; 3]]) {
        for (pair, h) in history.iter_mut().enumerate() {
            *h = self.history(pair, self.touched_before(pair));
        }
    }
}

/// An estimate of slot `i`'s share of its worker's two passes (the pair pass
/// through [`ROW_PAIR_COST`]), and within the particle pass: a pair gathered
/// from the particle's own row is read in sequence, one gathered as
/// partner is a scattered read that costs about four times as much
/// (measured on the benchmark bed), and the rest of a particle's work (its
/// state, the field, both kicks, the drift and the stores) about 24 times
/// as much. (With 8 there, the worker with the bed waited at the particle
/// barrier for the one with the cloud: on the benchmark scene at N = 3500,
/// 2 threads, seven interleaved runs each, 24 gave medians of 2.61e7
/// against 2.37e7 particle-steps/s in the fall and 9.3e6 against 8.4e6 on
/// the bed.)
///
/// The estimate still leaves the second worker waiting at the particle
/// barrier for 17 % of the benchmark fall at N = 3500 (0.65 s of 4 s; the
/// first worker has the plate and the bed, whose spins and contacts cost
/// more than the still cloud's particles) and 8 % of the bed. A split that
/// followed measured pass times in 64 bins of slot order (fifteenth
/// session, taken out again) cut those waits to 0.1 and 0.03 s, and gave
/// the fall +7 % (interleaved medians 4.46e7 -> 4.75e7), but the bed -2 to
/// -3 % (the first worker then owned fewer pair rows and its pair pass grew
/// by as much as its particle pass shrank) and the slowest calibration
/// point (cohesive 1 um) 175-197 s against 166-175 s, on a machine whose
/// noise it chased. The estimate is now scaled by each worker's measured
/// speed, one number a worker (see [`run_segment`]), against cores that
/// run at different speeds for seconds at a time. The ranges start on group
/// boundaries all the same (see [`GROUP`]), so a better split can come
/// without changing a bit.
fn particle_cost(list: &NeighbourList, i: usize) -> usize {
    let rows = list
        .offsets
        .get(i + 1)
        .zip(list.offsets.get(i))
        .map_or(0, |(b, a)| b - a);
    let partners = list
        .partner_offsets
        .get(i + 1)
        .zip(list.partner_offsets.get(i))
        .map_or(0, |(b, a)| b - a);
    24 + (1 + ROW_PAIR_COST) * rows + 4 * partners
}

/// A pair in the particle's row also costs its worker the pair pass: on
/// the benchmark bed 38 ns a listed pair against 1.4 ns a unit of the
/// particle pass's estimate (thirty-sixth session). Each worker does the
/// pairs of its own rows (see [`Own::kinematics`]), so the split balances
/// both passes.
const ROW_PAIR_COST: usize = 27;

/// The estimated cost of the particles in `range` (see [`particle_cost`]).
pub(super) fn range_cost(list: &NeighbourList, range: Range<usize>) -> usize {
    range.map(|i| particle_cost(list, i)).sum()
}

/// The workers' particle ranges, one a weight: contiguous, each starting
/// on a group boundary (a multiple of [`GROUP`]), and each worker's share
/// of the estimated cost in proportion to its weight (its measured speed,
/// see [`run_segment`]; equal weights split the cost evenly). The kinetic
/// energy is summed per group and then over the groups in order, so the
/// split changes no bit of a run.
pub(super) fn particle_ranges(list: &NeighbourList, n: usize, weights: &[f64]) -> Vec<Range<usize>> {
    let threads = weights.len().max(1);
    let groups = n.div_ceil(GROUP);
    let group_cost = |c: usize| -> usize { range_cost(list, c * GROUP..((c + 1) * GROUP).min(n)) };
    let costs: Vec<usize> = (0..groups).map(group_cost).collect();
    let total: usize = costs.iter().sum();
    // Equal weights (bit for bit) take the integer split, as before there
    // were weights; so does a weight that is not a positive number.
    let even = weights.windows(2).all(|w| w[0].to_bits() == w[1].to_bits())
        || weights.iter().any(|w| !(w.is_finite() && *w > 0.0));
    let weight_sum: f64 = weights.iter().sum();
    let mut weight_done = 0.0;
    let mut ranges = Vec::with_capacity(threads);
    let (mut start, mut c, mut done) = (0, 0, 0);
    for k in 1..=threads {
        let target = if even {
            total * k / threads
        } else {
            weight_done += weights[k - 1];
            (total as f64 * (weight_done / weight_sum)) as usize
        };
        while c < groups && (done < target || k == threads) {
            done += costs[c];
            c += 1;
        }
        let end = (c * GROUP).min(n);
        ranges.push(start..end);
        start = end;
    }
    ranges
}

/// A barrier that spins (then yields, so an oversubscribed machine is not
/// starved) instead of sleeping.
struct SpinBarrier {
    arrived: AtomicUsize,
    generation: AtomicUsize,
    threads: usize,
    /// Set when a worker panicked: the others stop waiting for it.
    abandoned: AtomicBool,
}

/// Marks the barrier abandoned if its worker unwinds, so the others panic
/// too instead of spinning for ever, and the run's error reaches the user.
struct AbandonOnPanic<'a>(&'a SpinBarrier);

impl Drop for AbandonOnPanic<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.abandoned.store(true, Ordering::Release);
        }
    }
}

impl SpinBarrier {
    fn new(threads: usize) -> SpinBarrier {
        SpinBarrier {
            arrived: AtomicUsize::new(0),
            generation: AtomicUsize::new(0),
            threads,
            abandoned: AtomicBool::new(false),
        }
    }

    #[cold]
    #[inline(never)]
    fn check_abandoned(&self) {
        assert!(
            !self.abandoned.load(Ordering::Acquire),
            "another DEM worker panicked; this one stops waiting for it"
        );
    }

    fn wait(&self) {
        self.wait_doing(|| false);
    }

    /// [`SpinBarrier::wait`], doing `work` while the others have not all
    /// arrived, one unit a call, until it says there is no more (a unit
    /// begun is finished, so the worker may leave a little late).
    #[inline]
    fn wait_doing(&self, mut work: impl FnMut() -> bool) {
        if self.threads <= 1 {
            return;
        }
        let generation = self.generation.load(Ordering::Acquire);
        if self.arrived.fetch_add(1, Ordering::AcqRel) + 1 == self.threads {
            self.arrived.store(0, RELAXED);
            self.generation.fetch_add(1, Ordering::Release);
        } else {
            let mut spins = 0u32;
            let mut more = true;
            while self.generation.load(Ordering::Acquire) == generation {
                if more {
                    more = work();
                } else if spins < 20_000 {
                    std::hint::spin_loop();
                    spins += 1;
                } else {
                    // Only a long wait looks for an abandoned barrier, so
                    // the fast path stays one load.
                    self.check_abandoned();
                    std::thread::yield_now();
                }
            }
        }
    }
}

/// What a worker tells the others after each phase, padded to its own
/// cache lines.
#[repr(align(128))]
#[derive(Default)]
struct Slot {
    max_speed_sq: AtomicU64,
    deposited: AtomicU64,
    wall_worst_ratio: AtomicU64,
    wall_worst_particle: AtomicU64,
    /// Lowest non-finite particle + 1, or 0.
    bad: AtomicU64,
    moved_sq: AtomicU64,
}

fn load_f64(a: &AtomicU64) -> f64 {
    f64::from_bits(a.load(RELAXED))
}
fn store_f64(a: &AtomicU64, v: f64) {
    a.store(v.to_bits(), RELAXED);
}

/// Where a segment starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Start {
    /// First half kick and drift, then forces.
    Drift,
    /// Forces (after a rebuild, or the initial evaluation).
    Forces,
}

/// How far to go.
#[derive(Debug, Clone, Copy)]
pub(super) enum Goal {
    /// Forces only, no kick, no step counted (the evaluation before the first step).
    Initial,
    /// Exactly one step.
    OneStep,
    /// The run control of [`super::Simulation::run`].
    Run {
        fixed_steps: Option<u64>,
        report_every: u64,
    },
}

/// The counters of a run, advanced identically by every worker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Clock {
    pub steps: u64,
    pub time_s: f64,
    pub calm_steps: u64,
    pub kinetic_energy_j: f64,
    pub max_speed_m_per_s: f64,
    pub deposited: usize,
}

/// Where the workers' time went in a segment, summed over the workers
/// [ns]. Measured at the phase boundaries (five clock reads a step, about
/// 0.1 us against 40-400 us a step at N = 3500); no bit of a run depends on it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct PhaseTimes {
    /// The pair pass (forces of the listed pairs).
    pub pair_ns: u64,
    /// The particle pass (gather, plate, field, kicks, drift) and run control.
    pub particle_ns: u64,
    /// Waiting at the barriers for the slowest worker.
    pub wait_ns: u64,
    /// The list build begun as the segment ended (worker 0's wall time).
    pub build_ns: u64,
    /// Groups of particles stepped right after their tiles of the pair
    /// pass (see [`Tiles`]), summed over the steps.
    pub tiled_groups: u64,
    /// Free chunks' blocks stepped ahead at the barriers (see
    /// [`step_ahead_while_waiting`]).
    pub blocks_stepped_ahead: u64,
    /// Listed pairs screened, summed over the steps.
    pub listed_pair_steps: u64,
    /// Of those, the touching ones put through the contact law.
    pub touching_pair_steps: u64,
    /// Particle-steps taken on a free chunk's own path (see [`FreeSums`]).
    pub free_particle_steps: u64,
    /// Particle-steps whose chunk gathered pair forces (see [`Batch::pass`]).
    pub gathered_particle_steps: u64,
}

impl PhaseTimes {
    fn add(&mut self, other: &PhaseTimes) {
        self.pair_ns += other.pair_ns;
        self.particle_ns += other.particle_ns;
        self.wait_ns += other.wait_ns;
        self.build_ns += other.build_ns;
        self.tiled_groups += other.tiled_groups;
        self.blocks_stepped_ahead += other.blocks_stepped_ahead;
        self.listed_pair_steps += other.listed_pair_steps;
        self.touching_pair_steps += other.touching_pair_steps;
        self.free_particle_steps += other.free_particle_steps;
        self.gathered_particle_steps += other.gathered_particle_steps;
    }
}

/// The nanoseconds since `mark`, moving `mark` to now.
#[inline]
fn lap(mark: &mut std::time::Instant) -> u64 {
    let now = std::time::Instant::now();
    let ns = now.duration_since(*mark).as_nanos() as u64;
    *mark = now;
    ns
}

/// The neighbour-list build a team begins when its segment ends for a
/// rebuild (see [`prebuild`]): the plan and each worker's rows, for
/// [`NeighbourList::finish`].
pub(super) struct Prebuild {
    geometry: Geometry,
    /// How the next list's skin is chosen.
    skin: super::SkinChoice,
    plan: std::sync::OnceLock<Plan>,
    rows: Vec<std::sync::Mutex<Option<Rows>>>,
}

impl Prebuild {
    pub(super) fn new(geometry: Geometry, skin: super::SkinChoice, threads: usize) -> Prebuild {
        Prebuild {
            geometry,
            skin,
            plan: std::sync::OnceLock::new(),
            rows: (0..threads.max(1)).map(|_| std::sync::Mutex::new(None)).collect(),
        }
    }

    /// The plan and the rows, if the team built them all.
    pub(super) fn take(self) -> Option<(Plan, Vec<Rows>)> {
        let plan = self.plan.into_inner()?;
        let rows: Option<Vec<Rows>> = self
            .rows
            .into_iter()
            .map(|slot| slot.into_inner().ok().flatten())
            .collect();
        Some((plan, rows?))
    }
}

/// Builds the next neighbour list's rows on the team, as its segment ends
/// for a rebuild: worker 0 sorts the particles into the new cells, and each
/// worker then builds the rows of its share of the new slots, with the
/// histories the pairs hold now. Done after the segment, on the threads of
/// the next (spawned anew) or on rayon's, the rows did not get faster with a
/// second thread: waking a sleeping thread on this project's virtual
/// machines takes 0.1-0.2 ms, as long as the half it would build. The list
/// is the one a build after the segment makes, slot for slot.
fn prebuild(shared: &Shared<'_>, me: usize, times: &mut PhaseTimes, moved_sq: f64, steps: u64) {
    let team = &shared.team;
    let Some(pre) = shared.prebuild else {
        return;
    };
    // A list that does not know every particle is built afresh after the
    // segment (every worker sees the same flag).
    if team.list_stale || pre.rows.len() != shared.ranges.len() {
        return;
    }
    let began = std::time::Instant::now();
    let n = team.radius.len();
    // Every worker's free chunks are in the kinematics (`publish_free`).
    shared.barrier.wait();
    if me == 0 {
        let mut positions = vec![[0.0; 3]; n];
        let mut radii = vec![0.0; n];
        for (slot, &i) in team.list.order.iter().enumerate() {
            positions[i as usize] = team.kinematics.position(slot);
            radii[i as usize] = team.radius[slot];
        }
        let geometry = Geometry {
            reach: pre.skin.next_reach(moved_sq, steps),
            ..pre.geometry
        };
        // Only worker 0 sets it, once a segment.
        let _ = pre.plan.set(Plan::new(&positions, &radii, &geometry));
    }
    shared.barrier.wait();
    if let Some(plan) = pre.plan.get() {
        let chunk = n.div_ceil(pre.rows.len()).max(1);
        let slots = (me * chunk).min(n)..((me + 1) * chunk).min(n);
        let records = team.pairs;
        let rows = team
            .list
            .rows(plan, slots, |pair| records.history(pair, records.touched_before(pair)));
        if let Ok(mut slot) = pre.rows[me].lock() {
            *slot = Some(rows);
        }
    }
    if me == 0 {
        times.build_ns += began.elapsed().as_nanos() as u64;
    }
}

/// How a segment ended.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum End {
    /// A particle moved half the skin (less the common drift), or a free one
    /// came within the plate's reach: rebuild and go on from the forces.
    /// With the largest squared displacement the test saw [m^2] (infinite
    /// for the plate's reach).
    Rebuild { moved_sq: f64 },
    /// The step [`Team::resplit_at_step`] names is done: go on from the
    /// forces on the same list, with the particles split anew between the
    /// workers by their measured speeds.
    Resplit,
    /// The goal is reached (with the run's status for `Goal::Run`).
    Done(Option<RunStatus>),
    /// Kinetic energy beyond the budget: the caller names the fastest particle.
    EnergyBudget { step: u64, kinetic_j: f64, budget_j: f64 },
    /// Any other instability.
    Failed(DemError),
}

impl End {
    /// Whether the segment ended in a failure, whose state the caller
    /// stores: a pass that did not keep its state (see
    /// [`Team::keep_every_pass`]) cannot give it back.
    pub(super) fn failed(&self) -> bool {
        matches!(self, End::EnergyBudget { .. } | End::Failed(_))
    }
}

/// A drift along y that every particle is taken to share since the list
/// was built, taken out of their displacements before the test against
/// half the skin. The test is there to keep every pair that can interact
/// before the next build on the list: two particles' distance changes by
/// at most the sum of their displacements, and it changes by just as
/// little when the same vector is taken out of both, so any common drift
/// keeps the test sound (pairs are listed by the positions at the build).
/// A field drives the whole cloud towards the plate, and the plain test
/// rebuilt the list every few dozen steps of a fall for motion that
/// changes no distance. Taken out: the mid-range of the particles' y
/// velocities at the build, times the time since (so a bed at rest and a
/// cloud falling at v each keep v/2 of their own; a cloud alone, only what
/// its particles do not share).
///
/// The plate is not a particle: a free particle (see
/// [`NeighbourList::free`]) skips the plate because it was out of the
/// plate's reach at the build, which the common drift does not preserve,
/// so a free chunk's lanes also ask for a build as soon as one comes
/// within the plate's reach. No force depends on when the list is built
/// (pairs apart add zeros), so a run's particles keep their bits.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct ReferenceDrift {
    /// Drifts (one a step) the positions had had when the list was built.
    pub drifts: u64,
    /// The common velocity along y [m/s].
    pub velocity_y_m_per_s: f64,
}

impl ReferenceDrift {
    /// The mid-range of the particles' y velocities, for a list built at
    /// `drifts`.
    pub(super) fn of(drifts: u64, velocity: &[[f64; 3]]) -> ReferenceDrift {
        let (low, high) = velocity.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v[1]), hi.max(v[1]))
        });
        let velocity_y_m_per_s = if low.is_finite() && high.is_finite() {
            0.5 * (low + high)
        } else {
            0.0
        };
        ReferenceDrift {
            drifts,
            velocity_y_m_per_s,
        }
    }

    /// The common shift along y of positions after `drifts` drifts [m].
    #[inline]
    fn shift_y(&self, drifts: u64, dt: f64) -> f64 {
        drifts.saturating_sub(self.drifts) as f64 * dt * self.velocity_y_m_per_s
    }
}

/// Everything the workers share for one segment.
pub(super) struct Team<'a> {
    pub kinematics: &'a Kinematics,
    pub pairs: &'a PairRecords,
    pub list: &'a NeighbourList,
    pub radius: &'a [f64],
    pub mass: &'a [f64],
    pub inverse_mass: &'a [f64],
    pub inverse_inertia: &'a [f64],
    pub charge_per_field: &'a [f64],
    pub material: Material,
    pub constants: Constants,
    pub field: FieldSpec,
    pub settle_steps: u64,
    pub max_overlap_fraction: f64,
    /// `2 (energy budget + initial kinetic energy)` [J].
    pub kinetic_budget_j: f64,
    /// Whether the list is stale whatever the displacements (new particles).
    pub list_stale: bool,
    /// The common drift the displacement test takes out (see [`ReferenceDrift`]).
    pub drift: ReferenceDrift,
    pub threads: usize,
    /// Whether every particle pass keeps its full-step state and sums in
    /// the chunks' states, not only a pass that may end the run (see
    /// [`may_end_run`]). A segment that fails without them is run again
    /// with them.
    pub keep_every_pass: bool,
    /// See [`TILE_FROM_PAIRS`].
    pub tile_from_pairs: usize,
    /// Whether a worker steps all its free chunks' next blocks ahead at
    /// every barrier before it arrives, not only while it waits (see
    /// [`step_ahead_while_waiting`]): for the tests, which check that the
    /// blocks stepped ahead change no bit.
    pub step_ahead_eagerly: bool,
    /// A run's segment that reaches this step without a list build ends
    /// there ([`End::Resplit`]), so that the workers' split follows their
    /// speeds (see [`run_segment`]); `u64::MAX` for never.
    pub resplit_at_step: u64,
}

/// A worker's own particles and their per-particle state.
pub(super) struct Own<'a> {
    pub range: Range<usize>,
    pub force: &'a mut [[f64; 3]],
    pub torque: &'a mut [[f64; 3]],
    pub rolling: &'a mut [f64],
    pub contacts: &'a mut [u32],
    pub wall_history: &'a mut [[f64; 3]],
    /// Position, velocity and spin by slot, plain values: the worker's
    /// own particles, which only it writes, and the other workers'
    /// particles that its rows name (its imports), refreshed from the
    /// shared [`Kinematics`] at each pair pass's start. Each worker
    /// publishes there, after each pass that moves them, its particles
    /// that the others' rows name (its exports), and all of its particles
    /// at a segment's end. Filled by [`worker`]; the other slots are
    /// stale and never read (the pair pass reads only the worker's rows).
    ///
    /// Why not the shared words throughout: a relaxed atomic load is a
    /// plain move on x86-64, but into a general register, from which each
    /// value then moves to a vector register; the pair pass reads 18 words
    /// a touching pair, and those moves and the registers they hold
    /// (spilled to the stack in the drain) cost the benchmark bed 6-8 %
    /// (thirty-sixth session, `data/bench/dem-timing.txt`). A worker no
    /// longer takes another's blocks of rows: it could not read their
    /// particles.
    pub kinematics: &'a mut Vec<[f64; KINEMATIC_WORDS]>,
    /// Each pair's output line, plain values, as [`Own::kinematics`]: the
    /// pairs of the worker's rows, which only its pair pass writes, and
    /// the other workers' pairs whose partner is one of its particles (its
    /// line imports), copied from the shared [`PairRecords`] after the pair
    /// pass's barrier. Each worker publishes there, before that barrier,
    /// its rows' pairs whose partner is another worker's (its line
    /// exports), and all its rows' lines at a segment's end.
    ///
    /// Why: with the shared lines' relaxed atomics each gathered word went
    /// through a general register, and the gather could not add a line's
    /// seven words in vector registers; plain, it does (thirty-sixth
    /// session, 4.5 % of the benchmark bed on one thread).
    pub lines: &'a mut Vec<Line>,
}

/// A worker's [`Own::kinematics`] and [`Own::lines`], kept by the
/// simulation from segment to segment.
#[derive(Default)]
pub(super) struct WorkerBuffers {
    pub kinematics: Vec<[f64; KINEMATIC_WORDS]>,
    pub lines: Vec<Line>,
}

impl Own<'_> {
    /// Sets field `field` (0 position, 1 velocity, 2 spin) of the worker's
    /// slot `i` in its copy.
    #[inline(always)]
    fn set_kinematics(&mut self, i: usize, field: usize, value: [f64; 3]) {
        let words = &mut self.kinematics[i];
        words[3 * field..3 * field + 3].copy_from_slice(&value);
    }

    /// Copies the words of `slots` (the worker's) to the shared words.
    fn publish(&self, shared: &Kinematics, slots: impl Iterator<Item = usize>) {
        for i in slots {
            shared.set_words(i, &self.kinematics[i]);
        }
    }

    /// Copies the lines of the worker's rows to the shared records.
    fn publish_lines(&self, records: &PairRecords, list: &NeighbourList) {
        for pair in list.offsets[self.range.start]..list.offsets[self.range.end] {
            records.publish(pair, &self.lines[pair]);
        }
    }

    /// Field `field` of the worker's slot `i`.
    #[inline(always)]
    fn kinematics_of(&self, i: usize, field: usize) -> [f64; 3] {
        let words = &self.kinematics[i];
        [words[3 * field], words[3 * field + 1], words[3 * field + 2]]
    }
}

/// The thread 0 side effects: progress reports and the history.
pub(super) struct Reporter<'a> {
    pub cancel: &'a AtomicBool,
    pub progress: &'a mut dyn FnMut(&Progress),
    pub history: &'a mut Vec<HistorySample>,
}

/// Blocks of pair-pass rows per worker.
const PAIR_BLOCKS: usize = 8;

/// Rows of a tile (see [`Tiles`]).
const TILE_ROWS: usize = 256;

/// The pairs in a worker's rows from which its pass goes in tiles: their
/// output lines then fill L2 (1 MB a core here), and they are out of it
/// by the time an untiled particle pass reads them. Below, tiling is no
/// gain: the benchmark bed at N = 3500, 6,640 pairs a worker on 2
/// threads, went 0.975 (16 pairs of runs) and 13,279 pairs on 1 thread
/// 0.985 (8 pairs), against 1.09 at N = 28000.
pub(super) const TILE_FROM_PAIRS: usize = 16_384;

/// The order in which a worker's particle pass follows its pair pass, in
/// a run (see [`Tiles::of`]).
///
/// Why: each pair's output line is written in the pair pass and read by
/// its two particles' gathers. With one pass over all pairs and then one
/// over all particles, the lines (64 bytes a pair, 6.8 MB at N = 28000)
/// are a whole pass old when gathered, long out of L2, and the gather's
/// loads were the particle pass's largest cost on the benchmark bed at N =
/// 28000, where a particle-step cost twice what it does at N = 3500. So a
/// worker takes its own blocks of rows in tiles of [`TILE_ROWS`], and after
/// each tile steps the groups of particles whose pairs are all done: their
/// lines are a tile or two old. The rest (particles with a pair in another
/// worker's rows or across a periodic side) go after the pair pass's
/// barrier, as before.
///
/// Bits: a particle's step reads its own state and its pairs' lines, and a
/// pair reads its two particles' kinematics; a group is stepped only once
/// every pair of its particles is done, so no pair reads a drifted
/// position and each gather reads the lines complete. The groups' kinetic
/// energies are summed whole, and the pass's other results are combined as
/// one pass in slot order gives them ([`ParticleStats::combine`]).
///
/// A run whose pair pass then fails (an overlap past the limit) has
/// stepped some particles already; it hands back nothing (see
/// [`Team::keep_every_pass`]) and runs again untiled from the segment's start.
struct Tiles {
    /// Tiles in a block (the count a block of [`TILE_ROWS`] rows each
    /// would hold, whatever its length).
    per_block: usize,
    /// Runs of the worker's groups (indices from its first), each with the
    /// number of its tiles after which it can step (`usize::MAX`: after the
    /// barrier), in that order and then by group.
    order: Vec<(usize, Range<usize>)>,
}

impl Tiles {
    /// The schedule of worker `me`: none unless in a run that does not keep
    /// every pass, with at least [`Team::tile_from_pairs`] pairs in the
    /// worker's rows.
    fn of(shared: &Shared<'_>, me: usize, goal: Goal) -> Option<Tiles> {
        let team = &shared.team;
        let list = team.list;
        let range = shared.ranges[me].clone();
        let pairs = list.offsets[range.end] - list.offsets[range.start];
        if team.keep_every_pass || !matches!(goal, Goal::Run { .. }) || pairs < team.tile_from_pairs {
            return None;
        }
        let block_rows = range.len().div_ceil(PAIR_BLOCKS).max(1);
        let per_block = block_rows.div_ceil(TILE_ROWS);
        let tile_of = |row: usize| -> usize {
            if !range.contains(&row) {
                return usize::MAX;
            }
            let k = row - range.start;
            let block = k / block_rows;
            block * per_block + (k - block * block_rows) / TILE_ROWS
        };
        let groups = range.len().div_ceil(GROUP);
        let mut need = vec![0usize; groups];
        for slot in range.clone() {
            let g = (slot - range.start) / GROUP;
            let entries = list.gather_offsets[slot]..list.gather_offsets[slot + 1];
            for &entry in &list.gather[entries] {
                let owner = list.owners[(entry & !AS_PARTNER) as usize] as usize;
                need[g] = need[g].max(tile_of(owner));
            }
        }
        let mut by_need: Vec<usize> = (0..groups).collect();
        by_need.sort_by_key(|&g| (need[g], g));
        let mut order: Vec<(usize, Range<usize>)> = Vec::new();
        for g in by_need {
            match order.last_mut() {
                Some((n, run)) if *n == need[g] && run.end == g => run.end += 1,
                _ => order.push((need[g], g..g + 1)),
            }
        }
        Some(Tiles { per_block, order })
    }
}

struct Shared<'a> {
    team: Team<'a>,
    barrier: SpinBarrier,
    slots: Vec<Slot>,
    /// The workers' particle ranges.
    ranges: Vec<Range<usize>>,
    /// Each block's largest overlap ratio and its row slot, combined in
    /// block order so the result does not depend on who did which block.
    block_worst: Vec<[AtomicU64; 2]>,
    cancelled: AtomicBool,
    /// Where to begin the next list build if the segment ends for one.
    prebuild: Option<&'a Prebuild>,
    tangent_ratio: f64,
    /// Each group's kinetic energy, summed over the groups in slot order by
    /// every worker (so the total does not depend on the split).
    group_kinetic: Vec<AtomicU64>,
    /// Each slot's last pair pass with a pair that exerts a force on its
    /// particle (see [`Batch::pass`]), as the pass's low 32 bits; padded to
    /// whole chunks with slots no pair names.
    pushed_at: Vec<AtomicU32>,
}

/// Runs one segment on `team.threads` workers (the calling thread is
/// worker 0). `owns` are the workers' particle slices, in order, each
/// starting on a group boundary. Hands back, beside the sum of the
/// workers' times, each worker's time in its two passes [ns].
///
/// Why each worker's: both passes go by fixed ranges (each worker does
/// its own rows' pairs, see [`Own::kinematics`]), and this project's two
/// virtual cores do not run at one speed:
/// a loop of dependent multiply-adds alone on each core ran 1.3-1.5x
/// slower on one than on the other for seconds at a time, then level or
/// the other way (thirty-third session, `data/bench/dem-timing.txt`). On
/// the benchmark bed one worker's particle pass then took 0.86 s against
/// the other's 0.57 s, which waited out the difference at every step.
/// The caller splits the next segment's particles by the speeds measured
/// (see [`particle_ranges`]), and ends a long segment every
/// [`Team::resplit_at_step`] steps to do so.
pub(super) fn run_segment(
    team: Team<'_>,
    owns: Vec<Own<'_>>,
    start: Start,
    goal: Goal,
    clock: Clock,
    reporter: Option<Reporter<'_>>,
    prebuild: Option<&Prebuild>,
) -> (End, Clock, PhaseTimes, Vec<u64>) {
    let threads = team.threads.max(1);
    let tangent_ratio = (2.0 - team.material.poisson_ratio) / (2.0 * (1.0 - team.material.poisson_ratio));
    let blocks = PAIR_BLOCKS * threads;
    let ranges: Vec<Range<usize>> = owns.iter().map(|own| own.range.clone()).collect();
    debug_assert!(ranges.iter().all(|r| r.start.is_multiple_of(GROUP)));
    let groups = team.radius.len().div_ceil(GROUP);
    let chunks = team.radius.len().div_ceil(CHUNK);
    let shared = Shared {
        team,
        barrier: SpinBarrier::new(threads),
        slots: (0..threads).map(|_| Slot::default()).collect(),
        ranges,
        block_worst: (0..blocks).map(|_| [AtomicU64::new(0), AtomicU64::new(0)]).collect(),
        cancelled: AtomicBool::new(false),
        prebuild,
        tangent_ratio,
        group_kinetic: (0..groups).map(|_| AtomicU64::new(0)).collect(),
        pushed_at: (0..chunks * CHUNK).map(|_| AtomicU32::new(0)).collect(),
    };
    let mut owns = owns.into_iter();
    let Some(first) = owns.next() else {
        return (End::Done(None), clock, PhaseTimes::default(), Vec::new());
    };
    if threads == 1 {
        let (end, clock, times) = worker(&shared, 0, first, start, goal, clock, reporter);
        return (end, clock, times, vec![times.pair_ns + times.particle_ns]);
    }
    std::thread::scope(|scope| {
        let shared = &shared;
        let others: Vec<_> = owns
            .enumerate()
            .map(|(k, own)| {
                scope.spawn(move || {
                    let _abandon = AbandonOnPanic(&shared.barrier);
                    worker(shared, k + 1, own, start, goal, clock, None)
                })
            })
            .collect();
        let (end, clock, mut times) = {
            let _abandon = AbandonOnPanic(&shared.barrier);
            worker(shared, 0, first, start, goal, clock, reporter)
        };
        let mut particle_ns = vec![times.pair_ns + times.particle_ns];
        for handle in others {
            // A worker that panicked would have left the others spinning, so
            // reaching here means each finished; its end equals worker 0's.
            let other = handle.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic));
            debug_assert_eq!(other.0, end);
            times.add(&other.2);
            particle_ns.push(other.2.pair_ns + other.2.particle_ns);
        }
        (end, clock, times, particle_ns)
    })
}

/// One worker's segment. Its particles' forces, torques, rolling sums and
/// contact counts live in its chunks' states during the segment (see
/// [`ChunkState`]) and go back to `own` at the end.
fn worker(
    shared: &Shared<'_>,
    me: usize,
    mut own: Own<'_>,
    start: Start,
    goal: Goal,
    clock: Clock,
    reporter: Option<Reporter<'_>>,
) -> (End, Clock, PhaseTimes) {
    own.kinematics.clear();
    own.kinematics
        .extend((0..shared.team.radius.len()).map(|i| shared.team.kinematics.words_of(i)));
    own.lines.clear();
    own.lines.resize(shared.team.list.partners.len(), Line::TOUCHING);
    let mut states = vec![ChunkState::default(); own.range.len().div_ceil(CHUNK)];
    let mut free_sums = FreeSums::new(states.len());
    let mut scratches = Box::new(std::array::from_fn(|_| ChunkState::default()));
    let mut passed = false;
    let mut times = PhaseTimes::default();
    let (end, clock) = steps(
        shared,
        me,
        &mut own,
        &mut states,
        &mut free_sums,
        &mut scratches,
        &mut passed,
        &mut times,
        start,
        goal,
        clock,
        reporter,
    );
    own.publish(shared.team.kinematics, own.range.clone());
    own.publish_lines(shared.team.pairs, shared.team.list);
    // After a segment that ends for a list build, a chunk that is not free
    // holds the sums of the last pass that kept them, not of the last
    // pass: nothing reads them then (the next segment starts from the
    // forces), and every way a run ends keeps its last pass.
    if passed {
        for k in 0..own.range.len() {
            let (state, lane) = (&states[k / CHUNK], k % CHUNK);
            own.force[k] = lane_of(&state.force, lane);
            own.torque[k] = lane_of(&state.torque, lane);
            own.rolling[k] = state.rolling[lane];
            own.contacts[k] = state.contacts[lane];
        }
    }
    (end, clock, times)
}

/// The steps of [`worker`]; `passed` is set once a particle pass has
/// filled the chunks' states.
#[allow(clippy::too_many_arguments)]
fn steps(
    shared: &Shared<'_>,
    me: usize,
    own: &mut Own<'_>,
    states: &mut [ChunkState],
    free_sums: &mut FreeSums,
    scratches: &mut [ChunkState; SCRATCHES],
    passed: &mut bool,
    times: &mut PhaseTimes,
    start: Start,
    goal: Goal,
    mut clock: Clock,
    mut reporter: Option<Reporter<'_>>,
) -> (End, Clock) {
    let team = &shared.team;
    let skin = team.constants.skin_m;
    let mut at = start;
    // In a run, the particle pass of step n also gives the first half kick
    // and the drift of step n + 1, as soon as a particle's force is known:
    // one pass over the particles and one barrier fewer a step. The shared
    // kinematics then hold step n + 1's drift while the run decides whether
    // step n was its last; if it was, each worker puts back its particles'
    // full-step state, kept in its chunks' states. The operations are those of
    // the separate passes, in the same order, so the bits are the same.
    let drift_ahead = matches!(goal, Goal::Run { .. });
    // The pair pass's batch and law constants, made once a segment (the
    // pass runs once a block, several times a step).
    let law = lanes::LawConstants::new(
        team.constants.dt_s,
        &team.material,
        &team.constants,
        shared.tangent_ratio,
    );
    let mut batch = Batch::default();
    let tiles = Tiles::of(shared, me, goal);
    // The other workers' particles that the worker's own rows name as
    // partners: their words in the worker's copy are refreshed before each
    // pair pass (see `KinView`).
    let ghosts: Vec<usize> = {
        let range = &shared.ranges[me];
        let list = team.list;
        let mut ghosts: Vec<usize> = list.partners[list.offsets[range.start]..list.offsets[range.end]]
            .iter()
            .map(|&j| j as usize)
            .filter(|j| !range.contains(j))
            .collect();
        ghosts.sort_unstable();
        ghosts.dedup();
        ghosts
    };
    // The worker's particles that the other workers' rows name as partners:
    // published to the shared words after each pass that moves them.
    let exports: Vec<usize> = {
        let range = &shared.ranges[me];
        let list = team.list;
        let mut exports: Vec<usize> = shared
            .ranges
            .iter()
            .enumerate()
            .filter(|&(w, _)| w != me)
            .flat_map(|(_, r)| list.partners[list.offsets[r.start]..list.offsets[r.end]].iter())
            .map(|&j| j as usize)
            .filter(|j| range.contains(j))
            .collect();
        exports.sort_unstable();
        exports.dedup();
        exports
    };
    // The pairs of the worker's rows whose partner is another worker's
    // (published before the pair pass's barrier), and the other workers'
    // pairs whose partner is the worker's (copied after it): see
    // `Own::lines`.
    let (line_exports, line_imports): (Vec<usize>, Vec<usize>) = {
        let range = &shared.ranges[me];
        let list = team.list;
        let mine = list.offsets[range.start]..list.offsets[range.end];
        (0..list.partners.len())
            .filter(|&pair| mine.contains(&pair) != range.contains(&(list.partners[pair] as usize)))
            .partition(|pair| mine.contains(pair))
    };
    let mut pass_scratch = Box::<PassScratch>::default();
    let mut mark = std::time::Instant::now();
    // Whether the free chunks hold the next state (see `ChunkState::carried`).
    let mut carried = false;
    // Passes from the carried state so far (see `FreeSums`), and the
    // drifts of the first state of the free chunks' current block.
    let mut free_passes = 0;
    let mut block_drifts = 0;
    // Whether the worker steps its free chunks ahead at the barriers.
    let mut step_ahead = false;
    // A barrier's wait in a run's steps: while the others have not all
    // arrived, the worker steps its free chunks' next block ahead (see
    // `step_ahead_while_waiting`), once its free chunks have taken a block
    // (a tiled pass steps some chunks before its barrier, so not there).
    macro_rules! wait_stepping_ahead {
        () => {{
            if step_ahead && free_passes >= 1 {
                let range = own.range.clone();
                let next_block_drifts = block_drifts + FREE_BLOCK as u64;
                let PassScratch { chunk, padded, .. } = &mut *pass_scratch;
                let mut stepped = 0;
                let mut step = || {
                    let one = step_ahead_while_waiting(
                        team,
                        &range,
                        states,
                        free_sums,
                        (&mut *chunk, &mut *padded),
                        next_block_drifts,
                    );
                    stepped += u64::from(one);
                    one
                };
                if team.step_ahead_eagerly {
                    while step() {}
                    shared.barrier.wait();
                } else {
                    shared.barrier.wait_doing(step);
                }
                times.blocks_stepped_ahead += stepped;
            } else {
                shared.barrier.wait();
            }
        }};
    }
    loop {
        if at == Start::Drift {
            let moved = kick_and_drift(shared, own, clock.steps + 1);
            own.publish(team.kinematics, exports.iter().copied());
            store_f64(&shared.slots[me].moved_sq, moved);
            times.particle_ns += lap(&mut mark);
            shared.barrier.wait();
            times.wait_ns += lap(&mut mark);
            let moved = shared.slots.iter().map(|s| load_f64(&s.moved_sq)).fold(0.0, f64::max);
            if moved > 0.25 * skin * skin || team.list_stale {
                own.publish(team.kinematics, own.range.clone());
                own.publish_lines(team.pairs, team.list);
                prebuild(shared, me, times, moved, clock.steps);
                return (End::Rebuild { moved_sq: moved }, clock);
            }
        }
        at = Start::Drift;
        let mut drifted = false;
        for &g in &ghosts {
            own.kinematics[g] = team.kinematics.words_of(g);
        }

        // Pair forces.
        batch.pass += 1;
        // The particle pass's settings, and its stats over the parts it
        // goes in (see `Tiles`).
        let kick_after = !matches!(goal, Goal::Initial);
        let from_carried = carried.then_some(free_passes);
        // The drift ahead gives the positions of step n + 2 (the clock
        // counts step n + 1 after this pass).
        let drifts_ahead = clock.steps + 2;
        let keep = team.keep_every_pass || may_end_run(team, goal, &clock);
        let mut stats = ParticleStats::none();
        let pass = batch.pass;
        // One part of the particle pass: whole groups, so that each
        // group's kinetic energy is summed in slot order.
        macro_rules! particles {
            ($groups:expr) => {{
                let groups: Range<usize> = $groups;
                let chunks = groups.start * (GROUP / CHUNK)..(groups.end * (GROUP / CHUNK)).min(states.len());
                let part = particle_pass(
                    shared,
                    &law,
                    own,
                    states,
                    free_sums,
                    scratches,
                    (kick_after, drift_ahead, keep),
                    from_carried,
                    drifts_ahead,
                    pass,
                    chunks,
                    &mut pass_scratch,
                );
                stats.combine(&part);
            }};
        }
        let mut ready = 0;
        let mut tiles_done = 0;
        // The worker's own blocks of rows, in order; with tiles, each tile
        // is followed by the particles whose pairs are all done.
        let range = shared.ranges[me].clone();
        let block_rows = range.len().div_ceil(PAIR_BLOCKS).max(1);
        for block in 0..PAIR_BLOCKS {
            let first = (range.start + block * block_rows).min(range.end);
            let rows = first..(first + block_rows).min(range.end);
            let mut worst = (0.0f64, 0usize);
            let tile_rows = if tiles.is_some() { TILE_ROWS } else { rows.len().max(1) };
            let mut tile_start = rows.start;
            while tile_start < rows.end {
                let tile = tile_start..(tile_start + tile_rows).min(rows.end);
                tile_start = tile.end;
                let kin = KinView { words: own.kinematics };
                let (ratio, particle) = pair_pass(shared, &kin, own.lines, &law, &mut batch, tile);
                if ratio > worst.0 {
                    worst = (ratio, particle);
                }
                if let Some(t) = tiles.as_ref() {
                    tiles_done += 1;
                    times.pair_ns += lap(&mut mark);
                    while let Some((need, groups)) = t.order.get(ready) {
                        if *need >= tiles_done {
                            break;
                        }
                        particles!(groups.clone());
                        times.tiled_groups += groups.len() as u64;
                        ready += 1;
                    }
                    times.particle_ns += lap(&mut mark);
                }
            }
            if let Some(t) = tiles.as_ref() {
                // Tiles a block holds: the block's count, not the row count's.
                tiles_done = (block + 1) * t.per_block;
            }
            let slot = &shared.block_worst[me * PAIR_BLOCKS + block];
            store_f64(&slot[0], worst.0);
            slot[1].store(worst.1 as u64, RELAXED);
        }
        for &pair in &line_exports {
            // A line silent here and there already needs no copy.
            if own.lines[pair].flags() != 0 || team.pairs.flags(pair) != 0 {
                team.pairs.publish(pair, &own.lines[pair]);
            }
        }
        times.pair_ns += lap(&mut mark);
        if kick_after {
            times.listed_pair_steps += batch.listed;
            times.touching_pair_steps += batch.touching;
        }
        (batch.listed, batch.touching) = (0, 0);
        wait_stepping_ahead!();
        times.wait_ns += lap(&mut mark);
        for &pair in &line_imports {
            // A line that was silent and is still silent needs no copy.
            if own.lines[pair].flags() != 0 || team.pairs.flags(pair) != 0 {
                own.lines[pair] = team.pairs.line(pair);
            }
        }

        let (ratio, particle) = worst(
            shared
                .block_worst
                .iter()
                .map(|b| (load_f64(&b[0]), b[1].load(RELAXED) as usize)),
        );
        let particle = number(team, particle);
        // These are the forces of the step the particle pass completes (the
        // clock counts it there), or of the initial state.
        let this_step = clock.steps + u64::from(kick_after);
        if let Err(e) = check_overlap(team, this_step, ratio, particle) {
            catch_up_free(shared, own, states, free_sums, free_passes, block_drifts);
            publish_free(own, states, free_sums, carried);
            return (End::Failed(e), clock);
        }

        if carried && free_passes.is_multiple_of(FREE_BLOCK) {
            block_drifts = drifts_ahead;
            // The blocks stepped ahead are this pass's to take; the next
            // block's go from the first chunk again.
            free_sums.ahead_cursor = 0;
        }
        // Gather, plate, field, second half kick: the particles not done
        // after their tiles (all of them when not tiled).
        match tiles.as_ref() {
            Some(t) => {
                for (_, groups) in &t.order[ready..] {
                    particles!(groups.clone());
                }
            }
            None => particles!(0..own.range.len().div_ceil(GROUP)),
        }
        if kick_after {
            times.free_particle_steps += stats.free as u64;
            times.gathered_particle_steps += stats.gathered as u64;
        }
        own.publish(team.kinematics, exports.iter().copied());
        free_passes += usize::from(carried);
        if !carried && kick_after && drift_ahead {
            // The first pass has said which chunks are free.
            step_ahead =
                tiles.is_none() && own.range.len() <= STEP_AHEAD_MAX_SLOTS && free_sums.free.iter().any(|&free| free);
            if step_ahead {
                free_sums.with_ahead();
            }
        }
        carried = kick_after && drift_ahead;
        *passed = true;
        let slot = &shared.slots[me];
        store_f64(&slot.max_speed_sq, stats.max_speed_sq);
        slot.deposited.store(stats.deposited as u64, RELAXED);
        store_f64(&slot.wall_worst_ratio, stats.wall_worst.0);
        slot.wall_worst_particle.store(stats.wall_worst.1 as u64, RELAXED);
        slot.bad.store(stats.bad.map_or(0, |b| b as u64 + 1), RELAXED);
        store_f64(&slot.moved_sq, stats.moved_sq);
        times.particle_ns += lap(&mut mark);
        wait_stepping_ahead!();
        times.wait_ns += lap(&mut mark);
        if drift_ahead {
            drifted = true;
        }
        // Every way out of step n from here restores its full-step state.
        macro_rules! finish {
            ($end:expr) => {{
                if drifted {
                    catch_up_free(shared, own, states, free_sums, free_passes, block_drifts);
                    restore_full_step(own, states);
                }
                return ($end, clock);
            }};
        }
        // Every worker combines the slots in worker order, and the groups'
        // energies in slot order, so all agree.
        let kinetic = shared.group_kinetic.iter().map(load_f64).fold(0.0, |sum, e| sum + e);
        let mut max_speed_sq = 0.0f64;
        let mut deposited = 0usize;
        let mut bad = None;
        for s in &shared.slots {
            max_speed_sq = max_speed_sq.max(load_f64(&s.max_speed_sq));
            deposited += s.deposited.load(RELAXED) as usize;
            let b = s.bad.load(RELAXED);
            if bad.is_none() && b > 0 {
                bad = Some(b as usize - 1);
            }
        }
        let (wall_ratio, wall_particle) = worst(shared.slots.iter().map(|s| {
            (
                load_f64(&s.wall_worst_ratio),
                s.wall_worst_particle.load(RELAXED) as usize,
            )
        }));
        let wall_particle = number(team, wall_particle);
        let bad = bad.map(|slot| number(team, slot));
        if kick_after {
            clock.steps += 1;
            clock.time_s += team.constants.dt_s;
        }
        if let Err(e) = check_overlap(team, clock.steps, wall_ratio, wall_particle) {
            finish!(End::Failed(e));
        }
        if let Some(particle) = bad {
            finish!(End::Failed(DemError::Unstable {
                step: clock.steps,
                particle,
                reason: "its position or velocity is not a number".to_string(),
            }));
        }
        if kick_after && kinetic > team.kinetic_budget_j {
            finish!(End::EnergyBudget {
                step: clock.steps,
                kinetic_j: kinetic,
                budget_j: team.kinetic_budget_j,
            });
        }
        clock.kinetic_energy_j = kinetic;
        clock.max_speed_m_per_s = max_speed_sq.sqrt();
        clock.deposited = deposited;
        let (fixed_steps, report_every) = match goal {
            Goal::Initial | Goal::OneStep => finish!(End::Done(None)),
            Goal::Run {
                fixed_steps,
                report_every,
            } => (fixed_steps, report_every.max(1)),
        };

        // Run control, as every worker sees the same counters.
        let everyone_down = clock.deposited == team.radius.len();
        if everyone_down && clock.max_speed_m_per_s < team.constants.settle_speed {
            clock.calm_steps += 1;
        } else {
            clock.calm_steps = 0;
        }
        if clock.steps.is_multiple_of(report_every) {
            if let Some(r) = reporter.as_mut() {
                r.history.push(HistorySample {
                    time_s: clock.time_s,
                    kinetic_energy_j: clock.kinetic_energy_j,
                    max_speed_m_per_s: clock.max_speed_m_per_s,
                    deposited: clock.deposited,
                });
                (r.progress)(&Progress {
                    steps: clock.steps,
                    simulated_time_s: clock.time_s,
                    deposited: clock.deposited,
                    particles: team.radius.len(),
                    kinetic_energy_j: clock.kinetic_energy_j,
                    max_speed_m_per_s: clock.max_speed_m_per_s,
                    expected_fraction: (clock.time_s / team.constants.expected_time_s).min(1.0),
                    step_limit: fixed_steps,
                    settle_speed_m_per_s: team.constants.settle_speed,
                    calm_steps: clock.calm_steps,
                    settle_steps: team.settle_steps,
                    max_time_s: team.constants.max_time_s,
                });
                shared.cancelled.store(r.cancel.load(RELAXED), RELAXED);
            }
            times.particle_ns += lap(&mut mark);
            shared.barrier.wait();
            times.wait_ns += lap(&mut mark);
            if shared.cancelled.load(RELAXED) {
                finish!(End::Done(Some(RunStatus::Cancelled)));
            }
        }
        match fixed_steps {
            Some(limit) if clock.steps >= limit => finish!(End::Done(Some(RunStatus::StepsDone))),
            Some(_) => {}
            None => {
                if clock.calm_steps >= team.settle_steps {
                    finish!(End::Done(Some(RunStatus::Settled)));
                }
                if clock.time_s >= team.constants.max_time_s {
                    finish!(End::Done(Some(RunStatus::NotSettled)));
                }
            }
        }
        times.particle_ns += lap(&mut mark);
        // Step n + 1 goes on; its drift is done if it was drifted ahead.
        if drifted {
            let moved = shared.slots.iter().map(|s| load_f64(&s.moved_sq)).fold(0.0, f64::max);
            if moved > 0.25 * skin * skin || team.list_stale {
                catch_up_free(shared, own, states, free_sums, free_passes, block_drifts);
                publish_free(own, states, free_sums, carried);
                own.publish(team.kinematics, own.range.clone());
                own.publish_lines(team.pairs, team.list);
                prebuild(shared, me, times, moved, clock.steps);
                return (End::Rebuild { moved_sq: moved }, clock);
            }
            // As a build's exit without the build: every worker reads the
            // same step count, so all leave at the same step.
            if clock.steps >= team.resplit_at_step {
                catch_up_free(shared, own, states, free_sums, free_passes, block_drifts);
                publish_free(own, states, free_sums, carried);
                times.particle_ns += lap(&mut mark);
                return (End::Resplit, clock);
            }
            at = Start::Forces;
        }
    }
}

/// Whether the run may end with the step that the coming particle pass
/// completes, by reaching its goal rather than by failing: the checks
/// after the pass in [`steps`], made with the same operations on the same
/// counters before it (the step count, the simulated time, the calm
/// steps, and the report steps at which cancellation is read).
fn may_end_run(team: &Team<'_>, goal: Goal, clock: &Clock) -> bool {
    match goal {
        Goal::Initial | Goal::OneStep => true,
        Goal::Run {
            fixed_steps,
            report_every,
        } => {
            let step = clock.steps + 1;
            step.is_multiple_of(report_every.max(1))
                || fixed_steps.is_some_and(|limit| step >= limit)
                || clock.calm_steps + 1 >= team.settle_steps
                || clock.time_s + team.constants.dt_s >= team.constants.max_time_s
        }
    }
}

/// Puts the worker's particles back to their full-step state, which the
/// last particle pass left in the chunks' states.
fn restore_full_step(own: &mut Own<'_>, states: &[ChunkState]) {
    for (k, i) in own.range.clone().enumerate() {
        let (state, lane) = (&states[k / CHUNK], k % CHUNK);
        own.set_kinematics(i, 0, lane_of(&state.position, lane));
        own.set_kinematics(i, 1, lane_of(&state.velocity, lane));
        own.set_kinematics(i, 2, lane_of(&state.omega, lane));
    }
}

/// The particle number in a slot.
fn number(team: &Team<'_>, slot: usize) -> usize {
    team.list.order.get(slot).map_or(slot, |&i| i as usize)
}

/// The largest ratio, the first particle among equals (worker order is
/// index order).
fn worst(items: impl Iterator<Item = (f64, usize)>) -> (f64, usize) {
    items.fold((0.0, 0), |a, b| if b.0 > a.0 { b } else { a })
}

fn check_overlap(team: &Team<'_>, step: u64, ratio: f64, particle: usize) -> Result<(), DemError> {
    if ratio > team.max_overlap_fraction {
        return Err(DemError::Unstable {
            step,
            particle,
            reason: format!(
                "an overlap of {:.1} % of its radius exceeds the limit of {:.1} % (run.max_overlap_fraction)",
                100.0 * ratio,
                100.0 * team.max_overlap_fraction
            ),
        });
    }
    Ok(())
}

/// The first half kick and the drift of the worker's particles; returns
/// their largest squared displacement since the list was built.
fn kick_and_drift(shared: &Shared<'_>, own: &mut Own<'_>, drifts: u64) -> f64 {
    let team = &shared.team;
    let dt = team.constants.dt_s;
    let shift_y = team.drift.shift_y(drifts, dt);
    let half = 0.5 * dt;
    let mut moved = 0.0f64;
    for (k, i) in own.range.clone().enumerate() {
        let mut v = own.kinematics_of(i, 1);
        let mut w = own.kinematics_of(i, 2);
        kick(
            &mut v,
            &mut w,
            &own.force[k],
            &own.torque[k],
            team.inverse_mass[i],
            team.inverse_inertia[i],
            own.rolling[k],
            half,
        );
        let x = own.kinematics_of(i, 0);
        moved = moved.max(drift(team, own, i, x, v, w, shift_y));
    }
    moved
}

/// Drifts particle `i` from `x` over a step at its half-step velocity `v`
/// and stores position, velocity and spin; returns its squared displacement
/// since the list was built (zero for a particle the list does not know).
#[inline]
fn drift(team: &Team<'_>, own: &mut Own<'_>, i: usize, x: [f64; 3], v: [f64; 3], w: [f64; 3], shift_y: f64) -> f64 {
    let (sx, sz) = (team.constants.side_x_m, team.constants.side_z_m);
    let x = drifted(x, v, team.constants.dt_s, sx, sz);
    own.set_kinematics(i, 0, x);
    own.set_kinematics(i, 1, v);
    own.set_kinematics(i, 2, w);
    team.list
        .reference
        .get(i)
        .map_or(0.0, |&r| displacement_sq(x, r, shift_y, sx, sz))
}

/// `x` moved over `dt` at velocity `v`, wrapped back into the periodic box
/// (the drift of velocity Verlet; one particle or one lane of a chunk).
#[inline(always)]
fn drifted(x: [f64; 3], v: [f64; 3], dt: f64, side_x: f64, side_z: f64) -> [f64; 3] {
    [
        wrap(x[0] + dt * v[0], side_x),
        x[1] + dt * v[1],
        wrap(x[2] + dt * v[2], side_z),
    ]
}

/// The squared periodic distance from where the list was built to `x`,
/// less the common shift `shift_y` along y (see [`ReferenceDrift`]).
#[inline(always)]
fn displacement_sq(x: [f64; 3], reference: [f64; 3], shift_y: f64, side_x: f64, side_z: f64) -> f64 {
    let dx = periodic(x[0] - reference[0], side_x);
    let dy = (x[1] - reference[1]) - shift_y;
    let dz = periodic(x[2] - reference[2], side_z);
    dx * dx + dy * dy + dz * dz
}

/// Every listed pair's forces at the current positions (with the
/// half-step velocities), updating the contact histories. Returns the
/// largest overlap ratio and its row particle.
///
/// Pairs apart or only within van der Waals reach are done one by one;
/// touching pairs are collected into batches of [`lanes::LANES`] and their
/// contact law runs lane by lane (see [`lanes`]). Each pair's results are
/// its own, and the batches are drained in pair order, so the largest
/// overlap is found in the same order as one pair at a time.
fn pair_pass(
    shared: &Shared<'_>,
    kin: &KinView<'_>,
    lines: &mut [Line],
    law: &lanes::LawConstants,
    batch: &mut Batch,
    rows: Range<usize>,
) -> (f64, usize) {
    let team = &shared.team;
    let list = team.list;
    let material = team.material;
    let constants = team.constants;
    let mut worst = (0.0f64, 0usize);
    if let Some(uniform) = constants.uniform_pair {
        for lane in 0..lanes::LANES {
            lanes::set_pair_constants(&mut batch.input, lane, &uniform);
        }
    }
    // One loop over the rows' pairs, not a loop over rows and one over
    // each row's pairs: rows hold few pairs, and a short inner loop's exit
    // was a mispredicted branch a row.
    let pairs = list.offsets[rows.start]..list.offsets[rows.end];
    batch.listed += pairs.len() as u64;
    // The rows' owners and partners side by side, and the batch's length
    // in a local between drains: indexed, and through `batch`, both were
    // loaded, checked and stored again for every pair.
    let owners = &list.owners[pairs.clone()];
    let partners = &list.partners[pairs.clone()];
    let radius = team.radius;
    let mut len = batch.len;
    for (k, (&i, &j)) in owners.iter().zip(partners).enumerate() {
        let pair = pairs.start + k;
        // The partner a few pairs on: partners lie ahead in slot order by
        // up to a layer of cells, beyond L2 at N = 28000, and in no order
        // the hardware prefetcher follows.
        if let Some(&ahead) = partners.get(k + PARTNER_PREFETCH_DISTANCE) {
            kin.prefetch(ahead as usize);
        }
        let (i, j) = (i as usize, j as usize);
        let xi = kin.position(i);
        let ri = radius[i];
        let xj = kin.position(j);
        let rj = radius[j];
        let d = [
            periodic(xj[0] - xi[0], constants.side_x_m),
            xj[1] - xi[1],
            periodic(xj[2] - xi[2], constants.side_z_m),
        ];
        let distance_sq = dot(d, d);
        let reach = ri + rj + constants.vdw_cutoff_m;
        let apart = distance_sq >= reach * reach;
        let within_reach = !apart;
        let flags_before = lines[pair].flags();
        if material.hamaker_j <= 0.0 {
            // Without cohesion only a touching pair exerts a force, and a
            // pair apart needs no distance: queue every pair within reach
            // with its squared distance, and let the drain take the root
            // and decide whether it touches (see `drain_within_reach`).
            batch.pending.set(
                len & (lanes::LANES - 1),
                (pair, i, j),
                d,
                (distance_sq, 0.0),
                (ri, rj),
                flags_before,
            );
            len += usize::from(within_reach);
            if apart && flags_before != 0 {
                lines[pair] = Line::SILENT;
            }
            if len == lanes::LANES {
                batch.len = len;
                drain_within_reach(shared, kin, lines, law, batch, &mut worst);
                len = batch.len;
            }
            continue;
        }
        let distance = distance_sq.sqrt();
        let gap = distance - ri - rj;
        let touching = within_reach && gap < 0.0;
        // Branch-free on purpose: whether a pair is apart, within van
        // der Waals reach or touching is a coin toss in a packing, and
        // mispredicted branches were the pair pass's largest cost. Every
        // pair is written as if it were not touching (its history left
        // alone, see `PairRecords`); a touching one is also queued, with
        // whether it touched before, and written in full when its batch
        // is drained.
        batch.pending.set(
            len & (lanes::LANES - 1),
            (pair, i, j),
            d,
            (distance, gap),
            (ri, rj),
            flags_before,
        );
        len += usize::from(touching);
        if material.hamaker_j > 0.0 {
            let mut force_on_i = [0.0; 3];
            if within_reach && !touching && gap < constants.vdw_cutoff_m {
                mark_pushed(shared, i, j, batch.pass);
                let normal = scale(d, 1.0 / distance);
                let attraction =
                    forces::vdw_spheres(material.hamaker_j, ri, rj, gap.max(material.minimum_separation_m));
                force_on_i = scale(normal, attraction);
            }
            let line = Line::of(&PairOutput {
                force_i: force_on_i,
                twist: [0.0; 3],
                normal_abs: 0.0,
                active: within_reach,
                touching: false,
            });
            lines[pair] = line;
        } else if !touching && flags_before != 0 {
            // Without cohesion a pair not touching exerts nothing. A line
            // already silent stays as it is (all zeros), and a touching
            // pair's line is written whole when its batch is drained, so
            // only a pair that has just come apart is written here: seven
            // stores fewer for every other pair, and a branch that almost
            // always goes the same way (pairs rarely change state).
            lines[pair] = Line::SILENT;
        }
        if len == lanes::LANES {
            batch.len = len;
            drain(shared, kin, lines, law, batch, &mut worst);
            len = batch.len;
        }
    }
    batch.len = len;
    if material.hamaker_j <= 0.0 {
        drain_within_reach(shared, kin, lines, law, batch, &mut worst);
    } else {
        drain(shared, kin, lines, law, batch, &mut worst);
    }
    worst
}

/// The drain of a pass without cohesion, whose batch holds every pair
/// within reach with its squared distance in `distance`: takes the root
/// and the gap exactly as the screening of a cohesive pass does, keeps the
/// pairs that touch, in order, and silences any other (a pair whose
/// squared distance rounds below the sum of radii but whose gap does not).
fn drain_within_reach(
    shared: &Shared<'_>,
    kin: &KinView<'_>,
    lines: &mut [Line],
    law: &lanes::LawConstants,
    batch: &mut Batch,
    worst: &mut (f64, usize),
) {
    let n = batch.len.min(lanes::LANES);
    let p = &mut batch.pending;
    // Lane by lane over the whole batch, so that the roots run in vector
    // registers; lanes past `n` hold stale values, computed on and ignored.
    let mut touching = 0u32;
    for l in 0..lanes::LANES {
        p.distance[l] = p.distance[l].sqrt();
        p.gap[l] = p.distance[l] - p.ri[l] - p.rj[l];
        touching |= u32::from(p.gap[l] < 0.0) << l;
    }
    let all = (1u32 << n) - 1;
    // Without cohesion the reach is the sum of radii, so a pair within it
    // almost always touches: the rare one that does not is taken out, the
    // others keeping their order.
    if touching & all != all {
        let mut kept = 0;
        for k in 0..n {
            if touching >> k & 1 != 0 {
                p.move_lane(k, kept);
                kept += 1;
            } else if p.flags_before[k] != 0 {
                lines[p.pair[k]] = Line::SILENT;
            }
        }
        batch.len = kept;
    }
    drain(shared, kin, lines, law, batch, worst);
}

/// Marks slots `i` and `j`, a pair that exerts a force, as pushed or
/// pulled at `pass` (see [`Batch::pass`]). Only the low 32 bits are kept:
/// a stale mark that matches after 2^32 passes only makes a particle
/// gather lines that are all zeros, which changes no sum.
#[inline(always)]
fn mark_pushed(shared: &Shared<'_>, i: usize, j: usize, pass: u64) {
    shared.pushed_at[i].store(pass as u32, RELAXED);
    shared.pushed_at[j].store(pass as u32, RELAXED);
}

/// Which of the `CHUNK` slots from `first` were pushed or pulled at `pass`
/// (see [`mark_pushed`]), one bit a lane; none past the last chunk.
#[inline]
fn pushed_lanes(shared: &Shared<'_>, first: usize, pass: u64) -> u32 {
    const { assert!(CHUNK <= 32) };
    let mut mask = 0u32;
    if let Some(marks) = shared.pushed_at.get(first..first + CHUNK) {
        for (lane, mark) in marks.iter().enumerate() {
            mask |= u32::from(mark.load(RELAXED) == pass as u32) << lane;
        }
    }
    mask
}

/// How many pairs ahead the pair pass asks for a partner's kinematics.
const PARTNER_PREFETCH_DISTANCE: usize = 16;

/// The pairs waiting for a batch, lane by lane (arrays of lanes, not an
/// array of pairs, so that the drains' arithmetic on them runs in vector
/// registers: as an array of pairs, the drain copied each pair whole and
/// took its root, its reciprocal and its overlap ratio one lane at a time).
#[derive(Clone, Copy, Default)]
struct Pending {
    pair: [usize; lanes::LANES],
    i: [usize; lanes::LANES],
    j: [usize; lanes::LANES],
    /// `x_j - x_i`, periodic [m].
    d: [[f64; lanes::LANES]; 3],
    /// The distance [m] (in a pass without cohesion, its square until
    /// [`drain_within_reach`] takes the root).
    distance: [f64; lanes::LANES],
    /// Surface gap, negative [m].
    gap: [f64; lanes::LANES],
    /// The two radii [m], as the screening loaded them.
    ri: [f64; lanes::LANES],
    rj: [f64; lanes::LANES],
    /// Its line's flags word as the last step left it (whether it touched
    /// then, so that its history counts).
    flags_before: [u64; lanes::LANES],
}

impl Pending {
    #[inline(always)]
    fn set(
        &mut self,
        lane: usize,
        (pair, i, j): (usize, usize, usize),
        d: [f64; 3],
        (distance, gap): (f64, f64),
        (ri, rj): (f64, f64),
        flags_before: u64,
    ) {
        self.pair[lane] = pair;
        self.i[lane] = i;
        self.j[lane] = j;
        for (row, value) in self.d.iter_mut().zip(d) {
            row[lane] = value;
        }
        self.distance[lane] = distance;
        self.gap[lane] = gap;
        self.ri[lane] = ri;
        self.rj[lane] = rj;
        self.flags_before[lane] = flags_before;
    }

    /// Copies lane `from` into lane `to`.
    fn move_lane(&mut self, from: usize, to: usize) {
        self.pair[to] = self.pair[from];
        self.i[to] = self.i[from];
        self.j[to] = self.j[from];
        for row in &mut self.d {
            row[to] = row[from];
        }
        self.distance[to] = self.distance[from];
        self.gap[to] = self.gap[from];
        self.ri[to] = self.ri[from];
        self.rj[to] = self.rj[from];
        self.flags_before[to] = self.flags_before[from];
    }
}

#[derive(Default)]
struct Batch {
    pending: Pending,
    len: usize,
    /// The pair passes of the segment so far, this one included: every
    /// worker counts the same. A pair that exerts a force (touching, or
    /// within van der Waals range) writes it to its two particles' slots
    /// in [`Shared::pushed_at`], and a particle that does not find it there
    /// gathers nothing: every line of its pairs is then zeros (see
    /// [`PairRecords::output`]), whose sum is the +0 it starts from. In a
    /// falling cloud most particles with listed pairs have none that touch
    /// (97 % of the gathering chunk-steps of the benchmark fall at
    /// N = 28000, half at N = 3500), and their gather read a line of zeros
    /// for each, scattered. Marked by chunk, a chunk with one particle
    /// pushed gathered all sixteen; marked by particle, the benchmark
    /// fall's particle pass costs about 6 % less against the pair pass
    /// (thirty-first session, data/bench/dem-timing.txt), and the bed, whose
    /// particles are all pushed, the same.
    pass: u64,
    /// Pairs screened and pairs drained since the counts were last taken
    /// into [`PhaseTimes`].
    listed: u64,
    touching: u64,
    input: lanes::ContactInputs,
    output: lanes::ContactOutputs,
    /// The first seven words of each drained pair's line (see [`drain`]).
    words: [[f64; lanes::LANES]; 7],
}

/// Runs the contact law of the batch's pairs and stores their outputs, in
/// pair order.
fn drain(
    shared: &Shared<'_>,
    kin: &KinView<'_>,
    lines: &mut [Line],
    law: &lanes::LawConstants,
    batch: &mut Batch,
    worst: &mut (f64, usize),
) {
    let n = batch.len.min(lanes::LANES);
    if n == 0 {
        return;
    }
    batch.touching += n as u64;
    let team = &shared.team;
    let records = team.pairs;
    let material = team.material;
    let constants = team.constants;
    let pull_weight = net_weight(material.rolling_load);
    let p = &batch.pending;
    let input = &mut batch.input;
    // What is arithmetic on the pairs' own values, lane by lane over the
    // whole batch (lanes past `n` compute on stale values, ignored).
    for l in 0..lanes::LANES {
        let inverse = 1.0 / p.distance[l];
        for k in 0..3 {
            input.normal[k][l] = p.d[k][l] * inverse;
        }
        input.overlap[l] = -p.gap[l];
    }
    for lane in 0..n {
        let (i, j) = (p.i[lane], p.j[lane]);
        let (ri, rj) = (p.ri[lane], p.rj[lane]);
        let (vi, vj) = (kin.velocity(i), kin.velocity(j));
        let (wi, wj) = (kin.omega(i), kin.omega(j));
        let history = records.history(p.pair[lane], p.flags_before[lane] & TOUCHING_FLAG != 0);
        for k in 0..3 {
            input.velocity_difference[k][lane] = vi[k] - vj[k];
            input.spin[k][lane] = ri * wi[k] + rj * wj[k];
            input.history[k][lane] = history[k];
        }
        // Uniform constants are in every lane already (see `pair_pass`).
        if constants.uniform_pair.is_none() {
            let constants_of_pair = super::PairConstants::of_pair(ri, rj, team.mass[i], team.mass[j], &constants);
            lanes::set_pair_constants(input, lane, &constants_of_pair);
        }
    }
    lanes::pair_contacts(&batch.input, law, &mut batch.output);
    let input = &batch.input;
    let output = &batch.output;
    // The largest overlap ratio: every lane's at once, and the lanes looked
    // at one by one, in order, only when one of them beats the worst so far
    // (a few times a pass). The same ratios and the same first particle
    // to reach the largest as one lane at a time.
    let mut ratio = [0.0; lanes::LANES];
    let mut beaten = false;
    for (l, ratio) in ratio.iter_mut().enumerate() {
        *ratio = input.overlap[l] / p.ri[l].min(p.rj[l]);
        beaten |= (l < n) & (*ratio > worst.0);
    }
    if beaten {
        for (&ratio, &i) in ratio[..n].iter().zip(&p.i) {
            if ratio > worst.0 {
                *worst = (ratio, i);
            }
        }
    }
    // The van der Waals pull of the pairs within its cut-off, one at a
    // time (a pass with cohesion only); zero for the others.
    let mut attraction = [0.0; lanes::LANES];
    let mut pulled = [false; lanes::LANES];
    if material.hamaker_j > 0.0 {
        for lane in 0..n {
            let gap = p.gap[lane];
            if gap < constants.vdw_cutoff_m {
                let (ri, rj) = (p.ri[lane], p.rj[lane]);
                attraction[lane] =
                    forces::vdw_spheres(material.hamaker_j, ri, rj, gap.max(material.minimum_separation_m));
                pulled[lane] = true;
            }
        }
    }
    // Each line's words, lane by lane over the whole batch: the operations
    // of one pair at a time, `n F_vdw - n F_n + F_t` (from +0 where no
    // pull acts), `n x F_t` and `|F_n - w F_vdw|`.
    let words = &mut batch.words;
    for l in 0..lanes::LANES {
        let normal = [input.normal[0][l], input.normal[1][l], input.normal[2][l]];
        let normal_force = output.normal_force[l];
        let tangential = [
            output.tangential[0][l],
            output.tangential[1][l],
            output.tangential[2][l],
        ];
        let twist = cross(normal, tangential);
        for k in 0..3 {
            let pull = if pulled[l] { normal[k] * attraction[l] } else { 0.0 };
            words[k][l] = pull - normal[k] * normal_force + tangential[k];
            words[3 + k][l] = twist[k];
        }
        words[6][l] = (normal_force - pull_weight * attraction[l]).abs();
    }
    let touching = f64::from_bits(ACTIVE_FLAG | TOUCHING_FLAG);
    for lane in 0..n {
        let pair = p.pair[lane];
        records.set_history(
            pair,
            [
                output.history[0][lane],
                output.history[1][lane],
                output.history[2][lane],
            ],
        );
        mark_pushed(shared, p.i[lane], p.j[lane], batch.pass);
        lines[pair] = Line(std::array::from_fn(|k| words.get(k).map_or(touching, |row| row[lane])));
    }
    batch.len = 0;
}

/// The weight of the van der Waals pull in the rolling-friction load
/// `|F_n - w F_vdw|` of Eq. 2.23: 0 for the contact force, 1 for the net
/// force. A weight rather than a branch, so that the drains' loops stay
/// straight; `x - 0 * a` is `x` bit for bit for finite `a`.
#[inline]
fn net_weight(load: RollingLoad) -> f64 {
    match load {
        RollingLoad::Contact => 0.0,
        RollingLoad::Net => 1.0,
    }
}

/// What one worker's particle pass measured.
struct ParticleStats {
    max_speed_sq: f64,
    deposited: usize,
    wall_worst: (f64, usize),
    bad: Option<usize>,
    /// Largest squared displacement since the list was built, after the
    /// drift of the next step (zero when not drifted ahead).
    moved_sq: f64,
    /// Particles stepped on the free path, and in chunks that gathered.
    free: usize,
    gathered: usize,
}

impl ParticleStats {
    fn none() -> ParticleStats {
        ParticleStats {
            max_speed_sq: 0.0,
            deposited: 0,
            wall_worst: (0.0, 0),
            bad: None,
            moved_sq: 0.0,
            free: 0,
            gathered: 0,
        }
    }

    /// Adds the stats of other particles, with the answers one pass over
    /// all of them in slot order would give, whatever the order the parts
    /// come in: the largest plate overlap is the first in slot order among
    /// equals, as is the first particle not finite.
    fn combine(&mut self, other: &ParticleStats) {
        self.max_speed_sq = self.max_speed_sq.max(other.max_speed_sq);
        self.deposited += other.deposited;
        let (ratio, slot) = other.wall_worst;
        let equal = ratio.partial_cmp(&self.wall_worst.0) == Some(std::cmp::Ordering::Equal);
        if ratio > self.wall_worst.0 || (equal && ratio > 0.0 && slot < self.wall_worst.1) {
            self.wall_worst = other.wall_worst;
        }
        self.bad = match (self.bad, other.bad) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        self.moved_sq = self.moved_sq.max(other.moved_sq);
        self.free += other.free;
        self.gathered += other.gathered;
    }
}

/// What the particle pass works in besides the chunks' states, made once a
/// segment: a pass goes in several parts a step (see [`Tiles`]), and
/// making these for each part cost the benchmark fall at N = 3500 about
/// a sixth. Each part starts from whatever the last left, as each chunk
/// of a part does: every value is written before it is read.
#[derive(Default)]
struct PassScratch {
    chunk: Chunk,
    plate: PlateBatch,
    padded: PaddedProps,
}

/// Particles the particle pass takes at a time.
const CHUNK: usize = 16;

/// Slots per partial sum of the kinetic energy, and the step of the
/// workers' range boundaries: a multiple of [`CHUNK`]. Every worker reads
/// each group's sum each step, so groups of one chunk would move four
/// times the cache lines between the cores; with 64 a boundary still lands
/// within 2 % of a worker's share at N = 3500.
const GROUP: usize = 64;

/// One lane's vector of a chunk's three component arrays.
#[inline(always)]
fn lane_of(a: &[[f64; CHUNK]; 3], lane: usize) -> [f64; 3] {
    [a[0][lane], a[1][lane], a[2][lane]]
}

/// One chunk of particles' state after a particle pass, lane by lane
/// (struct of arrays), kept from one pass to the next: the pass leaves it
/// here instead of copying it out a particle at a time (those copies were
/// a third of the pass in a dilute cloud). It is the full-step state while
/// the shared kinematics hold the next step's drift (see [`steps`]), and
/// the forces the segment hands back. A chunk that is not free has it only
/// from the last pass that kept it (see [`Team::keep_every_pass`]); the
/// passes in between work in a scratch state.
#[derive(Clone, Default)]
struct ChunkState {
    /// Position, velocity, spin: at the step's start, then at its end.
    position: [[f64; CHUNK]; 3],
    velocity: [[f64; CHUNK]; 3],
    omega: [[f64; CHUNK]; 3],
    /// Force and torque: pairs and plate, then the field added.
    force: [[f64; CHUNK]; 3],
    torque: [[f64; CHUNK]; 3],
    rolling: [f64; CHUNK],
    /// Touching pairs and plate.
    contacts: [u32; CHUNK],
    /// A chunk of free particles (see [`NeighbourList::free`]) keeps
    /// the next step's position, velocity and spin here, instead of in the
    /// shared kinematics, which nobody else reads for it until the segment
    /// ends ([`publish_free`]).
    carried: [[[f64; CHUNK]; 3]; 3],
    /// Once a pass of a free chunk from its carried state has asked,
    /// whether it may turn: that does not change until the segment ends (a
    /// free particle's spin keeps its bits, or loses a zero's sign, and the
    /// turning path gives a spin of zero the same bits as the still one).
    free_turns: Option<bool>,
    /// A free chunk's carried state at the first step of its block (see
    /// [`FreeSums`]); a still chunk keeps no spins here (see [`copy_carried`]).
    block_start: [[[f64; CHUNK]; 3]; 3],
}

impl ChunkState {
    /// Copies what the segment reads again of a pass that may be its last:
    /// the full-step state ([`restore_full_step`]) and the sums the worker
    /// hands back ([`worker`]).
    #[inline]
    fn keep_into(&self, kept: &mut ChunkState) {
        kept.position = self.position;
        kept.velocity = self.velocity;
        kept.omega = self.omega;
        kept.force = self.force;
        kept.torque = self.torque;
        kept.rolling = self.rolling;
        kept.contacts = self.contacts;
    }
}

/// The scratch states a worker's particle pass works in for the chunks
/// that are not free, in turn (see [`particle_pass`]). Two, so that
/// consecutive chunks do not use the same addresses; whether that matters
/// was not measured apart from the rest.
const SCRATCHES: usize = 2;

/// Steps a free chunk takes in one visit: see [`FreeSums`].
const FREE_BLOCK: usize = 8;

/// A free chunk in a run meets nothing and nobody reads its state until
/// the segment ends, so it takes [`FREE_BLOCK`] steps at one visit, while
/// its state is in L1, instead of one a visit (at N = 28000 the chunks'
/// state outgrows L2, and a free particle-step cost 13-15 ns against 8-9 ns
/// at N = 3500). What the steps between visits need of it is kept per
/// step: its lanes' kinetic energies (the run sums them in slot order, so
/// the history keeps its bits), its largest speed and displacement, and its
/// first lane that is not finite. A segment that ends inside a block (a
/// list build, a stop, a failure) redoes the chunk's steps from the state
/// at the block's start up to the step it ended on ([`catch_up_free`]).
///
/// These sums, and whether each chunk is free, are kept apart from the
/// chunks' states, by the step's place in the block and then by chunk: a
/// step between visits reads consecutive chunks' values one after another
/// and no chunk's state. (Kept in the states, 5.6 KB apart, the first load
/// of each chunk's was 9 % of a fall's samples at N = 28000, and its energies
/// 4 %: one cache miss each a chunk and step.)
struct FreeSums {
    /// Whether each chunk is free in this segment (set by its first pass).
    free: Vec<bool>,
    /// The current block's sums.
    block: BlockSums,
    /// The next block's, for the chunks that stepped it ahead while their
    /// worker waited at a barrier (see [`step_ahead_while_waiting`]):
    /// those chunks are marked in `ahead_done`, and their carried state at
    /// the next block's start is kept in `ahead_start` (their carried state
    /// itself is then at the next block's end).
    ahead: BlockSums,
    ahead_start: Vec<[[[f64; CHUNK]; 3]; 3]>,
    ahead_done: Vec<bool>,
    /// The first chunk that may not have stepped its next block ahead yet.
    ahead_cursor: usize,
}

/// Each step's sums of a block of free chunks, by the step's place in the
/// block and then by chunk (see [`FreeSums`]).
struct BlockSums {
    kinetic: [Vec<[f64; CHUNK]>; FREE_BLOCK],
    speed_sq: [Vec<f64>; FREE_BLOCK],
    moved_sq: [Vec<f64>; FREE_BLOCK],
    /// The first lane not finite, plus one; 0 when all are.
    bad: [Vec<u8>; FREE_BLOCK],
}

impl BlockSums {
    fn new(chunks: usize) -> BlockSums {
        BlockSums {
            kinetic: std::array::from_fn(|_| vec![[0.0; CHUNK]; chunks]),
            speed_sq: std::array::from_fn(|_| vec![0.0; chunks]),
            moved_sq: std::array::from_fn(|_| vec![0.0; chunks]),
            bad: std::array::from_fn(|_| vec![0; chunks]),
        }
    }
}

impl FreeSums {
    fn new(chunks: usize) -> FreeSums {
        FreeSums {
            free: vec![false; chunks],
            block: BlockSums::new(chunks),
            // Made only for a worker that steps ahead (`with_ahead`): a
            // segment's scratch is made afresh, and a fall has hundreds.
            ahead: BlockSums::new(0),
            ahead_start: Vec::new(),
            ahead_done: vec![false; chunks],
            ahead_cursor: 0,
        }
    }

    /// Makes the buffers of the blocks stepped ahead.
    fn with_ahead(&mut self) {
        let chunks = self.free.len();
        self.ahead = BlockSums::new(chunks);
        self.ahead_start = vec![[[[0.0; CHUNK]; 3]; 3]; chunks];
    }

    /// Makes chunk `c`'s block stepped ahead the current one: its sums.
    fn take_ahead(&mut self, c: usize) {
        let (block, ahead) = (&mut self.block, &self.ahead);
        for step in 0..FREE_BLOCK {
            block.kinetic[step][c] = ahead.kinetic[step][c];
            block.speed_sq[step][c] = ahead.speed_sq[step][c];
            block.moved_sq[step][c] = ahead.moved_sq[step][c];
            block.bad[step][c] = ahead.bad[step][c];
        }
        self.ahead_done[c] = false;
    }
}

/// One chunk's scratch, lane by lane: what the per-particle part of the
/// pass gives beside [`ChunkState`] and [`Props`].
#[derive(Default)]
struct Chunk {
    /// Local imposed field [V/m].
    field: [f64; CHUNK],
    /// Plate overlap over radius.
    wall_overlap_ratio: [f64; CHUNK],
    kinetic: [f64; CHUNK],
    speed_sq: [f64; CHUNK],
    finite: [bool; CHUNK],
    /// After the drift ahead: the next step's position, velocity and spin,
    /// and the squared displacement since the list was built.
    next: [[[f64; CHUNK]; 3]; 3],
    moved_sq: [f64; CHUNK],
}

/// Per particle: gathers the pair forces (its rows as i, the transpose as
/// j, each sorted by particle number), adds the plate and the field, and,
/// when `kick_after`, gives the second half kick (and, when `drift_ahead`,
/// the next step's first half kick and drift).
///
/// The particles go in chunks of [`CHUNK`]. The gather and the plate
/// contact, irregular and branchy, are done one particle at a time; the
/// field, the kicks, the energies and the drift are straight-line
/// arithmetic, done lane by lane over the chunk's arrays so that they
/// vectorise (one particle at a time, they were most of the pass in a
/// dilute cloud). Each particle's operations, and the order of the sums
/// over particles, are those of one particle at a time, so the bits are
/// the same. `carried` is, when the free chunks hold the next state, how
/// many passes of the segment have started from it before this one.
///
/// It steps the worker's `chunks` (indices from its first, starting on a
/// group boundary and ending on one or at the range's end): all of them,
/// or one of the parts a tiled pass goes in (see [`Tiles`]).
#[allow(clippy::too_many_arguments)]
fn particle_pass(
    shared: &Shared<'_>,
    law: &lanes::LawConstants,
    own: &mut Own<'_>,
    states: &mut [ChunkState],
    sums: &mut FreeSums,
    scratches: &mut [ChunkState; SCRATCHES],
    (kick_after, drift_ahead, keep): (bool, bool, bool),
    carried: Option<usize>,
    drifts_ahead: u64,
    pass: u64,
    chunks: Range<usize>,
    pass_scratch: &mut PassScratch,
) -> ParticleStats {
    let team = &shared.team;
    let mut stats = ParticleStats::none();
    let PassScratch { chunk, plate, padded } = pass_scratch;
    let lanes = Lanes::of(team, drifts_ahead);
    let range = own.range.clone();
    debug_assert!((chunks.start * CHUNK).is_multiple_of(GROUP));
    let mut start = range.start + chunks.start * CHUNK;
    let mut group_kinetic = 0.0;
    // The next chunk's first slot and its pushed lanes, read for its prefetch.
    let mut next_pushed = (usize::MAX, 0u32);
    // A chunk that is not free works in a scratch state, which stays in
    // L1, and copies it into its own only when the pass keeps its state
    // (see `Team::keep_every_pass`): nothing reads it back otherwise. At
    // N = 28000 the chunks' states (4.4 KB a chunk, 7.7 MB on one thread)
    // are beyond L2, and every pass wrote 2.1 KB of each in place. On the
    // benchmark bed at N = 28000, 2 threads, copying every pass's scratch
    // into the state cost 22 % against copying none (same build, 6 pairs
    // of runs), and this gave 1.056 over writing in place (16 pairs).
    let first_chunk = chunks.start;
    let states = &mut states[chunks];
    for k in 0..states.len() {
        let c = k + first_chunk;
        // A free chunk's block reads the next chunk's carried state soon,
        // and no prefetcher follows states 4.4 KB apart across pages.
        if let (Some(passes), Some(next)) = (carried, states.get(k + 1))
            && passes.is_multiple_of(FREE_BLOCK)
            && sums.free.get(c + 1) == Some(&true)
        {
            prefetch_block_state(next);
        }
        let state = &mut states[k];
        let scratch = &mut scratches[c % SCRATCHES];
        let len = (range.end - start).min(CHUNK);
        // A free chunk in a run keeps its next state to itself.
        if carried.is_none() {
            sums.free[c] = kick_after && drift_ahead && chunk_is_free(team, start, len);
            state.free_turns = None;
        }
        let free = sums.free[c];
        if let Some(passes) = carried.filter(|_| free) {
            // A free chunk steps a block ahead at the block's first step,
            // and then gives each step's sums, in the other loop's order
            // (it has no contacts, no plate and no shared stores).
            stats.free += len;
            let offset = passes % FREE_BLOCK;
            if offset == 0 {
                let still = !free_turns(state, len);
                if sums.ahead_done[c] {
                    // Stepped ahead while the worker waited: the same
                    // steps, already taken.
                    copy_carried(&mut state.block_start, &sums.ahead_start[c], still);
                    sums.take_ahead(c);
                } else {
                    let ChunkState {
                        carried, block_start, ..
                    } = state;
                    copy_carried(block_start, carried, still);
                    advance_free(
                        team,
                        drifts_ahead,
                        (c, start, len),
                        chunk,
                        state,
                        &mut sums.block,
                        padded,
                        FREE_BLOCK,
                    );
                }
            }
            let bad = sums.block.bad[offset][c];
            if stats.bad.is_none() && bad > 0 {
                stats.bad = Some(start + usize::from(bad) - 1);
            }
            for kinetic in &sums.block.kinetic[offset][c][..len] {
                group_kinetic += kinetic;
            }
            stats.max_speed_sq = stats.max_speed_sq.max(sums.block.speed_sq[offset][c]);
            stats.moved_sq = stats.moved_sq.max(sums.block.moved_sq[offset][c]);
        } else {
            // The pair pass is over for every chunk of this part, so a next
            // chunk within it has its final marks, kept for its turn (past
            // the part's end they only steer a prefetch, a hint).
            let next = pushed_lanes(shared, start + len, pass);
            if next != 0 {
                prefetch_lines_ahead(team, own.lines, start + len, range.end, next);
            }
            let pushed = if next_pushed.0 == start {
                next_pushed.1
            } else {
                pushed_lanes(shared, start, pass)
            };
            next_pushed = (start + len, next);
            stats.gathered += if pushed != 0 { len } else { 0 };
            let work = if free {
                &mut *state
            } else {
                // The lanes past a short chunk's end start from zeros, as
                // in a chunk's own state, not from another chunk's values.
                if len < CHUNK {
                    *scratch = ChunkState::default();
                }
                &mut *scratch
            };
            gather_and_plate(shared, law, plate, own, (start, len, pushed), chunk, work);
            let turns = turning(work, len);
            let props = Props::of(team, start, padded);
            // A chunk that works in a scratch state and does not keep it
            // needs of its full-step state only what the drift ahead reads.
            let full_step = free || keep || !(kick_after && drift_ahead);
            lanes.advance(kick_after, drift_ahead, turns, (false, full_step), chunk, work, &props);
            if free {
                work.carried = chunk.next;
            }
            // The chunk's words as one slice: through `own`, each store
            // loaded the vector's pointer and length again and checked.
            let chunk_words = &mut own.kinematics[start..start + len];
            for (lane, words) in chunk_words.iter_mut().enumerate() {
                let i = start + lane;
                let c = &*chunk;
                if kick_after && !drift_ahead {
                    words[3..6].copy_from_slice(&lane_of(&work.velocity, lane));
                    words[6..9].copy_from_slice(&lane_of(&work.omega, lane));
                }
                if stats.bad.is_none() && !c.finite[lane] {
                    stats.bad = Some(i);
                }
                group_kinetic += c.kinetic[lane];
                stats.max_speed_sq = stats.max_speed_sq.max(c.speed_sq[lane]);
                stats.deposited += usize::from(work.contacts[lane] > 0);
                if c.wall_overlap_ratio[lane] > stats.wall_worst.0 {
                    stats.wall_worst = (c.wall_overlap_ratio[lane], i);
                }
                if kick_after && drift_ahead {
                    if !free {
                        for (field, values) in c.next.iter().enumerate() {
                            words[3 * field..3 * field + 3].copy_from_slice(&lane_of(values, lane));
                        }
                    }
                    stats.moved_sq = stats.moved_sq.max(c.moved_sq[lane]);
                }
            }
            if !free && keep {
                scratch.keep_into(state);
            }
        }
        start += len;
        if start.is_multiple_of(GROUP) || start == range.end {
            store_f64(&shared.group_kinetic[(start - 1) / GROUP], group_kinetic);
            group_kinetic = 0.0;
        }
    }
    stats
}

/// Asks the cache for each pair line that the next chunk's gather will
/// read, from `start` (up to `end`): those of its `pushed` lanes. A gather
/// reads its partners' lines in no order the hardware prefetcher follows,
/// and once the lines outgrow L2 (N = 28000 on one thread) its first load
/// of each was 29 % of the step loop's samples on the benchmark bed. A
/// prefetch is a hint: it changes no value.
#[inline]
fn prefetch_lines_ahead(team: &Team<'_>, lines: &[Line], start: usize, end: usize, pushed: u32) {
    let list = team.list;
    let stop = (start + CHUNK).min(end);
    let offsets = &list.partner_offsets;
    if start >= stop || offsets.len() <= stop {
        return;
    }
    // Only the lines the particles gather as partner, which lie scattered:
    // those of their own rows lie in sequence, which the hardware
    // prefetcher follows (asking for them as well cost the benchmark bed
    // 3 %, thirty-seventh session). A whole chunk pushed (a packing) in
    // one loop: a test a particle cost the benchmark bed's particle pass
    // about 12 % (thirty-first session).
    if pushed == u32::MAX >> (32 - CHUNK) {
        for &pair in &list.by_partner[offsets[start]..offsets[stop]] {
            prefetch(&lines[pair as usize]);
        }
        return;
    }
    for i in start..stop {
        if pushed >> (i - start) & 1 == 0 {
            continue;
        }
        for &pair in &list.by_partner[offsets[i]..offsets[i + 1]] {
            prefetch(&lines[pair as usize]);
        }
    }
}

/// Advances a free chunk `steps` steps from its carried state, keeping
/// each step's sums (see [`FreeSums`]): the operations of as
/// many passes, so the bits are theirs.
#[allow(clippy::too_many_arguments)]
fn advance_free(
    team: &Team<'_>,
    first_drifts: u64,
    (c, start, len): (usize, usize, usize),
    chunk: &mut Chunk,
    state: &mut ChunkState,
    sums: &mut BlockSums,
    padded: &mut PaddedProps,
    steps: usize,
) {
    let turns = free_turns(state, len);
    let props = Props::of(team, start, padded);
    for step in 0..steps {
        free_chunk(team, len, chunk, state);
        let lanes = Lanes::of(team, first_drifts + step as u64);
        lanes.advance(true, true, turns, (true, step + 1 == steps), chunk, state, &props);
        // Over the chunk's own lanes, as the pass's running maxima (the
        // maximum of speeds, NaN aside, does not depend on the order).
        sums.kinetic[step][c] = chunk.kinetic;
        sums.speed_sq[step][c] = chunk.speed_sq[..len].iter().fold(0.0, |m, &s| f64::max(m, s));
        sums.moved_sq[step][c] = chunk.moved_sq[..len].iter().fold(0.0, |m, &s| f64::max(m, s));
        sums.bad[step][c] = chunk.finite[..len]
            .iter()
            .position(|&f| !f)
            .map_or(0, |lane| lane as u8 + 1);
    }
}

/// The most particles a worker may have for it to step its free chunks
/// ahead while it waits (see [`step_ahead_while_waiting`]). On the
/// benchmark fall at N = 28000 (14,000 a worker on 2 threads), where the
/// chunks' states are beyond L2 and the waits were short (0.11-0.17
/// worker-s of a 20000-step run), stepping ahead made the run 0.92 as fast
/// (4 ABBA pairs), and one step at a time instead of a block 0.90-0.94;
/// at N = 3500 (1,750 a worker) it gave 1.0455 (6 pairs).
const STEP_AHEAD_MAX_SLOTS: usize = 4096;

/// One unit of work for a worker waiting at a barrier (see
/// [`SpinBarrier::wait_doing`]): the next free chunk's next block of
/// steps, taken ahead from its carried state at the current block's end
/// into [`FreeSums::ahead`], so that the block's first pass finds it done.
/// `next_block_drifts` is that block's first drift. Free particles meet
/// nothing and nobody reads them, so the steps are the same whenever they
/// are taken, bit for bit; a segment that ends first puts the carried state
/// back ([`catch_up_free`]). Returns whether it stepped a chunk.
///
/// Why: on two threads the worker with more of the cloud took its free
/// chunks' blocks at every eighth pass, and the other waited for it there,
/// while at the other passes it waited for the other (the benchmark fall,
/// N = 3500: 0.17 and 0.27 worker-s of waiting in a 4.6 s run).
fn step_ahead_while_waiting(
    team: &Team<'_>,
    range: &Range<usize>,
    states: &mut [ChunkState],
    sums: &mut FreeSums,
    (chunk, padded): (&mut Chunk, &mut PaddedProps),
    next_block_drifts: u64,
) -> bool {
    while sums.ahead_cursor < states.len() {
        let c = sums.ahead_cursor;
        sums.ahead_cursor += 1;
        if !sums.free[c] || sums.ahead_done[c] {
            continue;
        }
        let start = range.start + c * CHUNK;
        let len = (range.end - start).min(CHUNK);
        let state = &mut states[c];
        let still = !free_turns(state, len);
        copy_carried(&mut sums.ahead_start[c], &state.carried, still);
        advance_free(
            team,
            next_block_drifts,
            (c, start, len),
            chunk,
            state,
            &mut sums.ahead,
            padded,
            FREE_BLOCK,
        );
        sums.ahead_done[c] = true;
        return true;
    }
    false
}

/// Brings the worker's free chunks back from the steps they took ahead to
/// the step of their `passes`-th pass from the carried state (counted from
/// one in the segment), where the segment ends: from the state at the
/// block's start (whose positions had had `block_drifts` drifts), the same
/// steps again.
fn catch_up_free(
    shared: &Shared<'_>,
    own: &Own<'_>,
    states: &mut [ChunkState],
    sums: &mut FreeSums,
    passes: usize,
    block_drifts: u64,
) {
    let range = own.range.clone();
    let Some(last) = passes.checked_sub(1) else {
        return;
    };
    let offset = last % FREE_BLOCK;
    // A chunk that stepped its next block ahead (see
    // `step_ahead_while_waiting`) holds that block's end, in its carried
    // and its full-step state: it takes this block's steps again even if
    // the segment ends at the block's last.
    let any_ahead = sums.ahead_done.iter().any(|&done| done);
    if offset == FREE_BLOCK - 1 && !any_ahead {
        return;
    }
    let team = &shared.team;
    let mut chunk = Chunk::default();
    let mut padded = PaddedProps::default();
    for (c, (state, start)) in states.iter_mut().zip(range.clone().step_by(CHUNK)).enumerate() {
        let ahead = std::mem::take(&mut sums.ahead_done[c]);
        if sums.free[c] && (offset < FREE_BLOCK - 1 || ahead) {
            let len = (range.end - start).min(CHUNK);
            let still = !free_turns(state, len);
            let ChunkState {
                carried, block_start, ..
            } = state;
            copy_carried(carried, block_start, still);
            advance_free(
                team,
                block_drifts,
                (c, start, len),
                &mut chunk,
                state,
                &mut sums.block,
                &mut padded,
                offset + 1,
            );
        }
    }
}

/// Asks the cache for the lines of a free chunk's state that its block
/// reads and writes first: its carried positions and velocities and
/// where they are kept (see [`copy_carried`]). A hint: no value
/// changes.
#[inline]
fn prefetch_block_state(state: &ChunkState) {
    const LINE: usize = 64 / std::mem::size_of::<f64>();
    for field in 0..2 {
        for d in 0..3 {
            for lane in (0..CHUNK).step_by(LINE) {
                prefetch(&state.carried[field][d][lane]);
                prefetch(&state.block_start[field][d][lane]);
            }
        }
    }
}

/// Copies a free chunk's carried state: into its copy at its block's first
/// step, and back from there in [`catch_up_free`]. A `still` chunk's
/// carried spins are +0 and stay so all segment (see [`free_turning`]), so
/// they are neither kept nor put back.
#[inline]
fn copy_carried(to: &mut [[[f64; CHUNK]; 3]; 3], from: &[[[f64; CHUNK]; 3]; 3], still: bool) {
    let fields = if still { 2 } else { 3 };
    to[..fields].copy_from_slice(&from[..fields]);
}

/// Whether a free chunk may turn this segment, asked once (see
/// [`ChunkState::free_turns`]).
#[inline]
fn free_turns(state: &mut ChunkState, len: usize) -> bool {
    let turns = state.free_turns.unwrap_or_else(|| free_turning(state, len));
    state.free_turns = Some(turns);
    turns
}

/// Whether the `len` slots from `start` all hold free particles (see
/// [`NeighbourList::free`]); none do when the list does not know every
/// particle.
fn chunk_is_free(team: &Team<'_>, start: usize, len: usize) -> bool {
    let free = &team.list.free;
    !team.list_stale && free.len() == team.radius.len() && free[start..start + len].iter().all(|&f| f)
}

/// Whether a free chunk may turn: [`turning`] with no torque and no
/// rolling resistance (the sums of no pairs), on its carried spins.
fn free_turning(s: &ChunkState, len: usize) -> bool {
    let mut any = 0u64;
    for lane in 0..len {
        for d in 0..3 {
            any |= s.carried[2][d][lane].to_bits();
        }
    }
    any != 0
}

/// A free chunk's input to the lanes beside its carried state, which
/// [`gather_and_plate`] would give it bit for bit: the local field. Its
/// torques, rolling sums and contact counts stay the zeros the segment's
/// first pass gave it, and it has no plate overlap.
fn free_chunk(team: &Team<'_>, len: usize, c: &mut Chunk, s: &ChunkState) {
    let constants = team.constants;
    if team.field.shape == FieldShape::Uniform {
        // What `local_field` gives for a uniform field, without its call.
        c.field = [team.field.field_v_per_m; CHUNK];
        return;
    }
    for lane in 0..len {
        c.field[lane] = local_field(
            &team.field,
            constants.side_x_m,
            constants.side_z_m,
            s.carried[0][0][lane],
            s.carried[0][2][lane],
        );
    }
}

/// Writes the worker's free chunks' next state to its kinematics (see
/// [`Own::kinematics`]), where the rest of the run looks for it: before a
/// list build, or a failure, ends the segment. `carried` is whether a pass
/// has left it.
fn publish_free(own: &mut Own<'_>, states: &[ChunkState], sums: &FreeSums, carried: bool) {
    if !carried {
        return;
    }
    let range = own.range.clone();
    for (c, (state, start)) in states.iter().zip(range.clone().step_by(CHUNK)).enumerate() {
        let len = (range.end - start).min(CHUNK);
        if !sums.free[c] {
            continue;
        }
        for lane in 0..len {
            for (field, values) in state.carried.iter().enumerate() {
                own.set_kinematics(start + lane, field, lane_of(values, lane));
            }
        }
    }
}

/// The chunk's particles from `start`, one by one: their state, their pair
/// forces gathered in pair order (only for the lanes set in `pushed`: no
/// pair exerts anything on the others this step, see [`Batch::pass`]),
/// and the plate (van der Waals and contact). Lanes past `len` keep stale values,
/// computed on and ignored.
#[allow(clippy::too_many_arguments)]
fn gather_and_plate(
    shared: &Shared<'_>,
    law: &lanes::LawConstants,
    plate: &mut PlateBatch,
    own: &mut Own<'_>,
    (start, len, pushed): (usize, usize, u32),
    c: &mut Chunk,
    s: &mut ChunkState,
) {
    let team = &shared.team;
    let list = team.list;
    let material = team.material;
    let constants = team.constants;
    let mu_r = material.rolling_friction;
    // The plate batch's view of the chunk: its plate histories, and the
    // radii from its first slot on. The worker's arrays as slices, taken
    // once: through `own`, each access loaded a vector's pointer again.
    let first = start - own.range.start;
    let radius = &team.radius[start..];
    let lines: &[Line] = own.lines;
    let kinematics = &own.kinematics[start..start + len];
    let wall_history = &mut own.wall_history[first..first + len];
    for lane in 0..len {
        let i = start + lane;
        let r = team.radius[i];
        let mut total_count = 0u32;
        // Pairs apart are summed too, as zeros (see `PairRecords::output`):
        // skipping them was a mispredicted branch. A pair gathered as
        // partner gives minus its force: adding the force times -1 is
        // subtracting it, bit for bit (IEEE 754 defines a - b as a + (-b)).
        let entries = if pushed >> lane & 1 != 0 {
            list.gather_offsets[i]..list.gather_offsets[i + 1]
        } else {
            0..0
        };
        // Each line's seven words at once: its force times the sign, its
        // twist times r, its |F_n| times mu_r r, each added to its own sum
        // as the three sums above would be (`mu_r * r * |F_n|` is
        // `(mu_r * r) * |F_n|`), so the bits are theirs.
        let roll_scale = mu_r * r;
        let mut sums = [0.0f64; 7];
        for &entry in &list.gather[entries] {
            let line = &lines[(entry & !AS_PARTNER) as usize];
            let sign = if entry & AS_PARTNER != 0 { -1.0 } else { 1.0 };
            let factor = [sign, sign, sign, r, r, r, roll_scale];
            for k in 0..7 {
                sums[k] += line.0[k] * factor[k];
            }
            total_count += u32::from(line.flags() & TOUCHING_FLAG != 0);
        }
        let mut total_f = [sums[0], sums[1], sums[2]];
        let total_t = [sums[3], sums[4], sums[5]];
        let total_roll = sums[6];
        let words = &kinematics[lane];
        let x = [words[0], words[1], words[2]];
        let v = [words[3], words[4], words[5]];
        let w = [words[6], words[7], words[8]];
        let gap = x[1] - r;
        // Van der Waals with the plate (sphere-plane limit of 2.7).
        let mut plate_attraction = 0.0;
        if material.hamaker_j > 0.0 && gap < constants.vdw_cutoff_m {
            plate_attraction = forces::vdw_sphere_plate(material.hamaker_j, r, gap.max(material.minimum_separation_m));
            total_f[1] -= plate_attraction;
        }
        c.field[lane] = local_field(&team.field, constants.side_x_m, constants.side_z_m, x[0], x[2]);
        for d in 0..3 {
            s.position[d][lane] = x[d];
            s.velocity[d][lane] = v[d];
            s.omega[d][lane] = w[d];
            s.force[d][lane] = total_f[d];
            s.torque[d][lane] = total_t[d];
        }
        s.rolling[lane] = total_roll;
        s.contacts[lane] = total_count;
        let mut overlap_ratio = 0.0;
        if gap < 0.0 {
            let overlap = -gap;
            overlap_ratio = overlap / r;
            let pair = super::PairConstants::of_wall(r, team.mass[i], &constants);
            plate.queue(lane, v, w, r, overlap, plate_attraction, wall_history[lane], &pair);
            if plate.len == lanes::LANES {
                plate.drain(law, wall_history, s, radius, &material);
            }
        } else {
            wall_history[lane] = [0.0; 3];
        }
        c.wall_overlap_ratio[lane] = overlap_ratio;
    }
    plate.drain(law, wall_history, s, radius, &material);
}

/// Plate contacts of a chunk waiting for their contact law, run
/// [`lanes::LANES`] at a time like the pairs'. The plate is a pair whose
/// partner stands still, so the law's inputs are those of
/// [`super::wall_contact`]: the velocity for the velocity difference,
/// `R w` for the spin, the normal `-y`. Its results are added to the
/// particle's sums after its pairs and the plate's van der Waals, in the
/// order of one particle at a time, so the bits are the same. One at a
/// time, the law is a chain of square roots each waiting for the last; the
/// bottom layer of the benchmark bed has one per particle. Batched, the
/// bed (N = 3500, 2 threads, five interleaved runs of 3000 steps) went
/// from a median of 1.342e7 to 1.359e7 particle-steps/s, within the noise.
#[derive(Default)]
struct PlateBatch {
    /// The chunk lane of each queued contact.
    lanes: [usize; lanes::LANES],
    /// The plate's van der Waals pull on each queued particle [N].
    attraction: [f64; lanes::LANES],
    len: usize,
    input: lanes::ContactInputs,
    output: lanes::ContactOutputs,
}

/// The plate's normal, from the particle towards the plate.
const PLATE_NORMAL: [f64; 3] = [0.0, -1.0, 0.0];

impl PlateBatch {
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn queue(
        &mut self,
        lane: usize,
        v: [f64; 3],
        w: [f64; 3],
        r: f64,
        overlap: f64,
        attraction: f64,
        history: [f64; 3],
        pair: &super::PairConstants,
    ) {
        let q = self.len;
        self.lanes[q] = lane;
        self.attraction[q] = attraction;
        let input = &mut self.input;
        for d in 0..3 {
            input.velocity_difference[d][q] = v[d];
            input.spin[d][q] = w[d] * r;
            input.normal[d][q] = PLATE_NORMAL[d];
            input.history[d][q] = history[d];
        }
        input.overlap[q] = overlap;
        lanes::set_pair_constants(input, q, pair);
        self.len += 1;
    }

    /// Runs the queued contacts' law and adds their forces to the chunk's
    /// sums; `wall_history` holds the chunk's plate histories and `radius`
    /// the radii from the chunk's first slot on.
    fn drain(
        &mut self,
        law: &lanes::LawConstants,
        wall_history: &mut [[f64; 3]],
        s: &mut ChunkState,
        radius: &[f64],
        material: &Material,
    ) {
        if self.len == 0 {
            return;
        }
        let (mu_r, pull_weight) = (material.rolling_friction, net_weight(material.rolling_load));
        lanes::pair_contacts(&self.input, law, &mut self.output);
        let out = &self.output;
        for (q, &lane) in self.lanes[..self.len].iter().enumerate() {
            let r = radius[lane];
            wall_history[lane] = [out.history[0][q], out.history[1][q], out.history[2][q]];
            let normal_force = out.normal_force[q];
            let tangential = [out.tangential[0][q], out.tangential[1][q], out.tangential[2][q]];
            let twist = scale(cross(PLATE_NORMAL, tangential), r);
            s.force[1][lane] += normal_force;
            for d in 0..3 {
                s.force[d][lane] += tangential[d];
                s.torque[d][lane] += twist[d];
            }
            s.rolling[lane] += mu_r * r * (normal_force - pull_weight * self.attraction[q]).abs();
            s.contacts[lane] += 1;
        }
        self.len = 0;
    }
}

/// The chunk's particles' fixed properties, read in place (a full chunk)
/// or from a padded copy (the last, short one), in arrays of [`CHUNK`] so
/// that the lane loop has a fixed count and vectorises.
#[derive(Clone, Copy)]
struct Props<'p> {
    radius: &'p [f64; CHUNK],
    mass: &'p [f64; CHUNK],
    inverse_mass: &'p [f64; CHUNK],
    inverse_inertia: &'p [f64; CHUNK],
    charge_per_field: &'p [f64; CHUNK],
    /// Where the list was built (zeros for particles it does not know, when
    /// it is stale and will be rebuilt whatever the displacements).
    reference: &'p [[f64; 3]; CHUNK],
}

/// A short chunk's properties, padded with zeros to [`CHUNK`].
#[derive(Default)]
struct PaddedProps {
    radius: [f64; CHUNK],
    mass: [f64; CHUNK],
    inverse_mass: [f64; CHUNK],
    inverse_inertia: [f64; CHUNK],
    charge_per_field: [f64; CHUNK],
    reference: [[f64; 3]; CHUNK],
}

impl<'p> Props<'p> {
    /// The properties of slots `start..start + CHUNK`, in place if they all
    /// exist, else copied into `padded`.
    fn of(team: &'p Team<'_>, start: usize, padded: &'p mut PaddedProps) -> Props<'p> {
        let span = start..start + CHUNK;
        let whole = |values: &'p [f64]| -> Option<&'p [f64; CHUNK]> { values.get(span.clone())?.try_into().ok() };
        let reference = team
            .list
            .reference
            .get(span.clone())
            .and_then(|r| <&[[f64; 3]; CHUNK]>::try_from(r).ok());
        if let (
            Some(radius),
            Some(mass),
            Some(inverse_mass),
            Some(inverse_inertia),
            Some(charge_per_field),
            Some(reference),
        ) = (
            whole(team.radius),
            whole(team.mass),
            whole(team.inverse_mass),
            whole(team.inverse_inertia),
            whole(team.charge_per_field),
            reference,
        ) {
            return Props {
                radius,
                mass,
                inverse_mass,
                inverse_inertia,
                charge_per_field,
                reference,
            };
        }
        let copy = |to: &mut [f64; CHUNK], from: &[f64]| {
            let from = from.get(start..).unwrap_or(&[]);
            for (t, f) in to.iter_mut().zip(from) {
                *t = *f;
            }
        };
        *padded = PaddedProps::default();
        copy(&mut padded.radius, team.radius);
        copy(&mut padded.mass, team.mass);
        copy(&mut padded.inverse_mass, team.inverse_mass);
        copy(&mut padded.inverse_inertia, team.inverse_inertia);
        copy(&mut padded.charge_per_field, team.charge_per_field);
        for (t, f) in padded
            .reference
            .iter_mut()
            .zip(team.list.reference.get(start..).unwrap_or(&[]))
        {
            *t = *f;
        }
        Props {
            radius: &padded.radius,
            mass: &padded.mass,
            inverse_mass: &padded.inverse_mass,
            inverse_inertia: &padded.inverse_inertia,
            charge_per_field: &padded.charge_per_field,
            reference: &padded.reference,
        }
    }
}

/// The constants of the lane-by-lane part of the particle pass.
struct Lanes {
    dt: f64,
    side_x: f64,
    side_z: f64,
    image_force: bool,
    /// The common shift of the positions the pass drifts to (see
    /// [`ReferenceDrift`]) [m].
    shift_y: f64,
    /// The plate's reach: van der Waals cut-off, or contact (zero) [m].
    plate_reach: f64,
}

/// Whether any of the chunk's first `len` particles can change its spin
/// this step: it spins (any bit set, so that -0 counts), a torque acts on
/// it, or rolling resistance does. If none can, their spins stay +0 through
/// both kicks bit for bit (`+0 + half * (+-0) * I^-1` is +0, and without
/// rolling resistance `kick` keeps the spin), and the rotational energy
/// `0.5 * 0 / I^-1` is +0; so [`Lanes::advance`] may leave all that out.
/// In a falling cloud every chunk is still: the spins' square roots and
/// divisions, two of each a particle, were the pass's costliest lines.
///
/// The test ORs every lane's bits together instead of stopping at the
/// first that turns: its early exits were a branch a word, and the test
/// 2 % of the benchmark fall's samples.
fn turning(s: &ChunkState, len: usize) -> bool {
    let mut any = 0u64;
    for lane in 0..len {
        for d in 0..3 {
            any |= s.omega[d][lane].to_bits() | u64::from(s.torque[d][lane] != 0.0);
        }
        any |= u64::from(s.rolling[lane] > 0.0);
    }
    any != 0
}

impl Lanes {
    /// The lanes' constants for a pass that drifts the positions to their
    /// `drifts`-th drift.
    fn of(team: &Team<'_>, drifts: u64) -> Lanes {
        let dt = team.constants.dt_s;
        Lanes {
            dt,
            side_x: team.constants.side_x_m,
            side_z: team.constants.side_z_m,
            image_force: team.field.image_force,
            shift_y: team.drift.shift_y(drifts, dt),
            plate_reach: team.constants.vdw_cutoff_m.max(0.0),
        }
    }

    /// [`Lanes::lanes`] for this pass (`kick_after`, `drift_ahead`), this
    /// chunk (`turning`, see [`turning`]) and the scene's image force: each
    /// combination is its own loop, free of what it does not need.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn advance(
        &self,
        kick_after: bool,
        drift_ahead: bool,
        turning: bool,
        (free, full_step): (bool, bool),
        c: &mut Chunk,
        s: &mut ChunkState,
        p: &Props<'_>,
    ) {
        macro_rules! with_flags {
            ($kick:literal, $ahead:literal, $free:literal, $full:literal) => {
                match (turning, self.image_force) {
                    (true, true) => self.lanes::<$kick, $ahead, true, true, $free, $full>(c, s, p),
                    (true, false) => self.lanes::<$kick, $ahead, true, false, $free, $full>(c, s, p),
                    (false, true) => self.lanes::<$kick, $ahead, false, true, $free, $full>(c, s, p),
                    (false, false) => self.lanes::<$kick, $ahead, false, false, $free, $full>(c, s, p),
                }
            };
        }
        match (kick_after, drift_ahead, free, full_step) {
            (true, true, true, true) => with_flags!(true, true, true, true),
            (true, true, true, false) => with_flags!(true, true, true, false),
            (true, true, false, true) => with_flags!(true, true, false, true),
            (true, true, false, false) => with_flags!(true, true, false, false),
            (true, false, _, _) => with_flags!(true, false, false, true),
            (false, _, _, _) => with_flags!(false, false, false, true),
        }
    }

    /// Field force (Coulomb, and image when `IMAGE`, 3.5), second half kick
    /// (`KICK`), kinetic energy, and the next step's first half kick and
    /// drift (`AHEAD`), for every lane: the operations of one particle at a
    /// time (`kick`, `drift`), without branches. Without `TURNING` (see
    /// [`turning`]) the spins are carried as they are. With `FREE` (a free
    /// chunk in a run, see [`free_chunk`]) the state comes from the chunk's
    /// carried one and the next state goes back there, and the sums of
    /// pairs and plate are the zeros they would be, and a chunk that does
    /// not turn leaves its carried spins, all +0, as they are. The
    /// full-step state (velocity and spin, a free chunk's position, and the
    /// force with the field's), which only a kept state and the segment's
    /// end read, is written only with `FULL`.
    #[inline(always)]
    fn lanes<
        const KICK: bool,
        const AHEAD: bool,
        const TURNING: bool,
        const IMAGE: bool,
        const FREE: bool,
        const FULL: bool,
    >(
        &self,
        c: &mut Chunk,
        s: &mut ChunkState,
        p: &Props<'_>,
    ) {
        let half = 0.5 * self.dt;
        let Props {
            radius,
            mass,
            inverse_mass,
            inverse_inertia,
            charge_per_field,
            reference,
        } = *p;
        for lane in 0..CHUNK {
            // A free chunk's state is the one it carried from the last
            // pass, and its pair, plate and torque sums are +0 (see
            // `free_chunk`).
            let (position, mut v, mut w) = if FREE {
                let [x, v, w] = &s.carried;
                // A still chunk's carried spins are +0 (see `free_turning`).
                let w = if TURNING { lane_of(w, lane) } else { [0.0; 3] };
                (lane_of(x, lane), lane_of(v, lane), w)
            } else {
                (
                    lane_of(&s.position, lane),
                    lane_of(&s.velocity, lane),
                    lane_of(&s.omega, lane),
                )
            };
            let e_local = c.field[lane];
            let charge = charge_per_field[lane] * e_local;
            let height = position[1];
            let (sum_x, sum_y, sum_z) = if FREE {
                (0.0, 0.0, 0.0)
            } else {
                (s.force[0][lane], s.force[1][lane], s.force[2][lane])
            };
            let mut force_y = sum_y - charge * e_local;
            if IMAGE {
                force_y -= forces::image_force(charge, height.max(0.5 * radius[lane]));
            }
            // (A free chunk's other two sums are the +0 of its first pass.)
            if FULL {
                s.force[1][lane] = force_y;
            }
            let f = [sum_x, force_y, sum_z];
            let (t, rolling) = if FREE {
                ([0.0; 3], 0.0)
            } else {
                (lane_of(&s.torque, lane), s.rolling[lane])
            };
            let (inverse_mass, inverse_inertia) = (inverse_mass[lane], inverse_inertia[lane]);
            // Kicks the lane's velocity, and its spin if it may turn.
            let kick_lane = |v: &mut [f64; 3], w: &mut [f64; 3]| {
                if TURNING {
                    kick(v, w, &f, &t, inverse_mass, inverse_inertia, rolling, half);
                } else {
                    kick_linear(v, &f, inverse_mass, half);
                }
            };
            if KICK {
                kick_lane(&mut v, &mut w);
            }
            let speed_sq = dot(v, v);
            let rotational = if TURNING {
                0.5 * dot(w, w) / inverse_inertia
            } else {
                0.0
            };
            let kinetic = 0.5 * mass[lane] * speed_sq + rotational;
            c.speed_sq[lane] = speed_sq;
            c.kinetic[lane] = kinetic;
            c.finite[lane] = kinetic.is_finite() && height.is_finite();
            if FULL {
                for d in 0..3 {
                    if FREE {
                        s.position[d][lane] = position[d];
                    }
                    s.velocity[d][lane] = v[d];
                    s.omega[d][lane] = w[d];
                }
            }
            if AHEAD {
                kick_lane(&mut v, &mut w);
                let x = drifted(position, v, self.dt, self.side_x, self.side_z);
                let moved_sq = displacement_sq(x, reference[lane], self.shift_y, self.side_x, self.side_z);
                // A free lane within the plate's reach asks for a build,
                // whatever it moved (see `ReferenceDrift`).
                c.moved_sq[lane] = if FREE && x[1] - radius[lane] < self.plate_reach {
                    f64::INFINITY
                } else {
                    moved_sq
                };
                let next = if FREE { &mut s.carried } else { &mut c.next };
                for d in 0..3 {
                    next[0][d][lane] = x[d];
                    next[1][d][lane] = v[d];
                    if TURNING || !FREE {
                        next[2][d][lane] = w[d];
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::add;
    use super::*;

    /// The rule of `PairRecords`: a pair's stored tangential spring counts
    /// only if the pair touched at the last step; one that came apart
    /// starts again from zero and is handed back as zero.
    /// The particle pass goes in parts when tiled (see `Tiles`), in no
    /// fixed order; combined, the parts' stats must be those of one pass in
    /// slot order: the largest plate overlap among equals is the first slot's
    /// (here slot 2, in a part that comes after slot 5's or before it), as
    /// is the first particle not finite (slot 7); a part without a plate
    /// contact (ratio 0 at slot 0) names nobody.
    #[test]
    fn stats_combined_in_any_order_are_those_of_one_pass_in_slot_order() {
        let part = |max_speed_sq, deposited, wall_worst, bad, moved_sq| ParticleStats {
            max_speed_sq,
            deposited,
            wall_worst,
            bad,
            moved_sq,
            free: deposited + 1,
            gathered: 2 * deposited,
        };
        let parts = [
            part(1.0, 2, (0.3, 5), None, 0.1),
            part(4.0, 1, (0.3, 2), Some(9), 0.0),
            part(2.0, 0, (0.0, 0), Some(7), 0.5),
        ];
        for order in [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]] {
            let mut all = ParticleStats::none();
            for k in order {
                all.combine(&parts[k]);
            }
            assert_eq!(all.max_speed_sq.to_bits(), 4.0f64.to_bits(), "{order:?}");
            assert_eq!(all.deposited, 3);
            assert_eq!(all.wall_worst, (0.3, 2), "{order:?}");
            assert_eq!(all.bad, Some(7), "{order:?}");
            assert_eq!(all.moved_sq.to_bits(), 0.5f64.to_bits());
            assert_eq!((all.free, all.gathered), (6, 6), "counts add");
        }
        let mut none = ParticleStats::none();
        none.combine(&part(0.0, 0, (0.0, 0), None, 0.0));
        assert_eq!(none.wall_worst, (0.0, 0));
    }

    #[test]
    fn a_pair_that_comes_apart_forgets_its_tangential_spring() {
        // Copied, not computed: compared bit for bit.
        let bits = |h: [f64; 3]| h.map(f64::to_bits);
        let records = PairRecords::new(&[[1e-9, 2e-9, 3e-9], [4e-9, 5e-9, 6e-9]]);
        // At the start of a segment both histories are used as carried.
        assert!(records.touched_before(0) && records.touched_before(1));
        assert_eq!(
            bits(records.history(1, records.touched_before(1))),
            bits([4e-9, 5e-9, 6e-9])
        );
        // A step later pair 0 touches, pair 1 is apart.
        records.set_output(
            0,
            &PairOutput {
                force_i: [0.0; 3],
                twist: [0.0; 3],
                normal_abs: 1e-6,
                active: true,
                touching: true,
            },
        );
        records.set_silent(1);
        assert!(records.touched_before(0) && !records.touched_before(1));
        assert_eq!(bits(records.history(1, records.touched_before(1))), bits([0.0; 3]));
        let mut handed_back = [[9.0; 3]; 2];
        records.store_history_into(&mut handed_back);
        assert_eq!(handed_back.map(bits), [[1e-9, 2e-9, 3e-9], [0.0; 3]].map(bits));
    }

    /// The plate's batched law is an optimisation only: each particle's
    /// force, torque, rolling sum, contact count and history must be the
    /// bits of the scalar `wall_contact` added one particle at a time,
    /// sticking or sliding, with or without a history, with friction off;
    /// the rolling sum with either rolling load (Eq. 2.23's |F_n| the
    /// contact force, or that less the plate's van der Waals pull).
    #[test]
    fn plate_contacts_in_batches_give_the_bits_of_one_at_a_time() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let constants = lanes::tests::constants(0.8);
        let tangent_ratio = 1.17;
        let mu_r = 0.02;
        for friction in [0.4, 0.0] {
            let material = Material {
                sliding_friction: friction,
                ..Material::default()
            };
            let law = lanes::LawConstants::new(constants.dt_s, &material, &constants, tangent_ratio);
            for round in 0..50 {
                let load = [RollingLoad::Contact, RollingLoad::Net][round % 2];
                let material = Material {
                    rolling_load: load,
                    ..material
                };
                // Twelve of sixteen lanes touch the plate: one full batch
                // drained on the way, one part-full at the end.
                let mut state = ChunkState::default();
                let mut radius = [0.0; CHUNK];
                let mut history = [[0.0; 3]; CHUNK];
                let mut expected = Vec::new();
                let mut plate = PlateBatch::default();
                for lane in 0..CHUNK {
                    let r = rng.random_range(1e-6..1e-5);
                    radius[lane] = r;
                    let speed = [1e-6, 1e-3, 1.0][round % 3];
                    let v = [0, 1, 2].map(|_| rng.random_range(-speed..speed));
                    let w = [0, 1, 2].map(|_| rng.random_range(-speed..speed) / r);
                    let before = [0, 1, 2].map(|_| rng.random_range(-1e-9..1e-9));
                    for (d, &b) in before.iter().enumerate() {
                        state.force[d][lane] = b;
                        state.torque[d][lane] = 1e-3 * b;
                    }
                    state.rolling[lane] = 1e-15;
                    state.contacts[lane] = 2;
                    history[lane] = match (round + lane) % 4 {
                        0 => [0.0; 3],
                        1 => [1e-12, -2e-12, 3e-13],
                        2 => [1e-6, 0.0, -1e-6],
                        _ => [0.0, 1e-9, 0.0],
                    };
                    if lane % 4 == 3 {
                        expected.push(None);
                        continue;
                    }
                    let overlap = rng.random_range(1e-10..1e-7);
                    let mass = rng.random_range(1e-14..1e-11);
                    let pair = super::super::PairConstants::of_wall(r, mass, &constants);
                    let mut scalar_history = history[lane];
                    let contact = super::super::wall_contact(
                        v,
                        w,
                        r,
                        &pair,
                        PLATE_NORMAL,
                        overlap,
                        &mut scalar_history,
                        constants.dt_s,
                        &material,
                        &constants,
                        tangent_ratio,
                    );
                    // One particle at a time, as the pass added it.
                    let mut f = before;
                    let mut t = before.map(|b| 1e-3 * b);
                    f[1] += contact.normal;
                    add(&mut f, contact.tangential);
                    add(&mut t, scale(cross(PLATE_NORMAL, contact.tangential), r));
                    // A pull of the order of the contact force, either side of it.
                    let attraction = rng.random_range(0.0..2.0) * contact.normal.abs();
                    let load_n = match load {
                        RollingLoad::Contact => contact.normal.abs(),
                        RollingLoad::Net => (contact.normal - attraction).abs(),
                    };
                    let roll = 1e-15 + mu_r * r * load_n;
                    expected.push(Some((f, t, roll, scalar_history)));
                    plate.queue(lane, v, w, r, overlap, attraction, history[lane], &pair);
                    if plate.len == lanes::LANES {
                        plate.drain(&law, &mut history, &mut state, &radius, &material);
                    }
                }
                plate.drain(&law, &mut history, &mut state, &radius, &material);
                for (lane, want) in expected.iter().enumerate() {
                    let Some((f, t, roll, h)) = want else {
                        assert_eq!(state.contacts[lane], 2, "lane {lane} is off the plate");
                        continue;
                    };
                    let bits = |v: [f64; 3]| v.map(f64::to_bits);
                    assert_eq!(bits(lane_of(&state.force, lane)), bits(*f), "force, lane {lane}");
                    assert_eq!(bits(lane_of(&state.torque, lane)), bits(*t), "torque, lane {lane}");
                    assert_eq!(state.rolling[lane].to_bits(), roll.to_bits(), "rolling, lane {lane}");
                    assert_eq!(state.contacts[lane], 3);
                    assert_eq!(bits(history[lane]), bits(*h), "history, lane {lane}");
                }
            }
        }
    }

    /// The split balances the estimated cost and starts each range on a
    /// group boundary (the kinetic energy's groups).
    #[test]
    fn the_split_balances_the_estimate_on_group_boundaries() {
        // An empty list: every slot's estimate is the base 24. 16 groups of
        // 64 (the last of 40): the first worker's share ends with the group
        // that passes half of 1000 x 24, the eighth; of three workers', the
        // sixth (384 x 24 >= 8000) and the eleventh (704 x 24 >= 16000).
        let list = NeighbourList::default();
        assert_eq!(particle_ranges(&list, 1000, &[1.0; 2]), vec![0..512, 512..1000]);
        assert_eq!(
            particle_ranges(&list, 1000, &[1.0; 3]),
            vec![0..384, 384..704, 704..1000]
        );
        // Two groups (1536 and 144) for three workers: the first group
        // passes the first third and the second too, so the middle worker
        // gets nothing and the last the rest.
        assert_eq!(particle_ranges(&list, 70, &[1.0; 3]), vec![0..64, 64..64, 64..70]);
    }

    /// A worker measured twice as fast as the other gets two thirds of the
    /// estimated cost, still on group boundaries; a weight that is not a
    /// positive number (no measurement) falls back to the even split.
    #[test]
    fn the_split_follows_the_workers_speeds() {
        // 1000 slots at 24 each: two thirds of 24000 is 16000, passed by the
        // eleventh group (704 x 24 = 16896; 640 x 24 = 15360 is short).
        let list = NeighbourList::default();
        assert_eq!(particle_ranges(&list, 1000, &[2.0, 1.0]), vec![0..704, 704..1000]);
        // A third is 8000, passed by the sixth group (384 x 24 = 9216).
        assert_eq!(particle_ranges(&list, 1000, &[1.0, 2.0]), vec![0..384, 384..1000]);
        assert_eq!(particle_ranges(&list, 1000, &[f64::NAN, 1.0]), vec![0..512, 512..1000]);
        assert_eq!(particle_ranges(&list, 1000, &[0.0, 1.0]), vec![0..512, 512..1000]);
    }

    #[test]
    fn a_worker_that_panics_releases_the_others_instead_of_hanging_them() {
        let barrier = SpinBarrier::new(2);
        let waited = std::thread::scope(|scope| {
            let waiter = scope.spawn(|| barrier.wait());
            let failed = scope
                .spawn(|| {
                    let _abandon = AbandonOnPanic(&barrier);
                    panic!("a worker fails before the barrier");
                })
                .join();
            assert!(failed.is_err());
            waiter.join()
        });
        assert!(waited.is_err(), "the waiting worker gave up with a panic");
    }

    #[test]
    fn the_barrier_holds_every_worker_until_the_last_arrives() {
        // Each worker adds 1 before the barrier and reads the sum after it:
        // with a barrier every read sees all four additions, round after round.
        let barrier = SpinBarrier::new(4);
        let count = AtomicUsize::new(0);
        std::thread::scope(|scope| {
            for _ in 0..4 {
                scope.spawn(|| {
                    for round in 1..=200 {
                        count.fetch_add(1, Ordering::Relaxed);
                        barrier.wait();
                        assert_eq!(count.load(Ordering::Relaxed), 4 * round);
                        barrier.wait();
                    }
                });
            }
        });
    }
}
