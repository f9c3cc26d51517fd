//! Turning a stream of a drive's or a robot's samples (live, `pushsense record`, or a log,
//! `pushsense-bridge import`) into a dataset's runs: [`RunCutter`] cuts them into runs of a
//! fixed length of consecutive samples, [`recorded_manifest`] (a single motor) and
//! [`recorded_robot_manifest`] describe the result.
//!
//! The format's arrays are `[runs, samples, channels]`, so every run has the same length. A
//! run holds consecutive samples: a sequence gap (a lost sample, or a silent tick of a log),
//! a sequence number that does not rise (a publisher restart) or a missing truth ends the run
//! in progress, which is dropped and counted — nothing is interpolated or held. A sample
//! flagged `STALE` or `DRIVE_FAULT`, or with an infinite input, is kept as it came, with its
//! flags in the [`FLAGS_FILE`] array (one channel per motor; an infinite input gains `STALE`
//! on its motor's channel, an infinite command or IMU value on every one): the trainer masks it
//! (the runtime answers it `INVALID_INPUT` and leaves its state alone; training holds the
//! network's state across it and scores nothing there). A NaN input in an unflagged sample
//! is a signal the source does not have (a log without a motor-current column), which the
//! trainer refuses by run and sample only if a model reads that signal.

use serde::Serialize;

use crate::dataset::{
    Array3, ArrayInfo, Channel, ChannelSpec, DATASET_FORMAT, DATASET_VERSION, DatasetManifest,
    FLAGS_CHANNELS, FLAGS_FILE, INPUT_CHANNELS, INPUTS_FILE, NamedValue, RECORDED, TRUTH_CHANNELS,
    TRUTH_FILE, input_row, truth_row,
};
use crate::messages::{MotorChannel, MotorRole, MotorSample, PlatformTruth, Truth, motor_flags};
use crate::robot::{
    INPUTS_PER_MODULE, ROBOT_MOTOR_CHANNELS, ROBOT_TRUTH_CHANNELS, RobotChannel, RobotManifest,
    robot_flags_channels, robot_input_channels, robot_input_row, robot_truth_row,
};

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
    /// Samples not of the cut's layout, left out (another channel count than the first
    /// sample's, or a robot's channels not drive and steer per module in order); the gap
    /// they leave also counts in `samples_lost`.
    pub samples_refused: u64,
    /// Samples in runs dropped unfinished (a gap, a restart, a missing truth, the end), and
    /// samples without a truth.
    pub samples_in_partial_runs: u64,
    /// Runs complete.
    pub runs: usize,
    /// Samples in complete runs.
    pub samples_written: u64,
}

/// Cuts samples, in sequence order, into runs of `per_run` (see the module docs): a single
/// motor's ([`Self::new`], [`Self::push`]) or a robot's ([`Self::for_robot`],
/// [`Self::push_robot`]).
#[derive(Debug, Clone)]
pub struct RunCutter {
    per_run: usize,
    /// Channels of the inputs, truth and flags arrays (the flags one per motor).
    widths: [usize; 3],
    /// A robot's inputs row, reused.
    row: Vec<f32>,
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
    /// Runs of `per_run` (≥ 1) samples of a single motor.
    pub fn new(per_run: usize) -> Self {
        Self::with_motors(per_run, 1)
    }

    /// Runs of `per_run` (≥ 1) samples of a robot with `modules` swerve modules.
    pub fn for_robot(per_run: usize, modules: usize) -> Self {
        Self::with_motors(per_run, 2 * modules)
    }

    fn with_motors(per_run: usize, motors: usize) -> Self {
        let widths = if motors == 1 {
            [
                INPUT_CHANNELS.len(),
                TRUTH_CHANNELS.len(),
                FLAGS_CHANNELS.len(),
            ]
        } else {
            [
                robot_input_channels(motors / 2).len(),
                ROBOT_TRUTH_CHANNELS.len(),
                motors,
            ]
        };
        Self {
            per_run: per_run.max(1),
            widths,
            row: Vec::new(),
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

    /// Motor channels per sample: 1 for a single motor, two per swerve module for a robot.
    pub fn motors(&self) -> usize {
        self.widths[2]
    }

    /// The counts so far.
    pub fn report(&self) -> &CutReport {
        &self.report
    }

    /// The sample `seq` of a single motor's `channel`, with its truth if one came.
    pub fn push(&mut self, seq: u64, channel: &MotorChannel, truth: Option<&Truth>) {
        let row = input_row(channel);
        let truth = truth.map(truth_row);
        self.push_row(
            seq,
            &row,
            truth.as_ref().map(|t| &t[..]),
            &[channel.flags | stale_if_infinite(&row)],
        );
    }

    /// A robot's sample (its channels in [`crate::messages::robot_channel_index`] order and
    /// its IMU) with the velocity `command` in force at it, and its truth if one came.
    /// `sample.seq` orders it.
    pub fn push_robot(
        &mut self,
        sample: &MotorSample,
        command: [f32; 3],
        truth: Option<&PlatformTruth>,
    ) {
        let channels = sample.valid_channels();
        let in_layout = channels.len() == self.motors()
            && channels.iter().enumerate().all(|(k, c)| {
                c.module as usize == k / 2 && c.role() == Some(MotorRole::ALL[k % 2])
            });
        if !in_layout {
            self.refuse();
            return;
        }
        let mut row = std::mem::take(&mut self.row);
        robot_input_row(channels, command, &sample.imu, &mut row);
        // Each module's values in the row (the drive's, then the steer's with its angle),
        // then the command's and the IMU's, shared by every motor.
        let (modules, shared) = row.split_at(channels.len() / 2 * INPUTS_PER_MODULE);
        let shared_stale = stale_if_infinite(shared);
        let mut flags = [0u32; crate::messages::MAX_MOTOR_CHANNELS];
        for (k, (c, f)) in channels.iter().zip(&mut flags).enumerate() {
            let module = modules[k / 2 * INPUTS_PER_MODULE..][..INPUTS_PER_MODULE]
                .split_at(ROBOT_MOTOR_CHANNELS.len());
            let own = if k % 2 == 0 { module.0 } else { module.1 };
            *f = c.flags | shared_stale | stale_if_infinite(own);
        }
        let truth = truth.map(robot_truth_row);
        self.push_row(
            sample.seq,
            &row,
            truth.as_ref().map(|t| &t[..]),
            &flags[..channels.len()],
        );
        self.row = row;
    }

    /// Leaves out a sample not of this cut's layout (counted; the next sample sees the gap).
    pub fn refuse(&mut self) {
        self.report.samples_refused += 1;
    }

    /// One sample's inputs row, truth row (if one came) and per-motor flags.
    fn push_row(&mut self, seq: u64, inputs: &[f32], truth: Option<&[f32]>, flags: &[u32]) {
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
        let untrusted = flags.iter().any(|f| f & motor_flags::UNTRUSTED != 0);
        self.report.samples_flagged += u64::from(untrusted);
        self.current_inputs.extend_from_slice(inputs);
        self.current_truth.extend_from_slice(truth);
        self.current_flags.extend(flags.iter().map(|&f| f as f32));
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
        let [inputs, truth, flags] = self.widths;
        let array = |width: usize, data: Vec<f32>| Array3 {
            shape: [runs, self.per_run, width],
            data,
        };
        (
            array(inputs, self.inputs),
            array(truth, self.truth),
            array(flags, self.flags),
            self.report,
        )
    }
}

/// `STALE` if one of `values` (a sample's inputs) is infinite, else 0.
fn stale_if_infinite(values: &[f32]) -> u32 {
    if values.iter().any(|v| v.is_infinite()) {
        motor_flags::STALE
    } else {
        0
    }
}

/// The manifest of a single motor's `recording` (inputs, truth and flags): `fidelity` and
/// `sampling` [`RECORDED`], no run parameters, the scenario text and the drive parameters
/// `drive` as provenance (empty when unknown).
pub fn recorded_manifest(recording: Recording, drive: Vec<NamedValue>) -> DatasetManifest {
    let channels = |specs: &[ChannelSpec]| specs.iter().map(|c| c.to_channel()).collect();
    DatasetManifest {
        drive,
        ..manifest_of(
            recording,
            [
                channels(&INPUT_CHANNELS),
                channels(&TRUTH_CHANNELS),
                channels(&FLAGS_CHANNELS),
            ],
        )
    }
}

/// A recording's description: who wrote it, its rate and size, what was recorded.
#[derive(Debug, Clone)]
pub struct Recording {
    /// What wrote it (`pushsense record 0.1.0 (domain …)`).
    pub generator: String,
    /// Samples per second.
    pub sample_rate_hz: f64,
    /// Complete runs.
    pub runs: usize,
    /// Samples per run.
    pub per_run: usize,
    /// The scenario (or robot description) text as provenance, empty when unknown.
    pub scenario_toml: String,
}

/// The manifest of a recorded robot: [`recorded_manifest`]'s, with a robot's channels and
/// flags (one per motor), the drive motors' parameters `drive` and the `robot` section:
/// `modules`, the robot's named `parameters` (provenance, empty when unknown; their drive
/// kinds flag the samples, see [`crate::dataset::drive_kind_flags`]), no runs and the
/// robot's `mass_kg`.
pub fn recorded_robot_manifest(
    recording: Recording,
    modules: usize,
    drive: Vec<NamedValue>,
    parameters: Vec<NamedValue>,
    mass_kg: f64,
) -> DatasetManifest {
    let channels = |c: Vec<RobotChannel>| c.into_iter().map(RobotChannel::to_channel).collect();
    let truth = ROBOT_TRUTH_CHANNELS
        .iter()
        .map(|c| c.to_channel())
        .collect();
    DatasetManifest {
        drive,
        robot: Some(RobotManifest {
            modules,
            parameters,
            runs: Vec::new(),
            mass_kg: Some(mass_kg),
            driven_by: None,
        }),
        ..manifest_of(
            recording,
            [
                channels(robot_input_channels(modules)),
                truth,
                channels(robot_flags_channels(modules)),
            ],
        )
    }
}

/// A recorded manifest with these inputs, truth and flags channels; no drive parameters,
/// no robot section.
fn manifest_of(r: Recording, [inputs, truth, flags]: [Vec<Channel>; 3]) -> DatasetManifest {
    let array = |name: &str, file: &str, channels: Vec<Channel>| ArrayInfo {
        name: name.into(),
        file: file.into(),
        dtype: "<f4".into(),
        shape: vec![r.runs, r.per_run, channels.len()],
        channels,
    };
    DatasetManifest {
        format: DATASET_FORMAT.into(),
        version: DATASET_VERSION,
        sample_rate_hz: r.sample_rate_hz,
        samples_per_run: r.per_run,
        runs: r.runs,
        sampling: RECORDED.into(),
        fidelity: RECORDED.into(),
        step_s: 0.0,
        settle_s: 0.0,
        seed: 0,
        arrays: vec![
            array("inputs", INPUTS_FILE, inputs),
            array("truth", TRUTH_FILE, truth),
            array("flags", FLAGS_FILE, flags),
        ],
        drive: Vec::new(),
        run_parameters: Vec::new(),
        robot: None,
        generator: r.generator,
        scenario_toml: r.scenario_toml,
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

    #[test]
    fn a_recorded_robot_is_a_robot_dataset_with_its_mass_and_per_motor_flags() {
        use crate::dataset::{DatasetError, DatasetWriter, RobotDataset};
        use crate::messages::GroundTruth;

        let mut cut = RunCutter::for_robot(2, 2);
        for seq in 0..4u64 {
            let mut s = MotorSample::two_modules(seq, seq, |module, _| MotorChannel {
                speed_rpm: f32::from(module) + seq as f32,
                ..MotorChannel::default()
            });
            if seq == 2 {
                s.channels[3].flags = motor_flags::DRIVE_FAULT; // module 1's steer
                s.channels[0].dc_current_a = f32::INFINITY; // module 0's drive
            }
            let truth = GroundTruth::with_platform(
                seq,
                seq,
                Truth::force(0.0),
                PlatformTruth {
                    force_y_n: seq as f32,
                    ..PlatformTruth::NONE
                },
            );
            cut.push_robot(&s, [0.1, 0.0, 0.0], Some(&truth.platform));
        }
        // Channels out of module order (the steer first): left out, a gap, never a panic.
        let mut swapped = MotorSample::two_modules(4, 4, |_, _| MotorChannel::default());
        swapped.channels.swap(0, 1);
        cut.push_robot(&swapped, [0.0; 3], None);
        let (inputs, truth, flags, r) = cut.finish();
        assert_eq!(
            (r.runs, r.samples_flagged, r.samples_refused),
            (2, 1, 1),
            "{r:?}"
        );
        let dir = std::env::temp_dir().join(format!("pushsense-rec-robot-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let write = |dir: &std::path::Path, mass_kg: f64| {
            let recording = Recording {
                generator: "test".into(),
                sample_rate_hz: 1000.0,
                runs: r.runs,
                per_run: 2,
                scenario_toml: String::new(),
            };
            let manifest = recorded_robot_manifest(recording, 2, Vec::new(), Vec::new(), mass_kg);
            DatasetWriter::begin(dir)
                .unwrap()
                .finish(&inputs, &truth, Some(&flags), &manifest)
                .unwrap();
        };
        write(&dir, 72.5);
        let ds = RobotDataset::open(&dir).unwrap();
        assert_eq!((ds.mass_kg(0), ds.mass_kg(1)), (72.5, 72.5));
        assert!(ds.robot().runs.is_empty());
        let s = ds.sample(1, 0);
        assert_eq!(s.channel_count, 4);
        let bits: Vec<u32> = s.valid_channels().iter().map(|c| c.flags).collect();
        assert_eq!(bits, [motor_flags::STALE, 0, 0, motor_flags::DRIVE_FAULT]);
        assert_eq!(s.channels[2].speed_rpm, 3.0, "module 1's drive of sample 2");
        assert_eq!(ds.truth.get(1, 1, 1), 3.0, "force_y of sample 3");
        std::fs::remove_dir_all(&dir).unwrap();
        // A recording without its robot's mass is refused by field.
        write(&dir, f64::NAN);
        let err = RobotDataset::open(&dir).unwrap_err();
        assert!(
            matches!(&err, DatasetError::Manifest { reason, .. } if reason.contains("robot.mass_kg")),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
