//! The autopilot's clock (`time_boot_ms`) → the daemon's monotonic seconds. Pure.
//!
//! A sample measured at autopilot time `b` arrives at daemon time `r = b + offset + delay`, with
//! `delay >= 0` (transport, queues, our scheduling). The smallest `r - b` seen is the best
//! estimate of `offset` (the least delayed sample); the capture time of a sample is then
//! `b + offset`, never later than its arrival. The estimate creeps up by
//! [`ClockSync::DRIFT_PER_S`] per second of autopilot time, so that it follows a daemon clock
//! that runs slow against the autopilot's instead of sticking to an old minimum. A backwards
//! jump of `time_boot_ms` (autopilot reboot) starts over.

/// The telemetry's [`ClockSync::offset_s`], published for other threads (the vision pipeline's
/// capture thread): frames from the simulator's stream are stamped on the same autopilot boot
/// clock, but always arrive a camera latency (45 ms) late, so a `ClockSync` of their own would
/// take that latency for the clock offset and stamp every frame at its arrival. Telemetry
/// messages leave the autopilot at their `time_boot_ms`, so theirs is the offset to use.
#[derive(Debug, Clone)]
pub struct SharedOffset(std::sync::Arc<std::sync::atomic::AtomicU64>);

impl Default for SharedOffset {
    fn default() -> Self {
        Self(std::sync::Arc::new(std::sync::atomic::AtomicU64::new(f64::NAN.to_bits())))
    }
}

impl SharedOffset {
    pub fn new() -> Self {
        Self::default()
    }

    /// Publishes an offset (`None`: unknown, e.g. after a reboot reset).
    pub fn set(&self, offset_s: Option<f64>) {
        self.0.store(offset_s.unwrap_or(f64::NAN).to_bits(), std::sync::atomic::Ordering::Relaxed);
    }

    /// The last published offset, daemon seconds minus autopilot seconds.
    pub fn get(&self) -> Option<f64> {
        Some(f64::from_bits(self.0.load(std::sync::atomic::Ordering::Relaxed))).filter(|o| o.is_finite())
    }
}

/// See the module doc.
#[derive(Debug, Clone, Default)]
pub struct ClockSync {
    offset_s: Option<f64>,
    last_boot_s: Option<f64>,
    /// Resets after a reboot (or a jump).
    pub resets: u64,
}

impl ClockSync {
    /// How fast the offset may grow without a new minimum: 200 ppm, beyond any crystal's drift.
    pub const DRIFT_PER_S: f64 = 2e-4;
    /// A `time_boot_ms` this far behind the last one is a reboot, s (streams arrive slightly out
    /// of order over UDP).
    pub const REBOOT_BACKSTEP_S: f64 = 1.0;

    pub fn new() -> Self {
        Self::default()
    }

    /// The capture time on the daemon's clock of a sample stamped `time_boot_ms` that arrived
    /// at `received_s`. Without an autopilot timestamp, the arrival time.
    pub fn capture_time(&mut self, time_boot_ms: Option<u32>, received_s: f64) -> f64 {
        let Some(ms) = time_boot_ms else { return received_s };
        self.capture_time_boot_s(ms as f64 / 1000.0, received_s)
    }

    /// As [`ClockSync::capture_time`] for a timestamp already in autopilot seconds (the frame
    /// stream's microseconds, `time_usec`).
    pub fn capture_time_boot_s(&mut self, boot_s: f64, received_s: f64) -> f64 {
        if !boot_s.is_finite() {
            return received_s;
        }
        if let Some(last) = self.last_boot_s {
            if boot_s + Self::REBOOT_BACKSTEP_S < last {
                self.offset_s = None;
                self.last_boot_s = None;
                self.resets += 1;
            }
        }
        let candidate = received_s - boot_s;
        let offset = match (self.offset_s, self.last_boot_s) {
            (Some(o), Some(last)) => {
                let aged = o + Self::DRIFT_PER_S * (boot_s - last).max(0.0);
                aged.min(candidate)
            }
            _ => candidate,
        };
        self.offset_s = Some(offset);
        self.last_boot_s = Some(self.last_boot_s.map_or(boot_s, |l| l.max(boot_s)));
        (boot_s + offset).min(received_s)
    }

    /// The current offset estimate (daemon seconds minus autopilot seconds).
    pub fn offset_s(&self) -> Option<f64> {
        self.offset_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn least_delayed_sample_sets_the_offset() {
        let mut c = ClockSync::new();
        // Autopilot booted 100 s before the daemon's epoch; delays 30, 10, 50 ms.
        assert!((c.capture_time(Some(200_000), 100.030) - 100.030).abs() < 1e-9);
        assert!((c.capture_time(Some(200_100), 100.110) - 100.110).abs() < 1e-9);
        // A late sample gets the earlier, smaller offset: captured 50 ms (minus drift) before it arrived.
        let t = c.capture_time(Some(200_200), 100.250);
        assert!((t - 100.210).abs() < 1e-4, "{t}");
        assert!(t <= 100.250);
        // No timestamp: the arrival time.
        assert_eq!(c.capture_time(None, 7.0), 7.0);
        // Microsecond stamps (the frame stream) go through the same offset.
        let t = c.capture_time_boot_s(200.300_250, 100.400);
        assert!((t - 100.310_25).abs() < 1e-4, "{t}");
    }

    #[test]
    fn a_late_message_gets_the_telemetry_offset() {
        // Telemetry 10 ms late sets the offset; a LANDING_TARGET captured at boot 200.000 s that
        // arrives 45 ms later is placed at its capture, not its arrival.
        let mut c = ClockSync::new();
        c.capture_time(Some(199_990), 100.000);
        let t = c.capture_time_boot_s(200.000, 100.055);
        assert!((t - 100.010).abs() < 1e-3, "{t}");
        assert!((c.offset_s().unwrap() - (100.000 - 199.990)).abs() < 1e-5, "the late one does not move the offset (beyond the drift allowance)");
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
}
