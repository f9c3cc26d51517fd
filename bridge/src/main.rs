//! `pushsense-bridge`: publishes samples from real drives and recorded logs on the same
//! iceoryx2 services as drive-sim. (Being built: issue 7.)

use clap::Parser;

/// pushsense bridge: real drives and recorded logs onto the runtime's sample service.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {}

fn main() -> anyhow::Result<()> {
    let _cli = Cli::parse();
    anyhow::bail!("no source given: the replay and CAN sources are not built yet (issue 7)")
}
