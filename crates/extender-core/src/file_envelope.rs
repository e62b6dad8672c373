//! What the controller file ([`crate::format`]) and the plant file
//! ([`crate::lti_plant`]) share: the loader, the caps, the header (`format`,
//! `version`, `name`, `dt`, `discretization`), the matrices, the channels, the
//! `design` metadata, and the error type that names the field.
//!
//! JSON, UTF-8. The file is parsed into a generic JSON tree first and every field
//! is then checked by hand, so that each rejection names the field, the value and
//! what was expected (a derived serde struct would report only "invalid type").
//! Sizes are capped before anything proportional to them is allocated: at most
//! [`MAX_FILE_BYTES`] are ever read (whatever the metadata says; FIFOs and devices
//! are refused), the tree is built by [`crate::strict_json`], which stops at
//! [`MAX_JSON_VALUES`] values and refuses duplicate keys, and each matrix's row
//! and column counts are checked against [`MAX_ORDER`] / [`MAX_CHANNELS`] before
//! its entries are copied. Unknown keys are refused (outside `design`, which is
//! free-form), so a misspelt `"contnuous"` is an error and not silently ignored.
//!
//! Depends on nothing but [`crate::bounded_read`] and [`crate::strict_json`]; the
//! two file modules depend on it and re-export its types.

use crate::bounded_read::{read_capped, ReadError};
use crate::strict_json::{self, StrictJsonError};
use serde_json::{Map, Value};
use std::fmt::Write as _;
use std::path::Path;
use thiserror::Error;

/// Largest controller (or plant) order accepted (the paper's full design is 53 states).
pub const MAX_ORDER: usize = 512;
/// Largest number of inputs or outputs accepted.
pub const MAX_CHANNELS: usize = 16;
/// Largest file accepted, in bytes (an order-512 controller is about 15 MB).
pub const MAX_FILE_BYTES: u64 = 64 * 1024 * 1024;
/// Largest number of JSON values (numbers, strings, arrays, objects, ...) in a
/// file: two full systems at the caps (discrete and continuous, each
/// n² + 2·n·m + m² entries and their rows) plus 65,536 for `design` metadata and
/// channels. It bounds the parse's memory (~50 bytes a value) whatever the file.
pub const MAX_JSON_VALUES: usize = 2
    * (MAX_ORDER * MAX_ORDER
        + 2 * MAX_ORDER * MAX_CHANNELS
        + MAX_CHANNELS * MAX_CHANNELS
        + 2 * (MAX_ORDER + MAX_CHANNELS))
    + 65_536;
const SYSTEM_KEYS: &[&str] = &["A", "B", "C", "D"];
const INPUT_KEYS: &[&str] = &["name", "unit"];
const OUTPUT_KEYS: &[&str] = &["name", "unit", "min", "max"];

/// Which kind of file a [`FormatError`] is about (the loader is shared by the
/// controller file and the plant file, `crate::lti_plant`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FileKind {
    /// A controller file (`extender.controller`).
    #[default]
    Controller,
    /// An LTI plant file (`extender.plant`).
    Plant,
}

impl std::fmt::Display for FileKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            FileKind::Controller => "controller file",
            FileKind::Plant => "plant file",
        })
    }
}

/// Why a controller (or plant) file was rejected.
#[derive(Debug, Error)]
pub enum FormatError {
    /// The file could not be read.
    #[error("cannot read {file} `{path}`: {source}")]
    Io {
        /// Controller or plant file.
        file: FileKind,
        /// The path given.
        path: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The path is not a regular file (directory, FIFO, device).
    #[error("{file} `{path}` is {kind}; expected a regular file")]
    NotRegular {
        /// Controller or plant file.
        file: FileKind,
        /// The path given.
        path: String,
        /// What it is, e.g. "a directory".
        kind: &'static str,
    },
    /// The file holds more than [`MAX_FILE_BYTES`] (found by reading at most one byte more).
    #[error("{file} `{path}` is larger than {max} bytes; expected at most {max} bytes")]
    FileTooLarge {
        /// Controller or plant file.
        file: FileKind,
        /// The path given.
        path: String,
        /// Cap, in bytes.
        max: u64,
    },
    /// The text is larger than [`MAX_FILE_BYTES`].
    #[error("{file} is {size} bytes; expected at most {max} bytes")]
    TooLarge {
        /// Controller or plant file.
        file: FileKind,
        /// Size found, in bytes.
        size: u64,
        /// Cap, in bytes.
        max: u64,
    },
    /// The text is not JSON (this includes `NaN` and out-of-range numbers like `1e999`).
    #[error("{file} is not valid JSON at line {line}, column {column}{near}: {message}")]
    Json {
        /// Controller or plant file.
        file: FileKind,
        /// 1-based line of the error.
        line: usize,
        /// 1-based column of the error.
        column: usize,
        /// `" (in field `X`)"` when the enclosing key could be found, else empty.
        near: String,
        /// serde_json's description.
        message: String,
    },
    /// A key appears twice in one object (JSON parsers disagree on which one wins).
    #[error("{file} has the key `{key}` twice in {at} (line {line}, column {column}); expected each key once")]
    DuplicateKey {
        /// Controller or plant file.
        file: FileKind,
        /// The key.
        key: String,
        /// Where, e.g. `(root)`, `continuous`, `outputs[0]`.
        at: String,
        /// 1-based line of the second occurrence.
        line: usize,
        /// 1-based column just after it.
        column: usize,
    },
    /// More JSON values than [`MAX_JSON_VALUES`].
    #[error("{file} holds more than {max} JSON values (passed at line {line}, column {column}); expected at most {max} (an order-{MAX_ORDER} system with {MAX_CHANNELS} channels, twice, and its metadata)")]
    TooManyValues {
        /// Controller or plant file.
        file: FileKind,
        /// The cap.
        max: usize,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
    },
    /// A field is missing or has a wrong value.
    #[error("field `{field}` is {value}; expected {expected}")]
    Invalid {
        /// JSON path of the field, e.g. `A[2][0]`.
        field: String,
        /// What was found (`missing` when absent).
        value: String,
        /// What is accepted.
        expected: String,
    },
}

impl FormatError {
    pub(crate) fn invalid(
        field: impl Into<String>,
        value: impl Into<String>,
        expected: impl Into<String>,
    ) -> Self {
        FormatError::Invalid {
            field: field.into(),
            value: value.into(),
            expected: expected.into(),
        }
    }
}

/// One channel's description.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    /// Signal name, e.g. `force_error`.
    pub name: String,
    /// Unit, e.g. `N` or `V`.
    pub unit: String,
    /// Lower saturation limit (outputs only), in the channel's unit.
    pub min: Option<f64>,
    /// Upper saturation limit (outputs only), in the channel's unit.
    pub max: Option<f64>,
}

/// A dense matrix stored row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Matrix {
    /// Number of rows.
    pub rows: usize,
    /// Number of columns.
    pub cols: usize,
    /// Entries, row-major (`data[i * cols + j]`).
    pub data: Vec<f64>,
}

impl Matrix {
    /// Entry (i, j).
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.data[i * self.cols + j]
    }
}

/// State-space matrices x' = A x + B y, u = C x + D y (continuous or discrete).
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpaceMatrices {
    /// State matrix, n × n.
    pub a: Matrix,
    /// Input matrix, n × p.
    pub b: Matrix,
    /// Output matrix, m × n.
    pub c: Matrix,
    /// Feedthrough, m × p.
    pub d: Matrix,
}

impl StateSpaceMatrices {
    /// Controller order n.
    pub fn order(&self) -> usize {
        self.a.rows
    }
    /// Number of controller inputs p (measurements).
    pub fn inputs(&self) -> usize {
        self.b.cols
    }
    /// Number of controller outputs m (commands).
    pub fn outputs(&self) -> usize {
        self.c.rows
    }
}

/// What distinguishes the two file kinds in their shared header.
#[derive(Debug, Clone, Copy)]
pub(crate) struct EnvelopeSpec {
    /// The `format` tag the file must carry.
    pub tag: &'static str,
    /// The versions the loader understands.
    pub versions: &'static [u64],
    /// The keys of the top-level object.
    pub root_keys: &'static [&'static str],
    /// The `name` when the file has none.
    pub default_name: &'static str,
    /// A hint appended to a wrong `format` tag (e.g. "this is a controller file").
    pub format_hint: fn(&Value) -> &'static str,
    /// Whether `dt` is checked before `discretization`. The two loaders have
    /// always checked them in opposite orders; keeping each order keeps the error
    /// a file with both wrong gets.
    pub dt_first: bool,
}

/// The fields a controller file and a plant file share. Both deref to it, so
/// `file.name` or `file.discrete` read as fields of either.
#[derive(Debug, Clone)]
pub struct FileHeader {
    /// File version (1).
    pub version: u64,
    /// Human-readable name.
    pub name: String,
    /// Sample period, s.
    pub dt: f64,
    /// How the discrete matrices were obtained (`tustin`, `tustin-prewarp`, `zoh`,
    /// `discrete`, ...).
    pub discretization: String,
    /// Discrete matrices at period `dt` (x⁺ = A x + B u, y = C x + D u).
    pub discrete: StateSpaceMatrices,
    /// The continuous system the discrete one came from, if stored.
    pub continuous: Option<StateSpaceMatrices>,
    /// Free-form design metadata, kept as JSON text.
    pub design_json: String,
}

impl FileHeader {
    /// The spectral radius of the discrete A when it is at or above 1 (worth a
    /// warning), else `None`.
    pub(crate) fn unstable_radius(&self) -> Option<f64> {
        if self.discrete.order() == 0 {
            return None;
        }
        Some(spectral_radius(&self.discrete.a)).filter(|rho| *rho >= 1.0)
    }
}

/// A validated header, with the root object for the fields of one kind.
#[derive(Debug, Clone)]
pub(crate) struct Envelope<'a> {
    pub root: &'a Map<String, Value>,
    pub header: FileHeader,
}

impl<'a> Envelope<'a> {
    /// Checks the header, the discrete system and the optional continuous one.
    pub(crate) fn read(value: &'a Value, spec: &EnvelopeSpec) -> Result<Self, FormatError> {
        let root = value
            .as_object()
            .ok_or_else(|| FormatError::invalid("(root)", describe(value), "a JSON object"))?;
        known_keys(root, "", spec.root_keys)?;
        let format = req(root, "format")?;
        if format.as_str() != Some(spec.tag) {
            let hint = (spec.format_hint)(format);
            return Err(FormatError::invalid(
                "format",
                format!("{}{hint}", describe(format)),
                format!("\"{}\"", spec.tag),
            ));
        }
        let version_value = req(root, "version")?;
        let version = version_value
            .as_u64()
            .filter(|v| spec.versions.contains(v))
            .ok_or_else(|| {
                FormatError::invalid(
                    "version",
                    describe(version_value),
                    format!("one of the supported versions {:?}", spec.versions),
                )
            })?;
        let name = text(root, "name", spec.default_name)?;
        let (dt, discretization) = if spec.dt_first {
            let dt = period(root)?;
            (dt, text(root, "discretization", "unknown")?)
        } else {
            let discretization = text(root, "discretization", "unknown")?;
            (period(root)?, discretization)
        };
        let discrete = state_space(root, "")?;
        let continuous = continuous(
            root,
            discrete.order(),
            discrete.inputs(),
            discrete.outputs(),
        )?;
        let design_json = root
            .get("design")
            .map(|v| v.to_string())
            .unwrap_or_else(|| String::from("{}"));
        let header = FileHeader {
            version,
            name,
            dt,
            discretization,
            discrete,
            continuous,
            design_json,
        };
        Ok(Envelope { root, header })
    }
}

/// The loaders every file kind has, for a type with a `from_value` validator:
/// from a path (regular files only, never more than [`MAX_FILE_BYTES`] + 1 bytes
/// read, whatever the metadata says: `/dev/zero`, a FIFO, a growing file), from
/// bytes (UTF-8 JSON) and from text.
macro_rules! loaders {
    ($file:ty, $kind:expr, $what:literal) => {
        impl $file {
            #[doc = concat!("Reads and validates a ", $what, " (regular files only, at most")]
            #[doc = "[`crate::file_envelope::MAX_FILE_BYTES`] read, whatever the metadata says)."]
            pub fn from_path(path: impl AsRef<std::path::Path>) -> Result<Self, FormatError> {
                Self::from_value(&crate::file_envelope::read_json_path(path.as_ref(), $kind)?)
            }

            #[doc = concat!("Parses and validates ", $what, " bytes (UTF-8 JSON).")]
            pub fn from_bytes(bytes: &[u8]) -> Result<Self, FormatError> {
                Self::from_value(&crate::file_envelope::parse_json_bytes(bytes, $kind)?)
            }

            #[doc = concat!("Parses and validates ", $what, " JSON text.")]
            #[allow(clippy::should_implement_trait)]
            pub fn from_str(text: &str) -> Result<Self, FormatError> {
                Self::from_bytes(text.as_bytes())
            }
        }

        impl std::ops::Deref for $file {
            type Target = crate::file_envelope::FileHeader;

            fn deref(&self) -> &Self::Target {
                &self.header
            }
        }
    };
}
pub(crate) use loaders;

/// An optional string field, `default` when absent.
fn text(root: &Map<String, Value>, key: &str, default: &str) -> Result<String, FormatError> {
    match root.get(key) {
        None => Ok(default.to_owned()),
        Some(v) => v
            .as_str()
            .map(str::to_owned)
            .ok_or_else(|| FormatError::invalid(key, describe(v), "a string")),
    }
}

/// The sample period `dt`: a finite number > 0.
fn period(root: &Map<String, Value>) -> Result<f64, FormatError> {
    let dt_value = req(root, "dt")?;
    dt_value
        .as_f64()
        .filter(|dt| dt.is_finite() && *dt > 0.0)
        .ok_or_else(|| FormatError::invalid("dt", describe(dt_value), "a finite number > 0 (s)"))
}

/// The optional `continuous` object: the continuous system a discrete one came from,
/// with the dimensions of the discrete one (order n, p inputs, m outputs).
pub(crate) fn continuous(
    root: &Map<String, Value>,
    n: usize,
    p: usize,
    m: usize,
) -> Result<Option<StateSpaceMatrices>, FormatError> {
    match root.get("continuous") {
        None | Some(Value::Null) => Ok(None),
        Some(Value::Object(obj)) => {
            known_keys(obj, "continuous.", SYSTEM_KEYS)?;
            let ss = state_space(obj, "continuous.")?;
            if (ss.order(), ss.inputs(), ss.outputs()) != (n, p, m) {
                return Err(FormatError::invalid(
                    "continuous",
                    format!(
                        "a system of order {}, {} inputs, {} outputs",
                        ss.order(),
                        ss.inputs(),
                        ss.outputs()
                    ),
                    format!("the same dimensions as the discrete one (order {n}, {p} inputs, {m} outputs)"),
                ));
            }
            Ok(Some(ss))
        }
        Some(other) => Err(FormatError::invalid(
            "continuous",
            describe(other),
            "an object with A, B, C, D",
        )),
    }
}

/// Reads a user-named file (capped, regular files only) and parses it as strict JSON.
pub(crate) fn read_json_path(path: &Path, file: FileKind) -> Result<Value, FormatError> {
    let bytes = read_capped(path, MAX_FILE_BYTES).map_err(|e| match e {
        ReadError::Io { path, source } => FormatError::Io { file, path, source },
        ReadError::NotRegular { path, kind } => FormatError::NotRegular { file, path, kind },
        ReadError::TooLarge { path, cap } => FormatError::FileTooLarge {
            file,
            path,
            max: cap,
        },
    })?;
    parse_json_bytes(&bytes, file)
}

/// Parses bytes as strict JSON (no duplicate keys, at most [`MAX_JSON_VALUES`] values).
pub(crate) fn parse_json_bytes(bytes: &[u8], file: FileKind) -> Result<Value, FormatError> {
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(FormatError::TooLarge {
            file,
            size: bytes.len() as u64,
            max: MAX_FILE_BYTES,
        });
    }
    strict_json::parse(bytes, MAX_JSON_VALUES).map_err(|e| match e {
        StrictJsonError::Syntax(e) => json_error(bytes, &e, file),
        StrictJsonError::DuplicateKey {
            key,
            at,
            line,
            column,
        } => FormatError::DuplicateKey {
            file,
            key,
            at,
            line,
            column,
        },
        StrictJsonError::TooManyValues { max, line, column } => FormatError::TooManyValues {
            file,
            max,
            line,
            column,
        },
    })
}

/// Refuses a key not in `allowed`, naming it (the first in key order).
pub(crate) fn known_keys(
    obj: &Map<String, Value>,
    prefix: &str,
    allowed: &[&str],
) -> Result<(), FormatError> {
    match obj.keys().find(|k| !allowed.contains(&k.as_str())) {
        None => Ok(()),
        Some(k) => Err(FormatError::invalid(
            format!("{prefix}{k}"),
            "an unknown key",
            format!("one of {}", allowed.join(", ")),
        )),
    }
}

pub(crate) fn req<'a>(obj: &'a Map<String, Value>, key: &str) -> Result<&'a Value, FormatError> {
    obj.get(key)
        .ok_or_else(|| FormatError::invalid(key, "missing", "present"))
}

/// A short description of a JSON value for error messages (truncated).
pub(crate) fn describe(v: &Value) -> String {
    let kind = match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "the number",
        Value::String(_) => "the string",
        Value::Array(a) => return format!("an array of length {}", a.len()),
        Value::Object(_) => "an object",
    };
    match v {
        Value::Number(_) | Value::String(_) | Value::Bool(_) => {
            let mut s = v.to_string();
            if s.len() > 40 {
                s.truncate(40);
                s.push('…');
            }
            format!("{kind} {s}")
        }
        _ => kind.to_owned(),
    }
}

pub(crate) fn state_space(
    obj: &Map<String, Value>,
    prefix: &str,
) -> Result<StateSpaceMatrices, FormatError> {
    let a = matrix(obj, prefix, "A", None, None)?;
    let n = a.rows;
    if a.cols != n {
        return Err(FormatError::invalid(
            format!("{prefix}A"),
            format!("{} × {}", a.rows, a.cols),
            "a square matrix",
        ));
    }
    let b = matrix(obj, prefix, "B", Some(n), None)?;
    let c = matrix(obj, prefix, "C", None, Some(n))?;
    let d = matrix(obj, prefix, "D", Some(c.rows), Some(b.cols))?;
    let (p, m) = (b.cols, c.rows);
    if p == 0 || m == 0 {
        return Err(FormatError::invalid(
            format!("{prefix}D"),
            format!("{m} × {p}"),
            "at least one input and one output",
        ));
    }
    Ok(StateSpaceMatrices { a, b, c, d })
}

/// Reads matrix `key`; `rows`/`cols` when given are the required dimensions.
///
/// An order-0 controller (pure gain) has `A = []`, `B = []` (0 rows) and
/// `C = [[], ...]` (m rows of length 0); `B`'s column count then comes from `D`.
fn matrix(
    obj: &Map<String, Value>,
    prefix: &str,
    key: &str,
    rows: Option<usize>,
    cols: Option<usize>,
) -> Result<Matrix, FormatError> {
    let field = format!("{prefix}{key}");
    let value = obj
        .get(key)
        .ok_or_else(|| FormatError::invalid(&field, "missing", "a matrix (list of rows)"))?;
    let list = value
        .as_array()
        .ok_or_else(|| FormatError::invalid(&field, describe(value), "a matrix (list of rows)"))?;
    let cap = if key == "A" || key == "B" {
        MAX_ORDER
    } else {
        MAX_CHANNELS
    };
    if list.len() > cap {
        return Err(FormatError::invalid(
            &field,
            format!("a matrix with {} rows", list.len()),
            format!("at most {cap} rows"),
        ));
    }
    if let Some(r) = rows {
        if list.len() != r {
            return Err(FormatError::invalid(
                &field,
                format!("a matrix with {} rows", list.len()),
                format!("{r} rows to match the other matrices"),
            ));
        }
    }
    // Column count: from the first row, or the requirement; an empty B takes D's.
    let ncols = match list.first() {
        Some(row) => row.as_array().map(Vec::len).ok_or_else(|| {
            FormatError::invalid(
                format!("{field}[0]"),
                describe(row),
                "a row (list of numbers)",
            )
        })?,
        None => cols.unwrap_or_else(|| {
            if key == "B" {
                obj.get("D")
                    .and_then(Value::as_array)
                    .and_then(|d| d.first())
                    .and_then(Value::as_array)
                    .map_or(0, Vec::len)
            } else {
                0
            }
        }),
    };
    let col_cap = if key == "A" || key == "C" {
        MAX_ORDER
    } else {
        MAX_CHANNELS
    };
    if ncols > col_cap {
        return Err(FormatError::invalid(
            &field,
            format!("a matrix with {ncols} columns"),
            format!("at most {col_cap} columns"),
        ));
    }
    if let Some(c) = cols {
        if ncols != c {
            return Err(FormatError::invalid(
                &field,
                format!("a matrix with {ncols} columns"),
                format!("{c} columns to match the other matrices"),
            ));
        }
    }
    let mut data = Vec::with_capacity(list.len() * ncols);
    for (i, row) in list.iter().enumerate() {
        let row = row.as_array().ok_or_else(|| {
            FormatError::invalid(
                format!("{field}[{i}]"),
                describe(row),
                "a row (list of numbers)",
            )
        })?;
        if row.len() != ncols {
            return Err(FormatError::invalid(
                format!("{field}[{i}]"),
                format!("a row of length {}", row.len()),
                format!("{ncols} entries like row 0 (ragged rows)"),
            ));
        }
        for (j, x) in row.iter().enumerate() {
            let v = x.as_f64().filter(|v| v.is_finite()).ok_or_else(|| {
                FormatError::invalid(format!("{field}[{i}][{j}]"), describe(x), "a finite number")
            })?;
            data.push(v);
        }
    }
    Ok(Matrix {
        rows: list.len(),
        cols: ncols,
        data,
    })
}

/// The channel list `key` (`count` objects); absent: `default_name` + index, no unit.
/// `limits`: the objects may carry `min`/`max` (a controller's outputs).
pub(crate) fn channels(
    root: &Map<String, Value>,
    key: &str,
    count: usize,
    default_name: &str,
    limits: bool,
) -> Result<Vec<Channel>, FormatError> {
    let Some(value) = root.get(key) else {
        return Ok((0..count)
            .map(|i| Channel {
                name: format!("{default_name}{i}"),
                unit: String::new(),
                min: None,
                max: None,
            })
            .collect());
    };
    let list = value
        .as_array()
        .ok_or_else(|| FormatError::invalid(key, describe(value), "a list of channel objects"))?;
    if list.len() != count {
        return Err(FormatError::invalid(
            key,
            format!("a list of {} channels", list.len()),
            format!("{count} channels to match the matrices"),
        ));
    }
    let mut out = Vec::with_capacity(count);
    for (i, ch) in list.iter().enumerate() {
        let field = format!("{key}[{i}]");
        let obj = ch.as_object().ok_or_else(|| {
            FormatError::invalid(&field, describe(ch), "an object with name and unit")
        })?;
        known_keys(
            obj,
            &format!("{field}."),
            if limits { OUTPUT_KEYS } else { INPUT_KEYS },
        )?;
        let text = |k: &str| -> Result<String, FormatError> {
            match obj.get(k) {
                None => Ok(String::new()),
                Some(Value::String(s)) => Ok(s.clone()),
                Some(v) => Err(FormatError::invalid(
                    format!("{field}.{k}"),
                    describe(v),
                    "a string",
                )),
            }
        };
        let limit = |k: &str| -> Result<Option<f64>, FormatError> {
            match obj.get(k) {
                None | Some(Value::Null) => Ok(None),
                Some(v) => v
                    .as_f64()
                    .filter(|x| x.is_finite())
                    .map(Some)
                    .ok_or_else(|| {
                        FormatError::invalid(format!("{field}.{k}"), describe(v), "a finite number")
                    }),
            }
        };
        let (min, max) = if limits {
            (limit("min")?, limit("max")?)
        } else {
            (None, None)
        };
        if let (Some(lo), Some(hi)) = (min, max) {
            if lo > hi {
                return Err(FormatError::invalid(
                    format!("{field}.min"),
                    format!("{lo} (with max {hi})"),
                    "min <= max",
                ));
            }
        }
        out.push(Channel {
            name: text("name")?,
            unit: text("unit")?,
            min,
            max,
        });
    }
    Ok(out)
}

/// Spectral radius of A from its eigenvalues (nalgebra's real Schur form).
/// Used only for a warning; a Schur iteration that does not converge reports
/// infinity, which warns.
pub(crate) fn spectral_radius(a: &Matrix) -> f64 {
    let m = nalgebra::DMatrix::from_row_slice(a.rows, a.cols, &a.data);
    match m.try_schur(1e-14, 10_000) {
        Some(schur) => schur
            .complex_eigenvalues()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max),
        None => f64::INFINITY,
    }
}

/// Turns a serde_json error into [`FormatError::Json`], naming the last key
/// before the error position when there is one, so a `NaN` or `1e999` entry
/// is reported with its field.
fn json_error(bytes: &[u8], e: &serde_json::Error, file: FileKind) -> FormatError {
    let (line, column) = (e.line(), e.column());
    let mut near = String::new();
    if line > 0 {
        // Work on bytes: serde_json's column counts bytes, and a byte offset
        // may fall inside a multi-byte character of arbitrary input.
        let offset: usize = bytes
            .split_inclusive(|b| *b == b'\n')
            .take(line - 1)
            .map(<[u8]>::len)
            .sum::<usize>()
            + column.saturating_sub(1);
        let head = String::from_utf8_lossy(&bytes[..offset.min(bytes.len())]);
        if let Some(key) = last_key(&head) {
            let _ = write!(near, " (in field `{key}`)");
        }
    }
    let mut message = e.to_string();
    if let Some(pos) = message.find(" at line") {
        message.truncate(pos);
    }
    FormatError::Json {
        file,
        line,
        column,
        near,
        message,
    }
}

/// The last `"key":` in `text`, if any.
fn last_key(text: &str) -> Option<&str> {
    let colon = text.rfind(':')?;
    let before = text[..colon].trim_end();
    let before = before.strip_suffix('"')?;
    let start = before.rfind('"')?;
    Some(&before[start + 1..])
}
