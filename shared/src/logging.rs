//! One log set-up for every pushsense binary (feature `logging`).

use std::ffi::OsStr;
use std::io::IsTerminal;

/// Sends `tracing` events to stderr, filtered by `RUST_LOG` when it is set and valid, else at
/// `default_level` (e.g. `"info"`). Colour (ANSI escapes) only when stderr is a terminal and
/// `NO_COLOR` is unset or empty, so journald, log files, pipes and CI get plain text. Call
/// once, first thing in `main`.
pub fn init(default_level: &str) {
    let colour = use_colour(
        std::io::stderr().is_terminal(),
        std::env::var_os("NO_COLOR").as_deref(),
    );
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_level)),
        )
        .with_writer(std::io::stderr)
        .with_ansi(colour)
        .init();
}

/// Whether to colour the log: on a terminal, unless `NO_COLOR` is set to a non-empty value
/// (<https://no-color.org>).
pub fn use_colour(stderr_is_terminal: bool, no_color: Option<&OsStr>) -> bool {
    stderr_is_terminal && no_color.is_none_or(OsStr::is_empty)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_only_on_a_terminal_without_no_color() {
        assert!(use_colour(true, None));
        assert!(use_colour(true, Some(OsStr::new(""))));
        assert!(!use_colour(true, Some(OsStr::new("1"))));
        assert!(!use_colour(false, None));
        assert!(!use_colour(false, Some(OsStr::new(""))));
    }
}
