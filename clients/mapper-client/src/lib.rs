//! What other services and the CLI use to talk to the mapper.

use std::time::Duration;

use tapmap_runtime::{
    deliver_until_acked,
    typed::{self, TypedSubscriber},
    CancellationToken, RetryPolicy, RuntimeError, Session,
};
use tapmap_schemas::{
    Keys, MaterialMap, MaterialMapUpdate, MaterialObservation, ObservationAck, TapId,
};
use zenoh::{
    handlers::FifoChannelHandler,
    pubsub::Subscriber,
    sample::{Sample, SampleKind},
};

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

/// The observation the mapper stored for `tap_id` (the first copy, for a tap sent twice): one
/// small reply, whatever the size of the map. A tap it does not hold is `RuntimeError::Refused`.
pub async fn fetch_observation(
    session: &Session,
    keys: &Keys,
    tap_id: &TapId,
    timeout: Duration,
) -> Result<MaterialObservation, RuntimeError> {
    typed::get(session, &keys.observation(tap_id), timeout).await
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

/// What changed in a [`MapFollower`]'s copy of the map.
#[derive(Debug, Clone, PartialEq)]
pub enum MapChange {
    /// One update, applied in order: a follower of the map takes in just this observation and
    /// these segments.
    Update(Box<MaterialMapUpdate>),
    /// The whole map was fetched again (a gap, a resync, a mapper that came back): read it from
    /// [`MapFollower::map`]. Its `seq` may be lower than before (another mapper, or one that lost
    /// data).
    Whole,
}

/// Something that may change a [`MapFollower`]'s map, from [`MapFollower::event`].
#[derive(Debug)]
pub struct MapEvent(Event);

#[derive(Debug)]
enum Event {
    Update(Box<MaterialMapUpdate>),
    Resync,
    Alive(Box<Sample>),
}

/// A live copy of the material map: the whole map once, then each update; on a gap (a missed
/// update, a mapper restart) it re-queries the whole map, and, when asked to, also every so
/// often ([`MapFollower::resync_every`], to catch up after a link loss that no update shows)
/// and whenever the mapper's liveliness token comes back ([`MapFollower::resync_when_alive`]).
pub struct MapFollower {
    session: Session,
    map_key: String,
    updates: TypedSubscriber<MaterialMapUpdate>,
    map: MaterialMap,
    requeries: u64,
    timeout: Duration,
    /// A failed fetch is logged once until one succeeds again.
    unreachable: bool,
    resync: Option<tokio::time::Interval>,
    alive: Option<Subscriber<FifoChannelHandler<Sample>>>,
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
            resync: None,
            alive: None,
        };
        follower.requery().await;
        follower.requeries = 0;
        Ok(follower)
    }

    /// Also fetches the whole map every `period` (at least 100 ms).
    pub fn resync_every(mut self, period: Duration) -> Self {
        let period = period.max(Duration::from_millis(100));
        let mut interval = tokio::time::interval_at(tokio::time::Instant::now() + period, period);
        interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        self.resync = Some(interval);
        self
    }

    /// Also fetches the whole map whenever the liveliness token `alive_key` (the mapper's, say)
    /// appears, and once now if it is there already.
    pub async fn resync_when_alive(mut self, alive_key: &str) -> Result<Self, RuntimeError> {
        let subscriber = self
            .session
            .liveliness()
            .declare_subscriber(alive_key.to_string())
            // A token already there counts as coming back: nothing falls between the first
            // fetch and this subscription.
            .history(true)
            .await?;
        self.alive = Some(subscriber);
        Ok(self)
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

    /// A resync that found the map changed is [`MapChange::Whole`]; one that found it as it was
    /// is no change.
    async fn resync_changed(&mut self) -> Option<MapChange> {
        let before = (self.map.seq, self.map.observations.len());
        let answered = self.requery().await;
        let after = (self.map.seq, self.map.observations.len());
        (answered && after != before).then_some(MapChange::Whole)
    }

    /// Waits for the next thing that may change the map: an update, a resync tick, the
    /// mapper's token. Cancel-safe (nothing is lost when another branch of a `select!` wins);
    /// pass what it returns to [`MapFollower::handle`]. `None` once the session closed.
    pub async fn event(&mut self) -> Option<MapEvent> {
        let resync = async {
            match self.resync.as_mut() {
                Some(interval) => {
                    interval.tick().await;
                }
                None => std::future::pending().await,
            }
        };
        let alive = async {
            match &self.alive {
                Some(subscriber) => subscriber.recv_async().await.ok(),
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            received = self.updates.recv() => {
                received.map(|received| MapEvent(Event::Update(Box::new(received.message))))
            }
            () = resync => Some(MapEvent(Event::Resync)),
            Some(sample) = alive => Some(MapEvent(Event::Alive(Box::new(sample)))),
        }
    }

    /// Applies `event` to the map (fetching it whole after a gap, at a resync tick, when the
    /// mapper comes back) and says what changed, if anything.
    pub async fn handle(&mut self, event: MapEvent) -> Option<MapChange> {
        match event.0 {
            Event::Update(update) => {
                let held = self.map.seq;
                if self.map.apply(&update) {
                    // Applied, or one already held (sent before the first fetch answered).
                    return (self.map.seq != held).then_some(MapChange::Update(update));
                }
                tracing::debug!(
                    "gap: map at seq {}, update {}; re-querying",
                    self.map.seq,
                    update.seq
                );
                self.requery().await;
                // The update may be newer than the reply (it was in flight); apply it if it
                // follows.
                self.map.apply(&update);
                Some(MapChange::Whole)
            }
            Event::Resync => self.resync_changed().await,
            Event::Alive(sample) if sample.kind() == SampleKind::Put => {
                tracing::info!("{} is alive: catching up", sample.key_expr());
                self.resync_changed().await
            }
            Event::Alive(_) => None,
        }
    }

    /// Waits for the next change to the map; `None` once the session closed. Not cancel-safe
    /// (a fetch may be under way): in a `select!` loop use [`MapFollower::event`] and
    /// [`MapFollower::handle`] instead.
    pub async fn next_change(&mut self) -> Option<MapChange> {
        loop {
            let event = self.event().await?;
            if let Some(change) = self.handle(event).await {
                return Some(change);
            }
        }
    }

    /// Waits for the next change and returns the map after it; `None` once the session closed.
    pub async fn next(&mut self) -> Option<&MaterialMap> {
        self.next_change().await?;
        Some(&self.map)
    }

    pub fn map(&self) -> &MaterialMap {
        &self.map
    }

    /// How many times a gap or a resync made it fetch the whole map.
    pub fn requeries(&self) -> u64 {
        self.requeries
    }
}
