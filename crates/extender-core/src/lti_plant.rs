//! A discrete LTI plant and its file, format 1 (`docs/plant-format.md`):
//!
//! x[k+1] = A x[k] + B u[k],   y[k] = C x[k] + D u[k].
//!
//! The file is the controller file's sibling (same loader, [`crate::format`]):
//! strict JSON (no duplicate keys, no `NaN`), the same caps, unknown keys refused,
//! every rejection naming the field, the value and what was expected. Its channels
//! carry a name and a unit and no limits: the names are how
//! [`crate::lti_loop`] wires a controller to the plant, the units how it checks
//! that the two agree.
//!
//! [`LtiPlant`] steps the matrices with plain row-major dot products: the plants
//! this is for (a model the user wants to run a controller against) are small,
//! and the per-sample cost is that of the controller's kernel or less. Everything
//! is allocated in [`LtiPlant::new`]; [`LtiPlant::output`] and
//! [`LtiPlant::advance`] allocate nothing.

use crate::file_envelope::{channels, describe, loaders, Envelope, EnvelopeSpec};
use crate::format::{Channel, FileHeader, FileKind, FormatError, StateSpaceMatrices};
use serde_json::Map;
use serde_json::Value;
use thiserror::Error;

/// The `format` tag every plant file carries.
pub const PLANT_FORMAT_TAG: &str = "extender.plant";
/// The plant-file versions this loader understands.
pub const PLANT_SUPPORTED_VERSIONS: &[u64] = &[1];
/// Keys of the top-level object of a plant file.
pub const PLANT_ROOT_KEYS: &[&str] = &[
    "format",
    "version",
    "name",
    "dt",
    "discretization",
    "inputs",
    "outputs",
    "A",
    "B",
    "C",
    "D",
    "x0",
    "continuous",
    "design",
];

/// The plant file's header: checked `discretization` before `dt`, and a
/// controller file given as a plant (the likely mistake) is named as such.
const PLANT_ENVELOPE: EnvelopeSpec = EnvelopeSpec {
    tag: PLANT_FORMAT_TAG,
    versions: PLANT_SUPPORTED_VERSIONS,
    root_keys: PLANT_ROOT_KEYS,
    default_name: "plant",
    format_hint: |format| {
        if format.as_str() == Some(crate::format::FORMAT_TAG) {
            " (this is a controller file; a plant file is written by extender.export_plant)"
        } else {
            ""
        }
    },
    dt_first: false,
};

/// A validated plant file; its shared fields are in [`FileHeader`] (it derefs
/// to it: `file.name`, `file.dt`, `file.discrete`, ...).
#[derive(Debug, Clone)]
pub struct PlantFile {
    /// Version, name, period, matrices and metadata.
    pub header: FileHeader,
    /// Input channels (name, unit), m of them, in the order of B's columns.
    pub inputs: Vec<Channel>,
    /// Output channels (name, unit), p of them, in the order of C's rows.
    pub outputs: Vec<Channel>,
    /// Initial state x[0], length n (zeros when the file has no `x0`).
    pub x0: Vec<f64>,
    /// Non-fatal findings (an unstable A: allowed, an open-loop unstable plant is
    /// what feedback is for).
    pub warnings: Vec<String>,
}

loaders!(PlantFile, FileKind::Plant, "plant file");

impl PlantFile {
    /// Validates an already parsed JSON tree.
    pub fn from_value(value: &Value) -> Result<Self, FormatError> {
        let Envelope { root, header } = Envelope::read(value, &PLANT_ENVELOPE)?;
        let d = &header.discrete;
        let (n, m, p) = (d.order(), d.inputs(), d.outputs());
        let inputs = channels(root, "inputs", m, "u", false)?;
        let outputs = channels(root, "outputs", p, "y", false)?;
        unique_names(&inputs, &outputs)?;
        let x0 = initial_state(root, n)?;
        let mut warnings = Vec::new();
        if let Some(rho) = header.unstable_radius() {
            warnings.push(format!(
                "A has spectral radius {rho:.9} >= 1: the plant is not stable in open loop \
                 (allowed; the closed loop must be, and the safety layer watches it)"
            ));
        }
        Ok(PlantFile {
            header,
            inputs,
            outputs,
            x0,
            warnings,
        })
    }
}

/// Names are how the loop wires the plant: two channels of one name are ambiguous.
fn unique_names(inputs: &[Channel], outputs: &[Channel]) -> Result<(), FormatError> {
    for (key, list) in [("inputs", inputs), ("outputs", outputs)] {
        for (i, c) in list.iter().enumerate() {
            if c.name.is_empty() {
                return Err(FormatError::invalid(
                    format!("{key}[{i}].name"),
                    "the empty string",
                    "a channel name (the loop connects channels by name)",
                ));
            }
            if let Some(j) = list[..i].iter().position(|d| d.name == c.name) {
                return Err(FormatError::invalid(
                    format!("{key}[{i}].name"),
                    format!("\"{}\", the name of {key}[{j}] too", c.name),
                    "unique channel names (the loop connects channels by name)",
                ));
            }
        }
    }
    Ok(())
}

/// The optional `x0`: n finite numbers, zeros when absent.
fn initial_state(root: &Map<String, Value>, n: usize) -> Result<Vec<f64>, FormatError> {
    Ok(match root.get("x0") {
        None | Some(Value::Null) => vec![0.0; n],
        Some(v) => {
            let list = v.as_array().ok_or_else(|| {
                FormatError::invalid("x0", describe(v), format!("a list of {n} numbers"))
            })?;
            if list.len() != n {
                return Err(FormatError::invalid(
                    "x0",
                    format!("a list of {} numbers", list.len()),
                    format!("{n} numbers (the plant's order)"),
                ));
            }
            list.iter()
                .enumerate()
                .map(|(i, x)| {
                    x.as_f64().filter(|v| v.is_finite()).ok_or_else(|| {
                        FormatError::invalid(format!("x0[{i}]"), describe(x), "a finite number")
                    })
                })
                .collect::<Result<Vec<_>, _>>()?
        }
    })
}

/// Errors from stepping an [`LtiPlant`].
#[derive(Debug, Error, PartialEq)]
pub enum LtiPlantError {
    /// The input vector has the wrong length.
    #[error("u has length {got}; expected {expected} (the plant's input count)")]
    InputLength {
        /// Length given.
        got: usize,
        /// Length required.
        expected: usize,
    },
    /// The state vector has the wrong length.
    #[error("x has length {got}; expected {expected} (the plant's order)")]
    StateLength {
        /// Length given.
        got: usize,
        /// Length required.
        expected: usize,
    },
    /// The matrices' shapes do not fit together.
    #[error("{matrix} is {rows} × {cols} with {len} entries; expected {expected}")]
    Shape {
        /// Which matrix.
        matrix: &'static str,
        /// Rows given.
        rows: usize,
        /// Columns given.
        cols: usize,
        /// Entries given.
        len: usize,
        /// What fits.
        expected: String,
    },
}

/// A discrete LTI plant, stepped allocation-free.
#[derive(Debug, Clone)]
pub struct LtiPlant {
    n: usize,
    m: usize,
    p: usize,
    /// A, n × n row-major.
    a: Vec<f64>,
    /// B, n × m row-major.
    b: Vec<f64>,
    /// C, p × n row-major.
    c: Vec<f64>,
    /// D, p × m row-major.
    d: Vec<f64>,
    x: Vec<f64>,
    x_next: Vec<f64>,
    y: Vec<f64>,
    x0: Vec<f64>,
}

impl LtiPlant {
    /// A plant from discrete matrices and an initial state (empty: zeros).
    /// Shapes are checked (the file loader has checked them already; raw matrices
    /// from Python have not).
    pub fn new(ss: &StateSpaceMatrices, x0: &[f64]) -> Result<Self, LtiPlantError> {
        let (n, m, p) = (ss.a.rows, ss.b.cols, ss.c.rows);
        for (matrix, mat, r, c) in [
            ("A", &ss.a, n, n),
            ("B", &ss.b, n, m),
            ("C", &ss.c, p, n),
            ("D", &ss.d, p, m),
        ] {
            if mat.rows != r || mat.cols != c || mat.data.len() != r * c {
                return Err(LtiPlantError::Shape {
                    matrix,
                    rows: mat.rows,
                    cols: mat.cols,
                    len: mat.data.len(),
                    expected: format!("{r} × {c} (A n×n, B n×m, C p×n, D p×m)"),
                });
            }
        }
        let x0 = if x0.is_empty() {
            vec![0.0; n]
        } else if x0.len() == n {
            x0.to_vec()
        } else {
            return Err(LtiPlantError::StateLength {
                got: x0.len(),
                expected: n,
            });
        };
        Ok(LtiPlant {
            n,
            m,
            p,
            a: ss.a.data.clone(),
            b: ss.b.data.clone(),
            c: ss.c.data.clone(),
            d: ss.d.data.clone(),
            x: x0.clone(),
            x_next: vec![0.0; n],
            y: vec![0.0; p],
            x0,
        })
    }

    /// The plant a file describes, at its initial state.
    pub fn from_file(file: &PlantFile) -> Self {
        // The loader checked every shape and x0's length: this cannot fail.
        Self::new(&file.discrete, &file.x0).expect("a loaded plant file has consistent shapes")
    }

    /// Order n.
    pub fn order(&self) -> usize {
        self.n
    }
    /// Number of inputs m.
    pub fn inputs(&self) -> usize {
        self.m
    }
    /// Number of outputs p.
    pub fn outputs(&self) -> usize {
        self.p
    }
    /// The state x[k].
    pub fn state(&self) -> &[f64] {
        &self.x
    }
    /// D[i][j]: the feedthrough from input j to output i.
    pub fn feedthrough(&self, i: usize, j: usize) -> f64 {
        self.d[i * self.m + j]
    }

    /// Back to the initial state.
    pub fn reset(&mut self) {
        self.x.copy_from_slice(&self.x0);
        self.y.fill(0.0);
    }

    /// Sets the state x[k].
    pub fn set_state(&mut self, x: &[f64]) -> Result<(), LtiPlantError> {
        if x.len() != self.n {
            return Err(LtiPlantError::StateLength {
                got: x.len(),
                expected: self.n,
            });
        }
        self.x.copy_from_slice(x);
        Ok(())
    }

    /// y[k] = C x[k] + D u[k], without changing the state.
    #[inline]
    pub fn output(&mut self, u: &[f64]) -> Result<&[f64], LtiPlantError> {
        self.check(u)?;
        let (n, m) = (self.n, self.m);
        for (i, yi) in self.y.iter_mut().enumerate() {
            *yi = dot(&self.c[i * n..(i + 1) * n], &self.x) + dot(&self.d[i * m..(i + 1) * m], u);
        }
        Ok(&self.y)
    }

    /// x[k+1] = A x[k] + B u[k].
    #[inline]
    pub fn advance(&mut self, u: &[f64]) -> Result<(), LtiPlantError> {
        self.check(u)?;
        let (n, m) = (self.n, self.m);
        for (i, xi) in self.x_next.iter_mut().enumerate() {
            *xi = dot(&self.a[i * n..(i + 1) * n], &self.x) + dot(&self.b[i * m..(i + 1) * m], u);
        }
        std::mem::swap(&mut self.x, &mut self.x_next);
        Ok(())
    }

    /// One sample: returns y[k] and advances the state to x[k+1].
    #[inline]
    pub fn step(&mut self, u: &[f64]) -> Result<&[f64], LtiPlantError> {
        self.output(u)?;
        self.advance(u)?;
        Ok(&self.y)
    }

    /// [`LtiPlant::step`] over a batch: `us` holds one row of m inputs a sample
    /// (row-major), `ys` receives one row of p outputs a sample.
    pub fn run(&mut self, us: &[f64], ys: &mut [f64]) -> Result<(), LtiPlantError> {
        let (m, p) = (self.inputs(), self.outputs());
        for (u, y) in us.chunks_exact(m.max(1)).zip(ys.chunks_exact_mut(p)) {
            y.copy_from_slice(self.step(u)?);
        }
        Ok(())
    }

    fn check(&self, u: &[f64]) -> Result<(), LtiPlantError> {
        if u.len() == self.m {
            Ok(())
        } else {
            Err(LtiPlantError::InputLength {
                got: u.len(),
                expected: self.m,
            })
        }
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::field_of;

    pub(crate) const GOOD: &str = r#"{"format":"extender.plant","version":1,"dt":0.001,
        "name":"two-mass",
        "A":[[0.9,0.1],[0.0,0.8]],"B":[[0.0,1.0],[1.0,0.0]],"C":[[1.0,0.0]],"D":[[0.0,0.5]],
        "inputs":[{"name":"force","unit":"N"},{"name":"r","unit":"m"}],
        "outputs":[{"name":"position","unit":"m"}]}"#;

    #[test]
    fn good_file_loads_and_steps_by_hand() {
        let f = PlantFile::from_str(GOOD).unwrap();
        assert_eq!(
            (f.discrete.order(), f.inputs.len(), f.outputs.len()),
            (2, 2, 1)
        );
        assert_eq!(f.inputs[1].name, "r");
        assert!(f.warnings.is_empty());
        let mut g = LtiPlant::from_file(&f);
        // k = 0: y = C·0 + D u = 0.5·2; x1 = B u = [2, 1]
        assert_eq!(g.step(&[1.0, 2.0]).unwrap(), &[1.0]);
        assert_eq!(g.state(), &[2.0, 1.0]);
        // k = 1: y = x1[0] + 0.5·0 = 2; x2 = A x1 = [0.9·2 + 0.1, 0.8]
        assert_eq!(g.step(&[0.0, 0.0]).unwrap(), &[2.0]);
        assert_eq!(g.state(), &[0.9 * 2.0 + 0.1, 0.8]);
        g.reset();
        assert_eq!(g.state(), &[0.0, 0.0]);
        assert!(matches!(
            g.step(&[1.0]),
            Err(LtiPlantError::InputLength {
                got: 1,
                expected: 2
            })
        ));
    }

    #[test]
    fn rejections_name_the_field() {
        let cases = [
            (GOOD.replace("extender.plant", "other"), "format"),
            (GOOD.replace("\"version\":1", "\"version\":2"), "version"),
            (GOOD.replace("0.001", "0"), "dt"),
            (GOOD.replace("[[0.0,1.0],[1.0,0.0]]", "[[0.0,1.0]]"), "B"),
            (GOOD.replace("\"D\":[[0.0,0.5]]", "\"D\":[[0.0]]"), "D"),
            (GOOD.replace("0.9,0.1", "NaN,0.1"), " (in field `A`)"),
            (
                GOOD.replace("\"name\":\"r\"", "\"name\":\"force\""),
                "inputs[1].name",
            ),
            (
                GOOD.replace("\"name\":\"position\"", "\"name\":\"\""),
                "outputs[0].name",
            ),
            (GOOD.replace("\"dt\"", "\"x0\":[1.0],\"dt\""), "x0"),
            (GOOD.replace("\"dt\"", "\"x0\":[1.0,true],\"dt\""), "x0[1]"),
            (
                GOOD.replace("\"unit\":\"N\"", "\"unit\":\"N\",\"min\":-1"),
                "inputs[0].min",
            ),
            (GOOD.replace("\"dt\"", "\"dtt\":1,\"dt\""), "dtt"),
            (GOOD.replace("\"inputs\":[", "\"inputs\":[{},"), "inputs"),
        ];
        for (text, field) in cases {
            let err = PlantFile::from_str(&text).unwrap_err();
            let msg = err.to_string();
            assert_eq!(field_of(err), field, "{msg}");
        }
    }

    #[test]
    fn a_controller_file_is_named_as_such() {
        let text = GOOD.replace("extender.plant", "extender.controller");
        let e = PlantFile::from_str(&text).unwrap_err().to_string();
        assert!(e.contains("this is a controller file"), "{e}");
    }

    #[test]
    fn file_errors_say_plant_file() {
        let e = PlantFile::from_path("/").unwrap_err().to_string();
        assert_eq!(e, "plant file `/` is a directory; expected a regular file");
        let e = PlantFile::from_str(&GOOD.replace("\"dt\":0.001,", "\"dt\":0.001,\"dt\":1,"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("plant file has the key `dt` twice"), "{e}");
    }

    #[test]
    fn unstable_plant_warns_and_loads() {
        let f = PlantFile::from_str(&GOOD.replace("0.9,0.1", "1.5,0.1")).unwrap();
        assert_eq!(f.warnings.len(), 1, "{:?}", f.warnings);
        assert!(f.warnings[0].contains("1.5"), "{:?}", f.warnings);
    }

    #[test]
    fn x0_is_the_initial_state() {
        let f = PlantFile::from_str(&GOOD.replace("\"dt\"", "\"x0\":[1.0,-1.0],\"dt\"")).unwrap();
        let mut g = LtiPlant::from_file(&f);
        assert_eq!(g.output(&[0.0, 0.0]).unwrap(), &[1.0]);
        g.advance(&[0.0, 0.0]).unwrap();
        g.reset();
        assert_eq!(g.state(), &[1.0, -1.0]);
    }
}
