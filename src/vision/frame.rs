//! 8-bit grayscale frames and the wire format of the simulator's frame stream.
//!
//! The mock autopilot serves rendered camera frames over TCP on loopback; the daemon's
//! stream source reads them. Each frame on the wire is a fixed 32-byte header followed by
//! `payload_len` bytes of pixels. All integers little-endian:
//!
//! | offset | size | field            | meaning                                                   |
//! |-------:|-----:|------------------|-----------------------------------------------------------|
//! | 0      | 4    | magic            | `b"BLFR"`                                                 |
//! | 4      | 2    | version          | [`FRAME_STREAM_VERSION`] (1)                              |
//! | 6      | 2    | format           | [`PixelFormat`] code: 0 = GRAY8 (row-major, no padding)   |
//! | 8      | 4    | width            | pixels, 1..=[`MAX_DIMENSION`]                             |
//! | 12     | 4    | height           | pixels, 1..=[`MAX_DIMENSION`]                             |
//! | 16     | 4    | sequence         | frame counter of the camera, +1 per captured frame (drops leave gaps) |
//! | 20     | 8    | capture_time_us  | exposure mid-point on the autopilot's boot clock, µs (the clock of `time_boot_ms` / `time_usec` in its MAVLink stream) |
//! | 28     | 4    | payload_len      | bytes of pixels that follow; width × height for GRAY8     |
//!
//! The capture time is on the autopilot's clock so that the daemon maps it to its own clock
//! with the same [`crate::clock::ClockSync`] it uses for the MAVLink stream: a frame
//! delivered late (latency) keeps the time it was taken.

use thiserror::Error;

/// The header's magic bytes.
pub const FRAME_MAGIC: [u8; 4] = *b"BLFR";
/// The header's version field.
pub const FRAME_STREAM_VERSION: u16 = 1;
/// Bytes in a header.
pub const FRAME_HEADER_LEN: usize = 32;
/// Largest width or height accepted (a 8K sensor), so that a corrupt header cannot ask for
/// gigabytes.
pub const MAX_DIMENSION: u32 = 8192;

/// Pixel formats on the stream. Sources that capture other formats (V4L2 YUYV, MJPEG) convert
/// to GRAY8 before the detector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelFormat {
    /// One byte per pixel, luminance.
    Gray8,
}

impl PixelFormat {
    pub fn code(self) -> u16 {
        match self {
            PixelFormat::Gray8 => 0,
        }
    }

    pub fn from_code(code: u16) -> Option<Self> {
        match code {
            0 => Some(PixelFormat::Gray8),
            _ => None,
        }
    }

    pub fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Gray8 => 1,
        }
    }
}

/// The header of one frame on the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameHeader {
    pub format: PixelFormat,
    pub width: u32,
    pub height: u32,
    pub sequence: u32,
    pub capture_time_us: u64,
    pub payload_len: u32,
}

/// What is wrong with a header.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum FrameHeaderError {
    #[error("frame header: bad magic {0:02x?} (expected \"BLFR\")")]
    Magic([u8; 4]),
    #[error("frame header: unsupported version {0} (this build reads version {FRAME_STREAM_VERSION})")]
    Version(u16),
    #[error("frame header: unknown pixel format code {0}")]
    Format(u16),
    #[error("frame header: size {width}x{height} outside 1..={MAX_DIMENSION}")]
    Size { width: u32, height: u32 },
    #[error("frame header: payload of {got} bytes, {width}x{height} needs {expected}")]
    Payload { got: u32, expected: u64, width: u32, height: u32 },
}

impl FrameHeader {
    /// The header of a GRAY8 frame of `width` × `height`.
    pub fn gray8(width: u32, height: u32, sequence: u32, capture_time_us: u64) -> Self {
        Self {
            format: PixelFormat::Gray8,
            width,
            height,
            sequence,
            capture_time_us,
            payload_len: width * height,
        }
    }

    pub fn encode(&self) -> [u8; FRAME_HEADER_LEN] {
        let mut b = [0u8; FRAME_HEADER_LEN];
        b[0..4].copy_from_slice(&FRAME_MAGIC);
        b[4..6].copy_from_slice(&FRAME_STREAM_VERSION.to_le_bytes());
        b[6..8].copy_from_slice(&self.format.code().to_le_bytes());
        b[8..12].copy_from_slice(&self.width.to_le_bytes());
        b[12..16].copy_from_slice(&self.height.to_le_bytes());
        b[16..20].copy_from_slice(&self.sequence.to_le_bytes());
        b[20..28].copy_from_slice(&self.capture_time_us.to_le_bytes());
        b[28..32].copy_from_slice(&self.payload_len.to_le_bytes());
        b
    }

    /// Parses and validates a header: magic, version, format, size, and a payload length that
    /// matches the size exactly.
    pub fn decode(b: &[u8; FRAME_HEADER_LEN]) -> Result<Self, FrameHeaderError> {
        let u16_at = |i: usize| u16::from_le_bytes([b[i], b[i + 1]]);
        let u32_at = |i: usize| u32::from_le_bytes(b[i..i + 4].try_into().unwrap());
        let magic: [u8; 4] = b[0..4].try_into().unwrap();
        if magic != FRAME_MAGIC {
            return Err(FrameHeaderError::Magic(magic));
        }
        let version = u16_at(4);
        if version != FRAME_STREAM_VERSION {
            return Err(FrameHeaderError::Version(version));
        }
        let code = u16_at(6);
        let format = PixelFormat::from_code(code).ok_or(FrameHeaderError::Format(code))?;
        let (width, height) = (u32_at(8), u32_at(12));
        if !(1..=MAX_DIMENSION).contains(&width) || !(1..=MAX_DIMENSION).contains(&height) {
            return Err(FrameHeaderError::Size { width, height });
        }
        let payload_len = u32_at(28);
        let expected = width as u64 * height as u64 * format.bytes_per_pixel() as u64;
        if payload_len as u64 != expected {
            return Err(FrameHeaderError::Payload { got: payload_len, expected, width, height });
        }
        Ok(Self {
            format,
            width,
            height,
            sequence: u32_at(16),
            capture_time_us: u64::from_le_bytes(b[20..28].try_into().unwrap()),
            payload_len,
        })
    }
}

/// An 8-bit grayscale image, row-major, `width * height` bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GrayImage {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<u8>,
}

impl GrayImage {
    pub fn new(width: u32, height: u32) -> Self {
        Self { width, height, pixels: vec![0; width as usize * height as usize] }
    }

    pub fn get(&self, x: u32, y: u32) -> u8 {
        self.pixels[y as usize * self.width as usize + x as usize]
    }
}

/// A captured frame with its capture time and camera sequence number.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub image: GrayImage,
    /// Camera frame counter (gaps are drops).
    pub sequence: u32,
    /// Capture time on the source's clock, s ([`super::source::CaptureClock`]: the autopilot's
    /// boot clock for the simulator's stream, `CLOCK_MONOTONIC` for V4L2 buffers); the vision
    /// pipeline replaces it with the daemon's clock on arrival.
    pub capture_time_s: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_round_trips() {
        let h = FrameHeader::gray8(640, 480, 17, 12_345_678_901);
        let b = h.encode();
        assert_eq!(&b[0..4], b"BLFR");
        assert_eq!(FrameHeader::decode(&b), Ok(h));
    }

    #[test]
    fn bad_headers_are_named() {
        let good = FrameHeader::gray8(4, 3, 0, 0).encode();
        let mut b = good;
        b[0] = b'X';
        assert!(matches!(FrameHeader::decode(&b), Err(FrameHeaderError::Magic(_))));
        let mut b = good;
        b[4] = 9;
        assert_eq!(FrameHeader::decode(&b), Err(FrameHeaderError::Version(9)));
        let mut b = good;
        b[6] = 7;
        assert_eq!(FrameHeader::decode(&b), Err(FrameHeaderError::Format(7)));
        let mut b = good;
        b[8..12].copy_from_slice(&0u32.to_le_bytes());
        assert!(matches!(FrameHeader::decode(&b), Err(FrameHeaderError::Size { .. })));
        let mut b = good;
        b[12..16].copy_from_slice(&100_000u32.to_le_bytes());
        assert!(matches!(FrameHeader::decode(&b), Err(FrameHeaderError::Size { .. })));
        let mut b = good;
        b[28..32].copy_from_slice(&13u32.to_le_bytes());
        let e = FrameHeader::decode(&b).unwrap_err();
        assert!(e.to_string().contains("needs 12"), "{e}");
    }
}
