//! The planner service in-process with the mapper, over Zenoh on loopback.

use std::time::Duration;

use tapmap_mapper::MapperArgs;
use tapmap_mapper_client::send_observation;
use tapmap_runtime::{
    testing::{loopback_client, loopback_router},
    typed, CancellationToken, RetryPolicy, RuntimeError,
};
use tapmap_schemas::*;

const WAIT: Duration = Duration::from_secs(30);

/// A 6 m wall along the bottom of a 6 m × 1.5 m free map, 5 cm cells.
fn wall_grid() -> OccupancyGrid {
    let (width, height) = (120u32, 30u32);
    let cells = (0..width * height)
        .map(|i| if i / width < 3 { 100 } else { 0 })
        .collect();
    OccupancyGrid::new(1, 0.05, width, height, Pose2D::default(), cells).unwrap()
}

async fn alive(session: &tapmap_runtime::Session, key: String) {
    let up = tapmap_runtime::testing::wait_until_alive(session, &key, WAIT).await;
    assert!(up, "{key} never became alive");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn plans_come_from_the_live_grid_and_skip_what_was_tapped() {
    let dir = tempfile::tempdir().unwrap();
    let (router, endpoint) = loopback_router().await.unwrap();
    let client = loopback_client(&endpoint).await.unwrap();
    let keys = Keys::new("p1").unwrap();
    let shutdown = CancellationToken::new();
    let mapper = tokio::spawn(tapmap_mapper::run(
        router.clone(),
        keys.clone(),
        MapperArgs::with_db(dir.path().join("m.sqlite")),
        shutdown.clone(),
    ));
    let planner = tokio::spawn(tapmap_planner::run(
        router.clone(),
        keys.clone(),
        tapmap_planner::PlannerArgs {
            mapper_timeout_ms: 1000,
        },
        shutdown.clone(),
    ));
    alive(&client, keys.alive("mapper").unwrap()).await;
    alive(&client, keys.alive("planner").unwrap()).await;

    let request = PlanRequest {
        map_from_base_link: Pose2D::new(3.0, 1.0, 0.0),
        params: PlanParams {
            gamma_m: 1.0,
            ..PlanParams::default()
        },
        blacklist: vec![],
    };
    // Before any grid: a clear refusal.
    let refused =
        typed::query::<_, TapPlan>(&client, &keys.plan_taps(), Some(&request), WAIT).await;
    assert!(
        matches!(&refused, Err(RuntimeError::Refused { reason, .. }) if reason.contains("no occupancy grid")),
        "{refused:?}"
    );

    let grid = wall_grid();
    let first = tokio::time::timeout(WAIT, async {
        loop {
            typed::put(&client, &keys.occupancy(), &grid).await.unwrap();
            if let Ok(plan) =
                typed::query::<_, TapPlan>(&client, &keys.plan_taps(), Some(&request), WAIT).await
            {
                return plan;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await
    .unwrap();
    assert_eq!(first.taps.len(), 6, "a 6 m wall at γ = 1 m");
    assert_eq!(first.tour.len(), 6);
    assert!(first.tour_length_m > 4.0);
    assert!(first.exploration_complete == first.frontier_goal.is_none());
    assert_eq!(first.map_stamp_ns, 1);

    // Tap the first planned point; the next plan leaves it (and only it) out.
    let tapped = first.taps[0];
    let observation = MaterialObservation {
        stamp_ns: 2,
        context: TapContext {
            tap_id: TapId::new("p1-0001").unwrap(),
            tap_point: tapped.tap_point,
            tap_yaw_rad: tapped.tap_yaw_rad,
            map_from_base_link: tapped.approach,
            segment: Some(tapped.segment),
            ground_truth: None,
        },
        classes: Material::ALL.to_vec(),
        probabilities: vec![0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
        label: Material::Concrete,
        model_id: "test".into(),
    };
    send_observation(
        &client,
        &keys,
        &observation,
        RetryPolicy::default(),
        &shutdown,
    )
    .await
    .unwrap();
    let second = typed::query::<_, TapPlan>(&client, &keys.plan_taps(), Some(&request), WAIT)
        .await
        .unwrap();
    assert_eq!(
        second.taps.len(),
        5,
        "{:?}",
        second.taps.iter().map(|t| t.tap_point).collect::<Vec<_>>()
    );
    assert!(second
        .taps
        .iter()
        .all(|t| t.tap_point.distance_to(&tapped.tap_point) > 0.5));

    // A malformed request is refused, and the planner keeps answering.
    // The request with other parameters.
    let with = |params: PlanParams| PlanRequest {
        params,
        ..request.clone()
    };
    let bad = with(PlanParams {
        gamma_m: -1.0,
        ..request.params
    });
    let refused = typed::query::<_, TapPlan>(&client, &keys.plan_taps(), Some(&bad), WAIT).await;
    assert!(matches!(refused, Err(RuntimeError::Refused { .. })));
    let no_robot = with(PlanParams {
        robot_radius_m: f64::NAN,
        ..request.params
    });
    let refused =
        typed::query::<_, TapPlan>(&client, &keys.plan_taps(), Some(&no_robot), WAIT).await;
    assert!(matches!(refused, Err(RuntimeError::Refused { .. })));
    // A wider robot (a costmap's inflation) fits in fewer places: fewer approach poses.
    let wide = with(PlanParams {
        robot_radius_m: 0.6,
        ..request.params
    });
    let wide_plan = typed::query::<_, TapPlan>(&client, &keys.plan_taps(), Some(&wide), WAIT)
        .await
        .unwrap();
    let plan = typed::query::<_, TapPlan>(&client, &keys.plan_taps(), Some(&request), WAIT)
        .await
        .unwrap();
    assert!(
        wide_plan.taps.len() < plan.taps.len(),
        "{} taps for a 0.6 m robot, {} for 0.2 m",
        wide_plan.taps.len(),
        plan.taps.len()
    );
    assert!(
        typed::query::<_, TapPlan>(&client, &keys.plan_taps(), Some(&request), WAIT)
            .await
            .is_ok()
    );

    shutdown.cancel();
    mapper.await.unwrap().unwrap();
    planner.await.unwrap().unwrap();
}
