//! The true tag36h11 bit patterns, read from libapriltag's own family code table
//! (`tag36h11_create()` through `apriltag-sys`), so that the rendered markers are exactly the
//! ones the detector decodes. The only FFI of the renderer.

use thiserror::Error;

/// Why a tag cannot be drawn.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum TagError {
    #[error("tag id {id} is not in tag36h11 (it has {count} codes)")]
    UnknownId { id: u32, count: u32 },
    #[error("libapriltag's tag36h11_create() failed")]
    Family,
    #[error("unexpected tag36h11 layout: width at border {width}, reversed border {reversed}")]
    Layout { width: i32, reversed: bool },
}

/// One tag's cells inside and including its black border: `cells` is `width` x `width`,
/// row-major, row 0 at the top of the tag as printed (the tag's +y side), `true` = white.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TagPattern {
    pub id: u32,
    pub width: usize,
    pub cells: Vec<bool>,
}

impl TagPattern {
    pub fn white(&self, row: usize, col: usize) -> bool {
        self.cells[row * self.width + col]
    }
}

/// The patterns of `ids` in tag36h11 (8 x 8 cells: the black border ring and the 6 x 6 data
/// bits), drawn as libapriltag's `apriltag_to_image` draws them.
///
/// # Errors
/// An id outside the family, or a family whose layout is not the classic one (black border,
/// `width_at_border` 8).
pub fn tag36h11(ids: &[u32]) -> Result<Vec<TagPattern>, TagError> {
    // SAFETY: tag36h11_create returns an owned, initialised family (or null); its arrays have
    // `ncodes` and `nbits` entries; we only read them and destroy the family once.
    unsafe {
        let f = apriltag_sys::tag36h11_create();
        if f.is_null() {
            return Err(TagError::Family);
        }
        let fam = &*f;
        let result = (|| {
            if fam.width_at_border != 8 || fam.reversed_border {
                return Err(TagError::Layout { width: fam.width_at_border, reversed: fam.reversed_border });
            }
            let width = fam.width_at_border as usize;
            let codes = std::slice::from_raw_parts(fam.codes, fam.ncodes as usize);
            let bx = std::slice::from_raw_parts(fam.bit_x, fam.nbits as usize);
            let by = std::slice::from_raw_parts(fam.bit_y, fam.nbits as usize);
            let mut out = Vec::with_capacity(ids.len());
            for &id in ids {
                let Some(&code) = codes.get(id as usize) else {
                    return Err(TagError::UnknownId { id, count: fam.ncodes });
                };
                let mut cells = vec![false; width * width];
                for i in 0..fam.nbits as usize {
                    if code & (1u64 << (fam.nbits as usize - i - 1)) != 0 {
                        let (x, y) = (bx[i] as usize, by[i] as usize);
                        if x < width && y < width {
                            cells[y * width + x] = true;
                        }
                    }
                }
                out.push(TagPattern { id, width, cells });
            }
            Ok(out)
        })();
        apriltag_sys::tag36h11_destroy(f);
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_have_a_black_border_and_differ() {
        let p = tag36h11(&[0, 1, 586]).unwrap();
        for t in &p {
            assert_eq!(t.width, 8);
            for k in 0..8 {
                assert!(!t.white(0, k) && !t.white(7, k) && !t.white(k, 0) && !t.white(k, 7), "border of {}", t.id);
            }
            let whites = t.cells.iter().filter(|c| **c).count();
            assert!(whites > 5 && whites < 31, "tag {} has {whites} white bits", t.id);
        }
        assert_ne!(p[0].cells, p[1].cells);
        assert!(matches!(tag36h11(&[587]), Err(TagError::UnknownId { id: 587, count: 587 })));
    }
}
