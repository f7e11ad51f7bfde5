use tracing_subscriber::EnvFilter;

/// Logs to stderr with `RUST_LOG`-style filters (default: `info`, zenoh itself at `warn`).
pub fn init_tracing() {
    init_tracing_with("info,zenoh=warn,zenoh_transport=warn");
}

/// For a one-shot command (`status`, `map`): Zenoh's own transport warnings are not shown
/// (the command's error says what went wrong); `RUST_LOG` still overrides.
pub fn init_tracing_for_command() {
    init_tracing_with("info,zenoh=error,zenoh_transport=off,zenoh_link_tcp=off");
}

fn init_tracing_with(default_filter: &str) {
    let filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default_filter));
    // A second init (tests that start several services in one process) keeps the first.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}
