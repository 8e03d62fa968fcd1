//! The fast submission reader: a hand-written parser for plain submissions of the two known forms.
//!
//! It reads `[{"instr_id": "...", "trajectory": [[...], ...], "predObjId"?: scalar, "pred_objid"?: scalar}, ...]`
//! with ids borrowed from the (once UTF-8 validated) text and numbers checked against JSON's grammar but not
//! converted: the evaluators never read headings or elevations. It declines (returns `None`) anything else, including
//! every input that the serde reader would refuse, which then parses the file again and reports the error with its
//! position; so both readers give the same [`Submission`] or the same error.

use crate::submission::{Prediction, Submission, SubmissionFormat, python_str};

/// One step element: a viewpoint id or a number (its value unread).
#[derive(Clone, Copy)]
enum Elem<'a> {
    Str(&'a str),
    Num,
}

/// One item as read: ranges of the shared element and step lists.
struct Item<'a> {
    instr_id: &'a str,
    /// `step_ends[steps.0..steps.1]`.
    steps: (usize, usize),
    pred_obj_id: Option<&'a str>,
    pred_objid: Option<&'a str>,
}

/// The submission in `bytes`, or `None` where the serde reader must decide.
pub(crate) fn fast_submission(bytes: &[u8], format: SubmissionFormat) -> Option<Submission> {
    let text = std::str::from_utf8(bytes).ok()?;
    let mut r = Reader { s: text, b: bytes, i: 0 };
    let mut elems: Vec<Elem<'_>> = Vec::with_capacity(bytes.len() / 16);
    let mut step_ends: Vec<usize> = Vec::with_capacity(bytes.len() / 48);
    let mut items: Vec<Item<'_>> = Vec::with_capacity(bytes.len() / 256);
    let (mut has_numeric, mut has_strings) = (false, false);
    r.ws();
    r.eat(b'[')?;
    r.ws();
    if r.peek() == Some(b']') {
        r.i += 1;
    } else {
        loop {
            items.push(r.item(&mut elems, &mut step_ends, &mut has_numeric, &mut has_strings)?);
            r.ws();
            match r.next()? {
                b',' => r.ws(),
                b']' => break,
                _ => return None,
            }
        }
    }
    r.ws();
    if r.i != bytes.len() {
        return None;
    }
    let format = match format {
        SubmissionFormat::Auto if has_numeric && has_strings => return None,
        SubmissionFormat::Auto if has_numeric => SubmissionFormat::Standard,
        SubmissionFormat::Auto => SubmissionFormat::Segments,
        f => f,
    };
    if format == SubmissionFormat::Segments && has_numeric {
        return None;
    }
    let mut predictions = Vec::with_capacity(items.len());
    for item in items {
        let ends = &step_ends[item.steps.0..item.steps.1];
        let mut at = if item.steps.0 == 0 { 0 } else { step_ends[item.steps.0 - 1] };
        let mut path = Vec::with_capacity(ends.len());
        for &end in ends {
            let step = &elems[at..end];
            at = end;
            match format {
                SubmissionFormat::Standard => match step.first() {
                    Some(Elem::Str(vp)) => path.push((*vp).to_owned()),
                    _ => return None,
                },
                _ => path.extend(step.iter().filter_map(|e| match e {
                    Elem::Str(s) => Some((*s).to_owned()),
                    Elem::Num => None,
                })),
            }
        }
        let pred = item.pred_obj_id.or(item.pred_objid);
        let pred_obj_id = match pred {
            Some(raw) => Some(python_str(&serde_json::from_str(raw).ok()?)),
            None => None,
        };
        predictions.push(Prediction { instr_id: item.instr_id.to_owned(), path, segments: ends.len(), pred_obj_id });
    }
    Some(Submission { predictions })
}

struct Reader<'a> {
    s: &'a str,
    b: &'a [u8],
    i: usize,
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
        while matches!(self.peek(), Some(b' ' | b'\n' | b'\r' | b'\t')) {
            self.i += 1;
        }
    }

    /// A string without escapes or control characters (the text is valid UTF-8, and `"` is a character boundary).
    fn string(&mut self) -> Option<&'a str> {
        self.eat(b'"')?;
        let start = self.i;
        let len = self.b[start..].iter().position(|&c| c == b'"' || c == b'\\' || c < 0x20)?;
        self.i = start + len;
        self.eat(b'"')?;
        self.s.get(start..start + len)
    }

    /// A JSON number, `-?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][+-]?[0-9]+)?`, small enough that serde_json converts it
    /// without overflow (at most 40 digits and an exponent below 250 in magnitude); anything else is declined.
    fn number(&mut self) -> Option<()> {
        let digits = |r: &mut Self| {
            let s = r.i;
            while r.peek().is_some_and(|c| c.is_ascii_digit()) {
                r.i += 1;
            }
            r.i - s
        };
        if self.peek() == Some(b'-') {
            self.i += 1;
        }
        let mut count = if self.peek() == Some(b'0') {
            self.i += 1;
            1
        } else {
            match digits(self) {
                0 => return None,
                n => n,
            }
        };
        if self.peek() == Some(b'.') {
            self.i += 1;
            match digits(self) {
                0 => return None,
                n => count += n,
            }
        }
        if matches!(self.peek(), Some(b'e' | b'E')) {
            self.i += 1;
            if matches!(self.peek(), Some(b'+' | b'-')) {
                self.i += 1;
            }
            let start = self.i;
            if !(1..=3).contains(&digits(self)) || self.s[start..self.i].parse::<u32>().ok()? >= 250 {
                return None;
            }
        }
        (count <= 40).then_some(())
    }

    /// A scalar value (a string without escapes, a number, `true`, `false` or `null`), as its JSON text.
    fn scalar(&mut self) -> Option<&'a str> {
        let start = self.i;
        match self.peek()? {
            b'"' => {
                self.string()?;
            }
            b't' | b'f' | b'n' => {
                let word = [&b"true"[..], b"false", b"null"].into_iter().find(|w| self.b[self.i..].starts_with(w))?;
                self.i += word.len();
            }
            _ => self.number()?,
        }
        Some(&self.s[start..self.i])
    }

    fn item(
        &mut self,
        elems: &mut Vec<Elem<'a>>,
        step_ends: &mut Vec<usize>,
        has_numeric: &mut bool,
        has_strings: &mut bool,
    ) -> Option<Item<'a>> {
        self.eat(b'{')?;
        let (mut instr_id, mut trajectory, mut pred_obj_id, mut pred_objid) = (None, None, None, None);
        loop {
            self.ws();
            let key = self.string()?;
            self.ws();
            self.eat(b':')?;
            self.ws();
            // A repeated key is declined: serde refuses it.
            match key {
                "instr_id" if instr_id.is_none() => instr_id = Some(self.string()?),
                "trajectory" if trajectory.is_none() => {
                    let first = step_ends.len();
                    self.trajectory(elems, step_ends, has_numeric, has_strings)?;
                    trajectory = Some((first, step_ends.len()));
                }
                "predObjId" if pred_obj_id.is_none() => pred_obj_id = Some(self.scalar()?),
                "pred_objid" if pred_objid.is_none() => pred_objid = Some(self.scalar()?),
                _ => return None,
            }
            self.ws();
            match self.next()? {
                b',' => {}
                b'}' => break,
                _ => return None,
            }
        }
        Some(Item { instr_id: instr_id?, steps: trajectory?, pred_obj_id, pred_objid })
    }

    /// `[[...], ...]`: each step's elements appended to `elems`, its end to `step_ends`, its shape recorded.
    fn trajectory(
        &mut self,
        elems: &mut Vec<Elem<'a>>,
        step_ends: &mut Vec<usize>,
        has_numeric: &mut bool,
        has_strings: &mut bool,
    ) -> Option<()> {
        self.eat(b'[')?;
        self.ws();
        if self.peek() == Some(b']') {
            self.i += 1;
            return Some(());
        }
        loop {
            self.eat(b'[')?;
            let start = elems.len();
            self.ws();
            if self.peek() == Some(b']') {
                self.i += 1;
            } else {
                loop {
                    let e = if self.peek()? == b'"' {
                        Elem::Str(self.string()?)
                    } else {
                        self.number().map(|()| Elem::Num)?
                    };
                    elems.push(e);
                    self.ws();
                    match self.next()? {
                        b',' => self.ws(),
                        b']' => break,
                        _ => return None,
                    }
                }
            }
            // The shapes of `submission::step_shape`; any other step is an error there.
            match &elems[start..] {
                // DUET may write an empty segment.
                [] => *has_strings = true,
                [Elem::Str(_)] => {}
                [Elem::Str(_), rest @ ..] if rest.iter().all(|e| matches!(e, Elem::Num)) => *has_numeric = true,
                all if all.iter().all(|e| matches!(e, Elem::Str(_))) => *has_strings = true,
                _ => return None,
            }
            step_ends.push(elems.len());
            self.ws();
            match self.next()? {
                b',' => self.ws(),
                b']' => return Some(()),
                _ => return None,
            }
        }
    }
}
