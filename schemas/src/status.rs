use serde::{Deserialize, Serialize};

use crate::codec::{Message, MessageKind};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ServiceState {
    Starting,
    Ready,
    /// Running, but something it depends on is missing or failing (see `detail`).
    Degraded,
    Stopping,
}

/// A named count a service reports (observations stored, clips dropped, ...).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counter {
    pub name: String,
    pub value: u64,
}

/// What a service says about itself on `status/<service>`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ServiceStatus {
    pub service: String,
    pub pid: u32,
    pub state: ServiceState,
    /// Wall-clock time of the report, nanoseconds since the UNIX epoch.
    pub stamp_ns: u64,
    pub detail: String,
    pub counters: Vec<Counter>,
}

impl Message for ServiceStatus {
    const KIND: MessageKind = MessageKind::ServiceStatus;
}
