//! The planner service: a stateless queryable on `plan/taps`.
//!
//! Each query carries a [`PlanRequest`] (the robot's pose, γ, σ, the corner parameters, the
//! blacklisted frontier goals) and gets a [`TapPlan`] computed from the latest occupancy grid
//! (followed live, and asked of the mapper at start) and the taps already made (asked of the
//! mapper at every query). Nothing is kept between queries but the latest grid, so it can be
//! restarted at any time.

use std::time::Duration;

use tapmap_mapper_client::fetch_map;
use tapmap_runtime::{
    typed::{self, TypedQuery, TypedQueryable, TypedSubscriber},
    CancellationToken, RuntimeError, Session, StatusReporter,
};
use tapmap_schemas::{Keys, OccupancyGrid, PlanRequest, Point2};

use tapmap_planning::{plan_within, Thresholds, TOUR_HORIZON_STOPS};

pub const SERVICE: &str = tapmap_schemas::services::PLANNER;

#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
}

#[derive(Debug, Clone, clap::Args)]
pub struct PlannerArgs {
    /// How long to wait for the mapper (the grid at start, the taps made at each query), ms.
    #[arg(long, default_value_t = 5000)]
    pub mapper_timeout_ms: u64,
}

impl Default for PlannerArgs {
    fn default() -> Self {
        Self {
            mapper_timeout_ms: 5000,
        }
    }
}

pub async fn run(
    session: Session,
    keys: Keys,
    args: PlannerArgs,
    shutdown: CancellationToken,
) -> Result<(), PlannerError> {
    let timeout = Duration::from_millis(args.mapper_timeout_ms);
    let grids =
        TypedSubscriber::<OccupancyGrid>::declare_latest(&session, &keys.occupancy()).await?;
    let queries = TypedQueryable::declare(&session, &keys.plan_taps()).await?;
    let mut grid = typed::get::<OccupancyGrid>(&session, &keys.occupancy(), timeout)
        .await
        .ok();
    let status = StatusReporter::start(&session, &keys, SERVICE).await?;
    let mut answered = 0u64;
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            Some(received) = grids.recv() => grid = Some(received.message),
            Some(query) = queries.recv() => {
                if grid.is_none() {
                    // Perhaps the mapper came up after us.
                    grid = typed::get::<OccupancyGrid>(&session, &keys.occupancy(), timeout).await.ok();
                }
                if answer(&session, &keys, &query, grid.as_ref(), timeout).await {
                    answered += 1;
                    status.set_counter("plans", answered);
                }
            }
            else => break,
        }
    }
    Ok(())
}

/// Answers one plan query; true when a plan was sent.
async fn answer(
    session: &Session,
    keys: &Keys,
    query: &TypedQuery,
    grid: Option<&OccupancyGrid>,
    timeout: Duration,
) -> bool {
    let refuse = |reason: String| async move {
        tracing::warn!("plan refused: {reason}");
        query.refuse_or_log(&reason).await;
        false
    };
    let Some(request) = query.payload_or_refuse::<PlanRequest>("plan").await else {
        return false;
    };
    let Some(grid) = grid.cloned() else {
        return refuse("no occupancy grid yet".into()).await;
    };
    // Without the taps already made the plan would repeat them: refuse rather than guess.
    let asked = std::time::Instant::now();
    let tapped: Vec<Point2> = match fetch_map(session, keys, timeout).await {
        Ok(map) => map
            .observations
            .iter()
            .map(|stored| stored.observation.context.tap_point)
            .collect(),
        Err(err) => return refuse(format!("the mapper does not answer ({err})")).await,
    };
    let stamp = grid.stamp_ns;
    let fetch_ms = asked.elapsed().as_secs_f64() * 1e3;
    let computed = tokio::task::spawn_blocking(move || {
        let started = std::time::Instant::now();
        let plan = plan_within(
            &grid,
            &request.params,
            Thresholds::default(),
            request.map_from_base_link,
            &tapped,
            &request.blacklist,
            Some(TOUR_HORIZON_STOPS),
        );
        if plan.boxed_in {
            let robot = request.map_from_base_link;
            tracing::info!(
                "nothing in reach of the robot at ({:.2}, {:.2}) by the usual rule: planned with \
                 it taken as boxed in (the way it came in, and unknown space it fits in, count as \
                 ways out)",
                robot.x_m,
                robot.y_m
            );
        }
        tracing::debug!(
            "planned {} taps ({} in the tour) and {} frontiers left on a {}x{} grid in {:.1} ms \
             (the taps made fetched in {:.1} ms; tap points {:.1} ms wall): {}",
            plan.planning.taps.len(),
            plan.tour.len(),
            plan.exploration.left().count(),
            grid.width,
            grid.height,
            started.elapsed().as_secs_f64() * 1e3,
            fetch_ms,
            plan.planning.wall_ms,
            plan.planning
                .timings_ms
                .iter()
                .map(|(stage, ms)| format!("{stage} {ms:.1}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        plan.to_message(stamp, request.params)
    })
    .await;
    match computed {
        Ok(message) => match query.reply(&message).await {
            Ok(()) => true,
            Err(err) => {
                tracing::warn!("plan reply failed: {err}");
                false
            }
        },
        Err(err) => refuse(format!("planning failed: {err}")).await,
    }
}
