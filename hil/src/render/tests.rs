use super::*;
use boatland::geometry::{rot_x, rot_y, rot_z};

/// The board below a camera looking down (board z towards the camera), tilted by `tilt_x`,
/// `tilt_y` and turned by `yaw`, origin at `t` in the camera frame.
pub(crate) fn looking_down(tilt_x: f64, tilt_y: f64, yaw: f64) -> Matrix3<f64> {
    rot_x(tilt_x) * rot_y(tilt_y) * rot_x(std::f64::consts::PI) * rot_z(yaw)
}

fn view(r: Matrix3<f64>, t: Vector3<f64>) -> View {
    View::board_in_camera(r, t, [1.2, 1.2], 1.25, 0.0)
}

/// Bilinear sample of the image at pixel coordinates (OpenCV convention).
fn sample(img: &GrayImage, x: f64, y: f64) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let (ax, ay) = (x - x0, y - y0);
    let (x0, y0) = (x0 as u32, y0 as u32);
    let p = |dx: u32, dy: u32| img.get(x0 + dx, y0 + dy) as f64;
    let a = p(0, 0) + (p(1, 0) - p(0, 0)) * ax;
    let b = p(0, 1) + (p(1, 1) - p(0, 1)) * ax;
    a + (b - a) * ay
}

#[test]
fn same_seed_and_frame_give_the_same_pixels() {
    let cam = CameraModel::default();
    let r = Renderer::new(&RenderConfig::default(), &cam, &BoardLayout::dual(), 7).unwrap();
    let v = view(looking_down(0.1, -0.05, 0.3), Vector3::new(0.05, 0.02, 1.5));
    let (mut a, mut b, mut c) = (GrayImage::new(1, 1), GrayImage::new(1, 1), GrayImage::new(1, 1));
    r.render(&v, 3, &mut a);
    r.render(&v, 3, &mut b);
    r.render(&v, 4, &mut c);
    assert_eq!((a.width, a.height), (640, 480));
    assert_eq!(a, b);
    assert_ne!(a, c, "the noise follows the frame number");
    // A single-threaded pool draws the same frame.
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let mut d = GrayImage::new(1, 1);
    pool.install(|| r.render(&v, 3, &mut d));
    assert_eq!(a, d);
}

/// Antialiased edges at sub-pixel accuracy: across each outer edge of the large tag's black
/// border (paper outside, ink inside), the ink's extent read from the image puts the edge where
/// the true edge projects (each point projected through the lens, so its curvature is in the
/// truth). Averaged over 21 points along the middle half of each edge, the offset stays within
/// 0.04 px: the 1/16 coverage steps of 4 x 4 supersampling (≤ 0.03 px) plus what remains of the
/// bilinear reading of an oblique edge (single points scatter by up to 0.09 px).
#[test]
fn tag_edges_sit_where_the_true_edges_project() {
    let cam = CameraModel::default();
    let layout = BoardLayout::dual();
    let r = Renderer::new(&RenderConfig::clean(), &cam, &layout, 1).unwrap();
    let cases = [
        (looking_down(0.0, 0.0, 0.0), Vector3::new(0.1, 0.0, 0.8)),
        (looking_down(0.3, -0.2, 0.6), Vector3::new(0.05, -0.05, 1.0)),
        (looking_down(-0.15, 0.4, -1.1), Vector3::new(-0.1, 0.1, 1.3)),
    ];
    let mut img = GrayImage::new(1, 1);
    for (rot, t) in cases {
        let v = view(rot, t);
        r.render(&v, 0, &mut img);
        let (rc, tc) = v.board_pose_in_camera();
        let corners = layout.corners(0);
        let (white, black) = (200.0, 200.0 * 0.06 / 0.85);
        let mut worst: f64 = 0.0;
        for k in 0..4 {
            let (a, b) = (corners[k], corners[(k + 1) % 4]);
            let centre = (corners[0] + corners[2]) / 2.0;
            let mut sum = 0.0;
            let fs: Vec<f64> = (0..=20).map(|i| 0.25 + 0.025 * i as f64).collect();
            for &f in &fs {
                let e = a + (b - a) * f;
                let p = cam.project(&(rc * e + tc)).unwrap();
                // Outward direction in the image: towards the projection of a point 1 mm
                // further out on the board.
                let dir_board = {
                    let d = b - a;
                    Vector3::new(d.y, -d.x, 0.0).normalize()
                };
                let sign = if dir_board.dot(&(e - centre)) > 0.0 { 1.0 } else { -1.0 };
                let q = cam.project(&(rc * (e + dir_board * sign * 0.001) + tc)).unwrap();
                let n = (q - p).normalize();
                // The ink's extent along the normal from 2 px inside (the small tag lies 3 px beyond the large one at 1.3 m): the integral of the
                // ink fraction of the (bilinearly read) profile. Box-filtered pixels and their
                // linear interpolation keep the integral of the step, so this is the edge's
                // position, without the bias a mid-level crossing has between pixel centres.
                let (l, ds) = (2.0, 0.01);
                let mut ink = 0.0;
                let mut s = -l + ds / 2.0;
                while s < l {
                    let val = sample(&img, p.x + s * n.x, p.y + s * n.y);
                    ink += (white - val) / (white - black) * ds;
                    s += ds;
                }
                let c = -l + ink;
                sum += c;
            }
            worst = worst.max((sum / fs.len() as f64).abs());
        }
        assert!(worst < 0.04, "an edge is {worst:.3} px from its true projection ({t:?})");
    }
}

#[test]
fn regions_have_their_reflectance() {
    let cam = CameraModel::default();
    let layout = BoardLayout::dual();
    let cfg = RenderConfig::clean();
    let r = Renderer::new(&cfg, &cam, &layout, 1).unwrap();
    let v = view(looking_down(0.0, 0.0, 0.0), Vector3::new(0.0, 0.0, 1.0));
    let mut img = GrayImage::new(1, 1);
    r.render(&v, 0, &mut img);
    let at = |p: Vector3<f64>| {
        let (rc, tc) = v.board_pose_in_camera();
        let q = cam.project(&(rc * p + tc)).unwrap();
        img.get(q.x.round() as u32, q.y.round() as u32)
    };
    // The small tag's black border (a border cell's centre), the paper beside it, the deck.
    let s = 0.055 / 8.0;
    assert_eq!(at(Vector3::new(-0.0275 + s / 2.0, 0.0, 0.0)), (200.0f64 * 0.06 / 0.85).round() as u8);
    assert_eq!(at(Vector3::new(0.0275 + 0.01, 0.0, 0.0)), 200);
    assert_eq!(at(Vector3::new(0.3, 0.3, 0.0)), (200.0f64 * 0.35 / 0.85).round() as u8);
}

#[test]
fn sensor_noise_has_its_spread() {
    let cam = CameraModel::default();
    let cfg = RenderConfig { exposure_variation: 0.0, vignetting: 0.0, ..RenderConfig::default() };
    let r = Renderer::new(&cfg, &cam, &BoardLayout::dual(), 5).unwrap();
    // Close over the large tag's centre half: a patch of paper? Use the deck instead: uniform.
    let v = view(looking_down(0.0, 0.0, 0.0), Vector3::new(-0.35, -0.35, 0.3));
    let mut img = GrayImage::new(1, 1);
    r.render(&v, 0, &mut img);
    let dn = 200.0 * 0.35 / 0.85;
    let (mut s, mut s2, mut n) = (0.0, 0.0, 0.0);
    for y in 200..280 {
        for x in 280..360 {
            let e = img.get(x, y) as f64 - dn;
            s += e;
            s2 += e * e;
            n += 1.0;
        }
    }
    let sd = (s2 / n - (s / n).powi(2)).sqrt();
    let expected = (1.5f64 * 1.5 + 0.05 * dn).sqrt();
    // 6,400 samples: the standard deviation is known to about 1 %; quantisation adds 1/12 DN².
    assert!((s / n).abs() < 0.2, "mean offset {}", s / n);
    assert!((sd - (expected * expected + 1.0 / 12.0).sqrt()).abs() < 0.1 * expected, "sd {sd} vs {expected}");
}

#[test]
fn motion_blur_spreads_the_edges() {
    let cam = CameraModel::default();
    let r = Renderer::new(&RenderConfig::clean(), &cam, &BoardLayout::dual(), 1).unwrap();
    let rot = looking_down(0.0, 0.0, 0.0);
    let views: Vec<View> = (0..6).map(|k| view(rot, Vector3::new(0.1 + 0.002 * k as f64, 0.0, 0.8))).collect();
    let (mut sharp, mut blurred) = (GrayImage::new(1, 1), GrayImage::new(1, 1));
    r.render(&views[0], 0, &mut sharp);
    r.render_blurred(&views, 0, &mut blurred);
    // The board moves 1 cm along x (about 6 px across the image's columns at 0.8 m): steps
    // across the columns (horizontal gradients over 90 DN, which a sharp edge has) vanish.
    let steep = |img: &GrayImage| {
        let w = img.width as usize;
        img.pixels.chunks(w).map(|row| row.windows(2).filter(|p| (p[0] as i32 - p[1] as i32).abs() > 90).count()).sum::<usize>()
    };
    assert!(steep(&sharp) > 300, "{}", steep(&sharp));
    assert!(steep(&blurred) * 20 < steep(&sharp), "{} vs {}", steep(&blurred), steep(&sharp));
}

#[test]
fn chessboard_squares_alternate() {
    let cam = CameraModel::default();
    let cb = Chessboard { inner_corners: [7, 5], square_m: 0.04 };
    let cfg = RenderConfig { chessboard: Some(cb), ..RenderConfig::clean() };
    let r = Renderer::new(&cfg, &cam, &BoardLayout::dual(), 1).unwrap();
    let v = view(looking_down(0.1, 0.1, 0.2), Vector3::new(0.0, 0.0, 0.6));
    let mut img = GrayImage::new(1, 1);
    r.render(&v, 0, &mut img);
    let (rc, tc) = v.board_pose_in_camera();
    let corners = cb.corners();
    assert_eq!(corners.len(), 35);
    // Around the first inner corner: the square up-left (towards -x, +y) is dark, as OpenCV's.
    let at = |p: Vector3<f64>| {
        let q = cam.project(&(rc * p + tc)).unwrap();
        img.get(q.x.round() as u32, q.y.round() as u32)
    };
    let c = corners[0];
    let d = 0.02;
    assert!(at(c + Vector3::new(-d, d, 0.0)) < 40);
    assert!(at(c + Vector3::new(d, d, 0.0)) > 150);
    assert!(at(c + Vector3::new(d, -d, 0.0)) < 40);
}

#[test]
fn bad_config_is_named() {
    let cam = CameraModel::default();
    let cfg = RenderConfig { supersample: 0, ..RenderConfig::default() };
    let e = Renderer::new(&cfg, &cam, &BoardLayout::dual(), 1).unwrap_err();
    assert!(e.to_string().contains("render.supersample"), "{e}");
    let cfg = RenderConfig { exposure_dn: 300.0, ..RenderConfig::default() };
    assert!(Renderer::new(&cfg, &cam, &BoardLayout::dual(), 1).unwrap_err().to_string().contains("exposure_dn"));
}

/// Detects tag36h11 with bare libapriltag (no adapter) and returns (id, corners) with the
/// library's pixel coordinates.
pub(crate) fn bare_detect(img: &GrayImage) -> Vec<(u32, [Vector2<f64>; 4])> {
    use apriltag_sys::*;
    let mut out = Vec::new();
    // SAFETY: the image struct borrows `img`'s buffer for the call only; the detector and the
    // family are created and destroyed here; the detections array is read within its size.
    unsafe {
        let fam = tag36h11_create();
        let td = apriltag_detector_create();
        apriltag_detector_add_family_bits(td, fam, 2);
        (*td).quad_decimate = 1.0;
        (*td).nthreads = 1;
        let mut im = image_u8 { width: img.width as i32, height: img.height as i32, stride: img.width as i32, buf: img.pixels.as_ptr() as *mut u8 };
        let dets = apriltag_detector_detect(td, &mut im);
        let z = &*dets;
        for i in 0..z.size as usize {
            let d: *mut apriltag_detection = *(z.data as *const *mut apriltag_detection).add(i);
            let d = &*d;
            out.push((d.id as u32, d.p.map(|p| Vector2::new(p[0], p[1]))));
        }
        apriltag_detections_destroy(dets);
        apriltag_detector_destroy(td);
        tag36h11_destroy(fam);
    }
    out
}

/// The rendered tags are the family's: bare libapriltag decodes both with the right ids, and
/// each detected corner lies within 0.5 px of a true projected corner once libapriltag's
/// half-pixel convention (pixel centres at +0.5: its coordinates are OpenCV's + 0.5) is
/// accounted for.
#[test]
fn libapriltag_decodes_the_rendered_tags() {
    let cam = CameraModel::default();
    let layout = BoardLayout::dual();
    let r = Renderer::new(&RenderConfig::default(), &cam, &layout, 3).unwrap();
    let mut img = GrayImage::new(1, 1);
    for (rot, t) in [
        (looking_down(0.0, 0.0, 0.0), Vector3::new(0.1, 0.0, 1.0)),
        (looking_down(0.25, -0.2, 2.0), Vector3::new(0.0, 0.1, 1.5)),
    ] {
        let v = view(rot, t);
        r.render(&v, 1, &mut img);
        let (rc, tc) = v.board_pose_in_camera();
        let mut dets = bare_detect(&img);
        dets.sort_by_key(|d| d.0);
        assert_eq!(dets.iter().map(|d| d.0).collect::<Vec<_>>(), vec![0, 1], "{t:?}");
        let mut offsets = Vec::new();
        for (id, px) in &dets {
            let i = layout.index_of(*id).unwrap();
            let truth: Vec<Vector2<f64>> = layout.corners(i).iter().map(|c| cam.project(&(rc * c + tc)).unwrap()).collect();
            for p in px {
                let nearest = truth.iter().min_by(|a, b| (*a - p).norm().total_cmp(&(*b - p).norm())).unwrap();
                offsets.push(p - nearest);
            }
        }
        let mean = offsets.iter().fold(Vector2::zeros(), |a, o| a + o) / offsets.len() as f64;
        // libapriltag's corners on a noisy frame scatter by a few tenths of a pixel; their mean
        // shows the convention.
        assert!((mean - Vector2::new(0.5, 0.5)).norm() < 0.1, "mean offset {mean:?} at {t:?}");
        for o in &offsets {
            let e = o - Vector2::new(0.5, 0.5);
            assert!(e.norm() < 0.5, "corner off by {o:?} (mean {mean:?}) at {t:?}");
        }
    }
}

