//! Plumbing every tapmap service shares, so a service's `main.rs` stays a few lines:
//! parse [`CommonArgs`], [`init_tracing`], [`open_session`], wait on [`shutdown_on_signals`],
//! and hand the session to the service's `run`.
//!
//! The [`typed`] helpers put tapmap's schemas on Zenoh: no service handles raw bytes, every
//! large payload goes reliable with blocking congestion control, and a malformed message is
//! logged once and dropped instead of killing the receiver.

mod args;
mod error;
pub mod inbox;
mod service;
mod session;
mod shutdown;
pub mod stage;
mod telemetry;
pub mod testing;
pub mod typed;

pub use args::{CommonArgs, Mode};
pub use error::RuntimeError;
pub use inbox::{Delivery, Inbox, PassedOn};
pub use service::{deliver_until_acked, RetryPolicy, StatusReporter};
pub use session::{open_session, zenoh_config};
pub use shutdown::shutdown_on_signals;
pub use stage::{run_stage, Stage, Work};
pub use telemetry::{init_tracing, init_tracing_for_command};

pub use tokio_util::sync::CancellationToken;
pub use zenoh::Session;

/// Opens the session `args` describe and arms the signal handlers: what every service's
/// `main` does before calling its `run`.
pub async fn start(
    args: &CommonArgs,
) -> Result<(Session, tapmap_schemas::Keys, CancellationToken), RuntimeError> {
    let keys = args.keys()?;
    let shutdown = shutdown_on_signals();
    let session = open_session(args).await?;
    Ok((session, keys, shutdown))
}

/// Nanoseconds since the UNIX epoch, for stamps of wall-clock events.
/// A timer for a service's periodic work: the first tick at once, then every `period`; a tick
/// missed while the loop was busy is delayed, not made up in a burst.
pub fn ticker(period: std::time::Duration) -> tokio::time::Interval {
    let mut interval = tokio::time::interval(period);
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    interval
}

/// A TCP port on 127.0.0.1 that was free a moment ago.
pub fn free_loopback_port() -> std::io::Result<u16> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(listener.local_addr()?.port())
}

pub fn wall_clock_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}
