//! Minimal `.npy` (format version 1.0) for little-endian `float32` arrays in C order.
//!
//! Layout: the magic `\x93NUMPY`, version bytes `1, 0`, a little-endian `u16` header length,
//! then the header — a Python dict literal `{'descr': '<f4', 'fortran_order': False, 'shape':
//! (…), }` padded with spaces and terminated by `\n` so that the data starts at a multiple of
//! 64 bytes — then the raw values.

use std::fmt;
use std::io::Write;

const MAGIC: &[u8; 6] = b"\x93NUMPY";
const ALIGN: usize = 64;

/// The header bytes (magic to the final `\n`) of a `<f4` C-order array of `shape`.
pub fn header(shape: &[usize]) -> Vec<u8> {
    let dims = match shape {
        [one] => format!("{one},"),
        _ => shape
            .iter()
            .map(|d| d.to_string())
            .collect::<Vec<_>>()
            .join(", "),
    };
    let mut dict = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({dims}), }}");
    let unpadded = MAGIC.len() + 2 + 2 + dict.len() + 1;
    let padded = unpadded.div_ceil(ALIGN) * ALIGN;
    dict.extend(std::iter::repeat_n(' ', padded - unpadded));
    dict.push('\n');
    let mut out = Vec::with_capacity(padded);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out
}

/// Writes a whole array: header then the values, little-endian.
pub fn write_f32(mut w: impl Write, shape: &[usize], data: &[f32]) -> std::io::Result<()> {
    debug_assert_eq!(shape.iter().product::<usize>(), data.len());
    w.write_all(&header(shape))?;
    let mut buf = Vec::with_capacity(64 * 1024);
    for chunk in data.chunks(16 * 1024) {
        buf.clear();
        for x in chunk {
            buf.extend_from_slice(&x.to_le_bytes());
        }
        w.write_all(&buf)?;
    }
    w.flush()
}

/// Why a `.npy` file was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NpyError {
    /// The file does not start with the `.npy` magic.
    NotNpy,
    /// Only format version 1.0 is read; the file has this one.
    Version(u8, u8),
    /// The header is cut short or not a dict this reader understands (what is wrong).
    Header(String),
    /// The dtype is not `<f4`.
    Dtype(String),
    /// The array is in Fortran order.
    FortranOrder,
    /// The data length does not match the shape (expected, found bytes).
    Length(usize, usize),
}

impl fmt::Display for NpyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NpyError::NotNpy => write!(f, "not a .npy file (bad magic)"),
            NpyError::Version(a, b) => write!(f, ".npy version {a}.{b}; only 1.0 is read"),
            NpyError::Header(why) => write!(f, "bad .npy header: {why}"),
            NpyError::Dtype(d) => write!(f, "dtype {d}, expected '<f4'"),
            NpyError::FortranOrder => write!(f, "Fortran-order array, expected C order"),
            NpyError::Length(want, got) => {
                write!(f, "{got} data bytes, the shape needs {want}")
            }
        }
    }
}

impl core::error::Error for NpyError {}

/// Parses a whole `<f4` C-order `.npy` file: its shape and values.
pub fn read_f32(bytes: &[u8]) -> Result<(Vec<usize>, Vec<f32>), NpyError> {
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        return Err(NpyError::NotNpy);
    }
    if (bytes[6], bytes[7]) != (1, 0) {
        return Err(NpyError::Version(bytes[6], bytes[7]));
    }
    let len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let start = 10 + len;
    let dict = bytes
        .get(10..start)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or_else(|| NpyError::Header("cut short or not UTF-8".into()))?;
    let field = |key: &str| -> Result<&str, NpyError> {
        let at = dict
            .find(&format!("'{key}':"))
            .ok_or_else(|| NpyError::Header(format!("no '{key}'")))?;
        Ok(dict[at + key.len() + 3..].trim_start())
    };
    let descr = field("descr")?;
    let descr = descr
        .strip_prefix('\'')
        .and_then(|d| d.split('\'').next())
        .ok_or_else(|| NpyError::Header("descr is not a string".into()))?;
    if descr != "<f4" {
        return Err(NpyError::Dtype(descr.to_owned()));
    }
    if !field("fortran_order")?.starts_with("False") {
        return Err(NpyError::FortranOrder);
    }
    let shape = field("shape")?;
    let inner = shape
        .strip_prefix('(')
        .and_then(|s| s.split(')').next())
        .ok_or_else(|| NpyError::Header("shape is not a tuple".into()))?;
    let shape = inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|d| {
            d.parse::<usize>()
                .map_err(|_| NpyError::Header(format!("shape entry {d:?}")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let count: usize = shape.iter().product();
    let data = &bytes[start..];
    if data.len() != count * 4 {
        return Err(NpyError::Length(count * 4, data.len()));
    }
    let values = data
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    Ok((shape, values))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn headers_follow_the_numpy_rules() {
        for shape in [
            vec![3],
            vec![2074, 1000, 4],
            vec![1, 1, 1],
            vec![123_456_789, 10, 4],
        ] {
            let h = header(&shape);
            assert_eq!(
                h.len() % 64,
                0,
                "{shape:?}: data must start at a multiple of 64"
            );
            assert_eq!(&h[..8], b"\x93NUMPY\x01\x00");
            let len = u16::from_le_bytes([h[8], h[9]]) as usize;
            assert_eq!(10 + len, h.len());
            assert_eq!(*h.last().unwrap(), b'\n');
            let text = std::str::from_utf8(&h[10..]).unwrap();
            assert!(text.starts_with("{'descr': '<f4', 'fortran_order': False, 'shape': ("));
            assert!(text.trim_end().ends_with('}'));
        }
        assert!(
            std::str::from_utf8(&header(&[3])[10..])
                .unwrap()
                .contains("(3,)")
        );
    }

    #[test]
    fn arrays_round_trip_and_bad_files_are_refused() {
        let data: Vec<f32> = (0..24).map(|x| x as f32 * 0.5 - 3.0).collect();
        let mut bytes = Vec::new();
        write_f32(&mut bytes, &[2, 3, 4], &data).unwrap();
        assert_eq!(read_f32(&bytes).unwrap(), (vec![2, 3, 4], data));
        assert_eq!(
            read_f32(&bytes[..bytes.len() - 1]),
            Err(NpyError::Length(96, 95))
        );
        assert_eq!(read_f32(b"PK\x03\x04 not npy"), Err(NpyError::NotNpy));
        let mut v2 = bytes.clone();
        v2[6] = 2;
        assert_eq!(read_f32(&v2), Err(NpyError::Version(2, 0)));
        let mut be = bytes.clone();
        let at = be.windows(3).position(|w| w == b"<f4").unwrap();
        be[at] = b'>';
        assert_eq!(read_f32(&be), Err(NpyError::Dtype(">f4".into())));
    }
}
