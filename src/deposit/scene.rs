//! A plant scene: everything the field-deterioration question needs, as one
//! serde type read from TOML presets. Values are strings with units
//! (`diameter = "10um"`) or bare SI numbers.

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;

use crate::units::{self, Depth, Kind, UnitError};

/// How fast dust arrives on the plate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DepositionRate {
    /// Particles per m^2 per s.
    Particles(f64),
    /// kg per m^2 per s (converted with the particle density).
    Mass(f64),
}

impl DepositionRate {
    /// Solid volume arriving per plate area and time [m/s]:
    /// `rate pi d^3 / 6` for a particle flux, `rate / density` for a mass flux.
    pub fn solid_volume_rate(self, diameter_m: f64, particle_density_kg_per_m3: f64) -> f64 {
        match self {
            DepositionRate::Particles(per_m2_per_s) => per_m2_per_s * std::f64::consts::PI * diameter_m.powi(3) / 6.0,
            DepositionRate::Mass(kg_per_m2_per_s) => kg_per_m2_per_s / particle_density_kg_per_m3,
        }
    }

    /// The rate's value in SI, whichever kind.
    pub fn value(self) -> f64 {
        match self {
            DepositionRate::Particles(value) | DepositionRate::Mass(value) => value,
        }
    }

    /// Parses `1.56e7/cm2/min` (particles) or `1g/m2/s` (mass); a bare number is particles per m^2 per s.
    pub fn parse(text: &str) -> Result<DepositionRate, UnitError> {
        match units::parse_positive(text, units::PARTICLE_RATE) {
            Ok(value) => Ok(DepositionRate::Particles(value)),
            Err(UnitError::UnknownUnit { unit, .. }) => units::parse_positive(text, units::MASS_RATE)
                .map(DepositionRate::Mass)
                .map_err(|error| match error {
                    UnitError::UnknownUnit { input, .. } => UnitError::UnknownUnit {
                        input,
                        unit,
                        kind: "deposition rate",
                        expected:
                            "/cm2/min, /m2/s, /cm2/s, /m2/min (particles) or kg/m2/s, g/m2/s, g/m2/min, kg/m2/h (mass)"
                                .to_string(),
                    },
                    other => other,
                }),
            Err(other) => Err(other),
        }
    }
}

impl fmt::Display for DepositionRate {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DepositionRate::Particles(value) => write!(f, "{} /cm2/min", units::Sci(value * 60.0 / 1e4)),
            DepositionRate::Mass(value) => write!(f, "{} g/m2/s", units::Sci(value * 1e3)),
        }
    }
}

/// Why a scene cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SceneError {
    /// TOML that does not parse, or an unknown, missing or malformed key.
    #[error("not a valid scene: {0}")]
    Parse(String),
    /// A value out of its physical range.
    #[error("scene value {name} is {value} {unit}, but it must be {expected}")]
    OutOfRange {
        /// The TOML key.
        name: &'static str,
        /// The value, SI.
        value: f64,
        /// Its SI unit.
        unit: &'static str,
        /// What it must be.
        expected: &'static str,
    },
}

/// A precipitator scene: ash, field, gas and deposition, and the operator's limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Short name.
    pub name: String,
    /// What the scene stands for, with its sources.
    #[serde(default)]
    pub description: String,
    /// Particle diameter d [m].
    #[serde(rename = "diameter", with = "length")]
    pub diameter_m: f64,
    /// Clean-plate field E [V/m].
    #[serde(rename = "field", with = "field")]
    pub field_v_per_m: f64,
    /// Depth at which the one-off predictions are made (default 10 d).
    #[serde(default = "default_depth", with = "depth")]
    pub depth: Depth,
    /// Particle material conductivity sigma_m [S/m].
    #[serde(rename = "sigma_particle", with = "conductivity")]
    pub sigma_particle_s_per_m: f64,
    /// Ionised-gas conductivity sigma_gas [S/m].
    #[serde(rename = "sigma_gas", with = "conductivity")]
    pub sigma_gas_s_per_m: f64,
    /// Deposition rate.
    #[serde(with = "rate")]
    pub rate: DepositionRate,
    /// Particle (solid) density [kg/m^3], used for a mass deposition rate.
    #[serde(rename = "particle_density", default = "default_density", with = "density")]
    pub particle_density_kg_per_m3: f64,
    /// Discharge electrode to plate distance H_total [m].
    #[serde(rename = "gap", with = "length")]
    pub gap_m: f64,
    /// E*/E below which the operator raps.
    #[serde(default = "default_threshold")]
    pub threshold: f64,
    /// Breakdown strength of the layer [V/m]: back corona above it.
    #[serde(rename = "breakdown_field", default = "default_breakdown", with = "field")]
    pub breakdown_field_v_per_m: f64,
    /// How long to follow the deposit [s].
    #[serde(rename = "duration", default = "default_duration", with = "time")]
    pub duration_s: f64,
    /// Coefficient set: `thesis` (built in) or a TOML file path.
    #[serde(default = "default_coefficients")]
    pub coefficients: String,
}

fn default_depth() -> Depth {
    Depth::Diameters(10.0)
}
fn default_density() -> f64 {
    2500.0 // Table 3.2
}
fn default_threshold() -> f64 {
    0.8
}
fn default_breakdown() -> f64 {
    1e6 // 10 kV/cm, the lower end of the 10-20 kV/cm onset in the literature
}
fn default_duration() -> f64 {
    3600.0
}
fn default_coefficients() -> String {
    "thesis".to_string()
}

/// The presets compiled into the binary, by name.
pub const BUILT_IN_PRESETS: [(&str, &str); 4] = [
    ("table-6.3", include_str!("../../presets/table-6.3.toml")),
    ("inlet-field", include_str!("../../presets/inlet-field.toml")),
    ("outlet-field", include_str!("../../presets/outlet-field.toml")),
    ("high-resistivity", include_str!("../../presets/high-resistivity.toml")),
];

/// The default scene's preset name.
pub const DEFAULT_PRESET: &str = "table-6.3";

impl Scene {
    /// Reads and checks a scene from TOML text.
    pub fn from_toml_str(text: &str) -> Result<Scene, SceneError> {
        let scene: Scene = toml::from_str(text)
            .map_err(|error| SceneError::Parse(crate::model::coefficients::toml_error_sentence(&error, text)))?;
        scene.validate()?;
        Ok(scene)
    }

    /// A built-in preset by name.
    pub fn built_in(name: &str) -> Option<Scene> {
        BUILT_IN_PRESETS
            .iter()
            .find(|(preset, _)| *preset == name)
            .map(|(_, text)| Scene::from_toml_str(text).expect("built-in presets parse (checked by a unit test)"))
    }

    /// Writes the scene as TOML.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a scene always serialises")
    }

    /// Checks every value's physical range.
    pub fn validate(&self) -> Result<(), SceneError> {
        let positive: [(&'static str, f64, &'static str); 9] = [
            ("diameter", self.diameter_m, "m"),
            ("field", self.field_v_per_m, "V/m"),
            ("sigma_particle", self.sigma_particle_s_per_m, "S/m"),
            ("sigma_gas", self.sigma_gas_s_per_m, "S/m"),
            ("rate", self.rate.value(), "SI"),
            ("particle_density", self.particle_density_kg_per_m3, "kg/m3"),
            ("gap", self.gap_m, "m"),
            ("breakdown_field", self.breakdown_field_v_per_m, "V/m"),
            ("duration", self.duration_s, "s"),
        ];
        for (name, value, unit) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(SceneError::OutOfRange {
                    name,
                    value,
                    unit,
                    expected: "positive and finite",
                });
            }
        }
        if !(self.threshold > 0.0 && self.threshold < 1.0) {
            return Err(SceneError::OutOfRange {
                name: "threshold",
                value: self.threshold,
                unit: "",
                expected: "between 0 and 1",
            });
        }
        let depth = self.depth.metres(self.diameter_m);
        if !(depth.is_finite() && depth > 0.0) {
            return Err(SceneError::OutOfRange {
                name: "depth",
                value: depth,
                unit: "m",
                expected: "positive and finite",
            });
        }
        Ok(())
    }

    /// The clean-plate voltage across the gap, `E H_total` [V].
    pub fn voltage_v(&self) -> f64 {
        self.field_v_per_m * self.gap_m
    }

    /// The solid volume arriving per plate area and time [m/s].
    pub fn solid_volume_rate(&self) -> f64 {
        self.rate
            .solid_volume_rate(self.diameter_m, self.particle_density_kg_per_m3)
    }
}

impl Default for Scene {
    fn default() -> Self {
        Scene::built_in(DEFAULT_PRESET).expect("the default preset is built in")
    }
}

/// Serde for a quantity: a bare SI number, or a string with a unit of `kind`;
/// written back as SI with the kind's SI spelling (`"1e-5m"`).
fn deserialize_quantity<'de, D: Deserializer<'de>>(deserializer: D, kind: Kind) -> Result<f64, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Raw {
        Number(f64),
        Text(String),
    }
    match Raw::deserialize(deserializer)? {
        Raw::Number(value) => Ok(value),
        Raw::Text(text) => units::parse(&text, kind).map_err(serde::de::Error::custom),
    }
}

fn serialize_quantity<S: Serializer>(value: f64, kind: Kind, serializer: S) -> Result<S::Ok, S::Error> {
    let unit = kind.units.first().map_or("", |(name, _)| *name);
    serializer.serialize_str(&format!("{}{unit}", ryu::Buffer::new().format(value)))
}

macro_rules! quantity_serde {
    ($module:ident, $kind:expr) => {
        mod $module {
            use super::*;
            pub fn serialize<S: Serializer>(value: &f64, serializer: S) -> Result<S::Ok, S::Error> {
                serialize_quantity(*value, $kind, serializer)
            }
            pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<f64, D::Error> {
                deserialize_quantity(deserializer, $kind)
            }
        }
    };
}

quantity_serde!(length, units::LENGTH);
quantity_serde!(field, units::FIELD);
quantity_serde!(conductivity, units::CONDUCTIVITY);
quantity_serde!(density, units::DENSITY);
quantity_serde!(time, units::TIME);

mod rate {
    use super::*;
    pub fn serialize<S: Serializer>(value: &DepositionRate, serializer: S) -> Result<S::Ok, S::Error> {
        let text = match value {
            DepositionRate::Particles(v) => format!("{}/m2/s", ryu::Buffer::new().format(*v)),
            DepositionRate::Mass(v) => format!("{}kg/m2/s", ryu::Buffer::new().format(*v)),
        };
        serializer.serialize_str(&text)
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<DepositionRate, D::Error> {
        let text = String::deserialize(deserializer)?;
        DepositionRate::parse(&text).map_err(serde::de::Error::custom)
    }
}

mod depth {
    use super::*;
    pub fn serialize<S: Serializer>(value: &Depth, serializer: S) -> Result<S::Ok, S::Error> {
        let text = match value {
            Depth::Diameters(count) => format!("{}d", ryu::Buffer::new().format(*count)),
            Depth::Metres(metres) => format!("{}m", ryu::Buffer::new().format(*metres)),
        };
        serializer.serialize_str(&text)
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Depth, D::Error> {
        let text = String::deserialize(deserializer)?;
        Depth::parse(&text).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_6_3_preset_holds_the_thesis_values() {
        let scene = Scene::built_in("table-6.3").unwrap();
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs();
        assert!(close(scene.sigma_particle_s_per_m, 1e-7));
        assert!(close(scene.sigma_gas_s_per_m, 2e-9));
        assert!(close(scene.diameter_m, 1e-5));
        assert!(close(scene.field_v_per_m, 1e6));
        assert!(close(scene.gap_m, 0.01));
        // 1.56e7 particles/cm^2/min.
        assert!(matches!(scene.rate, DepositionRate::Particles(v) if close(v, 1.56e7 * 1e4 / 60.0)));
        assert_eq!(Scene::default(), scene);
    }

    #[test]
    fn every_built_in_preset_parses_and_round_trips() {
        for (name, _) in BUILT_IN_PRESETS {
            let scene = Scene::built_in(name).unwrap();
            assert_eq!(scene.name, name);
            let again = Scene::from_toml_str(&scene.to_toml_string()).unwrap();
            assert_eq!(scene, again, "{name}");
        }
    }

    #[test]
    fn solid_volume_rate_by_hand() {
        // Table 6.3: 2.6e9 /m^2/s * pi (1e-5)^3 / 6 = 1.3614e-6 m/s.
        let particles = DepositionRate::Particles(2.6e9);
        assert!((particles.solid_volume_rate(1e-5, 2500.0) - 1.361357e-6).abs() < 1e-12);
        // 1 g/m^2/s of 2500 kg/m^3 solid: 4e-7 m/s.
        assert!((DepositionRate::Mass(1e-3).solid_volume_rate(1e-5, 2500.0) - 4e-7).abs() < 1e-20);
    }

    #[test]
    fn bad_scenes_are_refused_with_the_key() {
        let text = BUILT_IN_PRESETS[0].1;
        let negative = text.replace("gap = \"0.01m\"", "gap = \"-0.01m\"");
        assert!(matches!(
            Scene::from_toml_str(&negative),
            Err(SceneError::OutOfRange { name: "gap", .. })
        ));
        let unknown = format!("{text}\ncolour = 1\n");
        let error = Scene::from_toml_str(&unknown).unwrap_err().to_string();
        assert!(error.contains("colour") && error.contains("line"), "{error}");
        let bad_unit = text.replace("gap = \"0.01m\"", "gap = \"0.01kV\"");
        let error = Scene::from_toml_str(&bad_unit).unwrap_err().to_string();
        assert!(error.contains("unknown unit 'kV'"), "{error}");
        let rate = DepositionRate::parse("3furlongs").unwrap_err().to_string();
        assert!(rate.contains("/cm2/min") && rate.contains("kg/m2/s"), "{rate}");
    }
}
