//! ROS 2 over rmw_zenoh: the map and the pose directions. A ROS 2 robot running rmw_zenoh
//! publishes on plain Zenoh keys, so the bridge subscribes them as any Zenoh client does and
//! decodes the CDR itself: no ROS 2 install on tapmap's side either.

use std::{
    sync::Arc,
    time::{Duration, Instant},
};

use tapmap_runtime::{
    open_session, typed::TypedPublisher, CancellationToken, CommonArgs, Session, StatusReporter,
};
use tapmap_schemas::{Keys, OccupancyGrid, RobotPose, ServiceState};
use zenoh::{handlers::RingChannel, sample::Sample};

use super::{
    msgs::{self, TFMessage},
    wire,
};
use crate::{
    convert::{self, MapParts},
    pose::PoseFollower,
    tf::Transform3,
    trouble::Trouble,
    BridgeError, RosBridgeArgs, SERVICE,
};

pub fn time_to_ns(time: &msgs::Time) -> u64 {
    if time.sec < 0 {
        return 0;
    }
    time.sec as u64 * 1_000_000_000 + time.nanosec as u64
}

fn transform(t: &msgs::Transform) -> Transform3 {
    Transform3 {
        translation: [t.translation.x, t.translation.y, t.translation.z],
        rotation: [t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w],
    }
}

/// A ROS 2 map as tapmap's grid.
pub fn grid_from_ros2(
    map: msgs::OccupancyGrid,
    map_frame: &str,
) -> Result<OccupancyGrid, convert::ConvertError> {
    let origin = &map.info.origin;
    let parts = MapParts {
        stamp_ns: time_to_ns(&map.header.stamp),
        frame_id: map.header.frame_id,
        resolution_m: map.info.resolution,
        width: map.info.width,
        height: map.info.height,
        origin: Transform3 {
            translation: [origin.position.x, origin.position.y, origin.position.z],
            rotation: [
                origin.orientation.x,
                origin.orientation.y,
                origin.orientation.z,
                origin.orientation.w,
            ],
        },
        cells: map.data,
    };
    convert::grid_from_parts(parts, map_frame)
}

fn wire_error(err: wire::WireError) -> BridgeError {
    BridgeError::Args(err.to_string())
}

pub(crate) async fn run(
    session: Session,
    keys: Keys,
    args: RosBridgeArgs,
    shutdown: CancellationToken,
) -> Result<(), BridgeError> {
    let domain = args.ros2_domain;
    let map_key = wire::subscription_key::<msgs::OccupancyGrid>(domain, &args.map_topic)
        .map_err(wire_error)?;
    let tf_key = wire::subscription_key::<TFMessage>(domain, &args.tf_topic).map_err(wire_error)?;
    let tf_static_key =
        wire::subscription_key::<TFMessage>(domain, &args.tf_static_topic).map_err(wire_error)?;
    // The ROS 2 robot's Zenoh network: its own router, or the one tapmap is on.
    let ros = if args.ros2_connect.is_empty() {
        session.clone()
    } else {
        open_session(&CommonArgs {
            connect: args.ros2_connect.clone(),
            ..CommonArgs::client_of("", keys.robot_id())
        })
        .await?
    };
    let maps = ros
        .declare_subscriber(map_key.clone())
        .with(RingChannel::new(2))
        .await
        .map_err(tapmap_runtime::RuntimeError::from)?;
    let tfs = ros
        .declare_subscriber(tf_key.clone())
        .await
        .map_err(tapmap_runtime::RuntimeError::from)?;
    let tf_statics = ros
        .declare_subscriber(tf_static_key.clone())
        .await
        .map_err(tapmap_runtime::RuntimeError::from)?;
    let grid_out = TypedPublisher::<OccupancyGrid>::declare(&session, &keys.occupancy()).await?;
    let pose_out = TypedPublisher::<RobotPose>::declare(&session, &keys.pose()).await?;
    let status = StatusReporter::start(&session, &keys, SERVICE).await?;
    status
        .set_state(
            ServiceState::Ready,
            format!("ROS 2 domain {domain} over rmw_zenoh"),
        )
        .await;
    tracing::info!("bridging ROS 2: {map_key}, {tf_key}, {tf_static_key}");

    let mut poses = PoseFollower::new(
        &args.map_frame,
        &args.base_frame,
        Duration::from_millis(args.pose_every_ms),
    );
    let mut trouble = Trouble::default();
    let mut last_grid: Option<(Arc<OccupancyGrid>, Instant)> = None;
    let (mut map_count, mut pose_count) = (0u64, 0u64);
    let mut tick = tokio::time::interval(Duration::from_millis(args.pose_every_ms.max(10)));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        let mut tf_message: Option<(Sample, bool)> = None;
        tokio::select! {
            biased;
            _ = shutdown.cancelled() => break,
            Ok(sample) = tfs.recv_async() => tf_message = Some((sample, false)),
            Ok(sample) = tf_statics.recv_async() => tf_message = Some((sample, true)),
            Ok(sample) = maps.recv_async() => {
                let payload = sample.payload().to_bytes().into_owned();
                let map_frame = args.map_frame.clone();
                // A 4000 × 4000 map is 16 MB to decode and check: off the loop.
                let converted = tokio::task::spawn_blocking(move || {
                    wire::decode::<msgs::OccupancyGrid>(&payload)
                        .map_err(|e| e.to_string())
                        .and_then(|map| grid_from_ros2(map, &map_frame).map_err(|e| e.to_string()))
                })
                .await;
                match converted {
                    Ok(Ok(grid)) => {
                        if let Err(err) = grid_out.put(&grid).await {
                            tracing::warn!("map not published: {err}");
                        }
                        last_grid = Some((Arc::new(grid), Instant::now()));
                        map_count += 1;
                        status.set_counter("maps", map_count);
                    }
                    Ok(Err(err)) => trouble.report("ROS 2 map refused", err),
                    Err(err) => trouble.report("ROS 2 map conversion failed", err),
                }
            }
            _ = tick.tick() => {
                let republish = Duration::from_millis(args.map_republish_ms);
                if let Some((grid, at)) = last_grid.as_mut() {
                    if !republish.is_zero() && at.elapsed() >= republish {
                        if let Err(err) = grid_out.put(grid).await {
                            tracing::warn!("map not published: {err}");
                        }
                        *at = Instant::now();
                    }
                }
                status.set_counter("bad_messages", trouble.count);
            }
        }
        if let Some((sample, is_static)) = tf_message {
            match wire::decode::<TFMessage>(&sample.payload().to_bytes()) {
                Ok(message) => {
                    for t in &message.transforms {
                        if !poses.insert(
                            &t.header.frame_id,
                            &t.child_frame_id,
                            transform(&t.transform),
                            time_to_ns(&t.header.stamp),
                            is_static,
                        ) {
                            trouble.report(
                                "bad transform",
                                format!("{} <- {}", t.header.frame_id, t.child_frame_id),
                            );
                        }
                    }
                }
                Err(err) => trouble.report("bad ROS 2 tf message", err),
            }
        }
        match poses.due(Instant::now()) {
            Ok(Some(pose)) => match pose_out.put(&pose).await {
                Ok(()) => {
                    pose_count += 1;
                    status.set_counter("poses", pose_count);
                }
                Err(err) => tracing::warn!("pose not published: {err}"),
            },
            Ok(None) => {}
            Err(err) => trouble.note("no pose yet", err),
        }
    }
    status
        .set_state(ServiceState::Stopping, "shutting down")
        .await;
    Ok(())
}
