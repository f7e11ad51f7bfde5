//! Loopback Zenoh networks for in-process tests: a router on a free port and clients of it,
//! multicast off, so tests on a shared machine never see each other.

use crate::{open_session, CommonArgs, Mode, RuntimeError};

/// A TCP port on 127.0.0.1 that was free a moment ago (0, which nothing can connect to, when
/// none could be had).
pub fn free_loopback_port() -> u16 {
    crate::free_loopback_port().unwrap_or(0)
}

/// A router session listening on a free loopback port, and the endpoint to connect to it.
pub async fn loopback_router() -> Result<(zenoh::Session, String), RuntimeError> {
    // A port can be taken between probing and binding; try a few.
    let mut last_error = None;
    for _ in 0..5 {
        let endpoint = format!("tcp/127.0.0.1:{}", free_loopback_port());
        let args = CommonArgs {
            mode: Mode::Router,
            listen: vec![endpoint.clone()],
            ..CommonArgs::client_of(&endpoint, "test")
        };
        let args = CommonArgs {
            connect: vec![],
            ..args
        };
        match open_session(&args).await {
            Ok(session) => return Ok((session, endpoint)),
            Err(err) => last_error = Some(err),
        }
    }
    Err(last_error.unwrap_or(RuntimeError::Config("no free port".into())))
}

/// A client session of the router at `endpoint`.
pub async fn loopback_client(endpoint: &str) -> Result<zenoh::Session, RuntimeError> {
    open_session(&CommonArgs::client_of(endpoint, "test")).await
}

/// Waits until a liveliness token matching `key` is visible, polling every 20 ms; false when
/// `timeout` passes first.
pub async fn wait_until_alive(
    session: &zenoh::Session,
    key: &str,
    timeout: std::time::Duration,
) -> bool {
    let poll = async {
        loop {
            if let Ok(replies) = session.liveliness().get(key.to_string()).await {
                if replies.recv_async().await.is_ok() {
                    return;
                }
            }
            tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        }
    };
    tokio::time::timeout(timeout, poll).await.is_ok()
}
