//! The mock autopilot's rendered frame stream over loopback TCP: two clients at once (a raw
//! reader of the wire format and the daemon's own `StreamSource`), valid headers, increasing
//! sequence numbers with gaps only for drops, capture times one camera period apart, and
//! arrival − capture equal to the configured latency on the same clock.
//!
//! The mock runs in-process (its `run` future on a runtime thread); its boot instant (the
//! origin of its boot clock) is taken microseconds after its `on_ready` callback, so the
//! instant of that callback stands for the boot on the test's wall clock.

use std::io::Read;
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use boatland::vision::frame::{FrameHeader, FRAME_HEADER_LEN};
use boatland::vision::source::FrameSource;
use boatland::vision::stream::StreamSource;
use boatland_hil::autopilot::frames::FrameStreamOptions;
use boatland_hil::autopilot::{self as ap, AutopilotOptions};
use boatland_hil::render::RenderConfig;

const LATENCY_S: f64 = 0.080;
const DROP: f64 = 0.1;

#[test]
fn frames_arrive_with_their_capture_times_after_the_latency() {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let frames_addr: SocketAddr = listener.local_addr().unwrap();
    let mut opts = AutopilotOptions::new("udpin:127.0.0.1:0".parse().unwrap());
    opts.duration = Some(Duration::from_secs_f64(3.0));
    opts.frames = Some(FrameStreamOptions {
        listener: Arc::new(listener),
        render: RenderConfig::default(),
        latency_s: Some(LATENCY_S),
        drop_probability: Some(DROP),
    });
    let ready: Arc<Mutex<Option<Instant>>> = Arc::new(Mutex::new(None));
    let ready_cb = ready.clone();
    let mock = std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
        rt.block_on(ap::run(opts, std::future::pending::<()>(), move |_| {
            *ready_cb.lock().unwrap() = Some(Instant::now());
        }))
        .unwrap()
    });

    // Client 1: the raw wire format.
    let raw = std::thread::spawn(move || {
        let mut s = connect(frames_addr);
        s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        let mut got = Vec::new();
        let mut header = [0u8; FRAME_HEADER_LEN];
        let mut pixels = Vec::new();
        let end = Instant::now() + Duration::from_secs_f64(2.2);
        while Instant::now() < end {
            if s.read_exact(&mut header).is_err() {
                break;
            }
            let arrival = Instant::now();
            let h = FrameHeader::decode(&header).expect("a valid header");
            pixels.resize(h.payload_len as usize, 0);
            s.read_exact(&mut pixels).unwrap();
            let mean = pixels.iter().map(|&p| p as f64).sum::<f64>() / pixels.len() as f64;
            got.push((h, arrival, mean));
        }
        got
    });
    // Client 2: the daemon's stream source.
    let daemon_side = std::thread::spawn(move || {
        let mut src = StreamSource::new(frames_addr, Arc::new(AtomicBool::new(false)));
        let mut seqs = Vec::new();
        let end = Instant::now() + Duration::from_secs_f64(2.0);
        while Instant::now() < end {
            if let Ok(f) = src.next_frame() {
                assert_eq!((f.image.width, f.image.height), (640, 480));
                seqs.push((f.sequence, f.capture_time_s));
            }
        }
        seqs
    });

    let got = raw.join().unwrap();
    let seqs = daemon_side.join().unwrap();
    let summary = mock.join().unwrap();
    let boot = ready.lock().unwrap().expect("the mock started");
    let frames = summary.frames.expect("frame counters");

    assert!(got.len() >= 30, "only {} frames in 2.2 s at 30 fps ({frames:?})", got.len());
    assert!(seqs.len() >= 25, "the stream source got {} frames", seqs.len());
    let period_us = 1e6 / 30.0;
    let mut gaps = 0;
    let mut lat_ms = Vec::new();
    for w in got.windows(2) {
        let (a, b) = (&w[0].0, &w[1].0);
        assert!(b.sequence > a.sequence, "sequence {} after {}", b.sequence, a.sequence);
        let k = (b.sequence - a.sequence) as f64;
        gaps += (b.sequence - a.sequence - 1) as usize;
        // One camera period per sequence step, to within a physics step (4 ms).
        let dt = b.capture_time_us as f64 - a.capture_time_us as f64;
        assert!((dt - k * period_us).abs() < 4_500.0, "capture times {dt} µs apart for {k} periods");
    }
    for (h, arrival, mean) in &got {
        assert_eq!((h.width, h.height, h.payload_len), (640, 480, 640 * 480));
        assert!(*mean > 5.0 && *mean < 250.0, "frame {} is blank ({mean})", h.sequence);
        // Arrival − capture, both on the test's wall clock.
        let capture = boot + Duration::from_micros(h.capture_time_us);
        let early = *arrival < capture;
        lat_ms.push(if early { -1e9 } else { arrival.duration_since(capture).as_secs_f64() * 1e3 });
    }
    lat_ms.sort_by(f64::total_cmp);
    let median = lat_ms[lat_ms.len() / 2];
    // Never early: a frame leaves at capture + latency (the world's time follows the wall
    // clock from the boot). The median within 10 ms of the latency: the render thread's wake-up
    // and the loopback write of 300 kB, on a loaded machine.
    let lat = LATENCY_S * 1e3;
    assert!(lat_ms[0] >= lat - 1.0, "a frame arrived {:.1} ms after capture (latency {lat} ms)", lat_ms[0]);
    assert!(median - lat < 10.0, "median arrival − capture {median:.1} ms (latency {lat} ms)");
    // Drops: 10 % of the frames, so gaps exist over ~66 frames but are far from the majority.
    let span = (got.last().unwrap().0.sequence - got[0].0.sequence) as usize;
    assert!(gaps * 3 < span, "{gaps} missing of {span}");
    assert!(frames.dropped > 0 && frames.clients >= 2, "{frames:?}");
    // The daemon's source sees the same numbering and the capture time in seconds.
    for w in seqs.windows(2) {
        assert!(w[1].0 > w[0].0);
        assert!(w[1].1 > w[0].1);
    }
    let (s0, t0) = seqs[0];
    let raw0 = got.iter().find(|(h, _, _)| h.sequence == s0);
    if let Some((h, _, _)) = raw0 {
        assert!((h.capture_time_us as f64 / 1e6 - t0).abs() < 1e-6);
    }
    eprintln!("{} frames, arrival − capture min {:.1} / median {median:.1} / max {:.1} ms, {frames:?}", got.len(), lat_ms[0], lat_ms[lat_ms.len() - 1]);
}

fn connect(addr: SocketAddr) -> TcpStream {
    let end = Instant::now() + Duration::from_secs(2);
    loop {
        match TcpStream::connect(addr) {
            Ok(s) => return s,
            Err(e) if Instant::now() < end => {
                let _ = e;
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(e) => panic!("connecting to {addr}: {e}"),
        }
    }
}
