//! A blocking client of the control socket (one JSON request line, one reply line): the CLI's,
//! the demo's and the tests'. Errors say what failed and where; the CLI turns them into its exit
//! codes.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::Value;

/// Whether a daemon answers on the socket at `path`. Its file appears at bind(2), a moment
/// before listen(2): a connect in between is refused as from a stale socket, so waiting for the
/// file alone is not enough (seen once under load).
pub fn listening(path: &Path) -> bool {
    UnixStream::connect(path).is_ok()
}

/// Why a request did not get a reply.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ClientError {
    /// No daemon at the path (no socket, or a stale one).
    #[error("{0}")]
    NotRunning(String),
    /// The socket is not ours to use.
    #[error("{0}")]
    PermissionDenied(String),
    /// Any other failure to connect, send or read, the connection closed, or no reply in time.
    #[error("{0}")]
    Io(String),
    /// A reply line that is not JSON.
    #[error("{0}")]
    BadReply(String),
}

/// A connection to the daemon's control socket.
pub struct Client {
    path: PathBuf,
    timeout: Duration,
    reader: BufReader<UnixStream>,
    writer: UnixStream,
}

impl Client {
    /// Connects to the socket at `path`; every read and write waits at most `timeout`.
    ///
    /// # Errors
    /// [`ClientError`] naming the path: not running, permission denied, or another I/O error.
    pub fn connect(path: &Path, timeout: Duration) -> Result<Self, ClientError> {
        let p = path.display();
        let stream = UnixStream::connect(path).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => ClientError::NotRunning(format!(
                "the daemon is not running: no control socket at {p} (start it with `boatland run` or `systemctl start boatland`)"
            )),
            std::io::ErrorKind::ConnectionRefused => ClientError::NotRunning(format!("the daemon is not running: nobody listens on {p} (a stale socket)")),
            std::io::ErrorKind::PermissionDenied => ClientError::PermissionDenied(format!(
                "permission denied on {p} (the socket is the daemon user's, or its socket.group's with mode 0660: join that group)"
            )),
            _ => ClientError::Io(format!("cannot connect to the daemon at {p}: {e}")),
        })?;
        stream.set_read_timeout(Some(timeout)).ok();
        stream.set_write_timeout(Some(timeout)).ok();
        let writer = stream.try_clone().map_err(|e| ClientError::Io(format!("control socket {p}: {e}")))?;
        Ok(Self { path: path.to_path_buf(), timeout, reader: BufReader::new(stream), writer })
    }

    /// Sends `req` and reads its reply.
    ///
    /// # Errors
    /// As [`Client::request_line`].
    pub fn request(&mut self, req: &Value) -> Result<Value, ClientError> {
        self.request_line(&req.to_string())
    }

    /// Sends one request line (a newline is added) and reads one reply line as JSON.
    ///
    /// # Errors
    /// [`ClientError::Io`] when sending or reading fails, the daemon closed the connection, or
    /// no reply came within the timeout; [`ClientError::BadReply`] for a reply that is not JSON.
    pub fn request_line(&mut self, line: &str) -> Result<Value, ClientError> {
        let p = self.path.display().to_string();
        let mut out = line.to_string();
        out.push('\n');
        self.writer.write_all(out.as_bytes()).map_err(|e| ClientError::Io(format!("sending to the daemon at {p}: {e}")))?;
        let mut reply = String::new();
        match self.reader.read_line(&mut reply) {
            Ok(0) => Err(ClientError::Io(format!("the daemon closed the connection ({p})"))),
            Ok(_) => serde_json::from_str(&reply).map_err(|e| ClientError::BadReply(format!("unreadable reply from the daemon: {e}"))),
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                Err(ClientError::Io(format!("timeout: no reply from the daemon within {:.0} s ({p})", self.timeout.as_secs_f64())))
            }
            Err(e) => Err(ClientError::Io(format!("reading from the daemon at {p}: {e}"))),
        }
    }
}
