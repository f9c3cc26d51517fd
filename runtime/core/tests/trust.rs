//! What an estimate says about its own trust: `OUT_OF_RANGE` outside the table's trained input
//! range or kinds of drive (and for a hold after it), the robot's configured mass, and a robot
//! model's push vector in the published message.

use pushsense_core::float::FloatModel;
use pushsense_core::quantise::quantise;
use pushsense_core::{Estimator, Kernel, Model, ModelError, OutputLayout, Session};
use pushsense_shared::estimate_flags::{self as f, OUT_OF_RANGE_HOLD_SAMPLES};
use pushsense_shared::weight_table::{InputSignal, Mode, ModuleFeature, OutputKind, Provenance};
use pushsense_shared::{DriveKinds, MotorChannel, MotorRole, MotorSample, motor_flags};

const PROVENANCE: Provenance<'static> = Provenance {
    dataset_id: "trust-test",
    trainer_version: "test",
    seed: 3,
};

/// A random model over `inputs` accepting `[-10, 10]` on every input.
fn table(inputs: &[InputSignal], outputs: usize) -> Vec<u8> {
    let mut m = FloatModel::pytorch_init(inputs, 1, 8, outputs, Mode::Streaming, 11);
    m.input_min = vec![-10.0; inputs.len()];
    m.input_max = vec![10.0; inputs.len()];
    m.output_std = vec![50.0; outputs];
    quantise(&m, PROVENANCE).unwrap()
}

#[test]
fn out_of_range_inputs_are_estimated_but_flagged_with_a_hold() {
    let bytes = table(&InputSignal::DEFAULT_INPUTS, 1);
    let model = Model::from_bytes(&bytes).unwrap();
    assert_eq!(model.input_range(1), Some((-10.0, 10.0)));
    let mut e = Estimator::new(model, Kernel::detect());
    let inside = e.push(&[1.0, 9.5]);
    assert_eq!(inside.flags & f::OUT_OF_RANGE, 0);
    // A 40 V DC link on a model trained to 10 V: a number, but flagged.
    let outside = e.push(&[1.0, 40.0]);
    assert!(outside.is_valid() && outside.force_n().is_finite());
    assert_ne!(outside.flags & f::OUT_OF_RANGE, 0);
    // The state remembers it: the hold keeps the flag on in-range samples, then drops it.
    for k in 0..OUT_OF_RANGE_HOLD_SAMPLES {
        let e = e.push(&[1.0, 9.5]);
        assert_ne!(e.flags & f::OUT_OF_RANGE, 0, "hold sample {k}");
    }
    assert_eq!(e.push(&[1.0, 9.5]).flags & f::OUT_OF_RANGE, 0);
    // NaN is invalid input (no number, state untouched), not out of range.
    let bad = e.push(&[f32::NAN, 9.5]);
    assert_eq!(bad.flags, f::INVALID_INPUT);
    // A reset (publisher restart) ends a hold.
    e.push(&[-11.0, 0.0]);
    e.reset();
    assert_eq!(e.push(&[1.0, 9.5]).flags & f::OUT_OF_RANGE, 0);
}

#[test]
fn a_drive_of_a_kind_the_model_was_not_trained_on_is_out_of_range() {
    let mut m =
        FloatModel::pytorch_init(&InputSignal::DEFAULT_INPUTS, 1, 8, 1, Mode::Streaming, 11);
    m.drives = DriveKinds {
        drive: DriveKinds::SIX_STEP,
        steer: 0,
    };
    let bytes = quantise(&m, PROVENANCE).unwrap();
    let model = Model::from_bytes(&bytes).unwrap();
    assert_eq!(model.trained_drives(), m.drives);
    let channel = |flags: u32| MotorChannel {
        dc_current_a: 1.0,
        dc_voltage_v: 9.0,
        flags,
        ..MotorChannel::default()
    };
    let sample = |flags: u32| MotorSample::single(0, 0, channel(flags));
    let (mut a, mut b) = (
        Estimator::new(model, Kernel::detect()),
        Estimator::new(model, Kernel::detect()),
    );
    let six_step = a.push_sample(&sample(motor_flags::SIMULATED));
    assert_eq!(six_step.flags & f::OUT_OF_RANGE, 0);
    // The same values from a field-oriented drive: the same number, flagged, with the hold.
    let foc = b.push_sample(&sample(
        motor_flags::SIMULATED | motor_flags::FIELD_ORIENTED,
    ));
    assert_eq!(foc.raw, six_step.raw);
    assert_ne!(foc.flags & f::OUT_OF_RANGE, 0);
    assert_ne!(b.push_sample(&sample(0)).flags & f::OUT_OF_RANGE, 0, "held");
    // A raw input vector carries no kind of drive: not checked; an explicit kind is.
    let mut raw = Estimator::new(model, Kernel::detect());
    assert_eq!(raw.push(&[1.0, 9.0]).flags & f::OUT_OF_RANGE, 0);
    let foc_kind = DriveKinds::of_sample(&sample(motor_flags::FIELD_ORIENTED));
    assert_ne!(
        raw.push_from(&[1.0, 9.0], foc_kind).flags & f::OUT_OF_RANGE,
        0
    );
    // A steer motor's kind is not checked by a model trained on no steer motor.
    let steer = MotorChannel {
        role: MotorRole::Steer as u8,
        flags: motor_flags::FIELD_ORIENTED,
        ..channel(0)
    };
    let mut c = Estimator::new(model, Kernel::detect());
    let with_steer = MotorSample::robot(0, 0, &[channel(0), steer]);
    assert_eq!(c.push_sample(&with_steer).flags & f::OUT_OF_RANGE, 0);
}

/// The speed-change input: the drive's speed minus the last answered sample's, 0 after a
/// reset (a publisher restart), carried over a window's start; an invalid sample leaves it.
#[test]
fn the_speed_change_input_is_taken_from_the_last_answered_sample() {
    let inputs = [InputSignal::Speed, InputSignal::SpeedChange];
    for mode in [Mode::Streaming, Mode::Window { len: 2 }] {
        let m = FloatModel::pytorch_init(&inputs, 1, 8, 1, mode, 5);
        let bytes = quantise(&m, PROVENANCE).unwrap();
        let model = Model::from_bytes(&bytes).unwrap();
        let (mut by_sample, mut by_vector) = (
            Estimator::new(model, Kernel::detect()),
            Estimator::new(model, Kernel::detect()),
        );
        let speed = |rpm: f32| {
            MotorSample::single(
                0,
                0,
                MotorChannel {
                    speed_rpm: rpm,
                    ..MotorChannel::default()
                },
            )
        };
        let steps: [(f32, f32); 6] = [
            (100.0, 0.0),
            (103.0, 3.0),
            (f32::NAN, f32::NAN), // stale: invalid, the previous speed kept
            (110.0, 7.0),         // a window's start (len 2): still from 103 rpm
            (108.5, -1.5),
            (120.0, 11.5),
        ];
        for (k, (rpm, change)) in steps.into_iter().enumerate() {
            let a = by_sample.push_sample(&speed(rpm));
            let b = by_vector.push(&[rpm, change]);
            assert_eq!(a.raw, b.raw, "{mode:?} sample {k}");
            assert_eq!(a.is_valid(), rpm.is_finite());
        }
        by_sample.reset();
        by_vector.reset();
        let a = by_sample.push_sample(&speed(50.0));
        assert_eq!(a.raw, by_vector.push(&[50.0, 0.0]).raw, "after a reset");
    }
}

#[test]
fn drive_kinds_accept_only_the_kinds_trained_for_each_role() {
    let k = |drive: u8, steer: u8| DriveKinds { drive, steer };
    let (six, foc) = (DriveKinds::SIX_STEP, DriveKinds::FIELD_ORIENTED);
    assert!(k(six, six).accepts(k(six, six)));
    assert!(!k(six, six).accepts(k(foc, six)));
    assert!(!k(foc, six).accepts(k(six, six)));
    assert!(k(six | foc, six).accepts(k(foc, six)));
    assert!(!k(six | foc, six).accepts(k(foc | six, foc)));
    assert!(
        k(six, 0).accepts(k(six, foc)),
        "an untrained role is not checked"
    );
    assert!(
        DriveKinds::NONE.accepts(k(foc, foc)),
        "nothing trained: nothing checked"
    );
    assert!(
        k(foc, six).accepts(DriveKinds::NONE),
        "nothing seen: nothing to refuse"
    );
    assert_eq!(k(six, 0).union(k(foc, six)), k(six | foc, six));
    assert_eq!(DriveKinds::names(six | foc), "six-step+field-oriented");
}

#[test]
fn the_session_counts_out_of_range_samples() {
    let bytes = table(&InputSignal::DEFAULT_INPUTS, 1);
    let model = Model::from_bytes(&bytes).unwrap();
    let mut s = Session::new(Estimator::new(model, Kernel::detect()), u64::MAX, 0);
    let channel = |v: f32| MotorChannel {
        dc_current_a: 1.0,
        dc_voltage_v: v,
        ..MotorChannel::default()
    };
    let first = s
        .on_sample(&MotorSample::single(0, 1, channel(50.0)), 1)
        .unwrap();
    assert_ne!(first.flags & f::UNTRUSTED, 0, "out of range is untrusted");
    s.on_sample(&MotorSample::single(1, 2, channel(5.0)), 2)
        .unwrap();
    assert_eq!(
        s.stats().out_of_range,
        2,
        "the sample and the first of its hold"
    );
}

fn robot_sample(seq: u64, steer_angle: f32) -> MotorSample {
    MotorSample::two_modules(seq, seq + 1, |_, _| MotorChannel {
        dc_current_a: 0.5,
        dc_voltage_v: 9.0,
        speed_rpm: 100.0,
        motor_current_a: 2.0,
        angle_rad: steer_angle,
        ..MotorChannel::default()
    })
}

/// A random robot model (push vector out) reading module 0's drive current, module 1's steer
/// current and the robot's mass, trained on `[-10, 10]` A and 40–150 kg.
fn robot_table() -> Vec<u8> {
    let inputs = [
        InputSignal::Module {
            module: 0,
            feature: ModuleFeature::DriveCurrentX,
        },
        InputSignal::Module {
            module: 1,
            feature: ModuleFeature::SteerCurrentY,
        },
        InputSignal::RobotMass,
    ];
    let mut m = FloatModel::pytorch_init(&inputs, 1, 8, 2, Mode::Streaming, 5);
    m.input_min = vec![-10.0, -10.0, 40.0];
    m.input_max = vec![10.0, 10.0, 150.0];
    m.output_std = vec![50.0; 2];
    quantise(&m, PROVENANCE).unwrap()
}

#[test]
fn a_robot_model_needs_its_mass_and_publishes_a_vector() {
    let bytes = robot_table();
    let model = Model::from_bytes(&bytes).unwrap();
    assert_eq!(
        model.output_layout(),
        OutputLayout::Vector {
            x: 0,
            y: 1,
            torque: None
        }
    );
    let unset = Estimator::new(model, Kernel::detect());
    assert!(unset.needs_robot_mass());
    let mut s = Session::new(unset, u64::MAX, 0);
    let e = s.on_sample(&robot_sample(0, 0.3), 1).unwrap();
    assert_eq!(e.flags, f::INVALID_INPUT, "no mass configured: no number");
    assert!(e.force_x_n.is_nan() && e.force_n.is_nan());

    let mut s = Session::new(
        Estimator::new(model, Kernel::detect()).with_robot_mass(95.0),
        u64::MAX,
        0,
    );
    let e = s.on_sample(&robot_sample(0, 0.3), 1).unwrap();
    assert_eq!(e.flags, 0);
    assert!(e.force_x_n.is_finite() && e.force_y_n.is_finite());
    assert!((e.force_n - e.force_x_n.hypot(e.force_y_n)).abs() < 1e-3);
    assert!((e.direction_rad - e.force_y_n.atan2(e.force_x_n)).abs() < 5e-3);
    assert!(e.torque_z_nm.is_nan(), "the model has no torque output");
    // A single-motor sample lacks the modules: invalid, not a made-up number.
    let single = MotorSample::single(1, 2, *robot_sample(0, 0.0).drive());
    assert_eq!(s.on_sample(&single, 2).unwrap().flags, f::INVALID_INPUT);
    // A mass outside the trained 40–150 kg is out of range.
    let mut heavy = Estimator::new(model, Kernel::detect()).with_robot_mass(400.0);
    assert_ne!(
        heavy.push_sample(&robot_sample(0, 0.3)).flags & f::OUT_OF_RANGE,
        0
    );
}

#[test]
fn tables_with_unusable_outputs_or_ranges_are_refused_by_name() {
    let inputs = InputSignal::DEFAULT_INPUTS;
    let quantised = |kinds: Vec<OutputKind>, min: f32| {
        let n = kinds.len();
        let mut m = FloatModel::pytorch_init(&inputs, 1, 4, n, Mode::Streaming, 2);
        m.output_kinds = kinds;
        m.input_min = vec![min; 2];
        m.input_max = vec![1.0; 2];
        quantise(&m, PROVENANCE)
    };
    let refused = |r: Result<Vec<u8>, _>| match r {
        Err(pushsense_core::quantise::QuantiseError::Model(e)) => e,
        other => panic!("expected a refused table, got {other:?}"),
    };
    assert_eq!(
        refused(quantised(vec![OutputKind::ForceX, OutputKind::ForceX], 0.0)),
        ModelError::BadOutputKinds
    );
    assert_eq!(
        refused(quantised(vec![OutputKind::Force, OutputKind::ForceY], 0.0)),
        ModelError::BadOutputKinds
    );
    let e = refused(quantised(vec![OutputKind::Force], 2.0));
    assert_eq!(
        e,
        ModelError::BadInputRange {
            index: 0,
            min: 2.0,
            max: 1.0
        }
    );
    assert_eq!(
        e.to_string(),
        "weight table input 0 accepts 2..=1, expected min ≤ max"
    );
    assert!(
        quantised(
            vec![OutputKind::ForceY, OutputKind::ForceX, OutputKind::TorqueZ],
            0.0
        )
        .is_ok()
    );
}

/// A drive that reports a fault (ODrive's `Axis_Error`, a bridge's `DRIVE_FAULT`) has
/// currents that are not the motor's: every estimator answers `INVALID_INPUT` with no number
/// and keeps its state, as for NaN.
#[test]
fn a_drive_fault_is_invalid_input_and_leaves_the_state_alone() {
    let faulted = |mut s: MotorSample, channel: usize| {
        s.channels[channel].flags |= pushsense_shared::motor_flags::DRIVE_FAULT;
        s
    };
    // The single-motor LSTM: the faulted sample changes nothing that follows.
    let bytes = table(&InputSignal::DEFAULT_INPUTS, 1);
    let model = Model::from_bytes(&bytes).unwrap();
    let (mut clean, mut dirty) = (
        Estimator::new(model, Kernel::Portable),
        Estimator::new(model, Kernel::Portable),
    );
    for k in 0..50 {
        let s = MotorSample::single(
            k,
            k + 1,
            MotorChannel {
                dc_current_a: (k as f32 * 0.3).sin() * 5.0,
                dc_voltage_v: 6.0,
                ..MotorChannel::default()
            },
        );
        if k % 7 == 3 {
            let e = dirty.push_sample(&faulted(s, 0));
            assert_eq!(e.flags, f::INVALID_INPUT, "sample {k}");
            assert!(e.force_n().is_nan());
        }
        assert_eq!(clean.push_sample(&s), dirty.push_sample(&s), "sample {k}");
    }
    // A robot model: a fault on any motor invalidates the sample — one the model reads
    // (module 0's drive), a steer motor and a drive motor it does not read.
    let bytes = robot_table();
    let model = Model::from_bytes(&bytes).unwrap();
    let mut s = Session::new(
        Estimator::new(model, Kernel::detect()).with_robot_mass(95.0),
        u64::MAX,
        0,
    );
    assert_eq!(s.on_sample(&robot_sample(0, 0.3), 1).unwrap().flags, 0);
    for (seq, channel) in [(1, 0), (2, 1), (3, 2)] {
        let e = s
            .on_sample(&faulted(robot_sample(seq, 0.3), channel), seq + 1)
            .unwrap();
        assert_eq!(e.flags, f::INVALID_INPUT, "channel {channel}");
        assert!(e.force_x_n.is_nan() && e.force_n.is_nan());
    }
    assert_eq!(s.stats().invalid, 3);
    assert_eq!(s.on_sample(&robot_sample(4, 0.3), 5).unwrap().flags, 0);
}

/// The IMU's inputs come from the sample's `imu`; a sample without an IMU is invalid input
/// for a model that reads it (not a zero acceleration).
#[test]
fn imu_inputs_are_read_from_the_sample_and_refused_without_an_imu() {
    let inputs = [
        InputSignal::ImuAccelX,
        InputSignal::ImuAccelY,
        InputSignal::ImuYawRate,
    ];
    let bytes = table(&inputs, 2);
    let model = Model::from_bytes(&bytes).unwrap();
    let (mut by_sample, mut by_vector) = (
        Estimator::new(model, Kernel::detect()),
        Estimator::new(model, Kernel::detect()),
    );
    let imu = pushsense_shared::Imu {
        accel_x_m_s2: 0.75,
        accel_y_m_s2: -1.5,
        yaw_rate_rad_s: 0.25,
        reserved: 0,
    };
    let with = MotorSample::single(0, 0, MotorChannel::default()).with_imu(imu);
    let a = by_sample.push_sample(&with);
    assert!(a.is_valid());
    assert_eq!(a.raw, by_vector.push(&[0.75, -1.5, 0.25]).raw);
    let without = by_sample.push_sample(&MotorSample::single(1, 0, MotorChannel::default()));
    assert_ne!(without.flags & f::INVALID_INPUT, 0);
}

/// The runtime's robot default: each publisher session is answered by the IMU model when its
/// first sample carries an IMU reading and by the model without one otherwise, bit for bit
/// as each alone; the choice holds until a restart, which chooses afresh.
#[test]
fn the_embedded_robot_models_answer_by_whether_the_samples_carry_an_imu() {
    use pushsense_core::{
        DEFAULT_ROBOT_MODEL, EstimatorSession, Fallback, ROBOT_MODEL_WITHOUT_IMU,
    };
    let lstm = |table| {
        Estimator::new(Model::from_bytes(table).unwrap(), Kernel::detect()).with_robot_mass(80.0)
    };
    let imu_id = Model::from_bytes(DEFAULT_ROBOT_MODEL).unwrap().checksum();
    let without_id = Model::from_bytes(ROBOT_MODEL_WITHOUT_IMU)
        .unwrap()
        .checksum();
    assert_ne!(imu_id, without_id);
    let reading = pushsense_shared::Imu {
        accel_x_m_s2: 0.2,
        accel_y_m_s2: -0.1,
        yaw_rate_rad_s: 0.05,
        reserved: 0,
    };
    // Sample k of a publisher that started at time `t0`.
    let sample = |k: u64, t0: u64, imu: bool| {
        let mut s = robot_sample(k, 0.1 * k as f32);
        s.timestamp_ns = t0 + k;
        if imu { s.with_imu(reading) } else { s }
    };
    let same = |a: &pushsense_shared::ForceEstimate, b: &pushsense_shared::ForceEstimate| {
        assert_eq!(a.flags, b.flags);
        assert_eq!(a.model_id, b.model_id);
        assert_eq!(a.force_x_n.to_bits(), b.force_x_n.to_bits());
        assert_eq!(a.force_y_n.to_bits(), b.force_y_n.to_bits());
    };

    let mut both = EstimatorSession::new(
        Fallback::by_imu(lstm(DEFAULT_ROBOT_MODEL), lstm(ROBOT_MODEL_WITHOUT_IMU)),
        1_000,
        0,
    );
    assert_eq!(
        both.model_id(),
        imu_id,
        "the IMU model's id before any sample"
    );
    // A publisher with an IMU: the IMU model, as alone.
    let mut alone = Session::new(lstm(DEFAULT_ROBOT_MODEL), 1_000, 0);
    for k in 0..20 {
        let s = sample(k, 100, true);
        let e = both.on_sample(&s, s.timestamp_ns).unwrap();
        assert_eq!(e.flags & f::INVALID_INPUT, 0, "sample {k}");
        same(&e, &alone.on_sample(&s, s.timestamp_ns).unwrap());
    }
    // Its IMU stops reading: the choice holds, so the IMU model refuses the sample.
    let s = sample(20, 100, false);
    let e = both.on_sample(&s, s.timestamp_ns).unwrap();
    assert_ne!(e.flags & f::INVALID_INPUT, 0);
    assert_eq!(e.model_id, imu_id);

    // The publisher restarts without an IMU: the model without one, from a fresh state.
    let mut alone = Session::new(lstm(ROBOT_MODEL_WITHOUT_IMU), 1_000, 0);
    for k in 0..20 {
        let s = sample(k, 10_000, false);
        let e = both.on_sample(&s, s.timestamp_ns).unwrap();
        let a = alone.on_sample(&s, s.timestamp_ns).unwrap();
        if k == 0 {
            assert_eq!(e.flags, a.flags | f::PUBLISHER_RESTART);
            assert_eq!(e.force_x_n.to_bits(), a.force_x_n.to_bits());
        } else {
            same(&e, &a);
        }
        assert_eq!(e.flags & f::INVALID_INPUT, 0, "sample {k}");
        assert_eq!(e.model_id, without_id);
    }
    // Heartbeats carry the answering table's id.
    let heartbeat = both.poll_stale(20_000).unwrap();
    assert_ne!(heartbeat.flags & f::STALE, 0);
    assert_eq!(heartbeat.model_id, without_id);
}

/// The runtime's robot default chooses by the kinds of drive too: a publisher session of
/// six-step drives is answered by the six-step robot's models, one of field-oriented drive
/// motors (six-step steering) by the FOC robot's, one of field-oriented drive and steer motors
/// by the FOC-steered robot's (a model trained on those kinds), with the IMU or without, bit
/// for bit as that model alone; a restart on other drives chooses afresh.
#[test]
fn the_embedded_robot_models_answer_by_the_kinds_of_drive_of_the_samples() {
    use pushsense_core::{EstimatorSession, ROBOT_MODELS, SampleEstimator, default_robot};
    use pushsense_shared::motor_flags::FIELD_ORIENTED;
    use pushsense_shared::{DriveKinds, Imu, MotorRole};
    let kernel = Kernel::detect();
    let lstm =
        |table| Estimator::new(Model::from_bytes(table).unwrap(), kernel).with_robot_mass(80.0);
    let id = |name: &str| {
        let (_, table) = ROBOT_MODELS.iter().find(|(n, _)| *n == name).unwrap();
        (Model::from_bytes(table).unwrap().checksum(), *table)
    };
    let reading = Imu {
        accel_x_m_s2: 0.2,
        accel_y_m_s2: -0.1,
        yaw_rate_rad_s: 0.05,
        reserved: 0,
    };
    // Sample k of a publisher that started at `t0`, its drive (and steer) motors FOC if told.
    let sample = |k: u64, t0: u64, foc_drive: bool, foc_steer: bool, imu: bool| {
        let mut s = MotorSample::two_modules(k, t0 + k, |_, role| MotorChannel {
            dc_current_a: 0.5,
            dc_voltage_v: if foc_drive { 36.0 } else { 9.0 },
            speed_rpm: 100.0,
            motor_current_a: 2.0,
            angle_rad: 0.1,
            flags: match role {
                MotorRole::Drive if foc_drive => FIELD_ORIENTED,
                MotorRole::Steer if foc_steer => FIELD_ORIENTED,
                _ => 0,
            },
            ..MotorChannel::default()
        });
        s.timestamp_ns = t0 + k;
        if imu { s.with_imu(reading) } else { s }
    };
    let mut default = EstimatorSession::new(default_robot(kernel, 80.0).unwrap(), 1_000, 0);
    let publishers = [
        ((false, false, true), "robot-imu"),
        ((false, false, false), "robot"),
        ((true, false, true), "robot-foc-imu"),
        ((true, false, false), "robot-foc"),
        ((true, true, true), "robot-foc-steer-imu"),
    ];
    for (life, ((foc_drive, foc_steer, imu), name)) in publishers.into_iter().enumerate() {
        let (model_id, table) = id(name);
        let trained = lstm(table);
        let mut alone = Session::new(trained.clone(), 1_000, 0);
        let t0 = 1_000_000 * (life as u64 + 1);
        for k in 0..20 {
            let s = sample(k, t0, foc_drive, foc_steer, imu);
            let e = default.on_sample(&s, s.timestamp_ns).unwrap();
            let a = alone.on_sample(&s, s.timestamp_ns).unwrap();
            assert_eq!(e.model_id, model_id, "{name}, sample {k}");
            assert!(
                trained.accepts_drives(DriveKinds::of_sample(&s)),
                "{name} was trained on these kinds of drive"
            );
            assert_eq!(e.flags & f::INVALID_INPUT, 0, "{name}, sample {k}");
            let restart = if k == 0 && life > 0 {
                f::PUBLISHER_RESTART
            } else {
                0
            };
            assert_eq!(e.flags, a.flags | restart, "{name}, sample {k}");
            assert_eq!(e.force_x_n.to_bits(), a.force_x_n.to_bits(), "{name}");
            assert_eq!(e.force_y_n.to_bits(), a.force_y_n.to_bits(), "{name}");
        }
    }
}
