//! Service names and the iceoryx2 service settings, in one place.
//!
//! iceoryx2 lets the first creator of a service fix its settings and refuses openers whose
//! requirements differ, so every process must build its services from [`ServiceSettings::of`].

use core::fmt;
use core::fmt::Write as _;

/// The iceoryx2 domain used when no `--domain` is given.
pub const DEFAULT_DOMAIN: &str = "pushsense";

/// Longest accepted drive id, in bytes.
pub const MAX_DRIVE_ID_LEN: usize = 32;

/// A service name such as `pushsense/front-left/samples`.
pub type ServiceNameBuf = heapless::String<64>;

/// The streams a drive offers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// [`crate::MotorSample`]s from a simulated or real drive.
    Samples,
    /// [`crate::GroundTruth`] for evaluation (simulator or instrumented replay).
    Truth,
    /// [`crate::ForceEstimate`]s from the runtime.
    Force,
    /// [`crate::VelocityCommand`]s to a robot (its id in the place of the drive's).
    CmdVel,
    /// [`crate::ImuReading`]s of a robot's IMU, for the bridge to put into its samples.
    Imu,
    /// [`crate::ForceReading`]s of a force sensor on a robot, for the bridge to publish as
    /// its samples' truth.
    ForceSensor,
}

impl Stream {
    /// The last path segment of the stream's service name.
    pub const fn suffix(self) -> &'static str {
        match self {
            Stream::Samples => "samples",
            Stream::Truth => "truth",
            Stream::Force => "force",
            Stream::CmdVel => "cmd_vel",
            Stream::Imu => "imu",
            Stream::ForceSensor => "force_sensor",
        }
    }
}

/// Why a drive id or domain was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServiceError {
    /// The id is empty.
    Empty,
    /// The id is longer than [`MAX_DRIVE_ID_LEN`] bytes.
    TooLong {
        /// Its length in bytes.
        len: usize,
    },
    /// The id holds a character other than ASCII letters, digits, `-` and `_`.
    BadCharacter {
        /// The offending character.
        found: char,
    },
}

impl fmt::Display for ServiceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ServiceError::Empty => write!(f, "the name is empty"),
            ServiceError::TooLong { len } => {
                write!(
                    f,
                    "the name is {len} bytes long, at most {MAX_DRIVE_ID_LEN} are allowed"
                )
            }
            ServiceError::BadCharacter { found } => write!(
                f,
                "the name contains {found:?}; only ASCII letters, digits, '-' and '_' are allowed"
            ),
        }
    }
}

impl core::error::Error for ServiceError {}

/// Checks a name used as a path segment (drive id or domain): 1 to [`MAX_DRIVE_ID_LEN`] bytes of
/// ASCII letters, digits, `-` and `_`.
pub fn validate_segment(name: &str) -> Result<(), ServiceError> {
    if name.is_empty() {
        return Err(ServiceError::Empty);
    }
    if name.len() > MAX_DRIVE_ID_LEN {
        return Err(ServiceError::TooLong { len: name.len() });
    }
    match name
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '-' || *c == '_'))
    {
        Some(found) => Err(ServiceError::BadCharacter { found }),
        None => Ok(()),
    }
}

/// A validated drive id (the `<drive>` in `pushsense/<drive>/samples`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DriveId(heapless::String<MAX_DRIVE_ID_LEN>);

impl DriveId {
    /// The drive id used when none is given.
    pub const DEFAULT: &'static str = "drive0";

    /// Validates `id` (see [`validate_segment`]).
    pub fn new(id: &str) -> Result<Self, ServiceError> {
        validate_segment(id)?;
        let mut s = heapless::String::new();
        // Cannot fail: validated to fit.
        let _ = s.push_str(id);
        Ok(Self(s))
    }

    /// The id as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl core::str::FromStr for DriveId {
    type Err = ServiceError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::new(s)
    }
}

impl fmt::Display for DriveId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// The one function that names services: `pushsense/<drive>/<stream>`.
pub fn service_name(drive: &DriveId, stream: Stream) -> ServiceNameBuf {
    let mut name = ServiceNameBuf::new();
    // Cannot fail: 10 + 32 + 1 + 7 (the longest suffix) < 64 bytes.
    let _ = write!(name, "pushsense/{}/{}", drive.as_str(), stream.suffix());
    name
}

/// The iceoryx2 publish-subscribe settings of a stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServiceSettings {
    /// Samples a subscriber can queue before the oldest is overwritten (250 ms at 1 kHz).
    pub subscriber_max_buffer_size: usize,
    /// Samples replayed to a late subscriber: 0, so a restarted consumer never sees samples
    /// from a previous run.
    pub history_size: usize,
    /// `true`: a full subscriber queue drops its oldest sample, the publisher never blocks.
    pub enable_safe_overflow: bool,
    /// Publishers allowed at once (a restarted publisher may overlap its dead predecessor
    /// until iceoryx2 cleans the stale one up).
    pub max_publishers: usize,
    /// Subscribers allowed at once (runtime, evaluators, loggers, latency harness).
    pub max_subscribers: usize,
    /// Nodes allowed to hold the service open at once.
    pub max_nodes: usize,
}

impl ServiceSettings {
    /// The settings of `stream`: the same for every process that opens it.
    pub const fn of(stream: Stream) -> Self {
        let _ = stream; // all streams share one policy today; keep the seam per stream.
        Self {
            subscriber_max_buffer_size: 256,
            history_size: 0,
            enable_safe_overflow: true,
            max_publishers: 4,
            max_subscribers: 8,
            max_nodes: 16,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_follow_the_documented_pattern() {
        let d = DriveId::new("front-left_1").unwrap();
        assert_eq!(
            service_name(&d, Stream::Samples),
            "pushsense/front-left_1/samples"
        );
        assert_eq!(
            service_name(&d, Stream::Truth),
            "pushsense/front-left_1/truth"
        );
        assert_eq!(
            service_name(&d, Stream::Force),
            "pushsense/front-left_1/force"
        );
        assert_eq!(
            service_name(&d, Stream::CmdVel),
            "pushsense/front-left_1/cmd_vel"
        );
        assert_eq!(service_name(&d, Stream::Imu), "pushsense/front-left_1/imu");
    }

    #[test]
    fn longest_drive_id_fits_the_name_buffer() {
        let id = "x".repeat(MAX_DRIVE_ID_LEN);
        let d = DriveId::new(&id).unwrap();
        assert!(service_name(&d, Stream::Samples).ends_with("/samples"));
    }

    #[test]
    fn bad_drive_ids_are_refused_with_the_reason() {
        assert_eq!(DriveId::new(""), Err(ServiceError::Empty));
        assert_eq!(
            DriveId::new(&"a".repeat(33)),
            Err(ServiceError::TooLong { len: 33 })
        );
        assert_eq!(
            DriveId::new("a/b"),
            Err(ServiceError::BadCharacter { found: '/' })
        );
        assert!(DriveId::new("a b").unwrap_err().to_string().contains("' '"));
    }

    #[test]
    fn no_stream_replays_history() {
        for s in [
            Stream::Samples,
            Stream::Truth,
            Stream::Force,
            Stream::CmdVel,
        ] {
            assert_eq!(ServiceSettings::of(s).history_size, 0);
            assert!(ServiceSettings::of(s).enable_safe_overflow);
        }
    }
}
