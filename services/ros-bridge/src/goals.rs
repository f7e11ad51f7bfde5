//! What the bridge knows of each goal it gave move_base, and what to do next.
//!
//! A TCPROS message published before the subscriber's link is up is lost without an error
//! (roslibrust cannot tell whether anyone is connected), so a goal is never trusted to have
//! arrived: it is sent again, with the same id and stamp, until move_base's status array lists
//! it. Re-sending is safe: actionlib's server ignores a goal id it already has, and its simple
//! server recalls a goal older than the one it is running rather than preempting the newer one.
//! The final state is read from the status array as well as from the result topic, whichever
//! comes first.
//!
//! The tracker is pure: the bridge feeds it events with the current time and carries out the
//! [`Action`]s it returns.

use std::{
    collections::{HashMap, VecDeque},
    time::{Duration, Instant},
};

use tapmap_runtime::{typed::TypedPublisher, StatusReporter};
use tapmap_schemas::{NavGoal, NavState, NavStatus};

#[cfg(feature = "ros1")]
use crate::convert::{nav_state, tapmap_goal_id};

/// What the bridge must do after an event.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Publish the goal on move_base's goal topic (stamped `stamp_ns`, fixed at the first send).
    SendGoal { goal: NavGoal, stamp_ns: u64 },
    /// Publish a cancel of this goal.
    SendCancel { goal_id: u64 },
    /// Tell tapmap.
    Report(NavStatus),
}

#[derive(Debug, Clone, Copy)]
pub struct GoalPolicy {
    /// How often an unconfirmed goal (or an unanswered cancel) is sent again.
    pub resend_every: Duration,
    /// How long move_base has to list a goal before the bridge reports it aborted.
    pub confirm_within: Duration,
    /// How long a listed, unfinished goal may be missing from the status arrays before it is
    /// reported lost (move_base restarted, or the link to it died).
    pub lost_after: Duration,
    /// How many finished goals are remembered to answer re-sends.
    pub remember_finished: usize,
    /// Who runs the goals, as the reports name it.
    pub server: &'static str,
}

impl Default for GoalPolicy {
    fn default() -> Self {
        Self {
            resend_every: Duration::from_millis(500),
            confirm_within: Duration::from_secs(30),
            lost_after: Duration::from_secs(10),
            remember_finished: 4096,
            server: "move_base",
        }
    }
}

#[derive(Debug)]
struct Tracked {
    goal: NavGoal,
    stamp_ns: u64,
    first_sent: Instant,
    last_sent: Instant,
    sends: u32,
    /// Last time move_base listed it (in a status array or a result).
    last_seen: Option<Instant>,
    /// The last state told to tapmap.
    reported: Option<NavStatus>,
    /// When a cancel was last sent, while one is wanted.
    cancel_sent: Option<Instant>,
}

impl Tracked {
    fn is_final(&self) -> bool {
        self.reported.as_ref().is_some_and(|s| s.state.is_final())
    }
}

/// Counts for the service's status.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct GoalCounters {
    pub sent: u64,
    pub resent: u64,
    pub succeeded: u64,
    pub failed: u64,
}

impl GoalCounters {
    /// Puts the counts in the bridge's status (`goals_sent`, `goals_resent`, ...).
    pub fn report(&self, status: &StatusReporter) {
        status.set_counter("goals_sent", self.sent);
        status.set_counter("goals_resent", self.resent);
        status.set_counter("goals_succeeded", self.succeeded);
        status.set_counter("goals_failed", self.failed);
    }
}

/// Tells tapmap a goal's state, and says in the log how a goal ended.
pub async fn tell_tapmap(nav_status: &TypedPublisher<NavStatus>, status: &NavStatus) {
    if status.state.is_final() {
        tracing::info!(
            "goal {} {:?} {}",
            status.goal_id,
            status.state,
            status.detail
        );
    }
    if let Err(err) = nav_status.put(status).await {
        tracing::warn!("nav status {} not published: {err}", status.goal_id);
    }
}

#[derive(Debug)]
pub struct GoalTracker {
    policy: GoalPolicy,
    goals: HashMap<u64, Tracked>,
    finished: VecDeque<u64>,
    counters: GoalCounters,
}

impl GoalTracker {
    pub fn new(policy: GoalPolicy) -> Self {
        Self {
            policy,
            goals: HashMap::new(),
            finished: VecDeque::new(),
            counters: GoalCounters::default(),
        }
    }

    pub fn counters(&self) -> GoalCounters {
        self.counters
    }

    /// Goals given to move_base and not finished.
    pub fn open_goals(&self) -> usize {
        self.goals.values().filter(|t| !t.is_final()).count()
    }

    /// tapmap sent a goal (or sent one again).
    pub fn goal(&mut self, goal: NavGoal, stamp_ns: u64, now: Instant) -> Vec<Action> {
        if let Some(known) = self.goals.get(&goal.goal_id) {
            // A re-send from tapmap: answer with what is known; the bridge does its own
            // re-sending to move_base.
            return known
                .reported
                .clone()
                .map(Action::Report)
                .into_iter()
                .collect();
        }
        self.counters.sent += 1;
        self.goals.insert(
            goal.goal_id,
            Tracked {
                goal: goal.clone(),
                stamp_ns,
                first_sent: now,
                last_sent: now,
                sends: 1,
                last_seen: None,
                reported: None,
                cancel_sent: None,
            },
        );
        vec![Action::SendGoal { goal, stamp_ns }]
    }

    /// tapmap wants a goal abandoned.
    pub fn cancel(&mut self, goal_id: u64, now: Instant) -> Vec<Action> {
        match self.goals.get_mut(&goal_id) {
            Some(tracked) if tracked.is_final() => Vec::new(),
            Some(tracked) => {
                tracked.cancel_sent = Some(now);
                vec![Action::SendCancel { goal_id }]
            }
            // Not ours now (a restarted bridge): cancelling costs nothing and may be wanted.
            None => vec![Action::SendCancel { goal_id }],
        }
    }

    /// One entry of move_base's status array, or the status carried by a result.
    #[cfg(feature = "ros1")]
    pub fn observed(
        &mut self,
        ros_goal_id: &str,
        status: u8,
        text: &str,
        stamp_ns: u64,
        now: Instant,
    ) -> Vec<Action> {
        match tapmap_goal_id(ros_goal_id) {
            Some(goal_id) => self.observed_state(goal_id, nav_state(status), text, stamp_ns, now),
            None => Vec::new(),
        }
    }

    /// The server listed tapmap's goal `goal_id` in `state` (`None`: listed, in a state tapmap
    /// does not tell apart). Other clients' goals never get here.
    pub fn observed_state(
        &mut self,
        goal_id: u64,
        state: Option<NavState>,
        text: &str,
        stamp_ns: u64,
        now: Instant,
    ) -> Vec<Action> {
        let Some(tracked) = self.goals.get_mut(&goal_id) else {
            return Vec::new();
        };
        tracked.last_seen = Some(now);
        if tracked.is_final() {
            return Vec::new();
        }
        let Some(state) = state else {
            return Vec::new();
        };
        if tracked.reported.as_ref().is_some_and(|r| r.state == state) {
            return Vec::new();
        }
        let report = NavStatus {
            goal_id,
            stamp_ns,
            state,
            detail: text.to_string(),
        };
        tracked.reported = Some(report.clone());
        if state.is_final() {
            self.finish(goal_id, state);
        }
        vec![Action::Report(report)]
    }

    /// Every unfinished goal ends aborted with `detail` (the server went away with them).
    pub fn abort_open(&mut self, detail: &str, stamp_ns: u64) -> Vec<Action> {
        let open: Vec<u64> = self
            .goals
            .iter()
            .filter(|(_, t)| !t.is_final())
            .map(|(id, _)| *id)
            .collect();
        let mut actions = Vec::new();
        for goal_id in open {
            let report = NavStatus {
                goal_id,
                stamp_ns,
                state: NavState::Aborted,
                detail: detail.to_string(),
            };
            if let Some(tracked) = self.goals.get_mut(&goal_id) {
                tracked.reported = Some(report.clone());
            }
            self.finish(goal_id, NavState::Aborted);
            actions.push(Action::Report(report));
        }
        actions
    }

    /// Called often (every resend period or faster): re-sends, and gives up on goals move_base
    /// never listed or has forgotten.
    pub fn tick(&mut self, stamp_ns: u64, now: Instant) -> Vec<Action> {
        let policy = self.policy;
        let mut actions = Vec::new();
        let mut given_up = Vec::new();
        for (goal_id, tracked) in self.goals.iter_mut().filter(|(_, t)| !t.is_final()) {
            let failure = match tracked.last_seen {
                None if now.duration_since(tracked.first_sent) >= policy.confirm_within => {
                    Some(format!(
                        "{} did not list the goal after {} sends in {:?}",
                        policy.server, tracked.sends, policy.confirm_within
                    ))
                }
                None => {
                    if now.duration_since(tracked.last_sent) >= policy.resend_every {
                        tracked.last_sent = now;
                        tracked.sends += 1;
                        self.counters.resent += 1;
                        actions.push(Action::SendGoal {
                            goal: tracked.goal.clone(),
                            stamp_ns: tracked.stamp_ns,
                        });
                    }
                    None
                }
                Some(seen) if now.duration_since(seen) >= policy.lost_after => Some(format!(
                    "{} stopped listing the goal for {:?} before it finished",
                    policy.server, policy.lost_after
                )),
                Some(_) => None,
            };
            if let Some(detail) = failure {
                let report = NavStatus {
                    goal_id: *goal_id,
                    stamp_ns,
                    state: NavState::Aborted,
                    detail,
                };
                tracked.reported = Some(report.clone());
                given_up.push(*goal_id);
                actions.push(Action::Report(report));
                continue;
            }
            if let Some(sent) = tracked.cancel_sent {
                if now.duration_since(sent) >= policy.resend_every {
                    tracked.cancel_sent = Some(now);
                    actions.push(Action::SendCancel { goal_id: *goal_id });
                }
            }
        }
        for goal_id in given_up {
            self.finish(goal_id, NavState::Aborted);
        }
        actions
    }

    fn finish(&mut self, goal_id: u64, state: NavState) {
        if state == NavState::Succeeded {
            self.counters.succeeded += 1;
        } else {
            self.counters.failed += 1;
        }
        self.finished.push_back(goal_id);
        while self.finished.len() > self.policy.remember_finished {
            if let Some(old) = self.finished.pop_front() {
                self.goals.remove(&old);
            }
        }
    }
}

#[cfg(all(test, feature = "ros1"))]
mod tests {
    use super::*;
    use crate::{convert::ros_goal_id, ros1::msgs::actionlib_msgs::GoalStatus};
    use tapmap_schemas::Pose2D;

    fn goal(goal_id: u64) -> NavGoal {
        NavGoal {
            goal_id,
            stamp_ns: 1,
            target: Pose2D::new(1.0, 2.0, 0.0),
            position_tolerance_m: 0.1,
            yaw_tolerance_rad: 0.1,
        }
    }

    fn reports(actions: &[Action]) -> Vec<NavState> {
        actions
            .iter()
            .filter_map(|a| match a {
                Action::Report(s) => Some(s.state),
                _ => None,
            })
            .collect()
    }

    fn sends(actions: &[Action]) -> usize {
        actions
            .iter()
            .filter(|a| matches!(a, Action::SendGoal { .. }))
            .count()
    }

    #[test]
    fn an_unlisted_goal_is_resent_with_its_first_stamp_until_listed() {
        let mut tracker = GoalTracker::new(GoalPolicy::default());
        let t0 = Instant::now();
        assert_eq!(sends(&tracker.goal(goal(7), 100, t0)), 1);
        assert!(tracker.tick(0, t0 + Duration::from_millis(100)).is_empty());
        let resent = tracker.tick(0, t0 + Duration::from_millis(600));
        assert_eq!(
            resent,
            vec![Action::SendGoal {
                goal: goal(7),
                stamp_ns: 100
            }]
        );
        let id = ros_goal_id(7);
        let active = tracker.observed(&id, GoalStatus::ACTIVE, "", 5, t0 + Duration::from_secs(1));
        assert_eq!(reports(&active), vec![NavState::Active]);
        // Listed: no more re-sends, and the same state is not told twice.
        assert_eq!(sends(&tracker.tick(0, t0 + Duration::from_secs(2))), 0);
        assert!(tracker
            .observed(&id, GoalStatus::ACTIVE, "", 6, t0 + Duration::from_secs(2))
            .is_empty());
        let done = tracker.observed(
            &id,
            GoalStatus::SUCCEEDED,
            "",
            7,
            t0 + Duration::from_secs(3),
        );
        assert_eq!(reports(&done), vec![NavState::Succeeded]);
        // The result topic's copy of the same ending is not told again.
        assert!(tracker
            .observed(
                &id,
                GoalStatus::SUCCEEDED,
                "",
                8,
                t0 + Duration::from_secs(3)
            )
            .is_empty());
        assert_eq!(tracker.counters().resent, 1);
        assert_eq!(tracker.counters().succeeded, 1);
        assert_eq!(tracker.open_goals(), 0);
    }

    #[test]
    fn a_resend_from_tapmap_is_answered_not_sent_again() {
        let mut tracker = GoalTracker::new(GoalPolicy::default());
        let t0 = Instant::now();
        tracker.goal(goal(3), 1, t0);
        assert!(tracker.goal(goal(3), 1, t0).is_empty());
        tracker.observed(&ros_goal_id(3), GoalStatus::ABORTED, "blocked", 2, t0);
        let again = tracker.goal(goal(3), 1, t0);
        assert_eq!(reports(&again), vec![NavState::Aborted]);
        assert_eq!(tracker.counters().sent, 1);
    }

    #[test]
    fn a_goal_never_listed_is_reported_aborted() {
        let policy = GoalPolicy::default();
        let mut tracker = GoalTracker::new(policy);
        let t0 = Instant::now();
        tracker.goal(goal(1), 1, t0);
        let late = tracker.tick(9, t0 + policy.confirm_within);
        assert_eq!(reports(&late), vec![NavState::Aborted]);
        assert!(tracker.tick(9, t0 + policy.confirm_within * 2).is_empty());
        assert_eq!(tracker.counters().failed, 1);
    }

    #[test]
    fn a_goal_move_base_forgets_is_reported_aborted() {
        let policy = GoalPolicy::default();
        let mut tracker = GoalTracker::new(policy);
        let t0 = Instant::now();
        tracker.goal(goal(1), 1, t0);
        tracker.observed(&ros_goal_id(1), GoalStatus::ACTIVE, "", 1, t0);
        assert!(tracker.tick(2, t0 + policy.lost_after / 2).is_empty());
        let lost = tracker.tick(2, t0 + policy.lost_after);
        assert_eq!(reports(&lost), vec![NavState::Aborted]);
    }

    #[test]
    fn cancels_are_resent_until_the_goal_ends() {
        let mut tracker = GoalTracker::new(GoalPolicy::default());
        let t0 = Instant::now();
        tracker.goal(goal(5), 1, t0);
        tracker.observed(&ros_goal_id(5), GoalStatus::ACTIVE, "", 1, t0);
        assert_eq!(
            tracker.cancel(5, t0),
            vec![Action::SendCancel { goal_id: 5 }]
        );
        let later = t0 + Duration::from_millis(600);
        tracker.observed(&ros_goal_id(5), GoalStatus::PREEMPTING, "", 1, later);
        assert_eq!(
            tracker.tick(1, later),
            vec![Action::SendCancel { goal_id: 5 }]
        );
        let ended = tracker.observed(&ros_goal_id(5), GoalStatus::PREEMPTED, "", 2, later);
        assert_eq!(reports(&ended), vec![NavState::Preempted]);
        assert!(tracker.tick(1, later + Duration::from_secs(1)).is_empty());
        assert!(tracker.cancel(5, later).is_empty());
    }

    #[test]
    fn other_clients_goals_are_ignored() {
        let mut tracker = GoalTracker::new(GoalPolicy::default());
        let t0 = Instant::now();
        assert!(tracker
            .observed("/rviz-1-17", GoalStatus::SUCCEEDED, "", 1, t0)
            .is_empty());
        assert!(tracker
            .observed(&ros_goal_id(99), GoalStatus::SUCCEEDED, "", 1, t0)
            .is_empty());
    }

    #[test]
    fn finished_goals_are_forgotten_beyond_the_limit() {
        let mut tracker = GoalTracker::new(GoalPolicy {
            remember_finished: 2,
            ..GoalPolicy::default()
        });
        let t0 = Instant::now();
        for id in 0..4 {
            tracker.goal(goal(id), 1, t0);
            tracker.observed(&ros_goal_id(id), GoalStatus::SUCCEEDED, "", 1, t0);
        }
        assert!(tracker.goals.len() <= 2);
        // A forgotten goal sent again is a new goal.
        assert_eq!(sends(&tracker.goal(goal(0), 1, t0)), 1);
    }
}
