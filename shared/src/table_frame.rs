//! The framing shared by pushsense's binary tables ([`crate::weight_table`],
//! [`crate::observer_table`]): a fixed header, the body, and a CRC-32 over both.
//!
//! ```text
//! offset  size  field
//! 0       8     magic (one per table kind, ending in CR LF to catch text-mode mangling)
//! 8       2     format version, u16 little-endian
//! 10      4     body length n, u32 little-endian
//! 14      n     body (each table's own encoding)
//! 14+n    4     CRC-32 ([`crc32`]) of bytes 0..14+n, little-endian
//! ```
//!
//! The header is fixed-layout so a reader identifies any table — including one from a future
//! version whose body it cannot decode — before touching the body. This module only frames
//! bytes: the body's encoding and checks belong to each table.

use core::fmt;

/// Bytes before the body: magic, version, body length.
pub const HEADER_LEN: usize = 14;
/// Bytes after the body: the CRC-32.
pub const CHECKSUM_LEN: usize = 4;

/// One kind of table: what its header must say.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame {
    /// The first eight bytes.
    pub magic: [u8; 8],
    /// The one format version read and written.
    pub version: u16,
}

/// A table whose framing checked out, borrowed from the file bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Framed<'a> {
    /// The body bytes (exactly the header's body length).
    pub body: &'a [u8],
    /// The CRC-32 stored in (and verified against) the table.
    pub checksum: u32,
}

/// Why bytes are not a well-framed table. The [`fmt::Display`] text is written to follow the
/// table's name ("weight table truncated: …"), except [`FrameError::BadMagic`]'s, which follows
/// "not a … table: ".
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FrameError {
    /// The bytes end before the header, body or checksum does.
    Truncated {
        /// Bytes the header says the table has (or the header length).
        needed: usize,
        /// Bytes present.
        found: usize,
    },
    /// The first eight bytes are not the table's magic.
    BadMagic {
        /// The first eight bytes found.
        found: [u8; 8],
        /// The table's magic.
        expected: [u8; 8],
    },
    /// The format version is not the one this reader supports.
    UnsupportedVersion {
        /// Version in the header.
        found: u16,
        /// Version this reader supports.
        supported: u16,
    },
    /// Bytes follow the checksum.
    TrailingBytes {
        /// Bytes the header says the table has.
        expected: usize,
        /// Bytes present.
        found: usize,
    },
    /// The stored CRC-32 does not match the bytes.
    ChecksumMismatch {
        /// CRC-32 stored in the table.
        stored: u32,
        /// CRC-32 computed over the table.
        computed: u32,
    },
}

impl fmt::Display for FrameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FrameError::Truncated { needed, found } => {
                write!(f, "truncated: {found} bytes, expected {needed}")
            }
            FrameError::BadMagic { found, expected } => write!(
                f,
                "magic is b\"{}\", expected b\"{}\"",
                found.escape_ascii(),
                expected.escape_ascii()
            ),
            FrameError::UnsupportedVersion { found, supported } => {
                let age = if found > supported { "newer" } else { "older" };
                write!(
                    f,
                    "format version {found} is {age} than the supported version {supported}"
                )
            }
            FrameError::TrailingBytes { expected, found } => write!(
                f,
                "has {found} bytes, the header says {expected}: trailing bytes"
            ),
            FrameError::ChecksumMismatch { stored, computed } => write!(
                f,
                "checksum mismatch: stored {stored:#010x}, computed {computed:#010x}"
            ),
        }
    }
}

impl core::error::Error for FrameError {}

impl Frame {
    /// Checks the framing of `bytes` and returns the body. Checks, in this order: length of the
    /// magic, magic, length of the header, version, total length, checksum.
    pub fn decode<'a>(&self, bytes: &'a [u8]) -> Result<Framed<'a>, FrameError> {
        let found = bytes.len();
        let truncated = |needed| FrameError::Truncated { needed, found };
        let Some(magic) = bytes.first_chunk::<8>() else {
            return Err(truncated(HEADER_LEN));
        };
        if *magic != self.magic {
            return Err(FrameError::BadMagic {
                found: *magic,
                expected: self.magic,
            });
        }
        let Some(header) = bytes.first_chunk::<HEADER_LEN>() else {
            return Err(truncated(HEADER_LEN));
        };
        let version = u16::from_le_bytes([header[8], header[9]]);
        if version != self.version {
            return Err(FrameError::UnsupportedVersion {
                found: version,
                supported: self.version,
            });
        }
        let body_len = u32::from_le_bytes([header[10], header[11], header[12], header[13]]);
        let expected = HEADER_LEN
            .saturating_add(body_len as usize)
            .saturating_add(CHECKSUM_LEN);
        if found < expected {
            return Err(truncated(expected));
        }
        if found > expected {
            return Err(FrameError::TrailingBytes { expected, found });
        }
        let (covered, stored) = bytes.split_at(found - CHECKSUM_LEN);
        let stored = u32::from_le_bytes([stored[0], stored[1], stored[2], stored[3]]);
        let computed = crc32(covered);
        if stored != computed {
            return Err(FrameError::ChecksumMismatch { stored, computed });
        }
        Ok(Framed {
            body: &covered[HEADER_LEN..],
            checksum: stored,
        })
    }

    /// Writes a table at the start of `out` and returns its length, `None` when `out` is too
    /// small. `write_body` gets the space between header and checksum, writes the body at its
    /// start and returns the body's length (`None` when it does not fit).
    pub fn encode(
        &self,
        out: &mut [u8],
        write_body: impl FnOnce(&mut [u8]) -> Option<usize>,
    ) -> Option<usize> {
        let body_space = out.len().checked_sub(HEADER_LEN + CHECKSUM_LEN)?;
        let body_len = write_body(&mut out[HEADER_LEN..HEADER_LEN + body_space])?;
        if body_len > body_space {
            return None;
        }
        let body_len_u32 = u32::try_from(body_len).ok()?;
        out[..8].copy_from_slice(&self.magic);
        out[8..10].copy_from_slice(&self.version.to_le_bytes());
        out[10..HEADER_LEN].copy_from_slice(&body_len_u32.to_le_bytes());
        let end = HEADER_LEN + body_len;
        let crc = crc32(&out[..end]);
        out[end..end + CHECKSUM_LEN].copy_from_slice(&crc.to_le_bytes());
        Some(end + CHECKSUM_LEN)
    }
}

const CRC32_TABLE: [u32; 256] = {
    let mut table = [0u32; 256];
    let mut n = 0;
    while n < 256 {
        let mut c = n as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
            k += 1;
        }
        table[n] = c;
        n += 1;
    }
    table
};

/// CRC-32 (IEEE 802.3 / zlib / PNG: reflected polynomial 0xEDB88320, init and final xor
/// 0xFFFF_FFFF).
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = 0xFFFF_FFFFu32;
    for &b in bytes {
        crc = CRC32_TABLE[((crc ^ b as u32) & 0xFF) as usize] ^ (crc >> 8);
    }
    crc ^ 0xFFFF_FFFF
}

#[cfg(test)]
mod tests {
    use super::*;

    const FRAME: Frame = Frame {
        magic: *b"PSTEST\r\n",
        version: 3,
    };

    fn framed(body: &[u8]) -> std::vec::Vec<u8> {
        let mut out = std::vec![0u8; HEADER_LEN + body.len() + CHECKSUM_LEN];
        let n = FRAME
            .encode(&mut out, |space| {
                space.get_mut(..body.len())?.copy_from_slice(body);
                Some(body.len())
            })
            .unwrap();
        assert_eq!(n, out.len());
        out
    }

    #[test]
    fn crc32_matches_the_standard_check_value() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn encode_writes_the_documented_layout_and_decode_returns_the_body() {
        let bytes = framed(b"body");
        assert_eq!(&bytes[..8], b"PSTEST\r\n");
        assert_eq!(&bytes[8..10], &3u16.to_le_bytes());
        assert_eq!(&bytes[10..14], &4u32.to_le_bytes());
        assert_eq!(&bytes[14..18], b"body");
        let crc = crc32(&bytes[..18]);
        assert_eq!(&bytes[18..], &crc.to_le_bytes());
        let table = FRAME.decode(&bytes).unwrap();
        assert_eq!(table.body, b"body");
        assert_eq!(table.checksum, crc);
        assert!(bytes.as_ptr_range().contains(&table.body.as_ptr()));
    }

    #[test]
    fn encode_refuses_a_small_buffer_or_a_body_that_does_not_fit() {
        assert_eq!(FRAME.encode(&mut [0u8; 17], |_| Some(0)), None);
        assert_eq!(FRAME.encode(&mut [0u8; 18], |_| Some(0)), Some(18));
        assert_eq!(FRAME.encode(&mut [0u8; 18], |_| None), None);
        assert_eq!(FRAME.encode(&mut [0u8; 20], |_| Some(3)), None);
    }

    #[test]
    fn each_framing_fault_has_its_own_error() {
        let bytes = framed(b"body");
        let n = bytes.len();
        let truncated = |needed, found| Err(FrameError::Truncated { needed, found });
        assert_eq!(FRAME.decode(&bytes[..5]), truncated(HEADER_LEN, 5));
        assert_eq!(FRAME.decode(&bytes[..11]), truncated(HEADER_LEN, 11));
        assert_eq!(FRAME.decode(&bytes[..n - 1]), truncated(n, n - 1));
        let mut magic = bytes.clone();
        magic[0] = b'X';
        assert_eq!(
            FRAME.decode(&magic),
            Err(FrameError::BadMagic {
                found: *b"XSTEST\r\n",
                expected: FRAME.magic
            })
        );
        // A wrong magic is reported before a short header.
        assert!(matches!(
            FRAME.decode(&magic[..9]),
            Err(FrameError::BadMagic { .. })
        ));
        let mut version = bytes.clone();
        version[8] = 9;
        assert_eq!(
            FRAME.decode(&version),
            Err(FrameError::UnsupportedVersion {
                found: 9,
                supported: 3
            })
        );
        let mut longer = bytes.clone();
        longer.push(0);
        assert_eq!(
            FRAME.decode(&longer),
            Err(FrameError::TrailingBytes {
                expected: n,
                found: n + 1
            })
        );
        let mut flipped = bytes.clone();
        flipped[15] ^= 1;
        assert_eq!(
            FRAME.decode(&flipped),
            Err(FrameError::ChecksumMismatch {
                stored: crc32(&bytes[..n - 4]),
                computed: crc32(&flipped[..n - 4])
            })
        );
        let mut huge = bytes.clone();
        huge[10..14].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(
            FRAME.decode(&huge),
            Err(FrameError::Truncated { .. })
        ));
    }

    #[test]
    fn messages_name_the_values() {
        let e = FrameError::UnsupportedVersion {
            found: 0,
            supported: 1,
        };
        assert_eq!(
            e.to_string(),
            "format version 0 is older than the supported version 1"
        );
        let e = FrameError::BadMagic {
            found: *b"GIF89a\0\0",
            expected: FRAME.magic,
        };
        assert_eq!(
            e.to_string(),
            "magic is b\"GIF89a\\x00\\x00\", expected b\"PSTEST\\r\\n\""
        );
    }
}
