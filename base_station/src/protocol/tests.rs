use super::*;
use planner::Policy;
use ipc_types::Verdict;
use team_model::Scenario;

const DEADLINE: Duration = Duration::from_millis(100);
const GRACE: Duration = Duration::from_secs(3);
const MS: Duration = Duration::from_millis(1);

fn paper() -> Scenario {
    team_model::embedded::paper()
}

fn config(mode: Mode, bridged: bool) -> StationConfig {
    StationConfig { mode, deadline: DEADLINE, bridged, robot_lost_grace: GRACE, plan_delay: Duration::ZERO }
}

fn station_with(s: &Scenario, config: StationConfig, saved: &Saved, now: Instant) -> StationProtocol {
    StationProtocol::new(StationCore::new(s, Policy::Exact), config, saved, now)
}

/// A fresh lockstep station on one host, its start-up outputs taken.
fn station(s: &Scenario, now: Instant) -> StationProtocol {
    let mut st = station_with(s, config(Mode::Lockstep, false), &Saved::default(), now);
    let _ = drain(&mut st);
    st
}

fn drain(st: &mut StationProtocol) -> Vec<Output> {
    std::iter::from_fn(|| st.poll_output()).collect()
}

fn world_tick(s: &Scenario, tick: u64, flags: u32) -> Box<WorldTick> {
    let mut t = Box::new(WorldTick::zeroed());
    t.tick = tick;
    t.flags = flags;
    t.robot_count = s.robot_count() as u32;
    t.alive = all_robots(s.robot_count());
    for (i, pose) in s.initial_poses().into_iter().enumerate() {
        t.poses[i] = pose;
    }
    t
}

fn status(robot: usize, tick: u64, healthy: SensorSet) -> Box<AgentStatus> {
    let mut m = Box::new(AgentStatus::zeroed());
    m.robot = robot as u32;
    m.tick = tick;
    m.healthy_sensors = healthy;
    m
}

fn report(fault: (u64, usize, usize), report_id: u64) -> FaultReport {
    let (detected_tick, robot, sensor) = fault;
    FaultReport { robot: robot as u32, sensor: sensor as u32, detected_tick, report_id }
}

/// Begins tick `t`, and hands in the status of tick `t` of every robot but the `silent` ones
/// (each believing its scenario sensors healthy but the `failed` ones) and the `reports`.
fn begin(st: &mut StationProtocol, s: &Scenario, t: u64, silent: &[usize], failed: &[(u64, usize, usize)], reports: &[FaultReport], now: Instant) {
    st.handle_world_tick(&world_tick(s, t, 0));
    assert!(st.ready());
    st.advance(now);
    assert_eq!(st.waiting_for(), Waiting::Statuses);
    for r in reports {
        st.handle_report(r);
    }
    for i in (0..s.robot_count()).filter(|i| !silent.contains(i)) {
        let gone = failed.iter().filter(|f| f.1 == i).fold(0, |m, f| m | 1 << f.2);
        st.handle_status(&status(i, t, s.initial_resources[i] & !gone));
    }
}

/// Tick `t` with every status and these reports, decided at once.
fn tick(st: &mut StationProtocol, s: &Scenario, t: u64, failed: &[(u64, usize, usize)], reports: &[FaultReport], now: Instant) -> Vec<Output> {
    begin(st, s, t, &[], failed, reports, now);
    assert!(st.ready(), "tick {t}: every status and report is in");
    st.advance(now);
    assert_eq!(st.waiting_for(), Waiting::Tick);
    drain(st)
}

/// The outputs by kind, journal entries by theirs.
fn kinds(out: &[Output]) -> Vec<&'static str> {
    out.iter()
        .map(|o| match o {
            Output::JournalAppend(JournalEntry::FaultAccepted { .. }) => "journal fault",
            Output::JournalAppend(JournalEntry::Decision { .. }) => "journal decision",
            Output::JournalAppend(JournalEntry::Assembled { .. }) => "journal assembled",
            Output::JournalAppend(JournalEntry::TeamChanged { .. }) => "journal team",
            Output::Record { .. } => "record",
            Output::RecordAgain { .. } => "record again",
            Output::Ack(_) => "ack",
            Output::PublishGraph(_) => "graph",
            Output::PublishGraphAgain(_) => "graph again",
            Output::Pause(_) => "pause",
        })
        .collect()
}

/// The records written, `decision_ms` (wall time) set to zero.
fn records(out: &[Output]) -> Vec<(u64, BaseRecord)> {
    out.iter()
        .filter_map(|o| match o {
            Output::Record { seq, record } => {
                let mut r = record.clone();
                if let BaseRecord::Fault { decision_ms, .. } = &mut r {
                    *decision_ms = 0.0;
                }
                Some((*seq, r))
            }
            _ => None,
        })
        .collect()
}

fn journaled(out: &[Output]) -> Vec<JournalEntry> {
    out.iter().filter_map(|o| if let Output::JournalAppend(e) = o { Some(e.clone()) } else { None }).collect()
}

fn graphs(out: &[Output]) -> Vec<(bool, u64, u64)> {
    out.iter()
        .filter_map(|o| match o {
            Output::PublishGraph(g) => Some((false, g.epoch, g.decided_tick)),
            Output::PublishGraphAgain(g) => Some((true, g.epoch, g.decided_tick)),
            _ => None,
        })
        .collect()
}

#[test]
fn a_tick_journals_then_records_then_acknowledges_then_publishes() {
    let s = paper();
    let t0 = Instant::now();
    let f = s.failures()[0]; // robot 7 sensor 4: reconfigured
    let mut st = station(&s, t0);
    let out = tick(&mut st, &s, f.0 + 2, &[f], &[report(f, 1)], t0);
    assert_eq!(kinds(&out), ["journal fault", "journal decision", "record", "ack", "graph"]);
    assert_eq!(out[3], Output::Ack(FaultAck { robot: 6, sensor: 3, report_id: 1 }));
    assert_eq!(graphs(&out), [(false, 2, f.0 + 2)]);
    // Chaos testing: the pause falls between the accepted fault and its decision.
    let mut chaos = station_with(&s, StationConfig { plan_delay: 7 * MS, ..config(Mode::Lockstep, false) }, &Saved::default(), t0);
    let _ = drain(&mut chaos);
    let out = tick(&mut chaos, &s, f.0 + 2, &[f], &[report(f, 1)], t0);
    assert_eq!(kinds(&out), ["journal fault", "pause", "journal decision", "record", "ack", "graph"]);
    assert_eq!(out[1], Output::Pause(7 * MS));
    assert_eq!(kinds(&tick(&mut chaos, &s, f.0 + 3, &[f], &[], t0)), ["graph"], "no fault, no pause");
}

#[test]
fn a_duplicate_fault_report_is_acknowledged_each_time_but_journaled_and_decided_once() {
    let s = paper();
    let t0 = Instant::now();
    let f = s.failures()[0];
    let mut st = station(&s, t0);
    // The report and a resent copy in one tick, another copy a tick later (its ack was lost).
    let out = tick(&mut st, &s, f.0 + 2, &[f], &[report(f, 1), report(f, 2)], t0);
    assert_eq!(kinds(&out), ["journal fault", "journal decision", "record", "ack", "ack", "graph"]);
    let acks: Vec<_> = out.iter().filter_map(|o| if let Output::Ack(a) = o { Some(a.report_id) } else { None }).collect();
    assert_eq!(acks, [1, 2]);
    let out = tick(&mut st, &s, f.0 + 3, &[f], &[report(f, 3)], t0);
    assert_eq!(kinds(&out), ["ack", "graph"]);
    assert_eq!(graphs(&out), [(false, 2, f.0 + 3)], "no new epoch");
}

#[test]
fn reports_in_another_order_give_the_same_decisions() {
    let s = paper();
    let t0 = Instant::now();
    let failures = s.failures();
    let (a, b, c) = (failures[0], failures[1], failures[2]);
    let at = c.0 + 2;
    let decide = |order: &[(u64, usize, usize)]| {
        let mut st = station(&s, t0);
        let reports: Vec<_> = order.iter().map(|&f| report(f, 1)).collect();
        let out = tick(&mut st, &s, at, order, &reports, t0);
        (records(&out), graphs(&out), st.core().resources().to_vec())
    };
    let first = decide(&[a, b, c]);
    assert_eq!(first, decide(&[c, a, b]));
    assert_eq!(first, decide(&[b, c, a]));
    let order: Vec<_> = first.0.iter().map(|(seq, r)| if let BaseRecord::Fault { robot, sensor, .. } = r { (*seq, *robot, *sensor) } else { panic!("{r:?}") }).collect();
    assert_eq!(order, [(0, a.1 + 1, a.2 + 1), (1, b.1 + 1, b.2 + 1), (2, c.1 + 1, c.2 + 1)], "in (tick, robot, sensor) order");
    assert_eq!(first.1, [(false, 4, at)]);
}

#[test]
fn a_tick_waits_for_the_report_of_a_fault_that_a_status_shows() {
    let s = paper();
    let t0 = Instant::now();
    let f = s.failures()[0];
    let mut st = station(&s, t0);
    // Across hosts the status can come before the report sent before it.
    begin(&mut st, &s, f.0 + 2, &[], &[f], &[], t0);
    assert!(!st.ready());
    st.handle_report(&report(f, 1));
    assert!(st.ready());
    st.advance(t0);
    assert_eq!(records(&drain(&mut st)).len(), 1);
    assert_eq!(st.deadline_misses(), 0);
}

#[test]
fn a_tick_whose_statuses_miss_the_deadline_is_counted_and_still_decided() {
    let s = paper();
    let t0 = Instant::now();
    let f = s.failures()[0];
    let mut st = station(&s, t0);
    begin(&mut st, &s, f.0 + 2, &[2], &[f], &[report(f, 1)], t0);
    assert!(!st.ready(), "robot 3 has not answered");
    assert_eq!(st.poll_timeout(), Some(t0 + DEADLINE));
    st.advance(t0);
    st.handle_timeout(t0 + DEADLINE - MS);
    assert!(drain(&mut st).is_empty() && st.waiting_for() == Waiting::Statuses, "not before the deadline");
    st.handle_timeout(t0 + DEADLINE);
    assert_eq!(st.deadline_misses(), 1);
    let out = drain(&mut st);
    assert_eq!(kinds(&out), ["journal fault", "journal decision", "record", "ack", "graph"]);
    assert_eq!(graphs(&out), [(false, 2, f.0 + 2)]);
    assert_eq!(st.waiting_for(), Waiting::Tick);
    // A status of a later tick answers this one (a station a tick behind catches up).
    st.handle_world_tick(&world_tick(&s, f.0 + 3, 0));
    st.advance(t0 + DEADLINE);
    for i in 0..s.robot_count() {
        st.handle_status(&status(i, f.0 + 4, s.initial_resources[i] & if i == f.1 { !(1 << f.2) } else { !0 }));
    }
    assert!(st.ready());
}

#[test]
fn a_robot_silent_past_the_grace_period_is_lost_and_rejoins_when_heard_again() {
    let s = paper();
    let t0 = Instant::now();
    let mut st = station(&s, t0);
    let _ = tick(&mut st, &s, 0, &[], &[], t0);
    // Robot 2 falls silent: a deadline each tick, lost only after the grace period.
    let at = t0 + GRACE - DEADLINE;
    begin(&mut st, &s, 1, &[1], &[], &[], at - DEADLINE);
    st.handle_timeout(at);
    assert_eq!(kinds(&drain(&mut st)), ["graph"]);
    assert_eq!(st.core().alive(), all_robots(9));
    let at = t0 + GRACE + MS;
    begin(&mut st, &s, 2, &[1], &[], &[], at - DEADLINE);
    st.handle_timeout(at);
    let out = drain(&mut st);
    assert_eq!(kinds(&out), ["journal team", "record", "graph"]);
    let Some((_, BaseRecord::TeamChanged { lost, rejoined, alive, .. })) = records(&out).pop() else { panic!("{out:?}") };
    assert_eq!((lost, rejoined, alive), (vec![2], vec![], vec![1, 3, 4, 5, 6, 7, 8, 9]));
    assert!(matches!(&journaled(&out)[0], JournalEntry::TeamChanged { lost, state, .. } if lost == &[1] && state.alive == all_robots(9) & !2));
    assert_eq!(st.deadline_misses(), 2);
    // The others' statuses now suffice.
    begin(&mut st, &s, 3, &[1], &[], &[], at);
    assert!(st.ready());
    st.advance(at);
    assert_eq!(kinds(&drain(&mut st)), ["graph"]);
    // Restarted, it says hello: it rejoins.
    begin(&mut st, &s, 4, &[1], &[], &[], at);
    st.handle_status(&status(1, AgentStatus::HELLO, s.initial_resources[1]));
    st.advance(at);
    let out = drain(&mut st);
    let Some((_, BaseRecord::TeamChanged { lost, rejoined, alive, .. })) = records(&out).pop() else { panic!("{out:?}") };
    assert_eq!((lost, rejoined, alive.len()), (vec![], vec![2], 9));
    assert_eq!(st.core().alive(), all_robots(9));
    assert_eq!(st.deadline_misses(), 2);
}

#[test]
fn a_restarted_station_decides_the_fault_in_flight_and_restores_the_missing_records() {
    let s = paper();
    let t0 = Instant::now();
    let failures = s.failures();
    let (a, b) = (failures[0], failures[1]);
    // What the predecessor did: two faults decided.
    let mut first = station(&s, t0);
    let mut out = tick(&mut first, &s, a.0 + 2, &[a], &[report(a, 1)], t0);
    out.extend(tick(&mut first, &s, b.0 + 2, &[a, b], &[report(b, 1)], t0));
    let (journal, written) = (journaled(&out), records(&out));
    assert_eq!(written.len(), 2);
    let record = |seq: usize| match &out.iter().filter(|o| matches!(o, Output::Record { .. })).nth(seq) {
        Some(Output::Record { record, .. }) => record.clone(),
        other => panic!("{other:?}"),
    };

    // Killed after journaling the second fault, before deciding it: decided with the first tick.
    let saved = Saved { journal: journal[..3].to_vec(), records: vec![record(0)] };
    let mut st = station_with(&s, config(Mode::Lockstep, false), &saved, t0);
    let start = drain(&mut st);
    assert_eq!(kinds(&start), ["record again", "graph"]);
    assert_eq!(start[0], Output::RecordAgain { seq: 0, record: record(0) });
    assert_eq!(graphs(&start), [(false, 2, u64::MAX)]);
    // Its report comes again (not acknowledged): acknowledged, not journaled twice.
    let out = tick(&mut st, &s, b.0 + 5, &[a, b], &[report(b, 1)], t0);
    assert_eq!(kinds(&out), ["journal decision", "record", "ack", "graph"]);
    assert_eq!(records(&out)[0].0, 1);
    assert!(matches!(records(&out)[0].1, BaseRecord::Fault { verdict: Verdict::Benign, epoch: 3, decided_tick, .. } if decided_tick == b.0 + 5));
    assert_eq!(st.core().resources(), first.core().resources());

    // Killed after journaling the second decision, before recording it: the record is restored.
    let saved = Saved { journal: journal.clone(), records: vec![record(0)] };
    let mut st = station_with(&s, config(Mode::Lockstep, false), &saved, t0);
    let start = drain(&mut st);
    assert_eq!(kinds(&start), ["record again", "record", "graph"]);
    assert_eq!(start[1], Output::Record { seq: 1, record: journal[3].record().unwrap() });
    assert_eq!(records(&start), written[1..]);
    assert_eq!(graphs(&start), [(false, 3, u64::MAX)]);
    // Nothing left in flight.
    assert_eq!(kinds(&tick(&mut st, &s, b.0 + 5, &[a, b], &[], t0)), ["graph"]);

    // Every record in hand: all sent again, none written.
    let saved = Saved { journal, records: vec![record(0), record(1)] };
    let mut st = station_with(&s, config(Mode::Lockstep, false), &saved, t0);
    assert_eq!(kinds(&drain(&mut st)), ["record again", "record again", "graph"]);
    assert_eq!(st.core().epoch(), 3);
}

#[test]
fn the_start_up_graph_is_repeated_until_the_first_tick_and_across_hosts_while_statuses_are_awaited() {
    let s = paper();
    let t0 = Instant::now();
    let mut st = station_with(&s, config(Mode::Lockstep, false), &Saved::default(), t0);
    assert_eq!(graphs(&drain(&mut st)), [(false, 1, u64::MAX)]);
    assert_eq!(st.poll_timeout(), Some(t0 + STARTUP_REPEAT));
    st.handle_timeout(t0 + STARTUP_REPEAT / 2);
    assert!(drain(&mut st).is_empty());
    st.handle_timeout(t0 + STARTUP_REPEAT);
    assert_eq!(graphs(&drain(&mut st)), [(true, 1, u64::MAX)]);
    assert_eq!(st.poll_timeout(), Some(t0 + 2 * STARTUP_REPEAT));
    // After the first tick, on one host: only the graph of each tick.
    let t1 = t0 + IDLE_WAIT;
    begin(&mut st, &s, 0, &[], &[], &[], t1);
    assert_eq!(st.poll_timeout(), Some(t1 + DEADLINE));
    st.advance(t1);
    assert_eq!(graphs(&drain(&mut st)), [(false, 1, 0)]);
    assert_eq!(st.poll_timeout(), Some(t1 + IDLE_WAIT));
    st.handle_timeout(t1 + IDLE_WAIT);
    assert!(drain(&mut st).is_empty());
    assert_eq!(st.waiting_for(), Waiting::Tick);

    // Across hosts: also the last graph while a tick's statuses are awaited.
    let mut st = station_with(&s, config(Mode::Lockstep, true), &Saved::default(), t0);
    let _ = tick(&mut st, &s, 0, &[], &[], t0);
    assert_eq!(st.poll_timeout(), Some(t0 + IDLE_WAIT), "not while waiting for a tick");
    begin(&mut st, &s, 1, &[4], &[], &[], t0 + 10 * MS);
    assert_eq!(st.poll_timeout(), Some(t0 + STARTUP_REPEAT));
    st.handle_timeout(t0 + STARTUP_REPEAT);
    assert_eq!(graphs(&drain(&mut st)), [(true, 1, 0)]);
    assert_eq!(st.poll_timeout(), Some(t0 + 2 * STARTUP_REPEAT));
    st.handle_timeout(t0 + 10 * MS + DEADLINE);
    assert_eq!(graphs(&drain(&mut st)), [(true, 1, 0), (false, 1, 1)], "the repeat was due too");
    assert_eq!(st.deadline_misses(), 1);
}

#[test]
fn the_newest_tick_is_taken_and_the_final_one_ends_the_station() {
    let s = paper();
    let t0 = Instant::now();
    let mut st = station(&s, t0);
    for t in [3, 5, 4] {
        st.handle_world_tick(&world_tick(&s, t, 0));
    }
    st.advance(t0);
    for i in 0..s.robot_count() {
        st.handle_status(&status(i, 4, s.initial_resources[i]));
    }
    assert!(!st.ready(), "tick 5 is handled: a status of tick 4 does not answer it");
    for i in 0..s.robot_count() {
        st.handle_status(&status(i, 5, s.initial_resources[i]));
    }
    st.advance(t0);
    assert_eq!(graphs(&drain(&mut st)), [(false, 1, 5)]);
    st.handle_world_tick(&world_tick(&s, 6, WORLD_TICK_FINAL));
    st.handle_world_tick(&world_tick(&s, 5, 0));
    st.advance(t0);
    assert_eq!(st.waiting_for(), Waiting::Finished);
    assert_eq!(st.poll_timeout(), None);
    assert!(drain(&mut st).is_empty());
}

#[test]
fn in_realtime_mode_a_tick_is_decided_with_what_arrived() {
    let s = paper();
    let t0 = Instant::now();
    let f = s.failures()[0];
    let mut st = station_with(&s, config(Mode::Realtime, false), &Saved::default(), t0);
    let _ = drain(&mut st);
    st.handle_world_tick(&world_tick(&s, f.0 + 2, 0));
    st.advance(t0);
    assert!(st.ready(), "no status needed");
    st.handle_report(&report(f, 1));
    st.advance(t0);
    assert_eq!(kinds(&drain(&mut st)), ["journal fault", "journal decision", "record", "ack", "graph"]);
    assert_eq!(st.deadline_misses(), 0);
}

#[test]
fn messages_naming_robots_or_sensors_beyond_the_team_are_ignored() {
    let s = paper();
    let t0 = Instant::now();
    let mut st = station(&s, t0);
    begin(&mut st, &s, 0, &[], &[], &[], t0);
    st.handle_status(&status(9, 0, 0));
    st.handle_status(&status(500, 0, 0));
    st.handle_report(&FaultReport { robot: 200, sensor: 0, detected_tick: 0, report_id: 1 });
    st.handle_report(&FaultReport { robot: 0, sensor: 40, detected_tick: 0, report_id: 1 });
    st.advance(t0);
    assert_eq!(kinds(&drain(&mut st)), ["graph"]);
}

#[test]
fn the_grace_period_and_the_plan_delay_are_checked_with_clear_errors() {
    assert_eq!(robot_lost_grace(3.0), Ok(Duration::from_secs(3)));
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e30] {
        let e = robot_lost_grace(bad).unwrap_err();
        assert!(e.contains("--robot-lost-grace-s") && e.contains(&bad.to_string()), "{e}");
    }
    assert_eq!(plan_delay(None), Ok(Duration::ZERO));
    assert_eq!(plan_delay(Some("250")), Ok(Duration::from_millis(250)));
    let e = plan_delay(Some("soon")).unwrap_err();
    assert!(e.contains(PLAN_DELAY_ENV) && e.contains("\"soon\""), "{e}");
}

#[test]
fn the_status_wait_yields_on_one_host_only() {
    let s = paper();
    let t0 = Instant::now();
    assert!(station_with(&s, config(Mode::Lockstep, false), &Saved::default(), t0).status_wait_yields());
    assert!(!station_with(&s, config(Mode::Lockstep, true), &Saved::default(), t0).status_wait_yields());
}
