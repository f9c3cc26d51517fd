//! From pushsense's iceoryx2 messages to ROS 2 messages and back: which estimates are
//! published, how they are stamped and decimated, how a ROS `Twist` becomes a
//! [`VelocityCommand`], a ROS `Imu` an [`ImuReading`] and a force sensor's `WrenchStamped` a
//! [`ForceReading`].

use pushsense_shared::{
    ForceEstimate, ForceReading, Imu, ImuReading, VelocityCommand, estimate_flags,
};

use crate::msgs::{self, Header, Time, Twist, Vector3, Wrench, WrenchStamped};

/// Maps CLOCK_MONOTONIC (every pushsense timestamp) to ROS time (the system clock, as ROS
/// nodes stamp without simulated time). Anchored once, at start-up: stamps then advance
/// exactly as the samples' monotonic timestamps do — never backwards, even when the system
/// clock is stepped later (they stay off by that step until the node restarts).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RosClock {
    offset_ns: i128,
}

impl RosClock {
    /// Anchors the mapping at this instant.
    pub fn anchor() -> Self {
        let realtime_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i128);
        Self::with_offset(realtime_ns - i128::from(pushsense_shared::clock::monotonic_ns()))
    }

    /// A mapping with a given offset (ROS ns = monotonic ns + offset).
    pub const fn with_offset(offset_ns: i128) -> Self {
        Self { offset_ns }
    }

    /// The ROS time of monotonic instant `monotonic_ns`.
    pub fn stamp(&self, monotonic_ns: u64) -> Option<Time> {
        Time::from_unix_ns(i128::from(monotonic_ns) + self.offset_ns)
    }
}

/// Keeps at most one message per period: the first whose timestamp falls in a period slot
/// (`timestamp / period`) later than the last kept one's. Slots, not "a period since the last
/// one", so the kept messages stay evenly spaced whatever the jitter of the timestamps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decimator {
    period_ns: u64,
    last_slot: Option<u64>,
}

impl Decimator {
    /// Keeps `rate_hz` messages per second; `None` keeps every one.
    pub fn new(rate_hz: Option<u32>) -> Self {
        Self {
            period_ns: rate_hz.map_or(0, |r| 1_000_000_000 / u64::from(r.max(1))),
            last_slot: None,
        }
    }

    /// Whether the message stamped `timestamp_ns` is kept. A timestamp in an earlier slot
    /// than the last kept one (a restarted publisher's clock is the same monotonic clock,
    /// so this is a replay) is not.
    pub fn keep(&mut self, timestamp_ns: u64) -> bool {
        if self.period_ns == 0 {
            return true;
        }
        let slot = timestamp_ns / self.period_ns;
        if self.last_slot.is_some_and(|last| slot <= last) {
            return false;
        }
        self.last_slot = Some(slot);
        true
    }
}

/// Whether an estimate is published on ROS: it has a finite force and none of the
/// [`estimate_flags::UNTRUSTED`] flags (invalid input, stale, out of range, warming up). A
/// `WrenchStamped` cannot say "do not act on this", so untrusted estimates are counted in
/// the diagnostics instead of published.
pub fn publishable(e: &ForceEstimate) -> bool {
    e.flags & estimate_flags::UNTRUSTED == 0 && e.force_n.is_finite()
}

/// The estimate as a wrench in `frame_id`: the push vector (fx, fy) of a robot model, or a
/// single-motor model's signed force along x; the yaw torque about z where the model has
/// it (else 0); stamped with the answered sample's time. `None` when the stamp is outside
/// ROS time's range.
pub fn wrench(e: &ForceEstimate, frame_id: &str, clock: &RosClock) -> Option<WrenchStamped> {
    let finite_or_zero = |v: f32| if v.is_finite() { f64::from(v) } else { 0.0 };
    let (fx, fy) = if e.force_x_n.is_finite() && e.force_y_n.is_finite() {
        (f64::from(e.force_x_n), f64::from(e.force_y_n))
    } else {
        (f64::from(e.force_n), 0.0)
    };
    Some(WrenchStamped {
        header: Header {
            stamp: clock.stamp(e.sample_timestamp_ns)?,
            frame_id: frame_id.to_owned(),
        },
        wrench: Wrench {
            force: Vector3 {
                x: fx,
                y: fy,
                z: 0.0,
            },
            torque: Vector3 {
                x: 0.0,
                y: 0.0,
                z: finite_or_zero(e.torque_z_nm),
            },
        },
    })
}

/// A velocity command as a ROS `Twist` (x, y along the robot frame, yaw rate about z).
pub fn twist(c: &VelocityCommand) -> Twist {
    Twist {
        linear: Vector3 {
            x: f64::from(c.vel_x_m_s),
            y: f64::from(c.vel_y_m_s),
            z: 0.0,
        },
        angular: Vector3 {
            x: 0.0,
            y: 0.0,
            z: f64::from(c.yaw_rate_rad_s),
        },
    }
}

/// Whether a command stops the robot (every component exactly zero).
pub fn is_stop(c: &VelocityCommand) -> bool {
    c.vel_x_m_s == 0.0 && c.vel_y_m_s == 0.0 && c.yaw_rate_rad_s == 0.0
}

/// Why a ROS message (a `Twist`, an `Imu`) was not handed on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FieldError {
    /// A component is NaN or infinite.
    NotFinite(&'static str),
    /// A component the base cannot follow (z velocity, roll or pitch rate) is not zero.
    Unsupported(&'static str, f64),
    /// A component exceeds what an f32 command holds.
    OutOfRange(&'static str, f64),
}

impl core::fmt::Display for FieldError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FieldError::NotFinite(field) => write!(f, "{field} is not a finite number"),
            FieldError::Unsupported(field, v) => {
                write!(
                    f,
                    "{field} = {v}: a planar base takes only linear x, y and angular z"
                )
            }
            FieldError::OutOfRange(field, v) => write!(f, "{field} = {v} is out of range"),
        }
    }
}

impl core::error::Error for FieldError {}

/// Largest velocity component accepted from ROS (m/s or rad/s): far above any base, far
/// below where f32 loses meaning; anything larger is a corrupt message.
pub const MAX_ABS_TWIST: f64 = 1.0e3;

/// Largest IMU component accepted from ROS (m/s² or rad/s): 100 g, far beyond any robot.
pub const MAX_ABS_IMU: f64 = 1.0e3;

/// Largest force sensor component accepted from ROS (N or N·m): far beyond any push.
pub const MAX_ABS_WRENCH: f64 = 1.0e4;

/// Each `(name, value)` finite and within `max`.
fn finite_within(fields: &[(&'static str, f64)], max: f64) -> Result<(), FieldError> {
    for &(name, v) in fields {
        if !v.is_finite() {
            return Err(FieldError::NotFinite(name));
        }
        if v.abs() > max {
            return Err(FieldError::OutOfRange(name, v));
        }
    }
    Ok(())
}

/// A ROS `Twist` as a [`VelocityCommand`] numbered `seq` at `timestamp_ns`. A planar base
/// takes linear x, y and angular z; every other component must be zero.
pub fn command(t: &Twist, seq: u64, timestamp_ns: u64) -> Result<VelocityCommand, FieldError> {
    let fields = [
        ("linear.x", t.linear.x),
        ("linear.y", t.linear.y),
        ("linear.z", t.linear.z),
        ("angular.x", t.angular.x),
        ("angular.y", t.angular.y),
        ("angular.z", t.angular.z),
    ];
    finite_within(&fields, MAX_ABS_TWIST)?;
    for (name, v) in [fields[2], fields[3], fields[4]] {
        if v != 0.0 {
            return Err(FieldError::Unsupported(name, v));
        }
    }
    Ok(VelocityCommand {
        seq,
        timestamp_ns,
        vel_x_m_s: t.linear.x as f32,
        vel_y_m_s: t.linear.y as f32,
        yaw_rate_rad_s: t.angular.z as f32,
        reserved: 0,
    })
}

/// A force sensor's ROS `WrenchStamped` as a [`ForceReading`] numbered `seq` at
/// `timestamp_ns`: force x, y and torque z, in the message's frame (the push on the robot:
/// the sensor's sign and axes must be the robot's). The other components are not used.
pub fn force_reading(
    m: &WrenchStamped,
    seq: u64,
    timestamp_ns: u64,
) -> Result<ForceReading, FieldError> {
    let (f, t) = (m.wrench.force, m.wrench.torque);
    finite_within(
        &[
            ("wrench.force.x", f.x),
            ("wrench.force.y", f.y),
            ("wrench.torque.z", t.z),
        ],
        MAX_ABS_WRENCH,
    )?;
    Ok(ForceReading {
        seq,
        timestamp_ns,
        force_x_n: f.x as f32,
        force_y_n: f.y as f32,
        torque_z_nm: t.z as f32,
        reserved: 0,
    })
}

/// A ROS `Imu` as an [`ImuReading`] numbered `seq` at `timestamp_ns`: the horizontal
/// accelerations (x, y: on a level robot the specific force is the acceleration; a tilt adds
/// g·sin(tilt)) and the yaw rate (angular z), in the message's frame. The orientation and the
/// covariances are not used.
pub fn imu_reading(m: &msgs::Imu, seq: u64, timestamp_ns: u64) -> Result<ImuReading, FieldError> {
    let (a, w) = (m.linear_acceleration, m.angular_velocity);
    finite_within(
        &[
            ("linear_acceleration.x", a.x),
            ("linear_acceleration.y", a.y),
            ("angular_velocity.z", w.z),
        ],
        MAX_ABS_IMU,
    )?;
    Ok(ImuReading {
        seq,
        timestamp_ns,
        imu: Imu {
            accel_x_m_s2: a.x as f32,
            accel_y_m_s2: a.y as f32,
            yaw_rate_rad_s: w.z as f32,
            reserved: 0,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn estimate(fx: f32, fy: f32, flags: u32) -> ForceEstimate {
        ForceEstimate {
            sample_seq: 7,
            sample_timestamp_ns: 2_000_000_123,
            estimate_timestamp_ns: 2_000_010_000,
            force_n: fx.hypot(fy),
            force_x_n: fx,
            force_y_n: fy,
            direction_rad: fy.atan2(fx),
            torque_z_nm: f32::NAN,
            flags,
            model_id: 0xabcd,
            reserved: 0,
        }
    }

    #[test]
    fn a_robot_estimate_becomes_its_vector_stamped_with_the_sample_time() {
        let clock = RosClock::with_offset(1_700_000_000_000_000_000);
        let w = wrench(&estimate(30.0, -40.0, 0), "base_link", &clock).unwrap();
        assert_eq!(w.header.frame_id, "base_link");
        assert_eq!(
            w.header.stamp,
            Time {
                sec: 1_700_000_002,
                nanosec: 123
            }
        );
        assert_eq!((w.wrench.force.x, w.wrench.force.y), (30.0, -40.0));
        assert_eq!(w.wrench.torque.z, 0.0, "no torque estimated: 0, not NaN");
    }

    #[test]
    fn a_single_motor_estimate_is_its_force_along_x() {
        let mut e = estimate(f32::NAN, f32::NAN, 0);
        e.force_n = -55.5;
        let w = wrench(&e, "wheel", &RosClock::with_offset(0)).unwrap();
        assert_eq!((w.wrench.force.x, w.wrench.force.y), (-55.5, 0.0));
    }

    #[test]
    fn untrusted_or_numberless_estimates_are_not_published() {
        assert!(publishable(&estimate(1.0, 2.0, 0)));
        assert!(publishable(&estimate(
            1.0,
            2.0,
            estimate_flags::SEQUENCE_GAP
        )));
        for flag in [
            estimate_flags::INVALID_INPUT,
            estimate_flags::STALE,
            estimate_flags::OUT_OF_RANGE,
            estimate_flags::WARMING_UP,
        ] {
            assert!(!publishable(&estimate(1.0, 2.0, flag)), "flag {flag:#x}");
        }
        let mut e = estimate(1.0, 2.0, 0);
        e.force_n = f32::NAN;
        assert!(!publishable(&e));
    }

    #[test]
    fn the_decimator_keeps_one_message_per_slot_whatever_the_jitter() {
        let mut d = Decimator::new(Some(100));
        // 1 kHz with ±200 µs jitter: exactly one of every ten, the first of each 10 ms slot.
        let kept: Vec<u64> = (0..100u64)
            .map(|i| i * 1_000_000 + if i % 2 == 0 { 200_000 } else { 800_000 })
            .filter(|&t| d.keep(t))
            .collect();
        assert_eq!(kept.len(), 10);
        assert!(kept.windows(2).all(|w| w[1] - w[0] == 10_000_000));
        assert!(!d.keep(5_000_000), "an older slot is a replay");
        let mut all = Decimator::new(None);
        assert!((0..5).all(|_| all.keep(1)));
    }

    #[test]
    fn a_twist_becomes_a_command_and_back() {
        let t = Twist {
            linear: Vector3 {
                x: 0.5,
                y: -0.25,
                z: 0.0,
            },
            angular: Vector3 {
                x: 0.0,
                y: 0.0,
                z: 0.125,
            },
        };
        let c = command(&t, 3, 99).unwrap();
        assert_eq!((c.seq, c.timestamp_ns), (3, 99));
        assert_eq!(twist(&c), t);
        assert!(!is_stop(&c));
        assert!(is_stop(&command(&Twist::default(), 4, 100).unwrap()));
    }

    #[test]
    fn a_twist_the_base_cannot_follow_is_refused_naming_the_field() {
        let mut t = Twist::default();
        t.angular.x = 0.1;
        assert_eq!(
            command(&t, 0, 0).unwrap_err(),
            FieldError::Unsupported("angular.x", 0.1)
        );
        let mut t = Twist::default();
        t.linear.y = f64::NAN;
        let e = command(&t, 0, 0).unwrap_err();
        assert_eq!(e, FieldError::NotFinite("linear.y"));
        assert_eq!(e.to_string(), "linear.y is not a finite number");
        let mut t = Twist::default();
        t.linear.x = 1e9;
        assert_eq!(
            command(&t, 0, 0).unwrap_err(),
            FieldError::OutOfRange("linear.x", 1e9)
        );
    }

    #[test]
    fn a_ros_imu_becomes_a_reading_of_its_planar_components_or_is_refused_by_field() {
        let mut m = msgs::Imu {
            linear_acceleration: Vector3 {
                x: 0.75,
                y: -0.5,
                z: 9.81,
            },
            angular_velocity: Vector3 {
                x: 3.0,
                y: 0.0,
                z: 0.25,
            },
            ..msgs::Imu::default()
        };
        let r = imu_reading(&m, 7, 42).unwrap();
        assert_eq!((r.seq, r.timestamp_ns), (7, 42));
        assert_eq!(
            (r.imu.accel_x_m_s2, r.imu.accel_y_m_s2, r.imu.yaw_rate_rad_s),
            (0.75, -0.5, 0.25),
            "gravity (z) and roll rate (x) are not the planar reading"
        );
        m.linear_acceleration.y = f64::NAN;
        assert_eq!(
            imu_reading(&m, 0, 0),
            Err(FieldError::NotFinite("linear_acceleration.y"))
        );
        m.linear_acceleration.y = 0.0;
        m.angular_velocity.z = 1e6;
        assert_eq!(
            imu_reading(&m, 0, 0).unwrap_err().to_string(),
            "angular_velocity.z = 1000000 is out of range"
        );
    }

    #[test]
    fn a_force_sensors_wrench_becomes_a_reading_or_is_refused_by_field() {
        let mut m = WrenchStamped::default();
        m.wrench.force = Vector3 {
            x: -60.0,
            y: 80.0,
            z: 5.0,
        };
        m.wrench.torque.z = 1.5;
        let r = force_reading(&m, 3, 9).unwrap();
        assert_eq!(
            (
                r.seq,
                r.timestamp_ns,
                r.force_x_n,
                r.force_y_n,
                r.torque_z_nm
            ),
            (3, 9, -60.0, 80.0, 1.5)
        );
        m.wrench.torque.z = f64::INFINITY;
        assert_eq!(
            force_reading(&m, 0, 0),
            Err(FieldError::NotFinite("wrench.torque.z"))
        );
        m.wrench.torque.z = 0.0;
        m.wrench.force.x = 2e4;
        assert_eq!(
            force_reading(&m, 0, 0).unwrap_err().to_string(),
            "wrench.force.x = 20000 is out of range"
        );
    }
}
