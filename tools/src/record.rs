//! `pushsense record`: a live drive's samples and truth (drive-sim, or a bridge with a load
//! cell) written as a dataset in the simulator's format (`inputs.npy`, `truth.npy`,
//! `manifest.json`), so the trainer and the observer identification can learn from it.
//!
//! Samples are paired with their truth by sequence number and cut into runs of a fixed length
//! by [`RunCutter`] (consecutive samples: a gap, a restart or a missing truth drops the run in
//! progress, counted; a `STALE`/`DRIVE_FAULT` sample or an infinite value is kept, flagged in
//! `flags.npy`, for the trainer to mask; NaN, a signal the drive does not report, is kept).
//! Recording stops on SIGINT/SIGTERM, after `duration`, or when no sample came for `idle`
//! once some had; the complete runs are then written ([`DatasetWriter`]: a temporary
//! directory taken at the start and renamed, never half-written, never overwriting).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use pushsense_shared::dataset::{DatasetWriter, NamedValue};
use pushsense_shared::ipc::{self, StreamListener, StreamSubscriber};
use pushsense_shared::recording::{CutReport, RunCutter, recorded_manifest, samples_per_run};
use pushsense_shared::{DriveId, GroundTruth, MotorSample, Stream};
use serde::Serialize;

/// What to record.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// iceoryx2 domain.
    pub domain: String,
    /// The drive whose streams are recorded.
    pub drive: DriveId,
    /// The dataset directory to create.
    pub out: PathBuf,
    /// Samples per second (the dataset's `sample_rate_hz`).
    pub sample_rate_hz: f64,
    /// Length of each run, s.
    pub run_s: f64,
    /// Stop after this long (default: on a signal or when the samples stop).
    pub duration: Option<Duration>,
    /// Stop when no sample came for this long, once some had.
    pub idle: Duration,
    /// Provenance: the drive-sim scenario (or drive description) of what was recorded; its
    /// text goes into the manifest's `scenario_toml` and its `[drive]` into `drive`.
    pub scenario: Option<PathBuf>,
}

/// What a recording did.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RecordReport {
    /// The runs and what was dropped.
    #[serde(flatten)]
    pub cut: CutReport,
    /// `true` if SIGINT/SIGTERM ended the recording.
    pub stopped_by_signal: bool,
    /// The dataset directory (none when no run was complete: nothing is written).
    pub out: Option<PathBuf>,
}

/// Samples and truths by sequence number until both are in, fed to the cutter in order.
#[derive(Debug)]
struct Pairing {
    cutter: RunCutter,
    pending: BTreeMap<u64, MotorSample>,
    truths: BTreeMap<u64, GroundTruth>,
    last_received: Option<u64>,
}

impl Pairing {
    fn sample(&mut self, s: MotorSample) -> Result<()> {
        if s.channel_count != 1 {
            bail!(
                "sample {} has {} motor channels: `pushsense record` writes single-motor \
                 datasets (a robot's is not supported yet)",
                s.seq,
                s.channel_count
            );
        }
        if self.last_received.is_some_and(|last| s.seq <= last) {
            // The publisher started over: what waits from its last life is settled first
            // (sequence numbers repeat).
            self.advance(0, true);
        }
        self.last_received = Some(s.seq);
        self.pending.insert(s.seq, s);
        Ok(())
    }

    /// Feeds every sample whose truth has come, in sequence order. A truth may trail its
    /// sample a little; a sample more than `lag` behind goes without (`flush`: all do).
    fn advance(&mut self, lag: usize, flush: bool) {
        while let Some((&seq, _)) = self.pending.first_key_value() {
            let truth = self.truths.remove(&seq);
            if truth.is_none() && !flush && self.pending.len() <= lag {
                break;
            }
            let Some((_, s)) = self.pending.pop_first() else {
                break;
            };
            self.cutter
                .push(seq, &s.channels[0], truth.map(|t| t.truth()).as_ref());
        }
        // Truths whose sample is gone are of no use.
        if let Some(&first) = self.pending.keys().next() {
            self.truths.retain(|&k, _| k >= first);
        } else if let Some(last) = self.last_received {
            self.truths.retain(|&k, _| k > last);
        }
    }
}

/// Records until a signal, `duration` or the samples stop; writes the completed runs.
pub fn record(options: &RecordOptions) -> Result<RecordReport> {
    let Some(per_run) = samples_per_run(options.run_s, options.sample_rate_hz) else {
        bail!(
            "--run-s {} at {} Hz is not a run of at least one sample",
            options.run_s,
            options.sample_rate_hz
        );
    };
    let (scenario_toml, drive) = provenance(options.scenario.as_ref())?;
    // Taken at once (an existing --out is refused before anything is recorded), removed if
    // no run completes.
    let writer = DatasetWriter::begin(&options.out)?;
    let node = ipc::node(&options.domain, "pushsense-record")?;
    let samples = StreamSubscriber::<MotorSample>::create(&node, &options.drive, Stream::Samples)?;
    let truths = StreamSubscriber::<GroundTruth>::create(&node, &options.drive, Stream::Truth)?;
    let listener = StreamListener::create(&node, &options.drive, Stream::Samples)?;
    let mut pairing = Pairing {
        cutter: RunCutter::new(per_run),
        pending: BTreeMap::new(),
        truths: BTreeMap::new(),
        last_received: None,
    };
    let start = Instant::now();
    let mut last_sample = None::<Instant>;
    let mut stopped_by_signal = false;
    loop {
        if !ipc::running(&node) {
            stopped_by_signal = true;
            break;
        }
        listener.wait(Duration::from_millis(10))?;
        let mut got = false;
        while let Some(s) = samples.receive()? {
            pairing.sample(s)?;
            got = true;
        }
        while let Some(t) = truths.receive()? {
            pairing.truths.insert(t.seq, t);
        }
        pairing.advance(64, false);
        if got {
            last_sample = Some(Instant::now());
        }
        if options.duration.is_some_and(|d| start.elapsed() >= d)
            || last_sample.is_some_and(|t| t.elapsed() >= options.idle)
        {
            break;
        }
    }
    // What is still in flight; the run in progress is not complete and is dropped.
    while let Some(t) = truths.receive()? {
        pairing.truths.insert(t.seq, t);
    }
    pairing.advance(0, true);
    let (inputs, truth, flags, cut) = pairing.cutter.finish();
    let mut report = RecordReport {
        cut,
        stopped_by_signal,
        out: None,
    };
    if report.cut.runs > 0 {
        let generator = format!(
            "pushsense record {} (domain {}, drive {})",
            env!("CARGO_PKG_VERSION"),
            options.domain,
            options.drive
        );
        let manifest = recorded_manifest(
            generator,
            options.sample_rate_hz,
            report.cut.runs,
            per_run,
            scenario_toml,
            drive,
        );
        writer
            .finish(&inputs, &truth, Some(&flags), &manifest)
            .with_context(|| format!("writing {}", options.out.display()))?;
        report.out = Some(options.out.clone());
    }
    Ok(report)
}

/// The scenario's text and its drive's named parameters (empty without one).
fn provenance(scenario: Option<&PathBuf>) -> Result<(String, Vec<NamedValue>)> {
    let Some(path) = scenario else {
        return Ok((String::new(), Vec::new()));
    };
    let s = drive_sim::Scenario::load(path)?;
    let drive = s
        .file
        .drive
        .named_values()
        .into_iter()
        .map(|(name, value)| NamedValue {
            name: name.to_owned(),
            value,
        })
        .collect();
    Ok((s.text, drive))
}

#[cfg(test)]
mod tests {
    use super::*;
    use pushsense_shared::{MotorChannel, Truth};

    fn pairing() -> Pairing {
        Pairing {
            cutter: RunCutter::new(2),
            pending: BTreeMap::new(),
            truths: BTreeMap::new(),
            last_received: None,
        }
    }

    fn sample(seq: u64) -> MotorSample {
        MotorSample::single(seq, seq, MotorChannel::default())
    }

    #[test]
    fn truths_pair_with_their_samples_in_any_arrival_order_and_a_restart_settles_the_old_life() {
        let mut p = pairing();
        // A truth before its sample, one after, one never (given up past the lag).
        p.truths
            .insert(0, GroundTruth::new(0, 0, Truth::force(1.0)));
        p.sample(sample(0)).unwrap();
        p.sample(sample(1)).unwrap();
        p.advance(8, false);
        p.truths
            .insert(1, GroundTruth::new(1, 1, Truth::force(1.0)));
        p.advance(8, false);
        assert_eq!(p.cutter.report().runs, 1);
        p.sample(sample(2)).unwrap();
        p.advance(8, false);
        assert_eq!(
            p.cutter.report().samples_received,
            2,
            "2 waits for its truth"
        );
        // The publisher restarts: 2 is settled without a truth, then 0, 1 pair again.
        p.sample(sample(0)).unwrap();
        p.sample(sample(1)).unwrap();
        for k in 0..2 {
            p.truths
                .insert(k, GroundTruth::new(k, k, Truth::force(2.0)));
        }
        p.advance(0, true);
        let (_, truth, _, r) = p.cutter.finish();
        assert_eq!((r.runs, r.publisher_restarts), (2, 1), "{r:?}");
        assert_eq!(r.samples_in_partial_runs, 1, "{r:?}");
        assert_eq!(truth.data[truth.data.len() - 4], 2.0);
    }

    #[test]
    fn a_robot_sample_is_refused_by_name() {
        let mut s = sample(5);
        s.channel_count = 4;
        let err = pairing().sample(s).unwrap_err().to_string();
        assert!(err.contains("sample 5 has 4 motor channels"), "{err}");
    }
}
