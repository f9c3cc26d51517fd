//! Timed logs (CSV rows, `candump` frames) onto the fixed sample grid.
//!
//! A pass over a log starts its grid at the first event's time `t0`: tick `k` is at
//! `t0 + k · period` and sees every event logged at or before it, through a [`Resampler`]
//! (zero-order hold, staleness, no fabrication). The pass ends with the last tick at or
//! before the last event. Ticks carry a running index — the published sequence number —
//! that keeps rising across passes of `--loop`; a tick where every signal is stale has no
//! sample (the index is skipped, so the runtime sees the silence as a sequence gap).

use pushsense_shared::{MotorChannel, Truth};

use crate::resample::Resampler;
use crate::signal::Updates;

/// Updates logged at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Event {
    /// When, ns (any origin; only differences matter).
    pub t_ns: u64,
    /// What changed.
    pub updates: Updates,
}

/// A log read event by event.
pub trait EventSource {
    /// Why reading failed.
    type Error;
    /// The next event, `None` at the end of the log.
    fn next_event(&mut self) -> Result<Option<Event>, Self::Error>;
    /// Starts over at the beginning of the log.
    fn rewind(&mut self) -> Result<(), Self::Error>;
}

/// One grid point of a replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tick {
    /// Running index: the sequence number of its sample.
    pub index: u64,
    /// The sample, `None` when every signal is stale (nothing is published).
    pub channel: Option<MotorChannel>,
    /// The truth to publish with the sample, if the source has one.
    pub truth: Option<Truth>,
}

/// Turns an [`EventSource`] into [`Tick`]s (see the module docs).
#[derive(Debug)]
pub struct Grid<S> {
    source: S,
    resampler: Resampler,
    period_ns: u64,
    /// `t0` of the current pass, once its first event is read.
    t0: Option<u64>,
    /// The first event not yet applied.
    pending: Option<Event>,
    /// The source has no more events in this pass.
    exhausted: bool,
    /// Time of the latest event read (events are never applied out of order).
    last_t: u64,
    /// Ticks of this pass so far.
    k: u64,
    /// Index of this pass's tick 0.
    base: u64,
}

impl<S: EventSource> Grid<S> {
    /// A grid of `period_ns` over `source`.
    pub fn new(source: S, resampler: Resampler, period_ns: u64) -> Self {
        Self {
            source,
            resampler,
            period_ns: period_ns.max(1),
            t0: None,
            pending: None,
            exhausted: false,
            last_t: 0,
            k: 0,
            base: 0,
        }
    }

    /// The source (for its counters).
    pub fn source(&self) -> &S {
        &self.source
    }

    fn fetch(&mut self) -> Result<Option<Event>, S::Error> {
        if let Some(e) = self.pending.take() {
            return Ok(Some(e));
        }
        if self.exhausted {
            return Ok(None);
        }
        match self.source.next_event()? {
            Some(mut e) => {
                // A timestamp going backwards is applied at the latest time seen.
                e.t_ns = e.t_ns.max(self.last_t);
                self.last_t = e.t_ns;
                Ok(Some(e))
            }
            None => {
                self.exhausted = true;
                Ok(None)
            }
        }
    }

    /// The next tick of this pass, `None` when the pass is over.
    pub fn next_tick(&mut self) -> Result<Option<Tick>, S::Error> {
        let t0 = match self.t0 {
            Some(t0) => t0,
            None => {
                let Some(first) = self.fetch()? else {
                    return Ok(None);
                };
                self.t0 = Some(first.t_ns);
                self.pending = Some(first);
                first.t_ns
            }
        };
        let tick_t = t0 + self.k * self.period_ns;
        while let Some(e) = self.fetch()? {
            if e.t_ns > tick_t {
                self.pending = Some(e);
                break;
            }
            for &u in e.updates.as_slice() {
                self.resampler.update(u, e.t_ns);
            }
        }
        if self.pending.is_none() && self.exhausted && tick_t > self.last_t {
            return Ok(None);
        }
        let index = self.base + self.k;
        self.k += 1;
        let sample = self.resampler.sample(tick_t);
        Ok(Some(Tick {
            index,
            channel: sample.map(|s| s.channel),
            truth: sample.and_then(|s| s.force_n).map(Truth::force),
        }))
    }

    /// Starts another pass from the beginning of the log; indices continue.
    pub fn restart(&mut self) -> Result<(), S::Error> {
        self.source.rewind()?;
        self.resampler.reset();
        self.base += self.k;
        self.k = 0;
        self.t0 = None;
        self.pending = None;
        self.exhausted = false;
        self.last_t = 0;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signal::{Signal, SignalSet, Update};
    use core::convert::Infallible;

    const MS: u64 = 1_000_000;

    struct Events(Vec<Event>, usize);

    impl EventSource for Events {
        type Error = Infallible;
        fn next_event(&mut self) -> Result<Option<Event>, Infallible> {
            self.1 += 1;
            Ok(self.0.get(self.1 - 1).copied())
        }
        fn rewind(&mut self) -> Result<(), Infallible> {
            self.1 = 0;
            Ok(())
        }
    }

    fn ev(t_ns: u64, updates: &[Update]) -> Event {
        let mut u = Updates::default();
        for &x in updates {
            u.push(x).unwrap();
        }
        Event { t_ns, updates: u }
    }

    fn grid(events: Vec<Event>) -> Grid<Events> {
        let provided = SignalSet::of(&[Signal::DcCurrent, Signal::DcVoltage, Signal::Force]);
        Grid::new(Events(events, 0), Resampler::new(provided, 3 * MS, 0), MS)
    }

    fn all(g: &mut Grid<Events>) -> Vec<Tick> {
        std::iter::from_fn(|| g.next_tick().unwrap()).collect()
    }

    #[test]
    fn zero_order_hold_on_the_grid() {
        use Signal::*;
        // Current every 2 ms from t = 100 ms (log origin arbitrary), voltage once.
        let base = 100 * MS;
        let mut g = grid(vec![
            ev(
                base,
                &[
                    Update::Value(DcCurrent, 1.0),
                    Update::Value(DcVoltage, 24.0),
                ],
            ),
            ev(base + 2 * MS, &[Update::Value(DcCurrent, 2.0)]),
            ev(base + 4 * MS + 1, &[Update::Value(DcCurrent, 3.0)]),
        ]);
        let ticks = all(&mut g);
        let cur: Vec<f32> = ticks
            .iter()
            .map(|t| t.channel.unwrap().dc_current_a)
            .collect();
        // Tick 4 is at base + 4 ms, before the third event (1 ns later): it holds 2.0.
        assert_eq!(cur, [1.0, 1.0, 2.0, 2.0, 2.0]);
        assert_eq!(
            ticks.iter().map(|t| t.index).collect::<Vec<_>>(),
            [0, 1, 2, 3, 4]
        );
        // Voltage is stale from tick 4 (age 4 ms > 3 ms): NaN, flagged.
        let v = ticks[4].channel.unwrap();
        assert!(v.dc_voltage_v.is_nan());
        assert_ne!(v.flags & pushsense_shared::motor_flags::STALE, 0);
        assert_eq!(ticks[3].channel.unwrap().dc_voltage_v, 24.0);
        assert!(
            ticks
                .iter()
                .all(|t| t.truth.is_some_and(|x| x.external_force_n.is_nan()))
        );
    }

    #[test]
    fn silence_skips_indices_and_loops_keep_counting() {
        use Signal::*;
        let mut g = grid(vec![
            ev(
                0,
                &[Update::Value(DcCurrent, 1.0), Update::Value(Force, 50.0)],
            ),
            ev(10 * MS, &[Update::Value(DcCurrent, 2.0)]),
        ]);
        let ticks = all(&mut g);
        assert_eq!(ticks.len(), 11, "ticks 0..=10 ms");
        let published: Vec<u64> = ticks
            .iter()
            .filter(|t| t.channel.is_some())
            .map(|t| t.index)
            .collect();
        // Fresh for 3 ms after t = 0, silent from 4 to 9 ms, fresh again at 10.
        assert_eq!(published, [0, 1, 2, 3, 10]);
        assert_eq!(ticks[0].truth.unwrap().external_force_n, 50.0);
        g.restart().unwrap();
        let again = all(&mut g);
        assert_eq!(again[0].index, 11, "indices continue across passes");
        assert_eq!(again[0].channel.unwrap().dc_current_a, 1.0);
    }

    #[test]
    fn backwards_timestamps_are_applied_in_order_and_an_empty_log_has_no_tick() {
        use Signal::*;
        let mut g = grid(vec![
            ev(5 * MS, &[Update::Value(DcCurrent, 1.0)]),
            ev(4 * MS, &[Update::Value(DcCurrent, 2.0)]),
        ]);
        let ticks = all(&mut g);
        assert_eq!(ticks.len(), 1);
        assert_eq!(ticks[0].channel.unwrap().dc_current_a, 2.0);
        assert!(all(&mut grid(vec![])).is_empty());
    }
}
