//! The world's lockstep barrier for one tick t: the tick ends once every alive robot's command
//! of t is in, the base station's graph in force at t+1 is decided, and the recorder lets the
//! world run ahead to t+1 (`recorder_gate`). Pure: the process feeds it what it drains.

use ipc_types::graph_covers_tick;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickBarrier {
    tick: u64,
    answered: u128,
}

impl TickBarrier {
    pub fn new(tick: u64) -> Self {
        Self { tick, answered: 0 }
    }

    /// A command of `command_tick` from `robot` (0-based, < 128 as validated): it answers this
    /// tick only if it is of this tick. Returns whether the world applies it: a late command of
    /// an earlier tick still beats the body's watchdog, one of a later tick is not yet due.
    pub fn command(&mut self, robot: u32, command_tick: u64) -> bool {
        if command_tick == self.tick {
            self.answered |= 1u128 << robot;
        }
        command_tick <= self.tick
    }

    /// The alive robots whose command of this tick is missing.
    pub fn missing(&self, alive: u128) -> u128 {
        alive & !self.answered
    }

    /// Whether the tick may end (`decided`: the `decided_tick` of the newest graph).
    pub fn complete(&self, alive: u128, decided: Option<u64>, recorder_allows_next: bool) -> bool {
        self.missing(alive) == 0 && graph_covers_tick(decided, self.tick + 1) && recorder_allows_next
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tick_ends_with_every_alive_command_the_next_graph_and_the_recorder() {
        let alive = 0b111;
        let mut b = TickBarrier::new(5);
        assert!(b.command(0, 5) && b.command(2, 5));
        assert_eq!(b.missing(alive), 0b010);
        assert!(!b.complete(alive, Some(5), true), "robot 2's command is missing");
        assert!(b.command(1, 5));
        assert!(b.complete(alive, Some(5), true));
        assert!(!b.complete(alive, Some(4), true), "the graph in force at tick 6 is not decided yet");
        assert!(!b.complete(alive, Some(5), false), "the recorder holds the world back");
        // A lost robot is not waited for.
        let mut lone = TickBarrier::new(5);
        lone.command(0, 5);
        assert!(lone.complete(0b001, Some(5), true));
    }

    #[test]
    fn only_commands_of_the_tick_answer_it_and_late_ones_still_apply() {
        let mut b = TickBarrier::new(5);
        assert!(b.command(0, 3), "a late command still applies");
        assert!(!b.command(1, 6), "a command of a later tick is not due");
        assert_eq!(b.missing(0b11), 0b11, "neither answers tick 5");
    }
}
