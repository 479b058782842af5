//! Numbered frame sequences: a file-name pattern, the frames of a range that exist, and a
//! reader that yields the frames in order with their |Δv| (METHOD §1).
//!
//! A pattern such as `sim/ParticleData_Fluid_#.bgeo` names frame k by replacing its one run
//! of `#` with k, zero-padded to the run's width (`####` gives `0007`, a single `#` gives
//! `7`; a number wider than the run is written in full, `12345`). Frame numbers are u32.

use super::matcher::{DvMatcher, MatchStats};
use super::{FrameInfo, ParticleFrame, read_frame};
use crate::error::{Error, Result};
use froth_core::WaterView;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Receiver, Sender};
use std::thread::JoinHandle;
use std::time::Instant;

/// A bad pattern or frame range.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SequenceError {
    /// The pattern has no `#`.
    NoFrameNumber {
        /// The pattern.
        pattern: String,
    },
    /// The pattern has more than one run of `#`.
    SeveralRuns {
        /// The pattern.
        pattern: String,
        /// How many runs it has.
        runs: usize,
    },
    /// The run of `#` is in a directory name (only the file name may be numbered).
    NumberInDirectory {
        /// The pattern.
        pattern: String,
    },
    /// A frame step of 0.
    ZeroStep,
    /// A range whose first frame is after its last.
    Reversed {
        /// First frame.
        first: u32,
        /// Last frame.
        last: u32,
    },
}

impl fmt::Display for SequenceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SequenceError::NoFrameNumber { pattern } => write!(
                f,
                "input pattern `{pattern}` has no `#`: mark the frame number with a run of `#` \
                 (`#` for 7, `####` for 0007)"
            ),
            SequenceError::SeveralRuns { pattern, runs } => write!(
                f,
                "input pattern `{pattern}` has {runs} runs of `#`; it needs exactly one (the \
                 frame number)"
            ),
            SequenceError::NumberInDirectory { pattern } => write!(
                f,
                "input pattern `{pattern}` numbers a directory; only the file name may hold the \
                 frame number"
            ),
            SequenceError::ZeroStep => write!(f, "frame step 0; it must be at least 1"),
            SequenceError::Reversed { first, last } => {
                write!(
                    f,
                    "frame range {first}..={last} is empty: the first frame is after the last"
                )
            }
        }
    }
}

impl std::error::Error for SequenceError {}

/// A file-name pattern with one run of `#` for the frame number.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FramePattern {
    /// Everything before the run.
    prefix: String,
    /// Everything after it (no path separator).
    suffix: String,
    /// The run's length: the zero-padding width.
    width: usize,
}

impl FramePattern {
    /// Parses `pattern`: exactly one run of `#`, in the file name (not a directory).
    pub fn parse(pattern: &str) -> std::result::Result<Self, SequenceError> {
        let owned = || pattern.to_string();
        let b = pattern.as_bytes();
        let starts: Vec<usize> =
            (0..b.len()).filter(|&i| b[i] == b'#' && (i == 0 || b[i - 1] != b'#')).collect();
        let start = match starts[..] {
            [] => return Err(SequenceError::NoFrameNumber { pattern: owned() }),
            [s] => s,
            _ => return Err(SequenceError::SeveralRuns { pattern: owned(), runs: starts.len() }),
        };
        let width = b[start..].iter().take_while(|&&c| c == b'#').count();
        let suffix = &pattern[start + width..];
        if suffix.contains(std::path::is_separator) {
            return Err(SequenceError::NumberInDirectory { pattern: owned() });
        }
        Ok(FramePattern { prefix: pattern[..start].to_string(), suffix: suffix.to_string(), width })
    }

    /// Where the file name starts in `prefix`.
    fn name_start(&self) -> usize {
        self.prefix.rfind(std::path::is_separator).map_or(0, |i| i + 1)
    }

    /// The zero-padding width (the length of the run of `#`).
    pub fn width(&self) -> usize {
        self.width
    }

    /// The path of `frame`.
    pub fn path(&self, frame: u32) -> PathBuf {
        PathBuf::from(format!("{}{frame:0w$}{}", self.prefix, self.suffix, w = self.width))
    }

    /// The directory the frames are in (`.` for a bare file name).
    pub fn dir(&self) -> &Path {
        match self.name_start() {
            0 => Path::new("."),
            k => Path::new(&self.prefix[..k]),
        }
    }

    /// The frame a file name (without directory) stands for: `Some(k)` exactly when
    /// [`FramePattern::path`]`(k)` has this file name. So with `####`, `0007` and `12345` are
    /// frames, `007`, `-007`, `+0007` and numbers above `u32::MAX` are not.
    pub fn frame_of(&self, file_name: &str) -> Option<u32> {
        let digits = file_name
            .strip_prefix(&self.prefix[self.name_start()..])?
            .strip_suffix(self.suffix.as_str())?;
        if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        let k: u32 = digits.parse().ok()?;
        (format!("{k:0w$}", w = self.width) == digits).then_some(k)
    }

    /// Every frame whose file exists in [`FramePattern::dir`] (as a file or a link to one),
    /// in increasing order. An unreadable directory is an error naming it.
    pub fn scan(&self) -> Result<Vec<u32>> {
        let dir = self.dir();
        let mut frames = Vec::new();
        for entry in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
            let entry = entry.map_err(|e| Error::io(dir, e))?;
            let Some(k) = entry.file_name().to_str().and_then(|n| self.frame_of(n)) else {
                continue;
            };
            if entry.path().is_file() {
                frames.push(k);
            }
        }
        frames.sort_unstable();
        Ok(frames)
    }

    /// The frames of `range` to read, in order, from one [`FramePattern::scan`] of the
    /// directory (so the work is bounded by the files there, not by the range). Open bounds
    /// become the first and last frame found. A frame of the range without a file is an
    /// error naming its path, unless `skip_missing`, which leaves it out; no frame at all is
    /// an error either way.
    pub fn frames(&self, range: &FrameRange, skip_missing: bool) -> Result<Vec<u32>> {
        if range.step == 0 {
            return Err(setting(SequenceError::ZeroStep));
        }
        let found = self.scan()?;
        let none_found = || {
            let msg = format!("no file matches the input pattern `{self}`");
            Error::io(self.dir(), std::io::Error::new(std::io::ErrorKind::NotFound, msg))
        };
        let first = range.first.or(found.first().copied()).ok_or_else(none_found)?;
        let last = range.last.or(found.last().copied()).ok_or_else(none_found)?;
        if first > last {
            return Err(setting(SequenceError::Reversed { first, last }));
        }
        let step = range.step;
        let out: Vec<u32> = found
            .into_iter()
            .filter(|&k| (first..=last).contains(&k) && (k - first) % step == 0)
            .collect();
        let wanted = ((last - first) / step) as usize + 1;
        if !skip_missing && out.len() < wanted {
            // `out` is a sorted subset of the range: the first place it differs is the gap.
            let k = (0..wanted)
                .map(|j| first + j as u32 * step)
                .zip(out.iter().map(Some).chain(std::iter::repeat(None)))
                .find(|(k, got)| *got != Some(k))
                .map_or(first, |(k, _)| k);
            let msg = format!(
                "frame {k} of {first}..={last} is missing (pass --skip-missing to skip missing \
                 frames)"
            );
            return Err(Error::io(
                self.path(k),
                std::io::Error::new(std::io::ErrorKind::NotFound, msg),
            ));
        }
        if out.is_empty() {
            return Err(none_found());
        }
        Ok(out)
    }
}

impl fmt::Display for FramePattern {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}{}{}", self.prefix, "#".repeat(self.width), self.suffix)
    }
}

fn setting(e: SequenceError) -> Error {
    Error::Setting { name: "frames", message: e.to_string() }
}

/// Which frames of a sequence to read: `first..=last` every `step` frames. An open bound
/// (`None`) is the first or last frame that exists.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameRange {
    /// First frame, or the first that exists.
    pub first: Option<u32>,
    /// Last frame, or the last that exists.
    pub last: Option<u32>,
    /// Step between frames read (at least 1).
    pub step: u32,
}

impl FrameRange {
    /// `first..=last` every `step`; a zero step or a reversed range is an error.
    pub fn new(
        first: Option<u32>,
        last: Option<u32>,
        step: u32,
    ) -> std::result::Result<Self, SequenceError> {
        if step == 0 {
            return Err(SequenceError::ZeroStep);
        }
        if let (Some(first), Some(last)) = (first, last)
            && first > last
        {
            return Err(SequenceError::Reversed { first, last });
        }
        Ok(FrameRange { first, last, step })
    }

    /// Every frame that exists, step 1.
    pub fn all() -> Self {
        FrameRange { first: None, last: None, step: 1 }
    }
}

/// Reads the frames of a sequence in order, with each particle's |Δv| (METHOD §1) formed by
/// a [`DvMatcher`].
///
/// The particle columns, |Δv| and the matcher's tables are reused from frame to frame: once
/// the largest frame has been read, no buffer grows (the file reader itself allocates a
/// fixed-size stream buffer per file, never per particle).
///
/// |Δv| is formed between consecutive frames read. After a frame left out by
/// `skip_missing` the next frame has no previous one (|Δv| = 0 unless the file has an
/// acceleration, whose Δt is always `step · frame_dt`), since the velocity change over the
/// gap would span several steps and overstate d.
#[derive(Debug)]
pub struct Sequence {
    pattern: FramePattern,
    frames: Vec<u32>,
    step: u32,
    frame_dt: f32,
    next: usize,
    /// The frame last read, in buffers [`Sequence::next_frame_into`] swaps out.
    current: OwnedFrame,
    matcher: DvMatcher,
}

/// One frame of a [`Sequence`], borrowed until the next one is read.
#[derive(Clone, Copy, Debug)]
pub struct SequenceFrame<'a> {
    /// The frame number.
    pub number: u32,
    /// Its file.
    pub path: &'a Path,
    /// The particles as read.
    pub particles: &'a ParticleFrame,
    /// |Δv| per particle (same order as `particles`).
    pub dv: &'a [f32],
    /// What the reader found.
    pub info: FrameInfo,
    /// How |Δv| was formed and how many particles had no partner.
    pub matching: MatchStats,
}

impl<'a> SequenceFrame<'a> {
    /// The core's view of the frame, with `dv` as the acceleration source.
    pub fn view(&self) -> froth_core::Result<WaterView<'a>> {
        self.particles.view(self.dv)
    }
}

impl Sequence {
    /// A sequence over the frames of `range` that exist ([`FramePattern::frames`]);
    /// `frame_dt` is the time between consecutive frame numbers (s), used with a file's
    /// acceleration attribute.
    pub fn open(
        pattern: FramePattern,
        range: &FrameRange,
        skip_missing: bool,
        frame_dt: f32,
    ) -> Result<Self> {
        if !(frame_dt.is_finite() && frame_dt > 0.0) {
            return Err(Error::Setting {
                name: "frame_dt",
                message: format!("{frame_dt}: must be a positive number of seconds"),
            });
        }
        let frames = pattern.frames(range, skip_missing)?;
        Ok(Sequence {
            pattern,
            frames,
            step: range.step,
            frame_dt,
            next: 0,
            current: OwnedFrame::default(),
            matcher: DvMatcher::new(),
        })
    }

    /// The frame numbers this sequence reads, in order.
    pub fn frames(&self) -> &[u32] {
        &self.frames
    }

    /// The pattern.
    pub fn pattern(&self) -> &FramePattern {
        &self.pattern
    }

    /// The time between two frames read (s): `step · frame_dt`.
    pub fn dt(&self) -> f32 {
        self.step as f32 * self.frame_dt
    }

    /// Reads the next frame, or `None` after the last. A read error names the file and the
    /// byte or line; the sequence then stays at that frame (calling again retries it).
    pub fn next_frame(&mut self) -> Result<Option<SequenceFrame<'_>>> {
        if !self.advance()? {
            return Ok(None);
        }
        Ok(self.current.frame())
    }

    /// [`Sequence::next_frame`] into buffers the caller owns: on `Ok(true)` `out` holds the
    /// frame, and the sequence keeps the buffers `out` held before for the next read (their
    /// allocations are reused, so two or three `OwnedFrame`s passed round between a reader
    /// thread and the pipeline's thread allocate nothing once the largest frame is read).
    /// `Ok(false)` after the last frame leaves `out` as it was.
    pub fn next_frame_into(&mut self, out: &mut OwnedFrame) -> Result<bool> {
        let read = self.advance()?;
        if read {
            std::mem::swap(&mut self.current, out);
        }
        Ok(read)
    }

    /// Reads the rest of the sequence on a thread of its own, one frame ahead
    /// ([`ReadAhead`]); two or three frames' buffers circulate between it and the caller.
    pub fn read_ahead(mut self) -> ReadAhead {
        let (tx, frames) = mpsc::sync_channel::<Result<OwnedFrame>>(1);
        let (spent, recycled) = mpsc::channel::<OwnedFrame>();
        let thread = std::thread::spawn(move || {
            let mut ns = 0;
            loop {
                let mut buf = recycled.try_recv().unwrap_or_default();
                let t0 = Instant::now();
                let next = self.next_frame_into(&mut buf);
                ns += t0.elapsed().as_nanos() as u64;
                match next {
                    Ok(true) if tx.send(Ok(buf)).is_ok() => {}
                    // The last frame was read, or the caller has stopped.
                    Ok(_) => return ns,
                    Err(e) => {
                        let _ = tx.send(Err(e));
                        return ns;
                    }
                }
            }
        });
        ReadAhead { frames: Some(frames), spent, thread: Some(thread), wait_ns: 0 }
    }

    /// Reads the next frame and its |Δv| into `self.current`; false after the last.
    fn advance(&mut self) -> Result<bool> {
        let Some(&number) = self.frames.get(self.next) else {
            return Ok(false);
        };
        let dt = self.dt();
        let c = &mut self.current;
        c.meta = None;
        c.path = self.pattern.path(number);
        let info = read_frame(&c.path, &mut c.particles)?;
        let follows =
            self.next > 0 && self.frames[self.next - 1].checked_add(self.step) == Some(number);
        if !follows {
            self.matcher.reset();
        }
        let matching = self.matcher.next(&c.particles, info.has_ids, dt, &mut c.dv)?;
        c.meta = Some((number, info, matching));
        self.next += 1;
        Ok(true)
    }
}

/// A [`Sequence`] read on a thread of its own, one frame ahead of its caller
/// ([`Sequence::read_ahead`]): the next frame is read and matched while the caller works on
/// this one. Frames come in order; a read error comes in the place of its frame and ends the
/// sequence. The reader is a plain std thread for I/O, beside the rayon pool that runs the
/// stages (DESIGN.md "Threads" covers the latter).
#[derive(Debug)]
pub struct ReadAhead {
    /// `None` once stopped: dropping the receiver ends the reader at its next hand-over.
    frames: Option<Receiver<Result<OwnedFrame>>>,
    spent: Sender<OwnedFrame>,
    thread: Option<JoinHandle<u64>>,
    wait_ns: u64,
}

impl ReadAhead {
    /// The next frame, waiting for it if it is still being read; `None` after the last (or
    /// after an error was returned).
    pub fn next_frame(&mut self) -> Result<Option<OwnedFrame>> {
        let Some(frames) = &self.frames else { return Ok(None) };
        let t0 = Instant::now();
        let next = frames.recv();
        self.wait_ns += t0.elapsed().as_nanos() as u64;
        next.ok().transpose()
    }

    /// Gives a frame's buffers back for a later frame to be read into.
    pub fn recycle(&self, frame: OwnedFrame) {
        // Gone once the reader has read the last frame.
        let _ = self.spent.send(frame);
    }

    /// Stops reading (a frame being read is finished first) and returns the time the reader
    /// thread spent reading and matching and the time the caller waited in
    /// [`ReadAhead::next_frame`], both in ns.
    pub fn finish(mut self) -> (u64, u64) {
        (self.stop(), self.wait_ns)
    }

    fn stop(&mut self) -> u64 {
        self.frames = None;
        self.thread.take().map_or(0, |t| t.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
    }
}

impl Drop for ReadAhead {
    fn drop(&mut self) {
        self.stop();
    }
}

/// A frame of a [`Sequence`] in buffers the caller owns ([`Sequence::next_frame_into`]), so
/// that it can cross threads; empty until a frame is read into it.
#[derive(Clone, Debug, Default)]
pub struct OwnedFrame {
    path: PathBuf,
    particles: ParticleFrame,
    dv: Vec<f32>,
    meta: Option<(u32, FrameInfo, MatchStats)>,
}

impl OwnedFrame {
    /// The frame read into these buffers, or `None` when none has been.
    pub fn frame(&self) -> Option<SequenceFrame<'_>> {
        let (number, info, matching) = self.meta?;
        Some(SequenceFrame {
            number,
            path: &self.path,
            particles: &self.particles,
            dv: &self.dv,
            info,
            matching,
        })
    }
}
