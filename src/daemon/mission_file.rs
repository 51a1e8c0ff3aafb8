//! The mission file (`mission.state_file`): what a daemon killed or crashed in flight leaves its
//! successor. systemd restarts the daemon (`Restart=on-failure`, 2 s later); the new one reads
//! the file, and when the old one was flying a landing (Explore, Align or Land) and said so less
//! than `mission.reengage_window_s` ago, its supervisor treats the restart as an outage of ours
//! (`supervisor::Event::Restarted`): it enters OFFBOARD again once the vehicle is back in the
//! failsafe's Hold, armed, in the air and high enough, and the core restarts in Explore with the
//! boat's last track (`estimate::Track`), so that it chases where the boat has gone instead of
//! climbing blind.
//!
//! The file is JSON, rewritten (a temporary file renamed over it) on every phase change and once
//! a second while flying. Times are UNIX seconds: the daemons' monotonic clocks start afresh.
//! Assumption: the wall clock does not step between the two processes (a step makes the file
//! look older or newer by as much; older only refuses the resume).
//!
//! Safety: written with mode 0600 without following a symbolic link at its path; read only when
//! it is a regular file of the daemon's own user, at most [`MAX_BYTES`]; anything else is a clear
//! error and no resume.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::estimate::Track;

/// The file's format version.
pub const VERSION: u32 = 1;
/// A mission file longer than this is refused, bytes.
pub const MAX_BYTES: u64 = 16 * 1024;

/// The boat's track with its capture time in UNIX seconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackUnix {
    pub capture_unix_s: f64,
    pub relative_ned_m: [f64; 3],
    pub position_ned_m: [f64; 3],
    pub ground_velocity_ned_mps: [f64; 2],
}

impl TrackUnix {
    /// `track` (on the clock where now is `now_s`) with its time in UNIX seconds (now `now_unix_s`).
    pub fn from_track(track: &Track, now_s: f64, now_unix_s: f64) -> Self {
        Self {
            capture_unix_s: now_unix_s - (now_s - track.time_s),
            relative_ned_m: track.relative_ned_m,
            position_ned_m: track.position_ned_m,
            ground_velocity_ned_mps: track.ground_velocity_ned_mps,
        }
    }

    /// Back on a clock where now is `now_s` (now `now_unix_s` in UNIX seconds).
    pub fn to_track(&self, now_s: f64, now_unix_s: f64) -> Track {
        Track {
            time_s: now_s - (now_unix_s - self.capture_unix_s),
            relative_ned_m: self.relative_ned_m,
            position_ned_m: self.position_ned_m,
            ground_velocity_ned_mps: self.ground_velocity_ned_mps,
        }
    }
}

/// The file's content.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MissionFile {
    pub version: u32,
    /// The core's phase in flight (`explore`, `align`, `land`) or not.
    pub flying: bool,
    /// The core's phase, in words (for a reader).
    pub phase: String,
    /// When it was written, UNIX s.
    pub written_unix_s: f64,
    /// How many times this landing was resumed after a restart already.
    pub resumes: u32,
    /// The boat's last track, if the estimator had one.
    pub track: Option<TrackUnix>,
}

/// Now in UNIX seconds (0 if the clock is before 1970).
pub fn unix_now_s() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

/// Why a mission file could not be read or written, naming the path.
#[derive(Debug, thiserror::Error)]
#[error("mission file {path}: {what}")]
pub struct MissionFileError {
    pub path: PathBuf,
    pub what: String,
}

fn error(path: &Path, what: impl Into<String>) -> MissionFileError {
    MissionFileError { path: path.to_path_buf(), what: what.into() }
}

/// Writes `file` to `path` (its directory must exist): a temporary file beside it, opened
/// without following a link and with mode 0600, renamed over `path`.
///
/// # Errors
/// Any I/O failure, naming the path.
pub fn write(path: &Path, file: &MissionFile) -> Result<(), MissionFileError> {
    use std::os::unix::fs::OpenOptionsExt;
    let text = serde_json::to_vec(file).map_err(|e| error(path, format!("cannot encode: {e}")))?;
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .custom_flags(libc::O_NOFOLLOW)
        .open(&tmp)
        .map_err(|e| error(&tmp, format!("cannot create: {e}")))?;
    f.write_all(&text).map_err(|e| error(&tmp, format!("cannot write: {e}")))?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(|e| error(path, format!("cannot rename {} over it: {e}", tmp.display())))
}

/// Reads the file at `path`: `None` when there is none.
///
/// # Errors
/// A symbolic link, not a regular file, not the daemon user's, too long, not valid JSON of this
/// version: each named.
pub fn read(path: &Path) -> Result<Option<MissionFile>, MissionFileError> {
    use std::io::Read;
    use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
    let meta = match std::fs::symlink_metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(error(path, format!("cannot read: {e}"))),
    };
    if meta.file_type().is_symlink() {
        return Err(error(path, "is a symbolic link: not followed"));
    }
    if !meta.file_type().is_file() {
        return Err(error(path, "is not a regular file"));
    }
    let uid = super::procfs::own_uid().map_err(|e| error(path, format!("cannot read the daemon's user id: {e}")))?;
    if meta.uid() != uid {
        return Err(error(path, format!("belongs to uid {}, not to the daemon's user (uid {uid})", meta.uid())));
    }
    if meta.len() > MAX_BYTES {
        return Err(error(path, format!("is {} bytes, more than {MAX_BYTES}", meta.len())));
    }
    let mut text = Vec::new();
    std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NOFOLLOW)
        .open(path)
        .and_then(|f| f.take(MAX_BYTES + 1).read_to_end(&mut text))
        .map_err(|e| error(path, format!("cannot read: {e}")))?;
    let file: MissionFile = serde_json::from_slice(&text).map_err(|e| error(path, format!("not a mission file: {e}")))?;
    if file.version != VERSION {
        return Err(error(path, format!("version {} (this daemon reads {VERSION})", file.version)));
    }
    Ok(Some(file))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh directory, removed on drop.
    struct Dir(PathBuf);
    impl Dir {
        fn path(&self) -> &Path {
            &self.0
        }
    }
    impl Drop for Dir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
    fn dir() -> Dir {
        static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let p = std::env::temp_dir().join(format!("boatland-mission-file-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir(&p).unwrap();
        Dir(p)
    }

    fn sample() -> MissionFile {
        MissionFile {
            version: VERSION,
            flying: true,
            phase: "land".into(),
            written_unix_s: 1.8e9,
            resumes: 1,
            track: Some(TrackUnix { capture_unix_s: 1.8e9 - 0.1, relative_ned_m: [1.0, 2.0, 3.0], position_ned_m: [4.0, 5.0, -6.0], ground_velocity_ned_mps: [1.0, 0.0] }),
        }
    }

    #[test]
    fn writes_and_reads_back_owner_only() {
        use std::os::unix::fs::PermissionsExt;
        let d = dir();
        let p = d.path().join("mission.json");
        assert!(read(&p).unwrap().is_none());
        write(&p, &sample()).unwrap();
        assert_eq!(read(&p).unwrap(), Some(sample()));
        assert_eq!(std::fs::metadata(&p).unwrap().permissions().mode() & 0o777, 0o600);
        // Rewritten in place.
        let f = MissionFile { flying: false, phase: "touchdown".into(), ..sample() };
        write(&p, &f).unwrap();
        assert_eq!(read(&p).unwrap(), Some(f));
    }

    #[test]
    fn refuses_links_garbage_and_other_versions() {
        let d = dir();
        let target = d.path().join("elsewhere");
        write(&target, &sample()).unwrap();
        let link = d.path().join("mission.json");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        let e = read(&link).unwrap_err().to_string();
        assert!(e.contains("symbolic link") && e.contains("mission.json"), "{e}");
        // The temporary file is not followed either: a planted link there fails the write.
        std::fs::remove_file(&link).unwrap();
        let tmp = d.path().join("mission.json.tmp");
        std::os::unix::fs::symlink(&target, &tmp).unwrap();
        assert!(write(&link, &sample()).is_err());
        assert_eq!(read(&target).unwrap(), Some(sample()), "the link's target is untouched");
        std::fs::remove_file(&tmp).unwrap();
        for (text, what) in [("{", "not a mission file"), ("{\"version\":1}", "not a mission file"), ("[]", "not a mission file")] {
            std::fs::write(&link, text).unwrap();
            let e = read(&link).unwrap_err().to_string();
            assert!(e.contains(what), "{text}: {e}");
        }
        let v2 = serde_json::to_string(&MissionFile { version: 2, ..sample() }).unwrap();
        std::fs::write(&link, v2).unwrap();
        assert!(read(&link).unwrap_err().to_string().contains("version 2"));
        std::fs::write(&link, vec![b' '; (MAX_BYTES + 1) as usize]).unwrap();
        assert!(read(&link).unwrap_err().to_string().contains("more than"));
        std::fs::create_dir(d.path().join("adir")).unwrap();
        assert!(read(&d.path().join("adir")).unwrap_err().to_string().contains("not a regular file"));
    }

    #[test]
    fn a_track_crosses_the_clocks() {
        let t = Track { time_s: 99.5, relative_ned_m: [1.0, 2.0, 3.0], position_ned_m: [4.0, 5.0, -6.0], ground_velocity_ned_mps: [1.0, 0.5] };
        // Captured 0.5 s before the old daemon's now (100 s, UNIX 1000); the new one's now is
        // 3 s (UNIX 1004): 4.5 s ago, at -1.5 s on the new clock.
        let u = TrackUnix::from_track(&t, 100.0, 1000.0);
        assert_eq!(u.capture_unix_s, 999.5);
        let back = u.to_track(3.0, 1004.0);
        assert_eq!(back, Track { time_s: -1.5, ..t });
    }
}
