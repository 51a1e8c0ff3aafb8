//! The mock autopilot's camera frame stream: rendered frames over TCP (`--frames
//! tcp:127.0.0.1:5600`), each a [`FrameHeader`] + GRAY8 pixels (`boatland::vision::frame`),
//! to every connected client, at the camera rate, with the world's camera latency and drops.
//!
//! Threads, so that rendering never stalls the MAVLink loop:
//! - the loop (the mock's one task) only records a [`Capture`] at each camera instant (the
//!   true view, the sequence number, the capture time on the boot clock) and hands it over with
//!   a non-blocking send; a capture the renderer has no room for is counted as skipped;
//! - one render thread renders it at once (rayon inside), keeps it until `capture + latency`
//!   on the wall clock, then passes the encoded frame to each client's writer;
//! - one accept thread, and one writer thread per client with a queue of two frames: a client
//!   that does not keep up loses frames (counted), never slows the others.
//!
//! Drops are decided by the loop (the world's `camera.drop_probability`, its own random
//! stream): a dropped frame keeps its sequence number, so the client sees the gap.

use std::io::Write;
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use boatland::vision::board::BoardLayout;
use boatland::vision::camera::CameraModel;
use boatland::vision::frame::{FrameHeader, GrayImage, FRAME_HEADER_LEN};
use serde::Serialize;

use crate::render::{RenderConfig, Renderer, View};

/// How the stream is served.
#[derive(Debug, Clone)]
pub struct FrameStreamOptions {
    /// The bound listener (bind `127.0.0.1:0` in tests and read its port).
    pub listener: Arc<TcpListener>,
    /// How the frames are rendered.
    pub render: RenderConfig,
    /// Capture-to-delivery latency, s; `None`: the world's `camera.latency_s`.
    pub latency_s: Option<f64>,
    /// Probability that a frame is lost; `None`: the world's `camera.drop_probability`.
    pub drop_probability: Option<f64>,
}

impl FrameStreamOptions {
    /// Binds `tcp:HOST:PORT` (or `HOST:PORT`).
    ///
    /// # Errors
    /// A malformed address or a bind failure.
    pub fn bind(address: &str, render: RenderConfig) -> std::io::Result<Self> {
        let a = address.strip_prefix("tcp:").unwrap_or(address);
        let addr: SocketAddr = a
            .parse()
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, format!("frame stream address '{address}': {e} (expected tcp:HOST:PORT)")))?;
        Ok(Self { listener: Arc::new(TcpListener::bind(addr)?), render, latency_s: None, drop_probability: None })
    }
}

/// The gray level of an occluded frame (a [`Capture`] without views).
pub const OCCLUDED_GRAY: u8 = 24;

/// One camera instant, handed from the loop to the render thread.
#[derive(Debug, Clone)]
pub struct Capture {
    pub sequence: u32,
    /// Exposure mid-point on the autopilot's boot clock, µs.
    pub capture_time_us: u64,
    /// When to deliver it (capture + latency), on the wall clock.
    pub deliver_at: Instant,
    /// The views over the exposure (one: no motion blur); none: the lens is covered (an
    /// occlusion), the frame is uniformly dark.
    pub views: Vec<View>,
}

/// Counters of the stream.
#[derive(Debug, Default)]
pub struct FrameStats {
    pub captured: AtomicU64,
    pub dropped: AtomicU64,
    /// Captures the render thread had no room for (it was still busy).
    pub skipped: AtomicU64,
    pub rendered: AtomicU64,
    /// Frames written to a client (one per client).
    pub sent: AtomicU64,
    /// Frames a slow client missed.
    pub client_lagged: AtomicU64,
    pub clients: AtomicU64,
    /// Total render time, µs.
    pub render_us: AtomicU64,
}

/// A snapshot for the mock's summary.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct FrameSummary {
    pub captured: u64,
    pub dropped: u64,
    pub skipped: u64,
    pub rendered: u64,
    pub sent: u64,
    pub client_lagged: u64,
    pub clients: u64,
    pub render_ms_mean: Option<f64>,
}

impl FrameStats {
    pub fn snapshot(&self) -> FrameSummary {
        let r = self.rendered.load(Ordering::Relaxed);
        FrameSummary {
            captured: self.captured.load(Ordering::Relaxed),
            dropped: self.dropped.load(Ordering::Relaxed),
            skipped: self.skipped.load(Ordering::Relaxed),
            rendered: r,
            sent: self.sent.load(Ordering::Relaxed),
            client_lagged: self.client_lagged.load(Ordering::Relaxed),
            clients: self.clients.load(Ordering::Relaxed),
            render_ms_mean: (r > 0).then(|| self.render_us.load(Ordering::Relaxed) as f64 / r as f64 / 1000.0),
        }
    }
}

/// The running stream: the loop's end of it.
pub struct FrameServer {
    tx: Option<SyncSender<Capture>>,
    pub stats: Arc<FrameStats>,
    stop: Arc<AtomicBool>,
    local: SocketAddr,
    threads: Vec<std::thread::JoinHandle<()>>,
}

type Clients = Arc<Mutex<Vec<SyncSender<Arc<Vec<u8>>>>>>;

impl FrameServer {
    /// Starts the accept and render threads.
    ///
    /// # Errors
    /// The renderer's configuration error, or the listener's.
    pub fn start(opts: &FrameStreamOptions, camera: &CameraModel, layout: &BoardLayout, seed: u64) -> Result<FrameServer, String> {
        let renderer = Renderer::new(&opts.render, camera, layout, seed).map_err(|e| e.to_string())?;
        let local = opts.listener.local_addr().map_err(|e| e.to_string())?;
        opts.listener.set_nonblocking(true).map_err(|e| e.to_string())?;
        let stats = Arc::new(FrameStats::default());
        let stop = Arc::new(AtomicBool::new(false));
        let clients: Clients = Arc::new(Mutex::new(Vec::new()));
        let (tx, rx) = sync_channel::<Capture>(1);
        let mut threads = Vec::new();
        {
            let (listener, clients, stats, stop) = (opts.listener.clone(), clients.clone(), stats.clone(), stop.clone());
            threads.push(std::thread::Builder::new().name("frames-accept".into()).spawn(move || accept(&listener, &clients, &stats, &stop)).map_err(|e| e.to_string())?);
        }
        {
            let (clients, stats, stop) = (clients, stats.clone(), stop.clone());
            threads.push(std::thread::Builder::new().name("frames-render".into()).spawn(move || render_loop(renderer, rx, &clients, &stats, &stop)).map_err(|e| e.to_string())?);
        }
        Ok(FrameServer { tx: Some(tx), stats, stop, local, threads })
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// Hands a capture to the render thread without waiting; counted as skipped when it is
    /// still busy with the previous one.
    pub fn capture(&self, c: Capture) {
        self.stats.captured.fetch_add(1, Ordering::Relaxed);
        if let Some(tx) = &self.tx {
            if let Err(TrySendError::Full(_)) = tx.try_send(c) {
                self.stats.skipped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// A frame lost at capture (the sequence number is used up).
    pub fn dropped(&self) {
        self.stats.captured.fetch_add(1, Ordering::Relaxed);
        self.stats.dropped.fetch_add(1, Ordering::Relaxed);
    }
}

impl Drop for FrameServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.tx = None; // ends the render thread's receive loop
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

fn accept(listener: &TcpListener, clients: &Clients, stats: &Arc<FrameStats>, stop: &AtomicBool) {
    while !stop.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, _)) => {
                let (tx, rx) = sync_channel::<Arc<Vec<u8>>>(2);
                clients.lock().unwrap_or_else(|e| e.into_inner()).push(tx);
                stats.clients.fetch_add(1, Ordering::Relaxed);
                let stats = stats.clone();
                let _ = std::thread::Builder::new().name("frames-client".into()).spawn(move || write_client(stream, rx, &stats));
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => std::thread::sleep(Duration::from_millis(20)),
            Err(_) => std::thread::sleep(Duration::from_millis(100)),
        }
    }
}

fn write_client(mut stream: TcpStream, rx: Receiver<Arc<Vec<u8>>>, stats: &FrameStats) {
    let _ = stream.set_nodelay(true);
    let _ = stream.set_nonblocking(false);
    let _ = stream.set_write_timeout(Some(Duration::from_secs(2)));
    // Ends when the render thread drops its sender (shutdown) or the client goes away.
    for frame in rx {
        if stream.write_all(&frame).is_err() {
            return;
        }
        stats.sent.fetch_add(1, Ordering::Relaxed);
    }
}

fn render_loop(renderer: Renderer, rx: Receiver<Capture>, clients: &Clients, stats: &FrameStats, stop: &AtomicBool) {
    let mut image = GrayImage::new(1, 1);
    // Rendered frames waiting for their delivery time (in capture order: constant latency).
    let mut waiting: std::collections::VecDeque<(Instant, Arc<Vec<u8>>)> = std::collections::VecDeque::new();
    loop {
        if stop.load(Ordering::Relaxed) {
            return;
        }
        let now = Instant::now();
        while waiting.front().is_some_and(|(at, _)| *at <= now) {
            let (_, bytes) = waiting.pop_front().unwrap();
            let mut list = clients.lock().unwrap_or_else(|e| e.into_inner());
            list.retain(|tx| match tx.try_send(bytes.clone()) {
                Ok(()) => true,
                Err(TrySendError::Full(_)) => {
                    stats.client_lagged.fetch_add(1, Ordering::Relaxed);
                    true
                }
                Err(TrySendError::Disconnected(_)) => false,
            });
        }
        let timeout = waiting.front().map_or(Duration::from_millis(50), |(at, _)| at.saturating_duration_since(now));
        let c = match rx.recv_timeout(timeout) {
            Ok(c) => c,
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => continue,
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => return,
        };
        let t0 = Instant::now();
        if c.views.is_empty() {
            // Occluded (the mock's `occlusion` fault): a covered lens, dark and uniform.
            image.pixels.fill(OCCLUDED_GRAY);
        } else {
            renderer.render_blurred(&c.views, c.sequence as u64, &mut image);
        }
        stats.render_us.fetch_add(t0.elapsed().as_micros() as u64, Ordering::Relaxed);
        stats.rendered.fetch_add(1, Ordering::Relaxed);
        let header = FrameHeader::gray8(image.width, image.height, c.sequence, c.capture_time_us);
        let mut bytes = Vec::with_capacity(FRAME_HEADER_LEN + image.pixels.len());
        bytes.extend_from_slice(&header.encode());
        bytes.extend_from_slice(&image.pixels);
        waiting.push_back((c.deliver_at, Arc::new(bytes)));
    }
}
