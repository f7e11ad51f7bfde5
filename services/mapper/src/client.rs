//! What other services and the CLI use to talk to the mapper.

use std::time::Duration;

use tapmap_runtime::{
    deliver_until_acked,
    typed::{self, TypedSubscriber},
    CancellationToken, RetryPolicy, RuntimeError, Session,
};
use tapmap_schemas::{Keys, MaterialMap, MaterialMapUpdate, MaterialObservation, ObservationAck};

/// Delivers an observation to the mapper, retrying until it is durably stored.
pub async fn send_observation(
    session: &Session,
    keys: &Keys,
    observation: &MaterialObservation,
    policy: RetryPolicy,
    shutdown: &CancellationToken,
) -> Result<ObservationAck, RuntimeError> {
    let key = keys.observation(observation.tap_id());
    deliver_until_acked(session, &key, observation, policy, shutdown).await
}

/// The whole material map, as the mapper holds it now.
pub async fn fetch_map(
    session: &Session,
    keys: &Keys,
    timeout: Duration,
) -> Result<MaterialMap, RuntimeError> {
    typed::get(session, &keys.material_map(), timeout).await
}

/// The whole material map served on `map_key` (the robot's mapper, or a site's replica).
pub async fn fetch_map_at(
    session: &Session,
    map_key: &str,
    timeout: Duration,
) -> Result<MaterialMap, RuntimeError> {
    typed::get(session, map_key, timeout).await
}

/// A live copy of the material map: the whole map once, then each update; on a gap (a missed
/// update, a mapper restart) it re-queries the whole map.
pub struct MapFollower {
    session: Session,
    map_key: String,
    updates: TypedSubscriber<MaterialMapUpdate>,
    map: MaterialMap,
    requeries: u64,
    timeout: Duration,
    /// A failed fetch is logged once until one succeeds again.
    unreachable: bool,
}

impl MapFollower {
    /// Subscribes first, then fetches the map, so no update falls between the two. When the
    /// mapper does not answer yet, it starts empty and catches up at the first update.
    pub async fn start(
        session: &Session,
        keys: &Keys,
        timeout: Duration,
    ) -> Result<Self, RuntimeError> {
        Self::start_on(session, &keys.material_map(), timeout).await
    }

    /// Follows the map served on `map_key` (the robot's `material/map`, or a site replica's).
    pub async fn start_on(
        session: &Session,
        map_key: &str,
        timeout: Duration,
    ) -> Result<Self, RuntimeError> {
        let updates = TypedSubscriber::declare(session, map_key).await?;
        let mut follower = Self {
            session: session.clone(),
            map_key: map_key.to_string(),
            updates,
            map: MaterialMap::default(),
            requeries: 0,
            timeout,
            unreachable: false,
        };
        follower.requery().await;
        follower.requeries = 0;
        Ok(follower)
    }

    /// Fetches the whole map again (after a link came back, say, when no update may follow to
    /// show the gap). Returns whether the mapper answered.
    pub async fn resync(&mut self) -> bool {
        self.requery().await
    }

    async fn requery(&mut self) -> bool {
        match fetch_map_at(&self.session, &self.map_key, self.timeout).await {
            Ok(map) if map.seq >= self.map.seq => {
                if std::mem::take(&mut self.unreachable) {
                    tracing::info!("material map at {} reachable again", self.map_key);
                }
                self.map = map;
                self.requeries += 1;
                true
            }
            Ok(map) => {
                // A mapper serving less than we saw lost data or is another mapper: say so once.
                tracing::warn!(
                    "the mapper serves seq {} but seq {} was seen",
                    map.seq,
                    self.map.seq
                );
                self.map = map;
                self.requeries += 1;
                true
            }
            Err(err) => {
                if !self.unreachable {
                    tracing::warn!("material map not fetched from {}: {err}", self.map_key);
                    self.unreachable = true;
                }
                false
            }
        }
    }

    /// Waits for the next change and returns the map after it; `None` once the session closed.
    pub async fn next(&mut self) -> Option<&MaterialMap> {
        let update = self.updates.recv().await?.message;
        if !self.map.apply(&update) {
            tracing::debug!(
                "gap: map at seq {}, update {}; re-querying",
                self.map.seq,
                update.seq
            );
            self.requery().await;
            // The update may be newer than the reply (it was in flight); apply it if it follows.
            self.map.apply(&update);
        }
        Some(&self.map)
    }

    pub fn map(&self) -> &MaterialMap {
        &self.map
    }

    /// How many times a gap made it re-query the whole map.
    pub fn requeries(&self) -> u64 {
        self.requeries
    }
}
