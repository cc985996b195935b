//! `dustcake analyze RUN | --particles FILE --box LX,LZ`: the structure of a
//! packing (core packing fraction, coordination, contact diameters).

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use serde_json::json;

use super::Outcome;
use crate::analysis::{Options, Packing};
use crate::units::{self, LENGTH_DISPLAY, Pretty};

/// Output formats of `analyze`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum AnalyzeFormat {
    /// Lines with units.
    Table,
    /// One JSON object.
    Json,
}

/// Which axis of a dump is normal to the plate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Normal {
    /// y, dustcake's convention.
    Y,
    /// z, LAMMPS/LIGGGHTS's.
    Z,
}

/// Where a packing comes from, shared by `analyze` and `conductivity`.
#[derive(Debug, Clone, Args)]
pub struct PackingInput {
    /// A run folder written by `dustcake dem run`.
    #[arg(conflicts_with = "particles")]
    pub run: Option<PathBuf>,
    /// A particle file: CSV with header x,y,z,radius (metres), or a LAMMPS/LIGGGHTS `dump custom` with x y z radius.
    #[arg(long, value_name = "FILE", requires = "box_sides")]
    pub particles: Option<PathBuf>,
    /// Periodic sides of a particle file, e.g. 2e-4,2e-4 (metres) or 200um,200um.
    #[arg(long = "box", value_name = "LX,LZ")]
    pub box_sides: Option<String>,
    /// The axis normal to the plate in the particle file.
    #[arg(long, value_enum, default_value_t = Normal::Y)]
    pub normal: Normal,
    /// Real Young's modulus for the contact-diameter correction (2.51); needs a simulated modulus.
    #[arg(long, default_value_t = 6e10)]
    pub youngs_real: f64,
    /// Simulated Young's modulus of a particle file (a run folder records its own).
    #[arg(long)]
    pub youngs_simulated: Option<f64>,
    /// Exponent of the modulus correction: 0.2 (impact, default) or 1/3 (static Hertz).
    #[arg(long, default_value_t = 0.2)]
    pub exponent: f64,
}

/// Arguments of `dustcake analyze`.
#[derive(Debug, Clone, Args)]
pub struct AnalyzeArgs {
    /// The packing.
    #[command(flatten)]
    pub input: PackingInput,
    /// Columns per side of the local maps (a run under a non-uniform field).
    #[arg(long, default_value_t = 5)]
    pub cells: usize,
    /// Radius of the local probe spheres (a run under a non-uniform field),
    /// e.g. 20um; default two median diameters (Section 4.3.4's 20 um for
    /// its 10 um particles).
    #[arg(long, value_name = "LENGTH")]
    pub probe_radius: Option<String>,
    /// Output format.
    #[arg(long, value_enum, default_value_t = AnalyzeFormat::Table)]
    pub format: AnalyzeFormat,
}

/// Local maps against the run's field: per column the field at its centre,
/// height and packing fraction, and their correlations.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LocalAnalysis {
    /// Columns per side.
    pub cells: usize,
    /// Field at each column centre [V/m].
    pub field_v_per_m: Vec<f64>,
    /// Column heights [m].
    pub height_m: Vec<f64>,
    /// Column packing fractions.
    pub packing_fraction: Vec<f64>,
    /// Pearson correlation of field and packing fraction.
    pub field_packing_correlation: f64,
    /// Pearson correlation of field and height.
    pub field_height_correlation: f64,
    /// Probe spheres through the deposit (Section 4.3.4).
    pub spheres: SphereAnalysis,
}

/// Probe spheres against the run's field: each probe's field and packing
/// fraction, their correlation, and the packing fraction by field with Eq.
/// 6.8 (thesis coefficients) at each bin's mean field, as in Fig. 4.10.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SphereAnalysis {
    /// Probe radius [m].
    pub radius_m: f64,
    /// Least clearance of a probe from the plate and the surface [m].
    pub margin_m: f64,
    /// Probe centres [m].
    pub centres_m: Vec<[f64; 3]>,
    /// Field at each probe's (x, z) [V/m].
    pub field_v_per_m: Vec<f64>,
    /// Packing fraction in each probe.
    pub packing_fraction: Vec<f64>,
    /// Pearson correlation of field and packing fraction over the probes.
    pub field_packing_correlation: f64,
    /// Packing fraction in equal bins of the field.
    pub by_field: Vec<FieldBin>,
}

/// One bin of [`SphereAnalysis::by_field`].
#[derive(Debug, Clone, serde::Serialize)]
pub struct FieldBin {
    /// Field range [V/m].
    pub field_v_per_m: [f64; 2],
    /// Probes in the bin.
    pub probes: usize,
    /// Mean field of its probes [V/m].
    pub mean_field_v_per_m: f64,
    /// Mean and standard deviation of their packing fractions.
    pub packing_fraction: [f64; 2],
    /// Eq. 6.8 at the mean field and the median diameter, or why it gives none.
    pub eq_6_8: Result<f64, String>,
}

/// Field bins of the probe table.
const FIELD_BINS: usize = 5;

fn local_analysis(
    packing: &Packing,
    scene: &crate::dem::DemScene,
    cells: usize,
    probe_radius_m: f64,
) -> anyhow::Result<LocalAnalysis> {
    let d = packing.median_diameter();
    let maps = packing.local_maps(cells, &Options::for_diameter(d));
    let field_at = |x: f64, z: f64| crate::dem::local_field(&scene.field, packing.box_x_m, packing.box_z_m, x, z);
    let field: Vec<f64> = (0..cells * cells)
        .map(|c| {
            let (ix, iz) = (c % cells, c / cells);
            let x = (ix as f64 + 0.5) / cells as f64 * packing.box_x_m;
            let z = (iz as f64 + 0.5) / cells as f64 * packing.box_z_m;
            field_at(x, z)
        })
        .collect();
    // One median diameter of clearance from the plate and the surface.
    let spheres = packing.local_spheres(probe_radius_m, d).context("--probe-radius")?;
    let probe_field: Vec<f64> = spheres.centres_m.iter().map(|c| field_at(c[0], c[2])).collect();
    let coefficients = crate::model::Coefficients::thesis();
    let by_field = crate::analysis::probes::binned(&probe_field, &spheres.packing_fraction, FIELD_BINS)
        .into_iter()
        .map(|bin| FieldBin {
            field_v_per_m: [bin.low, bin.high],
            probes: bin.count,
            mean_field_v_per_m: bin.mean_x,
            packing_fraction: [bin.mean_y, bin.sd_y],
            eq_6_8: crate::model::packing_fraction(d, bin.mean_x, &coefficients).map_err(|e| e.to_string()),
        })
        .collect();
    Ok(LocalAnalysis {
        cells,
        field_packing_correlation: crate::analysis::correlation(&field, &maps.packing_fraction),
        field_height_correlation: crate::analysis::correlation(&field, &maps.height_m),
        field_v_per_m: field,
        height_m: maps.height_m,
        packing_fraction: maps.packing_fraction,
        spheres: SphereAnalysis {
            radius_m: spheres.radius_m,
            margin_m: spheres.margin_m,
            field_packing_correlation: crate::analysis::correlation(&probe_field, &spheres.packing_fraction),
            centres_m: spheres.centres_m,
            field_v_per_m: probe_field,
            packing_fraction: spheres.packing_fraction,
            by_field,
        },
    })
}

fn parse_box(text: &str) -> anyhow::Result<(f64, f64)> {
    let parts: Vec<&str> = text.split(',').collect();
    if parts.len() != 2 {
        bail!("--box '{text}' must be two lengths, LX,LZ");
    }
    Ok((
        units::parse_positive(parts[0], units::LENGTH)?,
        units::parse_positive(parts[1], units::LENGTH)?,
    ))
}

/// Reads a CSV (`x,y,z,radius` by header) or a LAMMPS/LIGGGHTS dump (last
/// snapshot, columns by its `ITEM: ATOMS` line), with the plate normal `normal`.
pub fn read_packing_file(path: &Path, normal: Normal) -> anyhow::Result<(Vec<[f64; 3]>, Vec<f64>)> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read particles '{}'", path.display()))?;
    let (mut positions, radii) = if text.starts_with("ITEM:") {
        read_dump(&text, path)?
    } else {
        super::dem::read_particles(path)?
    };
    if normal == Normal::Z {
        for p in &mut positions {
            p.swap(1, 2);
        }
    }
    Ok((positions, radii))
}

fn read_dump(text: &str, path: &Path) -> anyhow::Result<(Vec<[f64; 3]>, Vec<f64>)> {
    let lines: Vec<&str> = text.lines().collect();
    let start = lines
        .iter()
        .rposition(|l| l.starts_with("ITEM: ATOMS"))
        .with_context(|| format!("'{}' has no 'ITEM: ATOMS' line", path.display()))?;
    let names: Vec<&str> = lines[start].split_whitespace().skip(2).collect();
    let column = |name: &str| {
        names
            .iter()
            .position(|n| *n == name)
            .with_context(|| format!("the dump '{}' has no column '{name}'", path.display()))
    };
    let columns = [column("x")?, column("y")?, column("z")?, column("radius")?];
    let mut positions = Vec::new();
    let mut radii = Vec::new();
    for (offset, line) in lines[start + 1..].iter().enumerate() {
        if line.starts_with("ITEM:") {
            break;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        let mut values = [0.0; 4];
        for (value, &c) in values.iter_mut().zip(&columns) {
            *value = fields.get(c).and_then(|f| f.parse::<f64>().ok()).with_context(|| {
                format!(
                    "line {} of '{}' is not a row of numbers",
                    start + offset + 2,
                    path.display()
                )
            })?;
        }
        positions.push([values[0], values[1], values[2]]);
        radii.push(values[3]);
    }
    Ok((positions, radii))
}

/// Loads the packing, the simulated modulus (if known) and the run's scene.
pub fn load(args: &PackingInput) -> anyhow::Result<(Packing, Option<f64>, Option<crate::dem::DemScene>)> {
    if let Some(run) = &args.run {
        if run.is_file() {
            bail!(
                "'{}' is a file, not a run folder; give a particle file as --particles FILE --box LX,LZ",
                run.display()
            );
        }
        if !run.exists() {
            bail!("there is no run folder '{}'", run.display());
        }
        let (manifest, packing) = crate::store::load_packing(run)?;
        return Ok((packing, manifest.youngs_modulus_sim_pa, manifest.scene));
    }
    let Some(file) = &args.particles else {
        bail!("give a run folder or --particles FILE with --box LX,LZ");
    };
    let (box_x_m, box_z_m) = parse_box(args.box_sides.as_deref().unwrap_or(""))?;
    let (positions, radii) = read_packing_file(file, args.normal)?;
    let packing = Packing {
        positions,
        radii,
        box_x_m,
        box_z_m,
    };
    Ok((packing, args.youngs_simulated, None))
}

/// Bin edges (low, high) [m] and counts of `values` in `bins` equal bins.
fn histogram(values: &[f64], bins: usize) -> Vec<(f64, f64, usize)> {
    let (low, high) = values
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(l, h), &v| (l.min(v), h.max(v)));
    if values.is_empty() || high <= low {
        return Vec::new();
    }
    let width = (high - low) / bins as f64;
    let mut counts = vec![0usize; bins];
    for v in values {
        counts[(((v - low) / width) as usize).min(bins - 1)] += 1;
    }
    counts
        .into_iter()
        .enumerate()
        .map(|(k, c)| (low + k as f64 * width, low + (k + 1) as f64 * width, c))
        .collect()
}

/// How particle numbers in errors map to file lines.
pub const ROW_NOTE: &str = "in the particle file (particle k is data row k, line k + 2 of a CSV file)";

/// Runs `analyze`.
pub fn run(args: &AnalyzeArgs, out: &mut impl Write) -> anyhow::Result<Outcome> {
    let (packing, youngs_simulated, scene) = load(&args.input)?;
    packing.validate().context(ROW_NOTE)?;
    let d = packing.median_diameter();
    let structure = packing.structure(&Options::for_diameter(d))?;
    let moduli = youngs_simulated.map(|sim| (sim, args.input.youngs_real));
    let diameters = packing.contact_diameters(moduli, args.input.exponent);
    let mean_dc = if diameters.is_empty() {
        f64::NAN
    } else {
        diameters.iter().sum::<f64>() / diameters.len() as f64
    };
    let probe_radius_m = match &args.probe_radius {
        Some(text) => units::parse_positive(text, units::LENGTH).context("--probe-radius")?,
        None => 2.0 * d,
    };
    let local = scene
        .as_ref()
        .filter(|s| s.field.shape != crate::dem::FieldShape::Uniform)
        .map(|s| local_analysis(&packing, s, args.cells, probe_radius_m))
        .transpose()?;
    let (rdf_r, rdf_g) = packing.radial_distribution(&Options::for_diameter(d), 4.0 * d, 80);
    let histogram = histogram(&diameters, 20);
    // Eq. 4.7 needs the run's material and field: run folders only.
    let force_ratio = scene.as_ref().map(|s| {
        let m = &s.material;
        let cutoff = crate::dem::vdw_cutoff_gap(s);
        let ratios = packing.force_ratio(
            m.hamaker_j,
            m.minimum_separation_m,
            cutoff,
            m.dielectric_constant,
            |x, z| crate::dem::local_field(&s.field, packing.box_x_m, packing.box_z_m, x, z),
        );
        ratios.iter().sum::<f64>() / ratios.len() as f64
    });
    match args.format {
        AnalyzeFormat::Json => {
            let value = json!({
                "local": local,
                "rdf": {"r_over_d": rdf_r.iter().map(|r| r / d).collect::<Vec<_>>(), "g": rdf_g},
                "depth_profiles": packing.depth_profiles(2.0 * d, 1.01),
                "contact_diameter_histogram_m": histogram,
                "force_ratio_mean": force_ratio,
                "particles": structure.particles,
                "median_diameter_m": d,
                "height_m": structure.height_m,
                "core_m": structure.core_m,
                "packing_fraction": structure.packing_fraction,
                "coordination_number": structure.coordination_number,
                "coordination_counts": structure.coordination_counts,
                "contacts": structure.contacts,
                "contact_diameter_mean_m": mean_dc,
                "contact_diameter_corrected": moduli.is_some(),
            });
            serde_json::to_writer_pretty(&mut *out, &value)?;
            writeln!(out)?;
        }
        AnalyzeFormat::Table => {
            writeln!(out, "particles            {}", structure.particles)?;
            writeln!(out, "median diameter      {}", Pretty(d, LENGTH_DISPLAY))?;
            writeln!(
                out,
                "packing height       {}",
                Pretty(structure.height_m, LENGTH_DISPLAY)
            )?;
            writeln!(
                out,
                "core                 {} to {} above the plate (2 d left out at the plate and below the top)",
                Pretty(structure.core_m[0], LENGTH_DISPLAY),
                Pretty(structure.core_m[1], LENGTH_DISPLAY)
            )?;
            writeln!(out, "packing fraction     {:.4}", structure.packing_fraction)?;
            writeln!(
                out,
                "coordination number  {:.3} (centre distance < 1.01 (Ri + Rj), core particles)",
                structure.coordination_number
            )?;
            writeln!(out, "coordination counts  {:?}", structure.coordination_counts)?;
            writeln!(
                out,
                "contact diameter     {} mean over {} overlapping contacts{}",
                Pretty(mean_dc, LENGTH_DISPLAY),
                diameters.len(),
                if moduli.is_some() {
                    " (corrected to the real modulus, 2.51)"
                } else {
                    " (uncorrected)"
                }
            )?;
            if let Some(chi) = force_ratio {
                writeln!(out, "force ratio (4.7)    {chi:.4e} mean of sum |F_vdw| / F_e")?;
            }
            let first_peak = rdf_g
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.total_cmp(b.1))
                .map_or(f64::NAN, |(k, _)| rdf_r[k] / d);
            writeln!(
                out,
                "radial distribution  highest peak at {first_peak:.3} d (--format json gives g(r) to 4 d)"
            )?;
            if let Some(local) = &local {
                writeln!(
                    out,
                    "local maps           {0}x{0} columns: correlation of local field with packing fraction {1:.3}, with height {2:.3}",
                    local.cells, local.field_packing_correlation, local.field_height_correlation
                )?;
                for (c, ((e, h), rho)) in local
                    .field_v_per_m
                    .iter()
                    .zip(&local.height_m)
                    .zip(&local.packing_fraction)
                    .enumerate()
                {
                    writeln!(
                        out,
                        "  column {c:>2}: E = {:.3e} V/m, height {}, packing fraction {rho:.4}",
                        e,
                        Pretty(*h, LENGTH_DISPLAY)
                    )?;
                }
                let spheres = &local.spheres;
                if spheres.packing_fraction.is_empty() {
                    writeln!(
                        out,
                        "local spheres        no probe of radius {} fits inside the deposit {} clear of the plate and the surface; try a smaller --probe-radius",
                        Pretty(spheres.radius_m, LENGTH_DISPLAY),
                        Pretty(spheres.margin_m, LENGTH_DISPLAY)
                    )?;
                } else {
                    writeln!(
                        out,
                        "local spheres        {} probes of radius {} ({:.2} d, Section 4.3.4), each {} clear of the plate and the surface: correlation of local field with packing fraction {:.3}",
                        spheres.packing_fraction.len(),
                        Pretty(spheres.radius_m, LENGTH_DISPLAY),
                        spheres.radius_m / d,
                        Pretty(spheres.margin_m, LENGTH_DISPLAY),
                        spheres.field_packing_correlation
                    )?;
                }
                for bin in &spheres.by_field {
                    let model = match &bin.eq_6_8 {
                        Ok(value) => format!("Eq. 6.8 at the mean field {value:.4}"),
                        Err(e) => format!("Eq. 6.8 gives no value ({e})"),
                    };
                    writeln!(
                        out,
                        "  E {:.3e} to {:.3e} V/m (mean {:.3e}): {:>5} probes, packing fraction {:.4} +- {:.4}; {model}",
                        bin.field_v_per_m[0],
                        bin.field_v_per_m[1],
                        bin.mean_field_v_per_m,
                        bin.probes,
                        bin.packing_fraction[0],
                        bin.packing_fraction[1]
                    )?;
                }
            }
        }
    }
    Ok(Outcome::Complete)
}
