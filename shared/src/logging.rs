//! One log set-up for every pushsense binary (feature `logging`).

/// Sends `tracing` events to stderr, filtered by `RUST_LOG` when it is set and valid, else at
/// `default_level` (e.g. `"info"`). Call once, first thing in `main`.
pub fn init(default_level: &str) {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_level)),
        )
        .with_writer(std::io::stderr)
        .init();
}
