//! Any 32 bytes as a frame-stream header: a valid header (which encodes back to the same bytes)
//! or an error, never a panic.
#![no_main]
use boatland::vision::frame::{FrameHeader, FRAME_HEADER_LEN};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(b) = <[u8; FRAME_HEADER_LEN]>::try_from(data.get(..FRAME_HEADER_LEN).unwrap_or(&[])) else { return };
    if let Ok(h) = FrameHeader::decode(&b) {
        assert_eq!(h.encode(), b);
    }
});
