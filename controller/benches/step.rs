//! ns per controller step next to the robot model's fixed-point LSTM step (the estimate it
//! follows), same run: what the controller adds to each sample's work.
//!
//! `cargo bench -p pushsense-controller --bench step`

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use pushsense_controller::{Controller, Params};
use pushsense_core::{DEFAULT_ROBOT_MODEL, Estimator, Kernel, Model};
use pushsense_shared::{ForceEstimate, Imu, MotorChannel, MotorRole, MotorSample};

/// 2 000 estimates: a 150 N push at 30° for 1 s, then 1 s of nothing, cycled, so the
/// controller passes through engaged, stopping and idle.
fn estimates() -> Vec<ForceEstimate> {
    (0..2000)
        .map(|k| {
            let f = if k < 1000 { 150.0 } else { 0.0 };
            let a = 30f32.to_radians();
            ForceEstimate {
                force_n: f,
                force_x_n: f * a.cos(),
                force_y_n: f * a.sin(),
                torque_z_nm: f32::NAN,
                ..ForceEstimate::default()
            }
        })
        .collect()
}

/// A robot sample: both modules at 0.2 rad, wheels turning, some current, an IMU reading
/// (the embedded robot model reads it; without one it would refuse the sample at once).
fn robot_sample(seq: u64) -> MotorSample {
    let t = seq as f32;
    MotorSample::two_modules(seq, seq * 1_000_000, |_, role| MotorChannel {
        speed_rpm: if role == MotorRole::Drive { 900.0 } else { 1.0 },
        motor_current_a: 3.0 + 0.5 * (0.01 * t).sin(),
        dc_voltage_v: 24.0,
        angle_rad: 0.2,
        ..MotorChannel::default()
    })
    .with_imu(Imu {
        accel_x_m_s2: 0.1 * (0.01 * t).sin(),
        accel_y_m_s2: 0.02,
        yaw_rate_rad_s: 0.05,
        reserved: 0,
    })
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("per-sample");
    let xs = estimates();
    let mut controller = Controller::new(Params::REFERENCE).unwrap();
    let mut k = 0usize;
    group.bench_function("controller-step", |b| {
        b.iter(|| {
            k = (k + 1) % xs.len();
            black_box(controller.step(Some(black_box(&xs[k])), 1e-3))
        })
    });
    let model = Model::from_bytes(DEFAULT_ROBOT_MODEL).unwrap();
    let kernel = Kernel::detect();
    let mut est = Estimator::new(model, kernel).with_robot_mass(80.0);
    let samples: Vec<MotorSample> = (0..64).map(robot_sample).collect();
    let answered = est.push_sample(&samples[0]);
    assert!(
        answered.is_valid(),
        "the bench's sample must be answered: {answered:?}"
    );
    let mut seq = 0usize;
    group.bench_function(format!("robot-lstm-step-{}", kernel.name()), |b| {
        b.iter(|| {
            seq = (seq + 1) % samples.len();
            black_box(est.push_sample(black_box(&samples[seq])))
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
