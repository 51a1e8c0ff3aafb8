//! Transports: open an [`Address`] and split it into a reading half (owned by the receive task)
//! and a writing half (shared by every sender behind a lock).
//!
//! UDP sockets are never `connect`ed: on Linux a connected UDP socket turns the ICMP "port
//! unreachable" of an autopilot that is not up yet into an error on the next read. Instead the
//! socket stays unconnected, and a transient `ConnectionRefused` is counted and skipped. Every
//! other I/O error goes up to the caller.

use std::io;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::{lookup_host, TcpStream, UdpSocket};

use super::address::Address;
use super::frame::LinkStats;

/// What one read returned.
pub(crate) enum Chunk {
    /// One UDP datagram of this many bytes, and its sender.
    Datagram(usize, SocketAddr),
    /// This many bytes of a byte stream.
    Stream(usize),
}

/// A boxed byte stream half.
type BoxRead = Box<dyn AsyncRead + Send + Unpin>;
type BoxWrite = Box<dyn AsyncWrite + Send + Unpin>;

/// The receiving half.
pub(crate) enum Reader {
    /// `only_from`: a `udpout` link reads only datagrams from the address it sends to.
    Udp { socket: Arc<UdpSocket>, peer: Arc<Mutex<Option<SocketAddr>>>, learn_peer: bool, only_from: Option<SocketAddr> },
    Stream(BoxRead),
}

/// The sending half.
pub(crate) enum Writer {
    Udp { socket: Arc<UdpSocket>, peer: Arc<Mutex<Option<SocketAddr>>> },
    Stream(BoxWrite),
}

/// Opens `address`. Returns the halves and, for UDP, the bound local address (tests bind port 0
/// and need to know where they are).
pub(crate) async fn open(address: &Address) -> io::Result<(Reader, Writer, Option<SocketAddr>)> {
    match address {
        Address::UdpIn { host, port } => {
            let socket = Arc::new(UdpSocket::bind((host.as_str(), *port)).await?);
            let local = socket.local_addr()?;
            let peer = Arc::new(Mutex::new(None));
            Ok((
                Reader::Udp { socket: Arc::clone(&socket), peer: Arc::clone(&peer), learn_peer: true, only_from: None },
                Writer::Udp { socket, peer },
                Some(local),
            ))
        }
        Address::UdpOut { host, port } => {
            let target = lookup_host((host.as_str(), *port)).await?.next().ok_or_else(|| {
                io::Error::new(io::ErrorKind::NotFound, format!("{host} does not resolve"))
            })?;
            let bind: SocketAddr = if target.is_ipv6() { "[::]:0" } else { "0.0.0.0:0" }
                .parse()
                .expect("literal address");
            let socket = Arc::new(UdpSocket::bind(bind).await?);
            let local = socket.local_addr()?;
            let peer = Arc::new(Mutex::new(Some(target)));
            Ok((
                Reader::Udp { socket: Arc::clone(&socket), peer: Arc::clone(&peer), learn_peer: false, only_from: Some(target) },
                Writer::Udp { socket, peer },
                Some(local),
            ))
        }
        Address::TcpOut { host, port } => {
            let stream = TcpStream::connect((host.as_str(), *port)).await?;
            stream.set_nodelay(true)?;
            let (r, w) = stream.into_split();
            Ok((Reader::Stream(Box::new(r)), Writer::Stream(Box::new(w)), None))
        }
        Address::Serial { device, baud } => {
            let port = open_serial(device, *baud)?;
            let (r, w) = from_stream(port);
            Ok((r, w, None))
        }
    }
}

/// Halves of any byte stream (a pty, a `tokio::io::duplex` in tests, an already-open device).
/// Opens a serial port as MAVLink wants it: 8 data bits, no parity, 1 stop bit, no flow control.
/// Shared by the link and the mock autopilot's serial endpoint.
///
/// # Errors
/// The device cannot be opened or configured.
pub fn open_serial(device: &str, baud: u32) -> io::Result<tokio_serial::SerialStream> {
    use tokio_serial::SerialPortBuilderExt;
    tokio_serial::new(device, baud)
        .data_bits(tokio_serial::DataBits::Eight)
        .parity(tokio_serial::Parity::None)
        .stop_bits(tokio_serial::StopBits::One)
        .flow_control(tokio_serial::FlowControl::None)
        .open_native_async()
        .map_err(io::Error::from)
}

pub(crate) fn from_stream<S>(stream: S) -> (Reader, Writer)
where
    S: AsyncRead + AsyncWrite + Send + 'static,
{
    let (r, w) = tokio::io::split(stream);
    (Reader::Stream(Box::new(r)), Writer::Stream(Box::new(w)))
}

impl Reader {
    /// Reads the next datagram or stream chunk into `buf`.
    ///
    /// # Errors
    /// Any I/O error except a transient UDP `ConnectionRefused` (counted in `stats`); end of
    /// stream is `UnexpectedEof`.
    pub(crate) async fn read(&mut self, buf: &mut [u8], stats: &LinkStats) -> io::Result<Chunk> {
        match self {
            Reader::Udp { socket, peer, learn_peer, only_from } => loop {
                match socket.recv_from(buf).await {
                    Ok((_, from)) if only_from.is_some_and(|t| t != from) => {
                        // A `udpout` link talks to one address: anything else is not its
                        // autopilot, whatever system id its frames claim.
                        LinkStats::add(&stats.foreign_datagrams, 1);
                    }
                    Ok((n, from)) => {
                        // First datagram: answer it even before we know it is the autopilot
                        // (the receive task then pins the peer to the autopilot's address).
                        if *learn_peer {
                            let mut p = peer.lock().expect("peer lock");
                            if p.is_none() {
                                *p = Some(from);
                            }
                        }
                        return Ok(Chunk::Datagram(n, from));
                    }
                    Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {
                        LinkStats::add(&stats.udp_transient_errors, 1);
                    }
                    Err(e) => return Err(e),
                }
            },
            Reader::Stream(r) => {
                let n = r.read(buf).await?;
                if n == 0 {
                    return Err(io::Error::new(io::ErrorKind::UnexpectedEof, "the link's stream was closed"));
                }
                Ok(Chunk::Stream(n))
            }
        }
    }
}

impl Reader {
    /// Whether this is a `udpin` link that learns its peer.
    pub(crate) fn learns_peer(&self) -> bool {
        matches!(self, Reader::Udp { learn_peer: true, .. })
    }

    /// The peer a UDP link answers, if known.
    pub(crate) fn peer(&self) -> Option<SocketAddr> {
        match self {
            Reader::Udp { peer, .. } => *peer.lock().expect("peer lock"),
            _ => None,
        }
    }

    /// On a `udpin` link, replies go to `from` from now on. The receive task calls this for
    /// datagrams that carried a frame of the autopilot, so that another sender on the same port
    /// (an external detector sending LANDING_TARGET) cannot steal our replies.
    pub(crate) fn set_peer(&self, from: SocketAddr) {
        if let Reader::Udp { peer, learn_peer: true, .. } = self {
            *peer.lock().expect("peer lock") = Some(from);
        }
    }
}

impl Writer {
    /// Writes one frame. Returns `false` when a `udpin` link has no peer yet (nothing sent).
    ///
    /// # Errors
    /// Any I/O error except a transient UDP `ConnectionRefused`.
    pub(crate) async fn write(&mut self, frame: &[u8], stats: &LinkStats) -> io::Result<bool> {
        match self {
            Writer::Udp { socket, peer } => {
                let Some(to) = *peer.lock().expect("peer lock") else {
                    return Ok(false);
                };
                match socket.send_to(frame, to).await {
                    Ok(_) => Ok(true),
                    Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {
                        LinkStats::add(&stats.udp_transient_errors, 1);
                        Ok(true)
                    }
                    Err(e) => Err(e),
                }
            }
            Writer::Stream(w) => {
                w.write_all(frame).await?;
                w.flush().await?;
                Ok(true)
            }
        }
    }
}
