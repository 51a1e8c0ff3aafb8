//! The simulator's frame stream, client side: a TCP connection to the mock autopilot that
//! delivers [`FrameHeader`] + pixels (wire format in [`super::frame`]).
//!
//! Recovery: a bad header (wrong magic, version, format, size, payload length) or a connection
//! that closes or stalls mid-frame is reported once as [`SourceError::Transient`] naming the
//! address and the problem, the connection is dropped, and the next call reconnects (after
//! `reconnect_delay`). Resynchronising inside a byte stream by searching for the magic would
//! risk taking pixels for a header; a new connection starts on a frame boundary. Nothing here
//! panics on what the peer sends; a header cannot make it allocate more than
//! [`super::frame::MAX_DIMENSION`]² bytes.

use std::io::{ErrorKind, Read};
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::frame::{Frame, FrameHeader, GrayImage, PixelFormat, FRAME_HEADER_LEN};
use super::source::{CaptureClock, FrameSource, SourceError};

/// Client of the simulator's frame stream.
pub struct StreamSource {
    address: SocketAddr,
    conn: Option<TcpStream>,
    stop: Arc<AtomicBool>,
    /// Wait between a failed or dropped connection and the next attempt.
    pub reconnect_delay: Duration,
    /// No byte for this long on an open connection: it is dropped. Default 2 s (the stream
    /// runs at 30 fps; the mock sends nothing while it is paused).
    pub stall_timeout: Duration,
    /// Connections opened so far (1 after the first).
    pub connections: u64,
    last_attempt: Option<Instant>,
}

/// How often a blocked read wakes to look at the stop flag.
const POLL: Duration = Duration::from_millis(100);

impl StreamSource {
    /// A client of `address` (`127.0.0.1:5600`); it connects on the first [`FrameSource::next_frame`].
    /// `stop` set to true makes a blocked call return [`SourceError::Stopped`] within 0.1 s.
    pub fn new(address: SocketAddr, stop: Arc<AtomicBool>) -> Self {
        Self {
            address,
            conn: None,
            stop,
            reconnect_delay: Duration::from_millis(500),
            stall_timeout: Duration::from_secs(2),
            connections: 0,
            last_attempt: None,
        }
    }

    fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Sleeps `d` in small steps, returning early on stop.
    fn nap(&self, d: Duration) -> Result<(), SourceError> {
        let end = Instant::now() + d;
        while Instant::now() < end {
            if self.stopped() {
                return Err(SourceError::Stopped);
            }
            std::thread::sleep(POLL.min(end.saturating_duration_since(Instant::now())));
        }
        Ok(())
    }

    fn connect(&mut self) -> Result<(), SourceError> {
        if let Some(t) = self.last_attempt {
            let since = t.elapsed();
            if since < self.reconnect_delay {
                self.nap(self.reconnect_delay - since)?;
            }
        }
        self.last_attempt = Some(Instant::now());
        let s = TcpStream::connect_timeout(&self.address, Duration::from_secs(1))
            .map_err(|e| SourceError::Transient(format!("frame stream {}: connect: {e}", self.address)))?;
        s.set_read_timeout(Some(POLL)).map_err(|e| SourceError::Transient(format!("frame stream {}: {e}", self.address)))?;
        let _ = s.set_nodelay(true);
        self.conn = Some(s);
        self.connections += 1;
        Ok(())
    }

    /// Fills `buf` from the connection, waking on the stop flag; drops the connection on EOF,
    /// an error or a stall.
    fn read_full(&mut self, buf: &mut [u8], what: &str) -> Result<(), SourceError> {
        let mut got = 0;
        let mut last_byte = Instant::now();
        while got < buf.len() {
            if self.stopped() {
                return Err(SourceError::Stopped);
            }
            let conn = self.conn.as_mut().expect("connected");
            match conn.read(&mut buf[got..]) {
                Ok(0) => {
                    self.conn = None;
                    let at = if got == 0 && what == "header" { "between frames".to_string() } else { format!("in the {what} ({got} of {} bytes)", buf.len()) };
                    return Err(SourceError::Transient(format!("frame stream {}: closed by the server {at}; reconnecting", self.address)));
                }
                Ok(n) => {
                    got += n;
                    last_byte = Instant::now();
                }
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    if last_byte.elapsed() >= self.stall_timeout {
                        self.conn = None;
                        return Err(SourceError::Transient(format!(
                            "frame stream {}: no data for {:.1} s in the {what}; reconnecting",
                            self.address,
                            self.stall_timeout.as_secs_f64()
                        )));
                    }
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => {
                    self.conn = None;
                    return Err(SourceError::Transient(format!("frame stream {}: {e}; reconnecting", self.address)));
                }
            }
        }
        Ok(())
    }
}

impl FrameSource for StreamSource {
    fn next_frame(&mut self) -> Result<Frame, SourceError> {
        if self.stopped() {
            return Err(SourceError::Stopped);
        }
        if self.conn.is_none() {
            self.connect()?;
        }
        let mut hb = [0u8; FRAME_HEADER_LEN];
        self.read_full(&mut hb, "header")?;
        let header = match FrameHeader::decode(&hb) {
            Ok(h) => h,
            Err(e) => {
                self.conn = None;
                return Err(SourceError::Transient(format!("frame stream {}: {e}; reconnecting", self.address)));
            }
        };
        let mut pixels = vec![0u8; header.payload_len as usize];
        self.read_full(&mut pixels, "pixels")?;
        let image = match header.format {
            PixelFormat::Gray8 => GrayImage { width: header.width, height: header.height, pixels },
        };
        Ok(Frame { image, sequence: header.sequence, capture_time_s: header.capture_time_us as f64 * 1e-6 })
    }

    fn clock(&self) -> CaptureClock {
        CaptureClock::AutopilotBoot
    }

    fn describe(&self) -> String {
        format!("frame stream tcp {}", self.address)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;
    use std::net::TcpListener;

    fn frame_bytes(w: u32, h: u32, seq: u32, t_us: u64) -> Vec<u8> {
        let mut b = FrameHeader::gray8(w, h, seq, t_us).encode().to_vec();
        b.extend((0..w * h).map(|i| (i % 251) as u8));
        b
    }

    #[test]
    fn frames_keep_their_capture_times_and_bad_headers_reconnect() {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let server = std::thread::spawn(move || {
            // 1st connection: two good frames, then a header with bad magic.
            let (mut s, _) = listener.accept().unwrap();
            s.write_all(&frame_bytes(32, 24, 7, 1_234_567_890)).unwrap();
            s.write_all(&frame_bytes(32, 24, 9, 1_234_601_223)).unwrap();
            let mut bad = frame_bytes(32, 24, 10, 0);
            bad[0] = b'X';
            s.write_all(&bad).unwrap();
            // 2nd: a header announcing a huge payload, which is refused before any allocation.
            let (mut s, _) = listener.accept().unwrap();
            let mut huge = FrameHeader::gray8(32, 24, 11, 0).encode();
            huge[28..32].copy_from_slice(&u32::MAX.to_le_bytes());
            s.write_all(&huge).unwrap();
            // 3rd: a frame cut off in its pixels.
            let (mut s, _) = listener.accept().unwrap();
            s.write_all(&frame_bytes(32, 24, 12, 0)[..100]).unwrap();
            drop(s);
            // 4th: a good frame again.
            let (mut s, _) = listener.accept().unwrap();
            s.write_all(&frame_bytes(16, 16, 13, 99)).unwrap();
            std::thread::sleep(Duration::from_millis(300));
        });
        let mut src = StreamSource::new(addr, Arc::new(AtomicBool::new(false)));
        src.reconnect_delay = Duration::from_millis(10);
        let f = src.next_frame().unwrap();
        assert_eq!((f.image.width, f.image.height, f.sequence), (32, 24, 7));
        assert_eq!(f.capture_time_s, 1234.56789);
        assert_eq!(f.image.pixels[300], (300 % 251) as u8);
        assert_eq!(src.next_frame().unwrap().capture_time_s, 1234.601223);
        let e = src.next_frame().unwrap_err().to_string();
        assert!(e.contains(&addr.to_string()) && e.contains("bad magic"), "{e}");
        let e = src.next_frame().unwrap_err().to_string();
        assert!(e.contains("payload of 4294967295 bytes"), "{e}");
        let e = src.next_frame().unwrap_err().to_string();
        assert!(e.contains("closed by the server in the pixels (68 of 768 bytes)"), "{e}");
        let f = src.next_frame().unwrap();
        assert_eq!((f.sequence, f.capture_time_s), (13, 99e-6));
        assert_eq!(src.connections, 4);
        server.join().unwrap();
    }

    #[test]
    fn stop_interrupts_a_blocked_read_and_refused_connections_are_transient() {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let mut src = StreamSource::new(addr, Arc::clone(&stop));
        let s2 = Arc::clone(&stop);
        let t = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(250));
            s2.store(true, Ordering::Relaxed);
        });
        let start = Instant::now();
        assert!(matches!(src.next_frame(), Err(SourceError::Stopped)));
        assert!(start.elapsed() < Duration::from_secs(1));
        t.join().unwrap();
        drop(listener);
        let mut src = StreamSource::new(addr, Arc::new(AtomicBool::new(false)));
        let e = src.next_frame().unwrap_err();
        assert!(matches!(e, SourceError::Transient(_)) && e.to_string().contains("connect"), "{e}");
    }
}
