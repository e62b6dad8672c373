//! The controller file, format 1 (`docs/controller-format.md`).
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
//! The loader, the caps and the types are shared with the plant file and live in
//! [`crate::file_envelope`]; this module re-exports them.

use crate::file_envelope::{channels, loaders, Envelope, EnvelopeSpec};
use serde_json::Value;

pub use crate::file_envelope::{
    Channel, FileHeader, FileKind, FormatError, Matrix, StateSpaceMatrices, MAX_CHANNELS,
    MAX_FILE_BYTES, MAX_JSON_VALUES, MAX_ORDER,
};

/// The `format` tag every controller file carries.
pub const FORMAT_TAG: &str = "extender.controller";
/// The file versions this loader understands.
pub const SUPPORTED_VERSIONS: &[u64] = &[1];
/// Keys of the top-level object.
pub const ROOT_KEYS: &[&str] = &[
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
    "continuous",
    "design",
];

/// The controller file's header: checked `dt` before `discretization`.
const CONTROLLER_ENVELOPE: EnvelopeSpec = EnvelopeSpec {
    tag: FORMAT_TAG,
    versions: SUPPORTED_VERSIONS,
    root_keys: ROOT_KEYS,
    default_name: "controller",
    format_hint: |_| "",
    dt_first: true,
};

/// A validated controller file; its shared fields are in [`FileHeader`] (it
/// derefs to it: `file.name`, `file.dt`, `file.discrete`, ...).
#[derive(Debug, Clone)]
pub struct ControllerFile {
    /// Version, name, period, matrices and metadata.
    pub header: FileHeader,
    /// Input (measurement) channels, p of them.
    pub inputs: Vec<Channel>,
    /// Output (command) channels, m of them, with optional saturation limits.
    pub outputs: Vec<Channel>,
    /// Non-fatal findings (e.g. spectral radius of A at or above 1).
    pub warnings: Vec<String>,
}

loaders!(ControllerFile, FileKind::Controller, "controller file");

impl ControllerFile {
    /// Validates an already parsed JSON tree.
    pub fn from_value(value: &Value) -> Result<Self, FormatError> {
        let Envelope { root, header } = Envelope::read(value, &CONTROLLER_ENVELOPE)?;
        let (p, m) = (header.discrete.inputs(), header.discrete.outputs());
        let inputs = channels(root, "inputs", p, "y", false)?;
        let outputs = channels(root, "outputs", m, "u", true)?;
        let mut warnings = Vec::new();
        if let Some(rho) = header.unstable_radius() {
            // an integrator sits at z = 1 exactly; anything beyond is an unstable pole
            let what = if rho <= 1.0 + 1e-9 {
                "a pole on the unit circle (an integrator?)"
            } else {
                "an unstable pole (allowed: μ controllers often are)"
            };
            warnings.push(format!(
                "A has spectral radius {rho:.9} >= 1: the controller has {what}; \
                 only the closed loop must be stable (check it with `extender analyze`)"
            ));
        }
        Ok(ControllerFile {
            header,
            inputs,
            outputs,
            warnings,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::file_envelope::*;
    use crate::testing::field_of;

    const GOOD: &str = r#"{"format":"extender.controller","version":1,"dt":0.001,
        "A":[[0.5,0.1],[0.0,0.2]],"B":[[1.0],[0.0]],"C":[[1.0,2.0]],"D":[[0.0]],
        "outputs":[{"name":"v","unit":"V","min":-10,"max":10}]}"#;

    #[test]
    fn good_file_loads() {
        let f = ControllerFile::from_str(GOOD).unwrap();
        assert_eq!(f.discrete.order(), 2);
        assert_eq!(f.outputs[0].max, Some(10.0));
        assert!(f.warnings.is_empty());
    }

    #[test]
    fn rejections_name_the_field() {
        let cases = [
            (GOOD.replace("extender.controller", "other"), "format"),
            (GOOD.replace("\"version\":1", "\"version\":7"), "version"),
            (GOOD.replace("0.001", "-1"), "dt"),
            (
                GOOD.replace("[[0.5,0.1],[0.0,0.2]]", "[[0.5,0.1],[0.0]]"),
                "A[1]",
            ),
            (GOOD.replace("[[1.0],[0.0]]", "[[1.0]]"), "B"),
            (GOOD.replace("[[1.0,2.0]]", "[[1.0]]"), "C"),
            (GOOD.replace("\"D\":[[0.0]]", "\"D\":[[0.0, 1.0]]"), "D"),
            (GOOD.replace("0.5,0.1", "\"x\",0.1"), "A[0][0]"),
            (GOOD.replace("\"min\":-10", "\"min\":11"), "outputs[0].min"),
            (GOOD.replace("0.5,0.1", "NaN,0.1"), " (in field `A`)"),
            (GOOD.replace("0.5,0.1", "1e999,0.1"), " (in field `A`)"),
        ];
        for (text, field) in cases {
            let err = ControllerFile::from_str(&text).unwrap_err();
            let msg = err.to_string();
            assert_eq!(field_of(err), field, "{msg}");
        }
    }

    #[test]
    fn absurd_order_is_rejected_before_allocation() {
        let rows = vec!["[]"; MAX_ORDER + 1].join(",");
        let text = GOOD.replace("[[0.5,0.1],[0.0,0.2]]", &format!("[{rows}]"));
        let err = ControllerFile::from_str(&text).unwrap_err();
        assert!(err.to_string().contains("at most 512 rows"), "{err}");
    }

    #[test]
    fn duplicate_keys_are_refused_by_name() {
        for (text, key, at) in [
            (
                GOOD.replace("\"dt\":0.001,", "\"dt\":0.001,\"dt\":0.002,"),
                "dt",
                "(root)",
            ),
            (
                GOOD.replace("\"min\":-10", "\"min\":-10,\"min\":-1"),
                "min",
                "outputs[0]",
            ),
            (
                GOOD.replace("\"format\"", "\"design\":{\"a\":1,\"a\":2},\"format\""),
                "a",
                "design",
            ),
        ] {
            match ControllerFile::from_str(&text).unwrap_err() {
                FormatError::DuplicateKey { key: k, at: a, .. } => {
                    assert_eq!((k.as_str(), a.as_str()), (key, at));
                }
                e => panic!("{e}"),
            }
        }
    }

    #[test]
    fn unknown_keys_are_refused_by_name() {
        for (text, field) in [
            (
                GOOD.replace("\"dt\"", "\"contnuous\":{},\"dt\""),
                "contnuous",
            ),
            (
                GOOD.replace(
                    "\"dt\"",
                    "\"continuous\":{\"A\":[],\"B\":[],\"C\":[],\"D\":[],\"E\":[]},\"dt\"",
                ),
                "continuous.E",
            ),
            (
                GOOD.replace("\"unit\":\"V\"", "\"unit\":\"V\",\"limit\":3"),
                "outputs[0].limit",
            ),
        ] {
            let e = ControllerFile::from_str(&text).unwrap_err();
            assert!(e.to_string().contains("an unknown key"), "{e}");
            assert_eq!(field_of(e), field);
        }
        // `design` is free-form.
        let text = GOOD.replace("\"dt\"", "\"design\":{\"anything\":[1,{}]},\"dt\"");
        assert!(ControllerFile::from_str(&text).is_ok());
    }

    /// One 1.4 MB row of zeros (the 63 MiB case, scaled down): refused once the
    /// value cap passes, without building the row.
    #[test]
    fn a_huge_row_stops_at_the_value_cap() {
        let row = vec!["0"; MAX_JSON_VALUES + 1].join(",");
        let text = GOOD.replace("[[1.0,2.0]]", &format!("[[{row}]]"));
        let e = ControllerFile::from_str(&text).unwrap_err();
        assert!(matches!(e, FormatError::TooManyValues { .. }), "{e}");
    }

    #[test]
    fn non_regular_paths_are_refused_at_once() {
        let e = ControllerFile::from_path("/dev/zero").unwrap_err();
        assert!(matches!(e, FormatError::NotRegular { .. }), "{e}");
        let e = ControllerFile::from_path("/").unwrap_err();
        assert_eq!(
            e.to_string(),
            "controller file `/` is a directory; expected a regular file"
        );
        let e = ControllerFile::from_path("/nonexistent/k.json").unwrap_err();
        assert!(
            e.to_string().starts_with("cannot read controller file"),
            "{e}"
        );
    }

    #[test]
    fn unstable_a_warns() {
        let text = GOOD.replace("[[0.5,0.1],[0.0,0.2]]", "[[1.0,0.0],[0.0,0.2]]");
        let f = ControllerFile::from_str(&text).unwrap();
        assert_eq!(f.warnings.len(), 1);
    }
}
