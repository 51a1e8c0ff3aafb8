//! The rendered camera: 8-bit grayscale frames of the deck, its marker board (true tag36h11
//! patterns) or a calibration chessboard, and the water around it, seen from the drone's true
//! camera pose through the true camera model (pinhole + Brown–Conrady distortion).
//!
//! # How
//! - At construction, one ray per pixel *corner* (a `(w+1) x (h+1)` grid of undistorted
//!   normalized coordinates) is computed from the camera model: distortion costs nothing per
//!   frame.
//! - Per frame, the deck plane and the water plane are each a homography of the ray, so a
//!   pixel corner maps to board or water coordinates with nine multiply-adds and a division.
//! - The frame is cut into 8x8 blocks. A block whose four corner rays fall in one flat region
//!   (a tag cell, the paper, the deck, the sky) is filled; one wholly on the water is shaded
//!   from a precomputed tileable texture with twinkling glints, its texture coordinates
//!   interpolated in fixed point. In the other blocks each pixel corner is classified: a pixel
//!   whose four corners share a flat region takes its value, one that straddles an edge is
//!   supersampled (`supersample`² rays in an N-rooks pattern, interpolated between its
//!   corners), so edges are antialiased by area coverage.
//! - Exposure (slow seeded drift), vignetting, optional veiling glare, then sensor noise (read
//!   noise plus shot noise, seeded by the frame number) and 8-bit quantisation.
//! - Motion blur: [`Renderer::render_blurred`] averages the radiance of several views over the
//!   exposure before the noise.
//! - Rows are rendered in parallel (rayon) in fixed bands; every random draw is a function of
//!   the seed, the frame number and the pixel, so a frame is bit-identical whatever the thread
//!   count.
//!
//! Pixel convention: OpenCV's, as [`CameraModel::project`]: pixel `(col, row)` has its centre at
//! `(col, row)` and covers `[col-0.5, col+0.5] x [row-0.5, row+0.5]`.
//!
//! # Invariants
//! No I/O, no clock: time is the deck's `time_s`, randomness comes from the seed and the frame
//! number.

pub mod shot;
pub mod tags;

use boatland::vision::board::BoardLayout;
use boatland::vision::camera::CameraModel;
use boatland::vision::frame::GrayImage;
use nalgebra::{Matrix3, Vector2, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::world::DeckState;

/// A calibration chessboard printed on the deck instead of the marker board.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Chessboard {
    /// Inner corners along board x (columns) and board y (rows); OpenCV's `patternSize`.
    pub inner_corners: [u32; 2],
    /// Side of one square, m.
    pub square_m: f64,
}

impl Chessboard {
    /// The inner corners in the board frame (z = 0), row by row from board (-x, +y): the first
    /// row is the top of the board seen from above, as OpenCV lists them for an upright view.
    pub fn corners(&self) -> Vec<Vector3<f64>> {
        let [nx, ny] = self.inner_corners;
        let s = self.square_m;
        let (x0, y0) = (-(nx as f64 - 1.0) * s / 2.0, (ny as f64 - 1.0) * s / 2.0);
        let mut v = Vec::with_capacity((nx * ny) as usize);
        for r in 0..ny {
            for c in 0..nx {
                v.push(Vector3::new(x0 + c as f64 * s, y0 - r as f64 * s, 0.0));
            }
        }
        v
    }
}

/// A bright veiling glare (sun in the lens, a reflection off the deck): a Gaussian blob of
/// extra light on the image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Glare {
    /// Centre of the blob, pixels.
    pub center_px: [f64; 2],
    /// Standard deviation of the blob, pixels, 1..2000.
    pub radius_px: f64,
    /// Peak extra radiance, in units of the white paper's, 0..20.
    pub strength: f64,
}

/// The renderer's settings. Defaults: a cheap webcam over a sunny sea.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RenderConfig {
    /// Sub-samples per axis in pixels that straddle an edge, 1..=8. Default 4 (16 samples:
    /// an N-rooks pattern: coverage in 1/16 steps, edge positions within about 0.03 px).
    pub supersample: u32,
    /// White paper around the tags (or the chessboard), beyond their black borders, m, 0..1.
    /// Default 0.02.
    pub paper_margin_m: f64,
    /// Reflectance of the paper, 0..1. Default 0.85.
    pub paper_albedo: f64,
    /// Reflectance of the ink (black cells), 0..1. Default 0.06.
    pub ink_albedo: f64,
    /// Reflectance of the deck around the board, 0..1. Default 0.35 (grey non-slip paint).
    pub deck_albedo: f64,
    /// Mean reflectance of the water, 0..1. Default 0.12.
    pub water_albedo: f64,
    /// Relative amplitude of the water's texture, 0..1. Default 0.5.
    pub water_contrast: f64,
    /// Size of the water texture's features, m, 0.01..100. Default 0.4.
    pub water_scale_m: f64,
    /// Drift of the water texture, m/s (NED north, east). Default `[0.3, 0.1]`.
    pub water_drift_mps: [f64; 2],
    /// Peak brightness of a sun glint on the water, in units of the paper's, 0..50. Default 3.
    pub glint_strength: f64,
    /// Fraction of the water's texture cells that hold a glint, 0..1. Default 0.01.
    pub glint_density: f64,
    /// Radiance of the sky (seen only when tilted past the horizon), in units of the paper's.
    /// Default 1.5.
    pub sky_radiance: f64,
    /// Digital numbers for the white paper at the mean exposure, 1..255. Default 200.
    pub exposure_dn: f64,
    /// Relative amplitude of the slow exposure drift (clouds, auto-exposure), 0..0.9. Default
    /// 0.15.
    pub exposure_variation: f64,
    /// Period of the exposure drift, s, 0.1..1000. Default 7.
    pub exposure_period_s: f64,
    /// Light fall-off at the image corners relative to the centre, 0..1. Default 0.25.
    pub vignetting: f64,
    /// Read noise, digital numbers (σ), 0..50. Default 1.5.
    pub read_noise_dn: f64,
    /// Shot noise: variance per digital number of signal, 0..10. Default 0.05 (σ 3.5 DN on the
    /// paper).
    pub shot_noise_per_dn: f64,
    /// Exposure time for motion blur, s, 0..0.1. Default 0 (no blur). Used by callers that
    /// sample views over the exposure ([`Renderer::render_blurred`]).
    pub exposure_time_s: f64,
    /// Views averaged over the exposure when it is > 0, 2..=32. Default 6.
    pub blur_samples: u32,
    /// Optional veiling glare.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub glare: Option<Glare>,
    /// A chessboard on the deck instead of the marker board (calibration images).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chessboard: Option<Chessboard>,
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self {
            supersample: 4,
            paper_margin_m: 0.02,
            paper_albedo: 0.85,
            ink_albedo: 0.06,
            deck_albedo: 0.35,
            water_albedo: 0.12,
            water_contrast: 0.5,
            water_scale_m: 0.4,
            water_drift_mps: [0.3, 0.1],
            glint_strength: 3.0,
            glint_density: 0.01,
            sky_radiance: 1.5,
            exposure_dn: 200.0,
            exposure_variation: 0.15,
            exposure_period_s: 7.0,
            vignetting: 0.25,
            read_noise_dn: 1.5,
            shot_noise_per_dn: 0.05,
            exposure_time_s: 0.0,
            blur_samples: 6,
            glare: None,
            chessboard: None,
        }
    }
}

impl RenderConfig {
    /// A clean frame: no noise, no exposure drift, no vignetting, no glints (for geometric
    /// checks).
    pub fn clean() -> Self {
        Self {
            exposure_variation: 0.0,
            vignetting: 0.0,
            read_noise_dn: 0.0,
            shot_noise_per_dn: 0.0,
            glint_strength: 0.0,
            ..Self::default()
        }
    }

    /// Checks every field against its range.
    ///
    /// # Errors
    /// A message naming the first bad key.
    pub fn validate(&self) -> Result<(), String> {
        let check = |name: &str, v: f64, lo: f64, hi: f64| -> Result<(), String> {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(format!("render.{name} = {v} must be within {lo}..={hi}"))
            }
        };
        if !(1..=8).contains(&self.supersample) {
            return Err(format!("render.supersample = {} must be within 1..=8", self.supersample));
        }
        if !(2..=32).contains(&self.blur_samples) {
            return Err(format!("render.blur_samples = {} must be within 2..=32", self.blur_samples));
        }
        check("paper_margin_m", self.paper_margin_m, 0.0, 1.0)?;
        check("paper_albedo", self.paper_albedo, 0.0, 1.0)?;
        check("ink_albedo", self.ink_albedo, 0.0, 1.0)?;
        check("deck_albedo", self.deck_albedo, 0.0, 1.0)?;
        check("water_albedo", self.water_albedo, 0.0, 1.0)?;
        check("water_contrast", self.water_contrast, 0.0, 1.0)?;
        check("water_scale_m", self.water_scale_m, 0.01, 100.0)?;
        check("water_drift_mps[0]", self.water_drift_mps[0], -20.0, 20.0)?;
        check("water_drift_mps[1]", self.water_drift_mps[1], -20.0, 20.0)?;
        check("glint_strength", self.glint_strength, 0.0, 50.0)?;
        check("glint_density", self.glint_density, 0.0, 1.0)?;
        check("sky_radiance", self.sky_radiance, 0.0, 50.0)?;
        check("exposure_dn", self.exposure_dn, 1.0, 255.0)?;
        check("exposure_variation", self.exposure_variation, 0.0, 0.9)?;
        check("exposure_period_s", self.exposure_period_s, 0.1, 1000.0)?;
        check("vignetting", self.vignetting, 0.0, 1.0)?;
        check("read_noise_dn", self.read_noise_dn, 0.0, 50.0)?;
        check("shot_noise_per_dn", self.shot_noise_per_dn, 0.0, 10.0)?;
        check("exposure_time_s", self.exposure_time_s, 0.0, 0.1)?;
        if let Some(g) = &self.glare {
            check("glare.center_px[0]", g.center_px[0], -1e4, 1e4)?;
            check("glare.center_px[1]", g.center_px[1], -1e4, 1e4)?;
            check("glare.radius_px", g.radius_px, 1.0, 2000.0)?;
            check("glare.strength", g.strength, 0.0, 20.0)?;
        }
        if let Some(c) = &self.chessboard {
            if c.inner_corners.iter().any(|&n| !(2..=40).contains(&n)) {
                return Err(format!("render.chessboard.inner_corners = {:?} must each be within 2..=40", c.inner_corners));
            }
            check("chessboard.square_m", c.square_m, 0.002, 1.0)?;
        }
        Ok(())
    }
}

/// Why a renderer cannot be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RenderError {
    #[error("{0}")]
    Config(String),
    #[error("camera model: {0}")]
    Camera(String),
    #[error("board: {0}")]
    Board(String),
    #[error(transparent)]
    Tag(#[from] tags::TagError),
}

/// What the camera looks at, at one instant: its optical centre and orientation in NED, and
/// the deck (board origin, orientation and size; the water is the plane z = 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Optical centre, NED, m.
    pub camera_position_ned_m: Vector3<f64>,
    /// Rotation taking camera-frame vectors to NED.
    pub rotation_ned_cam: Matrix3<f64>,
    /// The deck at the instant (its `time_s` drives the water and the exposure drift).
    pub deck: DeckState,
}

impl View {
    /// The board at `rotation_cam_board`, `position_cam_m` in the camera frame (a
    /// [`boatland::vision::pose::BoardPose`]'s convention), on a still, level deck of
    /// `deck_size_m` (board x, y) whose surface is `deck_height_m` above the water; the camera
    /// carries the tilt. For fixtures and calibration renders.
    pub fn board_in_camera(
        rotation_cam_board: Matrix3<f64>,
        position_cam_m: Vector3<f64>,
        deck_size_m: [f64; 2],
        deck_height_m: f64,
        time_s: f64,
    ) -> View {
        let rotation_ned_board = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
        let board = Vector3::new(0.0, 0.0, -deck_height_m);
        let rotation_ned_cam = rotation_ned_board * rotation_cam_board.transpose();
        let camera = board - rotation_ned_cam * position_cam_m;
        let deck = DeckState {
            time_s,
            position_ned_m: board,
            rotation_ned_board,
            velocity_ned_mps: Vector3::zeros(),
            angular_velocity_ned_radps: Vector3::zeros(),
            yaw_rad: 0.0,
            yaw_rate_radps: 0.0,
            hull_velocity_ned_mps: Vector3::zeros(),
            half_size_m: [deck_size_m[0] / 2.0, deck_size_m[1] / 2.0],
        };
        View { camera_position_ned_m: camera, rotation_ned_cam, deck }
    }

    /// The true board pose in the camera frame: rotation board → camera, board origin in the
    /// camera frame.
    pub fn board_pose_in_camera(&self) -> (Matrix3<f64>, Vector3<f64>) {
        let r = self.rotation_ned_cam.tr_mul(&self.deck.rotation_ned_board);
        let t = self.rotation_ned_cam.tr_mul(&(self.deck.position_ned_m - self.camera_position_ned_m));
        (r, t)
    }
}

/// The camera's true view in `world` now.
pub fn world_view(world: &crate::world::World) -> View {
    let (c, r) = world.camera_pose();
    View { camera_position_ned_m: c, rotation_ned_cam: r, deck: world.deck() }
}

/// `n` views evenly over an exposure of `exposure_s` centred on now (motion blur): the camera
/// carried by the drone's velocity and body rates, the deck at each instant. `exposure_s` 0 or
/// `n` < 2: the view now alone.
pub fn exposure_views(world: &crate::world::World, exposure_s: f64, n: u32) -> Vec<View> {
    let now = world_view(world);
    if !(exposure_s > 0.0) || n < 2 {
        return vec![now];
    }
    let d = world.drone();
    let cam = world.true_camera();
    let (r_body_cam, offset) = (cam.rotation_body_cam, cam.offset_body);
    let w = Vector3::new(d.attitude.roll_rate_radps, d.attitude.pitch_rate_radps, d.attitude.yaw_rate_radps);
    (0..n)
        .map(|k| {
            let dt = exposure_s * (k as f64 / (n - 1) as f64 - 0.5);
            let r = d.rotation_ned_body * boatland::geometry::exp_so3(&(w * dt));
            View {
                camera_position_ned_m: d.position_ned_m + d.velocity_ned_mps * dt + r * offset,
                rotation_ned_cam: r * r_body_cam,
                deck: world.deck_at(world.time_s() + dt),
            }
        })
        .collect()
}

/// A printed grid of square cells on the board (a tag's 8 x 8 cells, or the chessboard).
#[derive(Debug, Clone)]
struct Grid {
    /// Board coordinates of the grid's top-left corner seen from above (min x, max y), m.
    x0: f64,
    y0: f64,
    cell_m: f64,
    inv_cell: f64,
    cols: usize,
    rows: usize,
    /// Row-major, row 0 at max y; `true` = white.
    white: Vec<bool>,
    /// First region id of this grid's cells.
    id_base: u32,
}

const SKY: u32 = u32::MAX;
const WATER: u32 = u32::MAX - 1;
const DECK: u32 = u32::MAX - 2;
const PAPER: u32 = u32::MAX - 3;

/// Side of the water texture tile, texels (a power of two; 64 kB of f32 stays in cache).
const TILE: usize = 128;
/// Side of the glint tile, texels (a power of two; one byte each).
const GLINT_TILE: usize = 256;
/// Phases of the glints' twinkle (each glint is lit in some of them).
const GLINT_PHASES: usize = 4;
/// Side of the blocks a frame is rendered in, pixels (a band of this many rows per parallel
/// task).
const BLOCK: usize = 8;

/// What a block of pixels holds.
enum BlockKind {
    /// One flat region throughout.
    Flat(u32),
    /// Water throughout: the water-plane coordinates of its four corners.
    Water([(f64, f64); 4]),
    /// Anything else: pixel by pixel.
    Mixed,
}
/// Entries of the standard normal table the noise draws from.
const NORMAL_TABLE: usize = 4096;

/// The renderer of one camera and one board. Cheap to share between threads (`&self`).
#[derive(Debug, Clone)]
pub struct Renderer {
    cfg: RenderConfig,
    width: usize,
    height: usize,
    /// Undistorted normalized coordinates of the pixel corners, `(width+1) x (height+1)`.
    rays: Vec<[f32; 2]>,
    grids: Vec<Grid>,
    /// The paper's rectangle in board coordinates: min x, max x, min y, max y.
    paper: [f64; 4],
    /// Water texture (relative radiance around 1), `TILE x TILE`, tileable.
    water: Vec<f32>,
    /// Glint tile, `GLINT_TILE x GLINT_TILE`: 0 = no glint, else the low nibble is the
    /// brightness (1..=15) and bit `4 + phase` says whether it is lit in that twinkle phase.
    glints: Vec<u8>,
    /// Noise σ by digital number (0..=255), DN.
    sigma: Vec<f32>,
    normal: Vec<f32>,
    /// Sub-sample positions within a pixel (fractions of its corner-to-corner span): an
    /// N-rooks pattern stratified in `supersample` x `supersample` cells, so an edge along a
    /// row or a column sees N = supersample² distinct positions (coverage in 1/N steps), not
    /// `supersample` as a regular grid would.
    samples: Vec<(f32, f32)>,
    /// Vignetting factor of each pixel, row-major.
    vignette: Vec<f32>,
    /// Water texels per metre.
    texels_per_m: f64,
    /// The water's mean radiance, its texture's relative amplitude, and a glint's radiance per
    /// brightness step.
    water_base: f32,
    water_contrast: f32,
    glint_unit: f32,
    seed: u64,
    exposure_phase: [f64; 2],
}

/// Per-frame geometry: the board and water homographies of the ray.
#[derive(Debug, Clone, Copy)]
struct Geometry {
    /// Ray → board (x, y, w); valid when w > 0.
    board: [[f64; 3]; 3],
    /// Ray → water (x, y, w) in metres NED; valid when w > 0 (ray going down).
    water: [[f64; 3]; 3],
    half: [f64; 2],
    /// Water texture offset (drift over time), m.
    drift: [f64; 2],
    glint_phase: usize,
    /// The drift in texels, 16.16 fixed point.
    drift_fixed: [i64; 2],
}

#[inline]
fn apply(m: &[[f64; 3]; 3], x: f64, y: f64) -> (f64, f64, f64) {
    (
        m[0][0] * x + m[0][1] * y + m[0][2],
        m[1][0] * x + m[1][1] * y + m[1][2],
        m[2][0] * x + m[2][1] * y + m[2][2],
    )
}

/// splitmix64: the renderer's hash for seeds and per-row noise streams.
#[inline]
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A tileable value-noise texture: `octaves` lattices of period TILE/2^k, smoothstep-blended.
fn value_noise_tile(seed: u64, octaves: u32) -> Vec<f32> {
    let mut out = vec![0f32; TILE * TILE];
    let mut amp = 1.0f32;
    let mut total = 0.0f32;
    for o in 0..octaves {
        let cells = 4usize << o; // lattice points per tile side
        let lattice: Vec<f32> =
            (0..cells * cells).map(|i| (mix(seed ^ ((o as u64) << 40) ^ i as u64) >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0).collect();
        let step = TILE / cells;
        for y in 0..TILE {
            let (cy, fy) = (y / step, (y % step) as f32 / step as f32);
            let sy = fy * fy * (3.0 - 2.0 * fy);
            for x in 0..TILE {
                let (cx, fx) = (x / step, (x % step) as f32 / step as f32);
                let sx = fx * fx * (3.0 - 2.0 * fx);
                let l = |i: usize, j: usize| lattice[(j % cells) * cells + (i % cells)];
                let a = l(cx, cy) + (l(cx + 1, cy) - l(cx, cy)) * sx;
                let b = l(cx, cy + 1) + (l(cx + 1, cy + 1) - l(cx, cy + 1)) * sx;
                out[y * TILE + x] += amp * (a + (b - a) * sy);
            }
        }
        total += amp;
        amp *= 0.5;
    }
    for v in &mut out {
        *v /= total;
    }
    out
}

impl Renderer {
    /// A renderer for `camera` (the true model, distortion included) and `layout` (ignored when
    /// `cfg.chessboard` is set), with noise drawn from `seed`.
    ///
    /// # Errors
    /// An invalid config, camera model or board, or a tag id outside tag36h11.
    pub fn new(cfg: &RenderConfig, camera: &CameraModel, layout: &BoardLayout, seed: u64) -> Result<Renderer, RenderError> {
        cfg.validate().map_err(RenderError::Config)?;
        camera.validate().map_err(RenderError::Camera)?;
        let (width, height) = (camera.width_px as usize, camera.height_px as usize);
        let mut rays = Vec::with_capacity((width + 1) * (height + 1));
        for r in 0..=height {
            for c in 0..=width {
                let n = camera.undistort(Vector2::new(c as f64 - 0.5, r as f64 - 0.5));
                rays.push([n.x as f32, n.y as f32]);
            }
        }
        let mut grids = Vec::new();
        let mut next_id = 0u32;
        if let Some(cb) = &cfg.chessboard {
            let cols = cb.inner_corners[0] as usize + 1;
            let rows = cb.inner_corners[1] as usize + 1;
            let s = cb.square_m;
            // Dark top-left square, as OpenCV's pattern.
            let white = (0..rows * cols).map(|i| (i / cols + i % cols) % 2 == 1).collect();
            grids.push(Grid {
                x0: -(cols as f64) * s / 2.0,
                y0: rows as f64 * s / 2.0,
                cell_m: s,
                inv_cell: 1.0 / s,
                cols,
                rows,
                white,
                id_base: 0,
            });
        } else {
            layout.validate().map_err(RenderError::Board)?;
            let ids: Vec<u32> = layout.tags.iter().map(|t| t.id).collect();
            for (t, p) in layout.tags.iter().zip(tags::tag36h11(&ids)?) {
                let cell = t.size_m / p.width as f64;
                grids.push(Grid {
                    x0: t.center_m[0] - t.size_m / 2.0,
                    y0: t.center_m[1] + t.size_m / 2.0,
                    cell_m: cell,
                    inv_cell: 1.0 / cell,
                    cols: p.width,
                    rows: p.width,
                    white: p.cells,
                    id_base: next_id,
                });
                next_id += (p.width * p.width) as u32;
            }
        }
        let m = cfg.paper_margin_m;
        let mut paper = [f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY];
        for g in &grids {
            paper[0] = paper[0].min(g.x0 - m);
            paper[1] = paper[1].max(g.x0 + g.cols as f64 * g.cell_m + m);
            paper[2] = paper[2].min(g.y0 - g.rows as f64 * g.cell_m - m);
            paper[3] = paper[3].max(g.y0 + m);
        }
        let tex_seed = mix(seed ^ 0x7465_7874);
        let water = value_noise_tile(tex_seed, 4);
        let mut glints = vec![0u8; GLINT_TILE * GLINT_TILE];
        for (i, g) in glints.iter_mut().enumerate() {
            let h = mix(tex_seed ^ 0x676c_696e_7400_0000 ^ i as u64);
            let u = (h >> 11) as f64 / (1u64 << 53) as f64;
            if u < cfg.glint_density {
                let phases = ((h >> 4) & 0xf) as u8 | 1 << (h & 3); // lit in at least one phase
                *g = (1 + (h >> 8) as u8 % 15) | (phases << 4);
            }
        }
        let sigma = (0..256).map(|dn| (cfg.read_noise_dn * cfg.read_noise_dn + cfg.shot_noise_per_dn * dn as f64).sqrt() as f32).collect();
        // Standard normal quantiles at the midpoints of NORMAL_TABLE equal bins.
        let normal = (0..NORMAL_TABLE).map(|i| inverse_normal((i as f64 + 0.5) / NORMAL_TABLE as f64) as f32).collect();
        let ep = mix(seed ^ 0x6578_706f);
        let exposure_phase = [(ep >> 11) as f64 / (1u64 << 53) as f64 * std::f64::consts::TAU, (mix(ep) >> 11) as f64 / (1u64 << 53) as f64 * std::f64::consts::TAU];
        let ss = cfg.supersample as usize;
        let n = ss * ss;
        let samples = (0..n).map(|k| ((k as f32 + 0.5) / n as f32, (((k % ss) * ss + k / ss) as f32 + 0.5) / n as f32)).collect();
        let mut vignette = Vec::with_capacity(width * height);
        for r in 0..height {
            for c in 0..width {
                let n = camera.undistort(Vector2::new(c as f64, r as f64));
                let q = 1.0 / (1.0 + n.norm_squared());
                vignette.push((1.0 - cfg.vignetting * (1.0 - q * q)) as f32);
            }
        }
        Ok(Renderer {
            cfg: cfg.clone(),
            width,
            height,
            rays,
            grids,
            paper,
            water,
            glints,
            sigma,
            normal,
            samples,
            vignette,
            texels_per_m: TILE as f64 / (cfg.water_scale_m * 4.0),
            water_base: cfg.water_albedo as f32,
            water_contrast: cfg.water_contrast as f32,
            glint_unit: (cfg.glint_strength * cfg.paper_albedo / 15.0) as f32,
            seed,
            exposure_phase,
        })
    }

    pub fn config(&self) -> &RenderConfig {
        &self.cfg
    }

    /// The exposure gain at time `t_s`: digital numbers per unit radiance (the paper's albedo
    /// times this is the paper's value before vignetting).
    pub fn exposure_gain(&self, t_s: f64) -> f64 {
        let c = &self.cfg;
        let w = std::f64::consts::TAU / c.exposure_period_s;
        let drift = 0.7 * (w * t_s + self.exposure_phase[0]).sin() + 0.3 * (2.7 * w * t_s + self.exposure_phase[1]).sin();
        c.exposure_dn / c.paper_albedo * (1.0 + c.exposure_variation * drift)
    }

    fn geometry(&self, view: &View) -> Geometry {
        let (r_cb, t) = view.board_pose_in_camera();
        let h = Matrix3::from_columns(&[r_cb.column(0).into_owned(), r_cb.column(1).into_owned(), t]);
        let hi = h.try_inverse().unwrap_or_else(Matrix3::zeros);
        let to_arr = |m: &Matrix3<f64>| [[m[(0, 0)], m[(0, 1)], m[(0, 2)]], [m[(1, 0)], m[(1, 1)], m[(1, 2)]], [m[(2, 0)], m[(2, 1)], m[(2, 2)]]];
        // Water: X = (c.x d.z - c.z d.x) / d.z with d = R ray, likewise Y.
        let r = &view.rotation_ned_cam;
        let c = &view.camera_position_ned_m;
        let mut w = Matrix3::zeros();
        for k in 0..3 {
            w[(0, k)] = c.x * r[(2, k)] - c.z * r[(0, k)];
            w[(1, k)] = c.y * r[(2, k)] - c.z * r[(1, k)];
            w[(2, k)] = if c.z < 0.0 { r[(2, k)] } else { 0.0 };
        }
        let t_s = view.deck.time_s;
        Geometry {
            board: to_arr(&hi),
            water: to_arr(&w),
            half: view.deck.half_size_m,
            drift: [self.cfg.water_drift_mps[0] * t_s, self.cfg.water_drift_mps[1] * t_s],
            drift_fixed: [
                (self.cfg.water_drift_mps[0] * t_s * self.texels_per_m * 65536.0) as i64,
                (self.cfg.water_drift_mps[1] * t_s * self.texels_per_m * 65536.0) as i64,
            ],
            glint_phase: ((t_s * 6.0).floor() as i64).rem_euclid(GLINT_PHASES as i64) as usize,
        }
    }

    /// Region of a board-plane point on the deck (`|x|, |y|` within the half sizes).
    #[inline]
    fn region_on_deck(&self, bx: f64, by: f64) -> u32 {
        if bx < self.paper[0] || bx > self.paper[1] || by < self.paper[2] || by > self.paper[3] {
            return DECK;
        }
        for grid in &self.grids {
            let u = (bx - grid.x0) * grid.inv_cell;
            let v = (grid.y0 - by) * grid.inv_cell;
            if u >= 0.0 && v >= 0.0 {
                let (col, row) = (u as usize, v as usize);
                if col < grid.cols && row < grid.rows {
                    return grid.id_base + (row * grid.cols + col) as u32;
                }
            }
        }
        PAPER
    }

    /// Region of the ray `(x, y)` (normalized coordinates).
    #[inline]
    fn classify(&self, g: &Geometry, x: f64, y: f64) -> u32 {
        let (bx, by, bw) = apply(&g.board, x, y);
        if bw > 0.0 {
            let iw = 1.0 / bw;
            let (bx, by) = (bx * iw, by * iw);
            if bx.abs() <= g.half[0] && by.abs() <= g.half[1] {
                return self.region_on_deck(bx, by);
            }
        }
        if g.water[2][0] * x + g.water[2][1] * y + g.water[2][2] > 0.0 {
            WATER
        } else {
            SKY
        }
    }

    /// Radiance of a flat region (paper units: the paper is `paper_albedo`).
    #[inline]
    fn flat_radiance(&self, id: u32) -> f32 {
        match id {
            SKY => self.cfg.sky_radiance as f32 * self.cfg.paper_albedo as f32,
            DECK => self.cfg.deck_albedo as f32,
            PAPER => self.cfg.paper_albedo as f32,
            _ => {
                for grid in &self.grids {
                    let k = id.wrapping_sub(grid.id_base) as usize;
                    if k < grid.white.len() {
                        return if grid.white[k] { self.cfg.paper_albedo as f32 } else { self.cfg.ink_albedo as f32 };
                    }
                }
                self.cfg.deck_albedo as f32
            }
        }
    }

    /// Water-plane coordinates (NED x, y, m) of a ray that goes down.
    #[inline]
    fn water_coords(&self, g: &Geometry, x: f64, y: f64) -> (f64, f64) {
        let (wx, wy, ww) = apply(&g.water, x, y);
        let inv = 1.0 / ww;
        (wx * inv, wy * inv)
    }

    /// Texture coordinates (texels, 16.16 fixed point) of a water-plane point.
    #[inline]
    fn texel(&self, g: &Geometry, wx: f64, wy: f64) -> (i64, i64) {
        (((wx + g.drift[0]) * self.texels_per_m * 65536.0) as i64, ((wy + g.drift[1]) * self.texels_per_m * 65536.0) as i64)
    }

    /// The water's radiance at texture coordinates `(u, v)` (16.16 fixed point): the bilinear
    /// texture, and the glints on a lattice four times finer, drifting against the swell (their
    /// coordinates are linear in the texture's), each lit in some of the twinkle phases.
    #[inline(always)]
    fn water_shade(&self, g: &Geometry, u: i64, v: i64) -> f32 {
        const M: i64 = TILE as i64 - 1;
        let (iu, iv) = (((u >> 16) & M) as usize, ((v >> 16) & M) as usize);
        let (au, av) = ((u & 0xffff) as f32 * (1.0 / 65536.0), (v & 0xffff) as f32 * (1.0 / 65536.0));
        let (iu1, iv1) = ((iu + 1) & (TILE - 1), (iv + 1) & (TILE - 1));
        let t = &self.water;
        let a = t[iv * TILE + iu] + (t[iv * TILE + iu1] - t[iv * TILE + iu]) * au;
        let b = t[iv1 * TILE + iu] + (t[iv1 * TILE + iu1] - t[iv1 * TILE + iu]) * au;
        let n = a + (b - a) * av;
        const GM: i64 = GLINT_TILE as i64 - 1;
        let gu = ((-(u - g.drift_fixed[0]) >> 14) & GM) as usize;
        let gv = (((v - g.drift_fixed[1]) * 4 + u) >> 16 & GM) as usize;
        let code = self.glints[gv * GLINT_TILE + gu];
        let lit = (code >> (4 + g.glint_phase)) & 1;
        let glint = (code & 0xf) as f32 * lit as f32;
        self.water_base * (1.0 + self.water_contrast * n) + glint * self.glint_unit
    }

    #[inline]
    fn water_radiance(&self, g: &Geometry, x: f64, y: f64) -> f32 {
        let (wx, wy) = self.water_coords(g, x, y);
        let (u, v) = self.texel(g, wx, wy);
        self.water_shade(g, u, v)
    }

    #[inline]
    fn radiance_at(&self, g: &Geometry, x: f64, y: f64) -> f32 {
        match self.classify(g, x, y) {
            WATER => self.water_radiance(g, x, y),
            id => self.flat_radiance(id),
        }
    }

    #[inline]
    fn ray(&self, col: usize, row: usize) -> [f32; 2] {
        self.rays[row * (self.width + 1) + col]
    }

    /// What a block of pixels holds, from its four corner rays alone. Regions are convex (a tag
    /// cell, the deck) or the outside of a rectangle (paper around the tags, deck around the
    /// paper, water around the deck): four corners inside a convex region, or beyond the same
    /// side of a rectangle, put the whole block there (its edges are straight to within 1e-4
    /// px under the lens's distortion over a block).
    fn block_kind(&self, g: &Geometry, c: &[[f32; 2]; 4]) -> BlockKind {
        let mut b = [(0.0, 0.0); 4];
        let mut front = 0;
        for (k, r) in c.iter().enumerate() {
            let (bx, by, bw) = apply(&g.board, r[0] as f64, r[1] as f64);
            if bw > 0.0 {
                front += 1;
                b[k] = (bx / bw, by / bw);
            }
        }
        let beyond = |lo: [f64; 2], hi: [f64; 2]| {
            b.iter().all(|p| p.0 < lo[0]) || b.iter().all(|p| p.0 > hi[0]) || b.iter().all(|p| p.1 < lo[1]) || b.iter().all(|p| p.1 > hi[1])
        };
        let [hx, hy] = g.half;
        if front == 4 {
            if b.iter().all(|p| p.0.abs() <= hx && p.1.abs() <= hy) {
                let pp = &self.paper;
                if beyond([pp[0], pp[2]], [pp[1], pp[3]]) {
                    return BlockKind::Flat(DECK);
                }
                if b.iter().all(|p| p.0 >= pp[0] && p.0 <= pp[1] && p.1 >= pp[2] && p.1 <= pp[3]) {
                    let id = self.region_on_deck(b[0].0, b[0].1);
                    if b[1..].iter().all(|p| self.region_on_deck(p.0, p.1) == id) {
                        if id != PAPER {
                            return BlockKind::Flat(id);
                        }
                        let clear = self.grids.iter().all(|gr| {
                            beyond([gr.x0, gr.y0 - gr.rows as f64 * gr.cell_m], [gr.x0 + gr.cols as f64 * gr.cell_m, gr.y0])
                        });
                        if clear {
                            return BlockKind::Flat(PAPER);
                        }
                    }
                }
                return BlockKind::Mixed;
            }
            if !beyond([-hx, -hy], [hx, hy]) {
                return BlockKind::Mixed;
            }
        } else if front != 0 {
            return BlockKind::Mixed;
        }
        let down = c.iter().filter(|r| g.water[2][0] * r[0] as f64 + g.water[2][1] * r[1] as f64 + g.water[2][2] > 0.0).count();
        match down {
            4 => BlockKind::Water(c.map(|r| self.water_coords(g, r[0] as f64, r[1] as f64))),
            0 => BlockKind::Flat(SKY),
            _ => BlockKind::Mixed,
        }
    }

    /// Adds the radiance of the block of `bw` x `bh` pixels at `col0`, `row0` (the band starts
    /// at `band_row0`) to `acc` (the band's rows, `width` each).
    #[allow(clippy::too_many_arguments)]
    fn block(&self, g: &Geometry, col0: usize, row0: usize, bw: usize, bh: usize, band_row0: usize, acc: &mut [f32]) {
        let w = self.width;
        let c = [self.ray(col0, row0), self.ray(col0 + bw, row0), self.ray(col0, row0 + bh), self.ray(col0 + bw, row0 + bh)];
        match self.block_kind(g, &c) {
            BlockKind::Flat(id) => {
                let v = self.flat_radiance(id);
                for r in 0..bh {
                    let o = (row0 - band_row0 + r) * w + col0;
                    for a in &mut acc[o..o + bw] {
                        *a += v;
                    }
                }
            }
            BlockKind::Water(q) => {
                // Water coordinates interpolated between the block's corners (the water plane's
                // homography is smooth at this scale), in fixed point, shaded at each pixel
                // centre.
                let q = q.map(|(x, y)| self.texel(g, x, y));
                for r in 0..bh {
                    let fy = ((2 * r + 1) as i64 * 256) / (2 * bh as i64); // 8-bit fraction
                    let l = (q[0].0 + (((q[2].0 - q[0].0) * fy) >> 8), q[0].1 + (((q[2].1 - q[0].1) * fy) >> 8));
                    let rr = (q[1].0 + (((q[3].0 - q[1].0) * fy) >> 8), q[1].1 + (((q[3].1 - q[1].1) * fy) >> 8));
                    let o = (row0 - band_row0 + r) * w + col0;
                    let (du, dv) = ((rr.0 - l.0) / bw as i64, (rr.1 - l.1) / bw as i64);
                    let (mut u, mut v) = (l.0 + du / 2, l.1 + dv / 2);
                    for a in &mut acc[o..o + bw] {
                        *a += self.water_shade(g, u, v);
                        u += du;
                        v += dv;
                    }
                }
            }
            BlockKind::Mixed => {
                let mut ids = [0u32; (BLOCK + 1) * (BLOCK + 1)];
                let s = bw + 1;
                for r in 0..=bh {
                    for k in 0..=bw {
                        let ray = self.ray(col0 + k, row0 + r);
                        ids[r * s + k] = self.classify(g, ray[0] as f64, ray[1] as f64);
                    }
                }
                for r in 0..bh {
                    let o = (row0 - band_row0 + r) * w + col0;
                    for k in 0..bw {
                        let id = ids[r * s + k];
                        let uniform = id == ids[r * s + k + 1] && id == ids[(r + 1) * s + k] && id == ids[(r + 1) * s + k + 1];
                        let (a, b, cc, d) = (self.ray(col0 + k, row0 + r), self.ray(col0 + k + 1, row0 + r), self.ray(col0 + k, row0 + r + 1), self.ray(col0 + k + 1, row0 + r + 1));
                        acc[o + k] += if uniform && id != WATER {
                            self.flat_radiance(id)
                        } else if uniform {
                            let x = 0.25 * (a[0] + b[0] + cc[0] + d[0]) as f64;
                            let y = 0.25 * (a[1] + b[1] + cc[1] + d[1]) as f64;
                            self.water_radiance(g, x, y)
                        } else {
                            let mut sum = 0.0f32;
                            for &(fx, fy) in &self.samples {
                                let lx = a[0] + (cc[0] - a[0]) * fy;
                                let ly = a[1] + (cc[1] - a[1]) * fy;
                                let rx = b[0] + (d[0] - b[0]) * fy;
                                let ry = b[1] + (d[1] - b[1]) * fy;
                                sum += self.radiance_at(g, (lx + (rx - lx) * fx) as f64, (ly + (ry - ly) * fx) as f64);
                            }
                            sum / self.samples.len() as f32
                        };
                    }
                }
            }
        }
    }

    /// The frame for `views` averaged (one view: no blur), band by band in parallel.
    fn for_each_band(&self, views: &[View], out: &mut GrayImage, frame: u64) {
        let geoms: Vec<Geometry> = views.iter().map(|v| self.geometry(v)).collect();
        let gain = self.exposure_gain(views[views.len() / 2].deck.time_s) as f32;
        let w = self.width;
        out.width = w as u32;
        out.height = self.height as u32;
        out.pixels.resize(w * self.height, 0);
        out.pixels.par_chunks_mut(w * BLOCK).enumerate().for_each(|(band, chunk)| {
            let row0 = band * BLOCK;
            let rows = chunk.len() / w;
            let mut acc = vec![0f32; w * rows];
            for g in &geoms {
                let mut col0 = 0;
                while col0 < w {
                    let bw = BLOCK.min(w - col0);
                    self.block(g, col0, row0, bw, rows, row0, &mut acc);
                    col0 += bw;
                }
            }
            let scale = gain / geoms.len() as f32;
            for r in 0..rows {
                self.expose_row(row0 + r, &acc[r * w..(r + 1) * w], scale, frame, &mut chunk[r * w..(r + 1) * w]);
            }
        });
    }

    /// Exposure, vignetting, glare, noise, quantisation of one row.
    fn expose_row(&self, row: usize, radiance: &[f32], gain: f32, frame: u64, out: &mut [u8]) {
        let c = &self.cfg;
        let vig = &self.vignette[row * self.width..(row + 1) * self.width];
        let noisy = c.read_noise_dn > 0.0 || c.shot_noise_per_dn > 0.0;
        let mut state = mix(self.seed ^ mix(frame.wrapping_mul(0x1_0000_0001) ^ (row as u64) << 20));
        let mut bits = 0u64;
        let mut left = 0u32;
        let glare = c.glare.map(|g| (g.center_px[0] as f32, g.center_px[1] as f32, 1.0 / (2.0 * (g.radius_px * g.radius_px) as f32), (g.strength * c.paper_albedo) as f32));
        for (col, (o, l)) in out.iter_mut().zip(radiance).enumerate() {
            let mut v = *l;
            if let Some((gx, gy, k, s)) = glare {
                let (dx, dy) = (col as f32 - gx, row as f32 - gy);
                v += s * (-(dx * dx + dy * dy) * k).exp();
            }
            let mut dn = v * gain * vig[col];
            if noisy {
                if left == 0 {
                    state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
                    bits = mix(state);
                    left = 5;
                }
                let z = self.normal[(bits & (NORMAL_TABLE as u64 - 1)) as usize];
                bits >>= 12;
                left -= 1;
                dn += z * self.sigma[(dn as usize).min(255)];
            }
            *o = (dn + 0.5).clamp(0.0, 255.0) as u8;
        }
    }

    /// Renders one frame of `view` into `out` (resized to the camera's size). `frame` numbers
    /// the frame: it seeds the sensor noise, so the same view and frame give the same pixels.
    pub fn render(&self, view: &View, frame: u64, out: &mut GrayImage) {
        self.for_each_band(std::slice::from_ref(view), out, frame);
    }

    /// Renders one frame whose exposure spans `views` (sampled evenly over the exposure time):
    /// the radiance is averaged before the noise, which is motion blur. One view is no blur.
    pub fn render_blurred(&self, views: &[View], frame: u64, out: &mut GrayImage) {
        if views.is_empty() {
            return;
        }
        self.for_each_band(views, out, frame);
    }
}

/// The standard normal quantile (Acklam's rational approximation, relative error < 1.2e-9).
fn inverse_normal(p: f64) -> f64 {
    const A: [f64; 6] = [-3.969683028665376e1, 2.209460984245205e2, -2.759285104469687e2, 1.383577518672690e2, -3.066479806614716e1, 2.506628277459239];
    const B: [f64; 5] = [-5.447609879822406e1, 1.615858368580409e2, -1.556989798598866e2, 6.680131188771972e1, -1.328068155288572e1];
    const C: [f64; 6] = [-7.784894002430293e-3, -3.223964580411365e-1, -2.400758277161838, -2.549732539343734, 4.374664141464968, 2.938163982698783];
    const D: [f64; 4] = [7.784695709041462e-3, 3.224671290700398e-1, 2.445134137142996, 3.754408661907416];
    let pl = 0.02425;
    if p < pl {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5]) / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - pl {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        -inverse_normal(1.0 - p)
    }
}

/// Writes a binary PGM (P5, maxval 255).
///
/// # Errors
/// The writer's I/O error.
pub fn write_pgm(image: &GrayImage, mut w: impl std::io::Write) -> std::io::Result<()> {
    write!(w, "P5\n{} {}\n255\n", image.width, image.height)?;
    w.write_all(&image.pixels)
}

#[cfg(test)]
mod tests;
