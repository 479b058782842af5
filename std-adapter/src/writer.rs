//! A writer thread for the files of a run: foam frames and pictures are handed over and
//! written in order while the pipeline steps the next frame (`froth run`, `froth demo`).
//!
//! Each file is still written to a temporary name and renamed ([`crate::io::write_foam_with`],
//! [`Image::write_png`]), so a failed or killed run leaves no half file. The first error stops
//! the thread: files handed over after the failed one are not written, and the next hand-over
//! (or [`Writer::finish`]) returns the error.
//!
//! The writer is a plain std thread for I/O, beside the rayon pool that runs the stages
//! (DESIGN.md "Threads" covers the latter); it only ever sees owned copies, so the output does
//! not depend on when it runs.

use crate::error::{Error, Result};
use crate::io::{Fade, FoamCopy, FoamFormat, write_foam_with};
use crate::picture::Image;
use froth_core::FoamView;
use std::path::PathBuf;
use std::sync::mpsc::{self, Receiver, SyncSender};
use std::thread::JoinHandle;
use std::time::Instant;

/// How a foam file is written.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FoamFile {
    /// The format.
    pub format: FoamFormat,
    /// The fade of the written alpha.
    pub fade: Fade,
    /// Sync each file to disk before the rename.
    pub sync: bool,
}

/// What the writer thread wrote, and the time it and its callers spent.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Written {
    /// Foam files written.
    pub foam_files: usize,
    /// Pictures written.
    pub pictures: usize,
    /// Time the writer thread spent writing, ns.
    pub write_ns: u64,
    /// Time the callers waited to hand a file over (the writer still busy with the one
    /// before), ns.
    pub wait_ns: u64,
}

/// A file handed to the writer thread.
enum Output {
    Picture(PathBuf, Image),
    Foam(PathBuf, Box<FoamCopy>, FoamFile),
}

/// The writer thread and its queue of one file: a deeper queue would only hold more copies
/// of the foam in memory. At most three copies exist at once (one being filled, one queued,
/// one being written), 37 bytes per foam particle each, beside the workspace.
pub struct Writer {
    queue: Option<SyncSender<Output>>,
    copies: Receiver<Box<FoamCopy>>,
    thread: Option<JoinHandle<Result<Written>>>,
    wait_ns: u64,
}

impl Writer {
    /// Starts the writer thread.
    pub fn new() -> Self {
        let (queue, outputs) = mpsc::sync_channel::<Output>(1);
        let (copies_tx, copies) = mpsc::channel::<Box<FoamCopy>>();
        let thread = std::thread::spawn(move || -> Result<Written> {
            let mut w = Written::default();
            for out in outputs {
                let t0 = Instant::now();
                match out {
                    Output::Picture(path, img) => {
                        img.write_png(&path).map_err(|e| Error::io(&path, e))?;
                        w.pictures += 1;
                    }
                    Output::Foam(path, copy, file) => {
                        write_foam_with(&path, file.format, &copy.view(), file.fade, file.sync)?;
                        w.foam_files += 1;
                        // Back to the caller for the next frame's copy; gone if it has stopped.
                        let _ = copies_tx.send(copy);
                    }
                }
                w.write_ns += t0.elapsed().as_nanos() as u64;
            }
            Ok(w)
        });
        Writer { queue: Some(queue), copies, thread: Some(thread), wait_ns: 0 }
    }

    /// Hands `img` over, to be written as PNG to `path`. Errors with the writer's error when
    /// it has stopped on one.
    pub fn picture(&mut self, path: PathBuf, img: Image) -> Result<()> {
        self.send(Output::Picture(path, img))
    }

    /// Copies `foam` (into a copy the writer has finished with, when there is one) and hands it
    /// over, to be written to `path` as `file` says. Errors with the writer's error when it
    /// has stopped on one.
    pub fn foam(&mut self, path: PathBuf, foam: &FoamView, file: FoamFile) -> Result<()> {
        let mut copy = self.copies.try_recv().unwrap_or_default();
        copy.copy_from(foam);
        self.send(Output::Foam(path, copy, file))
    }

    /// Waits until every file handed over is written; returns the totals or the first error.
    pub fn finish(mut self) -> Result<Written> {
        self.join()
    }

    fn send(&mut self, out: Output) -> Result<()> {
        let t0 = Instant::now();
        let sent = self.queue.as_ref().is_some_and(|q| q.send(out).is_ok());
        self.wait_ns += t0.elapsed().as_nanos() as u64;
        if sent {
            return Ok(());
        }
        // The thread stops early only on an error, which the join returns.
        self.join()?;
        Err(stopped())
    }

    fn join(&mut self) -> Result<Written> {
        self.queue = None;
        let Some(thread) = self.thread.take() else {
            return Err(stopped());
        };
        let written = thread.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic))?;
        Ok(Written { wait_ns: self.wait_ns, ..written })
    }
}

/// A file handed over after the writer stopped on an error (which the call before returned).
fn stopped() -> Error {
    Error::Setting {
        name: "writer",
        message: "a file was handed over after the writer stopped on an error".into(),
    }
}

impl Default for Writer {
    fn default() -> Self {
        Self::new()
    }
}

impl Drop for Writer {
    /// Closes the queue and waits for what was handed over (an error is dropped with it:
    /// call [`Writer::finish`] to see it).
    fn drop(&mut self) {
        if self.thread.is_some() {
            let _ = self.join();
        }
    }
}
