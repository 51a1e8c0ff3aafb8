//! The autopilot's clock (`time_boot_ms`, `time_usec`) → the daemon's monotonic seconds. Pure.
//!
//! A sample stamped at autopilot time `b` arrives at daemon time `r = b + offset(b) + delay`,
//! with `delay >= 0` (transport, queues, our scheduling). The two clocks do not tick at the same
//! rate: PX4 SIH's boot clock runs 0.4–0.8 % slow against this machine's monotonic clock
//! (AUTOPILOTS.md: 40.0 s → 39.68–39.84 s), ArduCopter SITL's ~150 ppm slow, a real
//! autopilot's crystal some ppm off. So `offset(b) = c + s·(b - b_ref)` is a line, fitted to the
//! *lower envelope* of the `(b, r - b)` points:
//!
//! - the samples are grouped in buckets of [`ClockSync::BUCKET_S`] of autopilot time; a bucket
//!   keeps its least delayed sample (its smallest `r - b`);
//! - the skew `s` is the Theil–Sen slope (the median of the pairwise slopes) of the last
//!   [`ClockSync::WINDOW_S`] of bucket minima, refitted when a bucket closes, limited to
//!   ±[`ClockSync::MAX_SKEW`] (±50 %, beyond which the clock is broken, not drifting: a
//!   simulator that cannot keep real time runs that slow); a
//!   stalled or delayed bucket does not tilt a median;
//! - the intercept `c` is the highest line of that slope that lies under the bucket minima of
//!   the newest [`ClockSync::INTERCEPT_S`] (and under the current sample): delays are never
//!   negative, so the least delayed samples carry the offset, and only recent ones, so that a
//!   clock whose rate changes (PX4 SIH slowing down on a busy machine) is followed at its newest
//!   end.
//!
//! The capture time of a sample is then `b + offset(b)`, never later than its arrival. With
//! less than [`ClockSync::MIN_FIT_SPAN_S`] of buckets the skew is 0 (the first seconds).
//! A `time_boot_ms` that steps back by more than [`ClockSync::REBOOT_BACKSTEP_S`] (autopilot
//! reboot), or a sample that arrives more than [`ClockSync::JUMP_S`] *before* the fitted line
//! says it was sent (the autopilot's clock jumped forward), starts over.
//!
//! Timestamps that arrive late by design (a `LANDING_TARGET`'s capture time, a frame's) are
//! mapped with [`ClockSync::map_boot_s`], which does not touch the fit: they would only ever
//! sit above the envelope, but the telemetry (sent at its `time_boot_ms`) is what defines it.
//!
//! The envelope cannot tell a constant link delay from a clock offset: a telemetry radio's
//! 100–300 ms would make every sample look fresh by that much (issue 12: +50 ms of latency
//! already stopped a landing). The least delay one way is measured by MAVLink's TIMESYNC
//! round trip instead ([`ClockSync::set_link_delay`]: half the least round trip, the link
//! taken as symmetric) and the published model puts capture times that much earlier.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

/// The fitted map from autopilot seconds to daemon seconds: `daemon = boot + c + s·(boot - ref)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockModel {
    /// The autopilot time the line is anchored at, s.
    pub ref_boot_s: f64,
    /// Daemon minus autopilot seconds at `ref_boot_s`.
    pub offset_s: f64,
    /// d(offset)/d(boot): how much faster the daemon's clock runs than the autopilot's
    /// (+0.006: the autopilot's clock is 0.6 % slow).
    pub skew: f64,
}

impl ClockModel {
    /// The offset at autopilot time `boot_s`.
    pub fn offset_at(&self, boot_s: f64) -> f64 {
        self.offset_s + self.skew * (boot_s - self.ref_boot_s)
    }

    /// `boot_s` on the daemon's clock (no arrival bound).
    pub fn to_daemon(&self, boot_s: f64) -> f64 {
        boot_s + self.offset_at(boot_s)
    }
}

/// The telemetry's [`ClockModel`], published for other threads (the vision pipeline's capture
/// thread): frames from the simulator's stream are stamped on the same autopilot boot clock,
/// but always arrive a camera latency (45 ms) late, so a `ClockSync` of their own would take
/// that latency for the clock offset and stamp every frame at its arrival. Telemetry messages
/// leave the autopilot at their `time_boot_ms`, so theirs is the model to use.
#[derive(Debug, Clone, Default)]
pub struct SharedClock(Arc<Mutex<Option<ClockModel>>>);

impl SharedClock {
    pub fn new() -> Self {
        Self::default()
    }

    /// Publishes a model (`None`: unknown, e.g. after a reboot reset).
    pub fn set(&self, model: Option<ClockModel>) {
        *self.0.lock().unwrap_or_else(|e| e.into_inner()) = model;
    }

    /// The last published model.
    pub fn get(&self) -> Option<ClockModel> {
        *self.0.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// One bucket's least delayed sample: autopilot time and `received - boot`, s.
#[derive(Debug, Clone, Copy)]
struct Point {
    boot_s: f64,
    d_s: f64,
}

/// See the module doc.
#[derive(Debug, Clone, Default)]
pub struct ClockSync {
    /// Closed buckets, oldest first, at most `WINDOW_S` of them.
    closed: VecDeque<Point>,
    /// The bucket being filled: its index and its least delayed sample.
    open: Option<(i64, Point)>,
    skew: f64,
    /// The intercept at `ref_boot_s` (the newest autopilot time seen).
    model: Option<ClockModel>,
    last_boot_s: Option<f64>,
    /// The least one-way delay of the link, s (TIMESYNC; 0 until measured).
    link_delay_s: f64,
    /// Resets after a reboot (or a jump).
    pub resets: u64,
}

impl ClockSync {
    /// A bucket of autopilot time, s: its least delayed sample stands for it.
    pub const BUCKET_S: f64 = 0.5;
    /// The skew's fit spans this much autopilot time, s.
    pub const WINDOW_S: f64 = 10.0;
    /// The intercept lies under the bucket minima of this much of the newest autopilot time, s:
    /// a clock whose rate changes (a simulator slowing down as its machine gets busy) bends the
    /// offset, and a line under a whole window's minima then falls below the newest samples.
    pub const INTERCEPT_S: f64 = 2.0;
    /// Below this span of buckets the skew is taken as 0, s.
    pub const MIN_FIT_SPAN_S: f64 = 2.0;
    /// The largest skew believed: ±50 %. A crystal is ppm off; a simulator's clock is what the
    /// machine gives it: PX4 SIH's ran 0.4–1.2 % slow on an idle 2-core machine, and 15–41 %
    /// slow on the same machine when its host was contended (it cannot keep real time; the
    /// daemon measured it, 2026-12-17). With the old ±2.5 % bound the fit stopped there, every
    /// stamp fell further behind, and after ~15 s every observation and range looked stale.
    pub const MAX_SKEW: f64 = 0.5;
    /// A `time_boot_ms` this far behind the last one is a reboot, s (streams arrive slightly out
    /// of order over UDP).
    pub const REBOOT_BACKSTEP_S: f64 = 1.0;
    /// A sample arriving this long before the fitted line says it was sent means the autopilot's
    /// clock jumped forward, s.
    pub const JUMP_S: f64 = 0.5;
    /// The largest link delay believed, s (a satellite hop is 0.6 s one way; more is a broken
    /// measurement).
    pub const MAX_LINK_DELAY_S: f64 = 1.0;

    pub fn new() -> Self {
        Self::default()
    }

    /// The capture time on the daemon's clock of a telemetry sample stamped `time_boot_ms` that
    /// arrived at `received_s`; the sample joins the fit. Without an autopilot timestamp, the
    /// arrival time.
    pub fn capture_time(&mut self, time_boot_ms: Option<u32>, received_s: f64) -> f64 {
        let Some(ms) = time_boot_ms else { return received_s };
        self.capture_time_boot_s(ms as f64 / 1000.0, received_s)
    }

    /// As [`ClockSync::capture_time`] for a timestamp already in autopilot seconds.
    pub fn capture_time_boot_s(&mut self, boot_s: f64, received_s: f64) -> f64 {
        if !boot_s.is_finite() || !received_s.is_finite() {
            return received_s;
        }
        self.observe(boot_s, received_s);
        self.map_boot_s(boot_s, received_s)
    }

    /// The capture time of a late-by-design stamp (a frame's, a `LANDING_TARGET`'s) on the
    /// current fit, without changing it; the arrival time while there is no fit.
    pub fn map_boot_s(&self, boot_s: f64, received_s: f64) -> f64 {
        map_with(self.model().as_ref(), boot_s, received_s)
    }

    /// The current model (`None` before the first sample and after a reset): the envelope's
    /// line, moved earlier by the measured link delay.
    pub fn model(&self) -> Option<ClockModel> {
        self.model.map(|m| ClockModel { offset_s: m.offset_s - self.link_delay_s, ..m })
    }

    /// The current offset at the newest autopilot time (daemon seconds minus autopilot seconds).
    pub fn offset_s(&self) -> Option<f64> {
        self.model().map(|m| m.offset_s)
    }

    /// The least one-way delay of the link, s (half the least TIMESYNC round trip; see the
    /// module doc), clamped to 0..=[`ClockSync::MAX_LINK_DELAY_S`]; non-finite is ignored.
    pub fn set_link_delay(&mut self, one_way_s: f64) {
        if one_way_s.is_finite() {
            self.link_delay_s = one_way_s.clamp(0.0, Self::MAX_LINK_DELAY_S);
        }
    }

    /// The link delay in use, s.
    pub fn link_delay_s(&self) -> f64 {
        self.link_delay_s
    }

    /// The fitted skew (see [`ClockModel::skew`]).
    pub fn skew(&self) -> f64 {
        self.skew
    }

    fn reset(&mut self) {
        self.closed.clear();
        self.open = None;
        self.skew = 0.0;
        self.model = None;
        self.last_boot_s = None;
        self.resets += 1;
    }

    fn observe(&mut self, boot_s: f64, received_s: f64) {
        if let Some(last) = self.last_boot_s {
            if boot_s + Self::REBOOT_BACKSTEP_S < last {
                self.reset();
            }
        }
        let d = received_s - boot_s;
        if let Some(m) = self.model {
            if d < m.offset_at(boot_s) - Self::JUMP_S {
                self.reset();
            }
        }
        let p = Point { boot_s, d_s: d };
        let index = (boot_s / Self::BUCKET_S).floor() as i64;
        match &mut self.open {
            Some((i, best)) if *i == index => {
                if d < best.d_s {
                    *best = p;
                }
            }
            Some((i, _)) if index < *i => {
                // A reordered sample of an already closed bucket: it may still lower the line.
            }
            _ => {
                if let Some((_, done)) = self.open.take() {
                    self.closed.push_back(done);
                    while self.closed.front().is_some_and(|f| boot_s - f.boot_s > Self::WINDOW_S) {
                        self.closed.pop_front();
                    }
                    self.skew = self.fit_skew();
                }
                self.open = Some((index, p));
            }
        }
        let newest = self.last_boot_s.map_or(boot_s, |l| l.max(boot_s));
        self.last_boot_s = Some(newest);
        // The highest line of slope `skew` under the newest `INTERCEPT_S` of bucket minima and
        // this sample.
        let s = self.skew;
        let under = |q: &Point| q.d_s - s * (q.boot_s - newest);
        let mut c = under(&p);
        for q in self.closed.iter().chain(self.open.as_ref().map(|(_, q)| q)) {
            if newest - q.boot_s <= Self::INTERCEPT_S {
                c = c.min(under(q));
            }
        }
        self.model = Some(ClockModel { ref_boot_s: newest, offset_s: c, skew: s });
    }

    /// The Theil–Sen slope of the closed buckets, 0 while they span less than `MIN_FIT_SPAN_S`.
    fn fit_skew(&self) -> f64 {
        let (Some(first), Some(last)) = (self.closed.front(), self.closed.back()) else { return 0.0 };
        if last.boot_s - first.boot_s < Self::MIN_FIT_SPAN_S {
            return 0.0;
        }
        let pts: Vec<Point> = self.closed.iter().copied().collect();
        let mut slopes = Vec::with_capacity(pts.len() * (pts.len() - 1) / 2);
        for (i, a) in pts.iter().enumerate() {
            for b in &pts[i + 1..] {
                let dt = b.boot_s - a.boot_s;
                // Only pairs at least a second apart: a millisecond of jitter over half a second
                // is a 0.2 % slope.
                if dt >= 1.0 {
                    slopes.push((b.d_s - a.d_s) / dt);
                }
            }
        }
        if slopes.is_empty() {
            return 0.0;
        }
        let mid = slopes.len() / 2;
        let (_, m, _) = slopes.select_nth_unstable_by(mid, f64::total_cmp);
        m.clamp(-Self::MAX_SKEW, Self::MAX_SKEW)
    }
}

/// `boot_s` on the daemon's clock by `model`, never later than its arrival.
pub fn map_with(model: Option<&ClockModel>, boot_s: f64, received_s: f64) -> f64 {
    match model {
        Some(m) if boot_s.is_finite() => m.to_daemon(boot_s).min(received_s),
        _ => received_s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn least_delayed_sample_sets_the_offset() {
        let mut c = ClockSync::new();
        // Autopilot booted 100 s before the daemon's epoch; delays 30, 10, 50 ms.
        assert!((c.capture_time(Some(200_000), 100.030) - 100.030).abs() < 1e-9);
        assert!((c.capture_time(Some(200_100), 100.110) - 100.110).abs() < 1e-9);
        // A late sample gets the earlier, smaller offset: captured 50 ms before it arrived.
        let t = c.capture_time(Some(200_200), 100.250);
        assert!((t - 100.210).abs() < 1e-9, "{t}");
        // No timestamp: the arrival time.
        assert_eq!(c.capture_time(None, 7.0), 7.0);
        // Microsecond stamps (the frame stream) go through the same model.
        let t = c.capture_time_boot_s(200.300_250, 100.400);
        assert!((t - 100.310_25).abs() < 1e-9, "{t}");
    }

    #[test]
    fn a_measured_link_delay_puts_capture_times_earlier() {
        // Every sample 300 ms late (a radio), the least one too: the envelope alone calls them
        // fresh; with the TIMESYNC one-way delay they are placed at their true capture.
        let mut c = ClockSync::new();
        for k in 0..20 {
            let boot = 200.0 + 0.05 * k as f64;
            c.capture_time_boot_s(boot, boot - 100.0 + 0.300);
        }
        assert!((c.map_boot_s(200.5, 101.0) - 100.8).abs() < 1e-9, "fresh by the envelope alone");
        c.set_link_delay(0.300);
        assert!((c.map_boot_s(200.5, 101.0) - 100.5).abs() < 1e-9, "{}", c.map_boot_s(200.5, 101.0));
        assert!((c.model().unwrap().offset_s + 100.0).abs() < 1e-9);
        assert_eq!(c.link_delay_s(), 0.3);
        // Bounded, and garbage ignored.
        c.set_link_delay(f64::NAN);
        assert_eq!(c.link_delay_s(), 0.3);
        c.set_link_delay(7.0);
        assert_eq!(c.link_delay_s(), ClockSync::MAX_LINK_DELAY_S);
        c.set_link_delay(-1.0);
        assert_eq!(c.link_delay_s(), 0.0);
    }

    #[test]
    fn a_late_message_gets_the_telemetry_offset() {
        // Telemetry 10 ms late sets the offset; a LANDING_TARGET captured at boot 200.000 s that
        // arrives 45 ms later is placed at its capture, not its arrival, and does not move the fit.
        let mut c = ClockSync::new();
        c.capture_time(Some(199_990), 100.000);
        let before = c.model();
        let t = c.map_boot_s(200.000, 100.055);
        assert!((t - 100.010).abs() < 1e-9, "{t}");
        assert_eq!(c.model(), before);
        // Without a fit yet: the arrival.
        assert_eq!(ClockSync::new().map_boot_s(5.0, 1.0), 1.0);
    }

    #[test]
    fn reboot_starts_over_small_reorder_does_not() {
        let mut c = ClockSync::new();
        c.capture_time(Some(500_000), 10.0);
        c.capture_time(Some(499_500), 10.001); // 0.5 s back: reordered, not a reboot
        assert_eq!(c.resets, 0);
        let t = c.capture_time(Some(1_000), 11.0);
        assert_eq!(c.resets, 1);
        assert_eq!(t, 11.0);
    }

    /// A simulated autopilot clock running `rate` times real time, booted `boot0` s before the
    /// daemon, telemetry at `hz` with seeded delays (a 1 ms floor, exponential tail, and now and
    /// then a 40-200 ms stall), for `duration_s`. Returns the worst capture-time error after
    /// `settle_s`, and the final skew.
    fn drifting_run(rate: f64, boot0: f64, hz: f64, duration_s: f64, settle_s: f64, seed: u64) -> (f64, f64) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut c = ClockSync::new();
        let mut worst: f64 = 0.0;
        let n = (duration_s * hz) as usize;
        for i in 0..n {
            let sent = i as f64 / hz; // daemon seconds
            let boot = boot0 + sent * rate;
            let ms = (boot * 1000.0).floor();
            let mut delay = 0.001 + -0.004 * (1.0 - rng.gen::<f64>()).ln();
            if rng.gen::<f64>() < 0.01 {
                delay += rng.gen_range(0.04..0.2);
            }
            let t = c.capture_time(Some(ms as u32), sent + delay);
            assert!(t <= sent + delay, "a capture time after the arrival");
            // The true send time of the stamp `ms` (the stamp truncates to the millisecond).
            let true_t = (ms / 1000.0 - boot0) / rate;
            if sent > settle_s {
                worst = worst.max((t - true_t).abs());
            }
        }
        (worst, c.skew())
    }

    #[test]
    fn follows_a_clock_off_by_two_percent_for_ten_minutes() {
        // PX4 SIH's -0.8 %, a 2 % fast and a 2 % slow clock, ArduPilot's -150 ppm, 10 minutes of
        // 50 Hz telemetry each. The old offset-only sync (200 ppm of drift allowed) was 4 ms
        // further off per second of uptime at -0.8 %, i.e. 2.4 s after 10 minutes.
        for (rate, seed) in [(0.992, 1), (1.02, 2), (0.98, 3), (1.0 - 150e-6, 4)] {
            let (worst, skew) = drifting_run(rate, 123.4, 50.0, 600.0, 5.0, seed);
            assert!(worst < 0.006, "rate {rate}: worst capture-time error {worst} s");
            let want = 1.0 / rate - 1.0;
            assert!((skew - want).abs() < 2e-4, "rate {rate}: skew {skew} vs {want}");
        }
    }

    #[test]
    fn the_fit_follows_an_offset_jump_and_a_reboot_in_a_drifting_run() {
        let mut c = ClockSync::new();
        let rate = 0.994;
        // 60 s, then the autopilot reboots (boot time restarts at 0.5 s) and runs on.
        for i in 0..3000 {
            let sent = i as f64 * 0.02;
            let boot = 50.0 + sent * rate;
            c.capture_time(Some((boot * 1000.0) as u32), sent + 0.002);
        }
        assert!((c.skew() - (1.0 / rate - 1.0)).abs() < 1e-4, "{}", c.skew());
        let resets = c.resets;
        let mut worst: f64 = 0.0;
        for i in 0..3000 {
            let sent = 60.0 + i as f64 * 0.02;
            let boot = 0.5 + (sent - 60.0) * rate;
            let ms = (boot * 1000.0).floor();
            let t = c.capture_time(Some(ms as u32), sent + 0.002);
            if sent > 65.0 {
                worst = worst.max((t - (60.0 + (ms / 1000.0 - 0.5) / rate)).abs());
            }
        }
        assert_eq!(c.resets, resets + 1);
        assert!(worst < 0.004, "{worst}");
        // A forward jump of the autopilot's clock by 10 s: samples "arrive before they were sent"
        // on the old line: start over, and follow.
        let resets = c.resets;
        let t = c.capture_time(Some(200_000), 120.002);
        assert_eq!(c.resets, resets + 1);
        assert_eq!(t, 120.002);
    }

    #[test]
    fn the_skew_is_bounded() {
        // A broken clock running three times as fast is fitted at the bound, not followed.
        let (_, skew) = drifting_run(3.0, 0.0, 50.0, 30.0, 5.0, 9);
        assert_eq!(skew, -ClockSync::MAX_SKEW);
    }

    #[test]
    fn a_simulator_slowing_down_is_followed_at_its_newest_end() {
        // PX4 SIH as its machine got busy: real time at first, then its boot clock slowing to
        // 0.96 of real time over 20 s (measured 1-4 % slow in one flight), and staying there.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut c = ClockSync::new();
        let (hz, mut boot, mut worst) = (50.0, 0.0, 0.0f64);
        for i in 0..(90.0 * hz) as usize {
            let sent = i as f64 / hz;
            let rate = 1.0 - 0.04 * ((sent - 10.0) / 20.0).clamp(0.0, 1.0);
            boot += rate / hz;
            let ms = (boot * 1000.0).floor();
            let delay = 0.001 + -0.004 * (1.0 - rng.gen::<f64>()).ln();
            let t = c.capture_time(Some(ms as u32), sent + delay);
            if sent > 5.0 {
                worst = worst.max((t - sent).abs());
            }
        }
        // The old fit (a line under a minute of minima) was 0.5 s behind at the end.
        assert!(worst < 0.03, "worst {worst}");
    }

    #[test]
    fn a_simulator_that_cannot_keep_real_time_is_followed() {
        // PX4 SIH on a contended machine: its boot clock at 0.75 of real time (25 % slow).
        let (worst, skew) = drifting_run(0.75, 0.0, 50.0, 120.0, 20.0, 10);
        assert!((skew - (1.0 / 0.75 - 1.0)).abs() < 0.01, "skew {skew}");
        assert!(worst < 0.01, "worst {worst}");
    }
}

/// `t` as UTC (year, month, day, hour, minute, second), whole seconds; times before the UNIX
/// epoch read as the epoch. Howard Hinnant's days_from_civil, inverted.
pub fn utc_civil(t: std::time::SystemTime) -> (i64, i64, i64, i64, i64, i64) {
    let secs = t.duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d, rem / 3600, rem % 3600 / 60, rem % 60)
}
