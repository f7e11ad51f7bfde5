use tracing_subscriber::EnvFilter;

/// Logs to stderr with `RUST_LOG`-style filters (default: `info`, zenoh itself at `warn`).
pub fn init_tracing() {
    let filter = EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| EnvFilter::new("info,zenoh=warn,zenoh_transport=warn"));
    // A second init (tests that start several services in one process) keeps the first.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}
