//! The summary of a live run, printed by the demo and `pushsense score` (or as JSON): counts,
//! sample → estimate latency, the shared metrics and R1 per push.

use anyhow::Result;
use pushsense_eval::LiveScore;
use pushsense_eval::metrics::WITHIN_N;

use crate::collector::Collector;

/// What a consumer of a run's force and truth streams says about it.
#[derive(Debug, Clone)]
pub struct RunSummary {
    /// Counts, metrics and pushes ([`pushsense_eval::score_live`]).
    pub score: LiveScore,
    /// Sample → estimate latency of each answered sample, ns, sorted.
    pub latencies_ns: Vec<u64>,
}

impl RunSummary {
    /// Summarises what `c` collected from a run sampled at `sample_rate_hz`.
    pub fn of(c: &Collector, sample_rate_hz: f64) -> Result<Self> {
        Ok(Self {
            score: pushsense_eval::score_live(&c.truths(), &c.estimates, sample_rate_hz)?,
            latencies_ns: c.latencies_ns(),
        })
    }

    /// The latency at quantile `p` (0..=1), µs; NaN without answers.
    pub fn latency_us(&self, p: f64) -> f64 {
        if self.latencies_ns.is_empty() {
            return f64::NAN;
        }
        let i = ((self.latencies_ns.len() - 1) as f64 * p).round() as usize;
        self.latencies_ns[i] as f64 / 1e3
    }

    /// Whether every push met R1 (`None` when the run was not scored).
    pub fn r1_passed(&self) -> Option<bool> {
        self.score.metrics.as_ref()?;
        Some(self.score.pushes.iter().all(|p| p.within_r1))
    }

    /// The summary as one JSON object: the counts, the latency quantiles, the shared metrics
    /// (the keys of `pushsense-runtime eval --json`) and the pushes.
    pub fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "sent": self.score.sent,
            "answered": self.score.answered,
            "lost": self.score.sent.saturating_sub(self.score.answered),
            "latency_p50_us": self.latency_us(0.5),
            "latency_p99_us": self.latency_us(0.99),
            "metrics": self.score.metrics,
            "pushes": self.score.pushes,
            "r1_passed": self.r1_passed(),
        })
    }

    /// Prints the summary; `latency_path` says what the latency measures.
    pub fn print(&self, latency_path: &str) {
        let s = &self.score;
        println!();
        println!("summary");
        println!(
            "  samples sent {}, answered {}, lost {}",
            s.sent,
            s.answered,
            s.sent.saturating_sub(s.answered)
        );
        println!(
            "  sample→estimate latency ({latency_path}): p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
            self.latency_us(0.5),
            self.latency_us(0.99),
            self.latency_us(1.0)
        );
        let Some(m) = &s.metrics else {
            println!("  (samples were lost: accuracy over the full run is not scored)");
            return;
        };
        println!(
            "  estimate error: per-sample RMSE {}, 100 ms window RMSE {:.2} N, worst window {:.2} N",
            m.sample_rmse_n
                .map_or("n/a (window mode)".to_owned(), |v| format!("{v:.2} N")),
            m.window_rmse_n,
            m.window_max_abs_error_n
        );
        println!(
            "  pushes {}, detected {}, detection latency p50 {} (estimate reaching half the peak, vs the true force)",
            m.pushes,
            m.pushes - m.missed_pushes,
            m.latency_p50_ms
                .map_or("n/a".to_owned(), |v| format!("{v:.1} ms"))
        );
        println!(
            "  false alarms {} of {} quiet samples",
            m.false_alarms, m.quiet_samples
        );
        println!("  R1 (every 100 ms window within {WITHIN_N} N of the true force), per push:");
        for (k, p) in s.pushes.iter().enumerate() {
            println!(
                "    push {}: {:>6.3} s, {:.2} s long, peak {:>5.1} N: worst window {:>5.2} N  {}",
                k + 1,
                p.start_s,
                p.duration_s,
                p.peak_n,
                p.worst_window_error_n,
                if p.within_r1 { "pass" } else { "FAIL" }
            );
        }
        println!(
            "  R1 {}: worst window {:.2} N over the whole run",
            if m.window_max_abs_error_n <= WITHIN_N {
                "met"
            } else {
                "NOT met"
            },
            m.window_max_abs_error_n
        );
    }
}
