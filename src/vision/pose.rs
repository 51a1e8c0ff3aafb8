//! Board pose from tag corners (being written).
use nalgebra::Vector2;

/// The four corners of one detected tag, in pixels as the camera delivered them (distorted),
/// in the order documented in [`super::board`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagCorners {
    pub id: u32,
    pub corners_px: [Vector2<f64>; 4],
}
