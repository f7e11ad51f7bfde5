//! `tapmap record --out FILE.mcap`: records a running deployment (`tapmap up`, a robot) into
//! an MCAP file of Foxglove channels, the same ones `tapmap mission` writes as mission.mcap.

use std::{net::SocketAddr, path::PathBuf, time::Duration};

use anyhow::{bail, Context};
use tapmap_runtime::CommonArgs;

#[derive(Debug, Clone, clap::Args)]
pub struct RecordArgs {
    /// The MCAP file to write (refused if it exists).
    #[arg(long, value_name = "FILE.mcap")]
    pub out: PathBuf,
    /// Stop after this many seconds (wall clock); without it, record until Ctrl-C.
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Also serve the channels live to Foxglove on this address (ws://HOST:PORT).
    #[arg(long, value_name = "HOST:PORT")]
    pub ws_listen: Option<SocketAddr>,
}

pub async fn run(args: &RecordArgs, common: &CommonArgs) -> anyhow::Result<()> {
    if let Some(seconds) = args.duration_s {
        if !(seconds.is_finite() && seconds > 0.0) {
            bail!("--duration-s must be a positive number of seconds");
        }
    }
    let (session, keys, shutdown) = tapmap_runtime::start(common)
        .await
        .context("cannot join the Zenoh network (is `tapmap up` running?)")?;
    if let Some(seconds) = args.duration_s {
        let stop = shutdown.clone();
        tokio::spawn(async move {
            tokio::time::sleep(Duration::from_secs_f64(seconds)).await;
            stop.cancel();
        });
    }
    let foxglove = tapmap_foxglove::FoxgloveArgs {
        ws_listen: args
            .ws_listen
            .unwrap_or_else(|| SocketAddr::from(([127, 0, 0, 1], 0))),
        no_server: args.ws_listen.is_none(),
        mcap: Some(args.out.clone()),
        grid_period_s: 1.0,
        scan_period_s: 0.2,
    };
    eprintln!(
        "record: robot {} into {} (Ctrl-C to stop)",
        keys.robot_id(),
        args.out.display()
    );
    let result = tapmap_foxglove::record(session.clone(), keys, foxglove, shutdown).await;
    session.close().await.ok();
    result.with_context(|| format!("recording into {} failed", args.out.display()))?;
    eprintln!("record: {} written", args.out.display());
    Ok(())
}
