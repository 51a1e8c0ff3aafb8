//! Rendered stills with their ground truth (`boatland-sim render`, the fixtures in
//! `tests/fixtures/render/`): a PGM and a JSON file per frame. Reading and writing them is
//! the only I/O of the render module.

use std::path::{Path, PathBuf};

use boatland::vision::board::BoardLayout;
use boatland::vision::camera::CameraModel;
use boatland::vision::frame::GrayImage;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use super::{Chessboard, RenderConfig, Renderer, View};

/// How a still is set up: the board's pose in the camera frame, and what to render.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShotSpec {
    /// Camera height above the board along the board's normal, m.
    pub height_m: f64,
    /// Camera tilt about its x axis (image rows move), deg.
    pub tilt_deg: f64,
    /// Board yaw about its normal, deg.
    pub yaw_deg: f64,
    /// Board origin offset in the camera frame (x right, y down), m.
    pub offset_m: [f64; 2],
    /// Motion blur: the camera moves this far along its x axis during the exposure, m.
    pub blur_m: f64,
    /// Deck size, m, and deck height above the water, m.
    pub deck_size_m: [f64; 2],
    pub deck_height_m: f64,
    /// Time of the still (water, exposure drift), s.
    pub time_s: f64,
    /// Seed of the renderer's noise and textures; frame number 0.
    pub seed: u64,
}

impl Default for ShotSpec {
    fn default() -> Self {
        Self { height_m: 1.0, tilt_deg: 0.0, yaw_deg: 0.0, offset_m: [0.0, 0.0], blur_m: 0.0, deck_size_m: [1.2, 1.2], deck_height_m: 1.25, time_s: 0.0, seed: 1 }
    }
}

/// One tag's true corners in the image (OpenCV pixel convention, board corner order).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TagTruth {
    pub id: u32,
    pub corners_px: [[f64; 2]; 4],
    /// All four corners inside the image (and in front of the camera).
    pub in_view: bool,
    /// Shortest edge, px.
    pub min_edge_px: f64,
}

/// What a still shows, truly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShotTruth {
    /// How the still was set up (descriptive only when `scenario` is set: the height is then
    /// the camera's distance to the board's plane).
    pub spec: ShotSpec,
    /// The scenario whose world was rendered, for `--scenario` stills.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scenario: Option<String>,
    /// Rotation board → camera (row-major) and the board origin in the camera frame, m: the
    /// convention of `boatland::vision::pose::BoardPose`.
    pub rotation_cam_board: [[f64; 3]; 3],
    pub position_cam_m: [f64; 3],
    /// Distance from the camera to the board origin, m.
    pub range_m: f64,
    pub camera: CameraModel,
    pub board: BoardLayout,
    pub render: RenderConfig,
    pub tags: Vec<TagTruth>,
    /// The chessboard's inner corners in the image, when the render has one.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub chessboard_corners_px: Vec<[f64; 2]>,
}

impl ShotTruth {
    pub fn rotation(&self) -> Matrix3<f64> {
        let r = &self.rotation_cam_board;
        Matrix3::new(r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2])
    }

    pub fn position(&self) -> Vector3<f64> {
        Vector3::from(self.position_cam_m)
    }
}

/// The board's rotation in the camera frame for a camera looking down at it, tilted and
/// yawed as `spec` says (board z towards the camera).
fn rotation(spec: &ShotSpec) -> Matrix3<f64> {
    use boatland::geometry::{rot_x, rot_z};
    rot_x(spec.tilt_deg.to_radians()) * rot_x(std::f64::consts::PI) * rot_z(spec.yaw_deg.to_radians())
}

/// The views of a still (several over the exposure with blur).
pub fn views(spec: &ShotSpec, samples: u32) -> Vec<View> {
    let r = rotation(spec);
    // The board origin at (offset x, offset y, z) in the camera frame, z such that the camera
    // is `height` from the board's plane: -n·t = height with n the board's normal (towards the
    // camera, n.z < 0).
    let n = r * Vector3::z();
    let [ox, oy] = spec.offset_m;
    let t = Vector3::new(ox, oy, -(spec.height_m + n.x * ox + n.y * oy) / n.z);
    let n = if spec.blur_m > 0.0 { samples.max(2) } else { 1 };
    (0..n)
        .map(|k| {
            let f = if n > 1 { k as f64 / (n - 1) as f64 - 0.5 } else { 0.0 };
            // The camera moving +x is the board moving -x in the camera frame.
            let tk = t - Vector3::new(spec.blur_m * f, 0.0, 0.0);
            View::board_in_camera(r, tk, spec.deck_size_m, spec.deck_height_m, spec.time_s)
        })
        .collect()
}

/// Renders a still and its truth.
///
/// # Errors
/// The renderer's configuration errors.
pub fn render(spec: &ShotSpec, cfg: &RenderConfig, camera: &CameraModel, layout: &BoardLayout) -> Result<(GrayImage, ShotTruth), super::RenderError> {
    render_views(&views(spec, cfg.blur_samples), spec, None, cfg, camera, layout)
}

/// Renders the camera of a scenario's world (`boatland-sim render --suite S --scenario NAME`)
/// after `time_s` of hovering where the scenario starts.
///
/// # Errors
/// The world's or the renderer's configuration errors.
pub fn render_scenario(
    scenario: &crate::scenario::Scenario,
    seed: u64,
    time_s: f64,
    cfg: &RenderConfig,
) -> Result<(GrayImage, ShotTruth), String> {
    let layout = scenario.marker.layout();
    let mut world = crate::world::World::new(&scenario.world, &layout, seed)?;
    let dt = 1.0 / crate::world::PHYSICS_RATE_HZ;
    while world.time_s() + dt / 2.0 < time_s && world.touchdown().is_none() {
        world.set_setpoint(world.deck().hull_velocity_ned_mps, 0.0);
        world.step(dt);
    }
    let vs = super::exposure_views(&world, cfg.exposure_time_s, cfg.blur_samples);
    let (r, t) = vs[vs.len() / 2].board_pose_in_camera();
    let spec = ShotSpec {
        height_m: -(r * Vector3::z()).dot(&t),
        time_s: world.time_s(),
        seed,
        deck_size_m: [2.0 * world.deck().half_size_m[0], 2.0 * world.deck().half_size_m[1]],
        deck_height_m: world.config().boat.deck_height_m,
        ..ShotSpec::default()
    };
    render_views(&vs, &spec, Some(scenario.name.clone()), cfg, &world.true_camera().model, &layout).map_err(|e| e.to_string())
}

fn render_views(
    vs: &[View],
    spec: &ShotSpec,
    scenario: Option<String>,
    cfg: &RenderConfig,
    camera: &CameraModel,
    layout: &BoardLayout,
) -> Result<(GrayImage, ShotTruth), super::RenderError> {
    let renderer = Renderer::new(cfg, camera, layout, spec.seed)?;
    let mut img = GrayImage::new(1, 1);
    renderer.render_blurred(vs, 0, &mut img);
    let (r, t) = vs[vs.len() / 2].board_pose_in_camera();
    let tags = if cfg.chessboard.is_some() {
        Vec::new()
    } else {
        (0..layout.tags.len())
            .map(|i| {
                let proj: Vec<Option<nalgebra::Vector2<f64>>> = layout.corners(i).iter().map(|c| camera.project(&(r * c + t))).collect();
                let in_view = proj.iter().all(|p| p.is_some_and(|p| camera.contains(&p)));
                let px: Vec<[f64; 2]> = proj.iter().map(|p| p.map_or([f64::NAN; 2], |p| [p.x, p.y])).collect();
                let min_edge_px = (0..4)
                    .map(|k| ((px[(k + 1) % 4][0] - px[k][0]).powi(2) + (px[(k + 1) % 4][1] - px[k][1]).powi(2)).sqrt())
                    .fold(f64::INFINITY, f64::min);
                TagTruth { id: layout.tags[i].id, corners_px: [px[0], px[1], px[2], px[3]], in_view, min_edge_px }
            })
            .collect()
    };
    let chessboard_corners_px = cfg
        .chessboard
        .map(|cb: Chessboard| cb.corners().iter().filter_map(|c| camera.project(&(r * c + t))).map(|p| [p.x, p.y]).collect())
        .unwrap_or_default();
    let truth = ShotTruth {
        spec: spec.clone(),
        scenario,
        rotation_cam_board: [[r[(0, 0)], r[(0, 1)], r[(0, 2)]], [r[(1, 0)], r[(1, 1)], r[(1, 2)]], [r[(2, 0)], r[(2, 1)], r[(2, 2)]]],
        position_cam_m: t.into(),
        range_m: t.norm(),
        camera: *camera,
        board: layout.clone(),
        render: cfg.clone(),
        tags,
        chessboard_corners_px,
    };
    Ok((img, truth))
}

/// Writes `DIR/NAME.pgm` and `DIR/NAME.json`; returns their paths.
///
/// # Errors
/// I/O errors, with the path.
pub fn save(dir: &Path, name: &str, img: &GrayImage, truth: &ShotTruth) -> std::io::Result<(PathBuf, PathBuf)> {
    std::fs::create_dir_all(dir)?;
    let pgm = dir.join(format!("{name}.pgm"));
    let json = dir.join(format!("{name}.json"));
    let mut f = std::io::BufWriter::new(std::fs::File::create(&pgm)?);
    super::write_pgm(img, &mut f)?;
    std::io::Write::flush(&mut f)?;
    let text = serde_json::to_string_pretty(truth).map_err(std::io::Error::other)?;
    std::fs::write(&json, text + "\n")?;
    Ok((pgm, json))
}

/// Reads a binary PGM (P5, maxval 255, no comments).
///
/// # Errors
/// I/O errors, or a file that is not such a PGM.
pub fn read_pgm(path: &Path) -> std::io::Result<GrayImage> {
    let bytes = std::fs::read(path)?;
    let bad = |m: &str| std::io::Error::new(std::io::ErrorKind::InvalidData, format!("{}: {m}", path.display()));
    let mut fields = Vec::new();
    let mut i = 0;
    while fields.len() < 4 {
        while i < bytes.len() && bytes[i].is_ascii_whitespace() {
            i += 1;
        }
        let s = i;
        while i < bytes.len() && !bytes[i].is_ascii_whitespace() {
            i += 1;
        }
        if s == i {
            return Err(bad("truncated header"));
        }
        fields.push(String::from_utf8_lossy(&bytes[s..i]).to_string());
    }
    i += 1;
    if fields[0] != "P5" || fields[3] != "255" {
        return Err(bad("not a P5 PGM with maxval 255"));
    }
    let w: u32 = fields[1].parse().map_err(|_| bad("bad width"))?;
    let h: u32 = fields[2].parse().map_err(|_| bad("bad height"))?;
    let n = w as usize * h as usize;
    if bytes.len() < i + n {
        return Err(bad("truncated pixels"));
    }
    Ok(GrayImage { width: w, height: h, pixels: bytes[i..i + n].to_vec() })
}
