//! Camera calibration: the OpenCV / ROS `camera_info` YAML file ↔ [`CameraModel`], and
//! intrinsics + distortion from chessboard images with OpenCV (`boatland calibrate DIR`).
//!
//! # The file
//! Written in ROS's `camera_info` layout (what `camera_calibration` and `camera_info_manager`
//! write); read in that layout and in OpenCV's `FileStorage` layout (`%YAML:1.0`,
//! `!!opencv-matrix` with `dt`). Only the keys a pinhole + Brown–Conrady model needs are read:
//! `image_width`, `image_height`, `camera_matrix.data` (9 numbers, row-major) and
//! `distortion_coefficients.data` (`[k1, k2, p1, p2]`, `[k1, k2, p1, p2, k3]`, or more with
//! the extra rational terms all zero); `distortion_model`, if present, must be `plumb_bob`
//! (or `rational_polynomial` with zero extra terms). The parser is a small one for exactly
//! these two layouts (top-level keys, one level of nesting, flow sequences that may span
//! lines), so the daemon carries no general YAML library; every error names the file and key.

use std::path::{Path, PathBuf};

use crate::model::camera::CameraModel;
use super::frame::GrayImage;

/// What went wrong with a calibration file or a calibration run.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: {key}: {problem}", path.display())]
    Key { path: PathBuf, key: String, problem: String },
    #[error("{}: {problem}", dir.display())]
    Images { dir: PathBuf, problem: String },
    #[error("OpenCV: {0}")]
    OpenCv(String),
}

fn cv(e: opencv::Error) -> CalibError {
    CalibError::OpenCv(e.to_string())
}

/// Parses the `camera_info` text (either layout; see the module doc). `path` names it in errors.
///
/// # Errors
/// [`CalibError::Key`] naming the missing or bad key.
pub fn parse_camera_info(text: &str, path: &Path) -> Result<CameraModel, CalibError> {
    let bad = |key: &str, problem: String| CalibError::Key { path: path.to_path_buf(), key: key.to_string(), problem };
    // Top-level key → its text (the rest of its line plus its indented block).
    let mut entries: Vec<(String, String)> = Vec::new();
    for raw in text.lines() {
        let line = match raw.find('#') {
            Some(i) => &raw[..i],
            None => raw,
        };
        if line.trim().is_empty() || line.starts_with('%') || line.trim() == "---" {
            continue;
        }
        if !line.starts_with(' ') && !line.starts_with('\t') {
            if let Some((k, v)) = line.split_once(':') {
                entries.push((k.trim().to_string(), v.trim().to_string()));
                continue;
            }
        }
        if let Some(last) = entries.last_mut() {
            last.1.push('\n');
            last.1.push_str(line);
        }
    }
    let get = |key: &str| entries.iter().find(|(k, _)| k == key).map(|(_, v)| v.as_str());
    let scalar = |key: &str| -> Result<f64, CalibError> {
        let v = get(key).ok_or_else(|| bad(key, "missing".into()))?;
        v.trim().parse::<f64>().map_err(|_| bad(key, format!("{:?} is not a number", v.trim())))
    };
    // `data: [ ... ]` inside a nested block.
    let data = |key: &str| -> Result<Vec<f64>, CalibError> {
        let block = get(key).ok_or_else(|| bad(key, "missing".into()))?;
        let start = block.find("data").ok_or_else(|| bad(key, "no data".into()))?;
        let rest = &block[start + 4..];
        let open = rest.find('[').ok_or_else(|| bad(&format!("{key}.data"), "expected a [ ... ] list".into()))?;
        let close = rest.find(']').ok_or_else(|| bad(&format!("{key}.data"), "unterminated [ ... ] list".into()))?;
        if close < open {
            return Err(bad(&format!("{key}.data"), "expected a [ ... ] list".into()));
        }
        rest[open + 1..close]
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(|s| s.parse::<f64>().map_err(|_| bad(&format!("{key}.data"), format!("{s:?} is not a number"))))
            .collect()
    };
    let w = scalar("image_width")?;
    let h = scalar("image_height")?;
    for (k, v) in [("image_width", w), ("image_height", h)] {
        if !(v.fract() == 0.0 && (16.0..=8192.0).contains(&v)) {
            return Err(bad(k, format!("{v} must be a whole number of pixels in 16..=8192")));
        }
    }
    let k = data("camera_matrix")?;
    if k.len() != 9 {
        return Err(bad("camera_matrix.data", format!("{} numbers, a 3x3 matrix has 9", k.len())));
    }
    if k[1].abs() > 1e-6 * k[0].abs() || k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || (k[8] - 1.0).abs() > 1e-9 {
        return Err(bad("camera_matrix.data", format!("{k:?} is not [fx 0 cx; 0 fy cy; 0 0 1] (skew is not modelled)")));
    }
    if let Some(m) = get("distortion_model") {
        let m = m.trim().trim_matches('"');
        if m != "plumb_bob" && m != "rational_polynomial" {
            return Err(bad("distortion_model", format!("{m:?}: only plumb_bob (k1 k2 p1 p2 k3) is modelled")));
        }
    }
    let d = data("distortion_coefficients")?;
    if d.len() < 4 {
        return Err(bad("distortion_coefficients.data", format!("{} numbers, plumb_bob has 4 or 5", d.len())));
    }
    if d.iter().skip(5).any(|&x| x != 0.0) {
        return Err(bad("distortion_coefficients.data", "rational terms (k4..k6) are not modelled; recalibrate with 5".into()));
    }
    let mut dist = [0.0; 5];
    for (o, v) in dist.iter_mut().zip(d.iter()) {
        *o = *v;
    }
    let model = CameraModel { width_px: w as u32, height_px: h as u32, fx: k[0], fy: k[4], cx: k[2], cy: k[5], distortion: dist };
    model.validate().map_err(|e| bad("camera_matrix", e))?;
    Ok(model)
}

/// Reads a `camera_info` file.
///
/// # Errors
/// [`CalibError`] naming the file (and the key).
pub fn load_camera_info(path: &Path) -> Result<CameraModel, CalibError> {
    let text = std::fs::read_to_string(path).map_err(|source| CalibError::Io { path: path.to_path_buf(), source })?;
    parse_camera_info(&text, path)
}

/// The `camera_info` text (ROS layout) of a model; `comment` goes on top as `#` lines.
pub fn camera_info_text(m: &CameraModel, name: &str, comment: &str) -> String {
    let mut s = String::new();
    for l in comment.lines() {
        s.push_str(&format!("# {l}\n"));
    }
    let [k1, k2, p1, p2, k3] = m.distortion;
    s.push_str(&format!(
        "image_width: {}\nimage_height: {}\ncamera_name: {name}\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [{}, 0, {}, 0, {}, {}, 0, 0, 1]\n\
         distortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [{k1}, {k2}, {p1}, {p2}, {k3}]\n\
         rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n\
         projection_matrix:\n  rows: 3\n  cols: 4\n  data: [{}, 0, {}, 0, 0, {}, {}, 0, 0, 0, 1, 0]\n",
        m.width_px, m.height_px, m.fx, m.cx, m.fy, m.cy, m.fx, m.cx, m.fy, m.cy
    ));
    s
}

/// Writes a `camera_info` file.
///
/// # Errors
/// [`CalibError::Io`] naming the file.
pub fn save_camera_info(path: &Path, m: &CameraModel, comment: &str) -> Result<(), CalibError> {
    std::fs::write(path, camera_info_text(m, "boatland", comment)).map_err(|source| CalibError::Io { path: path.to_path_buf(), source })
}

/// A chessboard calibration's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChessboardSpec {
    /// Inner corners along the board's rows and columns (OpenCV's `patternSize`, e.g. 9 x 6).
    pub inner_cols: u32,
    pub inner_rows: u32,
    /// Side of one square, metres (scales the extrinsics only; the intrinsics do not depend on it).
    pub square_m: f64,
    /// Fewest images with a board found, default 5 (OpenCV needs 3 in theory; 5+ views at
    /// different tilts pin the distortion down).
    pub min_boards: usize,
}

/// The outcome of [`calibrate_directory`].
#[derive(Debug, Clone)]
pub struct Calibration {
    pub camera: CameraModel,
    /// OpenCV's RMS reprojection error over all corners, pixels.
    pub rms_px: f64,
    /// Images whose board was used, and those where none was found.
    pub used: Vec<PathBuf>,
    pub skipped: Vec<PathBuf>,
}

/// Finds the chessboard's inner corners (sub-pixel) in an image; `None` if it is not there.
///
/// # Errors
/// OpenCV failures.
pub fn find_chessboard(image: &GrayImage, spec: &ChessboardSpec) -> Result<Option<Vec<[f32; 2]>>, CalibError> {
    use opencv::core::{Mat, Point2f, Size, TermCriteria, TermCriteria_Type, Vector};
    let mat = Mat::new_rows_cols_with_data(image.height as i32, image.width as i32, &image.pixels).map_err(cv)?;
    let mut corners = Vector::<Point2f>::new();
    let pattern = Size::new(spec.inner_cols as i32, spec.inner_rows as i32);
    let flags = opencv::calib3d::CALIB_CB_ADAPTIVE_THRESH | opencv::calib3d::CALIB_CB_NORMALIZE_IMAGE;
    if !opencv::calib3d::find_chessboard_corners(&mat, pattern, &mut corners, flags).map_err(cv)? {
        return Ok(None);
    }
    let criteria = TermCriteria::new(TermCriteria_Type::COUNT as i32 | TermCriteria_Type::EPS as i32, 40, 0.001).map_err(cv)?;
    opencv::imgproc::corner_sub_pix(&mat, &mut corners, Size::new(5, 5), Size::new(-1, -1), criteria).map_err(cv)?;
    Ok(Some(corners.iter().map(|p| [p.x, p.y]).collect()))
}

/// Calibrates from every image in `dir` (see [`super::replay::image_files`]).
///
/// # Errors
/// [`CalibError::Images`] when the directory has no image, an image cannot be read (named),
/// the images differ in size (named), or fewer than `spec.min_boards` show the board (the
/// ones without it are listed).
pub fn calibrate_directory(dir: &Path, spec: &ChessboardSpec) -> Result<Calibration, CalibError> {
    use opencv::core::{Mat, MatTraitConst, Point2f, Point3f, Size, TermCriteria, TermCriteria_Type, Vector};
    let err = |problem: String| CalibError::Images { dir: dir.to_path_buf(), problem };
    let files = super::replay::image_files(dir).map_err(|e| err(e.to_string()))?;
    if files.is_empty() {
        return Err(err("no images (.png, .jpg, .pgm) to calibrate from".into()));
    }
    if spec.inner_cols < 2 || spec.inner_rows < 2 || !(spec.square_m > 0.0) {
        return Err(err(format!("a {}x{} chessboard of {} m squares cannot be used", spec.inner_cols, spec.inner_rows, spec.square_m)));
    }
    let mut size: Option<(u32, u32, PathBuf)> = None;
    let (mut used, mut skipped) = (Vec::new(), Vec::new());
    let mut image_points = Vector::<Vector<Point2f>>::new();
    for f in &files {
        let img = super::replay::read_gray(f).map_err(|e| err(format!("cannot read an image: {e}")))?;
        match &size {
            None => size = Some((img.width, img.height, f.clone())),
            Some((w, h, first)) if (*w, *h) != (img.width, img.height) => {
                return Err(err(format!(
                    "{} is {}x{}, {} is {w}x{h}: all images must come from the same camera mode",
                    f.display(),
                    img.width,
                    img.height,
                    first.display()
                )));
            }
            _ => {}
        }
        match find_chessboard(&img, spec)? {
            Some(c) => {
                image_points.push(c.iter().map(|p| Point2f::new(p[0], p[1])).collect());
                used.push(f.clone());
            }
            None => skipped.push(f.clone()),
        }
    }
    if used.len() < spec.min_boards {
        let names: Vec<String> = skipped.iter().map(|p| p.file_name().unwrap_or_default().to_string_lossy().into_owned()).collect();
        return Err(err(format!(
            "a {}x{} chessboard was found in {} of {} images, at least {} are needed; not found in: {}",
            spec.inner_cols,
            spec.inner_rows,
            used.len(),
            files.len(),
            spec.min_boards,
            names.join(", ")
        )));
    }
    let (w, h, _) = size.expect("at least one image");
    let board: Vector<Point3f> = (0..spec.inner_rows)
        .flat_map(|j| (0..spec.inner_cols).map(move |i| (i, j)))
        .map(|(i, j)| Point3f::new((i as f64 * spec.square_m) as f32, (j as f64 * spec.square_m) as f32, 0.0))
        .collect();
    let object_points: Vector<Vector<Point3f>> = (0..used.len()).map(|_| board.clone()).collect();
    let mut k = Mat::default();
    let mut d = Mat::default();
    let mut rvecs = Vector::<Mat>::new();
    let mut tvecs = Vector::<Mat>::new();
    let criteria = TermCriteria::new(TermCriteria_Type::COUNT as i32 | TermCriteria_Type::EPS as i32, 100, 1e-9).map_err(cv)?;
    let rms = opencv::calib3d::calibrate_camera(&object_points, &image_points, Size::new(w as i32, h as i32), &mut k, &mut d, &mut rvecs, &mut tvecs, 0, criteria)
        .map_err(cv)?;
    let at = |m: &Mat, r: i32, c: i32| -> Result<f64, CalibError> { m.at_2d::<f64>(r, c).copied().map_err(cv) };
    let n_d = d.total();
    let mut dist = [0.0; 5];
    for (i, o) in dist.iter_mut().enumerate().take(n_d.min(5)) {
        *o = if d.rows() == 1 { at(&d, 0, i as i32)? } else { at(&d, i as i32, 0)? };
    }
    let camera = CameraModel { width_px: w, height_px: h, fx: at(&k, 0, 0)?, fy: at(&k, 1, 1)?, cx: at(&k, 0, 2)?, cy: at(&k, 1, 2)?, distortion: dist };
    camera.validate().map_err(|e| err(format!("the calibration came out implausible ({e}); take more views at different tilts")))?;
    Ok(Calibration { camera, rms_px: rms, used, skipped })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{rot_x, rot_y, rot_z};
    use crate::vision::synth::render_chessboard;
    use nalgebra::Vector3;

    #[test]
    fn camera_info_round_trips_in_both_layouts() {
        let m = CameraModel { fx: 512.5, fy: 510.25, cx: 321.0, cy: 238.5, distortion: [-0.1, 0.02, 0.001, -0.002, 0.003], ..CameraModel::default() };
        let p = Path::new("cam.yaml");
        assert_eq!(parse_camera_info(&camera_info_text(&m, "x", "made by a test\nsecond line"), p).unwrap(), m);
        let opencv_layout = "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 512.5, 0., 321.,\n       0., 510.25, 238.5, 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ -0.1, 0.02, 0.001, -0.002, 0.003 ]\n";
        assert_eq!(parse_camera_info(opencv_layout, p).unwrap(), m);
    }

    #[test]
    fn bad_camera_info_names_the_key() {
        let p = Path::new("cam.yaml");
        let good = camera_info_text(&CameraModel::default(), "x", "");
        let e = |t: &str| parse_camera_info(t, p).unwrap_err().to_string();
        assert_eq!(e(&good.replace("image_width: 640\n", "")), "cam.yaml: image_width: missing");
        assert!(e(&good.replace("image_height: 480", "image_height: tall")).starts_with("cam.yaml: image_height: \"tall\" is not a number"));
        assert!(e(&good.replace("data: [1, 0, 0, 0, 1, 0, 0, 0, 1]", "x").replacen("0, 0, 1]", "0, 1]", 1)).contains("camera_matrix.data: 8 numbers"));
        assert!(e(&good.replace("plumb_bob", "equidistant")).contains("distortion_model: \"equidistant\""));
        assert!(e(&good.replace("data: [-0.08", "data: [oops")).contains("distortion_coefficients.data: \"oops\""));
        assert!(e("garbage without keys").contains("image_width: missing"));
        assert!(load_camera_info(Path::new("/nonexistent/cam.yaml")).unwrap_err().to_string().starts_with("/nonexistent/cam.yaml: "));
    }

    #[test]
    fn calibration_from_synthetic_chessboards_recovers_the_intrinsics() {
        // A camera unlike the default (off-centre principal point, unequal focal lengths,
        // stronger barrel); 10 views of a 9x6 board of 3 cm squares at 0.35–0.6 m, tilted up to
        // 35°, with 1 grey level of noise. Bounds: focal lengths within 0.5 %, principal
        // point within 2 px, k1 within 0.02 (OpenCV's own figures on 10 good views are a few
        // tenths of a pixel; the bounds leave room for the synthetic antialiasing).
        let truth = CameraModel { fx: 520.0, fy: 515.0, cx: 327.0, cy: 236.0, distortion: [-0.15, 0.05, 0.0, 0.0, 0.0], ..CameraModel::default() };
        let dir = std::env::temp_dir().join(format!("boatland-calib-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let spec = ChessboardSpec { inner_cols: 9, inner_rows: 6, square_m: 0.03, min_boards: 5 };
        // Board centre at (0.15, 0.105) in its frame.
        let views = [
            (0.0, 0.0, 0.0, 0.45),
            (0.5, 0.0, 0.1, 0.5),
            (-0.5, 0.1, -0.1, 0.5),
            (0.0, 0.5, 0.2, 0.5),
            (0.1, -0.55, -0.2, 0.5),
            (0.35, 0.35, 0.4, 0.55),
            (-0.35, -0.3, -0.5, 0.55),
            (0.2, -0.2, 1.2, 0.4),
            (-0.3, 0.4, 2.0, 0.6),
            (0.6, -0.1, 0.0, 0.5),
        ];
        for (i, &(a, b, yaw, z)) in views.iter().enumerate() {
            let r = rot_x(a) * rot_y(b) * rot_z(yaw);
            let t = Vector3::new(0.0, 0.0, z) - r * Vector3::new(0.15, 0.105, 0.0);
            let img = render_chessboard(&truth, &r, &t, 10, 7, 0.03, 1.0, i as u64);
            std::fs::write(dir.join(format!("view-{i:02}.pgm")), crate::vision::replay::encode_pgm(&img)).unwrap();
        }
        // A frame without a board is skipped and listed, not fatal.
        std::fs::write(dir.join("view-99.pgm"), crate::vision::replay::encode_pgm(&GrayImage::new(640, 480))).unwrap();
        let c = calibrate_directory(&dir, &spec).unwrap();
        let m = c.camera;
        assert_eq!(c.used.len(), 10, "boards found in {:?}", c.used);
        assert_eq!(c.skipped.len(), 1);
        assert!((m.fx / truth.fx - 1.0).abs() < 0.005 && (m.fy / truth.fy - 1.0).abs() < 0.005, "{m:?}");
        assert!((m.cx - truth.cx).abs() < 2.0 && (m.cy - truth.cy).abs() < 2.0, "{m:?}");
        assert!((m.distortion[0] - truth.distortion[0]).abs() < 0.02, "{m:?}");
        assert!(c.rms_px < 0.5, "rms {}", c.rms_px);
        // Too few boards: the error lists where none was found.
        let strict = ChessboardSpec { min_boards: 12, ..spec };
        let e = calibrate_directory(&dir, &strict).unwrap_err().to_string();
        assert!(e.contains("found in 10 of 11 images, at least 12") && e.contains("view-99.pgm"), "{e}");
        // Mixed sizes and no images are named.
        std::fs::write(dir.join("view-50.pgm"), crate::vision::replay::encode_pgm(&GrayImage::new(320, 240))).unwrap();
        assert!(calibrate_directory(&dir, &spec).unwrap_err().to_string().contains("view-50.pgm is 320x240"));
        let empty = dir.join("empty");
        std::fs::create_dir_all(&empty).unwrap();
        assert!(calibrate_directory(&empty, &spec).unwrap_err().to_string().contains("no images"));
        std::fs::remove_dir_all(&dir).ok();
    }
}
