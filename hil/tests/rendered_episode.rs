//! One landing through the rendered camera in-process: rendered frames, the daemon's
//! libapriltag detector, the pose fit, the controller (`eval --camera render`'s path). One
//! static-boat episode on the default world (a few seconds of CPU), held to the SPEC's
//! success definition and to the demo's 0.10 m landing-error bound.

use boatland_hil::episode::{run_episode_with, run_seed, CameraMode};
use boatland_hil::eval::constant_from_config;
use boatland_hil::render::RenderConfig;
use boatland_hil::scenario::Suite;

#[test]
fn a_rendered_camera_episode_lands_on_the_board() {
    let suite = Suite::builtin("paper-table").unwrap();
    let s = suite.scenarios.iter().find(|s| s.name == "static/dual").unwrap();
    let detector = boatland::vision::detect::DetectorConfig { decimation: 1.0, ..Default::default() };
    let mode = CameraMode::Render { render: RenderConfig::default(), detector };
    let r = run_episode_with(s, constant_from_config(s), run_seed(1, &s.base_name, 0), None, &mode).unwrap();
    assert!(r.success, "{:?}", r.failure);
    let e = r.landing_error_m.unwrap();
    assert!(e < 0.10, "landing error {e:.3} m");
    // Frames were rendered and detected: the drops are the world's 2 %, and most frames gave
    // a pose (the board is in view from the start at 4 m).
    assert!(r.frames > 100 && r.frames_dropped < r.frames / 10, "{} frames, {} dropped", r.frames, r.frames_dropped);
}
