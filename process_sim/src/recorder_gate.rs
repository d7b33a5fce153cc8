//! How far the world may run ahead of the recorder in lockstep (see
//! [`ipc_types::RecorderProgress`]): at most [`RECORDER_LAG_TICKS`] ticks, so that a recorder the
//! scheduler starves for a while finds its queues full but never overrun. Without a recorder, or
//! after giving up on one, nothing is waited for.

use ipc_types::{RECORDER_LAG_TICKS, RecorderProgress};

/// The recorder's progress as the world tracks it.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RecorderGate {
    /// The first tick the recorder has not received; `None`: no recorder to wait for.
    needs: Option<u64>,
    /// Progress messages ignored because they claim a tick the world has not published.
    implausible: u64,
}

impl RecorderGate {
    /// Takes a progress message received while `published` is the newest tick the world has
    /// published (`None` before tick 0).
    pub fn receive(&mut self, progress: &RecorderProgress, published: Option<u64>) {
        let needs = if progress.tick == RecorderProgress::HELLO {
            // It records from the next tick it sees: the newest (from the history) or tick 0.
            published.unwrap_or(0)
        } else if published.is_some_and(|p| progress.tick <= p) {
            progress.tick + 1
        } else {
            self.implausible += 1;
            return;
        };
        // Messages of one recorder only move forward; a restarted one starts at the newest tick.
        self.needs = Some(self.needs.map_or(needs, |n| n.max(needs)));
    }

    /// Whether the world may publish tick `next` now.
    pub fn allows(&self, next: u64) -> bool {
        self.needs.is_none_or(|needs| next < needs.saturating_add(RECORDER_LAG_TICKS))
    }

    /// The first tick the recorder has not received, if the world waits for one.
    pub fn waiting_for(&self) -> Option<u64> {
        self.needs
    }

    /// Stops waiting for the recorder (it stayed behind for a whole deadline: it is gone or
    /// stuck); its next progress message starts the wait again.
    pub fn give_up(&mut self) {
        self.needs = None;
    }

    /// Progress messages ignored so far as implausible.
    pub fn implausible(&self) -> u64 {
        self.implausible
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(tick: u64) -> RecorderProgress {
        RecorderProgress { tick }
    }

    #[test]
    fn without_a_recorder_nothing_is_waited_for() {
        let gate = RecorderGate::default();
        assert!(gate.allows(0) && gate.allows(u64::MAX));
        assert_eq!(gate.waiting_for(), None);
    }

    #[test]
    fn the_world_runs_at_most_the_lag_ahead_of_the_newest_tick_received() {
        let mut gate = RecorderGate::default();
        gate.receive(&at(RecorderProgress::HELLO), None);
        // Before any progress: ticks 0 .. LAG-1 may go out.
        let first_blocked = (0..10).find(|&t| !gate.allows(t));
        assert_eq!(first_blocked, Some(RECORDER_LAG_TICKS));
        gate.receive(&at(5), Some(7));
        // Received 0..=5: up to 5 + LAG may be published.
        assert!(gate.allows(5 + RECORDER_LAG_TICKS) && !gate.allows(6 + RECORDER_LAG_TICKS));
        assert_eq!(gate.waiting_for(), Some(6));
        // Progress never goes back.
        gate.receive(&at(3), Some(7));
        assert_eq!(gate.waiting_for(), Some(6));
    }

    #[test]
    fn a_tick_the_world_has_not_published_is_ignored_and_counted() {
        let mut gate = RecorderGate::default();
        gate.receive(&at(0), None);
        gate.receive(&at(9), Some(8));
        assert_eq!((gate.waiting_for(), gate.implausible()), (None, 2));
        gate.receive(&at(8), Some(8));
        assert_eq!((gate.waiting_for(), gate.implausible()), (Some(9), 2));
    }

    #[test]
    fn after_giving_up_a_new_hello_starts_at_the_newest_tick() {
        let mut gate = RecorderGate::default();
        gate.receive(&at(RecorderProgress::HELLO), None);
        gate.receive(&at(10), Some(12));
        gate.give_up();
        assert!(gate.allows(1000));
        gate.receive(&at(RecorderProgress::HELLO), Some(500));
        assert_eq!(gate.waiting_for(), Some(500));
        assert!(gate.allows(500 + RECORDER_LAG_TICKS - 1) && !gate.allows(500 + RECORDER_LAG_TICKS));
    }
}
