//! The fast reader: a hand-written parser for exactly the connectivity schema.
//!
//! Connectivity files are mostly two N × N boolean matrices (`visible`, `unobstructed`); this reader matches those
//! booleans as bytes instead of through serde's visitor, and declines (returns `None`) anything it does not handle,
//! which the serde fallback then reads or refuses with the error's position.

use super::records::GraphRecord;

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
    let mut r = Reader { b, i: 0, full_pose, row_len: 0 };
    let mut out = Vec::new();
    r.ws();
    r.eat(b'[')?;
    r.ws();
    if r.peek() == Some(b']') {
        r.i += 1;
    } else {
        loop {
            out.push(r.record()?);
            r.ws();
            match r.next()? {
                b',' => r.ws(),
                b']' => break,
                _ => return None,
            }
        }
    }
    r.ws();
    (r.i == b.len()).then_some(out)
}

struct Reader<'a> {
    b: &'a [u8],
    i: usize,
    /// Convert every pose entry, not only the translation (3, 7, 11).
    full_pose: bool,
    /// Length of the last `unobstructed` list: every row of the matrix has the same, so it sizes the next one.
    row_len: usize,
}

impl<'a> Reader<'a> {
    fn peek(&self) -> Option<u8> {
        self.b.get(self.i).copied()
    }

    fn next(&mut self) -> Option<u8> {
        let c = self.peek()?;
        self.i += 1;
        Some(c)
    }

    fn eat(&mut self, c: u8) -> Option<()> {
        (self.next()? == c).then_some(())
    }

    fn ws(&mut self) {
        while self.peek().is_some_and(|c| c.is_ascii_whitespace()) {
            self.i += 1;
        }
    }

    fn string(&mut self) -> Option<&'a str> {
        self.eat(b'"')?;
        let start = self.i;
        let len = self.b[start..].iter().position(|&c| c == b'"' || c == b'\\' || c < 0x20)?;
        self.i = start + len;
        self.eat(b'"')?;
        std::str::from_utf8(&self.b[start..start + len]).ok()
    }

    fn boolean(&mut self) -> Option<bool> {
        if self.b[self.i..].starts_with(b"true") {
            self.i += 4;
            Some(true)
        } else if self.b[self.i..].starts_with(b"false") {
            self.i += 5;
            Some(false)
        } else {
            None
        }
    }

    /// A JSON number: `-?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][+-]?[0-9]+)?`.
    fn number(&mut self) -> Option<f64> {
        self.number_text()?.parse().ok()
    }

    /// The text of a JSON number, checked against the grammar.
    fn number_text(&mut self) -> Option<&'a str> {
        let start = self.i;
        let digits = |r: &mut Self| {
            let s = r.i;
            while r.peek().is_some_and(|c| c.is_ascii_digit()) {
                r.i += 1;
            }
            r.i > s
        };
        if self.peek() == Some(b'-') {
            self.i += 1;
        }
        if self.peek() == Some(b'0') {
            self.i += 1;
        } else if !digits(self) {
            return None;
        }
        if self.peek() == Some(b'.') {
            self.i += 1;
            if !digits(self) {
                return None;
            }
        }
        if matches!(self.peek(), Some(b'e' | b'E')) {
            self.i += 1;
            if matches!(self.peek(), Some(b'+' | b'-')) {
                self.i += 1;
            }
            if !digits(self) {
                return None;
            }
        }
        std::str::from_utf8(&self.b[start..self.i]).ok()
    }

    /// `[x0, ..., x15]`: a pose, converting the entries the caller reads.
    fn pose(&mut self) -> Option<[f64; 16]> {
        let mut pose = [0.0; 16];
        let mut k = 0;
        self.eat(b'[')?;
        loop {
            self.ws();
            if k == 16 {
                return None;
            }
            if self.full_pose || matches!(k, 3 | 7 | 11) {
                pose[k] = self.number()?;
            } else {
                self.number_text()?;
            }
            k += 1;
            self.ws();
            match self.next()? {
                b',' => {}
                b']' => break,
                _ => return None,
            }
        }
        (k == 16).then_some(pose)
    }

    /// `[true, false, ...]`, each value handed to `each`: the hot loop of the reader, on raw bytes.
    fn bools(&mut self, mut each: impl FnMut(bool)) -> Option<()> {
        let b = self.b;
        let mut i = self.i;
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
            self.i = i + 1;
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
                    self.i = i + 1;
                    return Some(());
                }
                _ => return None,
            }
        }
    }

    fn record(&mut self) -> Option<FastRecord<'a>> {
        self.eat(b'{')?;
        let (mut image_id, mut pose, mut included, mut unobstructed) = (None, None, None, None);
        loop {
            self.ws();
            let key = self.string()?;
            self.ws();
            self.eat(b':')?;
            self.ws();
            match key {
                "image_id" => image_id = Some(self.string()?),
                "pose" => pose = Some(self.pose()?),
                "included" => included = Some(self.boolean()?),
                "unobstructed" => {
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
            self.ws();
            match self.next()? {
                b',' => {}
                b'}' => break,
                _ => return None,
            }
        }
        Some(FastRecord { image_id: image_id?, pose: pose?, included: included?, unobstructed: unobstructed? })
    }
}
