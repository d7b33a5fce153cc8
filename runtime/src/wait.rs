//! Waiting on a WaitSet with a deadline: a [`Waiter`] consumes the wake-ups of exactly the sources
//! that fired, sweeps for lost ones, and spins briefly first when a wait is usually short.

use crate::transport::{IpcError, WakeupSource};
use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSetAttachmentId, WaitSetGuard, WaitSetRunResult};
use std::cell::Cell;
use std::time::{Duration, Instant};

/// A wait spins only while its typical duration ([`WaitPace`]) is at most this many times the
/// spin: a 33 ms realtime tick wait then blocks at once instead of polling in vain.
pub const SPIN_PACE_FACTOR: u32 = 20;

/// Why a wait ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitEnd {
    /// The condition holds.
    Ready,
    /// The deadline passed first.
    Deadline,
    /// SIGTERM or SIGINT: shut down.
    Terminate,
}

/// Longest a wait sleeps before `ready` runs again without an event: a restarted peer's new
/// subscriber only gets a publisher's history once that publisher updates its connections, which
/// `ready` does, so a waiting process must look up now and then even when nothing arrives.
pub const WAIT_SLICE: Duration = Duration::from_millis(25);

/// A WaitSet with the sources attached to it: waits, and consumes the wake-ups of exactly the
/// sources that fired. (Consuming every source's wake-ups after every wake-up cost two syscalls
/// per source, which made most of an agent's CPU time in a lockstep tick.)
///
/// It also sweeps every source now and then: iceoryx2 0.10's event state machine can lose a
/// wake-up for good. A notifier marks the listener PENDING, sends its datagram and then marks it
/// NOTIFIED; if the listener's `try_wait` reset the state and emptied the socket in between, the
/// state stays NOTIFIED with no datagram, the WaitSet never fires again, and every later notifier
/// sees NOTIFIED and sends nothing, until the listener's next `try_wait`. So a wait that timed
/// out sweeps all sources, with timeouts growing from a first slice to [`WAIT_SLICE`] after
/// activity. The first slice is [`SWEEP_SLICE_MIN`], or, for a wait with a [`WaitPace`], 1.5× the
/// typical duration of that wait: a stuck source then costs half a typical wait, and a process
/// waiting its usual time is not woken early. (With 64 agents on 2 cores a tick takes ~15 ms,
/// and 1 ms first slices woke every agent four or five times a tick for nothing: a third of the
/// loop's rate.)
pub struct Waiter<'a> {
    waitset: &'a WaitSet<ipc::Service>,
    attached: Vec<(WaitSetGuard<'a, 'a, ipc::Service>, &'a dyn WakeupSource)>,
    /// See [`Self::rechecking_after`].
    recheck: Option<Duration>,
    /// See [`Self::spinning_for`].
    spin: Duration,
    /// See [`Self::yielding_while_others_run`].
    yield_while_busy: bool,
    counts: Cell<WaitCounts>,
}

/// What a [`Waiter`]'s waits did, summed over its life: the figures behind a process's CPU per
/// tick beyond its computation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct WaitCounts {
    /// Calls of `ready()`: each a look at the wait's inputs.
    pub looks: u64,
    /// `sched_yield`s between looks (spinning, or yielding while others run).
    pub yields: u64,
    /// Waits on the WaitSet: each puts the process to sleep unless a wake-up is already pending.
    pub blocks: u64,
}

impl WaitCounts {
    /// The sum of two counts.
    pub fn plus(self, other: WaitCounts) -> WaitCounts {
        WaitCounts { looks: self.looks + other.looks, yields: self.yields + other.yields, blocks: self.blocks + other.blocks }
    }

    /// What happened since `earlier`, a count of the same waits.
    pub fn since(self, earlier: WaitCounts) -> WaitCounts {
        WaitCounts { looks: self.looks - earlier.looks, yields: self.yields - earlier.yields, blocks: self.blocks - earlier.blocks }
    }
}

/// How soon a bridged process looks again after a wake-up that found its inputs incomplete:
/// the zenoh link tunnel's propagation period (`--poll 1`).
pub const BRIDGE_RECHECK: Duration = Duration::from_millis(1);

/// How often a process repeats what it announces at start-up (the base station's start-up graph,
/// the recorder's hello) until the first tick: a bridge to another host passes on only what is
/// sent after it connected, and a process that starts later must still get it before tick 0.
pub const STARTUP_REPEAT: Duration = Duration::from_millis(50);

/// A `sched_yield` that took at least this long let another process run: see
/// [`Waiter::yielding_while_others_run`].
pub const PRODUCTIVE_YIELD: Duration = Duration::from_micros(10);

/// The first timeout of a wait (and after each event), after which all sources are swept.
pub const SWEEP_SLICE_MIN: Duration = Duration::from_millis(1);

/// How long one recurring wait of a loop (e.g. an agent waiting for the next tick) usually
/// takes: an exponential moving average (weight 1/8) of its past durations. It sets when a
/// [`Waiter`] first sweeps for stuck listeners (see there).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct WaitPace {
    typical: Option<Duration>,
}

impl WaitPace {
    /// The first sweep timeout: 1.5× the typical wait, within [`SWEEP_SLICE_MIN`]..=[`WAIT_SLICE`].
    pub fn first_slice(&self) -> Duration {
        self.typical.map_or(SWEEP_SLICE_MIN, |t| t * 3 / 2).clamp(SWEEP_SLICE_MIN, WAIT_SLICE)
    }

    /// Adds the duration of one completed wait.
    pub fn record(&mut self, waited: Duration) {
        self.typical = Some(match self.typical {
            None => waited,
            Some(t) => (t * 7 + waited) / 8,
        });
    }

    /// The typical wait so far (`None` before the first).
    pub fn typical(&self) -> Option<Duration> {
        self.typical
    }
}

impl<'a> Waiter<'a> {
    /// Attaches every source's listener to `waitset`.
    pub fn new(waitset: &'a WaitSet<ipc::Service>, sources: &[&'a dyn WakeupSource]) -> Result<Self, IpcError> {
        let attached = sources
            .iter()
            .map(|&source| {
                let guard = waitset
                    .attach_notification(source.listener())
                    .map_err(|e| IpcError::Service { service: "waitset".into(), operation: "attach listener", source: Box::new(e) })?;
                Ok((guard, source))
            })
            .collect::<Result<_, IpcError>>()?;
        Ok(Self { waitset, attached, recheck: None, spin: Duration::ZERO, yield_while_busy: false, counts: Cell::default() })
    }

    /// After a wake-up that left `ready()` false, look again within `recheck` (then at doubling
    /// intervals) instead of waiting for the next wake-up or the paced sweep. Across a bridge a
    /// sample and the notification sent after it travel as two services, and the notification
    /// may arrive first: the sample then comes with no wake-up of its own, and waiting for the
    /// sweep (up to `WAIT_SLICE`) made ticks across hosts 64 ms long. Within one domain the
    /// notification always follows the sample, so local runs leave this off.
    pub fn rechecking_after(mut self, recheck: Option<Duration>) -> Self {
        self.recheck = recheck;
        self
    }

    /// Before blocking, look at the inputs for up to `spin`, yielding the CPU between looks
    /// (only for a wait whose pace is short, see [`SPIN_PACE_FACTOR`]). Where idle CPUs halt, a sleeping
    /// process costs a halted vCPU's wake-up per input; a spinning one keeps its CPU awake
    /// and sees the input at once, while the yields let any runnable process go first. The
    /// wake-ups the inputs sent are consumed by a later wait, which then returns at once.
    pub fn spinning_for(mut self, spin: Duration) -> Self {
        self.spin = spin;
        self
    }

    /// After the spin, keep looking at the inputs between `sched_yield`s for as long as each
    /// yield let another process run (took [`PRODUCTIVE_YIELD`] or more), up to `WAIT_SLICE`;
    /// block once a yield comes back at once. For a wait on inputs that several busy processes
    /// send one after another (an agent's neighbours' measurements, the base station's
    /// statuses): a sleeping receiver is woken by each sender whose input comes after it fell
    /// asleep, ~8 wake-ups per agent and tick at N = 64, while one that yields lets the senders
    /// run first and finds their inputs at its next look. An idle machine blocks at once, as
    /// without it.
    pub fn yielding_while_others_run(mut self) -> Self {
        self.yield_while_busy = true;
        self
    }

    /// What this waiter's waits did so far.
    pub fn counts(&self) -> WaitCounts {
        self.counts.get()
    }

    fn count(&self, f: impl FnOnce(&mut WaitCounts)) {
        let mut c = self.counts.get();
        f(&mut c);
        self.counts.set(c);
    }

    /// Consumes the wake-ups of every source (see the type's documentation).
    fn sweep(&self) {
        for (_, source) in &self.attached {
            source.consume_wakeups();
        }
    }

    /// Blocks until `ready()` holds, `deadline` passes or a termination signal arrives.
    /// `ready` is called first, after every wake-up and at least every `WAIT_SLICE`; it should
    /// drain the inboxes it looks at.
    pub fn wait_until(&self, deadline: Instant, ready: impl FnMut() -> bool) -> Result<WaitEnd, IpcError> {
        self.wait_until_paced(deadline, &mut WaitPace::default(), ready)
    }

    /// Like [`Self::wait_until`], for a recurring wait of typical duration `pace`, which this
    /// wait updates when `ready()` comes to hold.
    pub fn wait_until_paced(&self, deadline: Instant, pace: &mut WaitPace, mut ready: impl FnMut() -> bool) -> Result<WaitEnd, IpcError> {
        let first_slice = pace.first_slice();
        let mut slice = first_slice;
        let started = Instant::now();
        let mut last_sweep = started;
        let spin_until = spins(self.spin, pace).then(|| started + self.spin);
        let mut yield_until = self.yield_while_busy.then(|| started + WAIT_SLICE);
        loop {
            self.count(|c| c.looks += 1);
            if ready() {
                pace.record(started.elapsed());
                return Ok(WaitEnd::Ready);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(WaitEnd::Deadline);
            }
            if spin_until.is_some_and(|until| now < until) {
                self.count(|c| c.yields += 1);
                std::thread::yield_now();
                continue;
            }
            if yield_until.is_some_and(|until| now < until) {
                self.count(|c| c.yields += 1);
                std::thread::yield_now();
                if now.elapsed() < PRODUCTIVE_YIELD {
                    yield_until = None;
                }
                continue;
            }
            let mut fired = false;
            let on_event = |id: WaitSetAttachmentId<ipc::Service>| {
                if let Some((_, source)) = self.attached.iter().find(|(guard, _)| id.has_event_from(guard)) {
                    source.consume_wakeups();
                    fired = true;
                }
                CallbackProgression::Continue
            };
            self.count(|c| c.blocks += 1);
            let result = self
                .waitset
                .wait_and_process_once_with_timeout(on_event, (deadline - now).min(slice))
                .map_err(|e| IpcError::Service { service: "waitset".into(), operation: "wait", source: Box::new(e) })?;
            // `Interrupt` is an EINTR, which Linux also returns from epoll_wait after a SIGSTOP /
            // SIGCONT pair (signal(7)): a paused process goes on; only SIGTERM/SIGINT end the wait.
            if matches!(result, WaitSetRunResult::TerminationRequest) {
                return Ok(WaitEnd::Terminate);
            }
            // A source that never fires again cannot be starved by busy others: sweep at least
            // every WAIT_SLICE.
            if !fired || last_sweep.elapsed() >= WAIT_SLICE {
                self.sweep();
                last_sweep = Instant::now();
            }
            slice = next_slice(fired, self.recheck, first_slice, slice);
        }
    }
}

/// Whether a wait of this pace spins for `spin` before blocking: only if its typical duration
/// (or, before the first, nothing) says the input may well come within [`SPIN_PACE_FACTOR`]
/// spins.
fn spins(spin: Duration, pace: &WaitPace) -> bool {
    !spin.is_zero() && pace.typical().is_none_or(|typical| typical <= spin * SPIN_PACE_FACTOR)
}

/// The timeout of a wait's next round: after a wake-up the pace's first slice (or the recheck
/// period, if shorter), after a timeout twice the last one, at most `WAIT_SLICE`.
fn next_slice(fired: bool, recheck: Option<Duration>, first_slice: Duration, slice: Duration) -> Duration {
    match (fired, recheck) {
        (true, Some(recheck)) => recheck.min(first_slice),
        (true, None) => first_slice,
        (false, _) => (slice * 2).min(WAIT_SLICE),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bridged_wait_looks_again_soon_after_a_wake_up_that_found_nothing() {
        let ms = Duration::from_millis;
        // Local: after a wake-up the paced slice; timeouts double it up to WAIT_SLICE.
        assert_eq!(next_slice(true, None, ms(20), ms(3)), ms(20));
        assert_eq!(next_slice(false, None, ms(20), ms(20)), WAIT_SLICE);
        // Bridged: the recheck period after a wake-up, then doubling: 1, 2, 4, ... 25 ms.
        let mut slice = next_slice(true, Some(BRIDGE_RECHECK), ms(20), ms(20));
        let mut seen = vec![slice];
        while slice < WAIT_SLICE {
            slice = next_slice(false, Some(BRIDGE_RECHECK), ms(20), slice);
            seen.push(slice);
        }
        assert_eq!(seen, [ms(1), ms(2), ms(4), ms(8), ms(16), ms(25)]);
        // A pace shorter than the recheck period wins.
        assert_eq!(next_slice(true, Some(ms(5)), ms(2), ms(2)), ms(2));
    }

    #[test]
    fn a_wait_spins_only_while_its_pace_is_short() {
        let us = Duration::from_micros;
        let mut pace = WaitPace::default();
        assert!(spins(us(50), &pace), "no pace yet: spin");
        assert!(!spins(Duration::ZERO, &pace), "--spin-us 0 never spins");
        pace.record(us(1000));
        assert!(spins(us(50), &pace), "1 ms is 20 spins of 50 us");
        pace.record(us(33_000));
        assert!(!spins(us(50), &pace), "a realtime tick wait (typical {:?}) blocks at once", pace.typical());
        assert!(spins(us(5000), &pace));
    }

    #[test]
    fn wait_pace_starts_at_the_minimum_and_follows_the_typical_wait() {
        let mut pace = WaitPace::default();
        assert_eq!(pace.first_slice(), SWEEP_SLICE_MIN);
        pace.record(Duration::from_millis(8));
        assert_eq!(pace.typical(), Some(Duration::from_millis(8)));
        assert_eq!(pace.first_slice(), Duration::from_millis(12));
        // Moving average: (7 · 8 ms + 16 ms) / 8 = 9 ms.
        pace.record(Duration::from_millis(16));
        assert_eq!(pace.typical(), Some(Duration::from_millis(9)));
        // Short waits keep the first sweep at the minimum, long ones at WAIT_SLICE at most.
        let mut short = WaitPace::default();
        short.record(Duration::from_micros(100));
        assert_eq!(short.first_slice(), SWEEP_SLICE_MIN);
        let mut long = WaitPace::default();
        long.record(Duration::from_secs(1));
        assert_eq!(long.first_slice(), WAIT_SLICE);
    }
}
