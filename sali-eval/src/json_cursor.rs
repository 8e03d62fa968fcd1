//! The byte cursor of the schema-specific fast readers (submissions, connectivity): the JSON tokens they share, each
//! checked against JSON's grammar (RFC 8259). A token it does not handle is declined with `None`, and the caller then
//! hands the whole file to serde_json, which accepts it or reports the error with its position.

/// A position in UTF-8 validated JSON text.
pub(crate) struct Cursor<'a> {
    s: &'a str,
    /// Byte offset of the next unread byte.
    pub(crate) i: usize,
}

impl<'a> Cursor<'a> {
    pub(crate) fn new(s: &'a str) -> Self {
        Self { s, i: 0 }
    }

    /// The whole text.
    pub(crate) fn text(&self) -> &'a str {
        self.s
    }

    /// The whole text as bytes (for hot loops that scan it directly).
    pub(crate) fn bytes(&self) -> &'a [u8] {
        self.s.as_bytes()
    }

    pub(crate) fn at_end(&self) -> bool {
        self.i == self.s.len()
    }

    pub(crate) fn peek(&self) -> Option<u8> {
        self.bytes().get(self.i).copied()
    }

    pub(crate) fn next(&mut self) -> Option<u8> {
        let c = self.peek()?;
        self.i += 1;
        Some(c)
    }

    pub(crate) fn eat(&mut self, c: u8) -> Option<()> {
        (self.next()? == c).then_some(())
    }

    /// JSON's whitespace: space, tab, line feed, carriage return (serde_json refuses a form feed, so do we).
    pub(crate) fn ws(&mut self) {
        while matches!(self.peek(), Some(b' ' | b'\n' | b'\r' | b'\t')) {
            self.i += 1;
        }
    }

    /// A string without escapes or control characters, borrowed (`"` is a character boundary of valid UTF-8).
    pub(crate) fn string(&mut self) -> Option<&'a str> {
        self.eat(b'"')?;
        let start = self.i;
        let len = self.bytes()[start..].iter().position(|&c| c == b'"' || c == b'\\' || c < 0x20)?;
        self.i = start + len;
        self.eat(b'"')?;
        self.s.get(start..start + len)
    }

    /// `true`, `false` or `null`, as its text.
    pub(crate) fn keyword(&mut self) -> Option<&'a str> {
        // Compared as bytes: no slicing of the text at a position that might not be a character boundary.
        let rest = self.bytes().get(self.i..)?;
        let word = ["true", "false", "null"].into_iter().find(|w| rest.starts_with(w.as_bytes()))?;
        self.i += word.len();
        Some(word)
    }

    pub(crate) fn boolean(&mut self) -> Option<bool> {
        let start = self.i;
        match self.keyword()? {
            "true" => Some(true),
            "false" => Some(false),
            _ => {
                self.i = start;
                None
            }
        }
    }

    /// The text of a JSON number, `-?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][+-]?[0-9]+)?`, with its shape.
    pub(crate) fn number(&mut self) -> Option<NumberText<'a>> {
        let start = self.i;
        let digits = |c: &mut Self| {
            let s = c.i;
            while c.peek().is_some_and(|b| b.is_ascii_digit()) {
                c.i += 1;
            }
            c.i - s
        };
        if self.peek() == Some(b'-') {
            self.i += 1;
        }
        let mut significant = if self.peek() == Some(b'0') {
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
                n => significant += n,
            }
        }
        let mut exponent = "";
        if matches!(self.peek(), Some(b'e' | b'E')) {
            self.i += 1;
            if matches!(self.peek(), Some(b'+' | b'-')) {
                self.i += 1;
            }
            let at = self.i;
            if digits(self) == 0 {
                return None;
            }
            exponent = &self.s[at..self.i];
        }
        Some(NumberText { text: &self.s[start..self.i], digits: significant, exponent_digits: exponent })
    }
}

/// A number token as read: its text, how many digits its mantissa has, and the digits of its exponent.
pub(crate) struct NumberText<'a> {
    pub(crate) text: &'a str,
    pub(crate) digits: usize,
    pub(crate) exponent_digits: &'a str,
}

impl NumberText<'_> {
    /// Small enough that serde_json converts it without overflow: at most 40 mantissa digits and an exponent below
    /// 250 in magnitude (a conservative bound; anything else is left to serde).
    pub(crate) fn within_serde_range(&self) -> bool {
        let exponent_ok = self.exponent_digits.is_empty()
            || (self.exponent_digits.len() <= 3 && self.exponent_digits.parse::<u32>().is_ok_and(|e| e < 250));
        self.digits <= 40 && exponent_ok
    }

    /// The value, rounded correctly (as Python's `float()`); `None` when it is not finite (serde_json refuses it).
    pub(crate) fn to_f64(&self) -> Option<f64> {
        self.text.parse::<f64>().ok().filter(|v| v.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::Cursor;

    fn number(s: &str) -> Option<(String, usize, String)> {
        let mut c = Cursor::new(s);
        let n = c.number()?;
        c.at_end().then(|| (n.text.to_owned(), n.digits, n.exponent_digits.to_owned()))
    }

    #[test]
    fn numbers_follow_json_grammar() {
        assert_eq!(number("-12.50e+3"), Some(("-12.50e+3".into(), 4, "3".into())));
        assert_eq!(number("0"), Some(("0".into(), 1, String::new())));
        for bad in ["", "-", "01", "1.", ".5", "1e", "1e+", "+1", "NaN", "Infinity"] {
            assert!(number(bad).is_none(), "{bad:?}");
        }
        let mut c = Cursor::new("1e400");
        assert_eq!(c.number().unwrap().to_f64(), None, "overflow is serde's to refuse");
        let mut c = Cursor::new("1e249");
        assert!(c.number().unwrap().within_serde_range());
        let mut c = Cursor::new("1e250");
        assert!(!c.number().unwrap().within_serde_range());
    }

    #[test]
    fn tokens() {
        let mut c = Cursor::new(" \t\r\n\"ab\" true nul");
        c.ws();
        assert_eq!(c.string(), Some("ab"));
        c.ws();
        assert_eq!(c.boolean(), Some(true));
        c.ws();
        assert_eq!(c.boolean(), None, "a truncated keyword");
        for s in ["\"a\\n\"", "\"a\u{1}\"", "\"open"] {
            assert!(Cursor::new(s).string().is_none(), "escapes and control characters are serde's: {s:?}");
        }
        let mut c = Cursor::new("\u{c}");
        c.ws();
        assert_eq!(c.i, 0, "a form feed is not JSON whitespace");
    }
}
