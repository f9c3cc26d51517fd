//! The live SocketCAN path: frames from a CAN interface, decoded by the same [`Protocol`] as
//! the `candump` path, resampled onto the grid in real time and published.
//!
//! The socket is non-blocking and also receives error frames (all error classes). Each grid
//! tick sleeps until its absolute deadline, drains every frame queued since the last tick
//! (each stamped with CLOCK_MONOTONIC when read, so a frame's age is known to within one
//! period), and publishes the resampled sample — or nothing when every signal is stale
//! (bus silent), which the runtime answers with its own `STALE` heartbeats.

use std::io::ErrorKind;
use std::time::Duration;

use pushsense_shared::clock::monotonic_ns;
use pushsense_shared::pace::Pacer;
use socketcan::{CanFrame, CanSocket, EmbeddedFrame, Frame as _, Socket, SocketOptions};

use crate::candump::CandumpCounters;
use crate::decode::{Decoded, Protocol};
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
    /// The SocketCAN interface (`can0`).
    pub iface: String,
    /// The drive protocol and node.
    pub protocol: Protocol,
    /// Sign flips.
    pub negate: Negate,
    /// The grid period, ns.
    pub period_ns: u64,
    /// Lateness above which a tick counts as late, ns.
    pub late_ns: u64,
    /// Period of the info-level counters log line (zero: never).
    pub stats_every: Duration,
}

/// Opens `iface` non-blocking, receiving data, remote and error frames.
pub fn open(iface: &str) -> Result<CanSocket, CanError> {
    let fail = |source| CanError::Open {
        iface: iface.to_owned(),
        source,
    };
    let socket = CanSocket::open(iface).map_err(fail)?;
    socket.set_nonblocking(true).map_err(fail)?;
    socket.set_error_filter_accept_all().map_err(fail)?;
    Ok(socket)
}

/// Where the live loop gets its frames: a non-blocking [`CanSocket`], or a test double.
pub trait FrameReader {
    /// The next queued frame; `ErrorKind::WouldBlock` when none is queued.
    fn read(&mut self) -> std::io::Result<Frame>;
}

impl FrameReader for CanSocket {
    fn read(&mut self) -> std::io::Result<Frame> {
        self.read_frame().map(|f| frame_from_socketcan(&f))
    }
}

/// Runs until SIGINT/SIGTERM, or until reading fails with anything but `WouldBlock` (no
/// frame queued) or `Interrupted`.
pub fn run(
    socket: &mut dyn FrameReader,
    resampler: &mut Resampler,
    out: &mut Output,
    options: &LiveCanOptions,
) -> Result<Report, BridgeError> {
    let mut report = Report {
        passes: 1,
        ..Report::default()
    };
    let mut counters = CandumpCounters::default();
    let stats_every = options.stats_every.as_nanos() as u64;
    let mut next_stats = monotonic_ns().saturating_add(stats_every);
    let mut pacer = Pacer::start(options.period_ns, options.late_ns, 0);
    tracing::info!(iface = %options.iface, protocol = ?options.protocol, "reading CAN");
    let mut index = 0u64;
    loop {
        let deadline = pacer.deadline(index);
        if !pacer.sleep_until_due(index, || out.running()) {
            report.stopped_by_signal = true;
            report.can = Some(counters);
            report.pace = pacer.stats();
            return Ok(report);
        }
        loop {
            match socket.read() {
                Ok(frame) => {
                    let at = monotonic_ns();
                    let decoded = options.protocol.decode(&frame);
                    counters.frames.count(&frame, &decoded);
                    if let Decoded::Signals(updates) = decoded {
                        for &u in updates.negated(options.negate).as_slice() {
                            resampler.update(u, at);
                        }
                    }
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(source) => {
                    return Err(BridgeError::Can(CanError::Read {
                        iface: options.iface.clone(),
                        source,
                    }));
                }
            }
        }
        match resampler.sample(deadline) {
            Some(s) => {
                out.publisher.publish(index, s.channel, None)?;
                report.count(Some(&s.channel), false);
            }
            None => report.count(None, false),
        }
        let now = monotonic_ns();
        pacer.account(index, now);
        if stats_every > 0 && now >= next_stats {
            next_stats = now.saturating_add(stats_every);
            report.can = Some(counters);
            report.log("counters");
        }
        index += 1;
    }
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
    fn a_missing_interface_is_an_error_naming_it() {
        let e = open("pscan-missing9").unwrap_err().to_string();
        assert!(
            e.starts_with("cannot open CAN interface 'pscan-missing9': "),
            "{e}"
        );
    }
}
