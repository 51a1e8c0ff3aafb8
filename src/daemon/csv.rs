//! The per-tick CSV of the controller, and its size-bounded rotation.
//!
//! [`row`] formats one tick (pure); [`RotatingFile`] appends lines to `DIR/controller.csv`, and
//! when a line would take the file past `max_file_bytes` it renames `controller.csv.(k)` to
//! `.(k+1)` (dropping the oldest beyond `max_files`), moves the current file to
//! `controller.csv.1` and starts a new one with the header. The CSV never takes more than
//! `max_files * max_file_bytes` on disk. A write error stops the CSV (counted, logged once), never
//! the daemon. The writer task ([`run_writer`]) owns the file; it flushes at least every second
//! and when its channel closes (shutdown).

use std::fs::{self, File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use tokio::sync::mpsc;

use crate::core::Output;
use crate::types::{Attitude, Timed};

/// The CSV's columns.
pub const HEADER: &str = "time_s,phase,time_in_phase_s,link,armed,offboard,active,\
roll_rad,pitch_rad,yaw_rad,vn_mps,ve_mps,vd_mps,range_m,landed,n_attitude,n_velocity,n_range,n_observations,\
target_x_m,target_y_m,target_z_m,target_valid,target_age_s,marker,height_m,height_source,horizontal_error_m,\
boat_vn_mps,boat_ve_mps,boat_speed_mps,kp,ki,kd,beta_s,\
sp_vx_mps,sp_vy_mps,sp_vz_mps,sp_yaw_rate_radps,transition";

/// What one tick took in besides the core's output.
#[derive(Debug, Clone, Copy, Default)]
pub struct TickInputs {
    pub link: &'static str,
    pub armed: Option<bool>,
    pub offboard: bool,
    pub attitude: Option<Timed<Attitude>>,
    pub velocity_ned_mps: Option<[f64; 3]>,
    pub range_m: Option<f64>,
    pub landed: Option<bool>,
    pub n_attitude: usize,
    pub n_velocity: usize,
    pub n_range: usize,
    pub n_observations: usize,
}

fn f(v: Option<f64>) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:.4}"),
        _ => String::new(),
    }
}

fn b(v: Option<bool>) -> &'static str {
    match v {
        Some(true) => "1",
        Some(false) => "0",
        None => "",
    }
}

fn name<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_value(v).ok().and_then(|v| v.as_str().map(str::to_string)).unwrap_or_default()
}

/// One CSV line (with its newline) for a tick.
pub fn row(out: &Output, i: &TickInputs) -> String {
    let s = &out.status;
    let att = i.attitude.map(|a| a.value);
    let t = s.target_level_m;
    let bv = s.boat_velocity_ned_mps;
    let v = i.velocity_ned_mps;
    let sp = out.setpoint;
    let transition = out.transition.map(|t| format!("{}>{}:{}", name(&t.from), name(&t.to), name(&t.reason))).unwrap_or_default();
    let cols: Vec<String> = vec![
        format!("{:.3}", s.time_s),
        name(&out.phase),
        format!("{:.3}", s.time_in_phase_s),
        i.link.to_string(),
        b(i.armed).into(),
        b(Some(i.offboard)).into(),
        b(Some(out.active)).into(),
        f(att.map(|a| a.roll_rad)),
        f(att.map(|a| a.pitch_rad)),
        f(att.map(|a| a.yaw_rad)),
        f(v.map(|v| v[0])),
        f(v.map(|v| v[1])),
        f(v.map(|v| v[2])),
        f(i.range_m),
        b(i.landed).into(),
        i.n_attitude.to_string(),
        i.n_velocity.to_string(),
        i.n_range.to_string(),
        i.n_observations.to_string(),
        f(t.map(|t| t[0])),
        f(t.map(|t| t[1])),
        f(t.map(|t| t[2])),
        b(Some(s.target_valid)).into(),
        f(s.target_age_s),
        name(&s.marker),
        f(s.height_m),
        name(&s.height_source),
        f(s.horizontal_error_m),
        f(bv.map(|v| v[0])),
        f(bv.map(|v| v[1])),
        f(s.boat_speed_mps),
        f(Some(s.gains.kp)),
        f(Some(s.gains.ki)),
        f(Some(s.gains.kd)),
        f(Some(s.gains.beta_s)),
        f(Some(sp.velocity_level_mps[0])),
        f(Some(sp.velocity_level_mps[1])),
        f(Some(sp.velocity_level_mps[2])),
        f(Some(sp.yaw_rate_radps)),
        transition,
    ];
    let mut line = cols.join(",");
    line.push('\n');
    line
}

/// A size-bounded, rotated log file (see the module doc).
pub struct RotatingFile {
    dir: PathBuf,
    base: String,
    header: String,
    max_file_bytes: u64,
    max_files: u32,
    out: Option<BufWriter<File>>,
    size: u64,
    /// Rotations so far.
    pub rotations: u64,
}

impl RotatingFile {
    /// Opens (appends to) `dir/base`, creating `dir`; a new or empty file gets `header`.
    ///
    /// # Errors
    /// The I/O error of creating the directory or the file.
    pub fn open(dir: &Path, base: &str, header: &str, max_file_bytes: u64, max_files: u32) -> io::Result<Self> {
        fs::create_dir_all(dir)?;
        let mut me = Self {
            dir: dir.to_path_buf(),
            base: base.to_string(),
            header: format!("{header}\n"),
            max_file_bytes,
            max_files: max_files.max(1),
            out: None,
            size: 0,
            rotations: 0,
        };
        me.open_current()?;
        Ok(me)
    }

    fn path(&self, k: u32) -> PathBuf {
        if k == 0 {
            self.dir.join(&self.base)
        } else {
            self.dir.join(format!("{}.{k}", self.base))
        }
    }

    fn open_current(&mut self) -> io::Result<()> {
        let path = self.path(0);
        let file = OpenOptions::new().create(true).append(true).open(&path)?;
        self.size = file.metadata()?.len();
        let mut out = BufWriter::new(file);
        if self.size == 0 {
            out.write_all(self.header.as_bytes())?;
            self.size = self.header.len() as u64;
        }
        self.out = Some(out);
        Ok(())
    }

    fn rotate(&mut self) -> io::Result<()> {
        if let Some(mut out) = self.out.take() {
            out.flush()?;
        }
        // Oldest first: .(max-1) is dropped, .(k) → .(k+1), current → .1.
        let last = self.max_files - 1;
        if last == 0 {
            fs::remove_file(self.path(0)).or_else(ignore_missing)?;
        } else {
            fs::remove_file(self.path(last)).or_else(ignore_missing)?;
            for k in (0..last).rev() {
                if self.path(k).exists() {
                    fs::rename(self.path(k), self.path(k + 1))?;
                }
            }
        }
        self.rotations += 1;
        self.open_current()
    }

    /// Appends `line` (which ends with a newline), rotating first if it would not fit.
    ///
    /// # Errors
    /// The I/O error; the file is then closed and later writes fail with `BrokenPipe`.
    pub fn write_line(&mut self, line: &str) -> io::Result<()> {
        if self.out.is_none() {
            return Err(io::Error::new(io::ErrorKind::BrokenPipe, "the log file was closed after an error"));
        }
        if self.size + line.len() as u64 > self.max_file_bytes && self.size > self.header.len() as u64 {
            if let Err(e) = self.rotate() {
                self.out = None;
                return Err(e);
            }
        }
        let out = self.out.as_mut().expect("open");
        match out.write_all(line.as_bytes()) {
            Ok(()) => {
                self.size += line.len() as u64;
                Ok(())
            }
            Err(e) => {
                self.out = None;
                Err(e)
            }
        }
    }

    /// Pushes buffered lines to the file.
    ///
    /// # Errors
    /// The I/O error.
    pub fn flush(&mut self) -> io::Result<()> {
        match self.out.as_mut() {
            Some(out) => out.flush(),
            None => Ok(()),
        }
    }
}

fn ignore_missing(e: io::Error) -> io::Result<()> {
    if e.kind() == io::ErrorKind::NotFound {
        Ok(())
    } else {
        Err(e)
    }
}

/// The CSV writer task: writes every line it receives, flushes every second, and flushes and
/// returns when the channel closes (every sender dropped: the control loop ended).
pub async fn run_writer(mut file: RotatingFile, mut lines: mpsc::Receiver<String>) {
    let mut flush = tokio::time::interval(Duration::from_secs(1));
    flush.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut failed = false;
    loop {
        tokio::select! {
            line = lines.recv() => {
                let Some(line) = line else { break };
                if failed {
                    continue;
                }
                if let Err(e) = file.write_line(&line) {
                    tracing::error!("controller CSV: write failed, CSV stopped: {e}");
                    failed = true;
                }
            }
            _ = flush.tick() => {
                if !failed && file.flush().is_err() {
                    tracing::error!("controller CSV: flush failed, CSV stopped");
                    failed = true;
                }
            }
        }
    }
    let _ = file.flush();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_bounds_the_files() {
        let dir = std::env::temp_dir().join(format!("boatland-csv-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let mut f = RotatingFile::open(&dir, "c.csv", "a,b", 100, 3).unwrap();
        let line = "0123456789012345678\n"; // 20 bytes
        for _ in 0..40 {
            f.write_line(line).unwrap();
        }
        f.flush().unwrap();
        let mut names: Vec<_> = fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
        names.sort();
        assert_eq!(names, vec!["c.csv", "c.csv.1", "c.csv.2"]);
        for n in &names {
            let text = fs::read_to_string(dir.join(n)).unwrap();
            assert!(text.len() <= 100, "{n}: {}", text.len());
            assert!(text.starts_with("a,b\n"), "{n}");
        }
        assert!(f.rotations >= 9);
        // Reopening appends without a second header.
        drop(f);
        let mut f = RotatingFile::open(&dir, "c.csv", "a,b", 100, 3).unwrap();
        f.write_line("x\n").unwrap();
        f.flush().unwrap();
        let text = fs::read_to_string(dir.join("c.csv")).unwrap();
        assert_eq!(text.matches("a,b").count(), 1);
        fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn header_and_row_have_the_same_columns() {
        let out = crate::core::Controller::new(
            crate::config::ControllerConfig::default(),
            Box::new(crate::control::schedule::ConstantSchedule::new(crate::control::Gains::tuned_px4())),
        )
        .tick(&crate::types::Inputs {
            now_s: 1.0,
            attitude: &[],
            velocity_ned_mps: &[],
            position_ned_m: &[],
            range_m: &[],
            landed: None,
            observations: &[],
            command: None,
        });
        let r = row(&out, &TickInputs { link: "up", ..Default::default() });
        assert_eq!(r.trim_end().split(',').count(), HEADER.split(',').count(), "{r}");
    }
}
