//! Parsing enums from their names (`--pace max`, `--speed-unit erpm`): the names live with
//! the library type, the command line only lists them.

/// A name that is none of the accepted ones.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnknownName {
    /// What was given (its first 32 bytes).
    pub given: heapless::String<32>,
    /// What is accepted.
    pub accepted: &'static [&'static str],
}

impl core::fmt::Display for UnknownName {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "'{}' is not one of ", self.given)?;
        for (k, name) in self.accepted.iter().enumerate() {
            if k > 0 {
                f.write_str(", ")?;
            }
            f.write_str(name)?;
        }
        Ok(())
    }
}

impl core::error::Error for UnknownName {}

/// Parses `s` as the value at the same position as its name in `names`.
pub fn by_name<T: Copy>(
    s: &str,
    names: &'static [&'static str],
    values: &[T],
) -> Result<T, UnknownName> {
    names
        .iter()
        .position(|n| *n == s)
        .and_then(|i| values.get(i).copied())
        .ok_or_else(|| {
            let mut given = heapless::String::new();
            for c in s.chars() {
                if given.push(c).is_err() {
                    break;
                }
            }
            UnknownName {
                given,
                accepted: names,
            }
        })
}
