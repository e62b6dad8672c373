//! The controller-file loader never panics: random bytes, random JSON, and
//! random mutations of a good file either load or return a `FormatError`.
//!
//! The text mutators work on the serialized good file, as a clumsy editor or a
//! bit rot would: byte flips, truncation, a duplicated `"key": value`, huge and
//! non-finite number text spliced over a number. Every outcome must be a
//! controller that steps to finite outputs, or an error whose message names
//! what was wrong. Case counts keep the whole file to a few seconds.

use extender_core::format::{ControllerFile, FormatError};
use extender_core::lti_plant::{LtiPlant, PlantFile};
use extender_core::Controller;
use proptest::prelude::*;
use serde_json::{json, Value};

fn good() -> Value {
    json!({"format": "extender.controller", "version": 1, "dt": 0.001,
           "A": [[0.5, 0.1], [0.0, 0.2]], "B": [[1.0], [0.0]], "C": [[1.0, 2.0]], "D": [[0.0]],
           "outputs": [{"name": "v", "unit": "V", "min": -10.0, "max": 10.0}]})
}

fn arb_json() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        any::<f64>()
            .prop_filter("finite", |x| x.is_finite())
            .prop_map(|x| json!(x)),
        any::<i64>().prop_map(|x| json!(x)),
        "[a-z]{0,4}".prop_map(Value::String),
    ];
    leaf.prop_recursive(3, 24, 4, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..4).prop_map(Value::Array),
            prop::collection::btree_map("[A-Da-z]{1,3}", inner, 0..4)
                .prop_map(|m| Value::Object(m.into_iter().collect())),
        ]
    })
}

/// A good file, pretty-printed so that mutations hit keys, numbers and layout.
fn good_text() -> String {
    let mut doc = good();
    doc["inputs"] = json!([{"name": "force_error", "unit": "N"}]);
    doc["continuous"] = json!({"A": [[-1.0, 0.0], [0.0, -2.0]], "B": [[1.0], [0.5]],
                               "C": [[1.0, 1.0]], "D": [[0.0]]});
    doc["design"] = json!({"mu": [0.9, 1.1], "note": "x"});
    serde_json::to_string_pretty(&doc).unwrap()
}

/// Three steps of a loaded system with every input at 1, each `Ok` and finite.
fn three_finite_steps<S, E>(
    mut sys: S,
    inputs: fn(&S) -> usize,
    step: for<'a> fn(&'a mut S, &[f64]) -> Result<&'a [f64], E>,
) -> Result<(), TestCaseError> {
    let x = vec![1.0; inputs(&sys)];
    for _ in 0..3 {
        let out = step(&mut sys, &x).map(<[f64]>::to_vec);
        prop_assert!(out.is_ok_and(|v| v.iter().all(|x| x.is_finite())));
    }
    Ok(())
}

/// A loaded file must step finitely (`steps`); a refusal must say what was
/// expected and (`named`) point at what was wrong, unless it is a JSON syntax error.
fn check_loaded<T>(
    res: Result<T, FormatError>,
    steps: impl FnOnce(T) -> Result<(), TestCaseError>,
    named: impl FnOnce(&FormatError, &str) -> bool,
) -> Result<(), TestCaseError> {
    match res {
        Ok(file) => steps(file),
        Err(e) => {
            let msg = e.to_string();
            prop_assert!(
                named(&e, &msg) && msg.contains("expected")
                    || matches!(e, FormatError::Json { .. }),
                "{}",
                msg
            );
            Ok(())
        }
    }
}

/// Loading must give a controller that steps finitely, or an error that says
/// what was wrong (a field, a key, a position or a size).
fn check_outcome(res: Result<ControllerFile, FormatError>) -> Result<(), TestCaseError> {
    check_loaded(
        res,
        |file| {
            three_finite_steps(
                Controller::from_file(&file),
                Controller::inputs,
                Controller::step,
            )
        },
        |e, msg| match e {
            FormatError::Invalid { field, .. } => !field.is_empty(),
            FormatError::DuplicateKey { key, .. } => msg.contains(key.as_str()),
            FormatError::Json { line, .. } => *line > 0 || msg.contains("EOF"),
            _ => true,
        },
    )
}

/// Number text that JSON (or our caps) must refuse or survive: huge, tiny,
/// non-finite spellings, overlong digit strings.
fn arb_number_text() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("NaN".to_string()),
        Just("Infinity".to_string()),
        Just("-inf".to_string()),
        Just("1e999".to_string()),
        Just("-1e308".to_string()),
        Just("1e-400".to_string()),
        Just("18446744073709551616".to_string()),
        Just("-9223372036854775809".to_string()),
        Just("0x10".to_string()),
        Just("1.".to_string()),
        "[0-9]{300,400}",
        any::<f64>().prop_map(|x| format!("{x:e}")),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    #[test]
    fn byte_flips_of_a_good_file(flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6)) {
        let mut bytes = good_text().into_bytes();
        for (at, x) in flips {
            let i = at.index(bytes.len());
            bytes[i] ^= x.max(1);
        }
        check_outcome(ControllerFile::from_bytes(&bytes))?;
    }

    #[test]
    fn truncations_and_extensions(cut in any::<prop::sample::Index>(), tail in "[\\]\\[{},:\"0-9a-z ]{0,8}") {
        let text = good_text();
        let cut = cut.index(text.len() + 1);
        let mutated = format!("{}{tail}", &text.as_bytes()[..cut].iter().map(|b| *b as char).collect::<String>());
        check_outcome(ControllerFile::from_bytes(mutated.as_bytes()))?;
    }

    #[test]
    fn duplicated_keys_are_refused(pick in any::<prop::sample::Index>()) {
        // Duplicate one `"key": value` line (pretty-printed: scalar entries sit on one line).
        let text = good_text();
        let lines: Vec<&str> = text.lines().collect();
        let scalar: Vec<usize> = (0..lines.len())
            .filter(|&i| {
                let l = lines[i].trim();
                l.starts_with('"') && l.contains("\": ") && !l.ends_with('[') && !l.ends_with('{')
            })
            .collect();
        let i = scalar[pick.index(scalar.len())];
        let line = lines[i].trim().trim_end_matches(',');
        let mut out = lines.clone();
        let dup = format!("{line},");
        out.insert(i, &dup);
        let key = line.split('"').nth(1).unwrap().to_string();
        match ControllerFile::from_str(&out.join("\n")) {
            Err(FormatError::DuplicateKey { key: k, .. }) => prop_assert_eq!(k, key),
            other => prop_assert!(false, "{:?}", other.map(|_| ())),
        }
    }

    #[test]
    fn number_text_spliced_over_a_number(which in any::<prop::sample::Index>(), num in arb_number_text()) {
        let text = good_text();
        // Byte offsets of the numbers in the text.
        let bytes = text.as_bytes();
        let mut spans = Vec::new();
        let mut i = 0;
        while i < bytes.len() {
            if bytes[i].is_ascii_digit() || (bytes[i] == b'-' && i + 1 < bytes.len() && bytes[i + 1].is_ascii_digit()) {
                let start = i;
                while i < bytes.len() && (bytes[i].is_ascii_alphanumeric() || b".-+".contains(&bytes[i])) {
                    i += 1;
                }
                spans.push((start, i));
            } else {
                i += 1;
            }
        }
        let (a, b) = spans[which.index(spans.len())];
        let mutated = format!("{}{num}{}", &text[..a], &text[b..]);
        check_outcome(ControllerFile::from_str(&mutated))?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn random_bytes_do_not_panic(bytes in prop::collection::vec(any::<u8>(), 0..256)) {
        let _ = ControllerFile::from_bytes(&bytes);
    }

    #[test]
    fn random_json_does_not_panic(v in arb_json()) {
        let _ = ControllerFile::from_value(&v);
    }

    #[test]
    fn mutated_good_file_loads_or_errs(
        key in prop::sample::select(vec!["format", "version", "dt", "A", "B", "C", "D", "outputs", "inputs", "continuous"]),
        v in arb_json(),
    ) {
        let mut doc = good();
        doc[key] = v;
        check_outcome(ControllerFile::from_value(&doc))?;
    }

    #[test]
    fn truncations_of_a_good_file_do_not_panic(cut in 0usize..200) {
        let text = good().to_string();
        let _ = ControllerFile::from_str(&text[..cut.min(text.len())]);
    }
}

/// The plant file shares the loader: a good plant file, byte-flipped or with a key
/// replaced by random JSON, loads into a plant that steps to finite outputs (for
/// three steps) or is refused with an error that says what was expected.
fn good_plant() -> Value {
    json!({"format": "extender.plant", "version": 1, "dt": 0.001, "name": "p",
           "A": [[0.9, 0.1], [0.0, 0.5]], "B": [[0.1, 0.0], [0.0, 1.0]], "C": [[1.0, 0.0]],
           "D": [[0.0, 1.0]], "x0": [0.0, 0.1],
           "inputs": [{"name": "f", "unit": "N"}, {"name": "r", "unit": "m"}],
           "outputs": [{"name": "e", "unit": "m"}]})
}

fn check_plant(res: Result<PlantFile, FormatError>) -> Result<(), TestCaseError> {
    check_loaded(
        res,
        |file| three_finite_steps(LtiPlant::from_file(&file), LtiPlant::inputs, LtiPlant::step),
        |_, _| true,
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    #[test]
    fn plant_file_byte_flips(flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6)) {
        let mut bytes = serde_json::to_string_pretty(&good_plant()).unwrap().into_bytes();
        for (at, x) in flips {
            let i = at.index(bytes.len());
            bytes[i] ^= x.max(1);
        }
        check_plant(PlantFile::from_bytes(&bytes))?;
    }

    #[test]
    fn plant_file_keys_replaced_by_random_json(
        key in prop::sample::select(vec!["format", "version", "dt", "A", "B", "C", "D", "x0", "inputs", "outputs", "continuous"]),
        v in arb_json(),
    ) {
        let mut doc = good_plant();
        doc[key] = v;
        check_plant(PlantFile::from_value(&doc))?;
    }
}
