//! MAVLink 2 framing: bytes ↔ messages, with every skipped byte and frame counted.
//!
//! Why our own framing instead of `mavlink`'s connections: those swallow corrupt input
//! silently (and their UDP loops swallow I/O errors). A link on a noisy UART must *count* what it
//! skips, to tell an integrator "your baud rate is wrong" from "your cable is bad". This module
//! is pure (no I/O, no clock): [`Decoder`] eats bytes and yields [`Frame`]s, [`Encoder`] turns
//! messages into bytes; CRC, message definitions and signing come from the generated dialect and
//! `mavlink-core`. (One exception to "no clock": signature timestamps are judged against the
//! wall clock, as MAVLink's signing rules define them and as `mavlink-core` does.)
//!
//! Rules of the decoder (never an error, always a count in [`LinkStats`]):
//! - bytes before a MAVLink 2 start byte `0xFD` are **garbage** (MAVLink 1 frames included: the
//!   link speaks MAVLink 2 only, as PX4 does on a companion link);
//! - a start byte whose header has unknown incompatibility flags, an unknown message id, or a bad
//!   CRC is **not** a frame: one byte is skipped and the search resumes at the next `0xFD`, so a
//!   false start inside garbage can never swallow the valid frame behind it;
//! - a frame that passes the CRC but whose payload does not decode (an enum value the pinned
//!   common.xml does not know) is skipped whole;
//! - a datagram that ends inside a frame counts a **truncated** frame (on a byte stream the tail
//!   waits for more bytes; a truncated frame there shows up as a CRC error);
//! - with signing configured, unsigned frames (unless allowed, or of an allowed message id) and
//!   frames whose signature or timestamp does not verify are rejected and counted. MAVLink's
//!   rules reject a stream's replayed or older timestamps and a new stream more than a minute
//!   behind the local timestamp, which rises to the newest accepted one; they say nothing of
//!   stamps from the future. So one correctly signed frame stamped a year ahead (a sender with
//!   a wrong clock) used to be accepted and then lock out every correct frame of its stream
//!   (issue 12). A signed frame stamped more than [`SIGNATURE_FUTURE_TOLERANCE_S`] ahead of
//!   this machine's wall clock is therefore rejected before it can move any timestamp: the
//!   same one-minute window the rules give the past.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use boatland_dialect::{
    calculate_crc, consts, MAVLinkV2MessageRaw, MavHeader, MavMessage, MavlinkVersion, Message,
    SigningConfig, SigningData,
};

/// MAVLink 2 start-of-frame byte.
pub const STX_V2: u8 = 0xFD;
/// Bytes before the payload: STX, len, incompat, compat, seq, sysid, compid, msgid (3).
const HEADER_LEN: usize = 10;
const CRC_LEN: usize = 2;
const SIGNATURE_LEN: usize = consts::v2::SIGNATURE_SIZE;
const IFLAG_SIGNED: u8 = consts::v2::IFLAG_SIGNED;

/// How far ahead of this machine's wall clock a signature's timestamp may be, s (the minute that
/// MAVLink's signing rules allow a new stream behind the local timestamp).
pub const SIGNATURE_FUTURE_TOLERANCE_S: f64 = 60.0;

/// The MAVLink signing timestamp of `now` (10 µs units since 2015-01-01 00:00 UTC; 0 before).
pub fn signing_timestamp(now: std::time::SystemTime) -> u64 {
    let since_unix = now.duration_since(std::time::UNIX_EPOCH).map(|d| d.as_micros()).unwrap_or(0);
    (since_unix.saturating_sub(1_420_070_400u128 * 1_000_000) / 10) as u64
}

/// Counters of the link, shared by its tasks and readable at any time (relaxed atomics: they are
/// statistics, not synchronisation).
#[derive(Debug, Default)]
pub struct LinkStats {
    /// Bytes read from the transport.
    pub rx_bytes: AtomicU64,
    /// Valid frames accepted (CRC, decoding and, if configured, signature all good).
    pub rx_frames: AtomicU64,
    /// Bytes skipped because they were not part of any valid frame (noise, MAVLink 1, false starts).
    pub garbage_bytes: AtomicU64,
    /// Frame candidates whose checksum did not match.
    pub crc_errors: AtomicU64,
    /// Whole frames of a message id the dialect does not define (another dialect's messages:
    /// PX4 streams some), skipped without a CRC check (no CRC_EXTRA); not garbage.
    pub unknown_messages: AtomicU64,
    /// Frame candidates with incompatibility flags other than "signed".
    pub unsupported_flags: AtomicU64,
    /// Frames with a good CRC whose payload did not decode (e.g. an unknown enum value).
    pub decode_errors: AtomicU64,
    /// Datagrams that ended inside a frame.
    pub truncated_frames: AtomicU64,
    /// Unsigned frames rejected by a signed link.
    pub unsigned_rejected: AtomicU64,
    /// Signed frames rejected: wrong key, or a replayed / too old timestamp.
    pub bad_signature_rejected: AtomicU64,
    /// Signed frames rejected because their timestamp is more than
    /// [`SIGNATURE_FUTURE_TOLERANCE_S`] ahead of this machine's wall clock.
    pub signature_future_rejected: AtomicU64,
    /// Valid frames from a system/component other than the autopilot we track.
    pub other_source_frames: AtomicU64,
    /// `LANDING_TARGET` messages that could not be turned into an observation.
    pub landing_target_rejected: AtomicU64,
    /// Frames written to the transport.
    pub tx_frames: AtomicU64,
    /// Bytes written to the transport.
    pub tx_bytes: AtomicU64,
    /// Frames not sent because a `udpin` link has not heard from any peer yet.
    pub tx_no_peer: AtomicU64,
    /// Transient UDP errors (ICMP port unreachable reported on a socket) that were skipped.
    pub udp_transient_errors: AtomicU64,
    /// Datagrams dropped unread because they came from another address than a `udpout`
    /// link's autopilot (a forged HEARTBEAT from another port once made the daemon leave
    /// OFFBOARD: issue 12), or from another address than the one a `udpin` link has pinned
    /// while its autopilot is heard.
    pub foreign_datagrams: AtomicU64,
    /// `LANDING_TARGET` messages from another system than the autopilot's, ignored (one from
    /// system 99 once steered the drone 185 m from the boat: issue 12).
    pub landing_target_untrusted: AtomicU64,
    /// Commands addressed to us from a system the config does not trust (counted by the
    /// daemon's ground-station task).
    pub untrusted_commands: AtomicU64,
}

/// A plain copy of [`LinkStats`] at one instant.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStatsSnapshot {
    pub rx_bytes: u64,
    pub rx_frames: u64,
    pub garbage_bytes: u64,
    pub crc_errors: u64,
    pub unknown_messages: u64,
    pub unsupported_flags: u64,
    pub decode_errors: u64,
    pub truncated_frames: u64,
    pub unsigned_rejected: u64,
    pub bad_signature_rejected: u64,
    pub signature_future_rejected: u64,
    pub other_source_frames: u64,
    pub landing_target_rejected: u64,
    pub tx_frames: u64,
    pub tx_bytes: u64,
    pub tx_no_peer: u64,
    pub udp_transient_errors: u64,
    pub foreign_datagrams: u64,
    pub landing_target_untrusted: u64,
    pub untrusted_commands: u64,
}

impl LinkStats {
    pub(crate) fn add(counter: &AtomicU64, n: u64) {
        counter.fetch_add(n, Ordering::Relaxed);
    }

    /// Reads every counter.
    pub fn snapshot(&self) -> LinkStatsSnapshot {
        let r = |c: &AtomicU64| c.load(Ordering::Relaxed);
        LinkStatsSnapshot {
            rx_bytes: r(&self.rx_bytes),
            rx_frames: r(&self.rx_frames),
            garbage_bytes: r(&self.garbage_bytes),
            crc_errors: r(&self.crc_errors),
            unknown_messages: r(&self.unknown_messages),
            unsupported_flags: r(&self.unsupported_flags),
            decode_errors: r(&self.decode_errors),
            truncated_frames: r(&self.truncated_frames),
            unsigned_rejected: r(&self.unsigned_rejected),
            bad_signature_rejected: r(&self.bad_signature_rejected),
            signature_future_rejected: r(&self.signature_future_rejected),
            other_source_frames: r(&self.other_source_frames),
            landing_target_rejected: r(&self.landing_target_rejected),
            tx_frames: r(&self.tx_frames),
            tx_bytes: r(&self.tx_bytes),
            tx_no_peer: r(&self.tx_no_peer),
            udp_transient_errors: r(&self.udp_transient_errors),
            foreign_datagrams: r(&self.foreign_datagrams),
            landing_target_untrusted: r(&self.landing_target_untrusted),
            untrusted_commands: r(&self.untrusted_commands),
        }
    }
}

impl LinkStatsSnapshot {
    /// Every frame candidate that was skipped as corrupt or rejected (messages of other
    /// dialects, `unknown_messages`, are not counted: they are traffic, not faults).
    pub fn rejected_total(&self) -> u64 {
        self.crc_errors
            + self.unsupported_flags
            + self.decode_errors
            + self.truncated_frames
            + self.unsigned_rejected
            + self.bad_signature_rejected
            + self.signature_future_rejected
    }

    /// Frames a signed link rejected (unsigned, bad signature or timestamp, from the future).
    pub fn signing_rejected(&self) -> u64 {
        self.unsigned_rejected + self.bad_signature_rejected + self.signature_future_rejected
    }
}

/// A MAVLink 2 signing key and how to use it.
#[derive(Clone)]
pub struct SigningKey {
    /// The 32-byte secret shared with the autopilot (PX4: set with `SETUP_SIGNING`).
    pub secret: [u8; 32],
    /// Our link id in outgoing signatures (0 by default).
    pub link_id: u8,
    /// Accept unsigned incoming frames too. `false` by default: a signed link that accepts
    /// unsigned frames protects nothing.
    pub allow_unsigned: bool,
}

impl std::fmt::Debug for SigningKey {
    /// Never prints the secret.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SigningKey")
            .field("secret", &"<redacted>")
            .field("link_id", &self.link_id)
            .field("allow_unsigned", &self.allow_unsigned)
            .finish()
    }
}

/// Why a signing key file was refused.
#[derive(Debug, thiserror::Error)]
pub enum SigningKeyError {
    #[error("cannot read signing key file {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("signing key file {path}: expected 64 hexadecimal digits (32 bytes), found {found}")]
    Format { path: String, found: String },
    #[error("signing key file {path} is readable by others than its owner (mode {mode:04o}); a shared secret must be private: chmod 600 {path}")]
    Permissions { path: String, mode: u32 },
}

impl SigningKey {
    /// A key from its 32 bytes; link id 0, unsigned frames rejected.
    pub fn new(secret: [u8; 32]) -> Self {
        Self { secret, link_id: 0, allow_unsigned: false }
    }

    /// Parses a key written as 64 hexadecimal digits (surrounding whitespace ignored).
    ///
    /// # Errors
    /// [`SigningKeyError::Format`] when the text is not exactly 64 hex digits.
    pub fn from_hex(text: &str, origin: &str) -> Result<Self, SigningKeyError> {
        let t = text.trim();
        let bad = || SigningKeyError::Format {
            path: origin.to_string(),
            found: format!("{} characters", t.chars().count()),
        };
        if t.len() != 64 || !t.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(bad());
        }
        let mut secret = [0u8; 32];
        for (i, byte) in secret.iter_mut().enumerate() {
            *byte = u8::from_str_radix(&t[2 * i..2 * i + 2], 16).map_err(|_| bad())?;
        }
        Ok(Self::new(secret))
    }

    /// Loads a key file (64 hex digits), which must be readable by its owner only (no group or
    /// other permission bits; as OpenSSH refuses a private key others can read).
    ///
    /// # Errors
    /// [`SigningKeyError::Io`] if the file cannot be read, [`SigningKeyError::Permissions`] if
    /// its group or others have any permission, [`SigningKeyError::Format`] if its content is
    /// not a key.
    pub fn load(path: &std::path::Path) -> Result<Self, SigningKeyError> {
        use std::os::unix::fs::PermissionsExt;
        let io = |source| SigningKeyError::Io { path: path.display().to_string(), source };
        let mode = std::fs::metadata(path).map_err(io)?.permissions().mode() & 0o7777;
        if mode & 0o077 != 0 {
            return Err(SigningKeyError::Permissions { path: path.display().to_string(), mode });
        }
        let text = std::fs::read_to_string(path).map_err(io)?;
        Self::from_hex(&text, &path.display().to_string())
    }

    /// The key as 64 lowercase hexadecimal digits (the key file's format).
    pub fn to_hex(&self) -> String {
        self.secret.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// A new random key: 32 bytes of the kernel's random source (`/dev/urandom`).
    ///
    /// # Errors
    /// The random source cannot be read.
    pub fn generate() -> std::io::Result<Self> {
        use std::io::Read;
        let mut secret = [0u8; 32];
        std::fs::File::open("/dev/urandom")?.read_exact(&mut secret)?;
        Ok(Self::new(secret))
    }

    /// Writes the key to a new file in [`SigningKey::load`]'s format (64 hex digits and a
    /// newline), readable by its owner only (0600). An existing file is never overwritten.
    ///
    /// # Errors
    /// The file exists, or cannot be created or written.
    pub fn write_new(&self, path: &std::path::Path) -> std::io::Result<()> {
        use std::io::Write;
        use std::os::unix::fs::OpenOptionsExt;
        let mut f = std::fs::OpenOptions::new().write(true).create_new(true).mode(0o600).open(path)?;
        f.write_all(format!("{}\n", self.to_hex()).as_bytes())
    }

    /// The key as `mavlink-core` signs and verifies with it (a fresh timestamp state).
    pub fn signing_data(&self) -> SigningData {
        // sign_outgoing = true: a configured key signs everything we send.
        SigningData::from_config(SigningConfig::new(self.secret, self.link_id, true, self.allow_unsigned))
    }
}

/// One valid frame off the wire.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Sender system/component and sequence number.
    pub header: MavHeader,
    /// The decoded message.
    pub message: MavMessage,
    /// Whether the frame carried a (verified, if signing is configured) signature.
    pub signed: bool,
    /// The frame's bytes as received (for the `.tlog`).
    pub raw: Vec<u8>,
}

/// Incremental MAVLink 2 decoder for byte streams and datagrams.
pub struct Decoder {
    buf: Vec<u8>,
    signing: Option<Arc<SigningData>>,
    allow_unsigned: bool,
    /// Message ids accepted unsigned on a signed link (none by default).
    unsigned_ids: Vec<u32>,
    stats: Arc<LinkStats>,
}

impl Decoder {
    /// A decoder that counts into `stats`; with `signing`, it verifies signatures.
    pub fn new(stats: Arc<LinkStats>, signing: Option<(Arc<SigningData>, bool)>) -> Self {
        let (signing, allow_unsigned) = match signing {
            Some((s, allow)) => (Some(s), allow),
            None => (None, true),
        };
        Self { buf: Vec::with_capacity(4096), signing, allow_unsigned, unsigned_ids: Vec::new(), stats }
    }

    /// Verifies with another key from now on (or none): an autopilot whose key was just set
    /// with SETUP_SIGNING. The stream timestamps start afresh.
    pub fn set_signing(&mut self, signing: Option<(Arc<SigningData>, bool)>) {
        let (signing, allow_unsigned) = match signing {
            Some((s, allow)) => (Some(s), allow),
            None => (None, true),
        };
        self.signing = signing;
        self.allow_unsigned = allow_unsigned;
    }

    /// On a signed link, also accept unsigned frames of these message ids (an autopilot's
    /// exceptions for safety-critical messages, e.g. RADIO_STATUS).
    pub fn accept_unsigned_ids(mut self, ids: &[u32]) -> Self {
        self.unsigned_ids = ids.to_vec();
        self
    }

    /// Feeds bytes from a stream (serial, TCP) and appends every complete valid frame to `out`.
    /// An incomplete frame at the end stays buffered for the next call.
    pub fn push_stream(&mut self, bytes: &[u8], out: &mut Vec<Frame>) {
        LinkStats::add(&self.stats.rx_bytes, bytes.len() as u64);
        self.buf.extend_from_slice(bytes);
        self.drain(out, false);
    }

    /// Feeds one datagram (UDP): frames never span datagrams, so whatever is left at the end is
    /// counted as truncated and dropped.
    pub fn push_datagram(&mut self, bytes: &[u8], out: &mut Vec<Frame>) {
        LinkStats::add(&self.stats.rx_bytes, bytes.len() as u64);
        self.buf.clear();
        self.buf.extend_from_slice(bytes);
        self.drain(out, true);
    }

    fn drain(&mut self, out: &mut Vec<Frame>, datagram: bool) {
        let stats = Arc::clone(&self.stats);
        let mut pos = 0;
        let n = self.buf.len();
        while pos < n {
            // Skip to the next start byte.
            let Some(off) = self.buf[pos..].iter().position(|&b| b == STX_V2) else {
                LinkStats::add(&stats.garbage_bytes, (n - pos) as u64);
                pos = n;
                break;
            };
            LinkStats::add(&stats.garbage_bytes, off as u64);
            pos += off;
            let avail = n - pos;
            if avail < HEADER_LEN {
                break; // wait for the rest of the header
            }
            let b = &self.buf[pos..];
            let payload_len = b[1] as usize;
            let incompat = b[2];
            if incompat & !IFLAG_SIGNED != 0 {
                LinkStats::add(&stats.unsupported_flags, 1);
                LinkStats::add(&stats.garbage_bytes, 1);
                pos += 1;
                continue;
            }
            let msgid = u32::from_le_bytes([b[7], b[8], b[9], 0]);
            let extra_crc = MavMessage::extra_crc(msgid);
            let signed = incompat & IFLAG_SIGNED != 0;
            let frame_len = HEADER_LEN + payload_len + CRC_LEN + if signed { SIGNATURE_LEN } else { 0 };
            if extra_crc == 0 && MavMessage::default_message_from_id(msgid).is_none() {
                // Its CRC cannot be checked without the message's CRC_EXTRA. A whole frame that
                // ends where its datagram ends, or right before the next start byte, is a real
                // message of a dialect we do not know (PX4 streams ids 8, 380, 411, 436 that
                // common.xml lacks: AUTOPILOTS.md): skipped whole and counted as unknown, not as
                // line noise. Anything else is a false start (one byte of garbage), so that
                // garbage can never swallow the valid frame behind it. On a stream the byte after
                // the frame decides, so it waits for it.
                let whole = (datagram && avail == frame_len) || (avail > frame_len && b[frame_len] == STX_V2);
                if whole {
                    LinkStats::add(&stats.unknown_messages, 1);
                    pos += frame_len;
                } else if !datagram && avail <= frame_len {
                    break; // on a stream: wait for the rest and the byte after it
                } else {
                    LinkStats::add(&stats.garbage_bytes, 1);
                    pos += 1;
                }
                continue;
            }
            if avail < frame_len {
                break; // wait for the rest (or count as truncated below)
            }
            let crc_end = HEADER_LEN + payload_len;
            let crc = u16::from_le_bytes([b[crc_end], b[crc_end + 1]]);
            if crc != calculate_crc(&b[1..crc_end], extra_crc) {
                LinkStats::add(&stats.crc_errors, 1);
                LinkStats::add(&stats.garbage_bytes, 1);
                pos += 1;
                continue;
            }
            // A real frame from here on: it is consumed whole, accepted or not.
            let raw = &b[..frame_len];
            pos += frame_len;
            if !self.signature_ok(raw, signed, msgid) {
                continue;
            }
            let header = MavHeader { system_id: raw[5] as u32, component_id: raw[6], sequence: raw[4] };
            match MavMessage::parse(MavlinkVersion::V2, msgid, &raw[HEADER_LEN..crc_end]) {
                Ok(message) => {
                    LinkStats::add(&stats.rx_frames, 1);
                    out.push(Frame { header, message, signed, raw: raw.to_vec() });
                }
                Err(_) => LinkStats::add(&stats.decode_errors, 1),
            }
        }
        if datagram && pos < n {
            LinkStats::add(&stats.truncated_frames, 1);
            LinkStats::add(&stats.garbage_bytes, (n - pos) as u64);
            pos = n;
        }
        self.buf.drain(..pos);
    }

    fn signature_ok(&self, raw: &[u8], signed: bool, msgid: u32) -> bool {
        let Some(signing) = &self.signing else {
            return true; // no key configured: signatures are not checked (MAVLink's rule)
        };
        if !signed {
            if self.allow_unsigned || self.unsigned_ids.contains(&msgid) {
                return true;
            }
            LinkStats::add(&self.stats.unsigned_rejected, 1);
            return false;
        }
        // The signature: link id (1 byte), timestamp (6, little-endian), value (6).
        let sig = &raw[raw.len() - SIGNATURE_LEN..];
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&sig[1..7]);
        let stamp = u64::from_le_bytes(ts);
        let limit = signing_timestamp(std::time::SystemTime::now()) + (SIGNATURE_FUTURE_TOLERANCE_S * 1e5) as u64;
        if stamp > limit {
            LinkStats::add(&self.stats.signature_future_rejected, 1);
            return false;
        }
        let mut bytes = [0u8; consts::MAX_FRAME_SIZE];
        bytes[..raw.len()].copy_from_slice(raw);
        let msg = MAVLinkV2MessageRaw::from_bytes_unparsed(bytes);
        if signing.verify_signature(&msg) {
            true
        } else {
            LinkStats::add(&self.stats.bad_signature_rejected, 1);
            false
        }
    }
}

/// Signs a hand-built, unsigned MAVLink 2 frame (e.g. of a message outside the dialect, whose
/// CRC_EXTRA `extra_crc` the caller knows): sets the signed flag, recomputes the CRC (which covers
/// the flags) and appends the signature with `signing`'s link id and running timestamp, as
/// [`Encoder`] signs. Returns the frame unchanged if it is not a whole unsigned MAVLink 2 frame.
pub fn sign_frame(unsigned: &[u8], extra_crc: u8, signing: &SigningData) -> Vec<u8> {
    let whole = unsigned.len() >= HEADER_LEN + CRC_LEN
        && unsigned[0] == STX_V2
        && unsigned[2] & IFLAG_SIGNED == 0
        && unsigned.len() == HEADER_LEN + unsigned[1] as usize + CRC_LEN;
    if !whole {
        return unsigned.to_vec();
    }
    let crc_end = HEADER_LEN + unsigned[1] as usize;
    let mut bytes = [0u8; consts::MAX_FRAME_SIZE];
    bytes[..unsigned.len()].copy_from_slice(unsigned);
    bytes[2] |= IFLAG_SIGNED;
    let crc = calculate_crc(&bytes[1..crc_end], extra_crc);
    bytes[crc_end..crc_end + CRC_LEN].copy_from_slice(&crc.to_le_bytes());
    let mut raw = MAVLinkV2MessageRaw::from_bytes_unparsed(bytes);
    signing.sign_message(&mut raw);
    raw.raw_bytes().to_vec()
}

/// The unsigned MAVLink 2 frame of `message` under another sender's `header` (its system,
/// component and sequence number kept): for a man in the middle that rewrites one message of
/// a stream, as `boatland-sim bridge` does, so the receiver's sequence counting is undisturbed.
pub fn encode_as(header: MavHeader, message: &MavMessage) -> Vec<u8> {
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message(header, message);
    raw.raw_bytes().to_vec()
}

/// Serialises messages as MAVLink 2 frames from one system/component, with a running sequence
/// number, signed when a key is configured.
pub struct Encoder {
    system_id: u8,
    component_id: u8,
    sequence: u8,
    signing: Option<Arc<SigningData>>,
}

impl Encoder {
    /// An encoder for frames from `system_id`/`component_id`.
    pub fn new(system_id: u8, component_id: u8, signing: Option<Arc<SigningData>>) -> Self {
        Self { system_id, component_id, sequence: 0, signing }
    }

    /// Signs with another key from now on (or not at all); the sequence runs on.
    pub fn set_signing(&mut self, signing: Option<Arc<SigningData>>) {
        self.signing = signing;
    }

    /// The frame bytes of `message` (the sequence number advances).
    pub fn encode(&mut self, message: &MavMessage) -> Vec<u8> {
        let header = MavHeader {
            system_id: self.system_id as u32,
            component_id: self.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        let mut raw = MAVLinkV2MessageRaw::new();
        match &self.signing {
            Some(signing) => {
                raw.serialize_message_for_signing(header, message);
                signing.sign_message(&mut raw);
            }
            None => raw.serialize_message(header, message),
        }
        raw.raw_bytes().to_vec()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use boatland_dialect::boatland::*;

    fn heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0x0304_0000,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        })
    }

    fn decode_stream(chunks: &[&[u8]]) -> (Vec<Frame>, LinkStatsSnapshot) {
        let stats = Arc::new(LinkStats::default());
        let mut d = Decoder::new(Arc::clone(&stats), None);
        let mut out = Vec::new();
        for c in chunks {
            d.push_stream(c, &mut out);
        }
        (out, stats.snapshot())
    }

    #[test]
    fn canonical_heartbeat_bytes() {
        // Sequence 0, system 1, component 1: the exact MAVLink 2 bytes pymavlink produces for
        // this heartbeat (len 9, msgid 0, CRC_EXTRA 50).
        let bytes = Encoder::new(1, 1, None).encode(&heartbeat());
        assert_eq!(&bytes[..10], &[0xFD, 9, 0, 0, 0, 1, 1, 0, 0, 0]);
        assert_eq!(&bytes[10..19], &[0x00, 0x00, 0x04, 0x03, 2, 12, 1, 3, 3]);
        let crc = calculate_crc(&bytes[1..19], 50);
        assert_eq!(&bytes[19..], &crc.to_le_bytes());
    }

    #[test]
    fn split_stream_and_garbage_are_handled() {
        let mut enc = Encoder::new(1, 1, None);
        let a = enc.encode(&heartbeat());
        let b = enc.encode(&heartbeat());
        let mut stream = vec![0x00, 0xFD, 0x55, 0xFE, 0x01];
        stream.extend_from_slice(&a);
        let mut bad = b.clone();
        bad[12] ^= 0xFF; // CRC-bad copy
        stream.extend_from_slice(&bad);
        stream.extend_from_slice(&a[..7]); // truncated frame
        stream.extend_from_slice(&b);
        // Fed one byte at a time: nothing depends on chunk boundaries.
        let chunks: Vec<&[u8]> = stream.chunks(1).collect();
        let (frames, stats) = decode_stream(&chunks);
        assert_eq!(frames.len(), 2, "{stats:?}");
        assert_eq!(frames[0].header.sequence, 0);
        assert_eq!(frames[1].header.sequence, 1);
        assert!(stats.crc_errors >= 1, "{stats:?}");
        assert_eq!(stats.rx_frames, 2);
        assert_eq!(stats.garbage_bytes + (a.len() + b.len()) as u64, stream.len() as u64);
    }

    #[test]
    fn datagram_tail_counts_as_truncated() {
        let stats = Arc::new(LinkStats::default());
        let mut d = Decoder::new(Arc::clone(&stats), None);
        let f = Encoder::new(1, 1, None).encode(&heartbeat());
        let mut dg = f.clone();
        dg.extend_from_slice(&f[..15]);
        let mut out = Vec::new();
        d.push_datagram(&dg, &mut out);
        assert_eq!(out.len(), 1);
        let s = stats.snapshot();
        assert_eq!(s.truncated_frames, 1);
        assert_eq!(s.garbage_bytes, 15);
    }

    #[test]
    fn unknown_message_id_is_skipped_not_swallowing_the_next_frame() {
        let f = Encoder::new(1, 1, None).encode(&heartbeat());
        // A false start claiming 200 bytes of an unknown message, right before a valid frame.
        // On a stream it is judged once 210 bytes have come (they do not end on a start byte).
        let mut stream = vec![0xFD, 200, 0, 0, 0, 1, 1, 0xAA, 0xBB, 0xCC];
        for _ in 0..12 {
            stream.extend_from_slice(&f);
        }
        let (frames, stats) = decode_stream(&[&stream]);
        assert_eq!(frames.len(), 12);
        assert_eq!((stats.unknown_messages, stats.garbage_bytes), (0, 10));
        // In a datagram at once.
        let stats = Arc::new(LinkStats::default());
        let mut out = Vec::new();
        Decoder::new(Arc::clone(&stats), None).push_datagram(&stream[..10 + f.len()], &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(stats.snapshot().garbage_bytes, 10);
    }

    /// A whole MAVLink 2 frame of message `id` with `n` payload bytes (its CRC as a dialect that
    /// knew it would have made it: anything, we cannot check it).
    fn foreign_frame(id: u32, n: u8) -> Vec<u8> {
        let [a, b, c, _] = id.to_le_bytes();
        let mut v = vec![0xFD, n, 0, 0, 7, 1, 1, a, b, c];
        v.extend((0..n).map(|i| i.wrapping_mul(37)));
        v.extend([0x12, 0x34]);
        v
    }

    #[test]
    fn messages_outside_the_dialect_are_unknown_not_garbage() {
        // PX4's ids 8, 380, 411, 436 between known frames, in one datagram and on a stream.
        let hb = Encoder::new(1, 1, None).encode(&heartbeat());
        let mut bytes = Vec::new();
        for id in [8u32, 380, 411, 436] {
            bytes.extend_from_slice(&hb);
            bytes.extend(foreign_frame(id, 20));
        }
        let stats = Arc::new(LinkStats::default());
        let mut d = Decoder::new(Arc::clone(&stats), None);
        let mut out = Vec::new();
        d.push_datagram(&bytes, &mut out);
        assert_eq!(out.len(), 4);
        let s = stats.snapshot();
        assert_eq!((s.unknown_messages, s.garbage_bytes), (4, 0), "{s:?}");
        // A datagram holding only a foreign frame.
        d.push_datagram(&foreign_frame(436, 9), &mut out);
        assert_eq!(stats.snapshot().unknown_messages, 5);
        // On a stream, split anywhere: a foreign frame is judged by the byte after it, so the
        // last one waits for the next frame.
        let (frames, s) = decode_stream(&[&bytes[..30], &bytes[30..77], &bytes[77..]]);
        assert_eq!((frames.len(), s.unknown_messages, s.garbage_bytes), (4, 3, 0), "{s:?}");
        bytes.extend_from_slice(&hb);
        let (frames, s) = decode_stream(&[&bytes[..30], &bytes[30..77], &bytes[77..]]);
        assert_eq!(frames.len(), 5);
        assert_eq!((s.unknown_messages, s.garbage_bytes), (4, 0), "{s:?}");
    }

    #[test]
    fn signing_accepts_right_key_rejects_others() {
        let key = SigningKey::new([7; 32]);
        let other = SigningKey::new([8; 32]);
        let sd = Arc::new(key.signing_data());
        let stats = Arc::new(LinkStats::default());
        let mut d = Decoder::new(Arc::clone(&stats), Some((Arc::new(key.signing_data()), false)));
        let good = Encoder::new(1, 1, Some(sd)).encode(&heartbeat());
        let wrong = Encoder::new(1, 1, Some(Arc::new(other.signing_data()))).encode(&heartbeat());
        let unsigned = Encoder::new(1, 1, None).encode(&heartbeat());
        let mut out = Vec::new();
        for dg in [&good, &wrong, &unsigned] {
            d.push_datagram(dg, &mut out);
        }
        assert_eq!(out.len(), 1);
        assert!(out[0].signed);
        let s = stats.snapshot();
        assert_eq!((s.unsigned_rejected, s.bad_signature_rejected), (1, 1));
    }

    /// `frame` (signed) with its signature's timestamp set to `stamp` and signed again with `key`.
    fn restamped(frame: &[u8], key: &SigningKey, stamp: u64) -> Vec<u8> {
        let mut bytes = [0u8; consts::MAX_FRAME_SIZE];
        bytes[..frame.len()].copy_from_slice(frame);
        let mut raw = MAVLinkV2MessageRaw::from_bytes_unparsed(bytes);
        raw.signature_timestamp_bytes_mut().copy_from_slice(&stamp.to_le_bytes()[..6]);
        let mut value = [0u8; 6];
        raw.calculate_signature(&key.secret, &mut value);
        raw.signature_value_mut().copy_from_slice(&value);
        raw.raw_bytes().to_vec()
    }

    #[test]
    fn a_signature_from_the_future_is_rejected_and_locks_nothing_out() {
        let key = SigningKey::new([7; 32]);
        let stats = Arc::new(LinkStats::default());
        let mut d = Decoder::new(Arc::clone(&stats), Some((Arc::new(key.signing_data()), false)));
        let mut sender = Encoder::new(1, 1, Some(Arc::new(key.signing_data())));
        let now = signing_timestamp(std::time::SystemTime::now());
        let year = 365 * 86_400 * 100_000;
        let mut out = Vec::new();
        d.push_datagram(&sender.encode(&heartbeat()), &mut out);
        // Correctly signed, a year ahead: rejected before it can move the stream's timestamp.
        d.push_datagram(&restamped(&sender.encode(&heartbeat()), &key, now + year), &mut out);
        assert_eq!(out.len(), 1);
        // The sender's next frames, stamped by its correct clock, still get through.
        for _ in 0..3 {
            d.push_datagram(&sender.encode(&heartbeat()), &mut out);
        }
        assert_eq!(out.len(), 4);
        let s = stats.snapshot();
        assert_eq!((s.signature_future_rejected, s.bad_signature_rejected, s.signing_rejected()), (1, 0, 1), "{s:?}");
        // Within the tolerance ahead (a sender's clock 30 s fast) it is accepted.
        d.push_datagram(&restamped(&sender.encode(&heartbeat()), &key, now + 30 * 100_000), &mut out);
        assert_eq!(out.len(), 5);
    }

    #[test]
    fn unsigned_frames_of_allowed_ids_pass_a_signed_link() {
        let key = SigningKey::new([7; 32]);
        let stats = Arc::new(LinkStats::default());
        let mut d = Decoder::new(Arc::clone(&stats), Some((Arc::new(key.signing_data()), false))).accept_unsigned_ids(&[0]);
        let mut out = Vec::new();
        d.push_datagram(&Encoder::new(1, 1, None).encode(&heartbeat()), &mut out);
        assert_eq!(out.len(), 1, "HEARTBEAT (id 0) allowed unsigned");
        let att = MavMessage::ATTITUDE(ATTITUDE_DATA::default());
        d.push_datagram(&Encoder::new(1, 1, None).encode(&att), &mut out);
        assert_eq!((out.len(), stats.snapshot().unsigned_rejected), (1, 1));
    }

    #[test]
    fn a_hand_built_frame_signed_verifies() {
        let key = SigningKey::new([9; 32]);
        let unsigned = Encoder::new(1, 1, None).encode(&heartbeat());
        let signed = sign_frame(&unsigned, MavMessage::extra_crc(0), &key.signing_data());
        assert_eq!(signed.len(), unsigned.len() + SIGNATURE_LEN);
        let stats = Arc::new(LinkStats::default());
        let mut d = Decoder::new(Arc::clone(&stats), Some((Arc::new(key.signing_data()), false)));
        let mut out = Vec::new();
        d.push_datagram(&signed, &mut out);
        assert_eq!(out.len(), 1, "{:?}", stats.snapshot());
        assert!(out[0].signed);
        assert_eq!(sign_frame(&signed, MavMessage::extra_crc(0), &key.signing_data()), signed, "a signed frame is left alone");
    }

    #[test]
    fn a_key_file_others_can_read_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("boatland-key-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("signing.key");
        std::fs::write(&path, SigningKey::new([5; 32]).to_hex()).unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = SigningKey::load(&path).unwrap_err().to_string();
        assert!(e.contains("mode 0644") && e.contains("chmod 600") && e.contains("signing.key"), "{e}");
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert_eq!(SigningKey::load(&path).unwrap().secret, [5; 32]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn key_parsing() {
        let hex = "00".repeat(31) + "ff";
        assert_eq!(SigningKey::from_hex(&hex, "k").unwrap().secret[31], 0xff);
        let e = SigningKey::from_hex("abc", "key.txt").unwrap_err().to_string();
        assert!(e.contains("key.txt") && e.contains("64 hexadecimal"), "{e}");
        assert!(!format!("{:?}", SigningKey::new([1; 32])).contains("1, 1"));
    }
}
