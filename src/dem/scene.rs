//! A DEM scene: particles, material, box, field and run control, as a serde
//! type read from TOML (values with units or bare SI) and set from the CLI.
//! Defaults are the thesis's (Tables 3.2, 4.1, 6.1; physics.md section 3).

use serde::{Deserialize, Serialize};

/// Particle sizes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum SizeDistribution {
    /// Every particle has this diameter [m].
    Monodisperse {
        /// Diameter [m].
        diameter_m: f64,
    },
    /// Log-normal diameters (real fly ash, thesis Section 7.2), truncated to
    /// `[median / gsd^3, median * gsd^3]`.
    LogNormal {
        /// Median diameter [m].
        median_m: f64,
        /// Geometric standard deviation (> 1).
        geometric_std: f64,
    },
}

impl SizeDistribution {
    /// The characteristic (median) diameter [m].
    pub fn median_m(&self) -> f64 {
        match *self {
            SizeDistribution::Monodisperse { diameter_m } => diameter_m,
            SizeDistribution::LogNormal { median_m, .. } => median_m,
        }
    }

    /// The smallest and largest diameters it can produce [m].
    pub fn bounds_m(&self) -> (f64, f64) {
        match *self {
            SizeDistribution::Monodisperse { diameter_m } => (diameter_m, diameter_m),
            SizeDistribution::LogNormal {
                median_m,
                geometric_std,
            } => {
                let spread = geometric_std.powi(3);
                (median_m / spread, median_m * spread)
            }
        }
    }
}

/// The most particles a scene may ask for.
pub const MAX_PARTICLES: usize = 10_000_000;

/// The material of particles and plate (Tables 3.2 and 6.1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Material {
    /// Solid density [kg/m^3].
    pub density_kg_per_m3: f64,
    /// Young's modulus used in the simulation [Pa] (reduced, as the thesis's).
    pub youngs_modulus_pa: f64,
    /// Poisson's ratio.
    pub poisson_ratio: f64,
    /// Sliding friction coefficient mu_s.
    pub sliding_friction: f64,
    /// Rolling friction coefficient mu_r.
    pub rolling_friction: f64,
    /// Which normal force sets the rolling-friction torque mu_r R |F_n|
    /// (Eq. 2.23).
    pub rolling_load: RollingLoad,
    /// Normal coefficient of restitution.
    pub restitution: f64,
    /// Hamaker constant [J]; 0 switches van der Waals off.
    pub hamaker_j: f64,
    /// Minimum separation of the van der Waals force [m].
    pub minimum_separation_m: f64,
    /// The van der Waals force is cut off where it has fallen to this
    /// fraction of its value at the minimum separation.
    pub vdw_cutoff_fraction: f64,
    /// When positive, the van der Waals force is also kept out to the gap
    /// where it has fallen to this fraction of the field force q E on a
    /// median particle at the scene's (peak) field, if that is further. In a
    /// weak field the contact-relative cut-off alone drops a force still
    /// thousands of times q E (data/validation/weak-field-sensitivity.md).
    /// 0 (the default) leaves the contact-relative cut-off alone.
    pub vdw_field_cutoff_fraction: f64,
    /// Dielectric constant k_p.
    pub dielectric_constant: f64,
}

impl Default for Material {
    fn default() -> Self {
        Material {
            density_kg_per_m3: 2500.0,
            youngs_modulus_pa: 1e7,
            poisson_ratio: 0.29,
            sliding_friction: 0.4,
            rolling_friction: 0.02,
            rolling_load: RollingLoad::Contact,
            restitution: 0.5,
            hamaker_j: 6.5e-20,
            minimum_separation_m: 1e-9,
            vdw_cutoff_fraction: 0.01,
            vdw_field_cutoff_fraction: 0.0,
            dielectric_constant: 2.0,
        }
    }
}

/// The normal force in the rolling-friction torque `mu_r R |F_n|` (Eq. 2.23).
/// In a cohesive contact the two differ by the van der Waals pull, which at
/// rest the contact force carries: the contact force is about that pull, the
/// net force only the load passed on. The thesis (Table 3.1, Section 3.2)
/// names the normal contact force, elastic plus damping; the net reading is
/// kept to bound what that choice does (data/validation/README.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RollingLoad {
    /// The normal contact force, elastic plus damping (the thesis's reading).
    Contact,
    /// The contact force less the van der Waals attraction of the same pair
    /// (or of the particle and the plate).
    Net,
}

/// The shape of the imposed field over the plate (Table 4.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FieldShape {
    /// The same field everywhere.
    Uniform,
    /// `E = (1 - (dx^2 + dz^2)/a^2) E_max` inside r <= a.
    Circular,
    /// `E = (1 - max(|dx|/a, |dz|/b)) E_max`.
    Rectangular,
    /// `E = (1 - dx^2/a^2 - dz^2/b^2) E_max` inside the ellipse.
    Elliptical,
}

/// The imposed field.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FieldSpec {
    /// Peak (or uniform) field E_max [V/m].
    pub field_v_per_m: f64,
    /// Shape over the plate.
    pub shape: FieldShape,
    /// Arrangement k = a/A = b/B (Eq. 4.4); a along x, b along z.
    pub arrangement_k: f64,
    /// Aspect ratio a/b of an elliptical or rectangular field before the
    /// arrangement scaling (1 for circles). With k, a = k A and b = k B / aspect.
    pub aspect_ratio: f64,
    /// A quarter of the field at each corner of the box stands for the
    /// neighbouring fields (Chapter 4).
    pub corner_quarters: bool,
    /// Weakest field anywhere, as a fraction of E_max: stands for the far
    /// field so that every particle deposits in the end.
    pub floor_fraction: f64,
    /// Include the image force `q^2 / (16 pi eps0 h_d^2)` (Eq. 3.5).
    pub image_force: bool,
}

impl Default for FieldSpec {
    fn default() -> Self {
        FieldSpec {
            field_v_per_m: 1e5,
            shape: FieldShape::Uniform,
            arrangement_k: 0.5,
            aspect_ratio: 2.0,
            corner_quarters: true,
            floor_fraction: 0.05,
            image_force: true,
        }
    }
}

/// How a run is advanced and when it ends.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunControl {
    /// Time step as a fraction of the Rayleigh time of the smallest particle.
    pub time_step_fraction: f64,
    /// Verlet skin as a fraction of the median diameter; with
    /// `adaptive_skin`, the largest skin a list is built with.
    pub skin_fraction: f64,
    /// Choose each neighbour list's skin from how fast the particles moved
    /// under the last one, between a twentieth of `skin_fraction` and all of
    /// it (see `dem::SkinRule`). The skin changes no result: a listed pair
    /// apart exerts nothing, so particles and contacts keep their bits
    /// either way; it sets how many pairs each step screens against how
    /// often the list is built.
    pub adaptive_skin: bool,
    /// Settled when the fastest particle stays below this fraction of the
    /// characteristic impact speed `sqrt(2 a_E 10 d)` ... The default is 1 %:
    /// on the validation grid's nine scenes (1, 10, 100 um x 1e4, 1e5, 1e6
    /// V/m, same seed) 0.1 % gave the same packing fraction and coordination
    /// to four figures and took 1.0-2.6 times the steps, and (1 um, 1e4 V/m)
    /// had not reached it after 2.4 million steps (data/validation/README.md).
    pub settle_speed_fraction: f64,
    /// ... for this many time steps, with every particle in contact.
    pub settle_steps: u64,
    /// Simulated-time cap as a multiple of the free-fall time of the top
    /// particle, `sqrt(2 H / a_E)`; reaching it ends the run as not settled.
    pub max_time_factor: f64,
    /// An overlap beyond this fraction of the smaller radius is an
    /// instability. Impacts at 1e6 V/m reach 10-15 % by design (physics.md).
    pub max_overlap_fraction: f64,
}

impl Default for RunControl {
    fn default() -> Self {
        RunControl {
            time_step_fraction: 0.2,
            skin_fraction: 0.1,
            adaptive_skin: true,
            settle_speed_fraction: 1e-2,
            settle_steps: 2000,
            max_time_factor: 40.0,
            max_overlap_fraction: 0.4,
        }
    }
}

/// Everything a DEM run needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemScene {
    /// Short name.
    #[serde(default = "default_name")]
    pub name: String,
    /// Number of particles.
    #[serde(default = "default_particles")]
    pub particles: usize,
    /// Particle sizes.
    #[serde(default = "default_sizes")]
    pub sizes: SizeDistribution,
    /// Material of particles and plate.
    #[serde(default)]
    pub material: Material,
    /// Box side along x and z as a multiple of the median diameter (thesis 15 d).
    #[serde(default = "default_box")]
    pub box_side_diameters: f64,
    /// Solid fraction of the initial random arrangement (thesis 0.0814).
    #[serde(default = "default_solid_fraction")]
    pub initial_solid_fraction: f64,
    /// Random seed of the initial arrangement and sizes.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// The imposed field.
    #[serde(default)]
    pub field: FieldSpec,
    /// Run control.
    #[serde(default)]
    pub run: RunControl,
}

fn default_name() -> String {
    "dem".to_string()
}
fn default_particles() -> usize {
    3500
}
fn default_sizes() -> SizeDistribution {
    SizeDistribution::Monodisperse { diameter_m: 1e-5 }
}
fn default_box() -> f64 {
    15.0
}
fn default_solid_fraction() -> f64 {
    0.0814
}
fn default_seed() -> u64 {
    1
}

impl Default for DemScene {
    fn default() -> Self {
        DemScene {
            name: default_name(),
            particles: default_particles(),
            sizes: default_sizes(),
            material: Material::default(),
            box_side_diameters: default_box(),
            initial_solid_fraction: default_solid_fraction(),
            seed: default_seed(),
            field: FieldSpec::default(),
            run: RunControl::default(),
        }
    }
}

/// Why a DEM scene is not usable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DemSceneError {
    /// TOML that does not parse or has unknown keys.
    #[error("not a valid DEM scene: {0}")]
    Parse(String),
    /// A value out of range.
    #[error("DEM scene value {name} is {value}, but it must be {expected}")]
    OutOfRange {
        /// The key.
        name: &'static str,
        /// The value.
        value: f64,
        /// What it must be.
        expected: &'static str,
    },
}

impl DemScene {
    /// Reads and checks a scene from TOML.
    pub fn from_toml_str(text: &str) -> Result<DemScene, DemSceneError> {
        let scene: DemScene = toml::from_str(text)
            .map_err(|e| DemSceneError::Parse(crate::model::coefficients::toml_error_sentence(&e, text)))?;
        scene.validate()?;
        Ok(scene)
    }

    /// Writes the scene as TOML.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a DEM scene always serialises")
    }

    /// The box side [m].
    pub fn box_side_m(&self) -> f64 {
        self.box_side_diameters * self.sizes.median_m()
    }

    /// Checks every value.
    pub fn validate(&self) -> Result<(), DemSceneError> {
        let m = &self.material;
        let f = &self.field;
        let r = &self.run;
        let check = |name: &'static str, value: f64, ok: bool, expected: &'static str| {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(DemSceneError::OutOfRange { name, value, expected })
            }
        };
        check("particles", self.particles as f64, self.particles >= 1, "at least 1")?;
        // About 4 kB a particle in a packing (data/bench/dem-memory.txt): ten
        // million is 40 GB, beyond this project's 24 GiB machines, and a
        // larger count reached the allocator as a panic.
        check(
            "particles",
            self.particles as f64,
            self.particles <= MAX_PARTICLES,
            "at most 10,000,000",
        )?;
        match self.sizes {
            SizeDistribution::Monodisperse { diameter_m } => {
                check("sizes.diameter_m", diameter_m, diameter_m > 0.0, "positive")?
            }
            SizeDistribution::LogNormal {
                median_m,
                geometric_std,
            } => {
                check("sizes.median_m", median_m, median_m > 0.0, "positive")?;
                check(
                    "sizes.geometric_std",
                    geometric_std,
                    (1.0..=3.0).contains(&geometric_std),
                    "between 1 and 3",
                )?;
            }
        }
        check(
            "material.density_kg_per_m3",
            m.density_kg_per_m3,
            m.density_kg_per_m3 > 0.0,
            "positive",
        )?;
        check(
            "material.youngs_modulus_pa",
            m.youngs_modulus_pa,
            m.youngs_modulus_pa > 0.0,
            "positive",
        )?;
        check(
            "material.poisson_ratio",
            m.poisson_ratio,
            (0.0..0.5).contains(&m.poisson_ratio),
            "in [0, 0.5)",
        )?;
        check(
            "material.sliding_friction",
            m.sliding_friction,
            m.sliding_friction >= 0.0,
            "zero or positive",
        )?;
        check(
            "material.rolling_friction",
            m.rolling_friction,
            m.rolling_friction >= 0.0,
            "zero or positive",
        )?;
        check(
            "material.restitution",
            m.restitution,
            m.restitution > 0.0 && m.restitution <= 1.0,
            "in (0, 1]",
        )?;
        check(
            "material.hamaker_j",
            m.hamaker_j,
            m.hamaker_j >= 0.0,
            "zero or positive",
        )?;
        check(
            "material.minimum_separation_m",
            m.minimum_separation_m,
            m.minimum_separation_m > 0.0,
            "positive",
        )?;
        check(
            "material.vdw_cutoff_fraction",
            m.vdw_cutoff_fraction,
            m.vdw_cutoff_fraction > 0.0 && m.vdw_cutoff_fraction < 1.0,
            "in (0, 1)",
        )?;
        check(
            "material.vdw_field_cutoff_fraction",
            m.vdw_field_cutoff_fraction,
            (0.0..1.0).contains(&m.vdw_field_cutoff_fraction),
            "in [0, 1) (0 switches it off)",
        )?;
        check(
            "material.dielectric_constant",
            m.dielectric_constant,
            m.dielectric_constant >= 1.0,
            "at least 1",
        )?;
        check(
            "box_side_diameters",
            self.box_side_diameters,
            self.box_side_diameters >= 4.0,
            "at least 4",
        )?;
        check(
            "initial_solid_fraction",
            self.initial_solid_fraction,
            self.initial_solid_fraction > 0.0 && self.initial_solid_fraction <= 0.3,
            "in (0, 0.3]",
        )?;
        check(
            "field.field_v_per_m",
            f.field_v_per_m,
            f.field_v_per_m > 0.0,
            "positive",
        )?;
        check(
            "field.arrangement_k",
            f.arrangement_k,
            f.arrangement_k > 0.0,
            "positive",
        )?;
        check("field.aspect_ratio", f.aspect_ratio, f.aspect_ratio > 0.0, "positive")?;
        check(
            "field.floor_fraction",
            f.floor_fraction,
            (0.0..1.0).contains(&f.floor_fraction),
            "in [0, 1)",
        )?;
        check(
            "run.time_step_fraction",
            r.time_step_fraction,
            r.time_step_fraction > 0.0 && r.time_step_fraction <= 1.0,
            "in (0, 1]",
        )?;
        check(
            "run.skin_fraction",
            r.skin_fraction,
            r.skin_fraction > 0.0 && r.skin_fraction <= 1.0,
            "in (0, 1]",
        )?;
        check(
            "run.settle_speed_fraction",
            r.settle_speed_fraction,
            r.settle_speed_fraction > 0.0,
            "positive",
        )?;
        // With no calm steps asked for, the first step would count as settled
        // while the particles are still in the air.
        check(
            "run.settle_steps",
            r.settle_steps as f64,
            r.settle_steps >= 1,
            "at least 1",
        )?;
        check(
            "run.max_time_factor",
            r.max_time_factor,
            r.max_time_factor > 0.0,
            "positive",
        )?;
        check(
            "run.max_overlap_fraction",
            r.max_overlap_fraction,
            r.max_overlap_fraction > 0.0 && r.max_overlap_fraction < 1.0,
            "in (0, 1)",
        )?;
        Ok(())
    }
}
