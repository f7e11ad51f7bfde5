//! Bad input from ROS is logged once per kind and counted, and the bridge goes on.

use std::{collections::HashSet, fmt::Display};

/// Warns the first time each kind of trouble happens and counts every time, so a stream of
/// bad messages is one line in the log and a number in `tapmap status`.
#[derive(Default)]
pub(crate) struct Trouble {
    seen: HashSet<&'static str>,
    pub(crate) count: u64,
}

impl Trouble {
    pub(crate) fn report(&mut self, kind: &'static str, what: impl Display) {
        self.count += 1;
        self.note(kind, what);
    }

    /// Like `report`, for something that is not a fault (waiting for the first transform).
    pub(crate) fn note(&mut self, kind: &'static str, what: impl Display) {
        if self.seen.insert(kind) {
            tracing::warn!("{kind}: {what} (logged once)");
        } else {
            tracing::debug!("{kind}: {what}");
        }
    }
}
