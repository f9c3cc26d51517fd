//! Turning a stream of a drive's samples (live, `pushsense record`, or a log,
//! `pushsense-bridge import`) into a dataset's runs: [`RunCutter`] cuts them into runs of a
//! fixed length of consecutive samples, [`recorded_manifest`] describes the result.
//!
//! The format's arrays are `[runs, samples, channels]`, so every run has the same length. A
//! run holds consecutive samples: a sequence gap (a lost sample, or a silent tick of a log),
//! a sequence number that does not rise (a publisher restart) or a missing truth ends the run
//! in progress, which is dropped and counted — nothing is interpolated or held. A sample
//! flagged `STALE` or `DRIVE_FAULT`, or with an infinite input, is kept as it came, with its
//! flags in the [`FLAGS_FILE`] array (an infinite input gains `STALE`): the trainer masks it
//! (the runtime answers it `INVALID_INPUT` and leaves its state alone; training holds the
//! network's state across it and scores nothing there). A NaN input in an unflagged sample
//! is a signal the source does not have (a log without a motor-current column), which the
//! trainer refuses by run and sample only if a model reads that signal.

use serde::Serialize;

use crate::dataset::{
    Array3, ArrayInfo, ChannelSpec, DATASET_FORMAT, DATASET_VERSION, DatasetManifest,
    FLAGS_CHANNELS, FLAGS_FILE, INPUT_CHANNELS, INPUTS_FILE, NamedValue, RECORDED, TRUTH_CHANNELS,
    TRUTH_FILE, input_row, truth_row,
};
use crate::messages::{MotorChannel, Truth, motor_flags};

/// Samples in a run of `run_s` seconds at `sample_rate_hz` (rounded); `None` unless that is
/// a finite run of at least one sample.
pub fn samples_per_run(run_s: f64, sample_rate_hz: f64) -> Option<usize> {
    let n = (run_s * sample_rate_hz).round();
    (n.is_finite() && n >= 1.0).then_some(n as usize)
}

/// What the cutting did (counts of samples unless named otherwise).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct CutReport {
    /// Samples given.
    pub samples_received: u64,
    /// Sequence numbers skipped (samples lost, or silent ticks).
    pub samples_lost: u64,
    /// Times the sequence did not rise (a publisher restart).
    pub publisher_restarts: u64,
    /// Samples flagged `STALE`/`DRIVE_FAULT` or with an infinite input (kept, flagged).
    pub samples_flagged: u64,
    /// Samples in runs dropped unfinished (a gap, a restart, a missing truth, the end), and
    /// samples without a truth.
    pub samples_in_partial_runs: u64,
    /// Runs complete.
    pub runs: usize,
    /// Samples in complete runs.
    pub samples_written: u64,
}

/// Cuts samples, in sequence order, into runs of `per_run` (see the module docs).
#[derive(Debug, Clone)]
pub struct RunCutter {
    per_run: usize,
    next_seq: Option<u64>,
    current_inputs: Vec<f32>,
    current_truth: Vec<f32>,
    current_flags: Vec<f32>,
    current_len: usize,
    inputs: Vec<f32>,
    truth: Vec<f32>,
    flags: Vec<f32>,
    report: CutReport,
}

impl RunCutter {
    /// Runs of `per_run` (≥ 1) samples.
    pub fn new(per_run: usize) -> Self {
        Self {
            per_run: per_run.max(1),
            next_seq: None,
            current_inputs: Vec::new(),
            current_truth: Vec::new(),
            current_flags: Vec::new(),
            current_len: 0,
            inputs: Vec::new(),
            truth: Vec::new(),
            flags: Vec::new(),
            report: CutReport::default(),
        }
    }

    /// The counts so far.
    pub fn report(&self) -> &CutReport {
        &self.report
    }

    /// The sample `seq` of `channel`, with its truth if one came.
    pub fn push(&mut self, seq: u64, channel: &MotorChannel, truth: Option<&Truth>) {
        self.report.samples_received += 1;
        match self.next_seq {
            Some(next) if seq < next => {
                self.report.publisher_restarts += 1;
                self.drop_current();
            }
            Some(next) if seq > next => {
                self.report.samples_lost += seq - next;
                self.drop_current();
            }
            _ => {}
        }
        self.next_seq = Some(seq + 1);
        let Some(truth) = truth else {
            self.report.samples_in_partial_runs += 1;
            self.drop_current();
            return;
        };
        let row = input_row(channel);
        let flags = channel.flags
            | if row.iter().any(|v| v.is_infinite()) {
                motor_flags::STALE
            } else {
                0
            };
        self.report.samples_flagged += u64::from(flags & motor_flags::UNTRUSTED != 0);
        self.current_inputs.extend(row);
        self.current_truth.extend(truth_row(truth));
        self.current_flags.push(flags as f32);
        self.current_len += 1;
        if self.current_len == self.per_run {
            self.inputs.append(&mut self.current_inputs);
            self.truth.append(&mut self.current_truth);
            self.flags.append(&mut self.current_flags);
            self.current_len = 0;
            self.report.runs += 1;
            self.report.samples_written += self.per_run as u64;
        }
    }

    /// Drops the run in progress (counted).
    fn drop_current(&mut self) {
        self.report.samples_in_partial_runs += self.current_len as u64;
        self.current_inputs.clear();
        self.current_truth.clear();
        self.current_flags.clear();
        self.current_len = 0;
    }

    /// The complete runs' inputs, truth and flags arrays (the run in progress dropped), and
    /// the counts.
    pub fn finish(mut self) -> (Array3, Array3, Array3, CutReport) {
        self.drop_current();
        let runs = self.report.runs;
        let array = |width: usize, data: Vec<f32>| Array3 {
            shape: [runs, self.per_run, width],
            data,
        };
        (
            array(INPUT_CHANNELS.len(), self.inputs),
            array(TRUTH_CHANNELS.len(), self.truth),
            array(FLAGS_CHANNELS.len(), self.flags),
            self.report,
        )
    }
}

/// The manifest of `runs` recorded runs of `per_run` samples at `sample_rate_hz` (inputs,
/// truth and flags), written by `generator`: `fidelity` and `sampling` [`RECORDED`], no run
/// parameters, the scenario text and drive parameters as provenance (empty when unknown).
pub fn recorded_manifest(
    generator: String,
    sample_rate_hz: f64,
    runs: usize,
    per_run: usize,
    scenario_toml: String,
    drive: Vec<NamedValue>,
) -> DatasetManifest {
    let array = |name: &str, file: &str, specs: &[ChannelSpec]| ArrayInfo {
        name: name.into(),
        file: file.into(),
        dtype: "<f4".into(),
        shape: vec![runs, per_run, specs.len()],
        channels: specs.iter().map(|c| c.to_channel()).collect(),
    };
    DatasetManifest {
        format: DATASET_FORMAT.into(),
        version: DATASET_VERSION,
        generator,
        sample_rate_hz,
        samples_per_run: per_run,
        runs,
        sampling: RECORDED.into(),
        fidelity: RECORDED.into(),
        step_s: 0.0,
        settle_s: 0.0,
        seed: 0,
        scenario_toml,
        arrays: vec![
            array("inputs", INPUTS_FILE, &INPUT_CHANNELS),
            array("truth", TRUTH_FILE, &TRUTH_CHANNELS),
            array("flags", FLAGS_FILE, &FLAGS_CHANNELS),
        ],
        drive,
        run_parameters: Vec::new(),
        robot: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn channel(flags: u32, speed: f32) -> MotorChannel {
        MotorChannel {
            speed_rpm: speed,
            flags,
            ..MotorChannel::default()
        }
    }

    fn speeds(inputs: &Array3) -> Vec<f32> {
        inputs
            .data
            .chunks(INPUT_CHANNELS.len())
            .map(|x| x[2])
            .collect()
    }

    #[test]
    fn a_run_length_is_a_whole_number_of_samples_or_refused() {
        assert_eq!(samples_per_run(10.0, 1000.0), Some(10_000));
        assert_eq!(samples_per_run(0.0015, 1000.0), Some(2));
        for (s, hz) in [
            (0.0, 1000.0),
            (0.0004, 1000.0),
            (f64::NAN, 1000.0),
            (1.0, f64::INFINITY),
        ] {
            assert_eq!(samples_per_run(s, hz), None, "{s} s at {hz} Hz");
        }
    }

    #[test]
    fn clean_samples_make_whole_runs_and_the_rest_is_dropped_and_counted() {
        let mut cut = RunCutter::new(3);
        for k in 0..8u64 {
            cut.push(
                k,
                &channel(0, 100.0 + k as f32),
                Some(&Truth::force(k as f32)),
            );
        }
        let (inputs, truth, flags, r) = cut.finish();
        assert_eq!(
            (r.runs, r.samples_written, r.samples_in_partial_runs),
            (2, 6, 2)
        );
        assert_eq!((flags.shape, r.samples_flagged), ([2, 3, 1], 0));
        assert!(flags.data.iter().all(|&f| f == 0.0));
        assert_eq!(inputs.shape, [2, 3, INPUT_CHANNELS.len()]);
        assert_eq!(speeds(&inputs), [100.0, 101.0, 102.0, 103.0, 104.0, 105.0]);
        let forces: Vec<f32> = truth
            .data
            .chunks(TRUTH_CHANNELS.len())
            .map(|x| x[0])
            .collect();
        assert_eq!(forces, [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
    }

    #[test]
    fn a_gap_a_missing_truth_and_a_restart_end_the_run_in_progress_a_flag_does_not() {
        let mut cut = RunCutter::new(3);
        let t = Truth::force(0.0);
        let mut push = |seq: u64, flags: u32, speed: f32, truth: bool| {
            cut.push(seq, &channel(flags, speed), truth.then_some(&t));
        };
        push(0, 0, 1.0, true);
        push(1, 0, 1.0, true);
        push(4, 0, 1.0, true); // 2 and 3 lost: the run of 0, 1 is dropped
        push(5, 0, 1.0, true);
        push(6, 0, 1.0, true); // 4, 5, 6 complete
        push(7, motor_flags::STALE, 3.0, true);
        push(8, 0, f32::INFINITY, true);
        push(9, motor_flags::DRIVE_FAULT, 4.0, true); // 7, 8, 9 complete, flagged
        push(10, 0, 1.0, true);
        push(11, 0, 1.0, false); // its truth never came: 10 dropped
        for k in 0..3 {
            push(k, 0, 2.0, true); // a restart: 0, 1, 2 complete
        }
        let (inputs, _, flags, r) = cut.finish();
        assert_eq!(r.samples_received, 13);
        assert_eq!(r.samples_lost, 2);
        assert_eq!(r.samples_flagged, 3);
        assert_eq!(r.publisher_restarts, 1);
        assert_eq!(r.runs, 3, "{r:?}");
        // Dropped unfinished: 0, 1 (the gap), 10 and 11 (the missing truth).
        assert_eq!(r.samples_in_partial_runs, 4, "{r:?}");
        assert_eq!(
            speeds(&inputs),
            [1.0, 1.0, 1.0, 3.0, f32::INFINITY, 4.0, 2.0, 2.0, 2.0],
            "kept as they came"
        );
        let (stale, fault) = (motor_flags::STALE as f32, motor_flags::DRIVE_FAULT as f32);
        assert_eq!(
            flags.data,
            [0.0, 0.0, 0.0, stale, stale, fault, 0.0, 0.0, 0.0]
        );
    }
}
