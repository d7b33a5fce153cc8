//! Gaps in tick-numbered streams: iceoryx2 overwrites the oldest sample of a full subscriber
//! queue without telling the subscriber (safe overflow), so a reader that fell behind finds out
//! only from a jump in the ticks of one publisher's stream.

use std::collections::BTreeMap;

/// The last tick seen per stream and the ticks skipped so far.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct StreamGaps<K: Ord> {
    last: BTreeMap<K, u64>,
    skipped: BTreeMap<K, u64>,
}

impl<K: Ord + Clone> StreamGaps<K> {
    pub fn new() -> Self {
        Self { last: BTreeMap::new(), skipped: BTreeMap::new() }
    }

    /// Notes `tick` on `stream`; returns how many ticks it skipped since the previous one. With
    /// `from_zero` the stream is expected to start at tick 0 (the world's), so a late first tick
    /// counts as a gap too. A tick at or before the last one (a repeat) skips nothing.
    pub fn see(&mut self, stream: K, tick: u64, from_zero: bool) -> u64 {
        let expected = match self.last.get(&stream) {
            Some(&last) if tick <= last => return 0,
            Some(&last) => last + 1,
            None if from_zero => 0,
            None => tick,
        };
        self.last.insert(stream.clone(), tick);
        let gap = tick - expected;
        if gap > 0 {
            *self.skipped.entry(stream).or_insert(0) += gap;
        }
        gap
    }

    /// Ticks skipped per stream (only streams with gaps).
    pub fn skipped(&self) -> &BTreeMap<K, u64> {
        &self.skipped
    }

    /// Ticks skipped over all streams.
    pub fn total(&self) -> u64 {
        self.skipped.values().sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_skipped_ticks_per_stream() {
        let mut g = StreamGaps::new();
        assert_eq!(g.see("world", 0, true), 0);
        assert_eq!(g.see("world", 1, true), 0);
        assert_eq!(g.see("world", 5, true), 3, "ticks 2, 3, 4 lost");
        assert_eq!(g.see("world", 5, true), 0, "a repeat is no gap");
        assert_eq!(g.see("world", 4, true), 0, "nor is an old tick");
        assert_eq!(g.see("agent", 10, false), 0, "an agent stream may start late");
        assert_eq!(g.see("agent", 12, false), 1);
        assert_eq!(g.see("late-world", 2, true), 2, "the world's stream starts at 0");
        assert_eq!(g.total(), 6);
        assert_eq!(g.skipped().get("world"), Some(&3));
        assert_eq!(g.skipped().get("agent"), Some(&1));
    }
}
