//! Synthetic camera views for the vision tests, benchmarks and calibration tests: the marker
//! board (true tag36h11 codes from the family's table) or a chessboard on a plane, seen through
//! a [`CameraModel`] (pinhole + distortion) from a given pose, antialiased, with optional
//! Gaussian sensor noise. Pure and deterministic (the noise has its own seeded generator).
//!
//! It is a ray caster: each pixel's sub-samples are undistorted with the camera model, cast
//! onto the board plane, and read from the tag's code image (nearest cell: the cells are
//! sharp-edged squares), so the pixel convention is the camera model's (centre of pixel
//! `(i, j)` at `(i, j)`). The simulator's renderer (`hil/`) is the full scene (deck, water,
//! glints, exposure, blur); this one is the minimum that checks the detector and the pose.

use nalgebra::{Matrix3, Vector2, Vector3};

use super::board::BoardLayout;
use super::camera::CameraModel;
use super::detect::tag36h11_code_image;
use super::frame::GrayImage;

/// What to render.
#[derive(Debug, Clone)]
pub struct Scene {
    pub layout: BoardLayout,
    pub camera: CameraModel,
    /// Rotation taking board-frame vectors to camera-frame vectors.
    pub rotation_cam_board: Matrix3<f64>,
    /// Board origin in the camera frame, metres.
    pub position_cam_m: Vector3<f64>,
    /// Grey level of the deck around the tags, and of what lies beyond the plane's horizon.
    pub deck: u8,
    pub sky: u8,
    /// Grey levels of a tag's black and white cells.
    pub black: u8,
    pub white: u8,
    /// Sub-samples per pixel along each axis (antialiasing), 1..=4. Default 3.
    pub supersample: u32,
    /// Gaussian noise on every pixel, grey levels (σ). Default 0.
    pub noise_sigma: f64,
    /// Seed of the noise.
    pub seed: u64,
}

impl Scene {
    /// The board 1 m below a level camera, default greys, no noise.
    pub fn new(layout: BoardLayout, camera: CameraModel) -> Self {
        Self {
            layout,
            camera,
            rotation_cam_board: crate::geometry::rot_x(std::f64::consts::PI),
            position_cam_m: Vector3::new(0.0, 0.0, 1.0),
            deck: 170,
            sky: 90,
            black: 25,
            white: 235,
            supersample: 3,
            noise_sigma: 0.0,
            seed: 1,
        }
    }

    pub fn with_pose(mut self, rotation_cam_board: Matrix3<f64>, position_cam_m: Vector3<f64>) -> Self {
        self.rotation_cam_board = rotation_cam_board;
        self.position_cam_m = position_cam_m;
        self
    }

    pub fn with_noise(mut self, sigma: f64, seed: u64) -> Self {
        self.noise_sigma = sigma;
        self.seed = seed;
        self
    }
}

/// Casts the ray through pixel position `px` onto the board plane (z = 0): the board-frame
/// point, or `None` when the ray misses (parallel, or the plane is behind the camera).
fn cast(cam: &CameraModel, r: &Matrix3<f64>, t: &Vector3<f64>, px: Vector2<f64>) -> Option<Vector2<f64>> {
    let n = cam.undistort(px);
    let d = Vector3::new(n.x, n.y, 1.0);
    let normal = r.column(2).into_owned();
    let denom = normal.dot(&d);
    if denom.abs() < 1e-12 {
        return None;
    }
    let s = normal.dot(t) / denom;
    if !(s > 0.0) {
        return None;
    }
    let p = r.transpose() * (d * s - t);
    Some(p.xy())
}

/// A tiny deterministic generator (SplitMix64) with Box–Muller normals.
struct Noise(u64);

impl Noise {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    fn normal(&mut self) -> f64 {
        let (u, v) = (self.next_f64(), self.next_f64());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// Renders with a per-sample shader `f(board point) -> grey` (None = off the plane).
fn render_with(cam: &CameraModel, r: &Matrix3<f64>, t: &Vector3<f64>, ss: u32, sky: u8, noise: (f64, u64), f: impl Fn(Vector2<f64>) -> f64) -> GrayImage {
    let (w, h) = (cam.width_px, cam.height_px);
    let ss = ss.clamp(1, 4);
    let mut img = GrayImage::new(w, h);
    let mut rng = Noise(noise.1);
    let step = 1.0 / ss as f64;
    for v in 0..h {
        for u in 0..w {
            let mut acc = 0.0;
            for j in 0..ss {
                for i in 0..ss {
                    let px = Vector2::new(u as f64 - 0.5 + step * (i as f64 + 0.5), v as f64 - 0.5 + step * (j as f64 + 0.5));
                    acc += cast(cam, r, t, px).map(&f).unwrap_or(sky as f64);
                }
            }
            let mut g = acc / (ss * ss) as f64;
            if noise.0 > 0.0 {
                g += noise.0 * rng.normal();
            }
            img.pixels[(v * w + u) as usize] = g.round().clamp(0.0, 255.0) as u8;
        }
    }
    img
}

/// The marker board as the camera sees it (see the module doc).
///
/// # Panics
/// Never for a layout that passed [`BoardLayout::validate`] with tag36h11 ids (0..587); an id
/// outside the family is drawn as plain deck.
pub fn render_board(scene: &Scene) -> GrayImage {
    let codes: Vec<Option<(u32, Vec<u8>)>> = scene.layout.tags.iter().map(|t| tag36h11_code_image(t.id)).collect();
    let tags = &scene.layout.tags;
    let (black, white, deck) = (scene.black as f64, scene.white as f64, scene.deck as f64);
    render_with(&scene.camera, &scene.rotation_cam_board, &scene.position_cam_m, scene.supersample, scene.sky, (scene.noise_sigma, scene.seed), |p| {
        // Black border squares (and their code) first: a large tag's white margin may reach
        // into a small tag that sits closer than one cell (the paper's 1 cm gap).
        let mut in_margin = false;
        for (tag, code) in tags.iter().zip(codes.iter()) {
            let Some((side, px)) = code else { continue };
            // The black border square spans side - 2 cells (8 of tag36h11's 10).
            let cell = tag.size_m / (*side as f64 - 2.0);
            let half = *side as f64 / 2.0;
            let col = (p.x - tag.center_m[0]) / cell + half;
            let row = half - (p.y - tag.center_m[1]) / cell; // code row 0 towards board +y
            if col >= 1.0 && row >= 1.0 && col < *side as f64 - 1.0 && row < *side as f64 - 1.0 {
                let c = px[row as usize * *side as usize + col as usize];
                return if c < 128 { black } else { white };
            }
            in_margin |= col >= 0.0 && row >= 0.0 && col < *side as f64 && row < *side as f64;
        }
        if in_margin {
            return white;
        }
        deck
    })
}

/// A chessboard of `cols` × `rows` squares of `square_m` on the plane, its corner (0, 0) at
/// the board origin and squares along +x and +y, the (0, 0) square black; a white margin of
/// one square around it. Its `(cols - 1) × (rows - 1)` inner corners are at
/// `(i * square_m, j * square_m)` for i in 1..cols, j in 1..rows.
#[allow(clippy::too_many_arguments)]
pub fn render_chessboard(
    camera: &CameraModel,
    rotation_cam_board: &Matrix3<f64>,
    position_cam_m: &Vector3<f64>,
    cols: u32,
    rows: u32,
    square_m: f64,
    noise_sigma: f64,
    seed: u64,
) -> GrayImage {
    render_with(camera, rotation_cam_board, position_cam_m, 3, 60, (noise_sigma, seed), |p| {
        let (i, j) = ((p.x / square_m).floor(), (p.y / square_m).floor());
        if i >= -1.0 && j >= -1.0 && i <= cols as f64 && j <= rows as f64 {
            if i < 0.0 || j < 0.0 || i >= cols as f64 || j >= rows as f64 {
                return 230.0;
            }
            if (i as i64 + j as i64) % 2 == 0 {
                30.0
            } else {
                230.0
            }
        } else {
            120.0
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_cast_inverts_projection() {
        let cam = CameraModel::default();
        let r = crate::geometry::rot_x(3.0) * crate::geometry::rot_z(0.4);
        let t = Vector3::new(0.1, -0.05, 1.5);
        for &(x, y) in &[(0.0, 0.0), (0.2, -0.1), (-0.3, 0.25)] {
            let px = cam.project(&(r * Vector3::new(x, y, 0.0) + t)).unwrap();
            let p = cast(&cam, &r, &t, px).unwrap();
            assert!((p - Vector2::new(x, y)).norm() < 1e-6, "{p:?}");
        }
    }

    #[test]
    fn noise_is_seeded() {
        let scene = Scene::new(BoardLayout::dual(), CameraModel { width_px: 64, height_px: 48, ..CameraModel::default() });
        let a = render_board(&scene.clone().with_noise(3.0, 5));
        assert_eq!(a, render_board(&scene.clone().with_noise(3.0, 5)));
        assert_ne!(a, render_board(&scene.with_noise(3.0, 6)));
    }
}
