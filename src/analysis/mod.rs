//! Structure of a packing (thesis Chapters 3-5, physics.md section 4):
//! packing fraction of the core, coordination, contact diameters, depth
//! profiles, local maps over the plate and local probe spheres ([`probes`]).
//! Pure: a [`Packing`] in, numbers out.
//!
//! The core leaves out the layer at the plate and the uneven top surface:
//! it is the slab from `plate_layer` (default 2 median diameters) above the
//! plate to `top_layer` (default 2 median diameters) below the packing's top,
//! the top being the highest particle surface. Volumes are exact sphere-slab
//! intersections, so the packing fraction of the slab is exact.

pub mod probes;

use crate::dem::neighbours::periodic;
use crate::units::{LENGTH_DISPLAY, Pretty};

/// A packing: spheres above the plate y = 0 in a box periodic in x and z.
#[derive(Debug, Clone, PartialEq)]
pub struct Packing {
    /// Centres [m], y normal to the plate.
    pub positions: Vec<[f64; 3]>,
    /// Radii [m].
    pub radii: Vec<f64>,
    /// Periodic side along x [m].
    pub box_x_m: f64,
    /// Periodic side along z [m].
    pub box_z_m: f64,
}

/// Why a packing cannot be analysed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum AnalysisError {
    /// No particles.
    #[error("the packing holds no particles")]
    Empty,
    /// A radius that is not positive and finite.
    #[error("particle {index} has radius {radius} m; it must be positive")]
    BadRadius {
        /// Particle index.
        index: usize,
        /// The radius.
        radius: f64,
    },
    /// A particle outside the box or below the plate.
    #[error("particle {index} at ({x}, {y}, {z}) m lies outside the box (0..{box_x}, above 0, 0..{box_z})")]
    OutsideBox {
        /// Particle index.
        index: usize,
        /// x [m].
        x: f64,
        /// y [m].
        y: f64,
        /// z [m].
        z: f64,
        /// Box side x [m].
        box_x: f64,
        /// Box side z [m].
        box_z: f64,
    },
    /// Two particles overlap more than any contact can.
    #[error(
        "particles {i} and {j} overlap by {percent:.0} % of the smaller radius; more than {limit:.0} % is no physical contact"
    )]
    Overlap {
        /// First particle.
        i: usize,
        /// Second particle.
        j: usize,
        /// Overlap in percent of the smaller radius.
        percent: f64,
        /// The limit in percent.
        limit: f64,
    },
    /// A probe sphere too large for the periodic box: it would meet a
    /// particle through more than one of its images.
    #[error(
        "a probe sphere of radius {} does not fit the box: with the largest particle it must stay within half the shorter side, so at most {}",
        Pretty(*.radius, LENGTH_DISPLAY), Pretty(*.limit, LENGTH_DISPLAY)
    )]
    ProbeTooLarge {
        /// The probe radius asked for [m].
        radius: f64,
        /// The largest probe radius the box allows [m].
        limit: f64,
    },
    /// The core is empty: the packing is thinner than the layers left out.
    #[error(
        "the packing is {} high, no more than the {} at the plate and the {} below its top that the core leaves out",
        Pretty(*.height, LENGTH_DISPLAY), Pretty(*.plate_layer, LENGTH_DISPLAY), Pretty(*.top_layer, LENGTH_DISPLAY)
    )]
    NoCore {
        /// Packing height [m].
        height: f64,
        /// The layer at the plate left out [m].
        plate_layer: f64,
        /// The layer below the top surface left out [m].
        top_layer: f64,
    },
}

/// Volume of a sphere (centre height `c`, radius `r`) between heights `a < b`:
/// `int pi (r^2 - (y - c)^2) dy` over the overlap of `[a, b]` and `[c - r, c + r]`.
pub fn sphere_slab_volume(c: f64, r: f64, a: f64, b: f64) -> f64 {
    let low = a.max(c - r);
    let high = b.min(c + r);
    if high <= low {
        return 0.0;
    }
    let antiderivative = |y: f64| r * r * y - (y - c).powi(3) / 3.0;
    std::f64::consts::PI * (antiderivative(high) - antiderivative(low))
}

/// The structure of a packing.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Structure {
    /// Particles.
    pub particles: usize,
    /// Highest particle surface [m].
    pub height_m: f64,
    /// Core slab bottom and top [m].
    pub core_m: [f64; 2],
    /// Packing fraction of the core.
    pub packing_fraction: f64,
    /// Mean coordination of particles whose centres lie in the core.
    pub coordination_number: f64,
    /// Coordination distribution: `counts[z]` core particles with z contacts.
    pub coordination_counts: Vec<usize>,
    /// Contacts (centre distance below 1.01 (Ri + Rj)) in the whole packing.
    pub contacts: usize,
}

/// Options of the structural analysis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// Layer at the plate left out of the core [m].
    pub plate_layer_m: f64,
    /// Layer below the top left out of the core [m].
    pub top_layer_m: f64,
    /// Two particles touch when their centre distance is below this factor
    /// times `Ri + Rj` (Section 5.3.4; 1.01).
    pub contact_factor: f64,
}

impl Options {
    /// The defaults for a packing of median diameter `d`: 2 d left out at
    /// the plate and at the top, contact within 1.01 (Ri + Rj).
    pub fn for_diameter(d: f64) -> Options {
        Options {
            plate_layer_m: 2.0 * d,
            top_layer_m: 2.0 * d,
            contact_factor: 1.01,
        }
    }
}

impl Packing {
    /// Checks radii and positions.
    pub fn validate(&self) -> Result<(), AnalysisError> {
        if self.positions.is_empty() {
            return Err(AnalysisError::Empty);
        }
        for (index, (p, &r)) in self.positions.iter().zip(&self.radii).enumerate() {
            if !(r.is_finite() && r > 0.0) {
                return Err(AnalysisError::BadRadius { index, radius: r });
            }
            let inside = (0.0..=self.box_x_m).contains(&p[0]) && (0.0..=self.box_z_m).contains(&p[2]) && p[1] > 0.0;
            if !inside || !p.iter().all(|v| v.is_finite()) {
                return Err(AnalysisError::OutsideBox {
                    index,
                    x: p[0],
                    y: p[1],
                    z: p[2],
                    box_x: self.box_x_m,
                    box_z: self.box_z_m,
                });
            }
        }
        // The DEM's own limit (run.max_overlap_fraction) is 40 %; impacts at
        // 1e6 V/m reach 10-15 % by design (physics.md).
        let limit = 0.5;
        for (i, j, distance) in self.touching_pairs(1.0) {
            let overlap = self.radii[i] + self.radii[j] - distance;
            let smaller = self.radii[i].min(self.radii[j]);
            if overlap > limit * smaller {
                return Err(AnalysisError::Overlap {
                    i,
                    j,
                    percent: 100.0 * overlap / smaller,
                    limit: 100.0 * limit,
                });
            }
        }
        Ok(())
    }

    /// The radial distribution function of the core particles up to
    /// `max_distance`, in `bins` shells: `g(r) = n(r) / (N_core rho_n 4 pi r^2 dr)`,
    /// rho_n the core's number density. Returns (shell centres [m], g).
    pub fn radial_distribution(&self, options: &Options, max_distance: f64, bins: usize) -> (Vec<f64>, Vec<f64>) {
        let height = self.height();
        let (bottom, top) = (options.plate_layer_m, height - options.top_layer_m);
        let in_core = |i: usize| (bottom..=top).contains(&self.positions[i][1]);
        let core = (0..self.positions.len()).filter(|&i| in_core(i)).count();
        let dr = max_distance / bins as f64;
        let mut counts = vec![0.0; bins];
        for (i, j, distance) in self.pairs_within(max_distance) {
            let b = ((distance / dr) as usize).min(bins - 1);
            counts[b] += f64::from(u8::from(in_core(i))) + f64::from(u8::from(in_core(j)));
        }
        let density = core as f64 / (self.box_x_m * self.box_z_m * (top - bottom).max(f64::MIN_POSITIVE));
        let centres: Vec<f64> = (0..bins).map(|b| (b as f64 + 0.5) * dr).collect();
        let g = centres
            .iter()
            .zip(&counts)
            .map(|(r, c)| c / (core.max(1) as f64 * density * 4.0 * std::f64::consts::PI * r * r * dr))
            .collect();
        (centres, g)
    }

    /// The force ratio of Eq. 4.7 for every particle: `sum_j |F_vdw,ij| / F_e,i`,
    /// van der Waals by Eq. 2.7 at `max(h, h_min)` within `cutoff` of contact,
    /// and `F_e = q E + q^2 / (16 pi eps0 h_d^2)` (3.5) with the Pauthenier
    /// charge at the local field `field(x, z)`.
    pub fn force_ratio(
        &self,
        hamaker: f64,
        minimum_separation: f64,
        cutoff: f64,
        dielectric_constant: f64,
        field: impl Fn(f64, f64) -> f64,
    ) -> Vec<f64> {
        use crate::dem::forces;
        let max_r = self.radii.iter().copied().fold(0.0, f64::max);
        let mut vdw = vec![0.0; self.positions.len()];
        for (i, j, distance) in self.pairs_within(2.0 * max_r + cutoff) {
            let gap = distance - self.radii[i] - self.radii[j];
            if gap < cutoff {
                let f = forces::vdw_spheres(hamaker, self.radii[i], self.radii[j], gap.max(minimum_separation));
                vdw[i] += f;
                vdw[j] += f;
            }
        }
        (0..self.positions.len())
            .map(|i| {
                let p = self.positions[i];
                let e = field(p[0], p[2]);
                let q = forces::charge_per_field(self.radii[i], dielectric_constant) * e;
                vdw[i] / (q * e + forces::image_force(q, p[1].max(0.5 * self.radii[i])))
            })
            .collect()
    }

    /// The packing's height: its highest particle surface [m].
    pub fn height(&self) -> f64 {
        self.positions
            .iter()
            .zip(&self.radii)
            .map(|(p, r)| p[1] + r)
            .fold(0.0, f64::max)
    }

    /// The median diameter [m].
    pub fn median_diameter(&self) -> f64 {
        let mut d: Vec<f64> = self.radii.iter().map(|r| 2.0 * r).collect();
        d.sort_by(f64::total_cmp);
        d[d.len() / 2]
    }

    /// Every touching pair (i < j) with its centre distance, by a cell grid.
    pub fn touching_pairs(&self, contact_factor: f64) -> Vec<(usize, usize, f64)> {
        let max_r = self.radii.iter().copied().fold(0.0, f64::max);
        self.pairs_within(2.0 * max_r * contact_factor)
            .into_iter()
            .filter(|&(i, j, distance)| distance < contact_factor * (self.radii[i] + self.radii[j]))
            .collect()
    }

    /// The distance between two points of the box [m], across its periodic
    /// sides (the nearest image).
    pub fn distance(&self, a: [f64; 3], b: [f64; 3]) -> f64 {
        let d = [
            periodic(b[0] - a[0], self.box_x_m),
            b[1] - a[1],
            periodic(b[2] - a[2], self.box_z_m),
        ];
        (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
    }

    /// Every pair (i < j) whose centres lie closer than `cutoff` [m].
    pub fn pairs_within(&self, cutoff: f64) -> Vec<(usize, usize, f64)> {
        let n = self.positions.len();
        let cell = cutoff.max(f64::MIN_POSITIVE);
        let nx = ((self.box_x_m / cell).floor() as usize).max(1);
        let nz = ((self.box_z_m / cell).floor() as usize).max(1);
        let top = self.positions.iter().map(|p| p[1]).fold(0.0, f64::max);
        let ny = ((top / cell).floor() as usize + 1).max(1);
        let (cx, cz) = (self.box_x_m / nx as f64, self.box_z_m / nz as f64);
        let key = |p: &[f64; 3]| {
            let ix = ((p[0] / cx) as usize).min(nx - 1);
            let iz = ((p[2] / cz) as usize).min(nz - 1);
            let iy = ((p[1] / cell) as usize).min(ny - 1);
            (ix, iy, iz)
        };
        let mut cells: Vec<Vec<usize>> = vec![Vec::new(); nx * ny * nz];
        for (i, p) in self.positions.iter().enumerate() {
            let (ix, iy, iz) = key(p);
            cells[(iy * nz + iz) * nx + ix].push(i);
        }
        let mut pairs = Vec::new();
        let wrap = |c: isize, m: usize| c.rem_euclid(m as isize) as usize;
        for i in 0..n {
            let p = self.positions[i];
            let (ix, iy, iz) = key(&p);
            let mut seen: Vec<usize> = Vec::new();
            for dy in -1isize..=1 {
                let jy = iy as isize + dy;
                if jy < 0 || jy >= ny as isize {
                    continue;
                }
                for dx in -1isize..=1 {
                    for dz in -1isize..=1 {
                        let c = (jy as usize * nz + wrap(iz as isize + dz, nz)) * nx + wrap(ix as isize + dx, nx);
                        for &j in &cells[c] {
                            if j <= i || seen.contains(&j) {
                                continue;
                            }
                            seen.push(j);
                            let distance = self.distance(p, self.positions[j]);
                            if distance < cutoff {
                                pairs.push((i, j, distance));
                            }
                        }
                    }
                }
            }
        }
        pairs
    }

    /// Packing fraction, coordination and their distributions in the core.
    pub fn structure(&self, options: &Options) -> Result<Structure, AnalysisError> {
        self.validate()?;
        let height = self.height();
        let bottom = options.plate_layer_m;
        let top = height - options.top_layer_m;
        if top <= bottom {
            return Err(AnalysisError::NoCore {
                height,
                plate_layer: options.plate_layer_m,
                top_layer: options.top_layer_m,
            });
        }
        let solid: f64 = self
            .positions
            .iter()
            .zip(&self.radii)
            .map(|(p, &r)| sphere_slab_volume(p[1], r, bottom, top))
            .sum();
        let packing_fraction = solid / (self.box_x_m * self.box_z_m * (top - bottom));
        let pairs = self.touching_pairs(options.contact_factor);
        let mut count = vec![0usize; self.positions.len()];
        for &(i, j, _) in &pairs {
            count[i] += 1;
            count[j] += 1;
        }
        let core: Vec<usize> = (0..self.positions.len())
            .filter(|&i| (bottom..=top).contains(&self.positions[i][1]))
            .collect();
        let max_z = core.iter().map(|&i| count[i]).max().unwrap_or(0);
        let mut coordination_counts = vec![0usize; max_z + 1];
        for &i in &core {
            coordination_counts[count[i]] += 1;
        }
        let coordination_number = if core.is_empty() {
            0.0
        } else {
            core.iter().map(|&i| count[i] as f64).sum::<f64>() / core.len() as f64
        };
        Ok(Structure {
            particles: self.positions.len(),
            height_m: height,
            core_m: [bottom, top],
            packing_fraction,
            coordination_number,
            coordination_counts,
            contacts: pairs.len(),
        })
    }

    /// Local maps over the plate (Chapter 4's local analysis): the plate is
    /// cut into `cells x cells` columns; each gets its height (highest
    /// particle surface whose centre lies in it) and its packing fraction
    /// between the plate layer and 2 d below its own height (NaN when the
    /// column is too thin for a core).
    pub fn local_maps(&self, cells: usize, options: &Options) -> LocalMaps {
        let cells = cells.max(1);
        let mut height = vec![0.0f64; cells * cells];
        let cell_of = |p: &[f64; 3]| {
            let ix = ((p[0] / self.box_x_m * cells as f64) as usize).min(cells - 1);
            let iz = ((p[2] / self.box_z_m * cells as f64) as usize).min(cells - 1);
            iz * cells + ix
        };
        for (p, r) in self.positions.iter().zip(&self.radii) {
            let c = cell_of(p);
            height[c] = height[c].max(p[1] + r);
        }
        let mut solid = vec![0.0f64; cells * cells];
        for (p, &r) in self.positions.iter().zip(&self.radii) {
            let c = cell_of(p);
            let top = height[c] - options.top_layer_m;
            solid[c] += sphere_slab_volume(p[1], r, options.plate_layer_m, top.max(options.plate_layer_m));
        }
        let area = self.box_x_m * self.box_z_m / (cells * cells) as f64;
        let packing_fraction = solid
            .iter()
            .zip(&height)
            .map(|(&v, &h)| {
                let thickness = h - options.top_layer_m - options.plate_layer_m;
                if thickness > 0.0 {
                    v / (area * thickness)
                } else {
                    f64::NAN
                }
            })
            .collect();
        LocalMaps {
            cells,
            height_m: height,
            packing_fraction,
        }
    }

    /// Contact diameters `2 sqrt(Rbar xi)` of touching pairs that overlap,
    /// corrected to the real modulus by `(Y_sim / Y_real)^exponent`
    /// (2.51/5.5: exponent 1/5 for impact-formed contacts, 1/3 for a static
    /// Hertz contact); `None` for the moduli means no correction.
    pub fn contact_diameters(&self, moduli: Option<(f64, f64)>, exponent: f64) -> Vec<f64> {
        let correction = moduli.map_or(1.0, |(simulated, real)| (simulated / real).powf(exponent));
        self.touching_pairs(1.0)
            .into_iter()
            .map(|(i, j, distance)| {
                let (ri, rj) = (self.radii[i], self.radii[j]);
                let overlap = ri + rj - distance;
                2.0 * (ri * rj / (ri + rj) * overlap).sqrt() * correction
            })
            .collect()
    }
}

/// Profiles over the height in bins: packing fraction (exact slab
/// volumes), mean coordination of the particles centred in the bin, and mean
/// contact diameter of the contacts whose midpoint lies in it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DepthProfiles {
    /// Bin centres above the plate [m].
    pub height_m: Vec<f64>,
    /// Packing fraction of each bin.
    pub packing_fraction: Vec<f64>,
    /// Mean coordination (NaN in empty bins).
    pub coordination_number: Vec<f64>,
    /// Mean contact diameter [m] (NaN where no contact), uncorrected.
    pub contact_diameter_m: Vec<f64>,
}

impl Packing {
    /// Depth profiles in bins of `bin_m`.
    pub fn depth_profiles(&self, bin_m: f64, contact_factor: f64) -> DepthProfiles {
        let height = self.height();
        let bins = ((height / bin_m).ceil() as usize).max(1);
        let mut solid = vec![0.0; bins];
        for (p, &r) in self.positions.iter().zip(&self.radii) {
            let first = (((p[1] - r) / bin_m).floor().max(0.0)) as usize;
            let last = (((p[1] + r) / bin_m).floor() as usize).min(bins - 1);
            for (b, slot) in solid.iter_mut().enumerate().take(last + 1).skip(first) {
                *slot += sphere_slab_volume(p[1], r, b as f64 * bin_m, (b + 1) as f64 * bin_m);
            }
        }
        let pairs = self.touching_pairs(contact_factor);
        let mut count = vec![0usize; self.positions.len()];
        let mut dc_sum = vec![0.0; bins];
        let mut dc_n = vec![0usize; bins];
        for &(i, j, distance) in &pairs {
            count[i] += 1;
            count[j] += 1;
            let (ri, rj) = (self.radii[i], self.radii[j]);
            let overlap = ri + rj - distance;
            if overlap > 0.0 {
                let b = ((0.5 * (self.positions[i][1] + self.positions[j][1]) / bin_m) as usize).min(bins - 1);
                dc_sum[b] += 2.0 * (ri * rj / (ri + rj) * overlap).sqrt();
                dc_n[b] += 1;
            }
        }
        let mut z_sum = vec![0.0; bins];
        let mut z_n = vec![0usize; bins];
        for (p, c) in self.positions.iter().zip(&count) {
            let b = ((p[1] / bin_m) as usize).min(bins - 1);
            z_sum[b] += *c as f64;
            z_n[b] += 1;
        }
        let mean = |sum: &[f64], n: &[usize]| {
            sum.iter()
                .zip(n)
                .map(|(s, &k)| if k > 0 { s / k as f64 } else { f64::NAN })
                .collect()
        };
        DepthProfiles {
            height_m: (0..bins).map(|b| (b as f64 + 0.5) * bin_m).collect(),
            packing_fraction: solid
                .iter()
                .map(|v| v / (self.box_x_m * self.box_z_m * bin_m))
                .collect(),
            coordination_number: mean(&z_sum, &z_n),
            contact_diameter_m: mean(&dc_sum, &dc_n),
        }
    }
}

/// Per-column maps over the plate.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LocalMaps {
    /// Columns per side.
    pub cells: usize,
    /// Height of each column [m], row-major in (z, x).
    pub height_m: Vec<f64>,
    /// Packing fraction of each column's core (NaN where too thin).
    pub packing_fraction: Vec<f64>,
}

/// Pearson correlation of two equally long series, skipping NaN pairs.
pub fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let pairs: Vec<(f64, f64)> = a
        .iter()
        .zip(b)
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .map(|(x, y)| (*x, *y))
        .collect();
    let n = pairs.len() as f64;
    if n < 2.0 {
        return f64::NAN;
    }
    let (ma, mb) = (
        pairs.iter().map(|p| p.0).sum::<f64>() / n,
        pairs.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let cov: f64 = pairs.iter().map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = pairs.iter().map(|(x, _)| (x - ma).powi(2)).sum();
    let vb: f64 = pairs.iter().map(|(_, y)| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A simple cubic lattice of spacing s touching (s = d): packing
    /// fraction pi/6 and coordination 6, both exact.
    pub(super) fn cubic(layers: usize, per_side: usize, d: f64) -> Packing {
        let mut positions = Vec::new();
        for iy in 0..layers {
            for ix in 0..per_side {
                for iz in 0..per_side {
                    positions.push([(ix as f64 + 0.5) * d, (iy as f64 + 0.5) * d, (iz as f64 + 0.5) * d]);
                }
            }
        }
        let n = positions.len();
        Packing {
            positions,
            radii: vec![0.5 * d; n],
            box_x_m: per_side as f64 * d,
            box_z_m: per_side as f64 * d,
        }
    }

    #[test]
    fn simple_cubic_lattice_has_pi_over_six_and_six_neighbours() {
        let d = 1e-5;
        let packing = cubic(12, 6, d);
        let s = packing.structure(&Options::for_diameter(d)).unwrap();
        assert!(
            (s.packing_fraction - std::f64::consts::PI / 6.0).abs() < 1e-12,
            "{}",
            s.packing_fraction
        );
        assert!((s.coordination_number - 6.0).abs() < 1e-12, "{}", s.coordination_number);
        assert_eq!(s.coordination_counts[6], s.coordination_counts.iter().sum::<usize>());
    }

    #[test]
    fn sphere_slab_volume_is_exact() {
        let r: f64 = 2.0;
        let whole = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
        assert!((sphere_slab_volume(0.0, r, -5.0, 5.0) - whole).abs() < 1e-12);
        assert!((sphere_slab_volume(0.0, r, 0.0, 5.0) - 0.5 * whole).abs() < 1e-12);
        // A cap of height h: pi h^2 (3 r - h) / 3.
        let h: f64 = 0.5;
        assert!(
            (sphere_slab_volume(0.0, r, r - h, 10.0) - std::f64::consts::PI * h * h * (3.0 * r - h) / 3.0).abs()
                < 1e-12
        );
    }

    #[test]
    fn contact_diameter_from_overlap_with_modulus_correction() {
        // Two spheres R = 1 overlapping by 0.01: Rbar = 0.5, dc = 2 sqrt(0.005).
        let packing = Packing {
            positions: vec![[2.0, 3.0, 2.0], [3.99, 3.0, 2.0]],
            radii: vec![1.0, 1.0],
            box_x_m: 10.0,
            box_z_m: 10.0,
        };
        let raw = packing.contact_diameters(None, 0.2);
        assert!((raw[0] - 2.0 * 0.005f64.sqrt()).abs() < 1e-12);
        let corrected = packing.contact_diameters(Some((1e7, 6e10)), 0.2);
        assert!((corrected[0] / raw[0] - (1e7f64 / 6e10).powf(0.2)).abs() < 1e-12);
    }

    #[test]
    fn bad_packings_are_refused() {
        let mut p = cubic(4, 4, 1.0);
        p.radii[3] = -1.0;
        assert!(matches!(p.validate(), Err(AnalysisError::BadRadius { index: 3, .. })));
        let mut p = cubic(4, 4, 1.0);
        p.positions[2][0] = 7.0;
        assert!(matches!(p.validate(), Err(AnalysisError::OutsideBox { index: 2, .. })));
        assert!(matches!(
            cubic(3, 4, 1.0).structure(&Options::for_diameter(1.0)),
            Err(AnalysisError::NoCore { .. })
        ));
    }

    #[test]
    fn depth_profiles_of_a_lattice_are_flat() {
        // Bins of one spacing aligned with the layers: pi/6 and 6 inside
        // (4 + 1 at the bottom and top layers, which have one vertical neighbour).
        let d = 1e-5;
        let p = cubic(8, 4, d);
        let profiles = p.depth_profiles(d, 1.01);
        assert_eq!(profiles.height_m.len(), 8);
        for b in 0..8 {
            assert!((profiles.packing_fraction[b] - std::f64::consts::PI / 6.0).abs() < 1e-12);
            let expected = if b == 0 || b == 7 { 5.0 } else { 6.0 };
            assert!((profiles.coordination_number[b] - expected).abs() < 1e-12, "bin {b}");
        }
    }

    #[test]
    fn rdf_of_a_lattice_peaks_at_the_spacing_and_overlaps_are_checked() {
        let d = 1e-5;
        let p = cubic(12, 6, d);
        let (r, g) = p.radial_distribution(&Options::for_diameter(d), 1.5 * d, 30);
        // The first non-zero shell is the spacing (the sqrt(2) s shell holds
        // 12 at twice r^2, so its g is as high: no claim about the maximum).
        let first_shell = g.iter().position(|v| *v > 0.0).unwrap();
        assert!(
            (r[first_shell] - d).abs() <= 0.05 * d,
            "first shell at the spacing: {}",
            r[first_shell]
        );
        // Six neighbours in the first shell: integral of rho g 4 pi r^2 dr = 6.
        let (bottom, top) = (2.0 * d, p.height() - 2.0 * d);
        let core = p.positions.iter().filter(|q| (bottom..=top).contains(&q[1])).count() as f64;
        let density = core / (p.box_x_m * p.box_z_m * (top - bottom));
        let dr = 1.5 * d / 30.0;
        let first: f64 = r
            .iter()
            .zip(&g)
            .filter(|(x, _)| **x < 1.2 * d)
            .map(|(x, g)| density * g * 4.0 * std::f64::consts::PI * x * x * dr)
            .sum();
        assert!((first - 6.0).abs() < 0.6, "{first}");
        let mut squeezed = cubic(4, 4, d);
        squeezed.positions[1][2] = squeezed.positions[0][2] + 0.3 * d;
        assert!(matches!(squeezed.validate(), Err(AnalysisError::Overlap { .. })));
    }

    #[test]
    fn force_ratio_of_two_touching_spheres_by_hand() {
        // Two spheres at h < h_min on the plate-free axis: each feels Eq. 2.7
        // at h_min; F_e = q E + image at its height.
        let r: f64 = 5e-6;
        let p = Packing {
            positions: vec![[2e-5, 1e-3, 2e-5], [2e-5 + 2.0 * r, 1e-3, 2e-5]],
            radii: vec![r, r],
            box_x_m: 1e-4,
            box_z_m: 1e-4,
        };
        let ratio = p.force_ratio(6.5e-20, 1e-9, 1e-8, 2.0, |_, _| 1e5);
        let q = crate::dem::forces::charge_per_field(r, 2.0) * 1e5;
        let expected =
            crate::dem::forces::vdw_spheres(6.5e-20, r, r, 1e-9) / (q * 1e5 + crate::dem::forces::image_force(q, 1e-3));
        assert!((ratio[0] / expected - 1.0).abs() < 1e-12 && (ratio[1] / expected - 1.0).abs() < 1e-12);
    }

    #[test]
    fn correlation_of_a_line_is_one() {
        assert!((correlation(&[1.0, 2.0, 3.0], &[2.0, 4.0, 6.0]) - 1.0).abs() < 1e-12);
        assert!((correlation(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
    }
}
