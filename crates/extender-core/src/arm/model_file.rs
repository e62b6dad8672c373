//! The arm model file `extender design-arm` writes (`arm_model.json`, format
//! `extender-arm` 1): the URDF text, the world's gravity and the start pose, read with
//! the strict JSON reader (no duplicate keys) under a size cap, and the design's
//! gain-scheduled family (`schedule`: one controller per pose) if it has one. The
//! runtime's `--plant arm:FILE` loads it.

use super::error::{element, ArmError};
use super::model::ArmModel;
use super::urdf;
use crate::bounded_read::read_capped;
use crate::strict_json::{self, StrictJsonError};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// The format tag and the version read.
pub const FORMAT: &str = "extender-arm";
/// The version read.
pub const VERSION: u64 = 1;
const CAP: u64 = 8 << 20;
const MAX_VALUES: usize = 10_000;

/// An arm model file: the model (gravity set) and the start pose, rad.
#[derive(Debug, Clone)]
pub struct ArmModelFile {
    /// The model, its gravity from the file.
    pub model: ArmModel,
    /// The start pose, rad (one per joint).
    pub q0: Vec<f64>,
    /// The person's impedance the design used (`human`: mass, damping, stiffness in
    /// x, z, θ: kg, kg, kg m²; N s/m, N s/m, N m s/rad; N/m, N/m, N m/rad), if the file
    /// has it (files written before it was added do not).
    pub human: Option<HumanTable>,
    /// The design's gain-scheduled family, if the file has one.
    pub schedule: Option<Schedule>,
}

/// The model file's `schedule`: `{"rule": "nearest", "poses": [[q0, ..], ..] (rad),
/// "controllers": ["controller_pose0.json", ..]}`, one controller per pose.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    /// The design poses, rad (one angle per joint each).
    pub poses: Vec<Vec<f64>>,
    /// The controller files, one per pose: as written in the file by [`parse`],
    /// joined to the model file's directory by [`from_path`].
    pub controllers: Vec<PathBuf>,
}

fn schedule(file: &str, doc: &Value, n: usize) -> Result<Option<Schedule>, ArmError> {
    let Some(s) = doc.get("schedule") else {
        return Ok(None);
    };
    let bad = |key: &str, what: String| element(file, format!("\"schedule\".\"{key}\""), what);
    let rule = s.get("rule").and_then(Value::as_str);
    if rule != Some("nearest") {
        return Err(bad(
            "rule",
            format!("is {rule:?}; expected \"nearest\" (the pose nearest the measured q)"),
        ));
    }
    let poses = s.get("poses").and_then(Value::as_array).ok_or_else(|| {
        bad(
            "poses",
            "is missing or not an array; expected an array of poses".into(),
        )
    })?;
    let poses = poses
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let v: Option<Vec<f64>> = p.as_array().and_then(|a| a.iter().map(Value::as_f64).collect());
            match v {
                Some(v) if v.len() == n && v.iter().all(|x| x.is_finite()) => Ok(v),
                _ => Err(bad(
                    "poses",
                    format!("[{i}] is {p}; expected {n} finite joint angles, rad (one per joint of the model)"),
                )),
            }
        })
        .collect::<Result<Vec<_>, _>>()?;
    let controllers = s
        .get("controllers")
        .and_then(Value::as_array)
        .and_then(|a| {
            a.iter()
                .map(|c| c.as_str().map(PathBuf::from))
                .collect::<Option<Vec<_>>>()
        })
        .ok_or_else(|| {
            bad(
                "controllers",
                "is missing or not an array of strings; expected one controller file per pose"
                    .into(),
            )
        })?;
    if poses.is_empty() || poses.len() != controllers.len() {
        return Err(bad(
            "controllers",
            format!(
                "has {} files for {} poses; expected one controller file per pose (and at least one)",
                controllers.len(),
                poses.len()
            ),
        ));
    }
    Ok(Some(Schedule { poses, controllers }))
}

/// The model file's `human`: the design's diagonal impedance at the handle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HumanTable {
    /// kg, kg, kg m².
    pub mass: [f64; 3],
    /// N s/m, N s/m, N m s/rad.
    pub damping: [f64; 3],
    /// N/m, N/m, N m/rad.
    pub stiffness: [f64; 3],
}

fn human(file: &str, doc: &Value) -> Result<Option<HumanTable>, ArmError> {
    let Some(h) = doc.get("human") else {
        return Ok(None);
    };
    let three = |key: &str, strict: bool| -> Result<[f64; 3], ArmError> {
        let v = floats(file, h, key, Some(3)).map_err(|_| {
            element(
                file,
                format!("\"human\".\"{key}\""),
                "is missing or not 3 finite numbers; expected 3 (x, z, θ)",
            )
        })?;
        if v.iter().any(|x| *x < 0.0 || (strict && *x == 0.0)) {
            return Err(element(
                file,
                format!("\"human\".\"{key}\""),
                format!(
                    "is {v:?}; expected values {}",
                    if strict { "> 0" } else { ">= 0" }
                ),
            ));
        }
        Ok([v[0], v[1], v[2]])
    };
    Ok(Some(HumanTable {
        mass: three("mass", true)?,
        damping: three("damping", false)?,
        stiffness: three("stiffness", false)?,
    }))
}

fn floats(file: &str, doc: &Value, key: &str, n: Option<usize>) -> Result<Vec<f64>, ArmError> {
    let bad = |what: String| element(file, format!("\"{key}\""), what);
    let arr = doc
        .get(key)
        .and_then(Value::as_array)
        .ok_or_else(|| bad("is missing or not an array; expected an array of numbers".into()))?;
    let v: Option<Vec<f64>> = arr.iter().map(Value::as_f64).collect();
    let v = v.filter(|v| v.iter().all(|x| x.is_finite()));
    let v = v.ok_or_else(|| bad("holds a non-number; expected finite numbers".into()))?;
    match n {
        Some(n) if v.len() != n => Err(bad(format!("has {} values; expected {n}", v.len()))),
        _ => Ok(v),
    }
}

/// Parses model-file text; `file` names it in errors.
pub fn parse(text: &[u8], file: &str) -> Result<ArmModelFile, ArmError> {
    let doc = strict_json::parse(text, MAX_VALUES).map_err(|e| ArmError::Xml {
        file: file.to_owned(),
        message: match e {
            StrictJsonError::Syntax(s) => format!("not JSON: {s}"),
            StrictJsonError::DuplicateKey { key, at, line, column } => {
                format!("key `{key}` repeats in {at} (line {line}, column {column}); expected unique keys")
            }
            StrictJsonError::TooManyValues { max, .. } => {
                format!("more than {max} values; expected an arm model file")
            }
        },
    })?;
    let tag = doc.get("format").and_then(Value::as_str);
    let version = doc.get("version").and_then(Value::as_u64);
    if tag != Some(FORMAT) || version != Some(VERSION) {
        return Err(element(
            file,
            "\"format\", \"version\"",
            format!("are {tag:?}, {version:?}; expected \"{FORMAT}\", {VERSION}"),
        ));
    }
    let text = doc.get("urdf").and_then(Value::as_str).ok_or_else(|| {
        element(
            file,
            "\"urdf\"",
            "is missing or not a string; expected the URDF text",
        )
    })?;
    let mut model = ArmModel::new(urdf::parse(text, &format!("{file}: \"urdf\""))?);
    let g = floats(file, &doc, "gravity", Some(3))?;
    model.set_gravity([g[0], g[1], g[2]])?;
    let q0 = floats(file, &doc, "q0", Some(model.dof()))?;
    let human = human(file, &doc)?;
    let schedule = schedule(file, &doc, model.dof())?;
    Ok(ArmModelFile {
        model,
        q0,
        human,
        schedule,
    })
}

/// Reads a model file (at most 8 MiB); the schedule's controller files, relative to
/// the model file, are joined to its directory (not read here: the runtime loads them).
pub fn from_path(path: &Path) -> Result<ArmModelFile, ArmError> {
    let bytes = read_capped(path, CAP)?;
    let mut f = parse(&bytes, &path.display().to_string())?;
    if let Some(s) = f.schedule.as_mut() {
        let dir = path.parent().unwrap_or(Path::new(""));
        for c in &mut s.controllers {
            *c = dir.join(&*c);
        }
    }
    Ok(f)
}
