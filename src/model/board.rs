//! The marker board on the deck: which tags, how big, where. Pure data and geometry.
//!
//! Board frame: origin at the landing target, x and y in the deck plane (x towards the bow when
//! the board is mounted as by default), z up out of the deck. A tag's corners are listed in the
//! order the detector adapter must deliver them: in the tag's own frame (x right, y up, seen
//! from above) `(-s/2,-s/2), (s/2,-s/2), (s/2,s/2), (-s/2,s/2)`.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// One square tag on the board.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TagSpec {
    /// Tag id in the tag36h11 family.
    pub id: u32,
    /// Side length of the tag's black border square, metres.
    pub size_m: f64,
    /// Centre of the tag in the board frame, metres.
    pub center_m: [f64; 2],
}

/// The board's tags. Default: the paper's dual marker, a 16 cm tag and a 5.5 cm tag 1 cm
/// apart, with the landing target at the small tag's centre (it is the one the camera sees
/// last, so the final approach needs no offset; the large tag's centre is 11.75 cm aft).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoardLayout {
    pub tags: Vec<TagSpec>,
}

impl Default for BoardLayout {
    fn default() -> Self {
        Self::dual()
    }
}

impl BoardLayout {
    /// The paper's dual marker (see the type's doc).
    pub fn dual() -> Self {
        let gap = 0.01;
        Self {
            tags: vec![
                TagSpec { id: 0, size_m: 0.16, center_m: [-(0.16 / 2.0 + gap + 0.055 / 2.0), 0.0] },
                TagSpec { id: 1, size_m: 0.055, center_m: [0.0, 0.0] },
            ],
        }
    }

    /// The paper's single marker: the 16 cm tag alone, the target at its centre.
    pub fn single() -> Self {
        Self { tags: vec![TagSpec { id: 0, size_m: 0.16, center_m: [0.0, 0.0] }] }
    }

    /// Index of the largest tag (the one used high up).
    pub fn largest(&self) -> usize {
        let mut best = 0;
        for (i, t) in self.tags.iter().enumerate() {
            if t.size_m > self.tags[best].size_m {
                best = i;
            }
        }
        best
    }

    /// Corner positions of tag `i` in the board frame (z = 0), in the documented order.
    pub fn corners(&self, i: usize) -> [Vector3<f64>; 4] {
        let t = &self.tags[i];
        let h = t.size_m / 2.0;
        let [cx, cy] = t.center_m;
        [
            Vector3::new(cx - h, cy - h, 0.0),
            Vector3::new(cx + h, cy - h, 0.0),
            Vector3::new(cx + h, cy + h, 0.0),
            Vector3::new(cx - h, cy + h, 0.0),
        ]
    }

    /// Position in `tags` of the tag with this id.
    pub fn index_of(&self, id: u32) -> Option<usize> {
        self.tags.iter().position(|t| t.id == id)
    }

    /// What a set of used tags (bit i = `tags[i]`) means for the status: large, small or both.
    pub fn marker_use(&self, mask: u32) -> crate::types::MarkerUse {
        use crate::types::MarkerUse;
        let large = self.largest();
        let has_large = mask & (1 << large) != 0;
        let has_small = mask & !(1 << large) != 0;
        match (has_large, has_small) {
            (true, true) => MarkerUse::Both,
            (true, false) => MarkerUse::Large,
            (false, true) => MarkerUse::Small,
            (false, false) => MarkerUse::None,
        }
    }

    /// Checks the layout: at least one tag, at most 32, positive sizes, unique ids, no overlap.
    ///
    /// # Errors
    /// A message naming the bad tag.
    pub fn validate(&self) -> Result<(), String> {
        if self.tags.is_empty() || self.tags.len() > 32 {
            return Err(format!("a board needs 1..=32 tags, this one has {}", self.tags.len()));
        }
        for (i, t) in self.tags.iter().enumerate() {
            if !(t.size_m.is_finite() && t.size_m > 0.005 && t.size_m < 5.0) {
                return Err(format!("tags[{i}].size_m = {} must be within 0.005..5 m", t.size_m));
            }
            if t.center_m.iter().any(|c| !c.is_finite() || c.abs() > 10.0) {
                return Err(format!("tags[{i}].center_m = {:?} must be within ±10 m", t.center_m));
            }
            for (j, u) in self.tags.iter().enumerate().take(i) {
                if u.id == t.id {
                    return Err(format!("tags[{i}] and tags[{j}] share id {}", t.id));
                }
                let reach = (t.size_m + u.size_m) / 2.0;
                if (t.center_m[0] - u.center_m[0]).abs() < reach && (t.center_m[1] - u.center_m[1]).abs() < reach {
                    return Err(format!("tags[{i}] (id {}) overlaps tags[{j}] (id {})", t.id, u.id));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::MarkerUse;

    #[test]
    fn dual_layout_gap_is_one_centimetre() {
        let b = BoardLayout::dual();
        b.validate().unwrap();
        let large = b.corners(0);
        let small = b.corners(1);
        assert!((small[0].x - large[1].x - 0.01).abs() < 1e-12);
        assert_eq!(b.largest(), 0);
        assert_eq!(b.marker_use(0b01), MarkerUse::Large);
        assert_eq!(b.marker_use(0b10), MarkerUse::Small);
        assert_eq!(b.marker_use(0b11), MarkerUse::Both);
    }

    #[test]
    fn overlap_is_rejected() {
        let mut b = BoardLayout::dual();
        b.tags[1].center_m = [-0.1, 0.0];
        assert!(b.validate().unwrap_err().contains("overlaps"));
    }
}
