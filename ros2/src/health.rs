//! The estimator's health as ROS diagnostics: counters since start, the last window's
//! latencies, and the level by the rules of [`Health::status`].

use pushsense_eval::vector::percentile;
use pushsense_shared::{ForceEstimate, estimate_flags};

use crate::msgs::{DiagnosticStatus, KeyValue, Level};

/// Latencies kept per window (a 1 s window at 1 kHz holds 1000; beyond this, the window's
/// percentiles describe its first `WINDOW_CAPACITY` estimates). Preallocated: recording
/// never allocates.
pub const WINDOW_CAPACITY: usize = 4096;

/// Runtime latency p99 above which the status is WARN, µs (the runtime's budget: a sample
/// answered within half the 1 kHz period, so the estimate is out before the next sample).
pub const RUNTIME_P99_WARN_US: f64 = 500.0;

/// Counters of one kind, since start and in the current window.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Count {
    total: u64,
    window: u64,
}

impl Count {
    fn add(&mut self, n: u64) {
        self.total += n;
        self.window += n;
    }
}

/// What the node has seen of the force stream.
#[derive(Debug)]
pub struct Health {
    robot: String,
    estimator: String,
    model_id: Option<u32>,
    last_seq: Option<u64>,
    estimates: Count,
    published: Count,
    untrusted: Count,
    invalid: Count,
    out_of_range: Count,
    lost: Count,
    ros_write_failures: Count,
    runtime_us: Vec<f64>,
    delivery_us: Vec<f64>,
}

impl Health {
    /// Nothing seen yet, for `robot`'s estimator named `estimator` (as configured).
    pub fn new(robot: &str, estimator: &str) -> Self {
        Self {
            robot: robot.to_owned(),
            estimator: estimator.to_owned(),
            model_id: None,
            last_seq: None,
            estimates: Count::default(),
            published: Count::default(),
            untrusted: Count::default(),
            invalid: Count::default(),
            out_of_range: Count::default(),
            lost: Count::default(),
            ros_write_failures: Count::default(),
            runtime_us: Vec::with_capacity(WINDOW_CAPACITY),
            delivery_us: Vec::with_capacity(WINDOW_CAPACITY),
        }
    }

    /// Records an estimate received at `received_ns` (CLOCK_MONOTONIC); its latencies count
    /// unless it is `STALE`. Samples whose
    /// estimates never arrived (gaps in the answered sequence numbers) count as lost; a
    /// sequence number at or below the last one is a restarted publisher, not a loss.
    pub fn estimate(&mut self, e: &ForceEstimate, received_ns: u64) {
        self.estimates.add(1);
        self.model_id = Some(e.model_id);
        if let Some(last) = self.last_seq
            && e.sample_seq > last
        {
            self.lost.add(e.sample_seq - last - 1);
        }
        self.last_seq = Some(e.sample_seq);
        if e.flags & estimate_flags::UNTRUSTED != 0 || !e.force_n.is_finite() {
            self.untrusted.add(1);
        }
        if e.flags & estimate_flags::INVALID_INPUT != 0 {
            self.invalid.add(1);
        }
        if e.flags & estimate_flags::OUT_OF_RANGE != 0 {
            self.out_of_range.add(1);
        }
        // A stale estimate answers no new sample (the runtime says the samples stopped): its
        // age is not a latency.
        if e.flags & estimate_flags::STALE == 0 && self.runtime_us.len() < WINDOW_CAPACITY {
            let us = |to: u64| to.saturating_sub(e.sample_timestamp_ns) as f64 * 1e-3;
            self.runtime_us.push(us(e.estimate_timestamp_ns));
            self.delivery_us.push(us(received_ns));
        }
    }

    /// Records an estimate published on ROS.
    pub fn published(&mut self) {
        self.published.add(1);
    }

    /// Records a ROS write that failed (the message is dropped).
    pub fn write_failed(&mut self) {
        self.ros_write_failures.add(1);
    }

    /// The status of the window since the last call, then starts a new window. Rules:
    /// - ERROR when no estimate arrived in the window (estimator stopped, stale stream), or
    ///   every one of them was untrusted (nothing a consumer may act on);
    /// - WARN when some were untrusted (invalid input, out of range, stale, warming up),
    ///   samples were lost, a ROS write failed, or the runtime's latency p99 exceeded
    ///   [`RUNTIME_P99_WARN_US`];
    /// - OK otherwise.
    pub fn status(&mut self) -> DiagnosticStatus {
        self.runtime_us.sort_by(f64::total_cmp);
        self.delivery_us.sort_by(f64::total_cmp);
        let runtime_p99 = percentile(&self.runtime_us, 99.0);
        let w = |c: &Count| c.window;
        let (level, message) = if w(&self.estimates) == 0 {
            (
                Level::Error,
                "no estimates (estimator stopped or stream stale)".to_owned(),
            )
        } else if w(&self.untrusted) == w(&self.estimates) {
            (Level::Error, "every estimate untrusted".to_owned())
        } else {
            let mut reasons = Vec::new();
            if w(&self.untrusted) > 0 {
                reasons.push(format!("{} untrusted estimates", w(&self.untrusted)));
            }
            if w(&self.lost) > 0 {
                reasons.push(format!("{} samples lost", w(&self.lost)));
            }
            if w(&self.ros_write_failures) > 0 {
                reasons.push(format!("{} ROS writes failed", w(&self.ros_write_failures)));
            }
            if runtime_p99.is_some_and(|p| p > RUNTIME_P99_WARN_US) {
                reasons.push(format!(
                    "runtime latency p99 {:.0} us > {RUNTIME_P99_WARN_US:.0} us",
                    runtime_p99.unwrap_or_default()
                ));
            }
            if reasons.is_empty() {
                (Level::Ok, "estimating".to_owned())
            } else {
                (Level::Warn, reasons.join(", "))
            }
        };
        let us = |v: Option<f64>| v.map_or_else(|| "n/a".to_owned(), |v| format!("{v:.1}"));
        let mut values = vec![
            kv("estimator", self.estimator.clone()),
            kv(
                "model_id",
                self.model_id
                    .map_or_else(|| "n/a".to_owned(), |id| format!("{id:08x}")),
            ),
        ];
        for (name, c) in [
            ("estimates", &self.estimates),
            ("published", &self.published),
            ("untrusted", &self.untrusted),
            ("invalid_input", &self.invalid),
            ("out_of_range", &self.out_of_range),
            ("lost", &self.lost),
            ("ros_write_failures", &self.ros_write_failures),
        ] {
            values.push(kv(&format!("{name}_total"), c.total.to_string()));
            values.push(kv(&format!("{name}_last_window"), c.window.to_string()));
        }
        for (name, sorted) in [
            ("runtime", &self.runtime_us),
            ("delivery", &self.delivery_us),
        ] {
            for p in [50.0, 99.0, 100.0] {
                let label = if p == 100.0 {
                    "max".to_owned()
                } else {
                    format!("p{p:.0}")
                };
                values.push(kv(
                    &format!("{name}_latency_{label}_us"),
                    us(percentile(sorted, p)),
                ));
            }
        }
        for c in [
            &mut self.estimates,
            &mut self.published,
            &mut self.untrusted,
            &mut self.invalid,
            &mut self.out_of_range,
            &mut self.lost,
            &mut self.ros_write_failures,
        ] {
            c.window = 0;
        }
        self.runtime_us.clear();
        self.delivery_us.clear();
        DiagnosticStatus {
            level: level as u8,
            name: format!("pushsense: force estimator ({})", self.robot),
            message,
            hardware_id: self.robot.clone(),
            values,
        }
    }
}

fn kv(key: &str, value: String) -> KeyValue {
    KeyValue {
        key: key.to_owned(),
        value,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn estimate(seq: u64, flags: u32) -> ForceEstimate {
        ForceEstimate {
            sample_seq: seq,
            sample_timestamp_ns: seq * 1_000_000,
            estimate_timestamp_ns: seq * 1_000_000 + 20_000,
            force_n: 10.0,
            force_x_n: 10.0,
            force_y_n: 0.0,
            direction_rad: 0.0,
            torque_z_nm: f32::NAN,
            flags,
            model_id: 0x1234_abcd,
            reserved: 0,
        }
    }

    fn value<'a>(s: &'a DiagnosticStatus, key: &str) -> &'a str {
        &s.values.iter().find(|v| v.key == key).unwrap().value
    }

    #[test]
    fn a_quiet_window_is_an_error_and_a_clean_one_ok() {
        let mut h = Health::new("robot", "lstm");
        let s = h.status();
        assert_eq!(s.level, Level::Error as u8);
        assert_eq!(value(&s, "model_id"), "n/a");
        for seq in 1..=100 {
            h.estimate(&estimate(seq, 0), seq * 1_000_000 + 50_000);
            h.published();
        }
        let s = h.status();
        assert_eq!(s.level, Level::Ok as u8, "{s:?}");
        assert_eq!(s.hardware_id, "robot");
        assert_eq!(value(&s, "estimator"), "lstm");
        assert_eq!(value(&s, "model_id"), "1234abcd");
        assert_eq!(value(&s, "estimates_total"), "100");
        assert_eq!(value(&s, "published_last_window"), "100");
        assert_eq!(value(&s, "runtime_latency_p50_us"), "20.0");
        assert_eq!(value(&s, "delivery_latency_max_us"), "50.0");
        let s = h.status();
        assert_eq!(s.level, Level::Error as u8, "the next window saw nothing");
        assert_eq!(value(&s, "estimates_total"), "100");
        assert_eq!(value(&s, "estimates_last_window"), "0");
    }

    #[test]
    fn gaps_and_untrusted_estimates_warn_and_restarts_are_not_losses() {
        let mut h = Health::new("robot", "lstm");
        h.estimate(&estimate(10, 0), 0);
        h.estimate(&estimate(14, estimate_flags::OUT_OF_RANGE), 0);
        h.estimate(&estimate(2, 0), 0); // restarted publisher
        h.estimate(&estimate(3, 0), 0);
        let s = h.status();
        assert_eq!(s.level, Level::Warn as u8);
        assert_eq!(s.message, "1 untrusted estimates, 3 samples lost");
        assert_eq!(value(&s, "lost_total"), "3");
        assert_eq!(value(&s, "out_of_range_total"), "1");
        h.estimate(&estimate(4, estimate_flags::INVALID_INPUT), 0);
        h.estimate(&estimate(5, estimate_flags::STALE), 900_000_000);
        let s = h.status();
        assert_eq!(s.level, Level::Error as u8);
        assert_eq!(s.message, "every estimate untrusted");
        assert_eq!(value(&s, "invalid_input_total"), "1");
        assert_eq!(
            value(&s, "delivery_latency_max_us"),
            "0.0",
            "a stale estimate's age is no latency"
        );
    }

    #[test]
    fn a_slow_runtime_or_failed_writes_warn() {
        let mut h = Health::new("robot", "platform");
        let mut e = estimate(1, 0);
        e.estimate_timestamp_ns = e.sample_timestamp_ns + 800_000;
        h.estimate(&e, 0);
        h.write_failed();
        let s = h.status();
        assert_eq!(s.level, Level::Warn as u8);
        assert_eq!(
            s.message,
            "1 ROS writes failed, runtime latency p99 800 us > 500 us"
        );
    }
}
