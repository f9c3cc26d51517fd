//! A `candump -l` log as [`Event`]s: each line parsed ([`parse_candump_line`]), decoded by the
//! same [`Protocol`] as the live path, and counted.
//!
//! A malformed line (also one that is not UTF-8) is counted, logged with its line number
//! (rate-limited: the 1st, 2nd, 4th, … one) and skipped, so one truncated or corrupted line
//! at the end of a recording does not lose the rest; a log with no parsable line at all is an error that names the first bad line.

use std::fmt;
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

use crate::decode::{Decoded, FrameCounters, Protocol};
use crate::frame::{Frame, LineError, parse_candump_line};
use crate::signal::Negate;
use crate::timeline::{Event, EventSource};

/// Why a `candump` log cannot be replayed.
#[derive(Debug)]
pub enum CandumpError {
    /// The file could not be opened or read.
    Io {
        /// The file.
        path: PathBuf,
        /// The OS's reason.
        source: std::io::Error,
    },
    /// Not one line of the file is a CAN frame.
    NoFrames {
        /// The file.
        path: PathBuf,
        /// Lines that were malformed.
        bad_lines: u64,
        /// The first of them and why (none for an empty file).
        first: Option<(usize, LineError)>,
    },
}

impl fmt::Display for CandumpError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CandumpError::Io { path, source } => write!(f, "{}: {source}", path.display()),
            CandumpError::NoFrames {
                path,
                bad_lines,
                first,
            } => {
                write!(f, "{}: no CAN frame in the log", path.display())?;
                if let Some((line, why)) = first {
                    write!(f, " ({bad_lines} malformed lines; line {line}: {why})")?;
                }
                Ok(())
            }
        }
    }
}

impl core::error::Error for CandumpError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            CandumpError::Io { source, .. } => Some(source),
            CandumpError::NoFrames { .. } => None,
        }
    }
}

/// Counters of a `candump` replay.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct CandumpCounters {
    /// Frames by class.
    pub frames: FrameCounters,
    /// Lines that are not a `candump -l` record.
    pub bad_lines: u64,
    /// Frames logged on another interface than `--iface` (not decoded).
    pub other_interface: u64,
}

/// A `candump -l` log read frame by frame, lines counted: what [`CandumpSource`] decodes for
/// one drive, and a robot's replay reads ([`crate::can::CandumpClock`]).
#[derive(Debug)]
pub struct CandumpFrames {
    path: PathBuf,
    interface: Option<String>,
    reader: BufReader<File>,
    buf: Vec<u8>,
    line: usize,
    parsed_in_pass: u64,
    first_bad: Option<(usize, LineError)>,
    bad_lines: u64,
    other_interface: u64,
}

impl CandumpFrames {
    /// Opens `path`; only frames of `interface` are read if given.
    pub fn open(path: &Path, interface: Option<String>) -> Result<Self, CandumpError> {
        Ok(Self {
            reader: Self::reader(path)?,
            buf: Vec::new(),
            path: path.to_owned(),
            interface,
            line: 0,
            parsed_in_pass: 0,
            first_bad: None,
            bad_lines: 0,
            other_interface: 0,
        })
    }

    fn reader(path: &Path) -> Result<BufReader<File>, CandumpError> {
        let file = File::open(path).map_err(|source| CandumpError::Io {
            path: path.to_owned(),
            source,
        })?;
        Ok(BufReader::new(file))
    }

    /// The line counters so far (all passes) around `frames`.
    pub fn counters(&self, frames: FrameCounters) -> CandumpCounters {
        CandumpCounters {
            frames,
            bad_lines: self.bad_lines,
            other_interface: self.other_interface,
        }
    }

    /// The next frame of the interface with its log time, ns; `None` at the end of the log.
    pub fn next_frame(&mut self) -> Result<Option<(u64, Frame)>, CandumpError> {
        loop {
            self.buf.clear();
            let read = self
                .reader
                .read_until(b'\n', &mut self.buf)
                .map_err(|source| CandumpError::Io {
                    path: self.path.clone(),
                    source,
                })?;
            if read == 0 {
                break;
            }
            self.line += 1;
            let parsed = std::str::from_utf8(&self.buf)
                .map_err(|_| LineError::Utf8)
                .and_then(parse_candump_line);
            let record = match parsed {
                Ok(Some(r)) => r,
                Ok(None) => continue,
                Err(why) => {
                    self.bad_lines += 1;
                    self.first_bad.get_or_insert((self.line, why));
                    if self.bad_lines.is_power_of_two() {
                        tracing::warn!(
                            file = %self.path.display(),
                            line = self.line,
                            count = self.bad_lines,
                            "malformed candump line skipped: {why}"
                        );
                    }
                    continue;
                }
            };
            self.parsed_in_pass += 1;
            if self
                .interface
                .as_deref()
                .is_some_and(|want| want != record.interface)
            {
                self.other_interface += 1;
                continue;
            }
            return Ok(Some((record.time_ns, record.frame)));
        }
        if self.parsed_in_pass == 0 {
            return Err(CandumpError::NoFrames {
                path: self.path.clone(),
                bad_lines: self.bad_lines,
                first: self.first_bad,
            });
        }
        Ok(None)
    }

    /// Starts over at the beginning of the log (the counters keep counting).
    pub fn rewind(&mut self) -> Result<(), CandumpError> {
        self.reader = Self::reader(&self.path)?;
        self.line = 0;
        self.parsed_in_pass = 0;
        Ok(())
    }
}

/// A `candump -l` log as one drive's [`Event`]s.
#[derive(Debug)]
pub struct CandumpSource {
    frames: CandumpFrames,
    protocol: Protocol,
    negate: Negate,
    counters: FrameCounters,
}

impl CandumpSource {
    /// Opens `path`; frames are decoded with `protocol`, only those of `interface` if given.
    pub fn open(
        path: &Path,
        protocol: Protocol,
        negate: Negate,
        interface: Option<String>,
    ) -> Result<Self, CandumpError> {
        Ok(Self {
            frames: CandumpFrames::open(path, interface)?,
            protocol,
            negate,
            counters: FrameCounters::default(),
        })
    }

    /// The counters so far (all passes).
    pub fn counters(&self) -> CandumpCounters {
        self.frames.counters(self.counters)
    }
}

impl EventSource for CandumpSource {
    type Error = CandumpError;

    fn next_event(&mut self) -> Result<Option<Event>, CandumpError> {
        while let Some((t_ns, frame)) = self.frames.next_frame()? {
            let decoded = self.protocol.decode(&frame);
            self.counters.count(&frame, &decoded);
            if let Decoded::Signals(updates) = decoded {
                return Ok(Some(Event {
                    t_ns,
                    updates: updates.negated(self.negate),
                }));
            }
        }
        Ok(None)
    }

    fn rewind(&mut self) -> Result<(), CandumpError> {
        self.frames.rewind()
    }
}
