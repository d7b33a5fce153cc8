use super::*;

const DEADLINE: Duration = Duration::from_millis(100);
const STARTUP: Duration = Duration::from_millis(1000);

fn ms(n: u64) -> Duration {
    Duration::from_millis(n)
}

fn paper() -> Scenario {
    team_model::embedded::paper()
}

/// The paper scenario cut to `ticks` ticks, before its failures.
fn short(ticks: u64) -> Scenario {
    let mut f = paper().file;
    f.team.ticks = ticks;
    f.failures.clear();
    Scenario::from_file(f, "short").unwrap()
}

fn protocol(s: &Scenario, mode: Mode, now: Instant) -> WorldProtocol {
    WorldProtocol::new(s, WorldConfig { mode, deadline: DEADLINE, startup_timeout: STARTUP }, now).unwrap()
}

fn drain(w: &mut WorldProtocol) -> Vec<Output> {
    std::iter::from_fn(|| w.poll_output()).collect()
}

fn hello(robot: u32) -> AgentStatus {
    let mut m = AgentStatus::zeroed();
    m.robot = robot;
    m.tick = AgentStatus::HELLO;
    m
}

fn graph(decided_tick: u64, alive: u128) -> Box<DesiredGraph> {
    let mut g = Box::new(DesiredGraph::zeroed());
    g.decided_tick = decided_tick;
    g.alive = alive;
    g
}

fn command(robot: u32, tick: u64) -> VelocityCommand {
    VelocityCommand { robot, tick, v: 0.1, omega: 0.2, epoch: 1 }
}

/// A world whose start-up is over at `t0`: every hello and the start-up graph are in.
fn started(s: &Scenario, mode: Mode, t0: Instant) -> WorldProtocol {
    let mut w = protocol(s, mode, t0);
    (0..s.robot_count() as u32).for_each(|i| w.handle_status(&hello(i)));
    w.handle_desired_graph(&graph(u64::MAX, all_robots(s.robot_count())));
    w.advance(t0);
    w
}

/// Answers the world's current tick in full: every robot's command and the base station's graph.
fn answer(w: &mut WorldProtocol, robots: usize) {
    let t = w.world().tick();
    (0..robots as u32).for_each(|i| w.handle_command(&command(i, t)));
    w.handle_desired_graph(&graph(t, all_robots(robots)));
}

#[test]
fn start_up_waits_for_every_agent_and_the_base_station() {
    let s = paper();
    let t0 = Instant::now();
    let mut w = protocol(&s, Mode::Lockstep, t0);
    assert_eq!(w.poll_timeout(), Some(t0 + STARTUP));
    for i in 0..8 {
        w.handle_status(&hello(i));
    }
    let mut not_hello = hello(8);
    not_hello.tick = 0;
    w.handle_status(&not_hello);
    w.handle_desired_graph(&graph(u64::MAX, all_robots(9)));
    assert!(!w.ready(), "robot 9's hello is missing: a status of a tick is none");
    w.advance(t0 + ms(10));
    assert_eq!(w.begin_tick(t0 + ms(10)).unwrap(), None, "no tick before start-up ended");
    assert!(drain(&mut w).is_empty());

    w.handle_status(&hello(8));
    assert!(w.ready());
    w.advance(t0 + ms(20));
    assert_eq!(w.poll_timeout(), None, "start-up is over; tick 0 is due");
    assert_eq!(w.begin_tick(t0 + ms(20)).unwrap(), Some(t0 + ms(20) + DEADLINE));
    let out = drain(&mut w);
    assert_eq!(out[..2], [Output::Truth, Output::Tick]);
    assert!(matches!(&out[2], Output::Record(r) if r.tick == 0 && r.poses == s.initial_poses()));
    assert_eq!(w.world_tick().flags, WORLD_TICK_GRAPH_SEEN, "the start-up graph is in force at tick 0");
}

#[test]
fn start_up_without_the_graph_times_out_naming_who_is_up() {
    let s = paper();
    let t0 = Instant::now();
    let mut w = protocol(&s, Mode::Lockstep, t0);
    (0..9).for_each(|i| w.handle_status(&hello(i)));
    assert!(!w.ready());
    w.handle_timeout(t0 + STARTUP - ms(1)).unwrap();
    let err = w.handle_timeout(t0 + STARTUP).unwrap_err();
    assert!(matches!(err, ProtocolError::StartupTimedOut { hello: 0x1ff, graph: false }), "{err:?}");
    w.finish(t0 + STARTUP).unwrap();
    assert!(drain(&mut w).is_empty(), "no final tick before tick 0");
}

#[test]
fn the_recorder_said_hello_at_start_up_so_the_world_keeps_at_most_two_ticks_ahead_of_it() {
    let s = paper();
    let t0 = Instant::now();
    let mut w = protocol(&s, Mode::Lockstep, t0);
    w.handle_recorder_progress(&RecorderProgress { tick: RecorderProgress::HELLO });
    (0..9).for_each(|i| w.handle_status(&hello(i)));
    w.handle_desired_graph(&graph(u64::MAX, all_robots(9)));
    w.advance(t0);
    w.begin_tick(t0).unwrap();
    answer(&mut w, 9);
    assert!(w.ready(), "tick 1 may go out before the recorder has any");
    w.advance(t0);
    w.begin_tick(t0).unwrap();
    answer(&mut w, 9);
    assert!(!w.ready(), "tick 2 would be 2 ahead of a recorder that has received nothing");
    w.handle_recorder_progress(&RecorderProgress { tick: 0 });
    assert!(w.ready());
    w.handle_recorder_progress(&RecorderProgress { tick: 5 });
    assert_eq!(w.stats().invalid, 1, "tick 5 was never published");
}

#[test]
fn a_lockstep_tick_ends_with_every_command_and_the_next_graph() {
    let s = paper();
    let t0 = Instant::now();
    let mut w = started(&s, Mode::Lockstep, t0);
    w.begin_tick(t0).unwrap();
    (0..9).for_each(|i| w.handle_command(&command(i, 0)));
    assert!(!w.ready(), "the graph in force at tick 1 is not decided yet");
    w.handle_command(&command(99, 0));
    w.handle_desired_graph(&graph(0, all_robots(9)));
    assert!(w.ready());
    w.advance(t0 + ms(3));
    assert_eq!((w.world().tick(), w.deadline_misses()), (1, 0));
    assert!(w.world().is_commanded(0), "the commands were applied");
    assert_ne!(w.world().poses()[0], s.initial_poses()[0]);
    // A robot the base station lost is not waited for.
    w.begin_tick(t0 + ms(3)).unwrap();
    w.handle_desired_graph(&graph(1, all_robots(9) & !1));
    (1..9).for_each(|i| w.handle_command(&command(i, 1)));
    assert!(w.ready());
    assert_eq!(w.world_tick().alive, all_robots(9), "tick 1 went out with the team before the loss");
    // The graph of tick 0, arriving late (a bridge that reconnected), takes back neither the
    // loss nor the decision: robot 1 is still not waited for.
    w.handle_desired_graph(&graph(0, all_robots(9)));
    assert!(w.ready(), "still complete without robot 1");
    w.advance(t0 + ms(6));
    w.begin_tick(t0 + ms(6)).unwrap();
    assert_eq!(w.world_tick().alive, all_robots(9) & !1, "tick 2 goes out without robot 1");
}

#[test]
fn a_passed_deadline_counts_a_miss_and_the_tick_goes_on() {
    let s = paper();
    let t0 = Instant::now();
    let mut w = started(&s, Mode::Lockstep, t0);
    w.handle_recorder_progress(&RecorderProgress { tick: RecorderProgress::HELLO });
    w.begin_tick(t0).unwrap();
    answer(&mut w, 9);
    w.advance(t0);
    let began = t0 + ms(50);
    let deadline = w.begin_tick(began).unwrap().unwrap();
    assert_eq!(deadline, began + DEADLINE);
    (0..8).for_each(|i| w.handle_command(&command(i, 1)));
    w.handle_timeout(deadline - ms(1)).unwrap();
    assert_eq!((w.world().tick(), w.deadline_misses()), (1, 0), "the deadline has not passed yet");
    w.handle_timeout(deadline).unwrap();
    assert_eq!((w.world().tick(), w.deadline_misses()), (2, 1), "robot 9's command, the graph and the recorder are missing: a miss, and on");
    // The recorder held the world back for a whole deadline: it is no longer waited for.
    w.begin_tick(deadline).unwrap();
    answer(&mut w, 9);
    assert!(w.ready());
    let latency = w.stats().tick_latency_us.unwrap();
    assert_eq!((latency.count, latency.max_us), (2, 100_000.0));
}

#[test]
fn realtime_ticks_keep_the_period_and_count_late_ones() {
    let s = paper();
    let t0 = Instant::now();
    let mut w = started(&s, Mode::Realtime, t0);
    let period = Duration::from_secs_f64(s.file.team.time_step);
    assert_eq!(w.begin_tick(t0 + ms(1)).unwrap(), Some(t0 + period));
    answer(&mut w, 9);
    assert!(!w.ready(), "a realtime tick ends with its period");
    w.handle_timeout(t0 + period).unwrap();
    // Tick 1 runs late: its deadline stays on the schedule.
    assert_eq!(w.begin_tick(t0 + period + ms(10)).unwrap(), Some(t0 + period * 2));
    (0..8).for_each(|i| w.handle_command(&command(i, 1)));
    w.handle_timeout(t0 + period * 2).unwrap();
    let stats = w.stats();
    assert_eq!((stats.late_ticks, stats.deadline_misses, w.world().tick()), (1, 0, 2));
}

#[test]
fn after_the_last_tick_the_final_tick_is_flagged_once() {
    let s = short(2);
    let t0 = Instant::now();
    let mut w = started(&s, Mode::Lockstep, t0);
    for t in 0..2u64 {
        assert!(w.begin_tick(t0 + ms(t)).unwrap().is_some());
        answer(&mut w, 9);
        w.advance(t0 + ms(t + 1));
    }
    drain(&mut w);
    assert_eq!(w.begin_tick(t0 + ms(2)).unwrap(), None);
    w.finish(t0 + ms(4)).unwrap();
    assert_eq!(drain(&mut w), [Output::Tick]);
    assert_eq!((w.world_tick().tick, w.world_tick().flags), (2, WORLD_TICK_FINAL));
    w.finish(t0 + ms(5)).unwrap();
    assert!(drain(&mut w).is_empty());
    let latency = w.stats().tick_latency_us.unwrap();
    assert_eq!(latency.count, 2);
    assert!((latency.per_second - 500.0).abs() < 1e-6, "2 ticks in 4 ms: {}", latency.per_second);
}

#[test]
fn shutdown_during_a_tick_sends_the_final_tick_of_that_tick() {
    let s = paper();
    let t0 = Instant::now();
    let mut w = started(&s, Mode::Lockstep, t0);
    w.begin_tick(t0).unwrap();
    drain(&mut w);
    w.finish(t0 + ms(1)).unwrap();
    assert_eq!(drain(&mut w), [Output::Tick]);
    assert_eq!((w.world_tick().tick, w.world_tick().flags), (0, WORLD_TICK_FINAL));
    assert_eq!(w.begin_tick(t0 + ms(2)).unwrap(), None);
}

#[test]
fn a_tick_of_the_paper_scenario_carries_the_poses_readings_and_failures() {
    // Tick 150, when robot 7's sensor 4 fails, against a world stepped alongside with the same
    // commands of robot 1.
    let s = paper();
    let t0 = Instant::now();
    let mut w = started(&s, Mode::Lockstep, t0);
    let mut twin = World::from_scenario(&s).unwrap();
    let alive = all_robots(9);
    let mut before = None;
    for t in 0..=150u64 {
        w.begin_tick(t0).unwrap();
        let readings = twin.sense();
        if t == 149 {
            before = Some(w.world_tick().readings[6]);
        }
        if t == 150 {
            let m = w.world_tick();
            assert_eq!((m.tick, m.time_s, m.robot_count, m.drone_count), (150, twin.time(), 9, 5));
            assert_eq!((m.alive, m.flags), (alive, WORLD_TICK_GRAPH_SEEN));
            assert_eq!(&m.poses[..9], twin.poses());
            assert_ne!(m.poses[0], s.initial_poses()[0], "robot 1 was driven");
            for (i, r) in readings.iter().enumerate() {
                assert_eq!((m.readings[i].sensors_with_data, m.readings[i].values()), (r.sensors, r.rows.as_slice()), "robot {}", i + 1);
            }
            assert_eq!((m.readings[6].sensors_with_data, m.readings[6].row_count), (0, 0), "robot 7's only sensor failed");
            assert_eq!(before.map(|r| (r.sensors_with_data, r.row_count)), Some((1 << 3, 5)));
            assert_eq!(m.readings[3].sensors_with_data, 0b1100);
            assert_eq!(w.truth().tick, 150);
            assert_eq!(&w.truth().state[..twin.state().len()], twin.state().as_slice());
        }
        w.handle_command(&command(0, t));
        twin.command(0, t, 0.1, 0.2).unwrap();
        w.handle_desired_graph(&graph(t, alive));
        w.handle_timeout(t0 + DEADLINE).unwrap();
        twin.step();
    }
    assert_eq!(w.deadline_misses(), 151);
}

#[test]
fn fill_tick_refuses_a_team_beyond_the_message() {
    let s = paper();
    let mut world = World::from_scenario(&s).unwrap();
    let readings = world.sense();
    let too_many = vec![readings[0].clone(); MAX_ROBOTS + 1];
    let mut msg = Box::new(WorldTick::zeroed());
    assert!(fill_tick(&mut msg, &world, &too_many, 5, 0, 0).is_err());
    fill_tick(&mut msg, &world, &readings, 5, 0b11, 0).unwrap();
    assert_eq!((msg.robot_count, msg.alive), (9, 0b11));
}
