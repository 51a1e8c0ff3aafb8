//! `.tlog` recording: every frame sent and received, each preceded by an 8-byte big-endian
//! timestamp in microseconds since the UNIX epoch — the format pymavlink's `mavutil` (and so
//! `mavlogdump.py`, MAVProxy, MAVExplorer) reads.
//!
//! Wall-clock time on purpose: a log is read against other logs and videos, not the daemon's
//! monotonic clock. Recording is best effort: a write error (disk full) is counted and stops the
//! recording; it never stops the link.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

/// An open `.tlog` file.
pub struct TlogWriter {
    out: Option<BufWriter<File>>,
    /// Frames written.
    pub frames: u64,
    /// Write errors (after the first, recording stops).
    pub errors: u64,
}

impl TlogWriter {
    /// Creates (truncates) `path`.
    ///
    /// # Errors
    /// The I/O error of creating the file.
    pub fn create(path: &Path) -> io::Result<Self> {
        Ok(Self { out: Some(BufWriter::new(File::create(path)?)), frames: 0, errors: 0 })
    }

    /// Appends one frame stamped with the current wall-clock time.
    pub fn write_frame(&mut self, frame: &[u8]) {
        let usec = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_micros() as u64).unwrap_or(0);
        self.write_frame_at(usec, frame);
    }

    /// Appends one frame with an explicit timestamp (µs since the UNIX epoch).
    pub fn write_frame_at(&mut self, usec: u64, frame: &[u8]) {
        let Some(out) = self.out.as_mut() else { return };
        let r = out.write_all(&usec.to_be_bytes()).and_then(|_| out.write_all(frame));
        match r {
            Ok(()) => self.frames += 1,
            Err(_) => {
                self.errors += 1;
                self.out = None;
            }
        }
    }

    /// Pushes buffered frames to the file (the receive task calls this every tick, so a reader
    /// following the file lags at most that long).
    pub fn flush(&mut self) {
        if let Some(out) = self.out.as_mut() {
            if out.flush().is_err() {
                self.errors += 1;
                self.out = None;
            }
        }
    }
}

impl Drop for TlogWriter {
    fn drop(&mut self) {
        self.flush();
    }
}
