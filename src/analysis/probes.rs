//! Local packing fractions in probe spheres (thesis Section 4.3.4: "a
//! spherical local region with a radius of 20 um", two diameters of its
//! 10 um particles). Under a non-uniform field the deposit's surface is
//! steep where strong and weak fields meet, so a column of the plate (see
//! [`Packing::local_maps`]) that straddles a slope counts the void above
//! the low side as part of its core. A probe sphere kept wholly inside the
//! deposit measures the structure where it stands.

use super::{AnalysisError, Packing};
use crate::dem::neighbours::periodic;

/// Volume shared by a sphere of radius `a` and one of radius `r` whose
/// centres are `distance` apart [m^3]: the lens of the two caps, the
/// whole smaller sphere when it lies inside the other, nothing when they
/// are apart.
pub fn sphere_sphere_volume(distance: f64, a: f64, r: f64) -> f64 {
    use std::f64::consts::PI;
    if distance >= a + r {
        return 0.0;
    }
    if distance <= (a - r).abs() {
        let small = a.min(r);
        return 4.0 / 3.0 * PI * small.powi(3);
    }
    let s = distance;
    PI * (a + r - s).powi(2) * (s * s + 2.0 * s * r - 3.0 * r * r + 2.0 * s * a + 6.0 * r * a - 3.0 * a * a)
        / (12.0 * s)
}

/// A packing indexed for probe spheres of one radius: particles binned in
/// columns of the plate at least a probe's reach wide, so that a probe
/// looks at the 3 x 3 columns around it.
pub struct SphereProbe<'a> {
    packing: &'a Packing,
    radius_m: f64,
    columns_x: usize,
    columns_z: usize,
    /// Particle indices by column, row-major in (z, x).
    members: Vec<Vec<usize>>,
}

impl<'a> SphereProbe<'a> {
    /// Probes of `radius_m` in `packing`.
    pub fn new(packing: &'a Packing, radius_m: f64) -> SphereProbe<'a> {
        let largest = packing.radii.iter().copied().fold(0.0, f64::max);
        let reach = radius_m + largest;
        let columns_x = ((packing.box_x_m / reach).floor() as usize).max(1);
        let columns_z = ((packing.box_z_m / reach).floor() as usize).max(1);
        let mut members = vec![Vec::new(); columns_x * columns_z];
        for (i, p) in packing.positions.iter().enumerate() {
            let (ix, iz) = column_of(p, packing, columns_x, columns_z);
            members[iz * columns_x + ix].push(i);
        }
        SphereProbe {
            packing,
            radius_m,
            columns_x,
            columns_z,
            members,
        }
    }

    /// The solid fraction of the probe sphere centred at `centre` [m].
    pub fn packing_fraction_at(&self, centre: [f64; 3]) -> f64 {
        let p = self.packing;
        let (ix, iz) = column_of(&centre, p, self.columns_x, self.columns_z);
        let mut solid = 0.0;
        for (cx, cz) in
            neighbourhood(ix, self.columns_x).flat_map(|cx| neighbourhood(iz, self.columns_z).map(move |cz| (cx, cz)))
        {
            for &i in &self.members[cz * self.columns_x + cx] {
                solid += sphere_sphere_volume(p.distance(centre, p.positions[i]), self.radius_m, p.radii[i]);
            }
        }
        solid / (4.0 / 3.0 * std::f64::consts::PI * self.radius_m.powi(3))
    }
}

fn column_of(p: &[f64; 3], packing: &Packing, columns_x: usize, columns_z: usize) -> (usize, usize) {
    let ix = ((p[0] / packing.box_x_m * columns_x as f64) as usize).min(columns_x - 1);
    let iz = ((p[2] / packing.box_z_m * columns_z as f64) as usize).min(columns_z - 1);
    (ix, iz)
}

/// The column indices at most one away from `i` (periodic), each once:
/// all of them when there are fewer than three.
fn neighbourhood(i: usize, count: usize) -> impl Iterator<Item = usize> + Clone {
    let first = if count >= 3 { i + count - 1 } else { 0 };
    (0..count.min(3)).map(move |k| (first + k) % count)
}

/// Probe spheres placed through a packing and what each holds.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LocalSpheres {
    /// Probe radius [m].
    pub radius_m: f64,
    /// Least clearance of a probe from the plate and from the deposit's
    /// surface [m].
    pub margin_m: f64,
    /// Probe centres [m].
    pub centres_m: Vec<[f64; 3]>,
    /// Solid fraction of each probe.
    pub packing_fraction: Vec<f64>,
}

impl Packing {
    /// Probe spheres of `radius_m` on a grid of that spacing, kept where
    /// the whole sphere lies inside the deposit: at least `margin_m` above
    /// the plate, and at least `margin_m` below the lowest surface near it.
    /// The surface is a height map on cells about one median diameter wide
    /// (each cell's highest particle top); "near" is every cell whose centre
    /// lies within the probe radius plus one diameter of the probe's axis,
    /// so that the cells cover the probe's footprint. A probe must stay
    /// within half the shorter side with the largest particle, so that it
    /// meets each particle through one image only.
    pub fn local_spheres(&self, radius_m: f64, margin_m: f64) -> Result<LocalSpheres, AnalysisError> {
        let largest = self.radii.iter().copied().fold(0.0, f64::max);
        let limit = 0.5 * self.box_x_m.min(self.box_z_m) - largest;
        if !(radius_m > 0.0 && radius_m <= limit) {
            return Err(AnalysisError::ProbeTooLarge {
                radius: radius_m,
                limit: limit.max(0.0),
            });
        }
        let d = self.median_diameter();
        // Whole cells and grid steps per side, so that a box of 30 d cut
        // by d gives 30 cells even when the quotient rounds to 29.999...
        let per_side = |side: f64, length: f64| ((side / length * (1.0 + 1e-9)).floor() as usize).max(1);
        let (cells_x, cells_z) = (per_side(self.box_x_m, d), per_side(self.box_z_m, d));
        let mut surface = vec![0.0f64; cells_x * cells_z];
        for (p, r) in self.positions.iter().zip(&self.radii) {
            let (ix, iz) = column_of(p, self, cells_x, cells_z);
            let top = &mut surface[iz * cells_x + ix];
            *top = top.max(p[1] + r);
        }
        let cell_centre = |k: usize, count: usize, side: f64| (k as f64 + 0.5) * side / count as f64;
        let footprint = radius_m + d;
        let lowest_surface_near = |x: f64, z: f64| {
            let mut lowest = f64::INFINITY;
            for iz in 0..cells_z {
                let dz = periodic(cell_centre(iz, cells_z, self.box_z_m) - z, self.box_z_m);
                for ix in 0..cells_x {
                    let dx = periodic(cell_centre(ix, cells_x, self.box_x_m) - x, self.box_x_m);
                    if dx * dx + dz * dz <= footprint * footprint {
                        lowest = lowest.min(surface[iz * cells_x + ix]);
                    }
                }
            }
            lowest
        };
        let probe = SphereProbe::new(self, radius_m);
        let (grid_x, grid_z) = (per_side(self.box_x_m, radius_m), per_side(self.box_z_m, radius_m));
        let mut centres = Vec::new();
        let mut packing_fraction = Vec::new();
        for kz in 0..grid_z {
            let z = cell_centre(kz, grid_z, self.box_z_m);
            for kx in 0..grid_x {
                let x = cell_centre(kx, grid_x, self.box_x_m);
                let ceiling = lowest_surface_near(x, z) - margin_m - radius_m;
                let mut y = margin_m + radius_m;
                while y <= ceiling {
                    centres.push([x, y, z]);
                    packing_fraction.push(probe.packing_fraction_at([x, y, z]));
                    y += radius_m;
                }
            }
        }
        Ok(LocalSpheres {
            radius_m,
            margin_m,
            centres_m: centres,
            packing_fraction,
        })
    }
}

/// One bin of [`binned`]: `low <= x < high` (the last bin holds its top).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Bin {
    /// Lower edge.
    pub low: f64,
    /// Upper edge.
    pub high: f64,
    /// Points in the bin.
    pub count: usize,
    /// Mean x of its points.
    pub mean_x: f64,
    /// Mean y of its points.
    pub mean_y: f64,
    /// Standard deviation of y (population), 0 for one point.
    pub sd_y: f64,
}

/// `y` against `x` in `bins` equal bins of x over its range (empty bins
/// left out).
pub fn binned(x: &[f64], y: &[f64], bins: usize) -> Vec<Bin> {
    let (low, high) = x
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| (l.min(v), h.max(v)));
    if x.is_empty() || bins == 0 {
        return Vec::new();
    }
    let width = ((high - low) / bins as f64).max(f64::MIN_POSITIVE);
    let mut members: Vec<Vec<(f64, f64)>> = vec![Vec::new(); bins];
    for (&a, &b) in x.iter().zip(y) {
        members[(((a - low) / width) as usize).min(bins - 1)].push((a, b));
    }
    members
        .into_iter()
        .enumerate()
        .filter(|(_, m)| !m.is_empty())
        .map(|(k, m)| {
            let n = m.len() as f64;
            let mean_x = m.iter().map(|p| p.0).sum::<f64>() / n;
            let mean_y = m.iter().map(|p| p.1).sum::<f64>() / n;
            let sd_y = (m.iter().map(|p| (p.1 - mean_y).powi(2)).sum::<f64>() / n).sqrt();
            Bin {
                low: low + k as f64 * width,
                high: low + (k + 1) as f64 * width,
                count: m.len(),
                mean_x,
                mean_y,
                sd_y,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// A simple cubic lattice of touching spheres (packing fraction pi/6),
    /// `layers` high over `side x side` sites, with `layers_right` layers
    /// instead on the half x >= side / 2.
    fn stepped_lattice(layers: usize, layers_right: usize, side: usize, d: f64) -> Packing {
        let mut lattice = super::super::tests::cubic(layers, side, d);
        let low_half = |p: &[f64; 3]| p[0] >= 0.5 * side as f64 * d && p[1] > layers_right as f64 * d;
        let kept: Vec<usize> = (0..lattice.positions.len())
            .filter(|&i| !low_half(&lattice.positions[i]))
            .collect();
        lattice.positions = kept.iter().map(|&i| lattice.positions[i]).collect();
        lattice.radii = kept.iter().map(|&i| lattice.radii[i]).collect();
        lattice
    }

    /// The lens of two spheres in its known cases: two unit spheres one
    /// radius apart share 5 pi / 12; one inside the other gives the smaller
    /// whole; apart, nothing; and the formula meets the inside case where
    /// the small sphere touches the large one from within.
    #[test]
    fn two_spheres_share_the_lens_volume() {
        assert!((sphere_sphere_volume(1.0, 1.0, 1.0) - 5.0 * PI / 12.0).abs() < 1e-12);
        let small = 4.0 / 3.0 * PI * 0.125;
        assert!((sphere_sphere_volume(0.5, 2.0, 0.5) - small).abs() < 1e-15);
        assert!((sphere_sphere_volume(0.5, 0.5, 2.0) - small).abs() < 1e-15);
        assert!(sphere_sphere_volume(2.5, 2.0, 0.5).abs() < 1e-300);
        let just_inside = sphere_sphere_volume(1.5 + 1e-9, 2.0, 0.5);
        assert!((just_inside - 4.0 / 3.0 * PI * 0.125).abs() < 1e-8, "{just_inside}");
        assert!(sphere_sphere_volume(2.5 - 1e-9, 2.0, 0.5) < 1e-12);
    }

    /// Integrated over all offsets, the shared volume of two spheres is the
    /// product of their volumes (the convolution of two indicator
    /// functions): int V(s) 4 pi s^2 ds = (4/3 pi a^3)(4/3 pi r^3).
    #[test]
    fn the_lens_integrates_to_the_product_of_the_volumes() {
        let (a, r) = (2.0, 0.5);
        let steps = 200_000;
        let h = (a + r) / steps as f64;
        // Midpoint rule: the integrand is continuous, so it converges as h^2.
        let integral: f64 = (0..steps)
            .map(|k| {
                let s = (k as f64 + 0.5) * h;
                sphere_sphere_volume(s, a, r) * 4.0 * PI * s * s * h
            })
            .sum();
        let product = (4.0 / 3.0 * PI * a.powi(3)) * (4.0 / 3.0 * PI * r.powi(3));
        assert!((integral / product - 1.0).abs() < 1e-6, "{integral} against {product}");
    }

    /// Averaged over probe centres spread evenly through one lattice cell,
    /// a probe reads the lattice's own packing fraction pi/6 (Fubini: the
    /// cell average of the probe's solid is the cell's solid). A 4 x 4 x 4
    /// grid of centres samples that average to 1.4e-4 (computed separately
    /// with the same lens formula in numpy); single probes of 2 d read
    /// 0.50 at a site and 0.55 at a cell corner.
    #[test]
    fn probes_through_a_lattice_cell_average_to_its_packing_fraction() {
        let d = 1e-5;
        let lattice = stepped_lattice(12, 12, 8, d);
        let probe = SphereProbe::new(&lattice, 2.0 * d);
        let mut sum = 0.0;
        let mut count = 0.0;
        let (mut lowest, mut highest) = (f64::INFINITY, 0.0f64);
        for (a, b, c) in (0..4).flat_map(|a| (0..4).flat_map(move |b| (0..4).map(move |c| (a, b, c)))) {
            let offset = |k: i32| (k as f64 + 0.5) / 4.0 * d;
            // A cell in the middle of the lattice, far from the plate and top.
            let phi = probe.packing_fraction_at([4.0 * d + offset(a), 6.0 * d + offset(b), 4.0 * d + offset(c)]);
            sum += phi;
            count += 1.0;
            lowest = lowest.min(phi);
            highest = highest.max(phi);
        }
        let mean = sum / count;
        assert!((mean / (PI / 6.0) - 1.0).abs() < 1e-3, "mean {mean}");
        assert!(lowest > 0.49 && highest < 0.56, "{lowest}..{highest}");
    }

    /// Across the periodic sides a probe sees the particles beyond them: a
    /// probe at a corner of the box reads what one at a corner of a lattice
    /// cell inside does.
    #[test]
    fn a_probe_reaches_across_the_periodic_sides() {
        let d = 1e-5;
        let lattice = stepped_lattice(12, 12, 8, d);
        let probe = SphereProbe::new(&lattice, 2.0 * d);
        let at_edge = probe.packing_fraction_at([0.0, 6.0 * d, 0.0]);
        let inside = probe.packing_fraction_at([4.0 * d, 6.0 * d, 4.0 * d]);
        assert!((at_edge - inside).abs() < 1e-12, "{at_edge} against {inside}");
    }

    /// In a deposit with a step (12 layers on one half, 3 on the other) the
    /// probes stay inside: none is placed over the low half or so near the
    /// step that it reaches into the void above it, so every probe reads a
    /// lattice value (0.49-0.56, see above); a probe that did poke out would
    /// read far less.
    #[test]
    fn probes_stay_inside_a_stepped_deposit() {
        let d = 1e-5;
        let deposit = stepped_lattice(12, 3, 16, d);
        let spheres = deposit.local_spheres(2.0 * d, d).unwrap();
        // A probe wider than half the box would meet particles twice.
        let too_large = deposit.local_spheres(7.6 * d, d).unwrap_err();
        assert!(matches!(too_large, AnalysisError::ProbeTooLarge { limit, .. } if (limit - 7.5 * d).abs() < 1e-18));
        assert!(!spheres.centres_m.is_empty());
        for (c, phi) in spheres.centres_m.iter().zip(&spheres.packing_fraction) {
            assert!(c[1] - 2.0 * d >= d - 1e-18, "a probe below the margin: {c:?}");
            assert!(c[1] + 2.0 * d <= 11.0 * d + 1e-18, "a probe above the margin: {c:?}");
            assert!((0.49..0.56).contains(phi), "probe at {c:?} reads {phi}");
        }
        // Only the high half (x < 8 d) holds probes, and none whose axis
        // lies within the probe radius plus a diameter of a low cell's
        // centre (the first at 8.5 d, and across the periodic side at
        // -0.5 d): of the grid's x = 1, 3, 5, 7 d on that half, 3 d and 5 d.
        let mut columns: Vec<i64> = spheres.centres_m.iter().map(|c| (c[0] / d).round() as i64).collect();
        columns.sort();
        columns.dedup();
        assert_eq!(columns, vec![3, 5]);
    }

    /// Equal bins by x, with each bin's means and spread of y.
    #[test]
    fn binning_sorts_points_by_x_and_averages_y() {
        let x = [0.0, 1.0, 2.0, 3.0, 4.0, 10.0];
        let y = [1.0, 3.0, 5.0, 5.0, 5.0, 7.0];
        let bins = binned(&x, &y, 2);
        assert_eq!(bins.len(), 2);
        assert_eq!((bins[0].count, bins[1].count), (5, 1));
        assert!((bins[0].mean_x - 2.0).abs() < 1e-12 && (bins[0].mean_y - 3.8).abs() < 1e-12);
        assert!((bins[0].sd_y - 1.6f64).abs() < 1e-12);
        assert_eq!(
            (bins[1].low, bins[1].high, bins[1].mean_y, bins[1].sd_y),
            (5.0, 10.0, 7.0, 0.0)
        );
        assert!(binned(&[], &[], 3).is_empty());
    }
}
