//! The live SocketCAN path: frames from a CAN interface, decoded by the same [`Protocol`] as
//! the `candump` path, resampled onto the grid in real time and published — for one drive
//! ([`Drive`]) or a swerve robot's motors ([`crate::robot::RobotWithSensors`]).
//!
//! The socket is non-blocking and also receives error frames (all error classes). Each grid
//! tick sleeps until its absolute deadline, drains every frame queued since the last tick
//! (each stamped with CLOCK_MONOTONIC when read, so a frame's age is known to within one
//! period), and publishes the resampled sample — or nothing when every signal is stale
//! (bus silent), which the runtime answers with its own `STALE` heartbeats. A robot's
//! `candump` log replays through the same loop ([`CandumpClock`]: each frame arrives its log
//! time after the first), so a robot replay is what the live bridge would have published.

use std::io::ErrorKind;
use std::time::Duration;

use pushsense_shared::clock::monotonic_ns;
use pushsense_shared::pace::Pacer;
use socketcan::{CanFrame, CanSocket, EmbeddedFrame, Frame as _, Socket, SocketOptions};

use pushsense_shared::ipc;

use crate::candump::{CandumpCounters, CandumpFrames};
use crate::decode::{Decoded, FrameCounters, Protocol};
use crate::error::{BridgeError, CanError};
use crate::frame::{Frame, FrameKind};
use crate::replay::Output;
use crate::report::Report;
use crate::resample::Resampler;
use crate::signal::Negate;

/// A received SocketCAN frame as a [`Frame`] — the same value [`crate::frame`] parses from
/// the frame's `candump -l` line (error frames: the error class bits as an extended id).
pub fn frame_from_socketcan(frame: &CanFrame) -> Frame {
    let (kind, id, extended) = match frame {
        CanFrame::Data(f) => (FrameKind::Data, f.raw_id(), f.is_extended()),
        CanFrame::Remote(f) => (FrameKind::Remote, f.raw_id(), f.is_extended()),
        CanFrame::Error(f) => (FrameKind::Error, f.error_bits(), true),
    };
    let data = frame.data();
    let mut bytes = [0u8; 8];
    let n = data.len().min(8);
    bytes[..n].copy_from_slice(&data[..n]);
    Frame {
        id,
        extended,
        kind,
        data: bytes,
        len: match kind {
            FrameKind::Remote => frame.dlc().min(8) as u8,
            _ => n as u8,
        },
    }
}

/// How to run the live path.
#[derive(Debug, Clone)]
pub struct LiveCanOptions {
    /// Where the frames come from (the interface, or the log replayed), for the logs.
    pub source: String,
    /// The grid period, ns.
    pub period_ns: u64,
    /// Lateness above which a tick counts as late, ns.
    pub late_ns: u64,
    /// Period of the info-level counters log line (zero: never).
    pub stats_every: Duration,
    /// How long to stay up after a replayed log ends, so subscribers can drain their queues.
    pub linger: Duration,
}

/// Opens `iface` non-blocking, receiving data, remote and error frames.
pub fn open(iface: &str) -> Result<LiveSocket, CanError> {
    let fail = |source| CanError::Open {
        iface: iface.to_owned(),
        source,
    };
    let socket = CanSocket::open(iface).map_err(fail)?;
    socket.set_nonblocking(true).map_err(fail)?;
    socket.set_error_filter_accept_all().map_err(fail)?;
    Ok(LiveSocket {
        socket,
        iface: iface.to_owned(),
    })
}

/// What a [`FrameReader`] has for a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Received {
    /// A frame and when it arrived (CLOCK_MONOTONIC, ns).
    Frame(Frame, u64),
    /// Nothing more until the tick.
    Idle,
    /// The source is over (a replayed log's end).
    End,
}

/// Where the live loop gets its frames: a non-blocking CAN socket, a `candump` log in real
/// time ([`CandumpClock`]), or a test double.
pub trait FrameReader {
    /// The next frame that arrived by `until_ns`, the tick being sampled.
    fn read(&mut self, until_ns: u64) -> Result<Received, BridgeError>;
    /// The line counters of a log around `frames` (a live socket has none).
    fn counters(&self, frames: FrameCounters) -> CandumpCounters {
        CandumpCounters {
            frames,
            ..CandumpCounters::default()
        }
    }
}

/// A SocketCAN interface opened by [`open`].
#[derive(Debug)]
pub struct LiveSocket {
    socket: CanSocket,
    iface: String,
}

impl FrameReader for LiveSocket {
    /// Whatever is queued; each frame stamped when read.
    fn read(&mut self, _until_ns: u64) -> Result<Received, BridgeError> {
        loop {
            match self.socket.read_frame() {
                Ok(f) => return Ok(Received::Frame(frame_from_socketcan(&f), monotonic_ns())),
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(Received::Idle),
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(source) => {
                    return Err(BridgeError::Can(CanError::Read {
                        iface: self.iface.clone(),
                        source,
                    }));
                }
            }
        }
    }
}

/// A `candump -l` log played as if it were the bus: its first frame arrives at the first
/// tick, every later one its log interval after, so a tick sees exactly the frames logged up
/// to its time, whatever the scheduling.
#[derive(Debug)]
pub struct CandumpClock {
    frames: CandumpFrames,
    /// The next frame and its arrival time.
    pending: Option<(Frame, u64)>,
    /// Arrival = log time + offset (fixed by the first frame).
    offset: Option<i128>,
    ended: bool,
}

impl CandumpClock {
    /// Plays `frames` from its start.
    pub fn new(frames: CandumpFrames) -> Self {
        Self {
            frames,
            pending: None,
            offset: None,
            ended: false,
        }
    }
}

impl FrameReader for CandumpClock {
    fn read(&mut self, until_ns: u64) -> Result<Received, BridgeError> {
        if self.pending.is_none() && !self.ended {
            match self.frames.next_frame()? {
                Some((t, frame)) => {
                    let offset = *self
                        .offset
                        .get_or_insert(i128::from(until_ns) - i128::from(t));
                    let at = (i128::from(t) + offset).max(0) as u64;
                    self.pending = Some((frame, at));
                }
                None => self.ended = true,
            }
        }
        Ok(match self.pending {
            Some((frame, at)) if at <= until_ns => {
                self.pending = None;
                Received::Frame(frame, at)
            }
            Some(_) => Received::Idle,
            None => Received::End,
        })
    }

    fn counters(&self, frames: FrameCounters) -> CandumpCounters {
        self.frames.counters(frames)
    }
}

/// What is on the bus: the drives whose frames are decoded and whose samples are published.
pub trait Bus {
    /// Applies `frame`, arrived at `at_ns`; returns how it decoded (for the counters).
    fn receive(&mut self, frame: &Frame, at_ns: u64) -> Decoded;
    /// Publishes tick `index`'s sample at `t_ns`; `None` when every signal is stale and
    /// nothing is published.
    fn publish(
        &mut self,
        index: u64,
        t_ns: u64,
        out: &mut Output,
    ) -> Result<Option<Published>, BridgeError>;
    /// Samples that should have carried an IMU reading and had none (`None`: no IMU).
    fn samples_without_imu(&self) -> Option<u64> {
        None
    }
    /// Samples published without a truth for want of a fresh force reading (`None`: no
    /// force sensor).
    fn samples_without_truth(&self) -> Option<u64> {
        None
    }
}

/// What one tick published.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Published {
    /// Every channel's flags.
    pub flags: u32,
    /// Whether a truth went with the sample.
    pub truth: bool,
}

/// One drive on the bus: its protocol and node, its sign flips and its held signals (the
/// single drive of `can --protocol`, each motor of a robot's [`crate::robot::RobotBus`]).
#[derive(Debug, Clone)]
pub struct Drive {
    /// Its protocol and node.
    pub protocol: Protocol,
    /// Sign flips.
    pub negate: Negate,
    /// Its held signals.
    pub resampler: Resampler,
}

impl Drive {
    /// Decodes `frame`, arrived at `at_ns`, and holds the signals it carries for this drive;
    /// returns how it decoded ([`Decoded::UnknownId`]: not this drive's).
    pub fn receive(&mut self, frame: &Frame, at_ns: u64) -> Decoded {
        let decoded = self.protocol.decode(frame);
        if let Decoded::Signals(updates) = decoded {
            for &u in updates.negated(self.negate).as_slice() {
                self.resampler.update(u, at_ns);
            }
        }
        decoded
    }
}

impl Bus for Drive {
    fn receive(&mut self, frame: &Frame, at_ns: u64) -> Decoded {
        Drive::receive(self, frame, at_ns)
    }

    fn publish(
        &mut self,
        index: u64,
        t_ns: u64,
        out: &mut Output,
    ) -> Result<Option<Published>, BridgeError> {
        let Some(s) = self.resampler.sample(t_ns) else {
            return Ok(None);
        };
        out.publisher.publish(index, s.channel, None)?;
        Ok(Some(Published {
            flags: s.channel.flags,
            truth: false,
        }))
    }
}

/// Runs until SIGINT/SIGTERM, until the reader ends (a replayed log) or fails.
pub fn run(
    reader: &mut dyn FrameReader,
    bus: &mut dyn Bus,
    out: &mut Output,
    options: &LiveCanOptions,
) -> Result<Report, BridgeError> {
    let mut report = Report {
        passes: 1,
        ..Report::default()
    };
    let mut frames = FrameCounters::default();
    let stats_every = options.stats_every.as_nanos() as u64;
    let mut next_stats = monotonic_ns().saturating_add(stats_every);
    let mut pacer = Pacer::start(options.period_ns, options.late_ns, 0);
    tracing::info!(source = %options.source, "reading CAN");
    let mut index = 0u64;
    loop {
        let deadline = pacer.deadline(index);
        if !pacer.sleep_until_due(index, || out.running()) {
            report.stopped_by_signal = true;
            break;
        }
        let ended = loop {
            match reader.read(deadline)? {
                Received::Frame(frame, at) => {
                    let decoded = bus.receive(&frame, at);
                    frames.count(&frame, &decoded);
                }
                Received::Idle => break false,
                Received::End => break true,
            }
        };
        let published = bus.publish(index, deadline, out)?;
        report.count(
            published.map(|p| p.flags),
            published.is_some_and(|p| p.truth),
        );
        let now = monotonic_ns();
        pacer.account(index, now);
        if stats_every > 0 && now >= next_stats {
            next_stats = now.saturating_add(stats_every);
            report.can = Some(reader.counters(frames));
            report.log("counters");
        }
        index += 1;
        if ended {
            if !ipc::linger(&out.node, options.linger) {
                report.stopped_by_signal = true;
            }
            break;
        }
    }
    report.can = Some(reader.counters(frames));
    report.samples_without_imu = bus.samples_without_imu();
    report.samples_without_truth = bus.samples_without_truth();
    report.pace = pacer.stats();
    Ok(report)
}

#[cfg(test)]
mod tests {
    //! The live path's conversion gives the frames the `candump` parser gives for the same
    //! traffic, so both paths decode alike. (Receiving from a real interface is not tested
    //! here: this machine's kernel has no CAN support.)
    use super::*;
    use crate::frame::parse_candump_line;
    use socketcan::{CanErrorFrame, CanRemoteFrame, ExtendedId, StandardId};

    fn parsed(line: &str) -> Frame {
        parse_candump_line(line).unwrap().unwrap().frame
    }

    #[test]
    fn socketcan_frames_convert_like_their_candump_lines() {
        let std_id = StandardId::new(0x077).unwrap();
        let data = [0, 0, 0xC4, 0x41, 0, 0, 0x50, 0x40];
        let live = CanFrame::new(std_id, &data).unwrap();
        assert_eq!(
            frame_from_socketcan(&live),
            parsed("(1.000000) can0 077#0000C44100005040")
        );
        let ext = ExtendedId::new(0x091A).unwrap();
        let live = CanFrame::new(ext, &[0, 0, 0x1B, 0x58, 0, 0x7B, 1, 0xF4]).unwrap();
        assert_eq!(
            frame_from_socketcan(&live),
            parsed("(1.000000) can0 0000091A#00001B58007B01F4")
        );
        let remote = CanFrame::Remote(CanRemoteFrame::new_remote(std_id, 8).unwrap());
        assert_eq!(
            frame_from_socketcan(&remote),
            parsed("(1.000000) can0 077#R8")
        );
        let error = CanFrame::Error(CanErrorFrame::new_error(0x4, &[0; 8]).unwrap());
        assert_eq!(
            frame_from_socketcan(&error),
            parsed("(1.000000) can0 20000004#0000000000000000")
        );
    }

    #[test]
    fn decoding_a_live_frame_equals_decoding_its_log_line() {
        let vesc = Protocol::Vesc {
            node: 0x1A,
            pole_pairs: 7.0,
        };
        let ext = ExtendedId::new(0x101A).unwrap();
        let live = CanFrame::new(ext, &[0x01, 0x60, 0x01, 0x90, 0x00, 0x37, 0, 0]).unwrap();
        let from_log = parsed("(1.000000) can0 0000101A#0160019000370000");
        assert_eq!(
            vesc.decode(&frame_from_socketcan(&live)),
            vesc.decode(&from_log)
        );
        assert!(matches!(vesc.decode(&from_log), Decoded::Signals(_)));
    }

    #[test]
    fn a_candump_log_arrives_frame_by_frame_at_its_log_intervals_from_the_first_tick() {
        let path = std::env::temp_dir().join(format!("pushsense-clock-{}.log", std::process::id()));
        std::fs::write(
            &path,
            "(100.000000) can0 077#0000C44100005040\n\
             not a frame\n\
             (100.001500) can1 077#0000C44100005040\n\
             (100.003000) can0 061#0000000008000000\n",
        )
        .unwrap();
        let frames = CandumpFrames::open(&path, Some("can0".into())).unwrap();
        let mut clock = CandumpClock::new(frames);
        let first = parsed("(1.000000) can0 077#0000C44100005040");
        const T0: u64 = 5_000_000;
        assert_eq!(clock.read(T0).unwrap(), Received::Frame(first, T0));
        assert_eq!(clock.read(T0).unwrap(), Received::Idle);
        // can1's frame is not this interface's; the heartbeat arrives 3 ms after the first.
        assert_eq!(clock.read(T0 + 2_999_999).unwrap(), Received::Idle);
        let heartbeat = parsed("(1.000000) can0 061#0000000008000000");
        assert_eq!(
            clock.read(T0 + 3_000_000).unwrap(),
            Received::Frame(heartbeat, T0 + 3_000_000)
        );
        assert_eq!(clock.read(T0 + 9_000_000).unwrap(), Received::End);
        let counters = clock.counters(FrameCounters::default());
        assert_eq!((counters.bad_lines, counters.other_interface), (1, 1));
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn a_missing_interface_is_an_error_naming_it() {
        let e = open("pscan-missing9").unwrap_err().to_string();
        assert!(
            e.starts_with("cannot open CAN interface 'pscan-missing9': "),
            "{e}"
        );
    }
}
