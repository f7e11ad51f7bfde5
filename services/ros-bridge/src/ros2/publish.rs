//! Publishing into the robot's ROS 2 graph as an rmw_zenoh publisher does: a publisher token,
//! rmw_zenoh's attachment on every sample, and for a transient-local topic zenoh-ext's advanced
//! publisher with a cache and sample-miss heartbeats, so a subscriber that joins later (RViz
//! opened after the mission started) gets the last message.

use std::{marker::PhantomData, time::Duration};

use tapmap_runtime::{wall_clock_ns, RuntimeError, Session};
use zenoh::qos::{CongestionControl, Reliability};
use zenoh_ext::{AdvancedPublisher, AdvancedPublisherBuilderExt, CacheConfig, MissDetectionConfig};

use super::{
    graph::{EntityKind, Qos, TopicName},
    msgs::Ros2Type,
    node::GraphPresence,
    wire::{self, Attachment},
};
use crate::BridgeError;

/// rmw_zenoh's period for a reliable transient-local publisher's sporadic heartbeat.
const HEARTBEAT: Duration = Duration::from_millis(500);

/// A reliable, transient-local, depth-1 publisher of `T`. It blocks rather than drops under
/// congestion: a large map must arrive whole (rmw_zenoh #543, #696).
pub(crate) struct LatchedPublisher<T> {
    publisher: AdvancedPublisher<'static>,
    gid: [u8; 16],
    sequence_number: i64,
    topic: String,
    _type: PhantomData<T>,
}

impl<T: Ros2Type> LatchedPublisher<T> {
    pub(crate) async fn declare(
        ros: &Session,
        graph: &mut GraphPresence,
        domain: u32,
        topic: &str,
    ) -> Result<Self, BridgeError> {
        let key = wire::topic_key::<T>(domain, topic)
            .map_err(|e| BridgeError::Args(format!("{topic}: {e}")))?;
        let publisher = ros
            .declare_publisher(key)
            .reliability(Reliability::Reliable)
            .congestion_control(CongestionControl::Block)
            .cache(CacheConfig::default().max_samples(1))
            .sample_miss_detection(MissDetectionConfig::default().sporadic_heartbeat(HEARTBEAT))
            .publisher_detection()
            .await
            .map_err(RuntimeError::from)?;
        let gid = graph
            .announce(
                EntityKind::Publisher,
                &TopicName::of::<T>(topic, Qos::latched(1)),
            )
            .await?;
        Ok(Self {
            publisher,
            gid,
            sequence_number: 0,
            topic: topic.to_string(),
            _type: PhantomData,
        })
    }

    pub(crate) fn topic(&self) -> &str {
        &self.topic
    }

    /// Puts a payload [`wire::encode`] made of a `T`.
    pub(crate) async fn put_encoded(&mut self, payload: Vec<u8>) -> Result<(), RuntimeError> {
        self.sequence_number += 1;
        let attachment = Attachment {
            sequence_number: self.sequence_number,
            source_timestamp_ns: wall_clock_ns().min(i64::MAX as u64) as i64,
            source_gid: self.gid,
        };
        self.publisher
            .put(payload)
            .attachment(attachment.to_bytes().to_vec())
            .await
            .map_err(RuntimeError::from)
    }
}
