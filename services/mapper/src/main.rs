//! `tapmap-mapper`: the material map's system of record as a standalone process. (`tapmap
//! service mapper` runs the same code inside the tapmap binary.)

use anyhow::Context;
use clap::Parser;

/// Stores material observations, the occupancy grid and clean audio; serves the material map.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(flatten)]
    common: tapmap_runtime::CommonArgs,
    #[command(flatten)]
    mapper: tapmap_mapper::MapperArgs,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    tapmap_runtime::init_tracing();
    let cli = Cli::parse();
    let (session, keys, shutdown) = tapmap_runtime::start(&cli.common)
        .await
        .context("cannot join the Zenoh network")?;
    tapmap_mapper::run(session.clone(), keys, cli.mapper, shutdown)
        .await
        .context("mapper failed")?;
    session.close().await.ok();
    Ok(())
}
