//! A short, time-ordered ring buffer of samples with interpolation at any time inside it.

use std::collections::VecDeque;

use nalgebra::Vector3;

use crate::geometry::wrap_pi;
use crate::types::{Attitude, Timed};

/// Values that can be interpolated linearly between two samples.
pub trait Interpolate: Copy {
    /// The value a fraction `f` (0..=1) of the way from `a` to `b`.
    fn interpolate(a: &Self, b: &Self, f: f64) -> Self;
}

impl Interpolate for f64 {
    fn interpolate(a: &Self, b: &Self, f: f64) -> Self {
        a + (b - a) * f
    }
}

impl Interpolate for Vector3<f64> {
    fn interpolate(a: &Self, b: &Self, f: f64) -> Self {
        a + (b - a) * f
    }
}

impl Interpolate for Attitude {
    /// Angles along the shorter way round (yaw 3.1 → -3.1 passes through pi, not 0); rates
    /// linearly.
    fn interpolate(a: &Self, b: &Self, f: f64) -> Self {
        let ang = |x: f64, y: f64| wrap_pi(x + wrap_pi(y - x) * f);
        Attitude {
            roll_rad: ang(a.roll_rad, b.roll_rad),
            pitch_rad: a.pitch_rad + (b.pitch_rad - a.pitch_rad) * f,
            yaw_rad: ang(a.yaw_rad, b.yaw_rad),
            roll_rate_radps: f64::interpolate(&a.roll_rate_radps, &b.roll_rate_radps, f),
            pitch_rate_radps: f64::interpolate(&a.pitch_rate_radps, &b.pitch_rate_radps, f),
            yaw_rate_radps: f64::interpolate(&a.yaw_rate_radps, &b.yaw_rate_radps, f),
        }
    }
}

/// Samples in strictly increasing time order, at most `capacity` of them (the oldest go first).
#[derive(Debug, Clone)]
pub struct History<T> {
    buf: VecDeque<Timed<T>>,
    capacity: usize,
}

impl<T: Interpolate> History<T> {
    /// An empty history holding at most `capacity` (>= 2) samples.
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(2);
        Self { buf: VecDeque::with_capacity(capacity), capacity }
    }

    /// Forgets every sample.
    pub fn clear(&mut self) {
        self.buf.clear();
    }

    /// Number of samples held.
    pub fn len(&self) -> usize {
        self.buf.len()
    }

    /// True when no sample is held.
    pub fn is_empty(&self) -> bool {
        self.buf.is_empty()
    }

    /// Appends a sample. Refused (returns false) when its time is not finite or not after the
    /// newest sample's (out of order, or a duplicate).
    pub fn push(&mut self, sample: Timed<T>) -> bool {
        if !sample.time_s.is_finite() {
            return false;
        }
        if let Some(last) = self.buf.back() {
            if sample.time_s <= last.time_s {
                return false;
            }
        }
        if self.buf.len() == self.capacity {
            self.buf.pop_front();
        }
        self.buf.push_back(sample);
        true
    }

    /// The newest sample.
    pub fn latest(&self) -> Option<Timed<T>> {
        self.buf.back().copied()
    }

    /// The oldest sample.
    pub fn oldest(&self) -> Option<Timed<T>> {
        self.buf.front().copied()
    }

    /// The value at `t_s`: interpolated between the two samples around it, or the nearest sample
    /// when `t_s` lies outside the history by at most `max_gap_s`. `None` when no sample lies
    /// within `max_gap_s` of `t_s`.
    pub fn at(&self, t_s: f64, max_gap_s: f64) -> Option<T> {
        if !t_s.is_finite() || self.buf.is_empty() {
            return None;
        }
        let idx = self.buf.partition_point(|s| s.time_s <= t_s);
        if idx == 0 {
            let first = self.buf.front()?;
            return (first.time_s - t_s <= max_gap_s).then_some(first.value);
        }
        let a = &self.buf[idx - 1];
        if idx == self.buf.len() {
            return (t_s - a.time_s <= max_gap_s).then_some(a.value);
        }
        let b = &self.buf[idx];
        if t_s - a.time_s > max_gap_s && b.time_s - t_s > max_gap_s {
            return None;
        }
        let f = (t_s - a.time_s) / (b.time_s - a.time_s);
        Some(T::interpolate(&a.value, &b.value, f))
    }
}

impl<T: Interpolate> History<T> {
    /// The value at `t_s` when the samples cover it (interpolated, whatever the gap between the
    /// two around it), or the nearest sample when `t_s` lies outside them by at most `edge_s`;
    /// `None` otherwise.
    pub fn covering(&self, t_s: f64, edge_s: f64) -> Option<T> {
        let (first, last) = (self.oldest()?, self.latest()?);
        if !t_s.is_finite() || t_s < first.time_s - edge_s || t_s > last.time_s + edge_s {
            return None;
        }
        self.at(t_s, f64::INFINITY)
    }
}

impl History<Vector3<f64>> {
    /// The time average over `[t0_s, t1_s]` of the curve through the samples: linear between
    /// samples (trapezoid rule), held at the first and last sample's value outside the history.
    /// `t1_s <= t0_s` gives the value at `t0_s`. `None` when empty or a bound is not finite.
    pub fn mean_over(&self, t0_s: f64, t1_s: f64) -> Option<Vector3<f64>> {
        let (first, last) = (self.oldest()?, self.latest()?);
        if !t0_s.is_finite() || !t1_s.is_finite() {
            return None;
        }
        if t1_s <= t0_s {
            return self.at(t0_s, f64::INFINITY);
        }
        let mut sum = first.value * (t1_s.min(first.time_s) - t0_s).max(0.0);
        sum += last.value * (t1_s - t0_s.max(last.time_s)).max(0.0);
        let (a, b) = (t0_s.max(first.time_s), t1_s.min(last.time_s));
        if b > a {
            let start = self.buf.partition_point(|s| s.time_s <= a);
            let (mut tp, mut vp) = (a, self.at(a, f64::INFINITY)?);
            for s in self.buf.iter().skip(start) {
                if s.time_s >= b {
                    break;
                }
                sum += (vp + s.value) * 0.5 * (s.time_s - tp);
                (tp, vp) = (s.time_s, s.value);
            }
            let vb = self.at(b, f64::INFINITY)?;
            sum += (vp + vb) * 0.5 * (b - tp);
        }
        Some(sum / (t1_s - t0_s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn h(samples: &[(f64, f64)]) -> History<f64> {
        let mut h = History::new(8);
        for &(t, v) in samples {
            h.push(Timed::new(t, v));
        }
        h
    }

    #[test]
    fn covering_interpolates_across_any_gap_inside_and_reaches_only_the_edge_outside() {
        let x = h(&[(1.0, 10.0), (3.0, 30.0)]);
        assert_eq!(x.covering(2.0, 0.005), Some(20.0), "1 s from both samples: still inside");
        assert_eq!(x.covering(0.996, 0.005), Some(10.0));
        assert_eq!(x.covering(3.004, 0.005), Some(30.0));
        assert_eq!(x.covering(0.99, 0.005), None);
        assert_eq!(x.covering(3.01, 0.005), None);
        assert_eq!(x.covering(f64::NAN, 0.005), None);
        assert_eq!(History::<f64>::new(4).covering(1.0, 1.0), None);
        // `at` with the same bound refuses the middle of the gap.
        assert_eq!(x.at(2.0, 0.005), None);
    }

    #[test]
    fn interpolates_and_gates_gaps() {
        let h = h(&[(1.0, 10.0), (2.0, 20.0)]);
        assert_eq!(h.at(1.05, 0.1), Some(10.5));
        assert_eq!(h.at(1.25, 0.5), Some(12.5));
        assert_eq!(h.at(1.0, 0.0), Some(10.0));
        assert_eq!(h.at(2.05, 0.1), Some(20.0));
        assert_eq!(h.at(2.2, 0.1), None);
        assert_eq!(h.at(0.95, 0.1), Some(10.0));
        assert_eq!(h.at(0.8, 0.1), None);
        // Between two samples far apart: interpolated only near one of them.
        assert_eq!(h.at(1.5, 0.1), None);
        assert_eq!(h.at(1.5, 0.5), Some(15.0));
        assert_eq!(h.at(f64::NAN, 1.0), None);
    }

    #[test]
    fn refuses_out_of_order_and_drops_oldest() {
        let mut h = h(&[(1.0, 1.0)]);
        assert!(!h.push(Timed::new(1.0, 2.0)));
        assert!(!h.push(Timed::new(0.5, 2.0)));
        assert!(!h.push(Timed::new(f64::NAN, 2.0)));
        for i in 0..20 {
            assert!(h.push(Timed::new(2.0 + i as f64, 0.0)));
        }
        assert_eq!(h.len(), 8);
        assert_eq!(h.oldest().unwrap().time_s, 14.0);
    }

    #[test]
    fn attitude_yaw_interpolates_across_pi() {
        let a = Attitude { yaw_rad: 3.1, ..Default::default() };
        let b = Attitude { yaw_rad: -3.1, ..Default::default() };
        let m = Attitude::interpolate(&a, &b, 0.5);
        assert!((m.yaw_rad.abs() - std::f64::consts::PI).abs() < 1e-12, "{}", m.yaw_rad);
    }

    #[test]
    fn trapezoid_mean() {
        let mut v = History::new(8);
        v.push(Timed::new(0.0, Vector3::new(0.0, 0.0, 0.0)));
        v.push(Timed::new(1.0, Vector3::new(2.0, 0.0, 0.0)));
        v.push(Timed::new(3.0, Vector3::new(2.0, 0.0, 0.0)));
        // Over [0, 3]: area = 1 (ramp) + 4 (flat) = 5 → mean 5/3.
        assert!((v.mean_over(0.0, 3.0).unwrap().x - 5.0 / 3.0).abs() < 1e-12);
        // Over [0.5, 1.5]: area = 0.5*(1+2)*0.5 + 2*0.5 = 1.75 → mean 1.75.
        assert!((v.mean_over(0.5, 1.5).unwrap().x - 1.75).abs() < 1e-12);
        // Outside the history the end values are held: over [-1, 1] area = 0 + 1 → mean 0.5;
        // over [2, 5] → 2.
        assert!((v.mean_over(-1.0, 1.0).unwrap().x - 0.5).abs() < 1e-12);
        assert!((v.mean_over(2.0, 5.0).unwrap().x - 2.0).abs() < 1e-12);
        assert!((v.mean_over(7.0, 9.0).unwrap().x - 2.0).abs() < 1e-12);
    }
}
