//! The fast reader: a hand-written parser for exactly the connectivity schema.
//!
//! Connectivity files are mostly two N × N boolean matrices (`visible`, `unobstructed`); this reader matches those
//! booleans as bytes instead of through serde's visitor, and declines (returns `None`) anything it does not handle,
//! which the serde fallback then reads or refuses with the error's position.

use super::records::GraphRecord;
use crate::json_cursor::Cursor;

/// A record as the fast reader reads it: the id borrowed from the file, `visible` and `height` skipped.
pub(super) struct FastRecord<'a> {
    pub(super) image_id: &'a str,
    pub(super) pose: [f64; 16],
    pub(super) included: bool,
    pub(super) unobstructed: Vec<bool>,
}

impl FastRecord<'_> {
    pub(super) fn as_graph_record(&self) -> GraphRecord<'_> {
        GraphRecord {
            image_id: self.image_id,
            pose: self.pose,
            included: self.included,
            unobstructed: &self.unobstructed,
        }
    }
}

/// The records of a connectivity file. Accepts only plain, valid JSON of the exact schema (no string escapes, known
/// keys) and returns `None` for anything else, in which case the caller parses with serde_json, which then accepts the
/// file or reports the error with its position. Numbers are validated against JSON's grammar and converted with
/// `str::parse::<f64>`, which rounds correctly like Python's `float()`.
pub(super) fn fast_records(b: &[u8]) -> Option<Vec<FastRecord<'_>>> {
    read_records(b, true)
}

/// [`fast_records`] for the graph, which reads only the translation of each pose: the other 13 entries are checked
/// against JSON's grammar but left at 0 instead of being converted.
pub(super) fn fast_graph_records(b: &[u8]) -> Option<Vec<FastRecord<'_>>> {
    read_records(b, false)
}

fn read_records(b: &[u8], full_pose: bool) -> Option<Vec<FastRecord<'_>>> {
    let mut r = Reader { c: Cursor::new(std::str::from_utf8(b).ok()?), full_pose, row_len: 0 };
    let mut out = Vec::new();
    r.c.ws();
    r.c.eat(b'[')?;
    r.c.ws();
    if r.c.peek() == Some(b']') {
        r.c.i += 1;
    } else {
        loop {
            out.push(r.record()?);
            r.c.ws();
            match r.c.next()? {
                b',' => r.c.ws(),
                b']' => break,
                _ => return None,
            }
        }
    }
    r.c.ws();
    r.c.at_end().then_some(out)
}

/// The connectivity grammar over the shared [`Cursor`].
struct Reader<'a> {
    c: Cursor<'a>,
    /// Convert every pose entry, not only the translation (3, 7, 11).
    full_pose: bool,
    /// Length of the last `unobstructed` list: every row of the matrix has the same, so it sizes the next one.
    row_len: usize,
}

impl<'a> Reader<'a> {
    /// A JSON number's value; a non-finite one is declined (serde_json refuses it).
    fn number(&mut self) -> Option<f64> {
        self.c.number()?.to_f64()
    }

    /// `[x0, ..., x15]`: a pose, converting the entries the caller reads.
    fn pose(&mut self) -> Option<[f64; 16]> {
        let mut pose = [0.0; 16];
        let mut k = 0;
        self.c.eat(b'[')?;
        loop {
            self.c.ws();
            if k == 16 {
                return None;
            }
            if self.full_pose || matches!(k, 3 | 7 | 11) {
                pose[k] = self.number()?;
            } else if !self.c.number()?.within_serde_range() {
                // Unconverted, but serde converts it: one that might overflow is serde's to judge.
                return None;
            }
            k += 1;
            self.c.ws();
            match self.c.next()? {
                b',' => {}
                b']' => break,
                _ => return None,
            }
        }
        (k == 16).then_some(pose)
    }

    /// `[true, false, ...]`, each value handed to `each`: the hot loop of the reader, on raw bytes.
    fn bools(&mut self, mut each: impl FnMut(bool)) -> Option<()> {
        let b = self.c.bytes();
        let mut i = self.c.i;
        if b.get(i) != Some(&b'[') {
            return None;
        }
        i += 1;
        let skip = |mut i: usize| {
            while i < b.len() && matches!(b[i], b' ' | b'\n' | b'\r' | b'\t') {
                i += 1;
            }
            i
        };
        i = skip(i);
        if b.get(i) == Some(&b']') {
            self.c.i = i + 1;
            return Some(());
        }
        loop {
            match b.get(i..i + 4)? {
                b"true" => {
                    each(true);
                    i += 4;
                }
                b"fals" if b.get(i + 4) == Some(&b'e') => {
                    each(false);
                    i += 5;
                }
                _ => return None,
            }
            i = skip(i);
            match b.get(i)? {
                b',' => i = skip(i + 1),
                b']' => {
                    self.c.i = i + 1;
                    return Some(());
                }
                _ => return None,
            }
        }
    }

    fn record(&mut self) -> Option<FastRecord<'a>> {
        self.c.eat(b'{')?;
        let (mut image_id, mut pose, mut included, mut unobstructed) = (None, None, None, None);
        loop {
            self.c.ws();
            let key = self.c.string()?;
            self.c.ws();
            self.c.eat(b':')?;
            self.c.ws();
            // A repeated key the serde record declares is declined: serde refuses it.
            match key {
                "image_id" if image_id.is_none() => image_id = Some(self.c.string()?),
                "pose" if pose.is_none() => pose = Some(self.pose()?),
                "included" if included.is_none() => included = Some(self.c.boolean()?),
                "unobstructed" if unobstructed.is_none() => {
                    let mut flags = Vec::with_capacity(self.row_len);
                    self.bools(|v| flags.push(v))?;
                    self.row_len = flags.len();
                    unobstructed = Some(flags);
                }
                "visible" => self.bools(|_| {})?,
                "height" => {
                    self.number()?;
                }
                _ => return None,
            }
            self.c.ws();
            match self.c.next()? {
                b',' => {}
                b'}' => break,
                _ => return None,
            }
        }
        Some(FastRecord { image_id: image_id?, pose: pose?, included: included?, unobstructed: unobstructed? })
    }
}
