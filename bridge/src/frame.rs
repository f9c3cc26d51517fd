//! CAN frames as the decoders see them, and the text log of can-utils `candump -l`.
//!
//! The live SocketCAN path converts each received frame into a [`Frame`]
//! ([`crate::can::frame_from_socketcan`]), the log path parses each line into one
//! ([`parse_candump_line`]); both then go through the same [`crate::decode::Protocol`].
//!
//! # The `candump -l` line format
//!
//! `(<seconds>.<fraction>) <interface> <frame> [R|T]` (candump writes 6 fraction digits;
//! 1–9 are accepted), e.g.
//! `(1436509052.249713) can0 123#DEADBEEF`. The frame is:
//!
//! * `<id>#<data>`: a classical data frame; the id is 3 hex digits (11-bit standard id,
//!   ≤ `7FF`) or 8 hex digits (29-bit extended id, ≤ `1FFFFFFF`); the width decides, not the
//!   value. Data is 0–8 bytes as pairs of hex digits. The `_<dlc>` suffix of raw DLCs 9–15
//!   is accepted and ignored (only 8 bytes are carried).
//! * `<id>#R` or `<id>#R<dlc>`: a remote (request) frame, DLC 0–8.
//! * `<8 hex digits>#<data>` with bit `0x20000000` (`CAN_ERR_FLAG`) set: an error frame.
//! * `<id>##<flags><data>`: a CAN FD frame (flags one hex digit, 0–64 data bytes).
//!
//! Anything else is malformed and named by its line number. The optional fifth field of
//! `candump -x` (`R` received, `T` transmitted) is accepted.

use core::fmt;

/// `CAN_ERR_FLAG` of SocketCAN's id word: the frame is an error frame.
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;
/// Largest 11-bit id.
pub const CAN_SFF_MAX: u32 = 0x7FF;
/// Largest 29-bit id.
pub const CAN_EFF_MAX: u32 = 0x1FFF_FFFF;

/// What kind of frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameKind {
    /// A classical data frame (0–8 bytes).
    Data,
    /// A remote transmission request (no data; `len` is the requested DLC).
    Remote,
    /// A controller error frame (`data` holds the error class bytes).
    Error,
    /// A CAN FD frame (its payload is not kept: no supported protocol uses FD).
    Fd,
}

/// One CAN frame, independent of where it came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame {
    /// The identifier without flag bits (for error frames: the error class bits).
    pub id: u32,
    /// 29-bit extended identifier.
    pub extended: bool,
    /// Data, remote, error or FD.
    pub kind: FrameKind,
    /// Payload bytes (first `len` valid; classical frames only).
    pub data: [u8; 8],
    /// Payload length (DLC for remote frames, byte count for FD frames).
    pub len: u8,
}

impl Frame {
    /// A classical data frame; `None` if `data` is longer than 8 bytes or `id` does not fit.
    pub fn data(id: u32, extended: bool, data: &[u8]) -> Option<Self> {
        let max = if extended { CAN_EFF_MAX } else { CAN_SFF_MAX };
        if data.len() > 8 || id > max {
            return None;
        }
        let mut bytes = [0; 8];
        bytes[..data.len()].copy_from_slice(data);
        Some(Self {
            id,
            extended,
            kind: FrameKind::Data,
            data: bytes,
            len: data.len() as u8,
        })
    }

    /// The valid payload bytes.
    pub fn payload(&self) -> &[u8] {
        match self.kind {
            FrameKind::Data | FrameKind::Error => &self.data[..self.len.min(8) as usize],
            FrameKind::Remote | FrameKind::Fd => &[],
        }
    }
}

/// One line of a `candump -l` log.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CandumpRecord<'a> {
    /// The logged time (wall clock, µs resolution) in nanoseconds since the Unix epoch.
    pub time_ns: u64,
    /// The interface the frame was logged on.
    pub interface: &'a str,
    /// The frame.
    pub frame: Frame,
}

/// Why a `candump -l` line is malformed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LineError {
    /// The line is not valid UTF-8 (a `candump -l` line is ASCII).
    Utf8,
    /// The line does not start with `(<seconds>.<microseconds>)`.
    Timestamp,
    /// No interface field after the timestamp.
    Interface,
    /// No frame field after the interface, or no `#` in it.
    MissingFrame,
    /// The id is not 3 or 8 hex digits.
    IdWidth,
    /// The id has a non-hex digit.
    IdDigits,
    /// A 3-digit id above `7FF` or an 8-digit one above `1FFFFFFF` (error frames: after
    /// removing `CAN_ERR_FLAG`).
    IdRange,
    /// The payload has a non-hex digit or an odd number of digits.
    DataDigits,
    /// More than 8 data bytes (64 for CAN FD).
    DataLength,
    /// A remote frame's DLC is not one hex digit 0–8.
    RemoteDlc,
    /// The `_<dlc>` suffix is not one hex digit 9–F after exactly 8 data bytes.
    RawDlc,
    /// The field after the frame is not `R` or `T`, or there are more fields.
    Trailing,
}

impl fmt::Display for LineError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            LineError::Utf8 => "the line is not valid UTF-8 (a candump line is ASCII)",
            LineError::Timestamp => "expected '(<seconds>.<microseconds>)' first",
            LineError::Interface => "no interface name after the timestamp",
            LineError::MissingFrame => "no '<id>#<data>' frame after the interface",
            LineError::IdWidth => "the CAN id must be 3 (standard) or 8 (extended) hex digits",
            LineError::IdDigits => "the CAN id is not hexadecimal",
            LineError::IdRange => "the CAN id does not fit its width (11 or 29 bits)",
            LineError::DataDigits => "the data is not an even number of hex digits",
            LineError::DataLength => "more than 8 data bytes (64 for CAN FD)",
            LineError::RemoteDlc => "a remote frame's DLC must be one digit 0-8",
            LineError::RawDlc => "a '_<dlc>' suffix must be one hex digit 9-F after 8 bytes",
            LineError::Trailing => "unexpected text after the frame (only R or T may follow)",
        })
    }
}

impl core::error::Error for LineError {}

fn hex_u32(s: &str) -> Option<u32> {
    if s.is_empty() || !s.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    u32::from_str_radix(s, 16).ok()
}

/// Decodes pairs of hex digits into `out`; returns the byte count.
fn hex_bytes(s: &str, out: &mut [u8]) -> Result<usize, LineError> {
    let b = s.as_bytes();
    if !b.len().is_multiple_of(2) || !b.iter().all(u8::is_ascii_hexdigit) {
        return Err(LineError::DataDigits);
    }
    let n = b.len() / 2;
    if n > out.len() {
        return Err(LineError::DataLength);
    }
    for (k, pair) in b.chunks_exact(2).enumerate() {
        let text = core::str::from_utf8(pair).map_err(|_| LineError::DataDigits)?;
        out[k] = u8::from_str_radix(text, 16).map_err(|_| LineError::DataDigits)?;
    }
    Ok(n)
}

fn parse_time_ns(field: &str) -> Option<u64> {
    let inner = field.strip_prefix('(')?.strip_suffix(')')?;
    let (sec, frac) = inner.split_once('.')?;
    if sec.is_empty()
        || frac.is_empty()
        || frac.len() > 9
        || !sec.bytes().all(|b| b.is_ascii_digit())
        || !frac.bytes().all(|b| b.is_ascii_digit())
    {
        return None;
    }
    let sec: u64 = sec.parse().ok()?;
    let frac_ns = frac.parse::<u64>().ok()? * 10u64.pow(9 - frac.len() as u32);
    sec.checked_mul(1_000_000_000)?.checked_add(frac_ns)
}

/// Parses one `candump -l` line; `Ok(None)` for a blank line.
pub fn parse_candump_line(line: &str) -> Result<Option<CandumpRecord<'_>>, LineError> {
    let mut fields = line.split_ascii_whitespace();
    let Some(time) = fields.next() else {
        return Ok(None);
    };
    let time_ns = parse_time_ns(time).ok_or(LineError::Timestamp)?;
    let interface = fields.next().ok_or(LineError::Interface)?;
    let frame_text = fields.next().ok_or(LineError::MissingFrame)?;
    match (fields.next(), fields.next()) {
        (None, _) | (Some("R" | "T"), None) => {}
        _ => return Err(LineError::Trailing),
    }
    let (id_text, body) = frame_text.split_once('#').ok_or(LineError::MissingFrame)?;
    let extended = match id_text.len() {
        3 => false,
        8 => true,
        _ => return Err(LineError::IdWidth),
    };
    let raw = hex_u32(id_text).ok_or(LineError::IdDigits)?;
    let mut frame = Frame {
        id: raw,
        extended,
        kind: FrameKind::Data,
        data: [0; 8],
        len: 0,
    };
    if let Some(fd) = body.strip_prefix('#') {
        // CAN FD: one flags nibble, then up to 64 bytes.
        let mut chars = fd.chars();
        if !chars.next().is_some_and(|c| c.is_ascii_hexdigit()) {
            return Err(LineError::DataDigits);
        }
        let mut payload = [0u8; 64];
        frame.len = hex_bytes(chars.as_str(), &mut payload)? as u8;
        frame.kind = FrameKind::Fd;
    } else if let Some(dlc) = body.strip_prefix('R') {
        frame.kind = FrameKind::Remote;
        frame.len = match dlc {
            "" => 0,
            d => match hex_u32(d) {
                Some(n) if d.len() == 1 && n <= 8 => n as u8,
                _ => return Err(LineError::RemoteDlc),
            },
        };
    } else {
        let (data, raw_dlc) = match body.split_once('_') {
            Some((data, dlc)) => (data, Some(dlc)),
            None => (body, None),
        };
        frame.len = hex_bytes(data, &mut frame.data)? as u8;
        if let Some(dlc) = raw_dlc {
            let ok = dlc.len() == 1 && hex_u32(dlc).is_some_and(|n| n >= 9) && frame.len == 8;
            if !ok {
                return Err(LineError::RawDlc);
            }
        }
        if extended && raw & CAN_ERR_FLAG != 0 {
            frame.kind = FrameKind::Error;
            frame.id = raw & !CAN_ERR_FLAG;
        }
    }
    let max = if extended { CAN_EFF_MAX } else { CAN_SFF_MAX };
    if frame.id > max {
        return Err(LineError::IdRange);
    }
    Ok(Some(CandumpRecord {
        time_ns,
        interface,
        frame,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(line: &str) -> Frame {
        parse_candump_line(line).unwrap().unwrap().frame
    }

    #[test]
    fn standard_and_extended_data_frames() {
        let r = parse_candump_line("(1436509052.249713) can0 123#DEADBEEF")
            .unwrap()
            .unwrap();
        assert_eq!(r.time_ns, 1_436_509_052_249_713_000);
        assert_eq!(r.interface, "can0");
        assert_eq!(
            r.frame,
            Frame::data(0x123, false, &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap()
        );
        let e = frame("(1.000001) vcan1 0000091A#0102030405060708");
        assert_eq!(
            e,
            Frame::data(0x91A, true, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap()
        );
        assert_eq!(e.payload().len(), 8);
        // Width decides, not value: 8 digits are extended even for a small id.
        assert!(frame("(1.000000) can0 00000123#").extended);
        assert_eq!(frame("(1.000000) can0 123#").payload(), &[] as &[u8]);
    }

    #[test]
    fn remote_error_fd_and_direction() {
        let r = frame("(1.5) can0 029#R");
        assert_eq!((r.kind, r.id, r.len), (FrameKind::Remote, 0x029, 0));
        assert_eq!(frame("(1.5) can0 029#R8").len, 8);
        let e = frame("(2.000000) can0 20000004#0000000000000000");
        assert_eq!((e.kind, e.id), (FrameKind::Error, 0x4));
        let fd = frame("(3.000000) can0 123##500112233445566778899AABB");
        assert_eq!((fd.kind, fd.len), (FrameKind::Fd, 12));
        assert_eq!(fd.payload(), &[] as &[u8]);
        assert_eq!(frame("(4.000000) can0 123#11 T").len, 1);
        assert_eq!(frame("(4.000000) can0 123#1122334455667788_E").len, 8);
        assert_eq!(parse_candump_line("   "), Ok(None));
    }

    #[test]
    fn malformed_lines_say_why() {
        let cases = [
            ("1436509052.249713 can0 123#00", LineError::Timestamp),
            ("(14365.x) can0 123#00", LineError::Timestamp),
            ("(1.0)", LineError::Interface),
            ("(1.0) can0", LineError::MissingFrame),
            ("(1.0) can0 12300", LineError::MissingFrame),
            ("(1.0) can0 1234#00", LineError::IdWidth),
            ("(1.0) can0 12G#00", LineError::IdDigits),
            ("(1.0) can0 800#00", LineError::IdRange),
            ("(1.0) can0 40000000#00", LineError::IdRange),
            ("(1.0) can0 FFFFFFFF#00", LineError::IdRange),
            ("(1.0) can0 123#0", LineError::DataDigits),
            ("(1.0) can0 123#ZZ", LineError::DataDigits),
            ("(1.0) can0 123#001122334455667788", LineError::DataLength),
            ("(1.0) can0 123#R9", LineError::RemoteDlc),
            ("(1.0) can0 123#RX", LineError::RemoteDlc),
            ("(1.0) can0 123#00_E", LineError::RawDlc),
            ("(1.0) can0 123#00 X", LineError::Trailing),
            ("(1.0) can0 123#00 R extra", LineError::Trailing),
            ("(1.0) can0 123##", LineError::DataDigits),
        ];
        for (line, want) in cases {
            assert_eq!(parse_candump_line(line), Err(want), "{line}");
        }
    }
}
