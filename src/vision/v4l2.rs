//! The drone's webcam through V4L2 (the `v4l` crate: mmap buffers), and the conversions of its
//! two usual formats to GRAY8.
//!
//! - **YUYV** (4:2:2, `Y0 U Y1 V`): the luminance is every other byte, so GRAY8 is a copy, no
//!   colour maths. Rows may be padded (`bytesperline`).
//! - **MJPEG**: each buffer is a JPEG, decoded straight to grayscale by OpenCV's `imdecode`
//!   (libjpeg-turbo skips the chroma). UVC cameras leave out the Huffman tables (the MJPEG
//!   convention); libjpeg-turbo supplies the standard ones, tested on such a buffer.
//!
//! Capture time: the kernel's buffer timestamp (`CLOCK_MONOTONIC`, start or end of exposure
//! as the driver says), not the time we dequeued it. Two buffers only, so a frame waits at most
//! one frame period in the queue; the pipeline's capture thread dequeues continuously.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use v4l::buffer::Type;
use v4l::io::traits::CaptureStream;
use v4l::video::Capture;
use v4l::{Device, FourCC};

use super::frame::{Frame, GrayImage};
use super::source::{CaptureClock, FrameSource, SourceError};

/// The pixel formats we ask a camera for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CaptureFormat {
    /// Uncompressed 4:2:2: no decode cost, but USB 2 carries 640x480 at 30 fps at most.
    Yuyv,
    /// JPEG per frame: higher resolutions and rates over USB 2, a decode per frame (~2 ms at
    /// 640x480), and compression artefacts at tag edges.
    Mjpeg,
}

impl CaptureFormat {
    fn fourcc(self) -> FourCC {
        match self {
            CaptureFormat::Yuyv => FourCC::new(b"YUYV"),
            CaptureFormat::Mjpeg => FourCC::new(b"MJPG"),
        }
    }
}

/// YUYV (`Y0 U Y1 V`) → GRAY8. `stride` is the bytes per row (≥ 2 × width).
///
/// # Errors
/// A buffer too short for the size, or a stride under 2 × width.
pub fn yuyv_to_gray(buf: &[u8], width: u32, height: u32, stride: usize) -> Result<GrayImage, String> {
    let (w, h) = (width as usize, height as usize);
    if w == 0 || h == 0 || w % 2 != 0 {
        return Err(format!("YUYV size {width}x{height}: the width must be even and nonzero"));
    }
    if stride < 2 * w {
        return Err(format!("YUYV stride {stride} under 2 x width ({})", 2 * w));
    }
    let need = stride * (h - 1) + 2 * w;
    if buf.len() < need {
        return Err(format!("YUYV buffer of {} bytes, {width}x{height} (stride {stride}) needs {need}", buf.len()));
    }
    let mut pixels = Vec::with_capacity(w * h);
    for row in 0..h {
        let r = &buf[row * stride..row * stride + 2 * w];
        pixels.extend(r.iter().step_by(2));
    }
    Ok(GrayImage { width, height, pixels })
}

/// A compressed image (JPEG, PNG, ...) → GRAY8, through OpenCV.
///
/// # Errors
/// What OpenCV says, or that it could not decode the bytes.
pub fn decode_to_gray(bytes: &[u8]) -> Result<GrayImage, String> {
    use opencv::core::{Mat, MatTraitConst, MatTraitConstManual, CV_8UC1};
    if bytes.len() < 8 {
        return Err(format!("{} bytes is no image", bytes.len()));
    }
    let input = Mat::from_slice(bytes).map_err(|e| format!("OpenCV: {e}"))?;
    let m = opencv::imgcodecs::imdecode(&input, opencv::imgcodecs::IMREAD_GRAYSCALE).map_err(|e| format!("OpenCV imdecode: {e}"))?;
    if m.empty() || m.typ() != CV_8UC1 {
        return Err("not a decodable image (OpenCV imdecode gave nothing)".into());
    }
    let (w, h) = (m.cols() as u32, m.rows() as u32);
    let m = if m.is_continuous() { m } else { m.try_clone().map_err(|e| format!("OpenCV: {e}"))? };
    let data = m.data_bytes().map_err(|e| format!("OpenCV: {e}"))?;
    Ok(GrayImage { width: w, height: h, pixels: data.to_vec() })
}

/// A V4L2 camera.
pub struct V4l2Source {
    device: String,
    format: CaptureFormat,
    width: u32,
    height: u32,
    stride: usize,
    fps: f64,
    stream: v4l::io::mmap::Stream<'static>,
    stop: Arc<AtomicBool>,
    _dev: Device,
}

impl V4l2Source {
    /// Opens `device` (`/dev/video0`) and starts streaming `format` at `width` × `height` and
    /// `fps`. The driver may pick the nearest size or rate it has: a different size is an
    /// error (the calibration would not fit), a different rate is logged.
    ///
    /// # Errors
    /// [`SourceError::Fatal`] naming the device and what failed (open, format, rate, buffers).
    pub fn open(device: &str, format: CaptureFormat, width: u32, height: u32, fps: u32, stop: Arc<AtomicBool>) -> Result<Self, SourceError> {
        let fatal = |what: &str, e: std::io::Error| SourceError::Fatal(format!("camera {device}: {what}: {e}"));
        let dev = Device::with_path(device).map_err(|e| fatal("open", e))?;
        let mut fmt = dev.format().map_err(|e| fatal("read format", e))?;
        fmt.width = width;
        fmt.height = height;
        fmt.fourcc = format.fourcc();
        let got = dev.set_format(&fmt).map_err(|e| fatal("set format", e))?;
        if got.fourcc != format.fourcc() {
            return Err(SourceError::Fatal(format!("camera {device}: does not offer {format:?} (it gave {})", got.fourcc)));
        }
        if (got.width, got.height) != (width, height) {
            return Err(SourceError::Fatal(format!(
                "camera {device}: asked for {width}x{height}, the driver gave {}x{}",
                got.width, got.height
            )));
        }
        let params = dev.set_params(&v4l::video::capture::Parameters::with_fps(fps)).map_err(|e| fatal("set frame rate", e))?;
        let got_fps = params.interval.denominator as f64 / params.interval.numerator.max(1) as f64;
        if (got_fps - fps as f64).abs() > 0.5 {
            tracing::warn!("camera {device}: asked for {fps} fps, the driver runs {got_fps:.1}");
        }
        let mut stream = v4l::io::mmap::Stream::with_buffers(&dev, Type::VideoCapture, 2).map_err(|e| fatal("mmap buffers", e))?;
        stream.set_timeout(std::time::Duration::from_millis(200));
        let stride = if got.stride as usize >= 2 * width as usize { got.stride as usize } else { 2 * width as usize };
        Ok(Self { device: device.into(), format, width, height, stride, fps: got_fps, stream, stop, _dev: dev })
    }
}

impl FrameSource for V4l2Source {
    fn next_frame(&mut self) -> Result<Frame, SourceError> {
        loop {
            if self.stop.load(Ordering::Relaxed) {
                return Err(SourceError::Stopped);
            }
            let (buf, meta) = match self.stream.next() {
                Ok(x) => x,
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut || e.kind() == std::io::ErrorKind::WouldBlock => continue,
                Err(e) => return Err(SourceError::Fatal(format!("camera {}: dequeue: {e}", self.device))),
            };
            let used = &buf[..(meta.bytesused as usize).min(buf.len())];
            let image = match self.format {
                CaptureFormat::Yuyv => yuyv_to_gray(used, self.width, self.height, self.stride),
                CaptureFormat::Mjpeg => decode_to_gray(used),
            }
            .map_err(|e| SourceError::Transient(format!("camera {} frame {}: {e}", self.device, meta.sequence)))?;
            let t = meta.timestamp.sec as f64 + meta.timestamp.usec as f64 * 1e-6;
            return Ok(Frame { image, sequence: meta.sequence, capture_time_s: t });
        }
    }

    fn clock(&self) -> CaptureClock {
        CaptureClock::Monotonic
    }

    fn describe(&self) -> String {
        format!("v4l2 {} {}x{} {:?} {:.0} fps", self.device, self.width, self.height, self.format, self.fps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::replay::parse_pgm;

    const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/vision");

    #[test]
    fn recorded_yuyv_buffer_converts_to_its_luminance() {
        // A 64x48 YUYV buffer as a UVC camera delivers it (rows padded to 160 bytes), and the
        // luminance it holds.
        let buf = std::fs::read(format!("{FIXTURES}/yuyv-64x48-stride160.raw")).unwrap();
        let truth = parse_pgm(&std::fs::read(format!("{FIXTURES}/yuyv-64x48-luma.pgm")).unwrap()).unwrap();
        let gray = yuyv_to_gray(&buf, 64, 48, 160).unwrap();
        assert_eq!(gray, truth);
        assert!(yuyv_to_gray(&buf[..1000], 64, 48, 160).unwrap_err().contains("needs 7648"));
        assert!(yuyv_to_gray(&buf, 64, 48, 100).unwrap_err().contains("stride"));
        assert!(yuyv_to_gray(&buf, 63, 48, 160).unwrap_err().contains("even"));
    }

    #[test]
    fn recorded_mjpeg_buffer_without_huffman_tables_decodes() {
        // A 64x48 MJPEG buffer without DHT segment (as UVC cameras send), made from the YUYV
        // fixture through OpenCV's BT.601 video-range YUV → BGR (Y' = 1.164 (Y - 16)) and a
        // full-range JPEG: lossy, so within a few grey levels of that.
        let buf = std::fs::read(format!("{FIXTURES}/mjpeg-64x48-nodht.jpg")).unwrap();
        assert!(!buf.windows(2).any(|w| w == [0xFF, 0xC4]), "the fixture has no DHT");
        let truth = parse_pgm(&std::fs::read(format!("{FIXTURES}/yuyv-64x48-luma.pgm")).unwrap()).unwrap();
        let gray = decode_to_gray(&buf).unwrap();
        assert_eq!((gray.width, gray.height), (64, 48));
        let expected = |y: u8| (1.164 * (y as f64 - 16.0)).clamp(0.0, 255.0);
        let mean_err = gray.pixels.iter().zip(&truth.pixels).map(|(a, b)| (*a as f64 - expected(*b)).abs()).sum::<f64>() / truth.pixels.len() as f64;
        assert!(mean_err < 3.0, "mean error {mean_err} grey levels");
        // Garbage and truncation are errors, not crashes.
        assert!(decode_to_gray(b"garbage garbage").is_err());
        assert!(decode_to_gray(&buf[..buf.len() / 3]).map(|g| g.width).unwrap_or(0) <= 64);
    }

    /// Writes the fixtures above (run once: `cargo test --release --lib write_v4l2_fixtures --
    /// --ignored`): a luminance pattern, its YUYV buffer with arbitrary chroma and padded rows,
    /// and the same frame as a colour JPEG with its Huffman tables cut out.
    #[test]
    #[ignore]
    fn write_v4l2_fixtures() {
        use opencv::core::{Mat, MatTraitConst, Vector, CV_8UC2};
        let (w, h, stride) = (64usize, 48usize, 160usize);
        let mut luma = GrayImage::new(w as u32, h as u32);
        let mut buf = vec![0xEEu8; stride * h];
        for y in 0..h {
            for x in 0..w {
                let square = ((x / 8) + (y / 8)) % 2 == 0;
                let v = (40 + x * 2 + y) as u8 / if square { 1 } else { 2 } + 20;
                luma.pixels[y * w + x] = v;
                buf[y * stride + 2 * x] = v;
                buf[y * stride + 2 * x + 1] = if x % 2 == 0 { 118 + (y as u8 % 20) } else { 138 - (x as u8 % 20) };
            }
        }
        std::fs::create_dir_all(FIXTURES).unwrap();
        std::fs::write(format!("{FIXTURES}/yuyv-64x48-stride160.raw"), &buf).unwrap();
        std::fs::write(format!("{FIXTURES}/yuyv-64x48-luma.pgm"), crate::vision::replay::encode_pgm(&luma)).unwrap();
        let packed: Vec<u8> = (0..h).flat_map(|y| buf[y * stride..y * stride + 2 * w].to_vec()).collect();
        let yuyv = Mat::new_rows_cols_with_data(h as i32, w as i32 * 2, &packed).unwrap().reshape(2, h as i32).unwrap().try_clone().unwrap();
        assert_eq!(yuyv.typ(), CV_8UC2);
        let mut bgr = Mat::default();
        opencv::imgproc::cvt_color_def(&yuyv, &mut bgr, opencv::imgproc::COLOR_YUV2BGR_YUYV).unwrap();
        let mut jpg = Vector::<u8>::new();
        let params = Vector::<i32>::from_slice(&[opencv::imgcodecs::IMWRITE_JPEG_QUALITY, 95]);
        opencv::imgcodecs::imencode(".jpg", &bgr, &mut jpg, &params).unwrap();
        let jpg: Vec<u8> = jpg.iter().collect();
        // Cut every DHT segment (FF C4, 2-byte big-endian length).
        let mut out = Vec::new();
        let mut i = 0;
        while i < jpg.len() {
            if jpg[i] == 0xFF && jpg.get(i + 1) == Some(&0xC4) {
                let len = u16::from_be_bytes([jpg[i + 2], jpg[i + 3]]) as usize;
                i += 2 + len;
                continue;
            }
            if jpg[i] == 0xFF && jpg.get(i + 1) == Some(&0xDA) {
                out.extend_from_slice(&jpg[i..]);
                break;
            }
            out.push(jpg[i]);
            i += 1;
        }
        std::fs::write(format!("{FIXTURES}/mjpeg-64x48-nodht.jpg"), &out).unwrap();
    }

    #[test]
    fn a_missing_device_is_named() {
        let e = V4l2Source::open("/dev/video-none", CaptureFormat::Yuyv, 640, 480, 30, Arc::new(AtomicBool::new(false))).err().unwrap();
        assert!(e.to_string().starts_with("camera /dev/video-none: open"), "{e}");
    }
}
