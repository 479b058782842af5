//! Per-frame reports of a run: the `stats.csv` rows, a one-line frame summary and the run's
//! totals (DESIGN "Stages": what each stage counted, skipped and cost).

use crate::error::{Error, Result};
use froth_core::{FoamKind, FrameStats, Stages, Timed};
use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};

fn ms(ns: u64) -> f64 {
    ns as f64 * 1e-6
}

/// Names of the optional stages in `s`, joined by `+` (`-` for none).
pub fn stage_names(s: Stages) -> String {
    let names: Vec<&str> =
        Stages::NAMED.iter().filter(|(_, b)| s.contains(*b)).map(|(n, _)| *n).collect();
    if names.is_empty() { "-".into() } else { names.join("+") }
}

/// Writes one `stats.csv` row per frame.
#[derive(Debug)]
pub struct StatsCsv {
    path: PathBuf,
    out: std::io::BufWriter<std::fs::File>,
}

impl StatsCsv {
    /// The column names, in order.
    pub const COLUMNS: &'static str = "frame,dt,particles,kept,invalid,behind,degenerate,outside,\
        node_hits,node_writes,tiles_occupied,candidates,triangles,triangles_rejected,\
        triangles_overflowed,foam_requested,foam_emitted,foam_dropped,foam_before,foam_alive,wave,\
        surface,spray,died,left_domain,density_visible,density_hidden,density_counted,density_faded,\
        density_unseen,density_removed,density_max,speed_scale,ran,skipped";

    /// Creates `path` and writes the header: `extra` columns (filled by
    /// [`StatsCsv::row_with`]), [`StatsCsv::COLUMNS`], then `<stage>_ms` for every [`Timed`]
    /// stage and `total_ms`.
    pub fn create(path: &Path, extra: &[&str]) -> Result<Self> {
        let file = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
        let mut csv = Self { path: path.to_owned(), out: std::io::BufWriter::new(file) };
        let mut header: String = extra.iter().map(|c| format!("{c},")).collect();
        header.push_str(Self::COLUMNS);
        for t in Timed::ALL {
            let _ = write!(header, ",{}_ms", t.name());
        }
        header.push_str(",total_ms");
        csv.line(&header)?;
        Ok(csv)
    }

    fn line(&mut self, s: &str) -> Result<()> {
        writeln!(self.out, "{s}").map_err(|e| Error::io(&self.path, e))
    }

    /// Appends the row of one frame (for a file created without extra columns).
    pub fn row(&mut self, s: &FrameStats) -> Result<()> {
        self.row_with(s, &[])
    }

    /// Appends the row of one frame, `extra` first.
    pub fn row_with(&mut self, s: &FrameStats, extra: &[String]) -> Result<()> {
        let (p, sp) = (&s.project, &s.splat);
        let src = s.sources.unwrap_or_default();
        let life = s.lifetime.unwrap_or_default();
        let d = s.density.unwrap_or_default();
        let k = &s.foam_by_kind;
        let mut row: String = extra.iter().map(|c| format!("{c},")).collect();
        let _ = write!(
            row,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            s.frame,
            s.dt,
            p.input,
            p.kept,
            p.invalid,
            p.behind,
            p.degenerate,
            p.outside,
            sp.node_hits,
            sp.node_writes,
            sp.tiles_occupied,
            src.candidates.candidates,
            src.march.stored,
            src.march.depth_rejected,
            src.march.overflowed,
            src.emit.requested,
            src.emit.emitted,
            src.emit.dropped(),
            s.foam_before,
            s.foam_after(),
            k[FoamKind::Wave as usize],
            k[FoamKind::Surface as usize],
            k[FoamKind::Spray as usize],
            life.died.iter().sum::<usize>(),
            life.left_domain,
            d.visible,
            d.hidden,
            d.counted,
            d.faded,
            d.unseen,
            d.removed,
            d.max_density,
            s.speed_scale,
            stage_names(s.ran),
            stage_names(s.skipped),
        );
        for t in s.times_ns {
            let _ = write!(row, ",{:.4}", ms(t));
        }
        let _ = write!(row, ",{:.4}", ms(s.total_ns()));
        self.line(&row)
    }

    /// Flushes the file.
    pub fn finish(mut self) -> Result<()> {
        self.out.flush().map_err(|e| Error::io(&self.path, e))
    }
}

/// One line per frame for the terminal: foam in and out, what ran, ms per busy stage.
pub fn frame_line(s: &FrameStats) -> String {
    let k = &s.foam_by_kind;
    let mut line = format!(
        "frame {:4}: {} water ({} culled), {} nodes, {} triangles, +{} foam ({} dropped) -{} died \
         -{} removed, {} thinned ({} unseen), {} alive ({} wave, {} surface, {} spray);",
        s.frame,
        s.project.input,
        s.project.culled(),
        s.splat.node_hits,
        s.sources.map_or(0, |x| x.march.stored),
        s.emitted(),
        s.dropped(),
        s.died(),
        s.removed(),
        s.density.map_or(0, |d| d.faded),
        s.density.map_or(0, |d| d.unseen),
        s.foam_after(),
        k[FoamKind::Wave as usize],
        k[FoamKind::Surface as usize],
        k[FoamKind::Spray as usize],
    );
    for t in Timed::ALL {
        let ns = s.times_ns[t as usize];
        if ns > 0 {
            let _ = write!(line, " {} {:.2}", t.name(), ms(ns));
        }
    }
    let _ = write!(line, " = {:.2} ms", ms(s.total_ns()));
    line
}

/// Totals over a run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunSummary {
    /// Frames run.
    pub frames: u64,
    /// Water particles over all frames.
    pub water: u64,
    /// Foam emitted.
    pub emitted: u64,
    /// Foam that did not fit or was not finite.
    pub dropped: u64,
    /// Frames that dropped emitted foam.
    pub dropping_frames: u64,
    /// Foam deleted by the lifetime stage.
    pub died: u64,
    /// Foam the density stage deleted at once.
    pub removed: u64,
    /// Foam the density stage set to fade out.
    pub thinned: u64,
    /// Foam the density stage removed before any frame showed it (deleted by the lifetime
    /// stage, so also in `died`).
    pub unseen: u64,
    /// Most foam alive at the end of a frame, and that frame.
    pub peak_foam: (usize, u64),
    /// Foam alive at the end.
    pub final_foam: usize,
    /// Summed wall time per [`Timed`] stage, ns.
    pub times_ns: [u64; Timed::COUNT],
    /// Frames in which each optional stage (bit k of [`Stages::NAMED`]) ran.
    pub ran: [u64; Stages::NAMED.len()],
    /// Bytes of the workspace.
    pub workspace_bytes: usize,
    /// Worker threads.
    pub threads: usize,
}

impl RunSummary {
    /// Adds one frame.
    pub fn add(&mut self, s: &FrameStats) {
        self.frames += 1;
        self.water += s.project.input as u64;
        self.emitted += s.emitted() as u64;
        self.dropped += s.dropped() as u64;
        self.dropping_frames += (s.dropped() > 0) as u64;
        self.died += s.died() as u64;
        self.removed += s.removed() as u64;
        self.thinned += s.density.map_or(0, |d| d.faded) as u64;
        self.unseen += s.density.map_or(0, |d| d.unseen) as u64;
        if s.foam_after() > self.peak_foam.0 || self.frames == 1 {
            self.peak_foam = (s.foam_after(), s.frame);
        }
        self.final_foam = s.foam_after();
        self.times_ns.iter_mut().zip(s.times_ns).for_each(|(a, b)| *a += b);
        for (n, (_, b)) in self.ran.iter_mut().zip(Stages::NAMED) {
            *n += s.ran.contains(b) as u64;
        }
    }

    /// Why foam was dropped, when it was: on a frame with a full pool the sources lose what
    /// does not fit, which a larger foam capacity (or stronger thinning) would keep.
    fn dropping_text(&self) -> String {
        match self.dropping_frames {
            0 => String::new(),
            k => format!(
                " (on {k} of {} frames the pool was full: a larger foam capacity keeps it)",
                self.frames
            ),
        }
    }

    /// How many of the dead the density stage removed before any frame showed them.
    fn unseen_text(&self) -> String {
        match self.unseen {
            0 => String::new(),
            k => format!(" ({k} of them thinned in the frame they were emitted, never shown)"),
        }
    }

    /// The summary as text: totals, then ms per frame per stage.
    pub fn text(&self) -> String {
        let per = |ns: u64| ms(ns) / self.frames.max(1) as f64;
        let mut t = format!(
            "frames            {}\nthreads           {}\nworkspace         {:.1} MiB\n\
             water per frame   {}\nfoam emitted      {}\nfoam dropped      {}{}\nfoam died         {}{}\n\
             foam removed      {}\nfoam thinned      {}\n\
             peak foam         {} (frame {})\nfinal foam        {}\n\nms per frame\n",
            self.frames,
            self.threads,
            self.workspace_bytes as f64 / f64::from(1 << 20),
            self.water / self.frames.max(1),
            self.emitted,
            self.dropped,
            self.dropping_text(),
            self.died,
            self.unseen_text(),
            self.removed,
            self.thinned,
            self.peak_foam.0,
            self.peak_foam.1,
            self.final_foam,
        );
        for s in Timed::ALL {
            let _ = writeln!(t, "  {:<15} {:8.3}", s.name(), per(self.times_ns[s as usize]));
        }
        let total: u64 = self.times_ns.iter().sum();
        let _ = writeln!(t, "  {:<15} {:8.3}\n\nframes each stage ran", "total", per(total));
        for (n, (name, _)) in self.ran.iter().zip(Stages::NAMED) {
            let _ = writeln!(t, "  {name:<17} {n}");
        }
        t
    }

    /// Writes [`RunSummary::text`] to `path`.
    pub fn write(&self, path: &Path) -> Result<()> {
        std::fs::write(path, self.text()).map_err(|e| Error::io(path, e))
    }
}
