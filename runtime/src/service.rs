use std::{
    sync::{Arc, Mutex},
    time::Duration,
};

use tapmap_schemas::{Counter, Keys, Message, ServiceState, ServiceStatus};
use tokio_util::sync::CancellationToken;
use zenoh::{liveliness::LivelinessToken, Session};

use crate::{
    typed::{self, TypedPublisher, TypedQueryable},
    wall_clock_ns, RuntimeError,
};

/// A service's presence on the network: its liveliness token under `alive/<service>` and its
/// [`ServiceStatus`], published on change and answered on `status/<service>`.
///
/// Declare it once the service is ready to serve: the token is how others (the launcher's
/// `tapmap status`, tests) know it is up.
pub struct StatusReporter {
    status: Arc<Mutex<ServiceStatus>>,
    publisher: TypedPublisher<ServiceStatus>,
    _token: LivelinessToken,
    answering: tokio::task::JoinHandle<()>,
}

impl StatusReporter {
    pub async fn start(
        session: &Session,
        keys: &Keys,
        service: &str,
    ) -> Result<Self, RuntimeError> {
        let status_key = keys.status(service)?;
        let status = Arc::new(Mutex::new(ServiceStatus {
            service: service.to_string(),
            pid: std::process::id(),
            state: ServiceState::Ready,
            stamp_ns: wall_clock_ns(),
            detail: String::new(),
            counters: Vec::new(),
        }));
        let publisher = TypedPublisher::declare(session, &status_key).await?;
        let queryable = TypedQueryable::declare(session, &status_key).await?;
        let shared = Arc::clone(&status);
        let answering = tokio::spawn(async move {
            while let Some(query) = queryable.recv().await {
                let current = lock(&shared).clone();
                if let Err(err) = query.reply(&current).await {
                    tracing::debug!("status reply failed: {err}");
                }
            }
        });
        let token = session
            .liveliness()
            .declare_token(keys.alive(service)?)
            .await?;
        let reporter = Self {
            status,
            publisher,
            _token: token,
            answering,
        };
        reporter.publish().await;
        Ok(reporter)
    }

    /// Sets the state and its explanation, and publishes the change.
    pub async fn set_state(&self, state: ServiceState, detail: impl Into<String>) {
        {
            let mut status = lock(&self.status);
            status.state = state;
            status.detail = detail.into();
        }
        self.publish().await;
    }

    /// Sets a counter (published with the next report, answered at once on query).
    pub fn set_counter(&self, name: &str, value: u64) {
        let mut status = lock(&self.status);
        match status.counters.iter_mut().find(|c| c.name == name) {
            Some(counter) => counter.value = value,
            None => status.counters.push(Counter {
                name: name.to_string(),
                value,
            }),
        }
    }

    pub fn snapshot(&self) -> ServiceStatus {
        lock(&self.status).clone()
    }

    /// Publishes the current status.
    pub async fn publish(&self) {
        let status = {
            let mut status = lock(&self.status);
            status.stamp_ns = wall_clock_ns();
            status.clone()
        };
        if let Err(err) = self.publisher.put(&status).await {
            tracing::debug!("status publish failed: {err}");
        }
    }
}

impl Drop for StatusReporter {
    fn drop(&mut self) {
        self.answering.abort();
    }
}

fn lock(status: &Mutex<ServiceStatus>) -> std::sync::MutexGuard<'_, ServiceStatus> {
    // A panic while holding the lock leaves plain data behind; keep serving it.
    status
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// How a sender retries until its receiver acknowledges.
#[derive(Debug, Clone, Copy)]
pub struct RetryPolicy {
    /// How long one attempt waits for the acknowledgement.
    pub attempt_timeout: Duration,
    pub initial_backoff: Duration,
    pub max_backoff: Duration,
}

impl Default for RetryPolicy {
    fn default() -> Self {
        Self {
            attempt_timeout: Duration::from_secs(3),
            initial_backoff: Duration::from_millis(100),
            max_backoff: Duration::from_secs(2),
        }
    }
}

/// Delivers `message` as the payload of a query on `key` and waits for the acknowledgement
/// `A`, retrying with exponential backoff until one arrives or `shutdown` fires.
///
/// This is how observations reach the mapper: the mapper replies only after the observation is
/// committed to its database, so an acknowledged message is durable, and one sent while the
/// mapper is down is delivered when it is back. Receivers must be idempotent (the mapper is, by
/// tap id), since an acknowledgement lost on the way back causes a resend. A refusal (the
/// receiver decoded the message and found it invalid) is returned at once: resending would not
/// change the answer.
pub async fn deliver_until_acked<M: Message, A: Message>(
    session: &Session,
    key: &str,
    message: &M,
    policy: RetryPolicy,
    shutdown: &CancellationToken,
) -> Result<A, RuntimeError> {
    let mut backoff = policy.initial_backoff;
    let mut attempts = 0u32;
    loop {
        attempts += 1;
        let attempt = typed::query::<M, A>(session, key, Some(message), policy.attempt_timeout);
        let result = tokio::select! {
            result = attempt => result,
            _ = shutdown.cancelled() => return Err(RuntimeError::Cancelled),
        };
        match result {
            Ok(ack) => {
                if attempts > 1 {
                    tracing::info!("{key}: acknowledged after {attempts} attempts");
                }
                return Ok(ack);
            }
            Err(err @ RuntimeError::Refused { .. }) => return Err(err),
            Err(err) => {
                if attempts == 1 {
                    tracing::warn!("{err}; retrying until acknowledged");
                } else {
                    tracing::debug!("attempt {attempts}: {err}");
                }
            }
        }
        tokio::select! {
            _ = tokio::time::sleep(backoff) => {}
            _ = shutdown.cancelled() => return Err(RuntimeError::Cancelled),
        }
        backoff = (backoff * 2).min(policy.max_backoff);
    }
}
