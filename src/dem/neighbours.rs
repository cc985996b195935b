//! The neighbour list: a cell grid builds a half list (j > i) of every pair
//! within the interaction range plus a Verlet skin, periodic in x and z.
//! Each pair record carries its contact's tangential history; a rebuild
//! copies the history of every pair that survives (matched by (i, j),
//! i < j), so a contact keeps its spring across rebuilds. The list is rebuilt
//! when any particle has moved more than half the skin, less a drift that
//! every particle is taken to share (see `team::ReferenceDrift`; the team
//! decides), or a free particle comes within the plate's reach.
//!
//! The list works in the cell order of its build: slot `a` holds particle
//! `order[a]`, so particles that are near in space are near in memory and
//! each worker's slots are one region of the box (LIGGGHTS sorts its atoms
//! by bin for the same reason). Within each of eight runs of that order the
//! free particles, which can touch nothing before the next build, go last
//! (see [`NeighbourList::free`]). Pairs keep the meaning they have in
//! particle numbers, so no result depends on the order: a pair belongs to
//! the row of its lower particle number, rows are sorted by the partner's
//! number, and each particle's pairs as partner are sorted by the lower
//! number.

use rayon::prelude::*;

/// Minimum-image difference along a periodic side of length `side`, for
/// coordinates wrapped into `[0, side)` (so `|delta| < side`). Selects, not
/// `round` (a library call on the baseline x86-64 target) and not branches:
/// the pair pass takes this twice a listed pair, and the selects ran faster
/// (benchmark bed N = 3500 on a Zen 2 machine, against the branches, ABBA
/// pairs: 1.024 on 1 thread, 1.032 on 2; fall 1.018 on 1; twenty-ninth
/// session). Both shifted values are computed and one is picked, so the
/// result is the branches' bit for bit (a delta above half a side, shifted
/// down, cannot also be below minus half).
#[inline]
pub fn periodic(delta: f64, side: f64) -> f64 {
    let half = 0.5 * side;
    let (minus, plus) = (delta - side, delta + side);
    let folded = if delta > half { minus } else { delta };
    if delta < -half { plus } else { folded }
}

/// Wraps a coordinate that moved less than one side back into `[0, side)`
/// (cheaper than `rem_euclid`, an fmod call).
#[inline]
pub fn wrap(x: f64, side: f64) -> f64 {
    if x >= side {
        x - side
    } else if x < 0.0 {
        x + side
    } else {
        x
    }
}

/// The half neighbour list in compressed rows.
#[derive(Debug, Clone, Default)]
pub struct NeighbourList {
    /// The particle in each slot (cell order of the build).
    pub order: Vec<u32>,
    /// The slot of each particle (the inverse of `order`).
    pub rank: Vec<u32>,
    /// Pairs of the particle in slot a are `offsets[a]..offsets[a + 1]`:
    /// those with a partner of higher particle number.
    pub offsets: Vec<usize>,
    /// The partner's slot of each pair; a row is sorted by the partners'
    /// particle numbers.
    pub partners: Vec<u32>,
    /// The row owner's slot of each pair (so that a loop over pairs needs
    /// no loop over rows).
    pub owners: Vec<u32>,
    /// The tangential displacement of each pair's contact (zero when apart).
    pub history: Vec<[f64; 3]>,
    /// Positions at the last build, by slot.
    pub reference: Vec<[f64; 3]>,
    /// The transpose: pairs in which slot b is the partner are
    /// `by_partner[partner_offsets[b]..partner_offsets[b + 1]]`, sorted by
    /// the particle number of the row's owner.
    pub partner_offsets: Vec<usize>,
    /// Pair indices grouped by partner.
    pub by_partner: Vec<u32>,
    /// What slot a gathers, in the order it sums them:
    /// `gather[gather_offsets[a]..gather_offsets[a + 1]]` holds its row's
    /// pairs, then its pairs as partner, each with [`AS_PARTNER`] set. One
    /// list, so the gather is one loop with one exit to mispredict, not two.
    pub gather_offsets: Vec<usize>,
    /// Pair indices, [`AS_PARTNER`] marking those gathered as partner.
    pub gather: Vec<u32>,
    /// Builds so far.
    pub builds: u64,
    /// The pair range beyond contact this list was built for (the van der
    /// Waals cut-off plus its skin, see [`Geometry::reach`]) [m].
    pub reach: f64,
    /// Whether each slot holds a free particle: one with no pair in the
    /// list, further from the plate than the reach. Until the next build
    /// it can touch nothing and feel no van der Waals pull (it moves less
    /// than half the skin relative to the others, and the team builds anew
    /// when one comes within the plate's reach), so its step needs nothing
    /// but its own state.
    pub free: Vec<bool>,
}

/// The runs of the cell order in which free particles are put last (see
/// [`NeighbourList::finish`]): a fixed number, so that the list does not
/// depend on how many threads build or use it.
const FREE_PARTS: usize = 8;

/// The bit of a [`NeighbourList::gather`] entry that marks a pair gathered
/// by its partner (which takes the pair's force with the opposite sign).
pub const AS_PARTNER: u32 = 1 << 31;

/// The periodic box and pair range a list is built for.
#[derive(Debug, Clone, Copy)]
pub struct Geometry {
    /// Box side along x [m].
    pub side_x: f64,
    /// Box side along z [m].
    pub side_z: f64,
    /// Pairs are listed when `distance < Ri + Rj + reach`, with reach the
    /// interaction range beyond contact plus the skin [m].
    pub reach: f64,
    /// Largest radius [m].
    pub max_radius: f64,
}

impl NeighbourList {
    /// Whether any particle has moved more than `skin / 2` since the build
    /// (the plain test, without the common drift the team takes out).
    pub fn needs_rebuild(&self, positions: &[[f64; 3]], geometry: &Geometry, skin: f64) -> bool {
        if self.reference.len() != positions.len() {
            return true;
        }
        let limit = 0.25 * skin * skin;
        let order = &self.order;
        self.reference.par_iter().enumerate().any(|(a, r)| {
            let p = &positions[order[a] as usize];
            let dx = periodic(p[0] - r[0], geometry.side_x);
            let dy = p[1] - r[1];
            let dz = periodic(p[2] - r[2], geometry.side_z);
            dx * dx + dy * dy + dz * dz > limit
        })
    }

    /// Rebuilds the list (and the slot order), keeping the history of
    /// surviving pairs. `positions` and `radii` are by particle number.
    pub fn rebuild(&mut self, positions: &[[f64; 3]], radii: &[f64], geometry: &Geometry, chunks: usize) {
        let plan = Plan::new(positions, radii, geometry);
        let n = positions.len();
        let chunk = n.div_ceil(chunks.max(1)).max(1);
        let pieces: Vec<std::ops::Range<usize>> = (0..n.div_ceil(chunk))
            .map(|c| c * chunk..((c + 1) * chunk).min(n))
            .collect();
        let rows: Vec<Rows> = pieces
            .into_par_iter()
            .map(|slots| self.rows(&plan, slots, |pair| self.history[pair]))
            .collect();
        self.finish(plan, rows);
    }

    /// The rows of the new slots `slots` of a build by `plan`, carrying each
    /// surviving pair's history from this (the old) list: `history(pair)`
    /// is the old pair's history (its stored value, or the live one of a
    /// segment that is ending). The rows of consecutive slot ranges, handed
    /// to [`NeighbourList::finish`] in order, make the whole list whatever
    /// the split.
    pub fn rows(&self, plan: &Plan, slots: std::ops::Range<usize>, history: impl Fn(usize) -> [f64; 3]) -> Rows {
        let old = self;
        let n = plan.order.len();
        let old_valid = old.offsets.len() == n + 1 && old.order.len() == n;
        let (order, reference, slot_radius, start) = (&plan.order, &plan.reference, &plan.slot_radius, &plan.start);
        let (nx, ny, nz) = (plan.nx, plan.ny, plan.nz);
        let geometry = &plan.geometry;
        let mut counts = Vec::with_capacity(slots.len());
        let mut partners = Vec::new();
        let mut carried_history = Vec::new();
        // Candidates as (partner number << 32) | partner slot, so
        // that sorting them sorts by number and keeps the slot.
        let mut row: Vec<u64> = vec![0; 64];
        for a in slots {
            let i = order[a];
            let p = reference[a];
            let radius_i = slot_radius[a];
            let (ix, iy, iz) = plan.cell_of(&p);
            // The neighbour columns, wrapped by a compare: the integer
            // `%` this replaced (27 a particle) cost about an eighth
            // of a rebuild on the benchmark fall.
            let wrapped = |i: usize, o: usize, cells: usize| {
                let v = i + o;
                if v >= cells { v - cells } else { v }
            };
            // The runs of cells to scan: away from the x sides the
            // three cells along x are adjacent in the slots, one run
            // instead of three. Listed first, then scanned in one
            // loop (a scan closure called per run was not inlined,
            // and its calls were half of a rebuild in a dilute cloud).
            let mut runs = [(0usize, 0usize); 27];
            let mut run_count = 0;
            let x_run = nx >= 3 && ix >= 1 && ix + 1 < nx;
            for dy in [-1isize, 0, 1] {
                let jy = iy as isize + dy;
                if jy < 0 || jy >= ny as isize {
                    continue;
                }
                for &oz in &plan.offsets_z {
                    let jz = wrapped(iz, oz, nz);
                    if x_run {
                        let first = plan.index(ix - 1, jy as usize, jz);
                        runs[run_count] = (start[first], start[first + 3]);
                        run_count += 1;
                    } else {
                        for &ox in &plan.offsets_x {
                            let c = plan.index(wrapped(ix, ox, nx), jy as usize, jz);
                            runs[run_count] = (start[c], start[c + 1]);
                            run_count += 1;
                        }
                    }
                }
            }
            let candidates: usize = runs[..run_count].iter().map(|&(first, last)| last - first).sum();
            if row.len() < candidates {
                row.resize(candidates, 0);
            }
            // Branch-free: whether a candidate has the higher number
            // and is in range is a coin toss in a packing. Every
            // candidate is written; only the kept ones advance the end.
            let mut len = 0usize;
            for &(first, last) in &runs[..run_count] {
                for b in first..last {
                    let j = order[b];
                    let q = reference[b];
                    let dx = periodic(q[0] - p[0], geometry.side_x);
                    let dy = q[1] - p[1];
                    let dz = periodic(q[2] - p[2], geometry.side_z);
                    let range = radius_i + slot_radius[b] + geometry.reach;
                    let keep = (j > i) & (dx * dx + dy * dy + dz * dz < range * range);
                    row[len] = (u64::from(j) << 32) | b as u64;
                    len += usize::from(keep);
                }
            }
            // No candidate comes twice: the cells scanned are
            // distinct (see `wrap_offsets`).
            let row = &mut row[..len];
            row.sort_unstable();
            // Carry the history of pairs that were listed before (both
            // rows ascending in particle numbers).
            let (old_start, old_end) = if old_valid {
                let a = old.rank[i as usize] as usize;
                (old.offsets[a], old.offsets[a + 1])
            } else {
                (0, 0)
            };
            let old_partner = |k: usize| old.order[old.partners[k] as usize];
            let mut k = old_start;
            for &candidate in row.iter() {
                let j = (candidate >> 32) as u32;
                while k < old_end && old_partner(k) < j {
                    k += 1;
                }
                let carried = if k < old_end && old_partner(k) == j {
                    history(k)
                } else {
                    [0.0; 3]
                };
                partners.push(candidate as u32);
                carried_history.push(carried);
            }
            counts.push(len);
        }
        (counts, partners, carried_history)
    }

    /// Replaces this list by the one `plan` and its `rows` (of consecutive
    /// slot ranges, in order, covering every slot) make.
    pub fn finish(&mut self, plan: Plan, rows: Vec<Rows>) {
        let n = plan.order.len();
        let Plan {
            order: cell_order,
            reference: cell_reference,
            slot_radius,
            geometry,
            ..
        } = plan;
        let mut cell_offsets = Vec::with_capacity(n + 1);
        cell_offsets.push(0);
        let mut partners = Vec::new();
        let mut history = Vec::new();
        for (counts, p, h) in rows {
            for count in counts {
                let last = *cell_offsets.last().unwrap_or(&0);
                cell_offsets.push(last + count);
            }
            partners.extend(p);
            history.extend(h);
        }
        assert_eq!(cell_offsets.len(), n + 1, "the rows cover every slot");
        // Within each of [`FREE_PARTS`] runs of the cell order, the free
        // particles go last (both kinds in cell order), so that they fill
        // whole chunks of a worker's particles while each worker keeps its
        // region of the box. A free slot has an empty row and is nobody's
        // partner, so the pairs keep their order (and their histories their
        // places); only the partners' slots are renamed. Pairs and sums
        // over a particle's pairs go by particle numbers, so no force
        // changes by a bit.
        let mut partnered = vec![false; n];
        for &b in &partners {
            partnered[b as usize] = true;
        }
        let free_by_cell_slot: Vec<bool> = (0..n)
            .map(|a| {
                cell_offsets[a + 1] == cell_offsets[a]
                    && !partnered[a]
                    && cell_reference[a][1] - slot_radius[a] > geometry.reach
            })
            .collect();
        let mut old_of: Vec<usize> = Vec::with_capacity(n);
        for part in 0..FREE_PARTS {
            let run = part * n / FREE_PARTS..(part + 1) * n / FREE_PARTS;
            old_of.extend(run.clone().filter(|&a| !free_by_cell_slot[a]));
            old_of.extend(run.filter(|&a| free_by_cell_slot[a]));
        }
        let free: Vec<bool> = old_of.iter().map(|&a| free_by_cell_slot[a]).collect();
        let mut new_of = vec![0u32; n];
        for (slot, &a) in old_of.iter().enumerate() {
            new_of[a] = slot as u32;
        }
        for b in partners.iter_mut() {
            *b = new_of[*b as usize];
        }
        let order: Vec<u32> = old_of.iter().map(|&a| cell_order[a]).collect();
        let reference: Vec<[f64; 3]> = old_of.iter().map(|&a| cell_reference[a]).collect();
        let mut rank = vec![0u32; n];
        for (slot, &i) in order.iter().enumerate() {
            rank[i as usize] = slot as u32;
        }
        let mut offsets = Vec::with_capacity(n + 1);
        offsets.push(0);
        for &a in &old_of {
            let last = *offsets.last().unwrap_or(&0);
            offsets.push(last + cell_offsets[a + 1] - cell_offsets[a]);
        }
        // The transpose, by a counting sort of the partners over the rows in
        // ascending particle number (stable, so each slot's pairs as
        // partner are sorted by the row owner's number).
        let mut partner_offsets = vec![0usize; n + 1];
        for &b in &partners {
            partner_offsets[b as usize + 1] += 1;
        }
        for b in 0..n {
            partner_offsets[b + 1] += partner_offsets[b];
        }
        let mut fill = partner_offsets.clone();
        let mut by_partner = vec![0u32; partners.len()];
        for &a in &rank {
            let a = a as usize;
            for (pair, &b) in partners.iter().enumerate().take(offsets[a + 1]).skip(offsets[a]) {
                let b = b as usize;
                by_partner[fill[b]] = pair as u32;
                fill[b] += 1;
            }
        }
        assert!(partners.len() < AS_PARTNER as usize, "fewer than 2^31 pairs");
        let mut gather_offsets = Vec::with_capacity(n + 1);
        let mut gather = Vec::with_capacity(2 * partners.len());
        gather_offsets.push(0);
        for a in 0..n {
            gather.extend((offsets[a]..offsets[a + 1]).map(|pair| pair as u32));
            gather.extend(
                by_partner[partner_offsets[a]..partner_offsets[a + 1]]
                    .iter()
                    .map(|&pair| pair | AS_PARTNER),
            );
            gather_offsets.push(gather.len());
        }
        let mut owners = vec![0u32; partners.len()];
        for (a, row) in offsets.windows(2).enumerate() {
            owners[row[0]..row[1]].fill(a as u32);
        }
        *self = NeighbourList {
            reach: geometry.reach,
            order,
            rank,
            offsets,
            partners,
            owners,
            history,
            reference,
            partner_offsets,
            by_partner,
            gather_offsets,
            gather,
            builds: self.builds + 1,
            free,
        };
    }
}

/// The first part of a build: the cell grid, the particles sorted into it
/// (the new slot order) and their positions and radii by slot.
#[derive(Debug, Clone)]
pub struct Plan {
    geometry: Geometry,
    cell: f64,
    nx: usize,
    ny: usize,
    nz: usize,
    cx: f64,
    cz: f64,
    y_min: f64,
    /// The first slot of each cell (and one past the last).
    start: Vec<usize>,
    /// The particle in each new slot: cell order, ascending numbers within a cell.
    order: Vec<u32>,
    /// The new slot of each particle.
    rank: Vec<u32>,
    /// Positions by new slot (the new list's reference).
    reference: Vec<[f64; 3]>,
    slot_radius: Vec<f64>,
    offsets_x: Vec<usize>,
    offsets_z: Vec<usize>,
}

impl Plan {
    /// The grid for `positions` and `radii` (by particle number).
    pub fn new(positions: &[[f64; 3]], radii: &[f64], geometry: &Geometry) -> Plan {
        let n = positions.len();
        let cell = 2.0 * geometry.max_radius + geometry.reach;
        let nx = ((geometry.side_x / cell).floor() as usize).max(1);
        let nz = ((geometry.side_z / cell).floor() as usize).max(1);
        let (cx, cz) = (geometry.side_x / nx as f64, geometry.side_z / nz as f64);
        let y_max = positions.iter().map(|p| p[1]).fold(0.0f64, f64::max);
        let y_min = positions.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min).min(0.0);
        let ny = (((y_max - y_min) / cell).floor() as usize + 1).max(1);
        let mut plan = Plan {
            geometry: *geometry,
            cell,
            nx,
            ny,
            nz,
            cx,
            cz,
            y_min,
            start: Vec::new(),
            order: Vec::new(),
            rank: Vec::new(),
            reference: Vec::new(),
            slot_radius: Vec::new(),
            offsets_x: wrap_offsets(nx),
            offsets_z: wrap_offsets(nz),
        };
        // Counting sort of particles into cells.
        let cells = nx * ny * nz;
        let mut start = vec![0usize; cells + 1];
        let particle_cell: Vec<usize> = positions
            .iter()
            .map(|p| {
                let (ix, iy, iz) = plan.cell_of(p);
                plan.index(ix, iy, iz)
            })
            .collect();
        for &c in &particle_cell {
            start[c + 1] += 1;
        }
        for c in 0..cells {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut members = vec![0u32; n];
        for (i, &c) in particle_cell.iter().enumerate() {
            members[fill[c]] = i as u32;
            fill[c] += 1;
        }
        // The slots: particles in cell order, ascending numbers within a cell.
        let order = members;
        let mut rank = vec![0u32; n];
        for (a, &i) in order.iter().enumerate() {
            rank[i as usize] = a as u32;
        }
        // Positions and radii by slot, so that a run of cells is one slice
        // read in sequence (by particle number, each candidate was a
        // scattered read). The positions are also the new reference.
        plan.reference = order.iter().map(|&i| positions[i as usize]).collect();
        plan.slot_radius = order.iter().map(|&i| radii[i as usize]).collect();
        plan.start = start;
        plan.order = order;
        plan.rank = rank;
        plan
    }

    /// Particles in the plan.
    pub fn len(&self) -> usize {
        self.order.len()
    }

    /// Whether it has none.
    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }

    /// A wrapped coordinate's column is in range; `rem_euclid` (an
    /// integer division, two a particle and twice a rebuild) only for one
    /// outside the box.
    #[inline]
    fn column(t: f64, cells: usize) -> usize {
        let c = t.floor() as isize;
        if c >= 0 && (c as usize) < cells {
            c as usize
        } else {
            c.rem_euclid(cells as isize) as usize
        }
    }

    #[inline]
    fn cell_of(&self, p: &[f64; 3]) -> (usize, usize, usize) {
        let ix = Plan::column(p[0] / self.cx, self.nx);
        let iz = Plan::column(p[2] / self.cz, self.nz);
        let iy = (((p[1] - self.y_min) / self.cell).floor() as usize).min(self.ny - 1);
        (ix, iy, iz)
    }

    /// Cells by z slab, then height, then x: the workers' slot ranges are
    /// then slabs of z (periodic), each with its share of the bed and of
    /// the cloud above it. By height first, the first worker had the
    /// plate and the bed and the second the still cloud, and waited for
    /// the first at every barrier (17 % of the benchmark fall at
    /// N = 3500). x stays innermost for the scan's runs of three cells.
    #[inline]
    fn index(&self, ix: usize, iy: usize, iz: usize) -> usize {
        (iz * self.ny + iy) * self.nx + ix
    }
}

/// One chunk's rows: pair counts per particle, partners, histories.
pub type Rows = (Vec<usize>, Vec<u32>, Vec<[f64; 3]>);

fn wrap_offsets(cells: usize) -> Vec<usize> {
    match cells {
        1 => vec![0],
        2 => vec![0, 1],
        _ => vec![cells - 1, 0, 1],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_minimum_image_is_the_nearest_copy_bit_for_bit() {
        // The minimum image of a difference between two coordinates in
        // [0, side) is the one of delta - side, delta, delta + side that
        // lies in [-side/2, side/2], the shift taken only beyond half a side.
        let side = 2.0e-4;
        let nearest = |delta: f64| {
            if delta > 0.5 * side {
                delta - side
            } else if delta < -0.5 * side {
                delta + side
            } else {
                delta
            }
        };
        let half = 0.5 * side;
        let mut deltas = vec![
            0.0,
            -0.0,
            half,
            -half,
            side * (1.0 - f64::EPSILON),
            -side * (1.0 - f64::EPSILON),
        ];
        deltas.extend([half, -half].map(|h: f64| h.next_up()));
        deltas.extend([half, -half].map(|h: f64| h.next_down()));
        deltas.extend((0..1000).map(|k| side * (k as f64 / 500.0 - 1.0) * 0.999_999_7));
        for delta in deltas {
            let image = periodic(delta, side);
            assert_eq!(image.to_bits(), nearest(delta).to_bits(), "delta {delta:e} m");
            assert!(image.abs() <= half, "delta {delta:e} m gave {image:e} m");
        }
    }

    #[test]
    fn pairs_across_the_periodic_sides_are_found_and_history_survives_a_rebuild() {
        // Three particles: 0 and 1 touch across the x side, 2 is far away.
        let side = 10.0;
        let positions = vec![[0.2, 1.0, 5.0], [9.9, 1.0, 5.0], [5.0, 1.0, 5.0]];
        let radii = vec![0.2, 0.2, 0.2];
        let geometry = Geometry {
            side_x: side,
            side_z: side,
            reach: 0.1,
            max_radius: 0.2,
        };
        let mut list = NeighbourList::default();
        list.rebuild(&positions, &radii, &geometry, 2);
        // Cell order along x: particle 0 (x = 0.2), 2 (x = 5), 1 (x = 9.9).
        assert_eq!(list.order, vec![0, 2, 1]);
        assert_eq!(list.rank, vec![0, 2, 1]);
        // One pair, in the row of particle 0 (slot 0), partner particle 1 (slot 2).
        assert_eq!(list.offsets, vec![0, 1, 1, 1]);
        assert_eq!(list.partners, vec![2]);
        assert_eq!(list.partner_offsets, vec![0, 0, 0, 1]);
        assert_eq!(list.by_partner, vec![0]);
        list.history[0] = [1.0, 2.0, 3.0];
        let moved = vec![[0.25, 1.0, 5.0], [9.95, 1.0, 5.0], [5.0, 1.0, 5.0]];
        assert!(list.needs_rebuild(&moved, &geometry, 0.05));
        list.rebuild(&moved, &radii, &geometry, 1);
        assert_eq!(
            list.history[0].map(f64::to_bits),
            [1.0f64, 2.0, 3.0].map(f64::to_bits),
            "the contact keeps its spring"
        );
        assert_eq!(list.builds, 2);
    }

    /// A build in parts, as a team does it at the end of a segment (the
    /// plan, the rows of uneven slot ranges with the histories looked up
    /// through a closure, then the finish), makes the same list as one
    /// build, field by field, histories carried included.
    #[test]
    fn a_build_in_parts_makes_the_list_of_one_build() {
        let (positions, radii, geometry) = random_cloud(7, 600, 0.2..0.5, (8.0, 12.0, 8.0));
        let mut old = NeighbourList::default();
        old.rebuild(&positions, &radii, &geometry, 2);
        // Give every old pair a distinct history to carry.
        for (k, h) in old.history.iter_mut().enumerate() {
            *h = [k as f64 + 0.25, -(k as f64), 1e-3 * k as f64];
        }
        let moved: Vec<[f64; 3]> = positions
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let shift = 0.03 * ((i % 7) as f64 - 3.0);
                [
                    (p[0] + shift).rem_euclid(8.0),
                    p[1] + 0.5 * shift,
                    (p[2] - shift).rem_euclid(8.0),
                ]
            })
            .collect();
        let mut whole = old.clone();
        whole.rebuild(&moved, &radii, &geometry, 1);
        let plan = Plan::new(&moved, &radii, &geometry);
        let n = plan.len();
        let rows = [0..37, 37..38, 38..400, 400..n]
            .into_iter()
            .map(|slots| old.rows(&plan, slots, |pair| old.history[pair]))
            .collect();
        let mut parts = old.clone();
        parts.finish(plan, rows);
        let bits = |h: &[[f64; 3]]| h.iter().map(|v| v.map(f64::to_bits)).collect::<Vec<_>>();
        assert!(
            whole.partners.len() > 300,
            "a list with many pairs: {}",
            whole.partners.len()
        );
        assert!(
            whole.history.iter().filter(|h| h[0] != 0.0).count() > 150,
            "many histories carried"
        );
        assert_eq!(parts.order, whole.order);
        assert_eq!(parts.rank, whole.rank);
        assert_eq!(parts.offsets, whole.offsets);
        assert_eq!(parts.partners, whole.partners);
        assert_eq!(parts.owners, whole.owners);
        assert_eq!(bits(&parts.history), bits(&whole.history));
        assert_eq!(bits(&parts.reference), bits(&whole.reference));
        assert_eq!(parts.partner_offsets, whole.partner_offsets);
        assert_eq!(parts.by_partner, whole.by_partner);
        assert_eq!(parts.gather_offsets, whole.gather_offsets);
        assert_eq!(parts.gather, whole.gather);
        assert_eq!(parts.builds, whole.builds);
    }

    /// A free particle is one that can meet nothing before the next build:
    /// no pair listed, neither as row nor as partner, and further from the
    /// plate than the reach. The free ones go after the others within each
    /// of the runs of the cell order, so that they fill whole chunks, and
    /// the pairs stay those of the particles (checked against every pair
    /// of the cloud).
    #[test]
    fn free_particles_are_those_that_can_meet_nothing_and_go_last_in_their_run() {
        // Heights from below the plate's reach up: some particles near the
        // plate, some in pairs, most alone in the dilute part.
        let (positions, radii, geometry) = random_cloud(3, 700, 0.2..0.5, (12.0, 40.0, 12.0));
        let mut list = NeighbourList::default();
        list.rebuild(&positions, &radii, &geometry, 2);
        let n = positions.len();
        let mut paired = vec![false; n];
        let mut pairs = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                let (p, q) = (positions[i], positions[j]);
                let dx = periodic(q[0] - p[0], geometry.side_x);
                let dz = periodic(q[2] - p[2], geometry.side_z);
                let dy = q[1] - p[1];
                let range = radii[i] + radii[j] + geometry.reach;
                if dx * dx + dy * dy + dz * dz < range * range {
                    paired[i] = true;
                    paired[j] = true;
                    pairs.push((i as u32, j as u32));
                }
            }
        }
        let mut listed: Vec<(u32, u32)> = (0..n)
            .flat_map(|a| {
                let order = &list.order;
                let partners = &list.partners;
                (list.offsets[a]..list.offsets[a + 1]).map(move |k| (order[a], order[partners[k] as usize]))
            })
            .collect();
        listed.sort_unstable();
        assert_eq!(listed, pairs, "every pair in range, once, by particle numbers");
        let expected_free = |i: usize| !paired[i] && positions[i][1] - radii[i] > geometry.reach;
        let free_count = (0..n).filter(|&i| expected_free(i)).count();
        assert!(
            free_count > 100 && free_count < n - 100,
            "both kinds: {free_count} free of {n}"
        );
        for (a, &i) in list.order.iter().enumerate() {
            assert_eq!(list.free[a], expected_free(i as usize), "slot {a}, particle {i}");
        }
        // Each run of the cell order: the same particles, the others first.
        let cell_order = Plan::new(&positions, &radii, &geometry).order;
        for part in 0..FREE_PARTS {
            let run = part * n / FREE_PARTS..(part + 1) * n / FREE_PARTS;
            let cells = &cell_order[run.clone()];
            let expected: Vec<u32> = cells
                .iter()
                .filter(|&&i| !expected_free(i as usize))
                .chain(cells.iter().filter(|&&i| expected_free(i as usize)))
                .copied()
                .collect();
            assert_eq!(list.order[run].to_vec(), expected, "run {part}");
        }
    }

    /// `n` spheres of radii in `radii` placed at random in a box of the
    /// given sides and height, and its geometry (pairs listed within 0.1
    /// beyond contact).
    fn random_cloud(
        seed: u64,
        n: usize,
        radii: std::ops::Range<f64>,
        (side_x, height, side_z): (f64, f64, f64),
    ) -> (Vec<[f64; 3]>, Vec<f64>, Geometry) {
        let geometry = Geometry {
            side_x,
            side_z,
            reach: 0.1,
            max_radius: radii.end,
        };
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let radii: Vec<f64> = (0..n).map(|_| rng.random_range(radii.clone())).collect();
        let positions = (0..n)
            .map(|_| {
                [
                    rng.random_range(0.0..side_x),
                    rng.random_range(0.0..height),
                    rng.random_range(0.0..side_z),
                ]
            })
            .collect();
        (positions, radii, geometry)
    }

    /// The list's pairs as (row particle, partner particle), in row order.
    fn listed_pairs(list: &NeighbourList) -> Vec<(u32, u32)> {
        let mut listed = Vec::new();
        for a in 0..list.order.len() {
            for pair in list.offsets[a]..list.offsets[a + 1] {
                listed.push((list.order[a], list.order[list.partners[pair] as usize]));
            }
        }
        listed
    }

    /// Every pair i < j within range by minimum image, by brute force.
    fn all_pairs(positions: &[[f64; 3]], radii: &[f64], geometry: &Geometry) -> Vec<(u32, u32)> {
        let mut expected = Vec::new();
        for i in 0..positions.len() {
            for j in i + 1..positions.len() {
                let (p, q) = (positions[i], positions[j]);
                let dx = periodic(q[0] - p[0], geometry.side_x);
                let dy = q[1] - p[1];
                let dz = periodic(q[2] - p[2], geometry.side_z);
                let range = radii[i] + radii[j] + geometry.reach;
                if dx * dx + dy * dy + dz * dz < range * range {
                    expected.push((i as u32, j as u32));
                }
            }
        }
        expected
    }

    /// The cell search must find exactly the pairs within range that an
    /// all-pairs search finds, in the middle of the box and across its
    /// periodic sides, with unequal radii.
    #[test]
    fn the_list_holds_exactly_the_pairs_an_all_pairs_search_finds() {
        let n = 900;
        let (positions, radii, geometry) = random_cloud(5, n, 0.15..0.3, (12.0, 4.0, 9.0));
        let mut list = NeighbourList::default();
        list.rebuild(&positions, &radii, &geometry, 3);
        for a in 0..n {
            for pair in list.offsets[a]..list.offsets[a + 1] {
                assert_eq!(list.owners[pair] as usize, a, "each pair names its row");
            }
        }
        let mut listed = listed_pairs(&list);
        listed.sort_unstable();
        let expected = all_pairs(&positions, &radii, &geometry);
        assert!(expected.len() > 500, "a dense enough test: {} pairs", expected.len());
        assert_eq!(listed, expected);
        assert_eq!(list.owners.len(), list.partners.len());
        for a in 0..n {
            let rows = (list.offsets[a]..list.offsets[a + 1]).map(|pair| pair as u32);
            let as_partner = list.by_partner[list.partner_offsets[a]..list.partner_offsets[a + 1]]
                .iter()
                .map(|&pair| pair | AS_PARTNER);
            let expected: Vec<u32> = rows.chain(as_partner).collect();
            assert_eq!(
                list.gather[list.gather_offsets[a]..list.gather_offsets[a + 1]],
                expected[..]
            );
        }
    }

    /// A box only two cells wide and one cell deep: the scan then visits
    /// each column once (no partner twice, so a row needs no dedup) and
    /// still finds exactly the minimum-image pairs an all-pairs search finds.
    #[test]
    fn a_box_of_few_cells_lists_each_pair_once() {
        let (positions, radii, geometry) = random_cloud(11, 80, 0.1..0.3, (1.5, 6.0, 0.8));
        let mut list = NeighbourList::default();
        list.rebuild(&positions, &radii, &geometry, 2);
        let mut listed = listed_pairs(&list);
        let expected = all_pairs(&positions, &radii, &geometry);
        assert!(expected.len() > 100, "a dense enough test: {} pairs", expected.len());
        let rows_sorted = listed.windows(2).all(|w| w[0].0 != w[1].0 || w[0].1 < w[1].1);
        assert!(rows_sorted, "each row ascending in partner number, no partner twice");
        listed.sort_unstable();
        assert_eq!(listed, expected);
    }

    #[test]
    fn minimum_image() {
        assert!((periodic(9.8, 10.0) - (-0.2)).abs() < 1e-12);
        assert!((periodic(-9.8, 10.0) - 0.2).abs() < 1e-12);
        assert!((periodic(3.0, 10.0) - 3.0).abs() < 1e-12);
        assert!((wrap(10.5, 10.0) - 0.5).abs() < 1e-12);
        assert!((wrap(-0.5, 10.0) - 9.5).abs() < 1e-12);
    }
}
