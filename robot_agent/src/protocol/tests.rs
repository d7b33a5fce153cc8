use super::*;
use crate::agent::{OutgoingReport, REPORT_RETRY_TICKS};
use team_model::graph::all_robots;
use team_model::Scenario;

const DEADLINE: Duration = Duration::from_millis(200);

fn paper() -> Scenario {
    team_model::embedded::paper()
}

fn agent(s: &Scenario, me: usize, mode: Mode, bridged: bool, now: Instant) -> AgentProtocol {
    let config = AgentConfig { mode, deadline: DEADLINE, bridged };
    AgentProtocol::new(AgentCore::new(s, me).unwrap(), s.robot_count(), config, now)
}

fn drain(a: &mut AgentProtocol) -> Vec<Output> {
    std::iter::from_fn(|| a.poll_output()).collect()
}

/// WorldTick `tick` at the scenario's start poses; robot `me`'s sensors in `with_data` give zeros.
fn world_tick(s: &Scenario, tick: u64, flags: u32, me: usize, with_data: u32) -> Box<WorldTick> {
    let mut t = Box::new(WorldTick::zeroed());
    t.tick = tick;
    t.flags = flags;
    t.robot_count = s.robot_count() as u32;
    t.alive = all_robots(s.robot_count());
    for (i, pose) in s.initial_poses().into_iter().enumerate() {
        t.poses[i] = pose;
    }
    let rows = AgentCore::new(s, me).unwrap().rows_for(with_data);
    t.readings[me].sensors_with_data = with_data;
    t.readings[me].row_count = rows as u32;
    t
}

/// Robot `robot`'s measurement of `tick`, from all its sensors of the scenario.
fn share_of(s: &Scenario, robot: usize, tick: u64) -> Box<SharedMeasurement> {
    let sensors = s.initial_resources[robot];
    let rows = AgentCore::new(s, robot).unwrap().rows_for(sensors);
    let mut m = Box::new(SharedMeasurement::zeroed());
    m.robot = robot as u32;
    m.tick = tick;
    m.set_rows(sensors, &vec![0.0; rows]).unwrap();
    m
}

fn desired(s: &Scenario, epoch: u64, decided_tick: u64, graph: &Graph) -> Box<DesiredGraph> {
    let n = s.robot_count();
    let mut g = Box::new(DesiredGraph::zeroed());
    g.epoch = epoch;
    g.robot_count = n as u32;
    g.alive = all_robots(n);
    g.decided_tick = decided_tick;
    for i in 0..n {
        g.adjacency[i] = graph.neighbour_bits(i);
        g.resources[i] = s.initial_resources[i];
    }
    g
}

fn mask(robots: &[usize]) -> u128 {
    robots.iter().fold(0, |m, &j| m | 1u128 << j)
}

fn record(outputs: &[Output]) -> &AgentRecord {
    outputs.iter().find_map(|o| if let Output::Record(r) = o { Some(r) } else { None }).expect("a record")
}

fn reports(outputs: &[Output]) -> Vec<FaultReport> {
    outputs.iter().filter_map(|o| if let Output::Report(r) = o { Some(*r) } else { None }).collect()
}

/// Runs tick `t` of robot `me` with `with_data` and no neighbour's measurement: it ends at the
/// deadline.
fn tick_alone(s: &Scenario, a: &mut AgentProtocol, t: u64, with_data: u32, now: Instant) -> Vec<Output> {
    a.handle_world_tick(&world_tick(s, t, 0, a.core().robot(), with_data));
    a.advance(now).unwrap();
    assert_eq!(a.waiting_for(), Waiting::Shares);
    a.handle_timeout(now + DEADLINE).unwrap();
    assert_eq!(a.waiting_for(), Waiting::Tick);
    drain(a)
}

#[test]
fn the_hello_is_repeated_at_each_idle_wait_until_the_first_tick_only() {
    let s = paper();
    let t0 = Instant::now();
    let mut a = agent(&s, 7, Mode::Lockstep, false, t0);
    assert_eq!(drain(&mut a), vec![Output::Status]);
    assert_eq!(a.status().tick, AgentStatus::HELLO);
    assert_eq!(a.poll_timeout(), Some(t0 + IDLE_WAIT));
    a.handle_timeout(t0 + IDLE_WAIT / 2).unwrap();
    assert!(drain(&mut a).is_empty(), "not before the idle wait is over");
    a.handle_timeout(t0 + IDLE_WAIT).unwrap();
    assert_eq!(drain(&mut a), vec![Output::Status]);
    assert_eq!(a.poll_timeout(), Some(t0 + 2 * IDLE_WAIT));
    let later = t0 + 3 * IDLE_WAIT;
    let _ = tick_alone(&s, &mut a, 0, s.initial_resources[7], later);
    a.handle_timeout(later + DEADLINE + IDLE_WAIT).unwrap();
    assert!(drain(&mut a).is_empty(), "a held world hears no repeated status");
    assert_eq!(a.deadline_misses(), 1, "tick 0 ended at the deadline without its neighbours'");
}

#[test]
fn in_lockstep_a_tick_waits_for_the_graph_in_force_at_it_which_may_come_first() {
    let s = paper();
    let t0 = Instant::now();
    let mut a = agent(&s, 7, Mode::Lockstep, false, t0);
    let mine = s.initial_resources[7];
    let complete = Graph::complete(9).unwrap();
    // The graph decided at tick 4 (in force at tick 5) comes before WorldTick(5).
    a.handle_desired_graph(&desired(&s, 1, 3, &s.initial_graph));
    a.handle_desired_graph(&desired(&s, 2, 4, &complete));
    assert_eq!((a.core().epoch(), a.graph_decided()), (2, Some(4)));
    assert_eq!(a.graph_neighbours(), all_robots(9) & !(1 << 7), "followed at once");
    a.handle_world_tick(&world_tick(&s, 5, WORLD_TICK_GRAPH_SEEN, 7, mine));
    assert!(a.ready());
    a.advance(t0).unwrap();
    assert_eq!((a.share().tick, a.share().epoch), (5, 2));
    // Tick 6 waits: the world had the graph of tick 5, we do not yet.
    a.handle_timeout(t0 + DEADLINE).unwrap();
    assert_eq!(record(&drain(&mut a)).epoch, 2);
    let t1 = t0 + DEADLINE;
    a.handle_world_tick(&world_tick(&s, 6, WORLD_TICK_GRAPH_SEEN, 7, mine));
    assert!(a.tick_pending() && !a.ready());
    a.advance(t1).unwrap();
    assert_eq!(a.waiting_for(), Waiting::Tick, "not begun");
    a.handle_desired_graph(&desired(&s, 2, 5, &complete));
    assert!(a.ready(), "the same epoch, decided at tick 5");
    // Without it the tick begins at the end of the idle wait, a deadline miss.
    let mut b = agent(&s, 7, Mode::Lockstep, false, t0);
    b.handle_world_tick(&world_tick(&s, 6, WORLD_TICK_GRAPH_SEEN, 7, mine));
    assert!(!b.ready());
    b.handle_timeout(t0 + IDLE_WAIT).unwrap();
    assert_eq!((b.waiting_for(), b.deadline_misses(), b.share().epoch), (Waiting::Shares, 1, 0));
    // Realtime mode does not wait for the graph.
    let mut c = agent(&s, 7, Mode::Realtime, false, t0);
    c.handle_world_tick(&world_tick(&s, 6, WORLD_TICK_GRAPH_SEEN, 7, mine));
    assert!(c.ready());
}

#[test]
fn a_desired_graph_of_an_older_epoch_is_ignored_and_a_start_up_graph_does_not_undo_a_decided_one() {
    let s = paper();
    let mut a = agent(&s, 0, Mode::Lockstep, false, Instant::now());
    let initial = a.graph_neighbours();
    a.handle_desired_graph(&desired(&s, 3, 10, &Graph::complete(9).unwrap()));
    assert_eq!((a.core().epoch(), a.graph_neighbours()), (3, all_robots(9) & !1));
    a.handle_desired_graph(&desired(&s, 2, 11, &s.initial_graph));
    assert_eq!((a.core().epoch(), a.graph_neighbours()), (3, all_robots(9) & !1));
    assert_ne!(a.graph_neighbours(), initial);
    // A restarted base station sends its start-up graph again.
    a.handle_desired_graph(&desired(&s, 1, u64::MAX, &s.initial_graph));
    assert_eq!(a.graph_decided(), Some(11));
    let mut fresh = agent(&s, 0, Mode::Lockstep, false, Instant::now());
    fresh.handle_desired_graph(&desired(&s, 1, u64::MAX, &s.initial_graph));
    assert_eq!(fresh.graph_decided(), Some(u64::MAX));
}

#[test]
fn measurements_that_come_before_their_tick_are_kept_and_fused_when_it_begins() {
    let s = paper();
    let t0 = Instant::now();
    let mut a = agent(&s, 7, Mode::Lockstep, false, t0); // robot 8: neighbours 1, 2, 7
    let _ = drain(&mut a);
    assert_eq!(a.shares_wanted(), 0, "no tick: nothing to take");
    for j in [6, 0, 1] {
        a.handle_share(&share_of(&s, j, 1));
    }
    a.handle_share(&share_of(&s, 6, 2)); // one tick further ahead
    let _ = tick_alone(&s, &mut a, 0, s.initial_resources[7], t0);
    a.handle_world_tick(&world_tick(&s, 1, 0, 7, s.initial_resources[7]));
    assert_eq!(a.shares_wanted(), !mask(&[0, 1, 6]), "a tick is here: every robot not yet heard at it");
    a.advance(t0).unwrap();
    assert_eq!(drain(&mut a), vec![Output::Share { to: mask(&[0, 1, 6]) }]);
    assert_eq!(a.shares_wanted(), 0);
    assert!(a.ready(), "all in before the wait");
    a.advance(t0).unwrap();
    let out = drain(&mut a);
    assert_eq!(record(&out).neighbours_heard, vec![1, 2, 7]);
    assert_eq!(a.deadline_misses(), 1, "only tick 0's");
    // Tick 2's measurement of robot 7 was kept too.
    a.handle_world_tick(&world_tick(&s, 2, 0, 7, s.initial_resources[7]));
    a.advance(t0).unwrap();
    assert_eq!(a.shares_wanted(), mask(&[0, 1]));
    a.handle_share(&share_of(&s, 6, 2)); // a duplicate changes nothing
    a.handle_share(&share_of(&s, 0, 2));
    assert_eq!(a.shares_wanted(), mask(&[1]));
}

#[test]
fn measurements_of_non_neighbours_our_own_and_malformed_ones_are_not_fused() {
    let s = paper();
    let t0 = Instant::now();
    let mut a = agent(&s, 7, Mode::Lockstep, false, t0);
    let _ = drain(&mut a);
    a.handle_world_tick(&world_tick(&s, 0, 0, 7, s.initial_resources[7]));
    a.advance(t0).unwrap();
    a.handle_share(&share_of(&s, 3, 0)); // robot 4 is not a neighbour of robot 8
    a.handle_share(&share_of(&s, 7, 0)); // our own, from the history
    let mut bad = share_of(&s, 1, 0);
    let rows = bad.values().len();
    bad.set_rows(bad.sensors, &vec![0.0; rows - 1]).unwrap();
    a.handle_share(&bad);
    assert_eq!(a.shares_wanted(), mask(&[0, 1, 6]), "none of them counts");
    a.handle_share(&share_of(&s, 0, 0));
    a.handle_share(&share_of(&s, 6, 0));
    a.handle_timeout(t0 + DEADLINE).unwrap();
    assert_eq!(record(&drain(&mut a)).neighbours_heard, vec![1, 7]);
    assert_eq!(a.deadline_misses(), 1, "robot 2's did not come");
}

#[test]
fn an_unacknowledged_fault_report_is_sent_again_every_retry_period_until_acknowledged() {
    let s = paper();
    let t0 = Instant::now();
    let mut a = agent(&s, 6, Mode::Lockstep, false, t0); // robot 7: sensor 4 only
    let _ = drain(&mut a);
    let mut sent = Vec::new();
    for t in 0..3 + 2 * REPORT_RETRY_TICKS {
        let out = tick_alone(&s, &mut a, t, 0, t0);
        if t == 2 {
            let save = out.iter().position(|o| matches!(o, Output::SaveState(_)));
            let report = out.iter().position(|o| matches!(o, Output::Report(_)));
            assert!(save.unwrap() < report.unwrap(), "the fault is saved before it is reported");
        }
        sent.extend(reports(&out).into_iter().map(|r| (t, r)));
    }
    let report = FaultReport { robot: 6, sensor: 3, detected_tick: 0, report_id: 1 };
    assert_eq!(sent, vec![(2, report), (12, report), (22, report)]);
    assert_eq!(a.status().unacked_reports, 1);
    a.handle_fault_ack(&FaultAck { robot: 5, sensor: 3, report_id: 1 }); // another robot's
    a.handle_fault_ack(&FaultAck { robot: 6, sensor: 3, report_id: 2 }); // another report
    let out = tick_alone(&s, &mut a, 32, 0, t0);
    assert_eq!(reports(&out), vec![report]);
    a.handle_fault_ack(&FaultAck { robot: 6, sensor: 3, report_id: 1 });
    let out = tick_alone(&s, &mut a, 42, 0, t0);
    assert!(reports(&out).is_empty());
    assert_eq!(a.status().unacked_reports, 0);
    assert!(out.iter().any(|o| matches!(o, Output::SaveState(st) if st.pending.is_empty())), "the ack is saved");
}

#[test]
fn across_hosts_our_measurement_is_sent_again_until_the_tick_ends() {
    let s = paper();
    let t0 = Instant::now();
    let mut a = agent(&s, 7, Mode::Lockstep, true, t0);
    let _ = drain(&mut a);
    a.handle_world_tick(&world_tick(&s, 0, 0, 7, s.initial_resources[7]));
    a.advance(t0).unwrap();
    assert_eq!(drain(&mut a), vec![Output::Share { to: mask(&[0, 1, 6]) }]);
    assert_eq!(a.poll_timeout(), Some(t0 + STARTUP_REPEAT));
    a.handle_timeout(t0 + STARTUP_REPEAT / 2).unwrap();
    assert!(drain(&mut a).is_empty());
    let t1 = t0 + STARTUP_REPEAT;
    a.handle_timeout(t1).unwrap();
    assert_eq!(drain(&mut a), vec![Output::ShareAgain { to: mask(&[0, 1, 6]) }]);
    assert_eq!(a.poll_timeout(), Some(t1 + STARTUP_REPEAT));
    assert_eq!(a.waiting_for(), Waiting::Shares);
    // Within one host, once is enough.
    let mut b = agent(&s, 7, Mode::Lockstep, false, t0);
    b.handle_world_tick(&world_tick(&s, 0, 0, 7, s.initial_resources[7]));
    b.advance(t0).unwrap();
    assert_eq!(b.poll_timeout(), Some(t0 + DEADLINE / 2));
    b.handle_timeout(t1).unwrap();
    assert_eq!(drain(&mut b), vec![Output::Status, Output::Share { to: mask(&[0, 1, 6]) }]);
}

#[test]
fn a_tick_outputs_its_record_command_and_status_in_order_with_the_fused_view() {
    let s = paper();
    let t0 = Instant::now();
    let mut a = agent(&s, 7, Mode::Realtime, false, t0); // robot 8 has sensor 1
    let _ = drain(&mut a);
    a.handle_world_tick(&world_tick(&s, 4, 0, 7, s.initial_resources[7]));
    a.advance(t0).unwrap();
    assert_eq!(a.poll_timeout(), Some(t0 + REALTIME_SHARE_WAIT));
    for j in [0, 1, 6] {
        a.handle_share(&share_of(&s, j, 4));
    }
    a.advance(t0).unwrap();
    let out = drain(&mut a);
    assert!(matches!(out.as_slice(), [Output::Share { .. }, Output::Record(_), Output::Command(_), Output::Status]), "{out:?}");
    let r = record(&out);
    assert_eq!((r.tick, r.robot, r.epoch), (4, 8, 0));
    assert_eq!(r.healthy_sensors, vec![1]);
    assert!(r.oho && r.lambda_min > 0.0, "robots 2, 7 and 8 together observe the process");
    assert_eq!(r.estimate, a.core().estimate().as_slice());
    assert_eq!(r.neighbours_heard, vec![1, 2, 7]);

    let Output::Command(c) = &out[2] else { unreachable!() };
    assert_eq!((c.robot, c.tick, c.epoch), (7, 4, 0));
    let st = a.status();
    assert_eq!((st.robot, st.tick, st.epoch, st.healthy_sensors, st.oho), (7, 4, 0, 1, 1));
    assert_eq!((st.lambda_min, st.neighbours_heard, st.estimate()), (r.lambda_min, mask(&[0, 1, 6]), r.estimate.as_slice()));
    assert_eq!(st.qp_fallback == 0, r.qp_mode == QpMode::Nominal);
    assert_eq!(a.deadline_misses(), 0);
}

#[test]
fn the_newest_tick_is_kept_and_the_final_one_ends_the_agent() {
    let s = paper();
    let t0 = Instant::now();
    let mut a = agent(&s, 7, Mode::Realtime, false, t0);
    let _ = drain(&mut a);
    a.handle_world_tick(&world_tick(&s, 5, 0, 7, s.initial_resources[7]));
    a.handle_world_tick(&world_tick(&s, 4, 0, 7, s.initial_resources[7])); // stale
    a.advance(t0).unwrap();
    assert_eq!(a.share().tick, 5);
    a.handle_world_tick(&world_tick(&s, 6, 0, 7, s.initial_resources[7])); // taken while tick 5 ends
    a.handle_timeout(t0 + REALTIME_SHARE_WAIT).unwrap();
    assert!(a.tick_pending());
    assert_eq!(record(&drain(&mut a)).tick, 5);
    a.handle_world_tick(&world_tick(&s, 6, WORLD_TICK_FINAL, 7, 0));
    a.advance(t0).unwrap();
    assert_eq!((a.waiting_for(), a.poll_timeout()), (Waiting::Finished, None));
    assert!(!drain(&mut a).iter().any(|o| matches!(o, Output::Share { .. } | Output::Record(_))), "the final tick is not handled");
}

#[test]
fn a_restarted_agent_restores_its_fault_state_and_last_estimate() {
    let s = paper();
    let t0 = Instant::now();
    let mut a = agent(&s, 6, Mode::Lockstep, false, t0);
    let mut saved = Saved::default();
    for t in 150..153 {
        for o in tick_alone(&s, &mut a, t, 0, t0) {
            match o {
                Output::SaveState(st) => saved.state = Some(st),
                Output::Record(r) => saved.last_record = Some(r),
                _ => {}
            }
        }
    }
    // The process dies before the report is acknowledged; a new one finds what it saved.
    let mut core = AgentCore::new(&s, 6).unwrap();
    assert_eq!(restore(&mut core, &saved), Restored { state: Some(true), estimate_of: Some(152) });
    assert_eq!(core.estimate(), a.core().estimate());
    let mut b = AgentProtocol::new(core, 9, AgentConfig { mode: Mode::Lockstep, deadline: DEADLINE, bridged: false }, t0);
    assert_eq!((b.status().tick, b.status().healthy_sensors), (AgentStatus::HELLO, 0), "the hello already knows");
    let _ = drain(&mut b);
    let out = tick_alone(&s, &mut b, 153, 0, t0);
    assert_eq!(reports(&out), vec![FaultReport { robot: 6, sensor: 3, detected_tick: 150, report_id: 1 }]);
    assert!(!out.iter().any(|o| matches!(o, Output::SaveState(_))), "nothing new to save");
    // Another robot's state, or an estimate of another dimension, is not taken.
    let mut other = AgentCore::new(&s, 5).unwrap();
    assert_eq!(restore(&mut other, &saved), Restored { state: Some(false), estimate_of: Some(152) });
    let mut short = saved.clone();
    short.last_record.as_mut().unwrap().estimate.pop();
    short.state = None;
    assert_eq!(restore(&mut AgentCore::new(&s, 6).unwrap(), &short), Restored::default());
    assert_eq!(saved.state.unwrap().pending, vec![OutgoingReport { sensor: 3, detected_tick: 150, report_id: 1 }]);
}

#[test]
fn a_robot_id_outside_the_team_is_named_in_the_error() {
    assert_eq!(robot_index(1, 9), Ok(0));
    assert_eq!(robot_index(9, 9), Ok(8));
    for bad in [0, 10] {
        let e = robot_index(bad, 9).unwrap_err();
        assert!(e.contains(&format!("--robot {bad}")) && e.contains("1..=9"), "{e}");
    }
}

#[test]
fn the_share_wait_yields_on_one_host_only() {
    let s = paper();
    let t0 = Instant::now();
    assert!(agent(&s, 1, Mode::Lockstep, false, t0).share_wait_yields());
    assert!(!agent(&s, 1, Mode::Lockstep, true, t0).share_wait_yields());
}

#[test]
fn a_neighbour_cut_off_costs_half_the_deadline_so_the_robot_still_answers_the_world_in_time() {
    let s = paper();
    let t0 = Instant::now();
    let mut a = agent(&s, 7, Mode::Lockstep, true, t0);
    drain(&mut a);
    a.handle_world_tick(&world_tick(&s, 0, 0, 7, s.initial_resources[7]));
    a.advance(t0).unwrap();
    drain(&mut a);
    assert_eq!(a.waiting_for(), Waiting::Shares);
    // Still waiting just before half the deadline, done at it, with the status out.
    a.handle_timeout(t0 + DEADLINE / 2 - Duration::from_millis(1)).unwrap();
    assert_eq!(a.waiting_for(), Waiting::Shares);
    a.handle_timeout(t0 + DEADLINE / 2).unwrap();
    assert_eq!(a.waiting_for(), Waiting::Tick);
    assert!(drain(&mut a).contains(&Output::Status), "the tick's answer goes out");
    assert_eq!(a.deadline_misses(), 1);
    // In realtime the wait is the short realtime one, not a share of the deadline.
    let realtime = AgentConfig { mode: Mode::Realtime, deadline: DEADLINE, bridged: false };
    assert_eq!(realtime.share_wait(), REALTIME_SHARE_WAIT);
}

#[test]
fn across_hosts_an_answer_goes_out_again_while_no_next_tick_comes() {
    let s = paper();
    let t0 = Instant::now();
    for bridged in [true, false] {
        let mut a = agent(&s, 7, Mode::Lockstep, bridged, t0);
        drain(&mut a);
        let answered = tick_alone(&s, &mut a, 0, s.initial_resources[7], t0);
        let command = answered.iter().find_map(|o| if let Output::Command(c) = o { Some(*c) } else { None }).expect("tick 0 answered");
        // tick_alone ended tick 0 at its deadline.
        let idle_end = t0 + DEADLINE + if bridged { BRIDGED_ANSWER_REPEAT } else { IDLE_WAIT };
        a.handle_timeout(idle_end - Duration::from_millis(1)).unwrap();
        assert!(!drain(&mut a).iter().any(|o| matches!(o, Output::Command(_) | Output::Status)), "not before the idle wait is over");
        a.handle_timeout(idle_end).unwrap();
        let again: Vec<Output> = drain(&mut a).into_iter().filter(|o| !matches!(o, Output::ShareAgain { .. })).collect();
        if bridged {
            assert_eq!(again, vec![Output::Command(command), Output::Status], "a tunnel that restarted may have lost them");
            assert_eq!(a.status().tick, 0);
        } else {
            assert!(again.is_empty(), "on one host nothing is lost: {again:?}");
        }
    }
}

#[test]
fn taking_a_measurement_says_which_robots_are_still_wanted() {
    let s = paper();
    let t0 = Instant::now();
    let mut a = agent(&s, 7, Mode::Lockstep, false, t0); // robot 8: neighbours 1, 2, 7
    let _ = drain(&mut a);
    let _ = tick_alone(&s, &mut a, 0, s.initial_resources[7], t0);
    a.handle_world_tick(&world_tick(&s, 1, 0, 7, s.initial_resources[7]));
    assert_eq!(a.take_share(&share_of(&s, 6, 1)), !mask(&[6]), "a tick is here: every robot not yet heard at it");
    assert_eq!(a.take_share(&share_of(&s, 0, 2)), !mask(&[6]), "a later tick's measurement is kept, not counted for this one");
    a.advance(t0).unwrap();
    assert_eq!(a.waiting_for(), Waiting::Shares);
    assert_eq!(a.take_share(&share_of(&s, 1, 1)), mask(&[0]), "then the fused neighbours still missing");
    assert_eq!(a.take_share(&share_of(&s, 0, 1)), 0);
}
