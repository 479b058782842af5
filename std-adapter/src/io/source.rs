//! The buffered, position-tracking, budget-limited byte source every reader parses from.
//!
//! [`Src`] owns one buffer (64 KiB, grown only up to [`MAX_TAKE`] for a long record), tracks
//! the absolute offset and, for text, the line, and refuses to read past a *budget*: the number
//! of bytes the header's counts justify so far plus a small slack. Readers raise the budget
//! with [`Src::allow`] as they learn each section's size, so a stream that goes on for longer
//! than its header says (a gzip bomb, a runaway ASCII file) is stopped with an error instead of
//! being decompressed to the end.

use crate::error::{FormatError, Location};
use std::io::{ErrorKind, Read};

/// Buffer size of a [`Src`].
const BUF: usize = 64 * 1024;

/// The largest contiguous run a reader may ask for at once (one record, one header line).
pub(crate) const MAX_TAKE: usize = 1 << 20;

/// Bytes a reader may read beyond what the counts justify: keyword and header lines, names,
/// and the separators between sections.
pub(crate) const SLACK: u64 = 64 * 1024;

/// The byte source of a reader.
pub(crate) struct Src<R> {
    inner: R,
    buf: Vec<u8>,
    pos: usize,
    end: usize,
    /// Absolute offset of `buf[0]`.
    base: u64,
    eof: bool,
    /// No byte at or past this absolute offset is ever consumed.
    limit: u64,
    /// Line number at `pos`, maintained by the text operations.
    line: u64,
    /// Whether errors are located by line (text) or by byte.
    text: bool,
    /// Whether the bytes are a gunzipped stream (errors say so).
    gunzipped: bool,
    /// Total length of the stream, when known (a plain file or a slice).
    known_len: Option<u64>,
}

impl<R: Read> Src<R> {
    /// A source over `inner`, whose first byte is at absolute offset 0.
    pub(crate) fn new(inner: R, known_len: Option<u64>, gunzipped: bool) -> Self {
        Src {
            inner,
            buf: vec![0; BUF],
            pos: 0,
            end: 0,
            base: 0,
            eof: false,
            limit: SLACK,
            line: 1,
            text: false,
            gunzipped,
            known_len,
        }
    }

    /// Absolute offset of the next byte.
    pub(crate) fn offset(&self) -> u64 {
        self.base + self.pos as u64
    }

    /// Whether the stream is gunzipped data.
    pub(crate) fn gunzipped(&self) -> bool {
        self.gunzipped
    }

    /// Bytes left in the stream after the current position, when the total length is known.
    pub(crate) fn remaining_known(&self) -> Option<u64> {
        self.known_len.map(|n| n.saturating_sub(self.offset()))
    }

    /// An error located at the end of the known data: the stream is shorter than a count
    /// says (`message` says which count and where it was read).
    pub(crate) fn short(&self, message: impl Into<String>) -> FormatError {
        let end = self.known_len.unwrap_or_else(|| self.offset());
        FormatError::new(self.at_byte(end), message)
    }

    /// Locate errors by line (`true`) or by byte offset (`false`).
    pub(crate) fn set_text(&mut self, text: bool) {
        self.text = text;
    }

    /// Lets the reader consume `bytes` more bytes past the current position, plus [`SLACK`].
    pub(crate) fn allow(&mut self, bytes: u64) {
        let want = self.offset().saturating_add(bytes).saturating_add(SLACK);
        self.limit = self.limit.max(want);
    }

    /// The current location, by line or byte.
    pub(crate) fn here(&self) -> Location {
        if self.text { Location::Line(self.line) } else { self.at_byte(self.offset()) }
    }

    /// A byte location, decompressed or not.
    pub(crate) fn at_byte(&self, off: u64) -> Location {
        if self.gunzipped { Location::DecompressedByte(off) } else { Location::Byte(off) }
    }

    /// An error at the current location.
    pub(crate) fn err(&self, message: impl Into<String>) -> FormatError {
        FormatError::new(self.here(), message)
    }

    /// An error at the end of the data that is there: the stream ended early.
    fn eof_err(&self, what: &str) -> FormatError {
        let at = if self.text {
            Location::Line(self.line)
        } else {
            self.at_byte(self.base + self.end as u64)
        };
        FormatError::new(at, format!("unexpected end of data in {what}"))
    }

    /// Makes at least `need` bytes (`need <= MAX_TAKE`) available at `pos` if the stream has
    /// them; returns how many are available. Never reads past the budget by more than one
    /// byte, and errors when the data does go on past it.
    fn fill(&mut self, need: usize) -> Result<usize, FormatError> {
        debug_assert!(need <= MAX_TAKE);
        while self.end - self.pos < need && !self.eof {
            if self.pos > 0 {
                self.buf.copy_within(self.pos..self.end, 0);
                self.base += self.pos as u64;
                self.end -= self.pos;
                self.pos = 0;
            }
            if self.buf.len() < need {
                self.buf.resize(need.next_power_of_two().min(MAX_TAKE), 0);
            }
            // One byte past the limit is read so that "the stream goes on" can be told apart
            // from "the stream ends exactly at the limit".
            let room = (self.limit + 1).saturating_sub(self.base + self.end as u64);
            let cap = (self.buf.len() - self.end).min(usize::try_from(room).unwrap_or(usize::MAX));
            if cap == 0 {
                // The buffer already holds the byte past the budget and the caller wants more.
                return Err(self.budget_err());
            }
            match self.inner.read(&mut self.buf[self.end..self.end + cap]) {
                Ok(0) => self.eof = true,
                Ok(k) => self.end += k,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => {
                    let what = if self.gunzipped {
                        "cannot read the data (corrupt or truncated gzip stream?)"
                    } else {
                        "cannot read the data"
                    };
                    let at = self.at_byte(self.base + self.end as u64);
                    return Err(FormatError { at, message: what.into(), source: Some(e) });
                }
            }
        }
        Ok(self.end - self.pos)
    }

    /// The error for data that goes on past the budget.
    fn budget_err(&self) -> FormatError {
        FormatError::new(
            self.at_byte(self.limit),
            format!(
                "the data goes on past byte {}, more than the header's counts imply \
                 (plus {} KiB of slack); refusing to read further",
                self.limit,
                SLACK / 1024
            ),
        )
    }

    /// The error for consuming `n` bytes that would cross the budget, if they would.
    fn over_budget(&self, n: u64) -> Option<FormatError> {
        let stop = self.offset().saturating_add(n);
        (stop > self.limit && self.base + self.end as u64 > self.limit).then(|| self.budget_err())
    }

    /// Consumes exactly `n <= MAX_TAKE` bytes; `what` names the section for a premature end.
    pub(crate) fn take(&mut self, n: usize, what: &str) -> Result<&[u8], FormatError> {
        let have = self.fill(n)?;
        if let Some(e) = self.over_budget(n as u64) {
            return Err(e);
        }
        if have < n {
            return Err(self.eof_err(what));
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    /// Consumes up to `max` whole units of `unit` bytes (`unit <= MAX_TAKE`), at least one,
    /// as one slice: the fast path for arrays of fixed-size records.
    pub(crate) fn take_units(
        &mut self,
        unit: usize,
        max: u64,
        what: &str,
    ) -> Result<&[u8], FormatError> {
        let want = usize::try_from(max).unwrap_or(usize::MAX).min((BUF / unit).max(1));
        let have = self.fill(want * unit)?;
        let k = (have / unit).min(want).max(1);
        self.take(k * unit, what)
    }

    /// Consumes `n` bytes without looking at them.
    pub(crate) fn skip(&mut self, mut n: u64, what: &str) -> Result<(), FormatError> {
        if let Some(r) = self.remaining_known()
            && n > r
        {
            return Err(self
                .short(format!("unexpected end of data in {what} ({n} bytes needed, {r} left)")));
        }
        while n > 0 {
            let step = n.min(BUF as u64) as usize;
            let have = self.fill(step)?;
            if let Some(e) = self.over_budget(step as u64) {
                return Err(e);
            }
            if have == 0 {
                return Err(self.eof_err(what));
            }
            let k = have.min(step);
            self.pos += k;
            n -= k as u64;
        }
        Ok(())
    }

    /// The next up to `n` bytes without consuming them.
    pub(crate) fn peek_n(&mut self, n: usize) -> Result<&[u8], FormatError> {
        let have = self.fill(n)?;
        Ok(&self.buf[self.pos..self.pos + have.min(n)])
    }

    /// Counts what is left of the stream, reading at most `max + 1` more bytes: returns
    /// `Some(k)` when exactly `k <= max` bytes remain, `None` when more than `max` do.
    pub(crate) fn trailing(&mut self, max: u64) -> Result<Option<u64>, FormatError> {
        self.limit = self.limit.max(self.offset().saturating_add(max));
        let mut k = 0u64;
        loop {
            let have = self.fill(1)?;
            if have == 0 {
                return Ok(Some(k));
            }
            if k + have as u64 > max {
                return Ok(None);
            }
            k += have as u64;
            self.pos += have;
        }
    }

    /// Skips ASCII whitespace (counting lines); returns whether any byte is left.
    pub(crate) fn skip_ws(&mut self) -> Result<bool, FormatError> {
        loop {
            if self.pos == self.end && self.fill(1)? == 0 {
                return Ok(false);
            }
            while self.pos < self.end {
                if self.offset() >= self.limit {
                    return Err(self.budget_err());
                }
                match self.buf[self.pos] {
                    b'\n' => self.line += 1,
                    b' ' | b'\t' | b'\r' | 0x0b | 0x0c => {}
                    _ => return Ok(true),
                }
                self.pos += 1;
            }
        }
    }

    /// The next whitespace-separated token of at most `max <= MAX_TAKE` bytes; the end of the
    /// stream is an error naming `what`.
    pub(crate) fn value(&mut self, max: usize, what: &str) -> Result<&[u8], FormatError> {
        if !self.skip_ws()? {
            return Err(self.eof_err(what));
        }
        self.token_here(max, what)
    }

    /// The token starting at `pos` (not whitespace).
    fn token_here(&mut self, max: usize, what: &str) -> Result<&[u8], FormatError> {
        let mut len = 0;
        loop {
            while self.pos + len < self.end {
                if self.buf[self.pos + len].is_ascii_whitespace() {
                    return self.token_done(len);
                }
                len += 1;
                if len > max {
                    return Err(self.err(format!("a token in {what} is longer than {max} bytes")));
                }
            }
            if self.fill(len + 1)? <= len {
                return self.token_done(len);
            }
        }
    }

    fn token_done(&mut self, len: usize) -> Result<&[u8], FormatError> {
        if let Some(e) = self.over_budget(len as u64) {
            return Err(e);
        }
        let s = &self.buf[self.pos..self.pos + len];
        self.pos += len;
        Ok(s)
    }

    /// The next line (without `\n` and a trailing `\r`), of at most `max <= MAX_TAKE` bytes,
    /// or `None` at the end of the stream; a last line without `\n` is an error (the stream
    /// was cut). Counts the line.
    pub(crate) fn line(&mut self, max: usize, what: &str) -> Result<Option<&[u8]>, FormatError> {
        let mut len = 0;
        loop {
            if let Some(i) = self.buf[self.pos + len..self.end].iter().position(|&b| b == b'\n') {
                let n = len + i;
                if n > max {
                    return Err(self.err(format!("a line in {what} is longer than {max} bytes")));
                }
                if let Some(e) = self.over_budget(n as u64 + 1) {
                    return Err(e);
                }
                let start = self.pos;
                self.pos += n + 1;
                self.line += 1;
                let mut s = &self.buf[start..start + n];
                if let [head @ .., b'\r'] = s {
                    s = head;
                }
                return Ok(Some(s));
            }
            len = self.end - self.pos;
            if len > max {
                return Err(self.err(format!("a line in {what} is longer than {max} bytes")));
            }
            if self.fill(len + 1)? <= len {
                // The stream ends inside this line: header and keyword lines end with `\n`.
                if len == 0 {
                    return Ok(None);
                }
                return Err(self.eof_err(what));
            }
        }
    }
}
