//! Command-line pieces every pushsense binary shares (feature `cli`): the iceoryx2 endpoint
//! arguments, a value parser for library enums that parse by name (library types do not
//! derive clap traits; they implement `FromStr` and list their names), and SIGINT/SIGTERM as
//! a stop flag for jobs outside iceoryx2's wait.

use std::str::FromStr;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::builder::{PossibleValuesParser, TypedValueParser};

use crate::service::{DEFAULT_DOMAIN, DriveId};
#[cfg(test)]
use crate::{UnknownName, by_name};

/// `--domain` and `--drive`: where a process's services live.
#[derive(Debug, Clone, clap::Args)]
pub struct Endpoint {
    /// iceoryx2 domain (separates parallel instances and tests).
    #[arg(long, default_value = DEFAULT_DOMAIN)]
    pub domain: String,
    /// Drive id used in the service names.
    #[arg(long, default_value = DriveId::DEFAULT)]
    pub drive: DriveId,
}

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_stop_signal(_: libc::c_int) {
    STOP.store(true, Ordering::Relaxed);
}

/// Routes SIGINT and SIGTERM to the flag it returns, so that a job polling it (a dataset
/// being generated) stops and cleans up its temporary directory.
pub fn stop_on_signals() -> &'static AtomicBool {
    let handler = on_stop_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
    }
    &STOP
}

/// A clap value parser for a type that parses from one of `names` (shown in `--help`).
pub fn named<T>(names: &'static [&'static str]) -> impl TypedValueParser<Value = T>
where
    T: FromStr + Clone + Send + Sync + 'static,
    T::Err: core::error::Error + Send + Sync + 'static,
{
    PossibleValuesParser::new(names).try_map(|s| s.parse::<T>())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Clone, Copy, PartialEq)]
    enum Colour {
        Red,
        Green,
    }

    impl FromStr for Colour {
        type Err = UnknownName;
        fn from_str(s: &str) -> Result<Self, UnknownName> {
            by_name(s, &["red", "green"], &[Colour::Red, Colour::Green])
        }
    }

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        endpoint: Endpoint,
        #[arg(long, value_parser = named::<Colour>(&["red", "green"]))]
        colour: Colour,
    }

    #[test]
    fn names_parse_and_unknown_ones_are_refused_listing_the_choices() {
        let cli = Cli::try_parse_from(["x", "--colour", "green"]).unwrap();
        assert_eq!(cli.colour, Colour::Green);
        assert_eq!(cli.endpoint.domain, DEFAULT_DOMAIN);
        assert_eq!(cli.endpoint.drive.as_str(), DriveId::DEFAULT);
        let err = Cli::try_parse_from(["x", "--colour", "blue"])
            .unwrap_err()
            .to_string();
        assert!(err.contains("red") && err.contains("green"), "{err}");
        assert!(Cli::try_parse_from(["x", "--colour", "red", "--drive", "a/b"]).is_err());
        assert_eq!(
            by_name("blue", &["red"], &[Colour::Red])
                .unwrap_err()
                .to_string(),
            "'blue' is not one of red"
        );
    }
}
