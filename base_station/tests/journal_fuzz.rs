//! Property tests of the base station's journal against damage and duplication:
//! - a journal of random entries, then truncated, overwritten, bit-flipped or extended: replay
//!   returns a prefix of what was written (never an entry that was not written, never a panic),
//!   exactly the complete frames after a truncation, and a clear error naming the offset when a
//!   frame before the last is damaged; a journal that opens is cut to its good prefix and takes
//!   new entries, one that does not is left untouched;
//! - a journal written by a simulated base station on the paper scenario, replayed by
//!   `StationCore::restore` with entries appended twice: every fault is applied once and the
//!   restored state is the state without the duplicates.

use base_station::journal::{read_journal, record_json, Journal, JournalEntry, JournalError, TeamState};
use planner::Policy;
use base_station::station::{Fault, StationCore};
use proptest::prelude::*;
use std::path::Path;
use team_model::Scenario;

fn config(cases: u32) -> ProptestConfig {
    ProptestConfig { cases, failure_persistence: None, ..ProptestConfig::default() }
}

// ---------------------------------------------------------------------------------------------
// Random entries and damage

fn team_state() -> impl Strategy<Value = TeamState> {
    (any::<u64>(), any::<u64>(), prop::collection::vec((0u32..9, 0u32..9), 0..12), prop::collection::vec(0u32..32, 0..9), any::<u128>())
        .prop_map(|(epoch, decided_tick, edges, resources, alive)| TeamState { epoch, decided_tick, edges, resources, alive })
}

fn entry() -> impl Strategy<Value = JournalEntry> {
    prop_oneof![
        (any::<u32>(), any::<u32>(), any::<u64>(), any::<u64>()).prop_map(|(robot, sensor, detected_tick, received_tick)| JournalEntry::FaultAccepted { robot, sensor, detected_tick, received_tick }),
        (any::<u32>(), any::<u32>(), any::<u64>(), team_state(), ".{0,40}").prop_map(|(robot, sensor, detected_tick, state, record)| JournalEntry::Decision { robot, sensor, detected_tick, state, record }),
        (any::<u64>(), any::<u64>()).prop_map(|(epoch, tick)| JournalEntry::Assembled { epoch, tick }),
        (prop::collection::vec(0u32..9, 0..4), prop::collection::vec(0u32..9, 0..4), team_state(), ".{0,40}").prop_map(|(lost, rejoined, state, record)| JournalEntry::TeamChanged { lost, rejoined, state, record }),
    ]
}

#[derive(Debug, Clone)]
enum Damage {
    /// Cut the file at this byte.
    Truncate(usize),
    /// XOR these bytes into the file at this offset.
    Flip(usize, Vec<u8>),
    /// Overwrite from this offset with these bytes (the length stays).
    Overwrite(usize, Vec<u8>),
    /// Append the first `n` bytes of one more valid frame (a crash mid-write).
    TornAppend(usize),
    /// Append arbitrary bytes.
    Garbage(Vec<u8>),
}

fn damage() -> impl Strategy<Value = Damage> {
    prop_oneof![
        any::<usize>().prop_map(Damage::Truncate),
        (any::<usize>(), prop::collection::vec(1u8..=255, 1..4)).prop_map(|(at, x)| Damage::Flip(at, x)),
        (any::<usize>(), prop::collection::vec(any::<u8>(), 1..24)).prop_map(|(at, b)| Damage::Overwrite(at, b)),
        any::<usize>().prop_map(Damage::TornAppend),
        prop::collection::vec(any::<u8>(), 1..40).prop_map(Damage::Garbage),
    ]
}

/// Writes `entries` through `Journal::append`; returns the byte offset where each frame ends.
fn write_journal(path: &Path, entries: &[JournalEntry]) -> Vec<usize> {
    let (mut j, old) = Journal::open(path).expect("open a new journal");
    assert!(old.is_empty());
    let mut ends = Vec::new();
    for e in entries {
        j.append(e).expect("append");
        ends.push(std::fs::metadata(path).expect("metadata").len() as usize);
    }
    ends
}

/// Frames wholly inside the first `len` bytes.
fn complete_frames(ends: &[usize], len: usize) -> usize {
    ends.iter().take_while(|&&end| end <= len).count()
}

/// The bytes of a frame holding `e`, as `Journal::append` writes it (read back from a scratch
/// journal, so this test does not restate the format).
fn frame_of(e: &JournalEntry) -> Vec<u8> {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("one");
    write_journal(&path, std::slice::from_ref(e));
    std::fs::read(&path).expect("read")
}

proptest! {
    #![proptest_config(config(160))]

    #[test]
    fn damaged_journals_replay_a_written_prefix_or_fail_clearly(entries in prop::collection::vec(entry(), 1..10), extra in entry(), damage in damage()) {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("data/base.journal");
        let ends = write_journal(&path, &entries);
        let mut bytes = std::fs::read(&path).expect("read");
        let total = bytes.len();
        let last_start = if ends.len() > 1 { ends[ends.len() - 2] } else { 0 };
        // What the damage allows: `exact` entries, or at least `at_least`; `must_fail` when a
        // frame before the last was changed (its successors are intact, so it is no torn tail).
        let (mut exact, mut at_least, mut must_fail) = (None, 0, false);
        match &damage {
            Damage::Truncate(at) => {
                let at = at % (total + 1);
                bytes.truncate(at);
                exact = Some(complete_frames(&ends, at));
            }
            Damage::Flip(at, x) | Damage::Overwrite(at, x) => {
                let at = at % total;
                let before = bytes.clone();
                for (k, b) in x.iter().enumerate().filter(|(k, _)| at + k < total) {
                    if matches!(damage, Damage::Flip(..)) { bytes[at + k] ^= b } else { bytes[at + k] = *b }
                }
                let changed = bytes != before;
                at_least = complete_frames(&ends, at);
                if !changed {
                    exact = Some(entries.len());
                } else if at + x.len() <= last_start {
                    must_fail = true;
                }
            }
            Damage::TornAppend(n) => {
                let frame = frame_of(&extra);
                bytes.extend_from_slice(&frame[..n % frame.len()]);
                exact = Some(entries.len());
            }
            Damage::Garbage(g) => {
                bytes.extend_from_slice(g);
                at_least = entries.len();
            }
        }
        std::fs::write(&path, &bytes).expect("write damaged journal");

        match read_journal(&path) {
            Ok(back) => {
                prop_assert!(back.len() <= entries.len() && back[..] == entries[..back.len()], "replayed entries that were not written: {:?}", back);
                if let Some(n) = exact {
                    prop_assert_eq!(back.len(), n);
                }
                prop_assert!(back.len() >= at_least, "lost intact entries: {} of {}", back.len(), at_least);
                prop_assert!(!must_fail, "a damaged frame before the last was taken for a torn tail: {} of {} entries replayed", back.len(), entries.len());
                // Opening cuts the torn tail; new entries then follow the good prefix.
                let (mut j, opened) = Journal::open(&path).expect("open what read_journal accepted");
                prop_assert_eq!(&opened, &back);
                j.append(&extra).expect("append after recovery");
                drop(j);
                let again = read_journal(&path).expect("reread");
                prop_assert_eq!(again.len(), back.len() + 1);
                prop_assert_eq!(&again[..back.len()], &back[..]);
                prop_assert_eq!(again.last(), Some(&extra));
            }
            Err(e) => {
                prop_assert!(exact.is_none(), "a truncated or torn journal must replay, got {e}");
                let JournalError::Corrupt { offset, .. } = &e else { return Err(TestCaseError::fail(format!("not a corruption error: {e}"))) };
                let text = e.to_string();
                prop_assert!(text.contains(&path.display().to_string()) && text.contains(&format!("corrupt at byte {offset}")), "{text}");
                // The offset is where a frame starts, and no intact frame precedes a later one.
                let starts: Vec<usize> = std::iter::once(0).chain(ends.iter().copied()).collect();
                prop_assert!(starts.contains(&(*offset as usize)), "offset {} is not a frame start {:?}", offset, starts);
                let intact_end = if at_least == 0 { 0 } else { ends[at_least - 1] };
                prop_assert!(*offset as usize >= intact_end, "offset {} inside the intact prefix ending at {}", offset, intact_end);
                // A journal that does not open is left as it was, for inspection.
                prop_assert!(Journal::open(&path).is_err());
                prop_assert_eq!(std::fs::read(&path).expect("read"), bytes);
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Restore with duplicated entries

fn paper() -> Scenario {
    team_model::embedded::paper()
}

/// A journal as the base station writes it: for each of the first `faults` scheduled failures
/// the accepted fault, then its decision; a robot lost and back in between when `team_change`;
/// the assembly of every reconfiguration when `assemble`; and, when `in_flight`, one more fault
/// accepted but not decided (the station died planning it). Returns the journal and the station.
fn simulate(s: &Scenario, faults: usize, team_change: Option<usize>, assemble: bool, in_flight: bool) -> (Vec<JournalEntry>, StationCore) {
    let mut st = StationCore::new(s, Policy::Exact);
    let poses = s.initial_poses();
    let clustered: Vec<[f64; 3]> = (0..s.robot_count()).map(|i| [0.02 * i as f64, 0.0, 0.0]).collect();
    let mut journal = Vec::new();
    let failures = s.failures();
    for (k, &(tick, robot, sensor)) in failures.iter().enumerate().take(faults + in_flight as usize) {
        journal.push(JournalEntry::FaultAccepted { robot: robot as u32, sensor: sensor as u32, detected_tick: tick, received_tick: tick + 1 });
        if k == faults {
            break; // accepted, not decided
        }
        let record = st.decide(Fault { detected_tick: tick, robot, sensor }, tick + 1, &poses).expect("a new fault is decided");
        journal.push(JournalEntry::Decision { robot: robot as u32, sensor: sensor as u32, detected_tick: tick, state: st.team_state(tick + 1), record: record_json(&record) });
        if assemble {
            if let Some(record) = st.check_assembly(tick + 20, &clustered) {
                let runtime::records::BaseRecord::Assembled { epoch, tick } = record else { panic!("not an assembly: {record:?}") };
                journal.push(JournalEntry::Assembled { epoch, tick });
            }
        }
        if team_change == Some(k) {
            for (lost, rejoined) in [(1u128 << 1, 0), (0, 1u128 << 1)] {
                if let Some(record) = st.change_team(lost, rejoined, tick + 30, &poses) {
                    let bits = |m: u128| (0..128u32).filter(|i| m >> i & 1 == 1).collect::<Vec<_>>();
                    journal.push(JournalEntry::TeamChanged { lost: bits(lost), rejoined: bits(rejoined), state: st.team_state(tick + 30), record: record_json(&record) });
                }
            }
        }
    }
    (journal, st)
}

fn restored(s: &Scenario, journal: &[JournalEntry]) -> (StationCore, Vec<Fault>) {
    let mut st = StationCore::new(s, Policy::Exact);
    let in_flight = st.restore(journal);
    (st, in_flight)
}

proptest! {
    #![proptest_config(config(24))]

    /// Entries appended twice (right after the original, or later) change nothing: each fault is
    /// applied once, the state is the one the journal describes, and a replayed fault is not new.
    #[test]
    fn duplicated_entries_are_applied_once(faults in 0usize..=5, team_change in prop::option::of(0usize..5), assemble in any::<bool>(), in_flight in any::<bool>(), copies in prop::collection::vec((any::<usize>(), any::<usize>()), 1..5)) {
        let s = paper();
        let (journal, live) = simulate(&s, faults, team_change, assemble, in_flight);
        let (clean, clean_in_flight) = restored(&s, &journal);
        // Without duplicates: what the live station published.
        prop_assert_eq!(clean.message(7), live.message(7));
        prop_assert_eq!(clean.graph(), live.graph());
        let failures = s.failures();
        let expected_in_flight: Vec<Fault> = if in_flight { failures.get(faults).map(|&(tick, robot, sensor)| Fault { detected_tick: tick, robot, sensor }).into_iter().collect() } else { vec![] };
        prop_assert_eq!(&clean_in_flight, &expected_in_flight);

        let mut doubled = journal.clone();
        for &(pick, at) in &copies {
            let k = pick % journal.len().max(1);
            let Some(e) = journal.get(k) else { continue };
            // Re-append at or after the original position (a retried append, a replayed log).
            let pos = k + 1 + at % (doubled.len() - k);
            doubled.insert(pos.min(doubled.len()), e.clone());
        }
        let (twice, twice_in_flight) = restored(&s, &doubled);
        prop_assert_eq!(twice.message(7), clean.message(7), "duplicates changed the restored state");
        prop_assert_eq!(twice.resources(), clean.resources());
        prop_assert_eq!(&twice_in_flight, &clean_in_flight, "duplicates changed the faults in flight");
        // Each decided fault is applied exactly once: deciding it again is refused.
        let mut again = twice;
        for &(tick, robot, sensor) in failures.iter().take(faults) {
            let f = Fault { detected_tick: tick, robot, sensor };
            prop_assert!(!again.is_new(&f));
            prop_assert!(again.decide(f, 9999, &s.initial_poses()).is_none(), "fault {f:?} applied twice");
        }
        prop_assert_eq!(again.resources(), &s.resources_after_failures(faults)[..]);
    }
}

/// Entries naming robots or sensors outside the scenario (a journal from another scenario's
/// run in the same directory) are not applied and not returned in flight, so the restarted
/// station neither panics nor indexes outside its team.
#[test]
fn foreign_entries_are_ignored_by_restore() {
    let s = paper();
    let (journal, _) = simulate(&s, 2, None, false, false);
    let mut foreign = journal.clone();
    foreign.push(JournalEntry::FaultAccepted { robot: 40, sensor: 0, detected_tick: 5, received_tick: 6 });
    foreign.push(JournalEntry::FaultAccepted { robot: 0, sensor: 31, detected_tick: 5, received_tick: 6 });
    foreign.push(JournalEntry::FaultAccepted { robot: u32::MAX, sensor: u32::MAX, detected_tick: 5, received_tick: 6 });
    let (clean, _) = restored(&s, &journal);
    let (st, in_flight) = restored(&s, &foreign);
    assert!(in_flight.is_empty(), "foreign faults returned in flight: {in_flight:?}");
    assert_eq!(st.message(3), clean.message(3));
}

/// Every combination of a few faults, a team change after any of them, assemblies and a fault in
/// flight: the restored station publishes what the live one did.
#[test]
fn restore_matches_the_live_station() {
    let s = paper();
    for faults in 0..=3 {
        for team_change in std::iter::once(None).chain((0..faults).map(Some)) {
            for assemble in [false, true] {
                let (journal, live) = simulate(&s, faults, team_change, assemble, true);
                let (back, in_flight) = restored(&s, &journal);
                let case = format!("{faults} faults, team change {team_change:?}, assemble {assemble}");
                assert_eq!(back.message(7), live.message(7), "{case}");
                assert_eq!(in_flight.len(), 1, "{case}");
            }
        }
    }
}
