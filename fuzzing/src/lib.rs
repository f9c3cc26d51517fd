//! pushsense's fuzz harnesses: every parser of an input the system reads, and the runtime's
//! session policy, fed arbitrary bytes. Each harness returns normally for any input (an error
//! is an answer); a panic, an abort or a hang is the bug a fuzzer reports. Beyond "no panic"
//! they check what must hold for every input (an accepted table is usable, an error message
//! names its source, the session's counters add up).
//!
//! Run by libFuzzer through `fuzz/` (`cargo +nightly fuzz run <target>`, see `fuzzing/README.md`)
//! and, in `cargo test`, over the seeds ([`seeds`]) and deterministic mutations of them
//! (`tests/harnesses.rs`).
#![deny(missing_docs)]

use std::path::{Path, PathBuf};

use pushsense_bridge::csv::{ColumnSpec, CsvOptions, CsvSource, TimeBase, TimeUnit};
use pushsense_bridge::decode::{FrameCounters, Protocol};
use pushsense_bridge::frame::{Frame, FrameKind, parse_candump_line};
use pushsense_bridge::robot::{Robot, RobotBus};
use pushsense_bridge::signal::{Negate, Signal, SignalSet};
use pushsense_core::{
    DEFAULT_DOB, DEFAULT_MODEL, DEFAULT_PLATFORM, Dob, Estimator, EstimatorSession, Kernel, Model,
    PlatformObserver, ROBOT_MODEL_WITHOUT_IMU, SampleEstimator, default_robot,
};
use pushsense_shared::{Imu, MAX_MOTOR_CHANNELS, MotorChannel, MotorSample, estimate_flags};

/// One harness: its name (the cargo-fuzz target) and the function.
pub type Harness = (&'static str, fn(&[u8]));

/// Every harness, by target name.
pub const HARNESSES: [Harness; 11] = [
    ("weight_table", weight_table),
    ("observer_table", observer_table),
    ("platform_table", platform_table),
    ("scenario", scenario),
    ("manifest", manifest),
    ("candump_line", candump_line),
    ("csv", csv),
    ("can_frame", can_frame),
    ("controller_params", controller_params),
    ("robot_file", robot_file),
    ("session", session),
];

/// A weight table: decoded, and if the model accepts it, stepped on a few inputs.
pub fn weight_table(data: &[u8]) {
    let _ = pushsense_shared::weight_table::decode(data).map_err(|e| e.to_string());
    if let Ok(model) = Model::from_bytes(data) {
        let mut e = Estimator::new(model, Kernel::detect()).with_robot_mass(80.0);
        for k in 0..8 {
            let s = sample(k, k + 1, &[channel(k as f32)]);
            let _ = e.push_sample(&s);
        }
    }
}

/// The disturbance observer's table: decoded, and if accepted, stepped.
pub fn observer_table(data: &[u8]) {
    let _ = pushsense_shared::observer_table::decode(data).map_err(|e| e.to_string());
    if let Ok(mut dob) = Dob::from_table(data) {
        for k in 0..8 {
            let _ = dob.push(&sample(k, k + 1, &[channel(k as f32)]));
        }
    }
}

/// The platform observer's table: decoded, and if accepted, stepped.
pub fn platform_table(data: &[u8]) {
    let _ = pushsense_shared::platform_table::decode(data).map_err(|e| e.to_string());
    if let Ok(p) = PlatformObserver::from_bytes(data) {
        let mut p = p.with_robot_mass(80.0);
        for k in 0..8 {
            let _ = p.push(&robot_sample(k, k as f32));
        }
    }
}

/// A scenario file (either kind); an error names the file.
pub fn scenario(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let source = Path::new("fuzz.toml");
    match drive_sim::robot::AnyScenario::parse(text, source) {
        Err(e) => assert!(e.to_string().contains("fuzz.toml"), "unnamed: {e}"),
        // A valid motor scenario must also simulate (its first samples).
        Ok(drive_sim::robot::AnyScenario::Motor(s)) => {
            if let Ok(mut sim) = s.simulation(0) {
                for _ in 0..4 {
                    let _ = sim.next_sample();
                }
            }
        }
        Ok(drive_sim::robot::AnyScenario::Robot(_)) => {}
    }
}

/// A dataset manifest (`manifest.json`); an error names the file.
pub fn manifest(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Err(e) = pushsense_shared::dataset::parse_manifest(text, Path::new("fuzz.json")) {
        assert!(e.to_string().contains("fuzz.json"), "unnamed: {e}");
    }
}

/// The ODrive node and the VESC controller id + pole pairs every frame is decoded with.
const PROTOCOLS: [Protocol; 2] = [
    Protocol::ODrive { node: 3 },
    Protocol::Vesc {
        node: 3,
        pole_pairs: 7.0,
    },
];

/// A robot on one bus with both protocols on node 3 (and ODrive axes 0-2): every frame also
/// goes through a robot's bus.
const ROBOT: &str = r#"
[[module]]
drive = { protocol = "odrive", node = 0 }
steer = { protocol = "odrive", node = 3, gear_ratio = 12.0, zero_rev = 0.5 }
[[module]]
drive = { protocol = "odrive", node = 2, negate = ["speed"] }
steer = { protocol = "vesc", node = 3, pole_pairs = 7, gear_ratio = -20.0, kind = "six-step" }
"#;

fn decode_all(frame: &Frame) {
    for p in PROTOCOLS {
        let decoded = p.decode(frame);
        FrameCounters::default().count(frame, &decoded);
    }
    let robot = Robot::parse(ROBOT, Path::new("fuzz-robot.toml")).expect("the harness's robot");
    let mut bus = RobotBus::new(&robot, 25_000_000, 300_000_000, 0);
    bus.receive(frame, 0);
    check_robot_sample(&bus);
}

/// A robot sample holds no infinity (a steer angle is wrapped, a value came finite or is NaN).
fn check_robot_sample(bus: &RobotBus) {
    let mut out = [MotorChannel::default(); MAX_MOTOR_CHANNELS];
    if bus.sample(0, &mut out) {
        for c in &out[..bus.motors()] {
            for v in [
                c.dc_current_a,
                c.dc_voltage_v,
                c.speed_rpm,
                c.motor_current_a,
            ] {
                assert!(!v.is_infinite(), "{c:?}");
            }
            assert!(
                c.angle_rad.is_nan() || c.angle_rad.abs() <= core::f32::consts::PI,
                "{c:?}"
            );
        }
    }
}

/// A robot file (`Robot::parse`): an error names the file; an accepted robot builds a bus of
/// two motors per module that has no sample before a frame.
pub fn robot_file(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match Robot::parse(text, Path::new("fuzz-robot.toml")) {
        Err(e) => assert!(e.to_string().contains("fuzz-robot.toml"), "unnamed: {e}"),
        Ok(robot) => {
            let bus = RobotBus::new(&robot, 25_000_000, 300_000_000, 0);
            assert_eq!(bus.motors(), 2 * robot.modules());
            let mut out = [MotorChannel::default(); MAX_MOTOR_CHANNELS];
            assert!(!bus.sample(0, &mut out), "nothing heard");
        }
    }
}

/// One `candump -l` line, and its frame through both decoders.
pub fn candump_line(data: &[u8]) {
    let Ok(line) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(Some(record)) = parse_candump_line(line) {
        assert!(record.frame.payload().len() <= 8);
        decode_all(&record.frame);
    }
}

/// A CAN frame built from the bytes (id, flags, length, payload) through both decoders.
pub fn can_frame(data: &[u8]) {
    let byte = |i: usize| data.get(i).copied().unwrap_or(0);
    let id = u32::from_le_bytes([byte(0), byte(1), byte(2), byte(3)]);
    let flags = byte(4);
    let kind = match flags & 3 {
        0 => FrameKind::Data,
        1 => FrameKind::Remote,
        2 => FrameKind::Error,
        _ => FrameKind::Fd,
    };
    let mut payload = [0u8; 8];
    for (i, b) in payload.iter_mut().enumerate() {
        *b = byte(6 + i);
    }
    let frame = Frame {
        id,
        extended: flags & 4 != 0,
        kind,
        data: payload,
        // Any length a socket or a log may claim, including more than 8.
        len: byte(5),
    };
    decode_all(&frame);
}

/// Where the CSV harness writes its file (libFuzzer runs one input at a time per process).
fn csv_path() -> PathBuf {
    std::env::temp_dir().join(format!("pushsense-fuzz-{}.csv", std::process::id()))
}

/// A CSV log with the bridge's column mapping (times in ms in column `t`); every row read.
pub fn csv(data: &[u8]) {
    let path = csv_path();
    if std::fs::write(&path, data).is_err() {
        return;
    }
    let spec = |signal, name: &str, required| ColumnSpec {
        signal,
        name: name.into(),
        scale: 1.0,
        required,
    };
    let options = CsvOptions {
        columns: vec![
            spec(Signal::DcCurrent, "i", true),
            spec(Signal::DcVoltage, "v", true),
            spec(Signal::Speed, "rpm", false),
            spec(Signal::Force, "f", false),
        ],
        time: TimeBase::Column {
            name: "t".into(),
            unit: TimeUnit::Ms,
        },
        delimiter: ',',
        negate: Negate(SignalSet::EMPTY),
    };
    match CsvSource::open(&path, options) {
        Ok(mut source) => {
            if let Err(e) = source.check_all() {
                assert!(e.to_string().contains("line"), "no line: {e}");
            }
        }
        Err(e) => assert!(e.to_string().contains(&path.display().to_string())),
    }
    let _ = std::fs::remove_file(&path);
}

/// The compliance controller's parameter file.
pub fn controller_params(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = pushsense_controller::Params::from_toml(text).map_err(|e| e.to_string());
    }
}

/// Bytes → a stream of samples (sequence numbers, timestamps, receive times, channel counts,
/// flags, roles and values including NaN, ±∞ and huge numbers) through the session policy of
/// one shipped estimator, chosen by the first byte (0: LSTM, 1: the robot LSTM without the
/// IMU's inputs, 2: disturbance observer, 3: platform observer, 4: the runtime's robot
/// default, the model for the kinds of drive, with the IMU or without, by each session's
/// first sample, modulo 5), with
/// heartbeats polled in between; samples carry an IMU reading or none; the counters
/// must add up and an estimate not flagged invalid must carry finite numbers.
pub fn session(data: &[u8]) {
    let Some((&which, stream)) = data.split_first() else {
        return;
    };
    const STALE_NS: u64 = 50_000_000;
    let robot = |table| {
        let model = Model::from_bytes(table).expect("the shipped robot models load");
        Estimator::new(model, Kernel::detect()).with_robot_mass(80.0)
    };
    match which % 5 {
        0 => {
            let lstm = Model::from_bytes(DEFAULT_MODEL).expect("the shipped model loads");
            let e = Estimator::new(lstm, Kernel::detect());
            run_session(stream, EstimatorSession::new(e, STALE_NS, 0));
        }
        1 => {
            run_session(
                stream,
                EstimatorSession::new(robot(ROBOT_MODEL_WITHOUT_IMU), STALE_NS, 0),
            );
        }
        4 => {
            let e = default_robot(Kernel::detect(), 80.0).expect("the shipped robot models load");
            run_session(stream, EstimatorSession::new(e, STALE_NS, 0));
        }
        2 => {
            let dob = Dob::from_table(DEFAULT_DOB).expect("the shipped observer loads");
            run_session(stream, EstimatorSession::new(dob, STALE_NS, 0));
        }
        _ => {
            let platform = PlatformObserver::from_bytes(DEFAULT_PLATFORM)
                .expect("the shipped platform table loads")
                .with_robot_mass(80.0);
            run_session(stream, EstimatorSession::new(platform, STALE_NS, 0));
        }
    }
}

/// Reads little-endian values off the fuzzer's bytes (zeros once they run out).
struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        let n = N.min(self.0.len());
        out[..n].copy_from_slice(&self.0[..n]);
        self.0 = &self.0[n..];
        out
    }
    fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    /// A value: a plausible one, or (by the selector byte) the raw bits of any f32.
    fn f32(&mut self) -> f32 {
        match self.u8() % 4 {
            0 => f32::from_le_bytes(self.take()),
            _ => i16::from_le_bytes(self.take()) as f32 / 64.0,
        }
    }
}

fn run_session<E: SampleEstimator>(data: &[u8], mut session: EstimatorSession<E>) {
    let mut bytes = Bytes(data);
    let (mut seq, mut ts, mut now) = (0u64, 0u64, 0u64);
    while !bytes.0.is_empty() {
        let op = bytes.u8();
        // Sequence numbers and timestamps mostly advance by one, sometimes jump anywhere.
        seq = match op & 3 {
            0 => bytes.u64(),
            _ => seq.wrapping_add(1),
        };
        ts = match (op >> 2) & 3 {
            0 => bytes.u64(),
            _ => ts.wrapping_add(1_000_000),
        };
        now = now.wrapping_add(u64::from(bytes.u8()) * 1_000_000);
        let count = usize::from(bytes.u8()) % (MAX_MOTOR_CHANNELS + 2);
        let mut s = MotorSample {
            seq,
            timestamp_ns: ts,
            channel_count: count as u32,
            ..MotorSample::default()
        };
        for c in s.channels.iter_mut().take(count.min(MAX_MOTOR_CHANNELS)) {
            *c = MotorChannel {
                dc_current_a: bytes.f32(),
                dc_voltage_v: bytes.f32(),
                speed_rpm: bytes.f32() * 100.0,
                motor_current_a: bytes.f32(),
                angle_rad: bytes.f32(),
                flags: u32::from(bytes.u8()),
                role: bytes.u8() % 3,
                module: bytes.u8() % 3,
                reserved: [0; 2],
            };
        }
        if op & 0x20 != 0 {
            s.imu = Imu {
                accel_x_m_s2: bytes.f32(),
                accel_y_m_s2: bytes.f32(),
                yaw_rate_rad_s: bytes.f32(),
                reserved: 0,
            };
        }
        let before = session.stats();
        if op & 0x10 != 0
            && let Some(h) = session.poll_stale(now)
        {
            assert!(h.flags & estimate_flags::STALE != 0);
        }
        match session.on_sample(&s, now) {
            Some(e) => {
                assert_eq!(e.sample_seq, seq);
                if e.flags & estimate_flags::INVALID_INPUT == 0 {
                    for v in [e.force_n, e.force_x_n, e.force_y_n] {
                        assert!(v.is_finite() || v.is_nan(), "{e:?}");
                    }
                    assert!(!e.force_n.is_nan(), "a valid estimate has a force: {e:?}");
                }
            }
            None => assert_eq!(session.stats().replayed, before.replayed + 1),
        }
        let st = session.stats();
        assert_eq!(st.received, st.answered + st.replayed, "{st:?}");
        assert!(st.invalid <= st.answered && st.out_of_range <= st.answered);
    }
}

fn channel(x: f32) -> MotorChannel {
    MotorChannel {
        dc_current_a: 0.5 + 0.1 * x,
        dc_voltage_v: 12.0,
        speed_rpm: 1000.0,
        motor_current_a: 1.0,
        ..MotorChannel::default()
    }
}

fn sample(seq: u64, ts: u64, channels: &[MotorChannel]) -> MotorSample {
    MotorSample::robot(seq, ts, channels)
}

fn robot_sample(seq: u64, x: f32) -> MotorSample {
    MotorSample::two_modules(seq, seq + 1, |_, _| channel(x))
}

/// Seed inputs of harness `name`, from the repository's own files (tables, scenarios,
/// parameter files, candump fixtures) and a few written here; `root` is the repository.
pub fn seeds(name: &str, root: &Path) -> Vec<Vec<u8>> {
    let files: &[&str] = match name {
        "weight_table" => &[
            "models/default.pstable",
            "models/robot/model.pstable",
            "models/robot-imu/model.pstable",
            "models/robot-foc-steer-imu/model.pstable",
            "models/wide/model.pstable",
        ],
        "observer_table" => &["models/dob/default.psdob"],
        "platform_table" => &["models/platform/default.psplat"],
        "scenario" => &[
            "drive-sim/scenarios/case1.toml",
            "drive-sim/scenarios/case5.toml",
            "drive-sim/scenarios/robot-lean.toml",
            "drive-sim/scenarios/robot-mixed.toml",
            "tools/scenarios/demo.toml",
            "tools/scenarios/closed-loop-shove.toml",
        ],
        "controller_params" => &["controller/config/default.toml"],
        "robot_file" => &["bridge/config/robot.toml"],
        _ => &[],
    };
    let mut out: Vec<Vec<u8>> = files
        .iter()
        .map(|f| {
            let path = root.join(f);
            std::fs::read(&path).unwrap_or_else(|e| panic!("seed {}: {e}", path.display()))
        })
        .collect();
    let fixtures = [
        "bridge/tests/fixtures/odrive.log",
        "bridge/tests/fixtures/vesc.log",
    ];
    match name {
        "robot_file" => out.push(ROBOT.as_bytes().to_vec()),
        "candump_line" | "can_frame" => {
            for f in fixtures {
                let text = std::fs::read_to_string(root.join(f)).expect("candump fixture");
                out.extend(text.lines().take(40).map(|l| l.as_bytes().to_vec()));
            }
        }
        "manifest" => out.extend(manifest_seeds()),
        "csv" => out.push(CSV_SEED.as_bytes().to_vec()),
        "session" => out.extend(session_seeds()),
        _ => {}
    }
    out
}

/// The manifests drive-sim writes for a one-run motor dataset (case 5) and a one-run robot
/// dataset (`robot-lean.toml`), generated into a temporary directory.
fn manifest_seeds() -> Vec<Vec<u8>> {
    use std::sync::atomic::AtomicBool;
    let dir = std::env::temp_dir().join(format!("pushsense-fuzz-seeds-{}", std::process::id()));
    let cancel = AtomicBool::new(false);
    let motor = drive_sim::Scenario::case(5).expect("case 5");
    let motor_dir = dir.join("motor");
    let options = drive_sim::dataset::GenerateOptions {
        scenario: &motor,
        runs: 1,
        jobs: 1,
        out: &motor_dir,
    };
    drive_sim::dataset::generate(&options, &cancel, &|| {}).expect("a motor dataset");
    let robot_path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../drive-sim/scenarios/robot-lean.toml");
    let robot = drive_sim::robot::RobotScenario::load(&robot_path).expect("robot-lean.toml");
    let robot_dir = dir.join("robot");
    drive_sim::dataset::generate_robot(&robot, 1, 1, &robot_dir, &cancel, &|| {})
        .expect("a robot dataset");
    let out = [motor_dir, robot_dir]
        .iter()
        .map(|d| std::fs::read(d.join("manifest.json")).expect("manifest.json"))
        .collect();
    let _ = std::fs::remove_dir_all(&dir);
    out
}

/// A small CSV log: header, rows, a blank line, a comment, a quoted field.
const CSV_SEED: &str = "t,i,v,rpm,f\n0,0.5,12,1000,0\n1,0.6,12,1001,1.5\n\n# note\n2,\"0.7\",12.1,1002,3\n3,0.8,12.0,1003,4.5\n";

/// Session inputs: a steady stream, one with a restart, one with NaN channels, each for every
/// estimator.
fn session_seeds() -> Vec<Vec<u8>> {
    let steady: Vec<u8> = (0..64u8)
        .flat_map(|k| {
            let mut rec = vec![0x05, 1, 4];
            for _ in 0..4 {
                for v in [k, 100, 3, 20, 0] {
                    rec.extend([1, v, 0]);
                }
                rec.extend([0, 0, 0]);
            }
            rec
        })
        .collect();
    let mut restart = steady.clone();
    restart.extend([0x00, 0, 0, 0, 0, 0, 0, 0, 0, 1, 1]);
    let mut nan = steady.clone();
    nan.extend([0x05, 1, 1, 0, 0, 0, 0xc0, 0x7f]);
    // The steady stream with an IMU reading in every sample (op bit 0x20).
    let with_imu: Vec<u8> = steady
        .chunks(3 + 4 * 18)
        .flat_map(|rec| {
            let mut rec = rec.to_vec();
            rec[0] |= 0x20;
            rec.extend([1, 8, 0, 1, 0, 0, 1, 2, 0]);
            rec
        })
        .collect();
    // Each stream through each of the five estimators.
    [steady, restart, nan, with_imu]
        .iter()
        .flat_map(|stream| (0..5u8).map(move |which| [&[which][..], stream].concat()))
        .collect()
}
