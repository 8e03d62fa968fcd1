//! The fast submission reader: a hand-written parser for plain submissions of the two known forms.
//!
//! It reads `[{"instr_id": "...", "trajectory": [[...], ...], "predObjId"?: scalar, "pred_objid"?: scalar}, ...]`
//! with ids borrowed from the (once UTF-8 validated) text and numbers checked against JSON's grammar but not
//! converted: the evaluators never read headings or elevations. It declines (returns `None`) anything else, including
//! every input that the serde reader would refuse, which then parses the file again and reports the error with its
//! position; so both readers give the same [`Submission`] or the same error.

use crate::json_cursor::Cursor;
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
    let mut r = Reader { c: Cursor::new(text) };
    let mut elems: Vec<Elem<'_>> = Vec::with_capacity(bytes.len() / 16);
    let mut step_ends: Vec<usize> = Vec::with_capacity(bytes.len() / 48);
    let mut items: Vec<Item<'_>> = Vec::with_capacity(bytes.len() / 256);
    let (mut has_numeric, mut has_strings) = (false, false);
    r.c.ws();
    r.c.eat(b'[')?;
    r.c.ws();
    if r.c.peek() == Some(b']') {
        r.c.i += 1;
    } else {
        loop {
            items.push(r.item(&mut elems, &mut step_ends, &mut has_numeric, &mut has_strings)?);
            r.c.ws();
            match r.c.next()? {
                b',' => r.c.ws(),
                b']' => break,
                _ => return None,
            }
        }
    }
    r.c.ws();
    if !r.c.at_end() {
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

/// The submission grammar over the shared [`Cursor`].
struct Reader<'a> {
    c: Cursor<'a>,
}

impl<'a> Reader<'a> {
    /// A number, checked but not converted; one serde_json might overflow on is declined.
    fn number(&mut self) -> Option<()> {
        self.c.number()?.within_serde_range().then_some(())
    }

    /// A scalar value (a string without escapes, a number, `true`, `false` or `null`), as its JSON text.
    fn scalar(&mut self) -> Option<&'a str> {
        let start = self.c.i;
        match self.c.peek()? {
            b'"' => {
                self.c.string()?;
            }
            b't' | b'f' | b'n' => {
                self.c.keyword()?;
            }
            _ => self.number()?,
        }
        Some(&self.c.text()[start..self.c.i])
    }

    fn item(
        &mut self,
        elems: &mut Vec<Elem<'a>>,
        step_ends: &mut Vec<usize>,
        has_numeric: &mut bool,
        has_strings: &mut bool,
    ) -> Option<Item<'a>> {
        self.c.eat(b'{')?;
        let (mut instr_id, mut trajectory, mut pred_obj_id, mut pred_objid) = (None, None, None, None);
        loop {
            self.c.ws();
            let key = self.c.string()?;
            self.c.ws();
            self.c.eat(b':')?;
            self.c.ws();
            // A repeated key is declined: serde refuses it.
            match key {
                "instr_id" if instr_id.is_none() => instr_id = Some(self.c.string()?),
                "trajectory" if trajectory.is_none() => {
                    let first = step_ends.len();
                    self.trajectory(elems, step_ends, has_numeric, has_strings)?;
                    trajectory = Some((first, step_ends.len()));
                }
                "predObjId" if pred_obj_id.is_none() => pred_obj_id = Some(self.scalar()?),
                "pred_objid" if pred_objid.is_none() => pred_objid = Some(self.scalar()?),
                _ => return None,
            }
            self.c.ws();
            match self.c.next()? {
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
        self.c.eat(b'[')?;
        self.c.ws();
        if self.c.peek() == Some(b']') {
            self.c.i += 1;
            return Some(());
        }
        loop {
            self.c.eat(b'[')?;
            let start = elems.len();
            self.c.ws();
            if self.c.peek() == Some(b']') {
                self.c.i += 1;
            } else {
                loop {
                    let e = if self.c.peek()? == b'"' {
                        Elem::Str(self.c.string()?)
                    } else {
                        self.number().map(|()| Elem::Num)?
                    };
                    elems.push(e);
                    self.c.ws();
                    match self.c.next()? {
                        b',' => self.c.ws(),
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
            self.c.ws();
            match self.c.next()? {
                b',' => self.c.ws(),
                b']' => return Some(()),
                _ => return None,
            }
        }
    }
}
