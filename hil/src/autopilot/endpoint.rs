//! The mock's MAVLink endpoint: a UDP socket (`udpin:` — listen and answer whoever sent the
//! latest valid frame, as PX4 SITL's onboard link does; or `udpout:` — send to a fixed peer) or a
//! serial device (`serial:DEVICE:BAUD`), with the link's own framing ([`Decoder`], counted
//! garbage) and fault injection on both directions.
//!
//! Two tasks: the **reader** decodes and forwards frames to the autopilot task (never blocks
//! on it: a full channel drops and counts); the **writer** sends the autopilot's frames in order.
//! Faults ([`Faults`]): each datagram / write is dropped with a probability (seeded, own stream
//! per direction) and delayed by a fixed latency (order kept).

use std::collections::VecDeque;
use std::io;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use boatland::link::frame::{Decoder, Frame, LinkStats};
use boatland::link::SigningKey;
use boatland::link::Address;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::UdpSocket;
use tokio::sync::{mpsc, watch};
use tokio::time::Instant;

/// Fault injection on the endpoint. All off by default.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Faults {
    /// Probability that an incoming datagram (UDP) or read chunk (serial) is dropped, 0..1.
    pub drop_rx: f64,
    /// Probability that an outgoing frame is dropped, 0..1.
    pub drop_tx: f64,
    /// Added one-way latency, both directions, s.
    pub latency_s: f64,
}

/// Counters of the endpoint beyond the decoder's.
#[derive(Debug, Default)]
pub struct EndpointStats {
    pub rx_dropped_fault: AtomicU64,
    pub tx_dropped_fault: AtomicU64,
    /// Outgoing frames dropped because the writer fell behind (a serial line nobody reads).
    pub tx_dropped_full: AtomicU64,
    /// Incoming frames dropped because the autopilot task fell behind.
    pub rx_dropped_full: AtomicU64,
    /// Frames not sent on `udpin` because no peer has spoken yet.
    pub tx_no_peer: AtomicU64,
    pub tx_frames: AtomicU64,
}

fn add(c: &AtomicU64) {
    c.fetch_add(1, Ordering::Relaxed);
}

/// Frames that arrived, with when they may be handled (arrival + injected latency).
pub struct Incoming {
    pub frames: Vec<Frame>,
    /// Commands with an id the dialect does not know (they do not decode), to be answered
    /// UNSUPPORTED as PX4 does.
    pub unknown_commands: Vec<super::raw::UnknownCommand>,
    pub due: Instant,
}

/// The autopilot task's side of an open endpoint.
pub struct Endpoint {
    pub rx: mpsc::Receiver<Incoming>,
    tx: mpsc::Sender<(Instant, Vec<u8>)>,
    pub decoder_stats: Arc<LinkStats>,
    pub stats: Arc<EndpointStats>,
    /// The bound local address (UDP).
    pub local_addr: Option<SocketAddr>,
    faults: Faults,
    rng: ChaCha8Rng,
    signing_tx: watch::Sender<Option<SigningKey>>,
    /// The UDP peer the mock answers (`None` on serial, or before any peer spoke on `udpin`).
    peer: Option<Arc<Mutex<Option<SocketAddr>>>>,
}

/// The reader's decoder and the signing key it verifies with.
struct Reader {
    decoder: Decoder,
    key: watch::Receiver<Option<SigningKey>>,
    /// A key is in use.
    signed: bool,
}

impl Reader {
    /// A reader verifying with the key in `key` (and any that replaces it there).
    fn new(stats: Arc<LinkStats>, mut key: watch::Receiver<Option<SigningKey>>) -> Self {
        let first = key.borrow_and_update().clone();
        let decoder = Decoder::new(stats, None).accept_unsigned_ids(super::px4::UNSIGNED_ACCEPTED);
        let mut r = Self { decoder, key, signed: false };
        r.use_key(first);
        r
    }

    fn use_key(&mut self, key: Option<SigningKey>) {
        self.signed = key.is_some();
        self.decoder.set_signing(key.map(|k| (Arc::new(k.signing_data()), false)));
    }

    /// Takes a new key if there is one, then decodes `bytes` (a datagram or a stream chunk).
    /// With a key, commands of unknown ids count only when signed (they cannot be verified
    /// without decoding, but an unsigned one is surely not from the key's holder).
    fn decode(&mut self, bytes: &[u8], datagram: bool) -> (Vec<Frame>, Vec<super::raw::UnknownCommand>) {
        if self.key.has_changed().unwrap_or(false) {
            let key = self.key.borrow_and_update().clone();
            self.use_key(key);
        }
        let mut frames = Vec::new();
        if datagram {
            self.decoder.push_datagram(bytes, &mut frames);
        } else {
            self.decoder.push_stream(bytes, &mut frames);
        }
        let mut unknown = super::raw::unknown_commands(bytes);
        if self.signed {
            unknown.retain(|u| u.signed);
        }
        (frames, unknown)
    }
}

/// Why the endpoint could not open.
#[derive(Debug, thiserror::Error)]
pub enum EndpointError {
    #[error("cannot open {address}: {source}")]
    Open { address: String, source: io::Error },
    #[error("{0}: the mock autopilot listens on udpin:HOST:PORT, sends to udpout:HOST:PORT, or opens serial:DEVICE:BAUD")]
    Unsupported(String),
}

impl Endpoint {
    /// Opens `address` and starts the reader and writer tasks (on the current runtime).
    ///
    /// # Errors
    /// [`EndpointError`] when the socket or device cannot be opened, or for `tcpout:`.
    pub async fn open(address: &Address, faults: Faults, seed: u64, signing: Option<&SigningKey>) -> Result<Endpoint, EndpointError> {
        let open_err = |source| EndpointError::Open { address: address.to_string(), source };
        let decoder_stats = Arc::new(LinkStats::default());
        // With a key, as PX4 with signing on: every incoming frame must be signed with it, but
        // for the unsigned exceptions (`super::px4::UNSIGNED_ACCEPTED`). The key can change
        // (SETUP_SIGNING): the reader takes it from `signing_tx`.
        let (signing_tx, signing_rx) = watch::channel(signing.cloned());
        let decoder = || Reader::new(Arc::clone(&decoder_stats), signing_rx.clone());
        let stats = Arc::new(EndpointStats::default());
        let (in_tx, in_rx) = mpsc::channel::<Incoming>(4096);
        let (out_tx, out_rx) = mpsc::channel::<(Instant, Vec<u8>)>(4096);
        let rng = |stream: u64| {
            let mut r = ChaCha8Rng::seed_from_u64(seed);
            r.set_stream(stream);
            r
        };
        let mut local_addr = None;
        let mut peer_shared = None;
        match address {
            Address::UdpIn { host, port } | Address::UdpOut { host, port } => {
                let listen = matches!(address, Address::UdpIn { .. });
                let (socket, peer) = if listen {
                    (UdpSocket::bind((host.as_str(), *port)).await.map_err(open_err)?, None)
                } else {
                    let target = tokio::net::lookup_host((host.as_str(), *port))
                        .await
                        .map_err(open_err)?
                        .next()
                        .ok_or_else(|| open_err(io::Error::new(io::ErrorKind::NotFound, "does not resolve")))?;
                    let bind = if target.is_ipv6() { "[::]:0" } else { "0.0.0.0:0" };
                    (UdpSocket::bind(bind).await.map_err(open_err)?, Some(target))
                };
                local_addr = Some(socket.local_addr().map_err(open_err)?);
                let socket = Arc::new(socket);
                let peer = Arc::new(Mutex::new(peer));
                peer_shared = Some(Arc::clone(&peer));
                tokio::spawn(udp_reader(
                    Arc::clone(&socket),
                    Arc::clone(&peer),
                    listen,
                    decoder(),
                    in_tx,
                    Arc::clone(&stats),
                    faults,
                    rng(11),
                ));
                tokio::spawn(udp_writer(socket, peer, out_rx, Arc::clone(&stats)));
            }
            Address::Serial { device, baud } => {
                let port = boatland::link::open_serial(device, *baud).map_err(open_err)?;
                let (r, w) = tokio::io::split(port);
                tokio::spawn(stream_reader(r, decoder(), in_tx, Arc::clone(&stats), faults, rng(11)));
                tokio::spawn(stream_writer(w, out_rx, Arc::clone(&stats)));
            }
            Address::TcpOut { .. } => return Err(EndpointError::Unsupported(address.to_string())),
        }
        Ok(Endpoint { rx: in_rx, tx: out_tx, decoder_stats, stats, local_addr, faults, rng: rng(12), signing_tx, peer: peer_shared })
    }

    /// Queues one frame's bytes (dropped when the fault injection says so or the writer is
    /// hopelessly behind; both counted).
    pub fn send(&mut self, bytes: Vec<u8>) {
        self.send_after(bytes, Duration::ZERO);
    }

    /// The address the mock sends to (UDP), if known.
    pub fn peer(&self) -> Option<SocketAddr> {
        self.peer.as_ref().and_then(|p| *p.lock().expect("peer lock"))
    }

    /// Verifies incoming frames with this key from now on (`None`: signing off).
    pub fn set_signing(&self, key: Option<SigningKey>) {
        self.signing_tx.send_replace(key);
    }

    /// [`Self::send`], `extra` later than the link latency (wall clock: a frame sent now
    /// leaves after everything queued before it, so this holds later frames by up to `extra`).
    pub fn send_after(&mut self, bytes: Vec<u8>, extra: Duration) {
        if self.faults.drop_tx > 0.0 && self.rng.gen::<f64>() < self.faults.drop_tx {
            add(&self.stats.tx_dropped_fault);
            return;
        }
        let due = Instant::now() + Duration::from_secs_f64(self.faults.latency_s) + extra;
        if self.tx.try_send((due, bytes)).is_err() {
            add(&self.stats.tx_dropped_full);
        }
    }
}

#[allow(clippy::too_many_arguments)]
async fn udp_reader(
    socket: Arc<UdpSocket>,
    peer: Arc<Mutex<Option<SocketAddr>>>,
    learn_peer: bool,
    mut reader: Reader,
    out: mpsc::Sender<Incoming>,
    stats: Arc<EndpointStats>,
    faults: Faults,
    mut rng: ChaCha8Rng,
) {
    let mut buf = vec![0u8; 65_536];
    loop {
        let (n, from) = match socket.recv_from(&mut buf).await {
            Ok(x) => x,
            // ICMP port unreachable from a companion that went away: transient.
            Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => continue,
            Err(_) => return,
        };
        if faults.drop_rx > 0.0 && rng.gen::<f64>() < faults.drop_rx {
            add(&stats.rx_dropped_fault);
            continue;
        }
        let (frames, unknown_commands) = reader.decode(&buf[..n], true);
        if frames.is_empty() && unknown_commands.is_empty() {
            continue;
        }
        if learn_peer {
            // Answer whoever sent the latest valid frame (PX4's udp behaviour towards a
            // companion that restarts on a new port).
            *peer.lock().expect("peer lock") = Some(from);
        }
        let due = Instant::now() + Duration::from_secs_f64(faults.latency_s);
        if out.try_send(Incoming { frames, unknown_commands, due }).is_err() {
            if out.is_closed() {
                return;
            }
            add(&stats.rx_dropped_full);
        }
    }
}

async fn udp_writer(
    socket: Arc<UdpSocket>,
    peer: Arc<Mutex<Option<SocketAddr>>>,
    mut rx: mpsc::Receiver<(Instant, Vec<u8>)>,
    stats: Arc<EndpointStats>,
) {
    while let Some((due, bytes)) = rx.recv().await {
        tokio::time::sleep_until(due).await;
        let Some(to) = *peer.lock().expect("peer lock") else {
            add(&stats.tx_no_peer);
            continue;
        };
        match socket.send_to(&bytes, to).await {
            Ok(_) => add(&stats.tx_frames),
            Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {}
            Err(_) => {} // a transient send error on loopback: the frame is lost, as on a radio
        }
    }
}

async fn stream_reader<R: tokio::io::AsyncRead + Unpin>(
    mut r: R,
    mut reader: Reader,
    out: mpsc::Sender<Incoming>,
    stats: Arc<EndpointStats>,
    faults: Faults,
    mut rng: ChaCha8Rng,
) {
    let mut buf = vec![0u8; 4096];
    loop {
        let n = match r.read(&mut buf).await {
            Ok(0) | Err(_) => {
                // A pty whose other side closed reads EOF / EIO: wait for it to reopen.
                tokio::time::sleep(Duration::from_millis(50)).await;
                if out.is_closed() {
                    return;
                }
                continue;
            }
            Ok(n) => n,
        };
        if faults.drop_rx > 0.0 && rng.gen::<f64>() < faults.drop_rx {
            add(&stats.rx_dropped_fault);
            continue;
        }
        let (frames, unknown_commands) = reader.decode(&buf[..n], false);
        if frames.is_empty() && unknown_commands.is_empty() {
            continue;
        }
        let due = Instant::now() + Duration::from_secs_f64(faults.latency_s);
        if out.try_send(Incoming { frames, unknown_commands, due }).is_err() {
            if out.is_closed() {
                return;
            }
            add(&stats.rx_dropped_full);
        }
    }
}

async fn stream_writer<W: tokio::io::AsyncWrite + Unpin>(mut w: W, mut rx: mpsc::Receiver<(Instant, Vec<u8>)>, stats: Arc<EndpointStats>) {
    // Coalesce what is queued into one write: a serial line is a byte stream.
    // Only frames already due join a batch: with a latency, a busy stream always has a next
    // frame queued, and waiting for each would never write.
    let mut batch: VecDeque<u8> = VecDeque::new();
    let mut held: Option<(Instant, Vec<u8>)> = None;
    loop {
        let (due, bytes) = match held.take() {
            Some(x) => x,
            None => match rx.recv().await {
                Some(x) => x,
                None => break,
            },
        };
        tokio::time::sleep_until(due).await;
        batch.extend(bytes);
        add(&stats.tx_frames);
        while let Ok((due, bytes)) = rx.try_recv() {
            if due > Instant::now() {
                held = Some((due, bytes));
                break;
            }
            batch.extend(bytes);
            add(&stats.tx_frames);
        }
        let (a, b) = batch.as_slices();
        let ok = w.write_all(a).await.is_ok() && w.write_all(b).await.is_ok() && w.flush().await.is_ok();
        batch.clear();
        if !ok {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
}
