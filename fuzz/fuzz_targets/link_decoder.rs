//! Any bytes, as a stream (serial) and as datagrams (UDP), unsigned and with signing required:
//! the decoder never panics, and yields no more frames than the input can hold.
#![no_main]
use std::sync::Arc;

use boatland::link::frame::{Decoder, LinkStats};
use boatland_dialect::{SigningConfig, SigningData};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut out = Vec::new();
    let stats = Arc::new(LinkStats::default());
    // Serial: split at a byte of the input, as reads would.
    let cut = data.first().map_or(0, |&b| b as usize % (data.len() + 1));
    let mut d = Decoder::new(stats.clone(), None);
    d.push_stream(&data[..cut], &mut out);
    d.push_stream(&data[cut..], &mut out);
    // UDP: the whole input as one datagram, then as datagrams split at every 0xFD.
    let mut d = Decoder::new(stats.clone(), None);
    d.push_datagram(data, &mut out);
    for part in data.split(|&b| b == 0xFD) {
        d.push_datagram(part, &mut out);
    }
    // Signing required: unsigned frames are refused, never a panic.
    let signing = Arc::new(SigningData::from_config(SigningConfig::new([7; 32], 0, true, false)));
    let mut d = Decoder::new(stats, Some((signing, true)));
    d.push_datagram(data, &mut out);
    assert!(out.len() <= 3 * data.len() + 2);
});
