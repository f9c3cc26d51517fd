//! The ROS 2 messages pushsense speaks, as serde structs in the field order of their `.msg`
//! definitions (ros2-client serialises them as CDR, the wire format every RMW uses), and
//! their type names.

use ros2_client::{Message, MessageTypeName};
use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Time {
    /// Seconds since the Unix epoch.
    pub sec: i32,
    /// Nanoseconds within the second (0–999 999 999).
    pub nanosec: u32,
}

impl Time {
    /// The time `ns` nanoseconds after the Unix epoch (ROS time); `None` before the epoch or
    /// after 2038 (`sec` is an `int32` in ROS 2).
    pub fn from_unix_ns(ns: i128) -> Option<Self> {
        let sec = i32::try_from(ns.div_euclid(1_000_000_000)).ok()?;
        (ns >= 0).then_some(Time {
            sec,
            nanosec: ns.rem_euclid(1_000_000_000) as u32,
        })
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Header {
    /// When the data was measured.
    pub stamp: Time,
    /// The frame the data is expressed in.
    pub frame_id: String,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Quaternion {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
    /// w component.
    pub w: f64,
}

/// `sensor_msgs/msg/Imu` (covariances row-major; element 0 of one −1 means "no estimate").
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Imu {
    /// Stamp and the frame the IMU's axes are in.
    pub header: Header,
    /// Orientation.
    pub orientation: Quaternion,
    /// Its covariance.
    pub orientation_covariance: [f64; 9],
    /// Angular velocity, rad/s.
    pub angular_velocity: Vector3,
    /// Its covariance.
    pub angular_velocity_covariance: [f64; 9],
    /// Linear acceleration (specific force: gravity included), m/s².
    pub linear_acceleration: Vector3,
    /// Its covariance.
    pub linear_acceleration_covariance: [f64; 9],
}

/// `geometry_msgs/msg/Wrench`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Wrench {
    /// Force, N.
    pub force: Vector3,
    /// Torque, N·m.
    pub torque: Vector3,
}

/// `geometry_msgs/msg/WrenchStamped`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct WrenchStamped {
    /// Stamp and frame.
    pub header: Header,
    /// The wrench.
    pub wrench: Wrench,
}

/// `geometry_msgs/msg/Twist`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Twist {
    /// Linear velocity, m/s.
    pub linear: Vector3,
    /// Angular velocity, rad/s.
    pub angular: Vector3,
}

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct KeyValue {
    /// What the value is.
    pub key: String,
    /// The value, as text.
    pub value: String,
}

/// `diagnostic_msgs/msg/DiagnosticStatus` (`level` is a `byte`: OK 0, WARN 1, ERROR 2,
/// STALE 3).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// [`Level`] as its byte.
    pub level: u8,
    /// The component's name.
    pub name: String,
    /// A one-line summary.
    pub message: String,
    /// The hardware the component runs on (the robot id).
    pub hardware_id: String,
    /// Details.
    pub values: Vec<KeyValue>,
}

/// `diagnostic_msgs/msg/DiagnosticArray`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArray {
    /// Stamp (no frame).
    pub header: Header,
    /// One status per component.
    pub status: Vec<DiagnosticStatus>,
}

impl Message for WrenchStamped {}
impl Message for Twist {}
impl Message for DiagnosticArray {}
impl Message for Imu {}

/// A message coming from ROS, and the frame its data are in when it names one.
pub trait Framed {
    /// `header.frame_id`, or `None` for a message without a header.
    fn frame_id(&self) -> Option<&str>;
}

impl Framed for WrenchStamped {
    fn frame_id(&self) -> Option<&str> {
        Some(&self.header.frame_id)
    }
}

impl Framed for Imu {
    fn frame_id(&self) -> Option<&str> {
        Some(&self.header.frame_id)
    }
}

impl Framed for Twist {
    fn frame_id(&self) -> Option<&str> {
        None
    }
}

/// `diagnostic_msgs/msg/DiagnosticStatus` levels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    /// Working as intended.
    Ok = 0,
    /// Working, but something needs attention.
    Warn = 1,
    /// Not working.
    Error = 2,
}

/// The ROS type names of the messages above.
pub fn wrench_stamped_type() -> MessageTypeName {
    MessageTypeName::new("geometry_msgs", "WrenchStamped")
}

/// `geometry_msgs/msg/Twist`.
pub fn twist_type() -> MessageTypeName {
    MessageTypeName::new("geometry_msgs", "Twist")
}

/// `sensor_msgs/msg/Imu`.
pub fn imu_type() -> MessageTypeName {
    MessageTypeName::new("sensor_msgs", "Imu")
}

/// `diagnostic_msgs/msg/DiagnosticArray`.
pub fn diagnostic_array_type() -> MessageTypeName {
    MessageTypeName::new("diagnostic_msgs", "DiagnosticArray")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unix_nanoseconds_split_into_seconds_and_nanoseconds() {
        assert_eq!(
            Time::from_unix_ns(1_700_000_000_123_456_789),
            Some(Time {
                sec: 1_700_000_000,
                nanosec: 123_456_789
            })
        );
        assert_eq!(Time::from_unix_ns(0), Some(Time::default()));
        assert_eq!(Time::from_unix_ns(-1), None);
        assert_eq!(
            Time::from_unix_ns(i128::from(i32::MAX) * 1_000_000_000 + 1_000_000_000),
            None
        );
    }

    #[test]
    fn type_names_are_the_dds_names_ros_uses() {
        assert_eq!(
            wrench_stamped_type().dds_msg_type(),
            "geometry_msgs::msg::dds_::WrenchStamped_"
        );
        assert_eq!(
            twist_type().dds_msg_type(),
            "geometry_msgs::msg::dds_::Twist_"
        );
        assert_eq!(
            diagnostic_array_type().dds_msg_type(),
            "diagnostic_msgs::msg::dds_::DiagnosticArray_"
        );
        assert_eq!(imu_type().dds_msg_type(), "sensor_msgs::msg::dds_::Imu_");
    }
}
