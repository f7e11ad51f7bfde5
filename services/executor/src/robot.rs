//! The robot as the executor sees it, the same for the sim and the ros-bridge: the latest pose
//! and LiDAR sweep, and navigation goals sent on `nav/goal` and followed on `nav/status`.

use std::time::{Duration, Instant};

use tapmap_runtime::{
    typed::{self, TypedSubscriber},
    CancellationToken, RuntimeError, Session,
};
use tapmap_schemas::{
    Keys, LaserScan, NavCancel, NavGoal, NavState, NavStatus, OccupancyGrid, Pose2D, RobotPose,
};
use tokio::sync::watch;

/// How a drive ended, as the executor counts it.
#[derive(Debug, Clone, PartialEq)]
pub enum Drive {
    Arrived { stamp_ns: u64 },
    Failed { state: NavState, detail: String },
    Cancelled,
}

/// Resend a goal this often until the base says it has it.
const RESEND_EVERY: Duration = Duration::from_secs(2);

pub struct Robot {
    session: Session,
    keys: Keys,
    pose: watch::Receiver<Option<RobotPose>>,
    scan: watch::Receiver<Option<LaserScan>>,
    statuses: TypedSubscriber<NavStatus>,
    /// The longest a drive may take (wall clock) before it is cancelled as failed.
    pub drive_timeout: Duration,
    next_goal_id: u64,
}

impl Robot {
    pub async fn connect(
        session: &Session,
        keys: &Keys,
        drive_timeout: Duration,
        shutdown: &CancellationToken,
    ) -> Result<Self, RuntimeError> {
        let statuses = TypedSubscriber::declare(session, &keys.nav_status()).await?;
        let pose = follow::<RobotPose>(session, &keys.pose(), shutdown).await?;
        let scan = follow::<LaserScan>(session, &keys.scan(), shutdown).await?;
        // Goal ids from the wall clock: unique across restarts of the executor, so a base that
        // remembers finished goals never mistakes a new one for an old one.
        let next_goal_id = tapmap_runtime::wall_clock_ns() / 1000;
        Ok(Self {
            session: session.clone(),
            keys: keys.clone(),
            pose,
            scan,
            statuses,
            drive_timeout,
            next_goal_id,
        })
    }

    /// The latest pose, waiting for the first one.
    pub async fn pose(&mut self, shutdown: &CancellationToken) -> Option<RobotPose> {
        wait_for(&mut self.pose, 0, shutdown).await
    }

    /// The first pose stamped at or after `stamp_ns`.
    pub async fn pose_after(
        &mut self,
        stamp_ns: u64,
        shutdown: &CancellationToken,
    ) -> Option<RobotPose> {
        wait_for(&mut self.pose, stamp_ns, shutdown).await
    }

    /// The first sweep stamped at or after `stamp_ns` (within 5 s).
    pub async fn scan_after(
        &mut self,
        stamp_ns: u64,
        shutdown: &CancellationToken,
    ) -> Option<LaserScan> {
        tokio::time::timeout(
            Duration::from_secs(5),
            wait_for(&mut self.scan, stamp_ns, shutdown),
        )
        .await
        .ok()
        .flatten()
    }

    /// The occupancy grid as the mapper holds it, once it is stamped at or after `stamp_ns`
    /// (asked again after 50 ms, then twice as long each time up to a second, for at most
    /// `wait`; then the last one it gave, if any). Asked for when needed, not followed: a grid
    /// is megabytes, and the robot publishes one after every goal.
    pub async fn grid_after(
        &mut self,
        stamp_ns: u64,
        wait: Duration,
        shutdown: &CancellationToken,
    ) -> Option<OccupancyGrid> {
        let deadline = tokio::time::Instant::now() + wait;
        let key = self.keys.occupancy();
        let mut last = None;
        let mut pause = Duration::from_millis(50);
        loop {
            let asked = typed::get::<OccupancyGrid>(&self.session, &key, Duration::from_secs(2));
            let asked = tokio::select! {
                _ = shutdown.cancelled() => return None,
                asked = asked => asked,
            };
            if let Ok(grid) = asked {
                if grid.stamp_ns >= stamp_ns {
                    return Some(grid);
                }
                last = Some(grid);
            }
            if tokio::time::Instant::now() >= deadline {
                return last;
            }
            tokio::select! {
                _ = shutdown.cancelled() => return None,
                _ = tokio::time::sleep(pause) => {}
            }
            pause = (pause * 2).min(Duration::from_secs(1));
        }
    }

    /// Drives to `target` and waits for the base to say how it went.
    pub async fn drive(
        &mut self,
        target: Pose2D,
        tolerance_m: f32,
        shutdown: &CancellationToken,
    ) -> Result<Drive, RuntimeError> {
        self.next_goal_id += 1;
        let goal = NavGoal {
            goal_id: self.next_goal_id,
            stamp_ns: tapmap_runtime::wall_clock_ns(),
            target,
            position_tolerance_m: tolerance_m,
            yaw_tolerance_rad: 0.02,
        };
        let started = Instant::now();
        let mut acknowledged = false;
        typed::put(&self.session, &self.keys.nav_goal(), &goal).await?;
        let mut last_sent = Instant::now();
        loop {
            if started.elapsed() > self.drive_timeout {
                let cancel = NavCancel {
                    goal_id: goal.goal_id,
                };
                typed::put(&self.session, &self.keys.nav_cancel(), &cancel).await?;
                return Ok(Drive::Failed {
                    state: NavState::Aborted,
                    detail: format!("no result within {:?}", self.drive_timeout),
                });
            }
            let wait = tokio::select! {
                _ = shutdown.cancelled() => return Ok(Drive::Cancelled),
                status = tokio::time::timeout(Duration::from_millis(500), self.statuses.recv()) => status,
            };
            match wait {
                Ok(Some(received)) if received.message.goal_id == goal.goal_id => {
                    acknowledged = true;
                    let status = received.message;
                    match status.state {
                        NavState::Succeeded => {
                            return Ok(Drive::Arrived {
                                stamp_ns: status.stamp_ns,
                            })
                        }
                        state if state.is_final() => {
                            return Ok(Drive::Failed {
                                state,
                                detail: status.detail,
                            })
                        }
                        _ => {}
                    }
                }
                Ok(Some(_)) => {}
                Ok(None) => return Ok(Drive::Cancelled),
                Err(_) => {}
            }
            // Not heard of yet (the base was starting, the goal was lost): send it again. A
            // base that has it answers with its status instead of driving it twice.
            if !acknowledged && last_sent.elapsed() >= RESEND_EVERY {
                typed::put(&self.session, &self.keys.nav_goal(), &goal).await?;
                last_sent = Instant::now();
            }
            // Heard of, but quiet for long (the base restarted): ask again too.
            if acknowledged && last_sent.elapsed() >= RESEND_EVERY * 5 {
                typed::put(&self.session, &self.keys.nav_goal(), &goal).await?;
                last_sent = Instant::now();
            }
        }
    }
}

/// A watch that follows the latest message on `key`.
async fn follow<M: tapmap_schemas::Message + Send + Sync + 'static>(
    session: &Session,
    key: &str,
    shutdown: &CancellationToken,
) -> Result<watch::Receiver<Option<M>>, RuntimeError> {
    let subscriber = TypedSubscriber::<M>::declare_latest(session, key).await?;
    let (tx, rx) = watch::channel(None);
    let shutdown = shutdown.clone();
    tokio::spawn(async move {
        loop {
            tokio::select! {
                _ = shutdown.cancelled() => break,
                received = subscriber.recv() => match received {
                    Some(received) => {
                        if tx.send(Some(received.message)).is_err() {
                            break;
                        }
                    }
                    None => break,
                },
            }
        }
    });
    Ok(rx)
}

trait Stamped {
    fn stamp(&self) -> u64;
}

impl Stamped for RobotPose {
    fn stamp(&self) -> u64 {
        self.stamp_ns
    }
}

impl Stamped for LaserScan {
    fn stamp(&self) -> u64 {
        self.stamp_ns
    }
}

async fn wait_for<M: Clone + Stamped>(
    rx: &mut watch::Receiver<Option<M>>,
    stamp_ns: u64,
    shutdown: &CancellationToken,
) -> Option<M> {
    loop {
        if let Some(latest) = rx.borrow_and_update().as_ref() {
            if latest.stamp() >= stamp_ns {
                return Some(latest.clone());
            }
        }
        tokio::select! {
            _ = shutdown.cancelled() => return None,
            changed = rx.changed() => changed.ok()?,
        }
    }
}
