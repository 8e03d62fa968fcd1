//! Agent outputs: the standard submission form and DUET's segment form.
//!
//! * standard (Matterport3DSimulator, REVERIE leaderboard):
//!   `[{"instr_id", "trajectory": [[viewpoint, heading, elevation], ...], "predObjId"?}]`;
//! * DUET (`agent_base.py` writes `v['path']`): `trajectory` is a list of segments, each a list of viewpoint ids,
//!   `[[start], [v1], [v2, v3], ...]`; its object prediction is `pred_objid`.

use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::error::{EvalError, Result, parse_json, read_file};
use crate::fast_submission::fast_submission;

/// How to read `trajectory`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SubmissionFormat {
    /// Decide from the file: steps with numbers after the viewpoint are standard, lists of strings are segments.
    #[default]
    Auto,
    /// `[[viewpoint, heading, elevation], ...]`; only each step's first element is read, as the official evaluator.
    Standard,
    /// DUET's `[[start], [v1, v2], ...]`, flattened into one path.
    Segments,
}

impl SubmissionFormat {
    /// Every format.
    pub const ALL: [SubmissionFormat; 3] =
        [SubmissionFormat::Auto, SubmissionFormat::Standard, SubmissionFormat::Segments];

    /// The lower-case name (`--format`).
    pub fn name(self) -> &'static str {
        match self {
            SubmissionFormat::Auto => "auto",
            SubmissionFormat::Standard => "standard",
            SubmissionFormat::Segments => "segments",
        }
    }
}

impl std::str::FromStr for SubmissionFormat {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        SubmissionFormat::ALL.into_iter().find(|f| f.name() == s).ok_or_else(|| format!("unknown format {s:?}"))
    }
}

/// One agent output, normalised.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// Instruction id.
    pub instr_id: String,
    /// Every viewpoint of the trajectory in order (flattened segments; consecutive repeats kept).
    pub path: Vec<String>,
    /// Number of agent decisions (segments, or steps of the standard form), DUET's `action_steps + 1`.
    pub segments: usize,
    /// The predicted object id as Python's `str()` would print it, when the item has one.
    pub pred_obj_id: Option<String>,
}

/// A parsed submission file.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Submission {
    /// Items in file order (duplicates kept: the protocols treat them differently).
    pub predictions: Vec<Prediction>,
}

#[derive(Deserialize)]
struct RawItem {
    instr_id: Value,
    trajectory: RawTrajectory,
    #[serde(default, rename = "predObjId", deserialize_with = "present")]
    pred_obj_id: Option<Value>,
    #[serde(default, deserialize_with = "present")]
    pred_objid: Option<Value>,
}

/// A key that is present maps to `Some`, even when its value is `null` (Python then compares `str(None)`).
fn present<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Option<Value>, D::Error> {
    Value::deserialize(d).map(Some)
}

/// A trajectory as one flat list of step elements plus step boundaries: no allocation per step.
#[derive(Debug, Default)]
struct RawTrajectory {
    elems: Vec<Elem>,
    /// End (exclusive) of each step in `elems`.
    step_ends: Vec<usize>,
}

impl RawTrajectory {
    fn steps(&self) -> impl Iterator<Item = &[Elem]> {
        let starts = std::iter::once(0).chain(self.step_ends.iter().copied());
        starts.zip(&self.step_ends).map(|(a, &b)| &self.elems[a..b])
    }
}

impl<'de> Deserialize<'de> for RawTrajectory {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct Steps;
        impl<'de> serde::de::Visitor<'de> for Steps {
            type Value = RawTrajectory;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a list of trajectory steps")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> std::result::Result<Self::Value, A::Error> {
                let mut t = RawTrajectory::default();
                while seq.next_element_seed(StepSeed(&mut t.elems))?.is_some() {
                    t.step_ends.push(t.elems.len());
                }
                Ok(t)
            }
        }
        /// Appends one step's elements to the shared list.
        struct StepSeed<'a>(&'a mut Vec<Elem>);
        impl<'de> serde::de::DeserializeSeed<'de> for StepSeed<'_> {
            type Value = ();
            fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> std::result::Result<(), D::Error> {
                d.deserialize_seq(self)
            }
        }
        impl<'de> serde::de::Visitor<'de> for StepSeed<'_> {
            type Value = ();
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a trajectory step (a list)")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> std::result::Result<(), A::Error> {
                while let Some(e) = seq.next_element::<Elem>()? {
                    self.0.push(e);
                }
                Ok(())
            }
        }
        d.deserialize_seq(Steps)
    }
}

/// One element of a trajectory step, decoded without building a `serde_json::Value` (the hot path of loading).
#[derive(Debug, Clone, PartialEq)]
enum Elem {
    Str(String),
    Num(f64),
    /// Anything else (kept as JSON text for the error message).
    Other(String),
}

impl<'de> Deserialize<'de> for Elem {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Elem;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a viewpoint id or a number")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> std::result::Result<Elem, E> {
                Ok(Elem::Str(v.to_owned()))
            }
            fn visit_string<E: serde::de::Error>(self, v: String) -> std::result::Result<Elem, E> {
                Ok(Elem::Str(v))
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> std::result::Result<Elem, E> {
                Ok(Elem::Num(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> std::result::Result<Elem, E> {
                Ok(Elem::Num(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> std::result::Result<Elem, E> {
                Ok(Elem::Num(v as f64))
            }
            fn visit_bool<E: serde::de::Error>(self, v: bool) -> std::result::Result<Elem, E> {
                Ok(Elem::Other(v.to_string()))
            }
            fn visit_unit<E: serde::de::Error>(self) -> std::result::Result<Elem, E> {
                Ok(Elem::Other("null".into()))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> std::result::Result<Elem, A::Error> {
                while seq.next_element::<serde::de::IgnoredAny>()?.is_some() {}
                Ok(Elem::Other("[...]".into()))
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> std::result::Result<Elem, A::Error> {
                while map.next_entry::<serde::de::IgnoredAny, serde::de::IgnoredAny>()?.is_some() {}
                Ok(Elem::Other("{...}".into()))
            }
        }
        d.deserialize_any(V)
    }
}

impl std::fmt::Display for Elem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Elem::Str(s) => write!(f, "{s:?}"),
            Elem::Num(x) => write!(f, "{x}"),
            Elem::Other(t) => f.write_str(t),
        }
    }
}

/// Step shapes seen while detecting the format.
#[derive(Clone, Copy, PartialEq)]
enum StepShape {
    /// `[vp]`: the same under both forms.
    Single,
    /// `[vp, number, ...]`.
    Numeric,
    /// `[vp, vp, ...]`.
    Strings,
}

fn step_shape(step: &[Elem]) -> Option<StepShape> {
    let is_str = |e: &Elem| matches!(e, Elem::Str(_));
    match step {
        [] => None,
        [Elem::Str(_)] => Some(StepShape::Single),
        [Elem::Str(_), rest @ ..] if rest.iter().all(|e| matches!(e, Elem::Num(_))) => Some(StepShape::Numeric),
        all if all.iter().all(is_str) => Some(StepShape::Strings),
        _ => None,
    }
}

/// Python's `str()` of a JSON scalar, so that `objId == str(predObjId)` compares as the evaluators do.
pub(crate) fn python_str(v: &Value) -> String {
    match v {
        Value::Null => "None".to_owned(),
        Value::Bool(true) => "True".to_owned(),
        Value::Bool(false) => "False".to_owned(),
        Value::String(s) => s.clone(),
        Value::Number(n) => match (n.as_i64(), n.as_u64(), n.as_f64()) {
            (Some(i), _, _) => i.to_string(),
            (None, Some(u), _) => u.to_string(),
            (None, None, Some(f)) if f.fract() == 0.0 && f.abs() < 1e16 => format!("{f:.1}"),
            (None, None, Some(f)) => format!("{f:?}"),
            _ => n.to_string(),
        },
        other => other.to_string(),
    }
}

impl Submission {
    /// Read a submission file.
    pub fn load(path: &Path, format: SubmissionFormat) -> Result<Self> {
        let bytes = read_file(path)?;
        Self::from_json_bytes(path, &bytes, format)
    }

    /// Parse a submission from JSON text (`origin` names it in errors).
    pub fn from_json_str(origin: &Path, text: &str, format: SubmissionFormat) -> Result<Self> {
        Self::from_json_bytes(origin, text.as_bytes(), format)
    }

    /// Parse a submission from the bytes of a file (`origin` names it in errors).
    /// Plain files go through the fast reader; anything it declines (escapes, other keys, errors) through serde_json.
    pub fn from_json_bytes(origin: &Path, bytes: &[u8], format: SubmissionFormat) -> Result<Self> {
        match fast_submission(bytes, format) {
            Some(submission) => Ok(submission),
            None => Self::from_json_bytes_serde(origin, bytes, format),
        }
    }

    /// [`Self::from_json_bytes`] through serde_json alone. For differential tests and fuzzing.
    #[doc(hidden)]
    pub fn from_json_bytes_serde(origin: &Path, bytes: &[u8], format: SubmissionFormat) -> Result<Self> {
        let raw: Vec<RawItem> = parse_json(origin, bytes)?;
        Self::from_raw(origin, raw, format)
    }

    fn from_raw(path: &Path, raw: Vec<RawItem>, format: SubmissionFormat) -> Result<Self> {
        let format_error = |message: String| EvalError::Format { path: path.to_owned(), message };
        let mut has_numeric = false;
        let mut has_strings = false;
        for (i, item) in raw.iter().enumerate() {
            for (s, step) in item.trajectory.steps().enumerate() {
                // DUET may write an empty segment; the standard form never has one.
                if step.is_empty() {
                    has_strings = true;
                    continue;
                }
                match step_shape(step) {
                    Some(StepShape::Single) => {}
                    Some(StepShape::Numeric) => has_numeric = true,
                    Some(StepShape::Strings) => has_strings = true,
                    None => {
                        let shown: Vec<String> = step.iter().map(Elem::to_string).collect();
                        return Err(format_error(format!(
                            "item {i}: trajectory step {s} is [{}]; expected [viewpoint, heading, elevation] or a \
                             list of viewpoint ids",
                            shown.join(", ")
                        )));
                    }
                }
            }
        }
        let format = match format {
            SubmissionFormat::Auto if has_numeric && has_strings => {
                return Err(format_error(
                    "mixes standard steps [viewpoint, heading, elevation] and DUET segments; pass --format".into(),
                ));
            }
            SubmissionFormat::Auto if has_numeric => SubmissionFormat::Standard,
            SubmissionFormat::Auto => SubmissionFormat::Segments,
            f => f,
        };
        if format == SubmissionFormat::Segments && has_numeric {
            return Err(format_error("--format segments, but some steps hold numbers".into()));
        }
        let mut predictions = Vec::with_capacity(raw.len());
        for (i, item) in raw.into_iter().enumerate() {
            let Value::String(instr_id) = item.instr_id else {
                return Err(format_error(format!("item {i}: instr_id {} is not a string", item.instr_id)));
            };
            let segments = item.trajectory.step_ends.len();
            let mut path = Vec::with_capacity(segments);
            let mut elems = item.trajectory.elems.into_iter();
            let mut at = 0;
            for &end in &item.trajectory.step_ends {
                let step = elems.by_ref().take(end - at);
                at = end;
                match format {
                    SubmissionFormat::Standard => {
                        let mut step = step;
                        match step.next() {
                            Some(Elem::Str(vp)) => path.push(vp),
                            _ => {
                                return Err(format_error(format!(
                                    "instruction {instr_id}: a step has no viewpoint id"
                                )));
                            }
                        }
                        step.for_each(drop);
                    }
                    _ => path.extend(step.filter_map(|v| match v {
                        Elem::Str(s) => Some(s),
                        _ => None,
                    })),
                }
            }
            let pred_obj_id = item.pred_obj_id.or(item.pred_objid).map(|v| python_str(&v));
            predictions.push(Prediction { instr_id, path, segments, pred_obj_id });
        }
        Ok(Self { predictions })
    }
}

/// One item of a standard submission, for writers (agents, `cargo xtask eval`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SubmissionItem {
    /// Instruction id.
    pub instr_id: String,
    /// `[viewpoint, heading, elevation]` per step.
    pub trajectory: Vec<(String, f64, f64)>,
    /// REVERIE: the predicted object id.
    #[serde(default, rename = "predObjId", skip_serializing_if = "Option::is_none")]
    pub pred_obj_id: Option<i64>,
}

impl From<&SubmissionItem> for Prediction {
    fn from(item: &SubmissionItem) -> Self {
        Prediction {
            instr_id: item.instr_id.clone(),
            path: item.trajectory.iter().map(|(vp, _, _)| vp.clone()).collect(),
            segments: item.trajectory.len(),
            pred_obj_id: item.pred_obj_id.map(|id| id.to_string()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str, format: SubmissionFormat) -> Result<Submission> {
        Submission::from_json_str(Path::new("sub.json"), text, format)
    }

    #[test]
    fn detects_standard_and_segments() {
        let std = parse(r#"[{"instr_id": "1_0", "trajectory": [["a", 0.5, 0], ["b", 1, 0]]}]"#, SubmissionFormat::Auto)
            .unwrap();
        assert_eq!(std.predictions[0].path, ["a", "b"]);
        assert_eq!(std.predictions[0].segments, 2);
        let seg =
            parse(r#"[{"instr_id": "1_0", "trajectory": [["a"], ["b", "c"], []]}]"#, SubmissionFormat::Auto).unwrap();
        assert_eq!(seg.predictions[0].path, ["a", "b", "c"]);
        assert_eq!(seg.predictions[0].segments, 3);
    }

    #[test]
    fn forced_standard_reads_first_element_only() {
        let sub =
            parse(r#"[{"instr_id": "1_0", "trajectory": [["a"], ["b", "c"]]}]"#, SubmissionFormat::Standard).unwrap();
        assert_eq!(sub.predictions[0].path, ["a", "b"]);
    }

    #[test]
    fn mixed_and_malformed_are_errors() {
        let mixed =
            parse(r#"[{"instr_id": "1_0", "trajectory": [["a", 0.1, 0], ["b", "c"]]}]"#, SubmissionFormat::Auto);
        assert!(matches!(mixed, Err(EvalError::Format { .. })), "{mixed:?}");
        let bad_step = parse(r#"[{"instr_id": "1_0", "trajectory": [[1, 2]]}]"#, SubmissionFormat::Auto);
        assert!(matches!(bad_step, Err(EvalError::Format { .. })), "{bad_step:?}");
        let bad_id = parse(r#"[{"instr_id": 7, "trajectory": [["a"]]}]"#, SubmissionFormat::Auto);
        assert!(matches!(bad_id, Err(EvalError::Format { .. })), "{bad_id:?}");
        match parse("[{\"instr_id\": \"1_0\",\n \"trajectory\": [[\"a\", 0.1 0]]}]", SubmissionFormat::Auto) {
            Err(EvalError::Json { line, column, .. }) => assert_eq!((line, column), (2, 27)),
            other => panic!("expected a JSON error, got {other:?}"),
        }
    }

    /// The fast reader gives what serde gives, or declines: on every input the two paths agree, errors included.
    #[test]
    fn fast_reader_agrees_with_serde() {
        let cases = [
            r#"[{"instr_id": "1_0", "trajectory": [["a", 0.5, 0], ["b", 1, -2.5e-3]]}]"#,
            r#" [ { "trajectory" : [ [ "a" ] , [ "b" , "c" ] , [ ] ] , "instr_id" : "1_0" } ] "#,
            r#"[{"instr_id": "1_0", "trajectory": []}, {"instr_id": "1_1", "trajectory": [["a"]]}]"#,
            r#"[{"instr_id": "1_2_0", "trajectory": [["a"]], "predObjId": 215, "pred_objid": "7"}]"#,
            r#"[{"instr_id": "1_2_0", "trajectory": [["a"]], "pred_objid": 2.0}, {"instr_id": "x", "trajectory": [["a"]], "predObjId": null}]"#,
            r#"[{"instr_id": "1_2_0", "trajectory": [["a"]], "predObjId": true}]"#,
            r#"[]"#,
            // Declined by the fast reader: serde decides.
            r#"[{"instr_id": "1_0", "trajectory": [["\u0061", 0, 0]]}]"#,
            r#"[{"instr_id": "1_0", "trajectory": [["a", 0, 0]], "extra": {"k": [1]}}]"#,
            r#"[{"instr_id": "1_0", "trajectory": [["a", 1e999, 0]]}]"#,
            r#"[{"instr_id": "1_0", "trajectory": [["a", 1e-999, 0]]}]"#,
            r#"[{"instr_id": "1_0", "trajectory": [["a", 01, 0]]}]"#,
            r#"[{"instr_id": "1_0", "instr_id": "1_1", "trajectory": [["a"]]}]"#,
            r#"[{"instr_id": "1_0", "trajectory": [["a", 0.1, 0], ["b", "c"]]}]"#,
            r#"[{"instr_id": "1_0", "trajectory": [["a", 0.1, 0], []]}]"#,
            r#"[{"instr_id": "1_0", "trajectory": [[1, 2]]}]"#,
            r#"[{"instr_id": "1_0", "trajectory": [["a", true]]}]"#,
            r#"[{"instr_id": 7, "trajectory": [["a"]]}]"#,
            r#"[{"instr_id": "1_0"}]"#,
            r#"[{"instr_id": "1_0", "trajectory": [["a"]], "predObjId": [1]}]"#,
            r#"[{"instr_id": "1_0", "trajectory": [["a"]]}] x"#,
            r#"[{"instr_id": "1_0", "trajectory": [["a"]],}]"#,
        ];
        for text in cases {
            for format in SubmissionFormat::ALL {
                let fast = Submission::from_json_bytes(Path::new("s.json"), text.as_bytes(), format);
                let slow = Submission::from_json_bytes_serde(Path::new("s.json"), text.as_bytes(), format);
                match (fast, slow) {
                    (Ok(a), Ok(b)) => assert_eq!(a, b, "{text} {format:?}"),
                    (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string(), "{text} {format:?}"),
                    (a, b) => panic!("{text} {format:?}: fast {a:?}, serde {b:?}"),
                }
            }
        }
        // The plain cases are read by the fast reader itself.
        assert!(fast_submission(cases[0].as_bytes(), SubmissionFormat::Auto).is_some());
        assert!(fast_submission(cases[5].as_bytes(), SubmissionFormat::Auto).is_some());
        assert!(fast_submission(cases[7].as_bytes(), SubmissionFormat::Auto).is_none());
    }

    #[test]
    fn object_ids_print_as_python_str() {
        let sub = parse(
            r#"[{"instr_id": "1_2_0", "trajectory": [["a"]], "predObjId": 215},
                {"instr_id": "1_2_1", "trajectory": [["a"]], "pred_objid": "215"},
                {"instr_id": "1_2_2", "trajectory": [["a"]], "predObjId": 215.0},
                {"instr_id": "1_2_3", "trajectory": [["a"]], "predObjId": null}]"#,
            SubmissionFormat::Auto,
        )
        .unwrap();
        let ids: Vec<_> = sub.predictions.iter().map(|p| p.pred_obj_id.clone()).collect();
        assert_eq!(ids, [Some("215".into()), Some("215".into()), Some("215.0".into()), Some("None".into())]);
    }
}
