//! The typed helpers between two real Zenoh sessions on loopback (router + client, multicast off).

use std::time::Duration;

use tapmap_runtime::{
    deliver_until_acked,
    testing::{loopback_client, loopback_router},
    typed::{self, TypedPublisher, TypedQueryable, TypedSubscriber},
    CancellationToken, RetryPolicy, RuntimeError, StatusReporter,
};
use tapmap_schemas::{Keys, NavCancel, NavGoal, OccupancyGrid, Pose2D, ServiceStatus};

const WAIT: Duration = Duration::from_secs(20);

async fn with_timeout<T>(future: impl std::future::Future<Output = T>) -> T {
    tokio::time::timeout(WAIT, future).await.expect("timed out")
}

/// Publishes until the subscriber has seen something: a new subscription takes a moment to
/// propagate through the router, and tests must wait on a condition, not a sleep.
async fn until_received<M: tapmap_schemas::Message + Clone>(
    publisher: &TypedPublisher<M>,
    subscriber: &TypedSubscriber<M>,
    message: &M,
) -> tapmap_runtime::typed::Received<M> {
    with_timeout(async {
        loop {
            publisher.put(message).await.unwrap();
            if let Ok(Some(received)) =
                tokio::time::timeout(Duration::from_millis(200), subscriber.recv()).await
            {
                return received;
            }
        }
    })
    .await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_16_mb_grid_arrives_whole_and_bad_bytes_are_skipped() {
    let (router, endpoint) = loopback_router().await.unwrap();
    let client = loopback_client(&endpoint).await.unwrap();
    let keys = Keys::new("t1").unwrap();
    let subscriber = TypedSubscriber::<OccupancyGrid>::declare(&router, &keys.occupancy())
        .await
        .unwrap();
    let publisher = TypedPublisher::declare(&client, &keys.occupancy())
        .await
        .unwrap();

    let small = OccupancyGrid::unknown(1, 0.05, 4, 4, Pose2D::default());
    until_received(&publisher, &subscriber, &small).await;
    // Drain the warm-up copies.
    while let Ok(Some(_)) =
        tokio::time::timeout(Duration::from_millis(300), subscriber.recv()).await
    {}

    // Garbage on the key is logged and skipped; the next good message still comes through.
    client.put(keys.occupancy(), vec![1u8, 2, 3]).await.unwrap();
    let side = 4000;
    let cells: Vec<i8> = (0..side * side).map(|i| (i % 101) as i8).collect();
    let big =
        OccupancyGrid::new(2, 0.05, side as u32, side as u32, Pose2D::default(), cells).unwrap();
    publisher.put(&big).await.unwrap();
    let received = with_timeout(subscriber.recv()).await.unwrap();
    assert_eq!(received.key, keys.occupancy());
    assert_eq!(received.message, big);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn queries_reply_refuse_and_time_out() {
    let (router, endpoint) = loopback_router().await.unwrap();
    let client = loopback_client(&endpoint).await.unwrap();
    let keys = Keys::new("t2").unwrap();
    let queryable = TypedQueryable::declare(&router, &keys.nav_goal())
        .await
        .unwrap();
    tokio::spawn(async move {
        while let Some(query) = queryable.recv().await {
            match query.payload::<NavGoal>() {
                Some(Ok(goal)) => query
                    .reply(&NavCancel {
                        goal_id: goal.goal_id,
                    })
                    .await
                    .unwrap(),
                Some(Err(err)) => query.refuse(&err.to_string()).await.unwrap(),
                None => query.refuse("no goal").await.unwrap(),
            }
        }
    });
    let goal = NavGoal {
        goal_id: 77,
        stamp_ns: 0,
        target: Pose2D::new(1.0, 2.0, 0.5),
        position_tolerance_m: 0.1,
        yaw_tolerance_rad: 0.1,
    };
    // The queryable's declaration reaches the client shortly; deliver_until_acked waits for it.
    let shutdown = CancellationToken::new();
    let ack: NavCancel = with_timeout(deliver_until_acked(
        &client,
        &keys.nav_goal(),
        &goal,
        RetryPolicy::default(),
        &shutdown,
    ))
    .await
    .unwrap();
    assert_eq!(ack.goal_id, 77);

    let refused = typed::get::<NavCancel>(&client, &keys.nav_goal(), WAIT).await;
    assert!(
        matches!(refused, Err(RuntimeError::Refused { ref reason, .. }) if reason == "no goal"),
        "{refused:?}"
    );
    // A refusal is final: delivery does not retry it forever.
    let bad = NavGoal {
        position_tolerance_m: -1.0,
        ..goal
    };
    let refused = deliver_until_acked::<_, NavCancel>(
        &client,
        &keys.nav_goal(),
        &bad,
        RetryPolicy::default(),
        &shutdown,
    )
    .await;
    assert!(
        matches!(refused, Err(RuntimeError::Refused { .. })),
        "{refused:?}"
    );

    let nobody =
        typed::get::<NavCancel>(&client, &keys.nav_status(), Duration::from_millis(300)).await;
    assert!(
        matches!(nobody, Err(RuntimeError::NoReply { .. })),
        "{nobody:?}"
    );
    // Delivery to nobody gives up only when told to.
    let cancel = CancellationToken::new();
    let trigger = cancel.clone();
    tokio::spawn(async move {
        tokio::time::sleep(Duration::from_millis(500)).await;
        trigger.cancel();
    });
    let policy = RetryPolicy {
        attempt_timeout: Duration::from_millis(100),
        ..RetryPolicy::default()
    };
    let cancelled =
        deliver_until_acked::<_, NavCancel>(&client, &keys.nav_status(), &goal, policy, &cancel)
            .await;
    assert!(
        matches!(cancelled, Err(RuntimeError::Cancelled)),
        "{cancelled:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_service_is_alive_and_reports_its_status() {
    let (router, endpoint) = loopback_router().await.unwrap();
    let client = loopback_client(&endpoint).await.unwrap();
    let keys = Keys::new("t3").unwrap();
    let reporter = StatusReporter::start(&client, &keys, "probe")
        .await
        .unwrap();
    reporter.set_counter("taps", 5);
    let alive = with_timeout(async {
        loop {
            let replies = router.liveliness().get(keys.alive_all()).await.unwrap();
            let mut names = Vec::new();
            while let Ok(reply) = replies.recv_async().await {
                if let Ok(sample) = reply.result() {
                    names.push(Keys::last_segment(sample.key_expr().as_str()).to_string());
                }
            }
            if !names.is_empty() {
                return names;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await;
    assert_eq!(alive, vec!["probe".to_string()]);
    let status: ServiceStatus = typed::get(&router, &keys.status("probe").unwrap(), WAIT)
        .await
        .unwrap();
    assert_eq!(status.pid, std::process::id());
    assert_eq!(status.counters[0].value, 5);
    // Asked for JSON (a client in another language), it answers the same status as JSON.
    let json_key = format!("{}?format=json", keys.status("probe").unwrap());
    let replies = router.get(json_key.as_str()).await.unwrap();
    let reply = with_timeout(replies.recv_async()).await.unwrap();
    let sample = reply.result().expect("a JSON reply, not an error");
    assert_eq!(sample.encoding(), &zenoh::bytes::Encoding::APPLICATION_JSON);
    let json: serde_json::Value = serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
    assert_eq!(json["service"], "probe");
    assert_eq!(json["pid"], std::process::id());
    assert_eq!(json["counters"][0]["name"], "taps");
    assert_eq!(json["counters"][0]["value"], 5);
    // A format nobody speaks is refused, saying what is spoken.
    let bad_key = format!("{}?format=xml", keys.status("probe").unwrap());
    let replies = router.get(bad_key.as_str()).await.unwrap();
    let reply = with_timeout(replies.recv_async()).await.unwrap();
    let refusal = reply.result().expect_err("xml is refused");
    let reason = refusal.payload().try_to_string().unwrap().to_string();
    assert!(reason.contains("format=json"), "{reason}");
    drop(reporter);
    // The token goes with the reporter.
    with_timeout(async {
        loop {
            let replies = router.liveliness().get(keys.alive_all()).await.unwrap();
            if replies.recv_async().await.is_err() {
                return;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_slow_receiver_is_retried_not_taken_for_a_refusal() {
    let (router, endpoint) = loopback_router().await.unwrap();
    let client = loopback_client(&endpoint).await.unwrap();
    let keys = Keys::new("t4").unwrap();
    let queryable = TypedQueryable::declare(&router, &keys.nav_goal())
        .await
        .unwrap();
    tokio::spawn(async move {
        let mut first = true;
        while let Some(query) = queryable.recv().await {
            if first {
                // Too slow for the first attempt: the querier gets zenoh's own "Timeout" error.
                first = false;
                let late = tokio::spawn(async move {
                    tokio::time::sleep(Duration::from_millis(800)).await;
                    let _ = query.reply(&NavCancel { goal_id: 0 }).await;
                });
                drop(late);
                continue;
            }
            query.reply(&NavCancel { goal_id: 9 }).await.unwrap();
        }
    });
    let goal = NavGoal {
        goal_id: 9,
        stamp_ns: 0,
        target: Pose2D::new(0.0, 0.0, 0.0),
        position_tolerance_m: 0.1,
        yaw_tolerance_rad: 0.1,
    };
    let shutdown = CancellationToken::new();
    let policy = RetryPolicy {
        attempt_timeout: Duration::from_millis(200),
        ..RetryPolicy::default()
    };
    let ack: NavCancel = with_timeout(deliver_until_acked(
        &client,
        &keys.nav_goal(),
        &goal,
        policy,
        &shutdown,
    ))
    .await
    .expect("a timed-out attempt must be retried");
    assert_eq!(ack.goal_id, 9);
}
