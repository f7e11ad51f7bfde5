//! Nav2's NavigateToPose action, from the client's side, as rmw_zenoh carries it: three
//! services under `<action>/_action/` (send_goal, get_result, cancel_goal: Zenoh queries with
//! target ALL_COMPLETE, no consolidation and rmw_zenoh's attachment, answered with the same
//! sequence number and GID) and two topics (feedback, and status, which is transient local).
//!
//! A goal is never trusted to have arrived. A send_goal whose reply is lost is sent again only
//! when the status topic does not list the goal and no earlier send is still waiting, with the
//! same goal UUID: rclcpp_action's server refuses (and throws on) a UUID it already has, so the
//! bridge never gives Nav2 the same goal twice. When Nav2's action server leaves the ROS graph
//! (its liveliness token goes), every unfinished goal is reported aborted with that reason.
//!
//! Humble's and Jazzy's NavigateToPose differ in the result (Humble's is `std_msgs/Empty`,
//! Jazzy's an error code and message) and in the type hash rmw_zenoh writes in keys (Humble
//! writes `TypeHashNotSupported`); the server's send_goal token says which it runs.

use std::{collections::HashSet, time::Duration};

use serde::{de::DeserializeOwned, Serialize};
use tapmap_runtime::{wall_clock_ns, RuntimeError, Session};
use tapmap_schemas::{NavGoal, NavState};
use tokio::sync::mpsc;
use zenoh::{
    handlers::FifoChannelHandler,
    pubsub::Subscriber,
    query::{ConsolidationMode, QueryTarget},
    sample::{Sample, SampleKind},
};

use super::{
    graph::{self, EntityKind, Qos, TopicName},
    msgs::{
        self, CancelGoal, CancelGoalRequest, CancelGoalResponse, GetResult, GetResultRequest,
        GetResultResponse, GoalInfo, GoalStatus, GoalStatusArray, HumbleGetResultResponse,
        NavigateToPoseFeedbackMessage, NavigateToPoseGoal, PoseStamped, Ros2Service, SendGoal,
        SendGoalRequest, SendGoalResponse, Uuid,
    },
    node::{latched_subscriber, GraphPresence, Latched, HASH_NOT_SUPPORTED},
    wire::{self, Attachment, WireError},
};
use crate::BridgeError;

/// How long a send_goal or cancel_goal waits for Nav2's reply.
pub const CALL_TIMEOUT: Duration = Duration::from_secs(5);
/// How long a get_result waits before asking again (the reply comes when the goal ends).
const RESULT_TIMEOUT: Duration = Duration::from_secs(600);

/// Which NavigateToPose the server runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Distro {
    /// Result `std_msgs/Empty`; no type hashes.
    Humble,
    /// Result `error_code`, `error_msg` (Jazzy, Kilted).
    Jazzy,
}

impl Distro {
    /// Told by the type hash in the server's send_goal token; `None` for a NavigateToPose the
    /// bridge does not know (a later Nav2 that changed the goal, say).
    pub fn of_hash(hash: &str) -> Option<Self> {
        match hash {
            HASH_NOT_SUPPORTED => Some(Self::Humble),
            SendGoal::TYPE_HASH => Some(Self::Jazzy),
            _ => None,
        }
    }
}

const UUID_PREFIX: &[u8; 8] = b"tapmap\0\0";

/// The UUID tapmap's goal travels under: one per tapmap goal, so Nav2's status list names it.
pub fn goal_uuid(goal_id: u64) -> Uuid {
    let mut uuid = [0u8; 16];
    uuid[..8].copy_from_slice(UUID_PREFIX);
    uuid[8..].copy_from_slice(&goal_id.to_be_bytes());
    Uuid { uuid }
}

/// tapmap's goal id back from a UUID; `None` for other clients' goals (RViz's, say).
pub fn goal_of_uuid(uuid: &Uuid) -> Option<u64> {
    if &uuid.uuid[..8] != UUID_PREFIX {
        return None;
    }
    let mut id = [0u8; 8];
    id.copy_from_slice(&uuid.uuid[8..]);
    Some(u64::from_be_bytes(id))
}

/// An action_msgs/GoalStatus code as tapmap's state (CANCELING is still active); `None` for
/// UNKNOWN or a code ROS does not define.
pub fn nav_state(status: i8) -> Option<NavState> {
    match status {
        GoalStatus::ACCEPTED => Some(NavState::Pending),
        GoalStatus::EXECUTING | GoalStatus::CANCELING => Some(NavState::Active),
        GoalStatus::SUCCEEDED => Some(NavState::Succeeded),
        GoalStatus::CANCELED => Some(NavState::Preempted),
        GoalStatus::ABORTED => Some(NavState::Aborted),
        _ => None,
    }
}

pub fn ros2_time(stamp_ns: u64) -> msgs::Time {
    msgs::Time {
        sec: (stamp_ns / 1_000_000_000).min(i32::MAX as u64) as i32,
        nanosec: (stamp_ns % 1_000_000_000) as u32,
    }
}

/// tapmap's goal as NavigateToPose's, in `map_frame`.
pub fn navigate_to_pose(goal: &NavGoal, map_frame: &str, stamp_ns: u64) -> NavigateToPoseGoal {
    NavigateToPoseGoal {
        pose: PoseStamped {
            header: msgs::Header {
                stamp: ros2_time(stamp_ns),
                frame_id: map_frame.to_string(),
            },
            pose: super::material::ros2_pose(&goal.target),
        },
        behavior_tree: String::new(),
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CallError {
    #[error("no reply within {0:?}")]
    NoReply(Duration),
    #[error("the server answered with an error: {0}")]
    Refused(String),
    #[error("a reply to a request the bridge never sent (sequence number {found}, not {sent})")]
    NotOurs { sent: i64, found: i64 },
    #[error("reply: {0}")]
    Wire(#[from] WireError),
    #[error("zenoh: {0}")]
    Zenoh(String),
}

/// One service client endpoint: the service's name, its client GID and sequence numbers.
struct Client {
    service: String,
    gid: [u8; 16],
    next_sequence_number: i64,
}

impl Client {
    fn attachment(&mut self) -> Attachment {
        self.next_sequence_number += 1;
        Attachment {
            sequence_number: self.next_sequence_number,
            source_timestamp_ns: wall_clock_ns().min(i64::MAX as u64) as i64,
            source_gid: self.gid,
        }
    }
}

/// One call of an rmw_zenoh service: a query carrying the request and the client's attachment;
/// the reply must carry the same sequence number and GID back.
async fn call<Request: Serialize, Response: DeserializeOwned>(
    session: Session,
    key: String,
    request: Request,
    attachment: Attachment,
    timeout: Duration,
) -> Result<Response, CallError> {
    let payload = wire::encode(&request)?;
    let replies = session
        .get(key)
        .payload(payload)
        .attachment(attachment.to_bytes().to_vec())
        .target(QueryTarget::AllComplete)
        .consolidation(ConsolidationMode::None)
        .timeout(timeout)
        .await
        .map_err(|e| CallError::Zenoh(e.to_string()))?;
    let Ok(reply) = replies.recv_async().await else {
        return Err(CallError::NoReply(timeout));
    };
    let sample = reply
        .result()
        .map_err(|e| CallError::Refused(String::from_utf8_lossy(&e.payload().to_bytes()).into()))?;
    let echoed = Attachment::from_bytes(
        &sample
            .attachment()
            .map(|a| a.to_bytes().into_owned())
            .unwrap_or_default(),
    )?;
    if echoed.sequence_number != attachment.sequence_number
        || echoed.source_gid != attachment.source_gid
    {
        return Err(CallError::NotOurs {
            sent: attachment.sequence_number,
            found: echoed.sequence_number,
        });
    }
    Ok(wire::decode(&sample.payload().to_bytes())?)
}

/// What a finished call tells the bridge.
#[derive(Debug)]
pub(crate) enum Outcome {
    Sent {
        goal_id: u64,
        reply: Result<SendGoalResponse, CallError>,
    },
    Ended {
        goal_id: u64,
        reply: Result<(i8, String), CallError>,
    },
    Cancelled {
        goal_id: u64,
        reply: Result<CancelGoalResponse, CallError>,
    },
}

/// The bridge's NavigateToPose client.
pub(crate) struct Nav2 {
    ros: Session,
    domain: u32,
    action: String,
    map_frame: String,
    send_goal: Client,
    get_result: Client,
    cancel_goal: Client,
    /// The send_goal tokens of servers the bridge speaks to now alive, and the distribution
    /// the last one showed.
    server_tokens: HashSet<String>,
    server: Option<Distro>,
    awaiting_result: HashSet<u64>,
    outcomes_tx: mpsc::UnboundedSender<Outcome>,
}

/// What comes in for the client: finished calls, the status and feedback topics, and the
/// server's tokens coming and going.
pub(crate) struct Nav2Inputs {
    pub(crate) outcomes: mpsc::UnboundedReceiver<Outcome>,
    pub(crate) statuses: Latched,
    pub(crate) feedback: Subscriber<FifoChannelHandler<Sample>>,
    pub(crate) servers: Subscriber<FifoChannelHandler<Sample>>,
}

/// What the bridge learns from the server's tokens.
pub(crate) enum ServerChange {
    None,
    Joined(Distro),
    /// A NavigateToPose the bridge does not speak.
    Unknown(String),
    Left,
}

impl Nav2 {
    pub(crate) async fn join(
        ros: &Session,
        graph: &mut GraphPresence,
        domain: u32,
        action: &str,
        map_frame: &str,
    ) -> Result<(Self, Nav2Inputs), BridgeError> {
        let service = |which: &str| format!("{action}/_action/{which}");
        let client = |which: &str, dds_type: &'static str, hash: &'static str| {
            let topic = TopicName {
                topic: service(which),
                dds_type: dds_type.to_string(),
                type_hash: hash.to_string(),
                qos: Qos::reliable(42),
            };
            (topic, service(which))
        };
        let (send_topic, send_service) =
            client("send_goal", SendGoal::DDS_NAME, SendGoal::TYPE_HASH);
        let (result_topic, result_service) =
            client("get_result", GetResult::DDS_NAME, GetResult::TYPE_HASH);
        let (cancel_topic, cancel_service) =
            client("cancel_goal", CancelGoal::DDS_NAME, CancelGoal::TYPE_HASH);
        let status_topic = TopicName::of::<GoalStatusArray>(&service("status"), Qos::latched(1));
        let feedback_topic =
            TopicName::of::<NavigateToPoseFeedbackMessage>(&service("feedback"), Qos::reliable(10));
        let key_of = |topic: &TopicName| {
            wire::subscription_key_named(domain, &topic.topic, &topic.dds_type)
                .map_err(|e| BridgeError::Args(format!("--nav2-action: {e}")))
        };
        let statuses = latched_subscriber(ros, key_of(&status_topic)?, &status_topic, 16).await?;
        let feedback = ros
            .declare_subscriber(key_of(&feedback_topic)?)
            .await
            .map_err(RuntimeError::from)?;
        let server_pattern = format!(
            "{}/{domain}/*/*/*/{}/*/*/*/{}/{}/*/*",
            graph::ADMIN_SPACE,
            EntityKind::Service.code(),
            graph::mangle(&send_service),
            graph::mangle(SendGoal::DDS_NAME),
        );
        let servers = ros
            .liveliness()
            .declare_subscriber(server_pattern)
            .history(true)
            .await
            .map_err(RuntimeError::from)?;
        graph
            .announce(EntityKind::Subscription, &status_topic)
            .await?;
        graph
            .announce(EntityKind::Subscription, &feedback_topic)
            .await?;
        let mut endpoint = async |topic: &TopicName, service: String| {
            let gid = graph.announce(EntityKind::Client, topic).await?;
            Ok::<_, BridgeError>(Client {
                service,
                gid,
                next_sequence_number: 0,
            })
        };
        let send_goal = endpoint(&send_topic, send_service).await?;
        let get_result = endpoint(&result_topic, result_service).await?;
        let cancel_goal = endpoint(&cancel_topic, cancel_service).await?;
        let (outcomes_tx, outcomes) = mpsc::unbounded_channel();
        let client = Self {
            ros: ros.clone(),
            domain,
            action: action.to_string(),
            map_frame: map_frame.to_string(),
            send_goal,
            get_result,
            cancel_goal,
            server_tokens: HashSet::new(),
            server: None,
            awaiting_result: HashSet::new(),
            outcomes_tx,
        };
        let inputs = Nav2Inputs {
            outcomes,
            statuses,
            feedback,
            servers,
        };
        Ok((client, inputs))
    }

    pub(crate) fn action(&self) -> &str {
        &self.action
    }

    pub(crate) fn server_distro(&self) -> Option<Distro> {
        self.server
    }

    /// A send_goal token came or went.
    pub(crate) fn on_server_token(&mut self, sample: &Sample) -> ServerChange {
        let key = sample.key_expr().as_str().to_string();
        let Some(entity) = graph::parse_token(&key) else {
            return ServerChange::None;
        };
        let Some((_, _, hash)) = entity.topic else {
            return ServerChange::None;
        };
        match sample.kind() {
            SampleKind::Put => match Distro::of_hash(&hash) {
                Some(distro) => {
                    self.server_tokens.insert(key);
                    let joined = self.server.is_none();
                    self.server = Some(distro);
                    if joined {
                        ServerChange::Joined(distro)
                    } else {
                        ServerChange::None
                    }
                }
                None => ServerChange::Unknown(hash),
            },
            SampleKind::Delete => {
                self.server_tokens.remove(&key);
                if self.server_tokens.is_empty() && self.server.take().is_some() {
                    self.awaiting_result.clear();
                    ServerChange::Left
                } else {
                    ServerChange::None
                }
            }
        }
    }

    /// The key of the server's service `S`: its own type hash, as the server's distribution
    /// writes it.
    fn key<S: Ros2Service>(&self, service: &str) -> Option<String> {
        let hash = match self.server? {
            Distro::Jazzy => S::TYPE_HASH,
            Distro::Humble => HASH_NOT_SUPPORTED,
        };
        let name = service.strip_prefix('/').unwrap_or(service);
        Some(format!("{}/{name}/{}/{hash}", self.domain, S::DDS_NAME))
    }

    /// Sends a goal; false when no server is there to send it to (the tracker sends it again).
    pub(crate) fn send_goal(&mut self, goal: &NavGoal, stamp_ns: u64) -> bool {
        let Some(key) = self.key::<SendGoal>(&self.send_goal.service) else {
            return false;
        };
        let request = SendGoalRequest {
            goal_id: goal_uuid(goal.goal_id),
            goal: navigate_to_pose(goal, &self.map_frame, stamp_ns),
        };
        let attachment = self.send_goal.attachment();
        let (session, outcomes, goal_id) =
            (self.ros.clone(), self.outcomes_tx.clone(), goal.goal_id);
        tokio::spawn(async move {
            let reply = call(session, key, request, attachment, CALL_TIMEOUT).await;
            let _ = outcomes.send(Outcome::Sent { goal_id, reply });
        });
        true
    }

    /// Asks for the goal's result; the reply comes when the goal ends.
    pub(crate) fn await_result(&mut self, goal_id: u64) {
        let (Some(key), Some(distro)) = (
            self.key::<GetResult>(&self.get_result.service),
            self.server_distro(),
        ) else {
            return;
        };
        if !self.awaiting_result.insert(goal_id) {
            return;
        }
        let request = GetResultRequest {
            goal_id: goal_uuid(goal_id),
        };
        let attachment = self.get_result.attachment();
        let (session, outcomes) = (self.ros.clone(), self.outcomes_tx.clone());
        tokio::spawn(async move {
            let reply = match distro {
                Distro::Jazzy => {
                    call::<_, GetResultResponse>(session, key, request, attachment, RESULT_TIMEOUT)
                        .await
                        .map(|r| {
                            let detail = if r.result.error_code == 0 {
                                r.result.error_msg
                            } else {
                                format!(
                                    "Nav2 error {}: {}",
                                    r.result.error_code, r.result.error_msg
                                )
                            };
                            (r.status, detail)
                        })
                }
                Distro::Humble => call::<_, HumbleGetResultResponse>(
                    session,
                    key,
                    request,
                    attachment,
                    RESULT_TIMEOUT,
                )
                .await
                .map(|r| (r.status, String::new())),
            };
            let _ = outcomes.send(Outcome::Ended { goal_id, reply });
        });
    }

    /// Whether a get_result for `goal_id` is out.
    pub(crate) fn awaits_result(&self, goal_id: u64) -> bool {
        self.awaiting_result.contains(&goal_id)
    }

    /// The get_result for `goal_id` came back (or gave up).
    pub(crate) fn result_done(&mut self, goal_id: u64) {
        self.awaiting_result.remove(&goal_id);
    }

    pub(crate) fn cancel(&mut self, goal_id: u64) -> bool {
        let Some(key) = self.key::<CancelGoal>(&self.cancel_goal.service) else {
            return false;
        };
        let request = CancelGoalRequest {
            goal_info: GoalInfo {
                goal_id: goal_uuid(goal_id),
                stamp: msgs::Time::default(),
            },
        };
        let attachment = self.cancel_goal.attachment();
        let (session, outcomes) = (self.ros.clone(), self.outcomes_tx.clone());
        tokio::spawn(async move {
            let reply = call(session, key, request, attachment, CALL_TIMEOUT).await;
            let _ = outcomes.send(Outcome::Cancelled { goal_id, reply });
        });
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tapmap_schemas::Pose2D;

    #[test]
    fn goal_uuids_name_tapmaps_goals_and_no_one_elses() {
        for id in [0, 1, 42, u64::MAX] {
            assert_eq!(goal_of_uuid(&goal_uuid(id)), Some(id));
        }
        assert_eq!(goal_of_uuid(&Uuid { uuid: [7; 16] }), None);
        assert_ne!(goal_uuid(1), goal_uuid(2));
    }

    #[test]
    fn statuses_map_to_tapmaps_states() {
        assert_eq!(nav_state(GoalStatus::ACCEPTED), Some(NavState::Pending));
        assert_eq!(nav_state(GoalStatus::CANCELING), Some(NavState::Active));
        assert_eq!(nav_state(GoalStatus::CANCELED), Some(NavState::Preempted));
        assert_eq!(nav_state(GoalStatus::ABORTED), Some(NavState::Aborted));
        assert_eq!(nav_state(GoalStatus::UNKNOWN), None);
        assert_eq!(nav_state(9), None);
    }

    #[test]
    fn a_goal_becomes_a_pose_in_the_map_frame() {
        let goal = NavGoal {
            goal_id: 3,
            stamp_ns: 0,
            target: Pose2D::new(1.5, -2.0, std::f64::consts::FRAC_PI_2),
            position_tolerance_m: 0.1,
            yaw_tolerance_rad: 0.1,
        };
        let pose = navigate_to_pose(&goal, "map", 1_500_000_000);
        assert_eq!(pose.pose.header.frame_id, "map");
        assert_eq!(pose.pose.header.stamp.sec, 1);
        assert_eq!(pose.pose.header.stamp.nanosec, 500_000_000);
        let q = &pose.pose.pose.orientation;
        assert!((2.0 * q.z.atan2(q.w) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(Distro::of_hash(HASH_NOT_SUPPORTED), Some(Distro::Humble));
        assert_eq!(Distro::of_hash(SendGoal::TYPE_HASH), Some(Distro::Jazzy));
        assert_eq!(Distro::of_hash("RIHS01_00"), None);
    }
}
