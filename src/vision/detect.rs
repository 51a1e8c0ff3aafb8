//! AprilTag detection with Debian's libapriltag (3.3, tag36h11), corners delivered in the
//! board's order ([`super::board`]).
//!
//! # Corner order and orientation (verified by `corner_order_matches_the_board` below)
//! libapriltag's homography maps the tag's own square, `(-1,-1)..(1,1)` with x to the right and
//! y *down* in the tag's code image (`apriltag_to_image`), into the frame, and it returns
//! `p[0] = H(-1,+1)`, `p[1] = H(+1,+1)`, `p[2] = H(+1,-1)`, `p[3] = H(-1,-1)`: the code image's
//! bottom-left, bottom-right, top-right, top-left. A tag is mounted on the board with its code
//! image's top row towards board +y and its left column towards board -x (seen from above, the
//! way the simulator's renderer and [`super::synth`] draw it), so those are exactly board.rs's
//! `(-s/2,-s/2), (s/2,-s/2), (s/2,s/2), (-s/2,s/2)`: the library's order passes through as it is.
//!
//! # Pixel convention
//! [`super::camera::CameraModel`] (and OpenCV) put the centre of pixel `(i, j)` at `(i, j)`.
//! libapriltag puts it at `(i + 0.5, j + 0.5)` (it fits edges on pixel boundaries and rescales
//! decimated coordinates with `(p - 0.5) * d + 0.5`); the adapter subtracts the half pixel, so a
//! corner's coordinates mean the same thing to the pose fit as to the simulator's projection.
//! Without it every pose at 5 m is biased by about 5 mm sideways.
//!
//! # Memory and threads
//! The frame is handed to libapriltag in place (an `image_u8_t` header over the
//! [`GrayImage`]'s bytes, stride = width), so no copy; the family's code table lives as long as
//! the detector and is freed with it. A [`Detector`] may move between threads (it is one C
//! struct with its own worker pool) but is used by one at a time (`detect` takes `&mut self`).
//!
//! Garbage in (a buffer shorter than width × height, an image under 16 × 16 or over
//! [`super::frame::MAX_DIMENSION`]) gives no detections, never a crash.

use std::os::raw::c_int;
use std::ptr::NonNull;

use apriltag_sys as sys;
use nalgebra::{Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::frame::{GrayImage, MAX_DIMENSION};
use super::pose::TagCorners;

/// libapriltag's knobs, as the daemon's `[camera.detector]` section spells them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectorConfig {
    /// Quad detection on an image decimated by this factor, 1.0..=8.0 (`quad_decimate`).
    /// Default 1.5: on the simulator's rendered 640x480 frames (noise, water, exposure) it
    /// finds the 16 cm tag up to 4 m (the take-off height) at about a third of the cost of 1.0,
    /// where 2.0 loses it above about 2 m; the corners are still refined on the full image.
    /// Raise it for speed (the smallest readable tag grows with it), lower it to 1.0 to read the
    /// large tag from 5 m.
    pub decimation: f32,
    /// Worker threads of libapriltag's own pool, 1..=16 (`nthreads`). Default 1: the detector
    /// already has its own thread, and the drone's companion runs the control loop beside it.
    pub threads: u32,
    /// Sharpening of the decoded bits, 0.0..=1.0 (`decode_sharpening`). Default 0.25 (the
    /// library's): helps small tags on a soft webcam image.
    pub sharpening: f64,
    /// Gaussian blur before quad detection, pixels, 0.0..=5.0 (`quad_sigma`). Default 0 (none);
    /// 0.8 helps on very noisy images.
    pub blur_sigma: f32,
    /// Snap the quad's edges to strong gradients (`refine_edges`). Default true: better corners
    /// for the pose, at little cost.
    pub refine_edges: bool,
    /// Bit errors corrected while decoding, 0..=3. Default 1: tag36h11 has a minimum Hamming
    /// distance of 11, so one corrected bit keeps false decodes negligible; more costs memory
    /// (libapriltag's quick-decode table) and raises false positives.
    pub max_hamming: u32,
    /// Detections whose decision margin (how clearly the bits were read) is below this are
    /// dropped, 0.0..=255.0. Default 20: real tags read 60–200, noise that decodes reads < 15.
    pub min_decision_margin: f32,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            decimation: 1.5,
            threads: 1,
            sharpening: 0.25,
            blur_sigma: 0.0,
            refine_edges: true,
            max_hamming: 1,
            min_decision_margin: 20.0,
        }
    }
}

impl DetectorConfig {
    /// Checks every field's range.
    ///
    /// # Errors
    /// `(field, message)` for the first bad field (the field name without a section prefix).
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let f = |v: f64, lo: f64, hi: f64| v.is_finite() && (lo..=hi).contains(&v);
        if !f(self.decimation as f64, 1.0, 8.0) {
            return Err(("decimation", format!("{} must be within 1..=8", self.decimation)));
        }
        if !(1..=16).contains(&self.threads) {
            return Err(("threads", format!("{} must be within 1..=16", self.threads)));
        }
        if !f(self.sharpening, 0.0, 1.0) {
            return Err(("sharpening", format!("{} must be within 0..=1", self.sharpening)));
        }
        if !f(self.blur_sigma as f64, 0.0, 5.0) {
            return Err(("blur_sigma", format!("{} must be within 0..=5", self.blur_sigma)));
        }
        if self.max_hamming > 3 {
            return Err(("max_hamming", format!("{} must be within 0..=3", self.max_hamming)));
        }
        if !f(self.min_decision_margin as f64, 0.0, 255.0) {
            return Err(("min_decision_margin", format!("{} must be within 0..=255", self.min_decision_margin)));
        }
        Ok(())
    }
}

/// Why a detector could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DetectError {
    #[error("detector config: {0} = {1}")]
    Config(&'static str, String),
    #[error("libapriltag: {0} failed")]
    Library(&'static str),
}

/// One detection with what libapriltag says about it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagDetection {
    /// The tag's id and its corners, board order, CameraModel pixel convention.
    pub corners: TagCorners,
    /// Bits corrected to decode it.
    pub hamming: u32,
    /// How clearly the bits were read (average difference between a bit's intensity and the
    /// threshold); low values are doubtful.
    pub decision_margin: f32,
}

/// A libapriltag pose of one tag (`estimate_tag_pose`: homography, then orthogonal iteration,
/// the better of its two local minima), in the tag's own frame as libapriltag defines it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LibraryTagPose {
    pub id: u32,
    /// Rotation taking libapriltag's tag frame (x right, y down in the code image, z into the
    /// tag) to the camera frame.
    pub rotation_cam_tag: Matrix3<f64>,
    /// Tag centre in the camera frame, metres.
    pub position_cam_m: Vector3<f64>,
    /// The library's object-space error.
    pub error: f64,
}

/// A tag36h11 detector (see the module doc).
pub struct Detector {
    td: NonNull<sys::apriltag_detector_t>,
    family: NonNull<sys::apriltag_family_t>,
    config: DetectorConfig,
}

// SAFETY: the detector and its family are heap objects owned only by this struct; libapriltag
// keeps no thread-local state for them (its worker pool is created per detector), so moving the
// owner to another thread is sound. `detect` needs `&mut self`, so there is never concurrent use.
unsafe impl Send for Detector {}

impl std::fmt::Debug for Detector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Detector").field("family", &"tag36h11").field("config", &self.config).finish()
    }
}

/// The half pixel between libapriltag's pixel convention and the camera model's (module doc).
const PIXEL_CENTRE_OFFSET: f64 = 0.5;
/// Smallest image libapriltag is given.
const MIN_DIMENSION: u32 = 16;

impl Detector {
    /// A tag36h11 detector with these settings.
    ///
    /// # Errors
    /// [`DetectError::Config`] for an out-of-range setting, [`DetectError::Library`] if
    /// libapriltag cannot allocate.
    pub fn new(config: &DetectorConfig) -> Result<Detector, DetectError> {
        config.validate().map_err(|(k, m)| DetectError::Config(k, m))?;
        // SAFETY: plain constructors; null is checked.
        let family = NonNull::new(unsafe { sys::tag36h11_create() }).ok_or(DetectError::Library("tag36h11_create"))?;
        let Some(td) = NonNull::new(unsafe { sys::apriltag_detector_create() }) else {
            unsafe { sys::tag36h11_destroy(family.as_ptr()) };
            return Err(DetectError::Library("apriltag_detector_create"));
        };
        // SAFETY: td and family are valid; the detector borrows the family until it is destroyed
        // (Drop destroys the detector first).
        unsafe {
            sys::apriltag_detector_add_family_bits(td.as_ptr(), family.as_ptr(), config.max_hamming as c_int);
            let d = &mut *td.as_ptr();
            d.quad_decimate = config.decimation;
            d.quad_sigma = config.blur_sigma;
            d.nthreads = config.threads as c_int;
            d.refine_edges = config.refine_edges as c_int;
            d.decode_sharpening = config.sharpening;
            d.debug = 0;
        }
        Ok(Detector { td, family, config: *config })
    }

    pub fn config(&self) -> &DetectorConfig {
        &self.config
    }

    /// The board's tags seen in `image`: ids and corners (board order, camera-model pixels).
    /// Empty for an image with no tag, or a malformed one.
    pub fn detect(&mut self, image: &GrayImage) -> Vec<TagCorners> {
        self.detect_full(image).into_iter().map(|d| d.corners).collect()
    }

    /// As [`Detector::detect`], with each detection's Hamming distance and decision margin.
    pub fn detect_full(&mut self, image: &GrayImage) -> Vec<TagDetection> {
        let mut out = Vec::new();
        self.with_raw_detections(image, |det| {
            if let Some(d) = convert(det) {
                out.push(d);
            }
        });
        let min = self.config.min_decision_margin;
        out.retain(|d| d.decision_margin >= min);
        out
    }

    /// libapriltag's own per-tag pose (`estimate_tag_pose`) for each detection whose id has a
    /// size in `tag_size_m`, with the camera's pinhole intrinsics (no distortion: the library
    /// knows none). Used to compare pose methods (see `vision::pose`).
    pub fn detect_library_poses(
        &mut self,
        image: &GrayImage,
        tag_size_m: &dyn Fn(u32) -> Option<f64>,
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
    ) -> Vec<LibraryTagPose> {
        let min = self.config.min_decision_margin;
        let mut out = Vec::new();
        self.with_raw_detections(image, |det| {
            if det.decision_margin < min || det.id < 0 {
                return;
            }
            let Some(size) = tag_size_m(det.id as u32) else { return };
            let mut info = sys::apriltag_detection_info_t {
                det: det as *const _ as *mut _,
                tagsize: size,
                fx,
                fy,
                // libapriltag's pixel convention (module doc).
                cx: cx + PIXEL_CENTRE_OFFSET,
                cy: cy + PIXEL_CENTRE_OFFSET,
            };
            let mut pose = sys::apriltag_pose_t { R: std::ptr::null_mut(), t: std::ptr::null_mut() };
            // SAFETY: info points at a live detection; pose receives two fresh matrices that we
            // read and free below.
            let error = unsafe { sys::estimate_tag_pose(&mut info, &mut pose) };
            // SAFETY: R is 3x3 and t 3x1 when non-null (libapriltag's contract).
            unsafe {
                if !pose.R.is_null() && !pose.t.is_null() {
                    let r = std::slice::from_raw_parts((*pose.R).data.as_ptr(), 9);
                    let t = std::slice::from_raw_parts((*pose.t).data.as_ptr(), 3);
                    out.push(LibraryTagPose {
                        id: det.id as u32,
                        rotation_cam_tag: Matrix3::from_row_slice(r),
                        position_cam_m: Vector3::new(t[0], t[1], t[2]),
                        error,
                    });
                }
                matd_destroy(pose.R);
                matd_destroy(pose.t);
            }
        });
        out
    }

    /// Runs libapriltag on `image` and calls `f` on each raw detection (before any filter).
    fn with_raw_detections(&mut self, image: &GrayImage, mut f: impl FnMut(&sys::apriltag_detection_t)) {
        let (w, h) = (image.width, image.height);
        if !(MIN_DIMENSION..=MAX_DIMENSION).contains(&w) || !(MIN_DIMENSION..=MAX_DIMENSION).contains(&h) {
            return;
        }
        if image.pixels.len() < w as usize * h as usize {
            return;
        }
        // libapriltag reads the buffer and never writes it (it copies before decimating or
        // blurring), so handing it a pointer derived from a shared borrow is sound.
        let mut im = sys::image_u8_t { width: w as i32, height: h as i32, stride: w as i32, buf: image.pixels.as_ptr() as *mut u8 };
        // SAFETY: td is valid; im describes `image`'s bytes, alive for the call.
        let zs = unsafe { sys::apriltag_detector_detect(self.td.as_ptr(), &mut im) };
        if zs.is_null() {
            return;
        }
        // SAFETY: zs is a zarray of `apriltag_detection_t*`, freed (with its detections) below.
        unsafe {
            let z = &*zs;
            let n = z.size.max(0) as usize;
            for i in 0..n {
                let p = *(z.data as *const *const sys::apriltag_detection_t).add(i);
                if let Some(det) = p.as_ref() {
                    f(det);
                }
            }
            sys::apriltag_detections_destroy(zs);
        }
    }
}

/// A raw detection → board-ordered corners in camera-model pixels; `None` for a non-finite one.
fn convert(det: &sys::apriltag_detection_t) -> Option<TagDetection> {
    if det.id < 0 || det.p.iter().flatten().any(|c| !c.is_finite()) {
        return None;
    }
    let corners_px = det.p.map(|[x, y]| Vector2::new(x - PIXEL_CENTRE_OFFSET, y - PIXEL_CENTRE_OFFSET));
    Some(TagDetection { corners: TagCorners { id: det.id as u32, corners_px }, hamming: det.hamming.max(0) as u32, decision_margin: det.decision_margin })
}

impl Drop for Detector {
    fn drop(&mut self) {
        // SAFETY: both were created in `new`; the detector goes first (it refers to the family).
        unsafe {
            sys::apriltag_detector_destroy(self.td.as_ptr());
            sys::tag36h11_destroy(self.family.as_ptr());
        }
    }
}

/// The tag36h11 code image of `id`: `(side, pixels)` row-major, one pixel per bit cell,
/// including the one-cell white border (10 × 10 for tag36h11: the black border square is the
/// inner 8 × 8). The top row goes towards board +y (module doc). `None` for an id outside the
/// family (0..587).
pub fn tag36h11_code_image(id: u32) -> Option<(u32, Vec<u8>)> {
    // SAFETY: create/destroy pairs; the image is copied out before it is freed.
    unsafe {
        let fam = sys::tag36h11_create();
        if fam.is_null() {
            return None;
        }
        let result = if id < (*fam).ncodes {
            let im = sys::apriltag_to_image(fam, id as c_int);
            if im.is_null() {
                None
            } else {
                let i = &*im;
                let (w, h, s) = (i.width as usize, i.height as usize, i.stride as usize);
                let mut px = Vec::with_capacity(w * h);
                for row in 0..h {
                    px.extend_from_slice(std::slice::from_raw_parts(i.buf.add(row * s), w));
                }
                sys::image_u8_destroy(im);
                (w == h).then_some((w as u32, px))
            }
        } else {
            None
        };
        sys::tag36h11_destroy(fam);
        result
    }
}

/// libapriltag's `matd_destroy`, which Debian's `libapriltag.so` does not export although its
/// pose API hands out `matd_t`s (and the `apriltag` crate's `Pose` frees them with it). A
/// `matd_t` is one `calloc` block (header and data together), so `free` releases it. Defined
/// once for the whole workspace here; remove it if the vendored static library is ever linked
/// (it exports its own).
///
/// # Safety
/// `m` is null or a matrix allocated by libapriltag and not yet freed.
#[no_mangle]
pub unsafe extern "C" fn matd_destroy(m: *mut sys::matd_t) {
    extern "C" {
        fn free(p: *mut std::ffi::c_void);
    }
    if !m.is_null() {
        free(m.cast());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{rot_x, rot_y, rot_z};
    use crate::vision::board::BoardLayout;
    use crate::vision::camera::CameraModel;
    use crate::vision::synth::{render_board, Scene};

    fn looking_down(tilt_x: f64, tilt_y: f64, yaw: f64) -> Matrix3<f64> {
        rot_x(tilt_x) * rot_y(tilt_y) * rot_x(std::f64::consts::PI) * rot_z(yaw)
    }

    #[test]
    fn config_ranges_are_checked() {
        assert!(Detector::new(&DetectorConfig::default()).is_ok());
        let bad = DetectorConfig { decimation: 0.5, ..DetectorConfig::default() };
        assert_eq!(Detector::new(&bad).unwrap_err(), DetectError::Config("decimation", "0.5 must be within 1..=8".into()));
        let bad = DetectorConfig { threads: 0, ..DetectorConfig::default() };
        assert!(Detector::new(&bad).unwrap_err().to_string().contains("threads = 0"));
        let bad = DetectorConfig { sharpening: f64::NAN, ..DetectorConfig::default() };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn code_images_come_from_the_family() {
        let (side, px) = tag36h11_code_image(0).unwrap();
        assert_eq!(side, 10);
        assert_eq!(px.len(), 100);
        // White outer border, black border square inside it.
        assert!(px[..10].iter().all(|&p| p == 255));
        assert!(px[11..19].iter().all(|&p| p == 0));
        assert_ne!(tag36h11_code_image(1).unwrap().1, px);
        assert!(tag36h11_code_image(587).is_none());
    }

    #[test]
    fn corner_order_matches_the_board() {
        // Rendered views of the dual board under several yaws and tilts: every detected
        // corner lands within half a pixel of the board corner the layout lists at the same
        // index, projected by the camera model (a wrong order would be off by a tag's side, a
        // wrong pixel convention by 0.5 px on average). Measured: worst 0.46 px, on the
        // axis-aligned view (edges parallel to the pixel grid are the quad fit's worst case),
        // mean offset 0.016 px.
        let layout = BoardLayout::dual();
        let cam = CameraModel { distortion: [0.0; 5], ..CameraModel::default() };
        let mut det = Detector::new(&DetectorConfig { decimation: 1.0, ..DetectorConfig::default() }).unwrap();
        let mut worst: f64 = 0.0;
        let mut bias = Vector2::zeros();
        let mut n = 0;
        for (i, &(tx, ty, yaw)) in [(0.0, 0.0, 0.0), (0.1, -0.05, 0.8), (-0.15, 0.2, 2.5), (0.3, 0.1, -1.9)].iter().enumerate() {
            let r = looking_down(tx, ty, yaw);
            let t = Vector3::new(0.03 * i as f64, -0.02, 0.7);
            let scene = Scene::new(layout.clone(), cam).with_pose(r, t);
            let img = render_board(&scene);
            let found = det.detect(&img);
            assert_eq!(found.len(), 2, "case {i}: {found:?}");
            for d in &found {
                let k = layout.index_of(d.id).unwrap();
                for (c, px) in layout.corners(k).iter().zip(d.corners_px.iter()) {
                    let truth = cam.project(&(r * c + t)).unwrap();
                    worst = worst.max((truth - px).norm());
                    bias += px - truth;
                    n += 1;
                }
            }
        }
        bias /= n as f64;
        assert!(worst < 0.5, "worst corner error {worst} px");
        assert!(bias.norm() < 0.05, "mean corner offset {bias:?} px (pixel convention)");
    }

    #[test]
    fn garbage_images_give_nothing() {
        let mut det = Detector::new(&DetectorConfig::default()).unwrap();
        assert!(det.detect(&GrayImage::new(8, 8)).is_empty());
        let short = GrayImage { width: 640, height: 480, pixels: vec![0; 100] };
        assert!(det.detect(&short).is_empty());
        let mut noise = GrayImage::new(320, 240);
        let mut x: u32 = 1;
        for p in noise.pixels.iter_mut() {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            *p = x as u8;
        }
        assert!(det.detect(&noise).is_empty());
    }
}
