//! Coefficient sets of the reduced models: data with provenance, not code.
//!
//! A set is read from TOML (unknown keys are rejected so a typo never passes
//! silently as a default) and checked before use. The thesis's set is
//! compiled in from `presets/coefficients/thesis.toml`, so the file and the
//! default can never differ.

use serde::{Deserialize, Serialize};

/// The version of the coefficient-file layout this build reads.
pub const SCHEMA_VERSION: u32 = 1;

/// The thesis coefficients, as shipped in `presets/coefficients/thesis.toml`.
pub const THESIS_TOML: &str = include_str!("../../presets/coefficients/thesis.toml");

/// Where a coefficient set came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    /// Publication, run store or tool that produced the values.
    pub source: String,
    /// When they were fitted or published.
    pub date: String,
    /// What measurements they were fitted on.
    pub fitted_on: String,
    /// Free-form extras (metrics, run ids) written by a recalibration.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub notes: Option<String>,
}

/// The calibrated range of a coefficient set (Table 6.1 for the thesis).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Range {
    /// Particle diameter, [min, max] in metres.
    pub diameter_m: [f64; 2],
    /// Imposed field, [min, max] in V/m.
    pub field_v_per_m: [f64; 2],
}

/// The shape factor's coefficients: `phi = 1 + (i ln E - j) exp(k (E d)^l)`
/// (the inner factor of Eq. 6.8).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Shape {
    /// Multiplies ln E (E in V/m).
    pub i: f64,
    /// Offset of the logarithmic term.
    pub j: f64,
    /// Decay rate of the exponential; negative.
    pub k: f64,
    /// Exponent of E d (E d in V).
    pub l: f64,
}

/// Eq. 6.8: `rho = rho0 phi`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PackingFraction {
    /// Packing fraction without cohesion.
    pub rho0: f64,
    /// Shape factor coefficients.
    #[serde(flatten)]
    pub shape: Shape,
}

/// Eq. 6.9: `z = z0 (1 + m rho^4) / (1 + n rho^4)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Coordination {
    /// Limiting coordination number of a loose stable structure.
    pub z0: f64,
    /// Numerator coefficient.
    pub m: f64,
    /// Denominator coefficient.
    pub n: f64,
}

/// Eq. 6.14: `dc0 = u d^(1/3) (v E^2 d^2 + w d)^(1/3)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactDiameter {
    /// Overall scale (SI: the result is in metres with d in m and E in V/m).
    pub u: f64,
    /// Weight of the electrostatic term E^2 d^2.
    pub v: f64,
    /// Weight of the van der Waals term d.
    pub w: f64,
}

/// Eq. 6.19: `dc = dc0 (x d^(2/3) E^(3/2) H* + 1)` with `H* = H / d`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Depth {
    /// Depth coefficient.
    pub x: f64,
}

/// Eq. 6.21 as the "previous" model: C0 defaults to `u rho0 z0`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Previous {
    /// Overall constant; `None` means `u rho0 z0` from the sub-models.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c0: Option<f64>,
}

/// An explicit conductivity model's own constant and shape factor (Table 6.2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Explicit {
    /// Overall constant C0.
    pub c0: f64,
    /// The model's own shape-factor coefficients.
    #[serde(flatten)]
    pub shape: Shape,
}

/// A complete coefficient set for every reduced model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Coefficients {
    /// Layout version; must equal [`SCHEMA_VERSION`].
    pub schema: u32,
    /// Short name shown in outputs ("thesis").
    pub name: String,
    /// Where the values come from.
    pub provenance: Provenance,
    /// Where the values were fitted.
    pub range: Range,
    /// Eq. 6.8.
    pub packing_fraction: PackingFraction,
    /// Eq. 6.9.
    pub coordination: Coordination,
    /// Eq. 6.14.
    pub contact_diameter: ContactDiameter,
    /// Eq. 6.19.
    pub depth: Depth,
    /// Eq. 6.21, previous model.
    #[serde(default)]
    pub previous: Previous,
    /// Eq. 6.21 with Table 6.2's empirical column.
    pub empirical: Explicit,
    /// Eq. 6.23 with Table 6.2's modified column.
    pub modified: Explicit,
}

/// Why a coefficient set cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CoefficientError {
    /// The TOML does not parse or has unknown or missing keys; the message
    /// carries the line and column.
    #[error("not a valid coefficient set: {0}")]
    Parse(String),
    /// The file is of another layout version.
    #[error("coefficient file has schema {found}, but this dustcake reads schema {expected}")]
    Schema {
        /// Version in the file.
        found: u32,
        /// Version this build reads.
        expected: u32,
    },
    /// A coefficient is NaN or infinite.
    #[error("coefficient {name} is {value}, but it must be a finite number")]
    NotFinite {
        /// Dotted key, such as `packing_fraction.rho0`.
        name: &'static str,
        /// The value found.
        value: f64,
    },
    /// A coefficient that must be positive is not.
    #[error("coefficient {name} is {value}, but it must be positive")]
    NotPositive {
        /// Dotted key.
        name: &'static str,
        /// The value found.
        value: f64,
    },
    /// A range whose ends are not positive and increasing.
    #[error("range {name} is [{min}, {max}], but it must be positive with min below max")]
    BadRange {
        /// Dotted key.
        name: &'static str,
        /// Lower end.
        min: f64,
        /// Upper end.
        max: f64,
    },
}

impl Coefficients {
    /// The thesis coefficients (compiled in).
    pub fn thesis() -> Coefficients {
        Coefficients::from_toml_str(THESIS_TOML)
            .expect("the compiled-in thesis coefficients parse (checked by a unit test)")
    }

    /// Reads and checks a coefficient set from TOML text.
    pub fn from_toml_str(text: &str) -> Result<Coefficients, CoefficientError> {
        let coefficients: Coefficients =
            toml::from_str(text).map_err(|error| CoefficientError::Parse(toml_error_sentence(&error, text)))?;
        coefficients.validate()?;
        Ok(coefficients)
    }

    /// Writes the set as TOML.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a coefficient set always serialises")
    }

    /// Checks every value: finite everywhere, positive where the equations
    /// need it, and a sensible calibrated range.
    pub fn validate(&self) -> Result<(), CoefficientError> {
        if self.schema != SCHEMA_VERSION {
            return Err(CoefficientError::Schema {
                found: self.schema,
                expected: SCHEMA_VERSION,
            });
        }
        let shape = |prefix: [&'static str; 4], s: &Shape| {
            [(prefix[0], s.i), (prefix[1], s.j), (prefix[2], s.k), (prefix[3], s.l)]
        };
        let mut finite: Vec<(&'static str, f64)> = Vec::new();
        finite.extend(shape(
            [
                "packing_fraction.i",
                "packing_fraction.j",
                "packing_fraction.k",
                "packing_fraction.l",
            ],
            &self.packing_fraction.shape,
        ));
        finite.extend(shape(
            ["empirical.i", "empirical.j", "empirical.k", "empirical.l"],
            &self.empirical.shape,
        ));
        finite.extend(shape(
            ["modified.i", "modified.j", "modified.k", "modified.l"],
            &self.modified.shape,
        ));
        for (name, value) in finite {
            if !value.is_finite() {
                return Err(CoefficientError::NotFinite { name, value });
            }
        }
        let mut positive = vec![
            ("packing_fraction.rho0", self.packing_fraction.rho0),
            ("coordination.z0", self.coordination.z0),
            ("coordination.m", self.coordination.m),
            ("coordination.n", self.coordination.n),
            ("contact_diameter.u", self.contact_diameter.u),
            ("contact_diameter.v", self.contact_diameter.v),
            ("contact_diameter.w", self.contact_diameter.w),
            ("empirical.c0", self.empirical.c0),
            ("modified.c0", self.modified.c0),
        ];
        if let Some(c0) = self.previous.c0 {
            positive.push(("previous.c0", c0));
        }
        for (name, value) in positive {
            if !value.is_finite() {
                return Err(CoefficientError::NotFinite { name, value });
            }
            if value <= 0.0 {
                return Err(CoefficientError::NotPositive { name, value });
            }
        }
        // The depth coefficient may be zero (no depth effect) but not negative.
        let x = self.depth.x;
        if !x.is_finite() {
            return Err(CoefficientError::NotFinite {
                name: "depth.x",
                value: x,
            });
        }
        if x < 0.0 {
            return Err(CoefficientError::NotPositive {
                name: "depth.x",
                value: x,
            });
        }
        for (name, [min, max]) in [
            ("range.diameter_m", self.range.diameter_m),
            ("range.field_v_per_m", self.range.field_v_per_m),
        ] {
            if !(min.is_finite() && max.is_finite() && min > 0.0 && min < max) {
                return Err(CoefficientError::BadRange { name, min, max });
            }
        }
        Ok(())
    }

    /// C0 of the previous model: the file's value, or `u rho0 z0`, which is
    /// what Eq. 6.21 reduces to when the three sub-models are composed.
    pub fn previous_c0(&self) -> f64 {
        self.previous
            .c0
            .unwrap_or(self.contact_diameter.u * self.packing_fraction.rho0 * self.coordination.z0)
    }
}

/// One line for a TOML error: `line L, column C: message`, so a user sees
/// where the file is wrong without the multi-line snippet toml prints.
pub fn toml_error_sentence(error: &toml::de::Error, text: &str) -> String {
    let message = error.message().trim_end().replace('\n', " ");
    match error.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.rsplit('\n').next().map_or(0, |tail| tail.chars().count()) + 1;
            format!("line {line}, column {column}: {message}")
        }
        None => message,
    }
}

impl Default for Coefficients {
    fn default() -> Self {
        Coefficients::thesis()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[allow(
        clippy::float_cmp,
        reason = "a decimal in TOML must parse to exactly the double of the same literal"
    )]
    fn compiled_in_set_holds_the_thesis_values() {
        // Values typed from the thesis (Eqs. 6.8, 6.9, 6.14, 6.19, Table 6.2),
        // independently of the TOML file.
        let c = Coefficients::thesis();
        assert_eq!(c.name, "thesis");
        let p = c.packing_fraction;
        assert_eq!(
            [p.rho0, p.shape.i, p.shape.j, p.shape.k, p.shape.l],
            [0.619, 0.140, 2.307, -0.919, 0.306]
        );
        assert_eq!(
            [c.coordination.z0, c.coordination.m, c.coordination.n],
            [2.056, 156.609, 52.802]
        );
        let dc = c.contact_diameter;
        assert_eq!([dc.u, dc.v, dc.w], [3.734e-7, 0.305, 3.776e6]);
        assert_eq!(c.depth.x, 4.382e-11);
        let e = c.empirical;
        assert_eq!(
            [e.c0, e.shape.i, e.shape.j, e.shape.k, e.shape.l],
            [4.870e-7, 0.139, 2.408, -0.896, 0.398]
        );
        let m = c.modified;
        assert_eq!(
            [m.c0, m.shape.i, m.shape.j, m.shape.k, m.shape.l],
            [5.881e-7, 0.140, 2.307, -0.919, 0.306]
        );
        assert_eq!(c.range.diameter_m, [1e-6, 1e-4]);
        assert_eq!(c.range.field_v_per_m, [1e4, 1e6]);
        // physics.md: C0 = u rho0 z0 = 4.752e-7 for the previous model.
        assert!((c.previous_c0() - 4.752e-7).abs() < 1e-10);
    }

    #[test]
    fn round_trips_through_toml() {
        let c = Coefficients::thesis();
        let again = Coefficients::from_toml_str(&c.to_toml_string()).unwrap();
        assert_eq!(c, again);
    }

    #[test]
    fn unknown_key_is_rejected_with_its_line() {
        let text = THESIS_TOML.replace("rho0 = 0.619", "rho0 = 0.619\nrhoo = 0.6");
        let error = Coefficients::from_toml_str(&text).unwrap_err().to_string();
        assert!(error.contains("rhoo") && error.contains("line"), "{error}");
    }

    #[test]
    fn non_positive_and_bad_range_are_rejected() {
        let text = THESIS_TOML.replace("z0 = 2.056", "z0 = -2.056");
        assert!(matches!(
            Coefficients::from_toml_str(&text),
            Err(CoefficientError::NotPositive {
                name: "coordination.z0",
                ..
            })
        ));
        let text = THESIS_TOML.replace("diameter_m = [1e-6, 1e-4]", "diameter_m = [1e-4, 1e-6]");
        assert!(matches!(
            Coefficients::from_toml_str(&text),
            Err(CoefficientError::BadRange { .. })
        ));
        let text = THESIS_TOML.replace("schema = 1", "schema = 7");
        assert!(matches!(
            Coefficients::from_toml_str(&text),
            Err(CoefficientError::Schema { found: 7, .. })
        ));
        let text = THESIS_TOML.replace("x = 4.382e-11", "x = nan");
        assert!(matches!(
            Coefficients::from_toml_str(&text),
            Err(CoefficientError::NotFinite { .. })
        ));
    }
}
