//! A strict, bounded JSON reader for user files.
//!
//! `serde_json::from_slice::<Value>` has two properties a loader of hostile
//! files cannot accept: a repeated key silently keeps the last value, and the
//! tree is built in full before any size check, so 63 MiB of `0,0,0,…` in one
//! matrix row becomes ~32 M `Value`s (about 1 GB) before the loader can say
//! "at most 512 columns". This builds the same `Value` tree through serde's
//! visitor API (serde_json does the tokenising), but
//! - refuses a key that repeats within one object, naming it and where it is;
//! - stops as soon as the document holds more than `max_values` values, so the
//!   memory is bounded by the cap and not by the file.
//!
//! Hand-written because serde_json has neither option (its `Value` visitor is
//! private); the code is only the visitor, the parsing is serde_json's.

use serde::de::{self, DeserializeSeed, MapAccess, SeqAccess, Visitor};
use serde_json::{Map, Number, Value};
use std::fmt;

/// Why a document was refused.
#[derive(Debug)]
pub enum StrictJsonError {
    /// Not JSON (serde_json's error, with its line and column).
    Syntax(serde_json::Error),
    /// A key repeats within one object.
    DuplicateKey {
        /// The key.
        key: String,
        /// Where the object is, e.g. `continuous` or `outputs[0]` (`(root)` at the top).
        at: String,
        /// 1-based line of the second occurrence.
        line: usize,
        /// 1-based column just after it.
        column: usize,
    },
    /// More values than the cap.
    TooManyValues {
        /// The cap.
        max: usize,
        /// 1-based line where the cap was passed.
        line: usize,
        /// 1-based column.
        column: usize,
    },
}

#[derive(Debug)]
enum Seg {
    Key(String),
    Index(usize),
}

#[derive(Debug)]
struct State {
    left: usize,
    max: usize,
    path: Vec<Seg>,
    duplicate: Option<(String, String)>,
    too_many: bool,
}

impl State {
    fn path_text(&self) -> String {
        let mut s = String::new();
        for seg in &self.path {
            match seg {
                Seg::Key(k) if s.is_empty() => s.push_str(k),
                Seg::Key(k) => {
                    s.push('.');
                    s.push_str(k);
                }
                Seg::Index(i) => s.push_str(&format!("[{i}]")),
            }
        }
        if s.is_empty() {
            s.push_str("(root)");
        }
        s
    }

    fn take_one<E: de::Error>(&mut self) -> Result<(), E> {
        if self.left == 0 {
            self.too_many = true;
            return Err(E::custom("too many values"));
        }
        self.left -= 1;
        Ok(())
    }
}

struct Node<'a>(&'a mut State);

impl<'de> DeserializeSeed<'de> for Node<'_> {
    type Value = Value;
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for Node<'_> {
    type Value = Value;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("any JSON value")
    }
    fn visit_bool<E: de::Error>(self, v: bool) -> Result<Value, E> {
        self.0.take_one()?;
        Ok(Value::Bool(v))
    }
    fn visit_i64<E: de::Error>(self, v: i64) -> Result<Value, E> {
        self.0.take_one()?;
        Ok(Value::Number(v.into()))
    }
    fn visit_u64<E: de::Error>(self, v: u64) -> Result<Value, E> {
        self.0.take_one()?;
        Ok(Value::Number(v.into()))
    }
    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Value, E> {
        self.0.take_one()?;
        // serde_json never yields a non-finite f64 (1e999 is a syntax error).
        Ok(Number::from_f64(v).map_or(Value::Null, Value::Number))
    }
    fn visit_str<E: de::Error>(self, v: &str) -> Result<Value, E> {
        self.0.take_one()?;
        Ok(Value::String(v.to_owned()))
    }
    fn visit_string<E: de::Error>(self, v: String) -> Result<Value, E> {
        self.0.take_one()?;
        Ok(Value::String(v))
    }
    fn visit_unit<E: de::Error>(self) -> Result<Value, E> {
        self.0.take_one()?;
        Ok(Value::Null)
    }
    fn visit_none<E: de::Error>(self) -> Result<Value, E> {
        self.visit_unit()
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
        self.0.take_one()?;
        let mut out = Vec::new();
        let depth = self.0.path.len();
        loop {
            self.0.path.push(Seg::Index(out.len()));
            let next = seq.next_element_seed(Node(&mut *self.0));
            // truncate, not pop: an error below may have left deeper segments.
            self.0.path.truncate(depth);
            match next? {
                Some(v) => out.push(v),
                None => break,
            }
        }
        Ok(Value::Array(out))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
        self.0.take_one()?;
        let mut out = Map::new();
        while let Some(key) = map.next_key::<String>()? {
            if out.contains_key(&key) {
                self.0.duplicate = Some((key, self.0.path_text()));
                return Err(de::Error::custom("duplicate key"));
            }
            let depth = self.0.path.len();
            self.0.path.push(Seg::Key(key.clone()));
            let v = map.next_value_seed(Node(&mut *self.0));
            self.0.path.truncate(depth);
            out.insert(key, v?);
        }
        Ok(Value::Object(out))
    }
}

/// Parses `bytes` as one JSON document of at most `max_values` values
/// (scalars, arrays and objects each count one), refusing duplicate keys.
pub fn parse(bytes: &[u8], max_values: usize) -> Result<Value, StrictJsonError> {
    let mut state = State {
        left: max_values,
        max: max_values,
        path: Vec::new(),
        duplicate: None,
        too_many: false,
    };
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let res = Node(&mut state)
        .deserialize(&mut de)
        .and_then(|v| de.end().map(|()| v));
    res.map_err(|e| {
        if let Some((key, at)) = state.duplicate.take() {
            StrictJsonError::DuplicateKey {
                key,
                at,
                line: e.line(),
                column: e.column(),
            }
        } else if state.too_many {
            StrictJsonError::TooManyValues {
                max: state.max,
                line: e.line(),
                column: e.column(),
            }
        } else {
            StrictJsonError::Syntax(e)
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_tree_as_serde_json() {
        let text = r#"{"a": [1, -2, 3.5, "x", null, true, {"b": []}], "c": {"d": 1e300}}"#;
        let want: Value = serde_json::from_str(text).unwrap();
        assert_eq!(parse(text.as_bytes(), 100).unwrap(), want);
    }

    #[test]
    fn duplicate_keys_are_named_with_their_place() {
        let e = parse(br#"{"x": 1, "o": [{"k": 1, "k": 2}]}"#, 100).unwrap_err();
        match e {
            StrictJsonError::DuplicateKey { key, at, .. } => {
                assert_eq!((key.as_str(), at.as_str()), ("k", "o[0]"));
            }
            e => panic!("{e:?}"),
        }
        let e = parse(br#"{"A": 1, "A": 1}"#, 100).unwrap_err();
        assert!(matches!(e, StrictJsonError::DuplicateKey { ref at, .. } if at == "(root)"));
    }

    #[test]
    fn the_cap_stops_early() {
        // 1 array + 3 numbers = 4 values.
        assert!(parse(b"[1, 2, 3]", 4).is_ok());
        let e = parse(b"[1, 2, 3]", 3).unwrap_err();
        assert!(
            matches!(e, StrictJsonError::TooManyValues { max: 3, .. }),
            "{e:?}"
        );
        // Trailing text and syntax errors are serde_json's.
        assert!(matches!(
            parse(b"[1] x", 10).unwrap_err(),
            StrictJsonError::Syntax(_)
        ));
        assert!(matches!(
            parse(b"[NaN]", 10).unwrap_err(),
            StrictJsonError::Syntax(_)
        ));
    }
}
