use tokio_util::sync::CancellationToken;

/// A token that is cancelled on SIGINT (Ctrl-C) or SIGTERM; services stop cleanly on it.
pub fn shutdown_on_signals() -> CancellationToken {
    let token = CancellationToken::new();
    let trigger = token.clone();
    tokio::spawn(async move {
        let terminate = async {
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(mut signal) => {
                    signal.recv().await;
                }
                Err(err) => {
                    tracing::warn!("cannot listen for SIGTERM ({err}); only Ctrl-C stops this");
                    std::future::pending::<()>().await;
                }
            }
        };
        tokio::select! {
            result = tokio::signal::ctrl_c() => {
                if let Err(err) = result {
                    tracing::warn!("cannot listen for Ctrl-C: {err}");
                    return;
                }
                tracing::info!("interrupted; shutting down");
            }
            _ = terminate => tracing::info!("terminated; shutting down"),
        }
        trigger.cancel();
    });
    token
}
