//! The control socket: a Unix stream socket speaking line-delimited JSON, one reply line per
//! request line, on one connection as many requests as the client likes.
//!
//! Requests (`cmd` is required; other keys only where listed):
//! ```text
//! {"cmd":"arm"}                 arm (MAV_CMD_COMPONENT_ARM_DISARM 1)
//! {"cmd":"disarm"}              disarm
//! {"cmd":"takeoff","alt_m":4.0} NAV_TAKEOFF to alt_m (optional, default mission.takeoff_alt_m); the
//!                               reply comes once the vehicle has climbed (half of alt_m, at most 1 m)
//! {"cmd":"land"}                start the landing mission: OFFBOARD, then Explore → Align → Land
//! {"cmd":"abort"}               stop the mission, hand the vehicle to the autopilot's hold
//! {"cmd":"status"}              the daemon's status (see `DaemonStatus`)
//! ```
//! Replies: `{"ok":true,"message":"..."}` (status: `{"ok":true,"status":{...}}`), or
//! `{"ok":false,"error":"..."}` — for a refusal by the autopilot the error says which command and
//! why (`arm refused by the autopilot (TEMPORARILY_REJECTED)`). A malformed line, an unknown
//! command or key, or a line longer than [`MAX_LINE`] bytes get an error reply and the
//! connection goes on (an over-long line is skipped up to its newline).
//!
//! One task per connection, at most `socket.max_clients` at once; they end on shutdown, or after
//! `socket.idle_timeout_s` without a request. Beyond the limit a connection's first request is
//! still read: `abort` is served, anything else refused. A key given twice in a request is an
//! error.

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use serde_json::{json, Map, Value};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::{UnixListener, UnixStream};
use tokio::sync::{mpsc, oneshot, watch, Semaphore};

use crate::link::companion::{self, describe};
use crate::link::{px4, CommandOutcome, LinkHandle, LinkStatus};
use crate::types::MissionCommand;

use super::config::{DaemonConfig, TakeoffAltitude};
use super::status::DaemonStatus;
use super::{DaemonError, MissionRequest};

/// How long a connection over `socket.max_clients` may take to send its one request.
const OVER_LIMIT_WAIT: Duration = Duration::from_secs(2);

/// Longest request line accepted, bytes.
pub const MAX_LINE: usize = 4096;

/// How long a `land` or `abort` (from the socket or the ground station) may wait for the control
/// loop's answer (OFFBOARD entry with retries takes up to about 8 s).
pub(crate) const MISSION_REPLY_TIMEOUT: Duration = Duration::from_secs(30);

/// The group id of `group`: a number, or a name looked up in `/etc/group`.
fn group_id(group: &str) -> Result<u32, String> {
    if let Ok(gid) = group.parse::<u32>() {
        return Ok(gid);
    }
    let text = std::fs::read_to_string("/etc/group").map_err(|e| format!("cannot read /etc/group: {e}"))?;
    text.lines()
        .filter_map(|l| {
            let mut f = l.split(':');
            let name = f.next()?;
            let gid = f.nth(1)?.parse::<u32>().ok()?;
            (name == group).then_some(gid)
        })
        .next()
        .ok_or_else(|| format!("no group {group:?} in /etc/group"))
}


/// Binds the socket: creates the parent directory (it must then be the daemon user's own and
/// not a symbolic link), replaces a stale socket file, refuses a live one or a symbolic link,
/// sets mode 0600, or 0660 and the group with `group`.
///
/// # Errors
/// [`DaemonError::Socket`] naming the path.
pub fn bind(path: &Path, group: Option<&str>) -> Result<UnixListener, DaemonError> {
    use std::os::unix::fs::MetadataExt;
    let err = |what: &str, e: std::io::Error| DaemonError::Socket { path: path.to_path_buf(), what: what.to_string(), source: e };
    let denied = |what: String| err(&what, std::io::Error::new(std::io::ErrorKind::PermissionDenied, "refused"));
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| err("cannot create its directory", e))?;
        let meta = std::fs::symlink_metadata(parent).map_err(|e| err("cannot read its directory", e))?;
        if meta.file_type().is_symlink() {
            return Err(denied(format!("its directory {} is a symbolic link", parent.display())));
        }
        let uid = super::procfs::own_uid().map_err(|e| err("cannot read the daemon's user id", e))?;
        if meta.uid() != uid {
            return Err(denied(format!(
                "its directory {} belongs to uid {}, not to the daemon's user (uid {uid}): another user could replace the socket",
                parent.display(),
                meta.uid()
            )));
        }
        if meta.mode() & 0o022 != 0 && meta.mode() & 0o1000 == 0 {
            return Err(denied(format!("its directory {} is writable by others (mode {:o})", parent.display(), meta.mode() & 0o7777)));
        }
    }
    if let Ok(meta) = std::fs::symlink_metadata(path) {
        if meta.file_type().is_symlink() {
            return Err(denied("the socket path is a symbolic link".into()));
        }
        if std::os::unix::net::UnixStream::connect(path).is_ok() {
            return Err(err(
                "another daemon is listening there",
                std::io::Error::new(std::io::ErrorKind::AddrInUse, "socket in use"),
            ));
        }
        std::fs::remove_file(path).map_err(|e| err("cannot remove the stale socket", e))?;
    }
    let gid = group.map(group_id).transpose().map_err(|e| denied(format!("socket.group: {e}")))?;
    let listener = UnixListener::bind(path).map_err(|e| err("cannot bind", e))?;
    let mode = if gid.is_some() { 0o660 } else { 0o600 };
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).map_err(|e| err(&format!("cannot set mode {mode:o}"), e))?;
    if let Some(gid) = gid {
        std::os::unix::fs::chown(path, None, Some(gid)).map_err(|e| err(&format!("cannot give it to group {gid}"), e))?;
    }
    Ok(listener)
}

/// What a connection needs.
#[derive(Clone)]
pub(crate) struct Shared {
    pub link: LinkHandle,
    pub config: Arc<DaemonConfig>,
    pub status: watch::Receiver<DaemonStatus>,
    pub mission: mpsc::Sender<MissionRequest>,
    pub amsl_m: watch::Receiver<Option<f64>>,
}

/// Accepts connections until `shutdown` turns true; then removes the socket file.
pub(crate) async fn serve(listener: UnixListener, path: PathBuf, shared: Shared, shutdown: watch::Receiver<bool>) {
    let limit = Arc::new(Semaphore::new(shared.config.socket.max_clients));
    let mut connections = tokio::task::JoinSet::new();
    let mut stop = shutdown.clone();
    loop {
        tokio::select! {
            _ = super::stopped(&mut stop) => break,
            accepted = listener.accept() => match accepted {
                Ok((stream, _)) => match Arc::clone(&limit).try_acquire_owned() {
                    Ok(permit) => {
                        let shared = shared.clone();
                        let shutdown = shutdown.clone();
                        connections.spawn(async move {
                            connection(stream, shared, shutdown).await;
                            drop(permit);
                        });
                    }
                    Err(_) => {
                        // Over the limit, one request is still read: `abort` is always served
                        // (idle clients once locked it out: issue 12), anything else refused.
                        let shared = shared.clone();
                        connections.spawn(async move { over_the_limit(stream, &shared).await });
                    }
                },
                Err(e) => {
                    tracing::warn!("control socket: accept failed: {e}");
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            },
            Some(_) = connections.join_next(), if !connections.is_empty() => {}
        }
    }
    connections.shutdown().await;
    drop(listener);
    let _ = std::fs::remove_file(&path);
}

/// Reads one line of at most [`MAX_LINE`] bytes. `Ok(None)` at end of stream; `Ok(Some(Err(n)))`
/// for an over-long line (skipped through its newline).
async fn read_line(reader: &mut BufReader<tokio::net::unix::OwnedReadHalf>) -> std::io::Result<Option<Result<String, usize>>> {
    let mut buf = Vec::new();
    let n = (&mut *reader).take(MAX_LINE as u64 + 1).read_until(b'\n', &mut buf).await?;
    if n == 0 {
        return Ok(None);
    }
    if buf.last() != Some(&b'\n') && buf.len() > MAX_LINE {
        // Skip the rest of the line.
        let mut total = buf.len();
        loop {
            let mut rest = Vec::new();
            let m = (&mut *reader).take(65_536).read_until(b'\n', &mut rest).await?;
            total += m;
            if m == 0 || rest.last() == Some(&b'\n') {
                break;
            }
        }
        return Ok(Some(Err(total)));
    }
    Ok(Some(Ok(String::from_utf8_lossy(&buf).trim().to_string())))
}

/// A connection beyond `socket.max_clients`: its first request, if it comes within
/// [`OVER_LIMIT_WAIT`], is answered when it is `abort` and refused otherwise; then it is closed.
async fn over_the_limit(stream: UnixStream, shared: &Shared) {
    let (read, mut write) = stream.into_split();
    let mut reader = BufReader::new(read);
    let reply = match tokio::time::timeout(OVER_LIMIT_WAIT, read_line(&mut reader)).await {
        Ok(Ok(Some(Ok(l)))) if parse(&l) == Ok(Request::Abort) => handle(&l, shared).await,
        _ => reply_err(&format!("too many clients connected (socket.max_clients {}); only abort is served; try again", shared.config.socket.max_clients)),
    };
    let _ = write.write_all(reply.as_bytes()).await;
}

async fn connection(stream: UnixStream, shared: Shared, mut shutdown: watch::Receiver<bool>) {
    let (read, mut write) = stream.into_split();
    let mut reader = BufReader::new(read);
    let idle = Duration::from_secs_f64(shared.config.socket.idle_timeout_s);
    loop {
        let line = tokio::select! {
            _ = super::stopped(&mut shutdown) => return,
            line = read_line(&mut reader) => line,
            _ = tokio::time::sleep(idle) => {
                let bye = reply_err(&format!("no request for {} s (socket.idle_timeout_s): closing", shared.config.socket.idle_timeout_s));
                let _ = write.write_all(bye.as_bytes()).await;
                return;
            }
        };
        let reply = match line {
            Ok(None) | Err(_) => return,
            Ok(Some(Err(n))) => reply_err(&format!("request too long ({n} bytes; at most {MAX_LINE})")),
            Ok(Some(Ok(l))) if l.is_empty() => continue,
            Ok(Some(Ok(l))) => handle(&l, &shared).await,
        };
        if write.write_all(reply.as_bytes()).await.is_err() {
            return;
        }
    }
}

fn reply_err(error: &str) -> String {
    let mut s = json!({"ok": false, "error": error}).to_string();
    s.push('\n');
    s
}

fn reply_ok(fields: Map<String, Value>) -> String {
    let mut m = Map::new();
    m.insert("ok".into(), Value::Bool(true));
    m.extend(fields);
    let mut s = Value::Object(m).to_string();
    s.push('\n');
    s
}

fn message(text: impl Into<String>) -> Map<String, Value> {
    let mut m = Map::new();
    m.insert("message".into(), Value::String(text.into()));
    m
}

/// A parsed request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Request {
    Arm,
    Disarm,
    Takeoff { alt_m: Option<f64> },
    Land,
    Abort,
    Status,
}

/// Parses one request line.
///
/// A JSON object whose keys are all different (serde_json's `Map` keeps the last of two).
struct UniqueKeys(Map<String, Value>);

impl<'de> serde::Deserialize<'de> for UniqueKeys {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = UniqueKeys;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a JSON object like {\"cmd\":\"status\"}")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, mut a: A) -> Result<UniqueKeys, A::Error> {
                let mut m = Map::new();
                while let Some((k, v)) = a.next_entry::<String, Value>()? {
                    if m.contains_key(&k) {
                        return Err(serde::de::Error::custom(format!("key {k:?} given twice")));
                    }
                    m.insert(k, v);
                }
                Ok(UniqueKeys(m))
            }
        }
        d.deserialize_map(V)
    }
}

/// # Errors
/// The reply's error text: malformed JSON, not an object, a key given twice, no `cmd`, an
/// unknown command or key.
pub fn parse(line: &str) -> Result<Request, String> {
    // A key given twice is refused, not settled by the last one: `{"cmd":"status","cmd":"arm"}`
    // once armed the vehicle (issue 12).
    let UniqueKeys(obj) = serde_json::from_str(line).map_err(|e| {
        if e.is_data() {
            format!("malformed request: {e}")
        } else {
            format!("malformed request (expected one JSON object per line): {e}")
        }
    })?;
    let cmd = match obj.get("cmd") {
        Some(Value::String(s)) => s.as_str(),
        Some(_) => return Err("\"cmd\" must be a string".into()),
        None => return Err("missing \"cmd\" (expected one of arm, disarm, takeoff, land, abort, status)".into()),
    };
    let allowed: &[&str] = if cmd == "takeoff" { &["cmd", "alt_m"] } else { &["cmd"] };
    if let Some(k) = obj.keys().find(|k| !allowed.contains(&k.as_str())) {
        return Err(format!("unknown key {k:?} for \"{cmd}\""));
    }
    Ok(match cmd {
        "arm" => Request::Arm,
        "disarm" => Request::Disarm,
        "takeoff" => {
            let alt_m = match obj.get("alt_m") {
                None | Some(Value::Null) => None,
                Some(Value::Number(n)) => Some(n.as_f64().unwrap_or(f64::NAN)),
                Some(_) => return Err("\"alt_m\" must be a number (metres)".into()),
            };
            Request::Takeoff { alt_m }
        }
        "land" => Request::Land,
        "abort" => Request::Abort,
        "status" => Request::Status,
        other => return Err(format!("unknown command {other:?} (expected one of arm, disarm, takeoff, land, abort, status)")),
    })
}

fn link_ready(shared: &Shared) -> Result<(), String> {
    match shared.link.state().borrow().link {
        LinkStatus::Up => Ok(()),
        LinkStatus::Waiting => Err(format!("the autopilot is not connected yet (no heartbeat on {})", shared.config.link.address)),
        LinkStatus::Lost => Err(format!("the link to the autopilot is lost (no heartbeat on {})", shared.config.link.address)),
    }
}

async fn command(shared: &Shared, what: &str, cmd: crate::link::Command) -> String {
    match run_command(shared, what, cmd).await {
        Ok(()) => reply_ok(message(format!("{what}: accepted"))),
        Err(text) => reply_err(&text),
    }
}

/// Sends `cmd` and judges its outcome; `Err` is the reply's error text.
async fn run_command(shared: &Shared, what: &str, cmd: crate::link::Command) -> Result<(), String> {
    link_ready(shared).map_err(|e| format!("{what}: {e}"))?;
    match shared.link.command(cmd).await {
        Ok(CommandOutcome::Accepted) => {
            tracing::info!("{what}: accepted by the autopilot");
            Ok(())
        }
        Ok(o @ CommandOutcome::Refused { .. }) => {
            let text = format!("{what} refused by the autopilot: {}", describe(&o));
            tracing::warn!("{text}");
            Err(text)
        }
        Ok(o @ CommandOutcome::TimedOut { .. }) => {
            let text = format!("{what}: timeout, {}", describe(&o));
            tracing::warn!("{text}");
            Err(text)
        }
        Err(e) => Err(format!("{what}: {e}")),
    }
}

/// How long `takeoff` waits for the climb after the autopilot accepted (PX4 SIH: spool-up 1 s,
/// then the take-off ramp; 8–11 s from the ground to a 4 m hover, AUTOPILOTS.md).
const TAKEOFF_CLIMB_TIMEOUT: Duration = Duration::from_secs(20);

/// The climb that makes a take-off real: half the height asked, at most 1 m, m.
fn climb_needed_m(alt_m: f64) -> f64 {
    (0.5 * alt_m).min(1.0)
}

/// Waits until the vehicle has climbed [`climb_needed_m`] above where it was when `takeoff`
/// was sent (LOCAL_POSITION_NED), while armed. An ACCEPTED take-off proves nothing: PX4 accepts
/// a param7 below its altitude AMSL, stays on the ground ("Already higher than takeoff
/// altitude") and disarms itself 10 s later (AUTOPILOTS.md).
async fn climbed(shared: &Shared, start_z: Option<f64>, alt_m: f64) -> Result<String, String> {
    let need = climb_needed_m(alt_m);
    // Armed comes with the 1 Hz heartbeat: only one newer than the command can say "disarmed".
    let t0 = tokio::time::Instant::now();
    let mut state = shared.link.state();
    let mut start_z = start_z;
    let wait = async {
        loop {
            {
                let s = state.borrow_and_update();
                let fresh_heartbeat = s.heartbeat.as_ref().is_some_and(|h| h.received > t0);
                if fresh_heartbeat && s.armed == Some(false) {
                    return Err("the vehicle disarmed without climbing (with PX4, param7 is read above sea level: \
                                check mission.takeoff_altitude)"
                        .to_string());
                }
                if let Some(z) = s.position_ned_m.map(|p| p.value.z) {
                    let z0 = *start_z.get_or_insert(z);
                    if z0 - z >= need {
                        return Ok(format!("climbing ({:.1} m up after {:.1} s)", z0 - z, t0.elapsed().as_secs_f64()));
                    }
                }
            }
            if state.changed().await.is_err() {
                return Err("the link closed".to_string());
            }
        }
    };
    match tokio::time::timeout(TAKEOFF_CLIMB_TIMEOUT, wait).await {
        Ok(r) => r,
        Err(_) => Err(format!(
            "the vehicle has not climbed {need:.1} m within {:.0} s (with PX4, param7 is read above sea level: \
             check mission.takeoff_altitude; no LOCAL_POSITION_NED counts as no climb)",
            TAKEOFF_CLIMB_TIMEOUT.as_secs_f64()
        )),
    }
}

async fn mission(shared: &Shared, cmd: MissionCommand) -> String {
    let (tx, rx) = oneshot::channel();
    if shared.mission.send(MissionRequest { command: cmd, reply: tx }).await.is_err() {
        return reply_err("the daemon is shutting down");
    }
    match tokio::time::timeout(MISSION_REPLY_TIMEOUT, rx).await {
        Ok(Ok(Ok(text))) => reply_ok(message(text)),
        Ok(Ok(Err(text))) => reply_err(&text),
        Ok(Err(_)) => reply_err("the daemon is shutting down"),
        Err(_) => reply_err("timeout: the control loop did not answer"),
    }
}

/// Handles one request line and returns the reply line.
pub(crate) async fn handle(line: &str, shared: &Shared) -> String {
    let req = match parse(line) {
        Ok(r) => r,
        Err(e) => return reply_err(&e),
    };
    match req {
        Request::Status => {
            let status = shared.status.borrow().clone();
            let mut m = Map::new();
            m.insert("status".into(), serde_json::to_value(&status).unwrap_or(Value::Null));
            reply_ok(m)
        }
        Request::Arm => command(shared, "arm", px4::arm(true, false)).await,
        Request::Disarm => command(shared, "disarm", px4::arm(false, false)).await,
        Request::Takeoff { alt_m } => {
            let m = &shared.config.mission;
            let alt = alt_m.unwrap_or(m.takeoff_alt_m);
            if !(alt.is_finite() && (0.5..=100.0).contains(&alt)) {
                return reply_err(&format!("takeoff: alt_m = {alt}: must be within 0.5..=100 m"));
            }
            if shared.status.borrow().phase.is_flying() {
                return reply_err("takeoff: the landing mission is running; abort it first");
            }
            let param7 = match m.takeoff_altitude {
                TakeoffAltitude::Relative => alt,
                TakeoffAltitude::Amsl => match *shared.amsl_m.borrow() {
                    Some(amsl) => amsl + alt,
                    None => {
                        return reply_err(
                            "takeoff: no altitude AMSL from the autopilot yet (GLOBAL_POSITION_INT); \
                             with an autopilot that reads param7 as a height set mission.takeoff_altitude = \"relative\"",
                        )
                    }
                },
            };
            let what = format!("takeoff to {alt} m");
            let start_z = shared.link.state().borrow().position_ned_m.map(|p| p.value.z);
            if let Err(text) = run_command(shared, &what, companion::takeoff(param7)).await {
                // A lost ack: the autopilot took an earlier attempt, and refuses the re-send now
                // that the vehicle is off the ground (the mock, on 30 % loss). Its mode says so.
                let taking_off = {
                    let s = shared.link.state();
                    let s = s.borrow();
                    s.armed == Some(true) && s.px4_mode == Some(crate::link::Px4Mode::TAKEOFF)
                };
                if !taking_off {
                    return reply_err(&text);
                }
                tracing::info!("{what}: the autopilot is in AUTO.TAKEOFF: an earlier attempt was taken ({text})");
            }
            match climbed(shared, start_z, alt).await {
                Ok(text) => {
                    tracing::info!("{what}: {text}");
                    reply_ok(message(format!("{what}: accepted; {text}")))
                }
                Err(text) => {
                    let text = format!("{what}: accepted, but {text}");
                    tracing::warn!("{text}");
                    reply_err(&text)
                }
            }
        }
        Request::Land => mission(shared, MissionCommand::Start).await,
        Request::Abort => mission(shared, MissionCommand::Abort).await,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests() {
        assert_eq!(parse(r#"{"cmd":"arm"}"#), Ok(Request::Arm));
        assert_eq!(parse(r#"{"cmd":"takeoff","alt_m":4.5}"#), Ok(Request::Takeoff { alt_m: Some(4.5) }));
        assert_eq!(parse(r#"{"cmd":"takeoff"}"#), Ok(Request::Takeoff { alt_m: None }));
        assert!(parse("{nope").unwrap_err().starts_with("malformed request"));
        assert!(parse("[1]").unwrap_err().starts_with("malformed request"));
        assert!(parse(r#"{"cmd":"fly"}"#).unwrap_err().starts_with("unknown command \"fly\""));
        assert!(parse(r#"{"cmd":"arm","force":true}"#).unwrap_err().starts_with("unknown key \"force\""));
        assert!(parse(r#"{"cmd":"takeoff","alt_m":"high"}"#).unwrap_err().contains("must be a number"));
        assert!(parse(r#"{}"#).unwrap_err().starts_with("missing \"cmd\""));
        let e = parse(r#"{"cmd":"status","cmd":"arm"}"#).unwrap_err();
        assert!(e.contains("key \"cmd\" given twice"), "{e}");
        assert!(parse(r#"{"cmd":"takeoff","alt_m":3,"alt_m":40}"#).unwrap_err().contains("given twice"));
    }
}
