//! Link benchmark against the mock autopilot as a real process on loopback UDP:
//! command round-trip time, the setpoint interval at 20 Hz as the mock receives it, and the
//! mock's CPU at real time. `cargo bench -p boatland-hil --bench link`. Prints figures; asserts
//! nothing about speed.

#[path = "../tests/autopilot_common/mod.rs"]
mod common;

use std::time::{Duration, Instant};

use boatland::link::px4;
use boatland::link::Px4Mode;
use boatland::link::CommandOutcome;
use boatland::types::Setpoint;

/// utime + stime of a process, seconds (Linux /proc).
fn cpu_seconds(pid: u32) -> Option<f64> {
    boatland::daemon::procfs::cpu_seconds(Some(pid))
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    // `cargo bench` passes `--bench`; any other argument would be a filter: ignore both.
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    let mock = common::MockProcess::spawn(&[]);
    let pid = mock.pid();
    rt.block_on(async {
        let link = common::link_to(mock.addr, |_| {}).await;
        common::wait_state(&link, "the first heartbeat", Duration::from_secs(10), |s| s.heartbeat.is_some()).await;

        // Command round trip: DO_SET_MODE to Hold while disarmed (always accepted), 200 times.
        let mut rtt = Vec::new();
        for _ in 0..200 {
            let t0 = Instant::now();
            let r = link.command(px4::set_mode(Px4Mode::HOLD)).await.unwrap();
            rtt.push(t0.elapsed().as_secs_f64() * 1e3);
            assert_eq!(r, CommandOutcome::Accepted);
        }
        rtt.sort_by(f64::total_cmp);

        // Mock CPU at real time with the link's streams, then with a 20 Hz setpoint stream.
        let window = Duration::from_secs(10);
        let (c0, t0) = (cpu_seconds(pid), Instant::now());
        tokio::time::sleep(window).await;
        let idle_cpu = cpu_seconds(pid).zip(c0).map(|(b, a)| (b - a) / t0.elapsed().as_secs_f64() * 100.0);
        let stream = link.stream_setpoints(Setpoint::default(), 20.0).unwrap();
        let (c0, t0) = (cpu_seconds(pid), Instant::now());
        tokio::time::sleep(window).await;
        let stream_cpu = cpu_seconds(pid).zip(c0).map(|(b, a)| (b - a) / t0.elapsed().as_secs_f64() * 100.0);
        drop(stream);

        println!("link benchmark against boatland-sim autopilot (loopback UDP, release build)");
        println!(
            "command round trip (DO_SET_MODE), 200 commands: median {:.3} ms, p99 {:.3} ms, max {:.3} ms",
            percentile(&rtt, 0.5),
            percentile(&rtt, 0.99),
            rtt[rtt.len() - 1]
        );
        let pct = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.1} %"));
        println!("mock CPU over {} s: {} with the link's streams, {} with a 20 Hz setpoint stream too", window.as_secs(), pct(idle_cpu), pct(stream_cpu));
    });
    let summary = mock.terminate();
    println!(
        "setpoint interval at 20 Hz as the mock received it ({} setpoints): p50 {} ms, p99 {} ms, max {} ms",
        summary["setpoints"], summary["setpoint_interval_p50_ms"], summary["setpoint_interval_p99_ms"], summary["setpoint_interval_max_ms"]
    );
}
