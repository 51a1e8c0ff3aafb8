//! Shared by the hil tests: the mock as a real process, a link to it, a child's stdout as lines,
//! bounded waits.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use boatland::link::{Link, LinkConfig, LinkHandle, VehicleState};

/// A child's stdout (piped), line by line on a channel, read by a thread of its own until the
/// pipe closes or the receiver is dropped.
pub fn stdout_lines(child: &mut Child) -> mpsc::Receiver<String> {
    let stdout = child.stdout.take().expect("the child's stdout is piped");
    let (tx, lines) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    lines
}

/// The mock autopilot process; killed when dropped.
pub struct MockProcess {
    child: Child,
    pub addr: SocketAddr,
    lines: mpsc::Receiver<String>,
}

impl MockProcess {
    /// `boatland-sim autopilot --listen udpin:127.0.0.1:0 ARGS...`
    pub fn spawn(args: &[&str]) -> MockProcess {
        Self::spawn_listen("udpin:127.0.0.1:0", args)
    }

    pub fn spawn_listen(listen: &str, args: &[&str]) -> MockProcess {
        let mut child = Command::new(env!("CARGO_BIN_EXE_boatland-sim"))
            .args(["autopilot", "--listen", listen])
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawning boatland-sim autopilot");
        let lines = stdout_lines(&mut child);
        let first = lines.recv_timeout(Duration::from_secs(20)).expect("the mock prints `listening ADDRESS`");
        let addr = first
            .strip_prefix("listening ")
            .and_then(|a| a.parse().ok())
            .unwrap_or_else(|| "127.0.0.1:0".parse().unwrap());
        MockProcess { child, addr, lines }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// SIGTERM, wait (bounded), and the final summary line as JSON.
    pub fn terminate(mut self) -> serde_json::Value {
        let _ = Command::new("kill").args(["-TERM", &self.child.id().to_string()]).status();
        let mut last = None;
        while let Ok(l) = self.lines.recv_timeout(Duration::from_secs(10)) {
            last = Some(l);
        }
        let _ = self.child.wait();
        serde_json::from_str(&last.expect("a summary line at exit")).expect("summary JSON")
    }

    /// SIGKILL: the autopilot goes silent at once.
    pub fn kill(mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for MockProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A link to the mock at `addr` (udpout, as a companion to PX4 SITL's port).
pub async fn link_to(addr: SocketAddr, tune: impl FnOnce(&mut LinkConfig)) -> Link {
    let mut cfg = LinkConfig::new(format!("udpout:{addr}").parse().unwrap());
    cfg.command.ack_timeout = Duration::from_millis(500);
    cfg.command.retries = 1;
    tune(&mut cfg);
    Link::connect(cfg).await.expect("link")
}

/// Waits (bounded) for the state to satisfy `pred`.
pub async fn wait_state(link: &LinkHandle, what: &str, limit: Duration, pred: impl FnMut(&VehicleState) -> bool) -> VehicleState {
    let mut rx = link.state();
    let r = tokio::time::timeout(limit, rx.wait_for(pred)).await.map(|r| r.map(|s| s.clone()));
    match r {
        Ok(Ok(s)) => s,
        _ => panic!("timed out after {limit:?} waiting for {what}; state: {:?}", *link.state().borrow()),
    }
}
