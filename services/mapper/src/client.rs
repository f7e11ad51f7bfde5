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

/// A live copy of the material map: the whole map once, then each update; on a gap (a missed
/// update, a mapper restart) it re-queries the whole map.
pub struct MapFollower {
    session: Session,
    keys: Keys,
    updates: TypedSubscriber<MaterialMapUpdate>,
    map: MaterialMap,
    requeries: u64,
    timeout: Duration,
}

impl MapFollower {
    /// Subscribes first, then fetches the map, so no update falls between the two. When the
    /// mapper does not answer yet, it starts empty and catches up at the first update.
    pub async fn start(
        session: &Session,
        keys: &Keys,
        timeout: Duration,
    ) -> Result<Self, RuntimeError> {
        let updates = TypedSubscriber::declare(session, &keys.material_map()).await?;
        let mut follower = Self {
            session: session.clone(),
            keys: keys.clone(),
            updates,
            map: MaterialMap::default(),
            requeries: 0,
            timeout,
        };
        follower.requery().await;
        follower.requeries = 0;
        Ok(follower)
    }

    async fn requery(&mut self) {
        match fetch_map(&self.session, &self.keys, self.timeout).await {
            Ok(map) if map.seq >= self.map.seq => {
                self.map = map;
                self.requeries += 1;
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
            }
            Err(err) => tracing::warn!("material map not fetched: {err}"),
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
