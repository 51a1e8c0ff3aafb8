//! Replay of recorded frames: a directory of `.pgm` (binary P5, 8-bit) and `.png` files, read
//! in file-name order (name them `frame-000001.pgm`, ...) at a fixed rate.
//!
//! PGM is parsed here (it is ten lines); PNG (and anything else OpenCV's `imread` reads) is
//! decoded to grayscale by OpenCV. A file that does not decode is a [`SourceError::Transient`]
//! naming it, and the replay goes on with the next; a directory without frames is an error at
//! open.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::frame::{Frame, GrayImage, MAX_DIMENSION};
use super::source::{CaptureClock, FrameSource, SourceError};

/// Why an image file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ImageFileError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: {problem}", path.display())]
    Format { path: PathBuf, problem: String },
}

/// Parses a binary PGM (`P5`, maxval ≤ 255, comments allowed).
///
/// # Errors
/// A message saying what is wrong (magic, header field, maxval, size, truncated data).
pub fn parse_pgm(bytes: &[u8]) -> Result<GrayImage, String> {
    if bytes.len() < 2 || &bytes[..2] != b"P5" {
        return Err("not a binary PGM (no P5 magic)".into());
    }
    let mut i = 2;
    let mut fields = [0u64; 3];
    for (k, f) in fields.iter_mut().enumerate() {
        // Whitespace and comments before each field.
        loop {
            match bytes.get(i) {
                Some(b'#') => {
                    while bytes.get(i).is_some_and(|&b| b != b'\n') {
                        i += 1;
                    }
                }
                Some(b) if b.is_ascii_whitespace() => i += 1,
                _ => break,
            }
        }
        let start = i;
        while bytes.get(i).is_some_and(|b| b.is_ascii_digit()) && i - start < 10 {
            i += 1;
        }
        let name = ["width", "height", "maxval"][k];
        *f = std::str::from_utf8(&bytes[start..i]).ok().and_then(|s| s.parse().ok()).ok_or(format!("bad {name} in the PGM header"))?;
    }
    // Exactly one whitespace byte before the data.
    if !bytes.get(i).is_some_and(|b| b.is_ascii_whitespace()) {
        return Err("no whitespace after the PGM header".into());
    }
    i += 1;
    let [w, h, maxval] = fields;
    if maxval == 0 || maxval > 255 {
        return Err(format!("maxval {maxval}: only 8-bit PGM (maxval 1..=255) is read"));
    }
    if !(1..=MAX_DIMENSION as u64).contains(&w) || !(1..=MAX_DIMENSION as u64).contains(&h) {
        return Err(format!("size {w}x{h} outside 1..={MAX_DIMENSION}"));
    }
    let n = (w * h) as usize;
    let data = bytes.get(i..i + n).ok_or(format!("truncated: {w}x{h} needs {n} bytes of pixels, the file has {}", bytes.len() - i))?;
    let mut pixels = data.to_vec();
    if maxval != 255 {
        for p in &mut pixels {
            *p = ((*p as u64 * 255 + maxval / 2) / maxval).min(255) as u8;
        }
    }
    Ok(GrayImage { width: w as u32, height: h as u32, pixels })
}

/// A binary PGM of `image`.
pub fn encode_pgm(image: &GrayImage) -> Vec<u8> {
    let mut b = format!("P5\n{} {}\n255\n", image.width, image.height).into_bytes();
    b.extend_from_slice(&image.pixels);
    b
}

/// Reads an image file as 8-bit grayscale: PGM here, anything else through OpenCV.
///
/// # Errors
/// [`ImageFileError`] naming the file.
pub fn read_gray(path: &Path) -> Result<GrayImage, ImageFileError> {
    let is_pgm = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("pgm"));
    if is_pgm {
        let bytes = std::fs::read(path).map_err(|source| ImageFileError::Io { path: path.to_path_buf(), source })?;
        return parse_pgm(&bytes).map_err(|problem| ImageFileError::Format { path: path.to_path_buf(), problem });
    }
    let bytes = std::fs::read(path).map_err(|source| ImageFileError::Io { path: path.to_path_buf(), source })?;
    super::v4l2::decode_to_gray(&bytes).map_err(|problem| ImageFileError::Format { path: path.to_path_buf(), problem })
}

/// The image files of a directory (`.pgm`, `.png`, `.jpg`, `.jpeg`), sorted by name.
///
/// # Errors
/// The directory cannot be read.
pub fn image_files(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && p.extension().and_then(|e| e.to_str()).is_some_and(|e| ["pgm", "png", "jpg", "jpeg"].contains(&e.to_ascii_lowercase().as_str()))
        })
        .collect();
    v.sort();
    Ok(v)
}

/// Replays a directory of frames (see the module doc).
pub struct ReplaySource {
    dir: PathBuf,
    files: Vec<PathBuf>,
    next: usize,
    period: Duration,
    looped: bool,
    stop: Arc<AtomicBool>,
    due: Option<Instant>,
}

impl ReplaySource {
    /// Frames of `dir` at `rate_hz` (0 = as fast as they are read), from the first again
    /// after the last when `looped`.
    ///
    /// # Errors
    /// The directory cannot be read or holds no image file (both named).
    pub fn open(dir: &Path, rate_hz: f64, looped: bool, stop: Arc<AtomicBool>) -> Result<Self, SourceError> {
        let files = image_files(dir).map_err(|e| SourceError::Fatal(format!("replay directory {}: {e}", dir.display())))?;
        if files.is_empty() {
            return Err(SourceError::Fatal(format!("replay directory {}: no .pgm, .png or .jpg file", dir.display())));
        }
        let period = if rate_hz > 0.0 { Duration::from_secs_f64(1.0 / rate_hz) } else { Duration::ZERO };
        Ok(Self { dir: dir.to_path_buf(), files, next: 0, period, looped, stop, due: None })
    }

    pub fn len(&self) -> usize {
        self.files.len()
    }

    pub fn is_empty(&self) -> bool {
        self.files.is_empty()
    }
}

impl FrameSource for ReplaySource {
    fn next_frame(&mut self) -> Result<Frame, SourceError> {
        if self.stop.load(Ordering::Relaxed) {
            return Err(SourceError::Stopped);
        }
        if self.next >= self.files.len() {
            if !self.looped {
                return Err(SourceError::End);
            }
            self.next = 0;
        }
        if let Some(due) = self.due {
            while Instant::now() < due {
                if self.stop.load(Ordering::Relaxed) {
                    return Err(SourceError::Stopped);
                }
                std::thread::sleep((due - Instant::now()).min(Duration::from_millis(50)));
            }
        }
        self.due = Some(self.due.map_or_else(Instant::now, |d| d.max(Instant::now() - self.period)) + self.period);
        let seq = self.next as u32;
        let path = &self.files[self.next];
        self.next += 1;
        let image = read_gray(path).map_err(|e| SourceError::Transient(e.to_string()))?;
        Ok(Frame { image, sequence: seq, capture_time_s: 0.0 })
    }

    fn clock(&self) -> CaptureClock {
        CaptureClock::Arrival
    }

    fn describe(&self) -> String {
        format!("replay {} ({} frames)", self.dir.display(), self.files.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pgm_round_trips_and_garbage_is_named() {
        let mut img = GrayImage::new(5, 3);
        img.pixels.iter_mut().enumerate().for_each(|(i, p)| *p = i as u8 * 10);
        assert_eq!(parse_pgm(&encode_pgm(&img)).unwrap(), img);
        let commented = b"P5 # a comment\n5 3\n# another\n255\n".iter().copied().chain(img.pixels.iter().copied()).collect::<Vec<_>>();
        assert_eq!(parse_pgm(&commented).unwrap(), img);
        assert!(parse_pgm(b"P2\n1 1\n255\n0").unwrap_err().contains("P5"));
        assert!(parse_pgm(b"P5\n5 3\n65535\n").unwrap_err().contains("8-bit"));
        assert!(parse_pgm(b"P5\n5 3\n255\n\x01\x02").unwrap_err().contains("truncated"));
        assert!(parse_pgm(b"P5\nx 3\n255\n").unwrap_err().contains("width"));
        assert!(parse_pgm(b"P5\n99999 3\n255\n").unwrap_err().contains("outside"));
        // Scaled maxval.
        assert_eq!(parse_pgm(b"P5\n2 1\n15\n\x00\x0f").unwrap().pixels, vec![0, 255]);
    }

    #[test]
    fn garbage_never_panics_the_parsers() {
        // Seeded random byte strings (and prefixes that look right) through every parser of
        // outside input: each returns an error or a value, none panics.
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        for i in 0..400 {
            let len = (next() % 300) as usize;
            let mut b: Vec<u8> = (0..len).map(|_| next() as u8).collect();
            match i % 4 {
                0 => b.splice(0..0, b"P5\n".iter().copied()).for_each(drop),
                1 => b.splice(0..0, b"\xFF\xD8\xFF\xE0".iter().copied()).for_each(drop),
                2 => b.splice(0..0, b"image_width: 640\ncamera_matrix:\n  data: [".iter().copied()).for_each(drop),
                _ => {}
            }
            let _ = parse_pgm(&b);
            let _ = super::super::v4l2::decode_to_gray(&b);
            let _ = super::super::v4l2::yuyv_to_gray(&b, (next() % 64) as u32, (next() % 64) as u32, (next() % 200) as usize);
            let _ = super::super::calib::parse_camera_info(&String::from_utf8_lossy(&b), Path::new("x.yaml"));
            let mut h = [0u8; super::super::frame::FRAME_HEADER_LEN];
            h.iter_mut().zip(b.iter().chain(std::iter::repeat(&0))).for_each(|(o, v)| *o = *v);
            h[..4].copy_from_slice(b"BLFR");
            let _ = super::super::frame::FrameHeader::decode(&h);
        }
    }

    #[test]
    fn replay_reads_in_order_names_bad_files_and_ends() {
        let dir = std::env::temp_dir().join(format!("boatland-replay-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        assert!(ReplaySource::open(&dir, 0.0, false, Arc::clone(&stop)).err().unwrap().to_string().contains("no .pgm"));
        for i in 0..2u8 {
            let mut img = GrayImage::new(4, 4);
            img.pixels[0] = i;
            std::fs::write(dir.join(format!("frame-{i:03}.pgm")), encode_pgm(&img)).unwrap();
        }
        std::fs::write(dir.join("frame-002.png"), b"not a png").unwrap();
        std::fs::write(dir.join("notes.txt"), b"ignored").unwrap();
        let mut src = ReplaySource::open(&dir, 0.0, false, stop).unwrap();
        assert_eq!(src.len(), 3);
        assert_eq!(src.next_frame().unwrap().image.pixels[0], 0);
        let f = src.next_frame().unwrap();
        assert_eq!((f.image.pixels[0], f.sequence), (1, 1));
        let e = src.next_frame().unwrap_err().to_string();
        assert!(e.contains("frame-002.png"), "{e}");
        assert!(matches!(src.next_frame(), Err(SourceError::End)));
        std::fs::remove_dir_all(&dir).ok();
    }
}
