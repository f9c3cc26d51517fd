//! `pushsense record`: a live drive's or robot's samples and truth (drive-sim, or a bridge
//! with a load cell) written as a dataset in the simulator's format (`inputs.npy`,
//! `truth.npy`, `flags.npy`, `manifest.json`), so the trainer and the observers'
//! identification can learn from it.
//!
//! Samples are paired with their truth by sequence number and cut into runs of a fixed length
//! by [`RunCutter`] (consecutive samples: a gap, a restart or a missing truth drops the run in
//! progress, counted; a `STALE`/`DRIVE_FAULT` sample or an infinite value is kept, flagged in
//! `flags.npy`, for the trainer to mask; NaN, a signal the drive does not report, is kept).
//! The first sample says what is recorded: one motor channel a single motor's dataset, two
//! per swerve module a robot's (`--robot-mass-kg` required: the trainer and the evaluation
//! run the robot's estimators with it). A robot's command inputs are the velocity command in
//! force at each sample by drive-sim's rule ([`CommandHold`]: the newest command on
//! `pushsense/<drive>/cmd_vel`, by its timestamp, held 200 ms, then ramped to a stop), NaN
//! until a command has come (a robot driven by its own scripted or unlogged commands). A
//! later sample of another channel count is refused (counted) and leaves a gap.
//! Recording stops on SIGINT/SIGTERM, after `duration`, or when no sample came for `idle`
//! once some had; the complete runs are then written ([`DatasetWriter`]: a temporary
//! directory taken at the start and renamed, never half-written, never overwriting).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use drive_sim::robot::AnyScenario;
use drive_sim::robot::command::CommandHold;
use pushsense_shared::dataset::{DatasetWriter, NamedValue};
use pushsense_shared::ipc::{self, StreamSubscriber};
use pushsense_shared::recording::{
    CutReport, Recording, RunCutter, recorded_manifest, recorded_robot_manifest, samples_per_run,
};
use pushsense_shared::{
    DriveId, GroundTruth, MAX_MOTOR_CHANNELS, MotorSample, Stream, VelocityCommand,
};
use serde::Serialize;

/// How often the recorder drains its subscribers.
const DRAIN_PERIOD: Duration = Duration::from_millis(10);

/// What to record.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// iceoryx2 domain.
    pub domain: String,
    /// The drive (or robot) whose streams are recorded.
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
    /// Provenance: the drive-sim scenario (or drive or robot description) of what was
    /// recorded; its text goes into the manifest's `scenario_toml`, its `[drive]` into
    /// `drive` and a robot scenario's robot parameters into `robot.parameters`.
    pub scenario: Option<PathBuf>,
    /// The recorded robot's mass, kg (required for a robot, refused for a single motor).
    pub robot_mass_kg: Option<f64>,
}

/// What a recording did.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RecordReport {
    /// The runs and what was dropped.
    #[serde(flatten)]
    pub cut: CutReport,
    /// Swerve modules of the recorded robot (0: a single motor, or nothing recorded).
    pub modules: usize,
    /// Velocity commands taken into a robot's command inputs.
    pub commands: u64,
    /// `true` if SIGINT/SIGTERM ended the recording.
    pub stopped_by_signal: bool,
    /// The dataset directory (none when no run was complete: nothing is written).
    pub out: Option<PathBuf>,
}

/// Samples and truths (and a robot's commands) until they are in, fed to the cutter in
/// sequence order.
#[derive(Debug)]
struct Pairing {
    per_run: usize,
    robot_mass_kg: Option<f64>,
    /// Whether `--scenario` describes a robot (`None` without one).
    describes_robot: Option<bool>,
    /// Made by the first sample: a single motor's or a robot's of its module count.
    cutter: Option<RunCutter>,
    pending: BTreeMap<u64, MotorSample>,
    truths: BTreeMap<u64, GroundTruth>,
    /// Commands not yet in force, by timestamp.
    commands: BTreeMap<u64, VelocityCommand>,
    hold: CommandHold,
    commands_taken: u64,
    last_received: Option<u64>,
}

impl Pairing {
    fn new(per_run: usize, robot_mass_kg: Option<f64>, describes_robot: Option<bool>) -> Self {
        Self {
            per_run,
            robot_mass_kg,
            describes_robot,
            cutter: None,
            pending: BTreeMap::new(),
            truths: BTreeMap::new(),
            commands: BTreeMap::new(),
            hold: CommandHold::default(),
            commands_taken: 0,
            last_received: None,
        }
    }

    fn sample(&mut self, s: MotorSample) -> Result<()> {
        let n = s.channel_count;
        if self.cutter.is_none() && self.describes_robot.is_some_and(|robot| robot != (n > 1)) {
            bail!(
                "sample {} has {n} motor channels, but --scenario describes {}",
                s.seq,
                if n > 1 { "a single motor" } else { "a robot" }
            );
        }
        match &mut self.cutter {
            Some(cutter) if cutter.motors() != n as usize => {
                // Not this recording's kind: left out like a lost sample (the run in
                // progress ends at the gap), counted in the report, the recording goes on.
                cutter.refuse();
                return Ok(());
            }
            Some(_) => {}
            None if n == 1 => {
                if self.robot_mass_kg.is_some() {
                    bail!(
                        "sample {} is a single motor's (1 channel): --robot-mass-kg is for a robot",
                        s.seq
                    );
                }
                self.cutter = Some(RunCutter::new(self.per_run));
            }
            None if n >= 2 && n.is_multiple_of(2) && n as usize <= MAX_MOTOR_CHANNELS => {
                if self.robot_mass_kg.is_none() {
                    bail!(
                        "sample {} is a robot's ({n} motor channels): give its mass with \
                         --robot-mass-kg",
                        s.seq
                    );
                }
                self.cutter = Some(RunCutter::for_robot(self.per_run, n as usize / 2));
            }
            None => bail!(
                "sample {} has {n} motor channels: neither a single motor (1) nor a robot (two \
                 per swerve module, at most {MAX_MOTOR_CHANNELS})",
                s.seq
            ),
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
        let Some(cutter) = &mut self.cutter else {
            return;
        };
        while let Some((&seq, _)) = self.pending.first_key_value() {
            let truth = self.truths.remove(&seq);
            if truth.is_none() && !flush && self.pending.len() <= lag {
                break;
            }
            let Some((_, s)) = self.pending.pop_first() else {
                break;
            };
            if cutter.motors() == 1 {
                cutter.push(seq, &s.channels[0], truth.map(|t| t.truth()).as_ref());
                continue;
            }
            // The commands made up to this sample, then the one in force at it.
            while let Some(entry) = self.commands.first_entry() {
                if *entry.key() > s.timestamp_ns {
                    break;
                }
                self.hold.receive(&entry.remove(), s.timestamp_ns);
                self.commands_taken += 1;
            }
            let command = if self.commands_taken > 0 {
                let c = self.hold.at(s.timestamp_ns);
                [c.vel_x_m_s, c.vel_y_m_s, c.yaw_rate_rad_s].map(|v| v as f32)
            } else {
                [f32::NAN; 3]
            };
            cutter.push_robot(&s, command, truth.map(|t| t.platform).as_ref());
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
    if let Some(kg) = options.robot_mass_kg
        && !(kg.is_finite() && kg > 0.0)
    {
        bail!("--robot-mass-kg must be a positive number of kg, not {kg}");
    }
    let provenance = options
        .scenario
        .as_deref()
        .map(Provenance::of)
        .transpose()?;
    let describes_robot = provenance.as_ref().map(|p| p.robot.is_some());
    // Taken at once (an existing --out is refused before anything is recorded), removed if
    // no run completes.
    let writer = DatasetWriter::begin(&options.out)?;
    let node = ipc::node(&options.domain, "pushsense-record")?;
    let samples = StreamSubscriber::<MotorSample>::create(&node, &options.drive, Stream::Samples)?;
    let truths = StreamSubscriber::<GroundTruth>::create(&node, &options.drive, Stream::Truth)?;
    let commands =
        StreamSubscriber::<VelocityCommand>::create(&node, &options.drive, Stream::CmdVel)?;
    let mut pairing = Pairing::new(per_run, options.robot_mass_kg, describes_robot);
    let start = Instant::now();
    let mut last_sample = None::<Instant>;
    let mut stopped_by_signal = false;
    loop {
        // A 10 ms tick drains what came meanwhile (10 samples at 1 kHz; each subscriber
        // buffers 256): a wake-up per sample cost a robot's recording 2.6 % of a core.
        if node.wait(DRAIN_PERIOD).is_err() {
            stopped_by_signal = true;
            break;
        }
        let mut got = false;
        while let Some(c) = commands.receive()? {
            pairing.commands.insert(c.timestamp_ns, c);
        }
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
    while let Some(c) = commands.receive()? {
        pairing.commands.insert(c.timestamp_ns, c);
    }
    while let Some(t) = truths.receive()? {
        pairing.truths.insert(t.seq, t);
    }
    pairing.advance(0, true);
    let commands = pairing.commands_taken;
    let Some(cutter) = pairing.cutter else {
        return Ok(RecordReport {
            stopped_by_signal,
            ..RecordReport::default()
        });
    };
    let modules = match cutter.motors() {
        1 => 0,
        motors => motors / 2,
    };
    let (inputs, truth, flags, cut) = cutter.finish();
    let mut report = RecordReport {
        cut,
        modules,
        commands,
        stopped_by_signal,
        out: None,
    };
    if report.cut.runs > 0 {
        let (text, drive, parameters) = provenance.map_or_else(Default::default, |p| {
            (p.text, p.drive, p.robot.unwrap_or_default())
        });
        let recording = Recording {
            generator: format!(
                "pushsense record {} (domain {}, drive {})",
                env!("CARGO_PKG_VERSION"),
                options.domain,
                options.drive
            ),
            sample_rate_hz: options.sample_rate_hz,
            runs: report.cut.runs,
            per_run,
            scenario_toml: text,
        };
        let manifest = match options.robot_mass_kg {
            Some(mass_kg) if modules > 0 => {
                recorded_robot_manifest(recording, modules, drive, parameters, mass_kg)
            }
            _ => recorded_manifest(recording, drive),
        };
        writer
            .finish(&inputs, &truth, Some(&flags), &manifest)
            .with_context(|| format!("writing {}", options.out.display()))?;
        report.out = Some(options.out.clone());
    }
    Ok(report)
}

/// What `--scenario` says of the recorded drive or robot (all empty without one).
struct Provenance {
    /// The file's text.
    text: String,
    /// The (drive motors') drive parameters.
    drive: Vec<NamedValue>,
    /// A robot scenario's robot parameters; `None` for a single motor's.
    robot: Option<Vec<NamedValue>>,
}

impl Provenance {
    fn of(path: &Path) -> Result<Self> {
        Ok(match AnyScenario::load(path)? {
            AnyScenario::Motor(s) => Self {
                drive: NamedValue::list(s.file.drive.named_values()),
                text: s.text,
                robot: None,
            },
            AnyScenario::Robot(s) => Self {
                drive: NamedValue::list(s.robot.drive.named_values()),
                robot: Some(NamedValue::list(s.robot.named_values())),
                text: s.text,
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pushsense_shared::robot::robot_input_channels;
    use pushsense_shared::{MotorChannel, MotorRole, PlatformTruth, Truth, motor_flags};

    fn pairing() -> Pairing {
        Pairing::new(2, None, None)
    }

    fn sample(seq: u64) -> MotorSample {
        MotorSample::single(seq, seq, MotorChannel::default())
    }

    /// A two-module robot's sample `seq` at `seq` ms, drive 0's speed `seq`.
    fn robot_sample(seq: u64) -> MotorSample {
        MotorSample::two_modules(seq, seq * 1_000_000, |module, role| MotorChannel {
            speed_rpm: if (module, role) == (0, MotorRole::Drive) {
                seq as f32
            } else {
                0.0
            },
            ..MotorChannel::default()
        })
    }

    fn robot_truth(seq: u64, force_x_n: f32) -> GroundTruth {
        let platform = PlatformTruth {
            force_x_n,
            ..PlatformTruth::NONE
        };
        GroundTruth::with_platform(seq, seq * 1_000_000, Truth::force(force_x_n), platform)
    }

    fn cutter(p: Pairing) -> RunCutter {
        p.cutter.expect("a sample came")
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
        let report = |p: &Pairing| p.cutter.as_ref().unwrap().report().clone();
        assert_eq!(report(&p).runs, 1);
        p.sample(sample(2)).unwrap();
        p.advance(8, false);
        assert_eq!(report(&p).samples_received, 2, "2 waits for its truth");
        // The publisher restarts: 2 is settled without a truth, then 0, 1 pair again.
        p.sample(sample(0)).unwrap();
        p.sample(sample(1)).unwrap();
        for k in 0..2 {
            p.truths
                .insert(k, GroundTruth::new(k, k, Truth::force(2.0)));
        }
        p.advance(0, true);
        let (_, truth, _, r) = cutter(p).finish();
        assert_eq!((r.runs, r.publisher_restarts), (2, 1), "{r:?}");
        assert_eq!(r.samples_in_partial_runs, 1, "{r:?}");
        assert_eq!(truth.data[truth.data.len() - 4], 2.0);
    }

    #[test]
    fn a_robot_records_with_its_mass_and_the_command_in_force_at_each_sample() {
        let mut p = Pairing::new(2, Some(80.0), None);
        // A command made at 1.5 ms: in force from sample 2 on, NaN before any command.
        let command = VelocityCommand {
            timestamp_ns: 1_500_000,
            vel_x_m_s: 0.5,
            ..VelocityCommand::default()
        };
        p.commands.insert(command.timestamp_ns, command);
        let mut stale = robot_sample(3);
        stale.channels[1].flags = motor_flags::STALE;
        for s in [robot_sample(0), robot_sample(1), robot_sample(2), stale] {
            p.truths
                .insert(s.seq, robot_truth(s.seq, 10.0 * s.seq as f32));
            p.sample(s).unwrap();
        }
        p.advance(0, true);
        assert_eq!(p.commands_taken, 1);
        let (inputs, truth, flags, r) = cutter(p).finish();
        assert_eq!((r.runs, r.samples_flagged), (2, 1), "{r:?}");
        let width = robot_input_channels(2).len();
        assert_eq!(inputs.shape, [2, 2, width]);
        assert_eq!(
            truth.shape[2],
            pushsense_shared::robot::ROBOT_TRUTH_CHANNELS.len()
        );
        assert_eq!(flags.shape, [2, 2, 4], "one flags channel per motor");
        let cmd_x = |run: usize, k: usize| inputs.get(run, k, 18);
        assert!(
            cmd_x(0, 0).is_nan() && cmd_x(0, 1).is_nan(),
            "no command yet"
        );
        assert_eq!((cmd_x(1, 0), cmd_x(1, 1)), (0.5, 0.5));
        assert_eq!(inputs.get(1, 1, 2), 3.0, "drive 0's speed of sample 3");
        assert_eq!(truth.get(1, 1, 0), 30.0);
        assert_eq!(flags.row(1, 1), [0.0, motor_flags::STALE as f32, 0.0, 0.0]);
    }

    #[test]
    fn what_the_first_sample_says_must_agree_with_the_options() {
        let refused = |mut p: Pairing, s: MotorSample| p.sample(s).unwrap_err().to_string();
        let err = refused(pairing(), robot_sample(5));
        assert!(
            err.contains("sample 5 is a robot's (4 motor channels)"),
            "{err}"
        );
        assert!(err.contains("--robot-mass-kg"), "{err}");
        let err = refused(Pairing::new(2, Some(80.0), None), sample(6));
        assert!(err.contains("sample 6 is a single motor's"), "{err}");
        let err = refused(Pairing::new(2, Some(80.0), Some(false)), robot_sample(7));
        assert!(err.contains("--scenario describes a single motor"), "{err}");
        let mut odd = sample(8);
        odd.channel_count = 3;
        let err = refused(pairing(), odd);
        assert!(err.contains("sample 8 has 3 motor channels"), "{err}");
    }

    #[test]
    fn a_later_sample_of_another_kind_is_refused_as_a_gap_and_the_recording_goes_on() {
        let mut p = pairing();
        for seq in 0..6 {
            p.truths
                .insert(seq, GroundTruth::new(seq, seq, Truth::force(0.0)));
        }
        for seq in [0, 1] {
            p.sample(sample(seq)).unwrap();
        }
        p.sample(robot_sample(2)).unwrap();
        for seq in [3, 4, 5] {
            p.sample(sample(seq)).unwrap();
        }
        p.advance(0, true);
        let (_, _, _, r) = cutter(p).finish();
        // 0 1 | 3 4 complete, 5 dropped unfinished; 2 missing from the cut.
        assert_eq!(r.samples_refused, 1, "{r:?}");
        assert_eq!(
            (r.runs, r.samples_lost, r.samples_in_partial_runs),
            (2, 1, 1),
            "{r:?}"
        );
    }
}
