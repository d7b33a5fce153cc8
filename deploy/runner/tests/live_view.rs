//! The live view of `resmon run`: its model (`LiveState`) fed with synthetic messages and
//! supervisor snapshots, its rendering into ratatui's `TestBackend`, and its feed over iceoryx2
//! (valid messages taken in, invalid ones counted and dropped).

use runner::live_view::{EventKind, LiveFeed, LiveState, ViewSetup, render};
use supervisor::supervisor::{FailureKind, ProcessState, ProcessStatus, SupervisorStatus};
use ipc_types::{AgentStatus, Channel, DesiredGraph, Phase, ServiceNames, ValidationContext, Verdict, WorldTick, iceoryx2_config, pubsub_qos};
use runtime::{Outbox, create_node, open_publish_subscribe};
use ratatui::Terminal;
use ratatui::backend::TestBackend;

const ROBOTS: usize = 4;
const SENSORS: usize = 5;

fn setup() -> ViewSetup {
    ViewSetup {
        robot_count: ROBOTS,
        sensor_count: SENSORS,
        ticks: 1050,
        time_step: 0.033,
        // Robot 1: sensors 1, 2; robot 2: 2, 3, 4; robot 3: 5; robot 4: 1, 5.
        initial_sensors: vec![0b00011, 0b01110, 0b10000, 0b10001],
        mode: "lockstep".into(),
        run_dir: "/tmp/lv-test".into(),
    }
}

/// A world tick in which robot i produces data from `producing[i]`.
fn world_tick(tick: u64, producing: &[u32]) -> WorldTick {
    let mut t = WorldTick::zeroed();
    t.tick = tick;
    t.time_s = tick as f64 * 0.033;
    t.robot_count = ROBOTS as u32;
    t.alive = (1u128 << ROBOTS) - 1;
    for (i, &mask) in producing.iter().enumerate() {
        let rows = vec![0.5; mask.count_ones() as usize];
        t.readings[i].set(mask, &rows).expect("rows fit");
    }
    t
}

fn status(robot: u32, tick: u64, healthy: u32, oho: bool) -> AgentStatus {
    let mut s = AgentStatus::zeroed();
    s.robot = robot;
    s.tick = tick;
    s.epoch = 1;
    s.healthy_sensors = healthy;
    s.oho = oho as u8;
    s.lambda_min = 0.25;
    s
}

fn graph(epoch: u64, decided_tick: u64, edges: &[(usize, usize)], resources: &[u32], phase: Phase, verdict: Verdict) -> DesiredGraph {
    let mut g = DesiredGraph::zeroed();
    g.epoch = epoch;
    g.robot_count = ROBOTS as u32;
    g.decided_tick = decided_tick;
    for &(i, j) in edges {
        assert!(g.set_edge(i, j, true));
    }
    g.resources[..resources.len()].copy_from_slice(resources);
    g.alive = (1u128 << ROBOTS) - 1;
    g.phase = phase.into();
    g.last_verdict = verdict.into();
    g
}

fn process(name: &str, state: ProcessState, restarts: u32) -> ProcessStatus {
    ProcessStatus { name: name.into(), state, pid: Some(100), starts: restarts + 1, restarts, clean_exits: 0, last_exit: None, last_failure: None, gave_up: false, critical: name == "world" }
}

fn supervisor(processes: Vec<ProcessStatus>) -> SupervisorStatus {
    SupervisorStatus { processes, shutting_down: false, stopped: false, failed: false }
}

fn all_running() -> Vec<ProcessStatus> {
    let mut p = vec![process("world", ProcessState::Running, 0)];
    p.extend((1..=ROBOTS).map(|i| process(&format!("agent-{i}"), ProcessState::Running, 0)));
    p.push(process("base_station", ProcessState::Running, 0));
    p
}

fn texts(state: &LiveState, kind: EventKind) -> Vec<String> {
    state.events().filter(|e| e.kind == kind).map(|e| e.to_string()).collect()
}

fn initial() -> Vec<u32> {
    setup().initial_sensors
}

#[test]
fn a_failing_sensor_shows_as_silent_then_reported_in_recent_events() {
    let mut state = LiveState::new(setup());
    let gamma = initial();
    state.on_world_tick(&world_tick(149, &gamma));
    for r in 0..ROBOTS as u32 {
        state.on_agent_status(&status(r, 149, gamma[r as usize], true));
    }
    assert_eq!(state.events().len(), 0, "nothing happened yet");

    // Tick 150: robot 2 (index 1) loses sensor 3 (bit 2) in the world.
    let mut producing = gamma.clone();
    producing[1] &= !0b00100;
    state.on_world_tick(&world_tick(150, &producing));
    assert_eq!(state.tick, Some(150));
    assert_eq!(texts(&state, EventKind::SensorSilent), vec!["tick 150: robot 2: sensor 3 stopped producing data"]);
    assert_eq!(state.robots[1].silent_sensors(), 0b00100, "not yet detected by the agent");
    assert_eq!(state.robots[1].failed_sensors(), 0);

    // Tick 153: the agent reports it.
    state.on_world_tick(&world_tick(153, &producing));
    state.on_agent_status(&status(1, 153, producing[1], true));
    assert_eq!(texts(&state, EventKind::FaultDetected), vec!["tick 153: robot 2 reports sensor 3 failed"]);
    assert_eq!(state.robots[1].failed_sensors(), 0b00100);
    assert_eq!(state.robots[1].silent_sensors(), 0);
    // Other robots are untouched.
    assert_eq!(state.robots[0].failed_sensors(), 0);
    // A stale status (older tick) changes nothing.
    state.on_agent_status(&status(1, 120, gamma[1], true));
    assert_eq!(state.robots[1].believed_healthy, Some(producing[1]));
    assert_eq!(state.robots[1].status_tick, Some(153));
}

#[test]
fn epoch_and_phase_changes_are_followed_and_logged() {
    let mut state = LiveState::new(setup());
    let gamma = initial();
    let edges = [(0, 1), (1, 2), (2, 3)];
    state.on_desired_graph(&graph(1, u64::MAX, &edges, &gamma, Phase::Monitoring, Verdict::None));
    let g = state.graph.as_ref().expect("graph");
    assert_eq!((g.epoch, g.phase, g.edges, g.phase_since), (1, Phase::Monitoring, 3, None));
    assert_eq!(state.robots[1].desired_neighbours, 0b0101, "robot 2 neighbours 1 and 3");
    // The same epoch decided again each tick: no new event.
    state.on_desired_graph(&graph(1, 10, &edges, &gamma, Phase::Monitoring, Verdict::None));
    assert_eq!(texts(&state, EventKind::Decision), vec!["start: epoch 1 in force: 3 desired edges, monitoring"]);

    // Tick 153: robot 2 loses sensor 3; the base station reconfigures: +1–3, +1–4, −2–3.
    let mut gamma2 = gamma.clone();
    gamma2[1] &= !0b00100;
    let edges2 = [(0, 1), (0, 2), (0, 3), (2, 3)];
    state.on_desired_graph(&graph(2, 153, &edges2, &gamma2, Phase::Assembling, Verdict::Reconfigured));
    let g = state.graph.as_ref().expect("graph");
    assert_eq!((g.epoch, g.phase, g.last_verdict, g.phase_since, g.edges), (2, Phase::Assembling, Verdict::Reconfigured, Some(153), 4));
    assert_eq!(state.robots[1].commanded_sensors, Some(gamma2[1]));
    assert_eq!(state.robots[0].desired_neighbours, 0b1110);
    let decisions = texts(&state, EventKind::Decision);
    assert_eq!(decisions.len(), 2);
    assert_eq!(decisions[1], "tick 153: robot 2 lost sensor 3 ⇒ epoch 2: reconfigured; new edges 1–3, 1–4; dropped 2–3");

    // Still assembling at tick 160, assembled at tick 171.
    state.on_desired_graph(&graph(2, 160, &edges2, &gamma2, Phase::Assembling, Verdict::Reconfigured));
    assert_eq!(state.graph.as_ref().map(|g| g.phase_since), Some(Some(153)));
    state.on_desired_graph(&graph(2, 171, &edges2, &gamma2, Phase::Monitoring, Verdict::Reconfigured));
    assert_eq!(texts(&state, EventKind::Assembled), vec!["tick 171: epoch 2 assembled: every desired edge is realised"]);
    let g = state.graph.as_ref().expect("graph");
    assert_eq!((g.phase, g.phase_since, g.decided_tick), (Phase::Monitoring, Some(171), 171));

    // An older epoch arriving late is ignored.
    state.on_desired_graph(&graph(1, 172, &edges, &gamma, Phase::Monitoring, Verdict::None));
    assert_eq!(state.graph.as_ref().map(|g| g.epoch), Some(2));
    assert_eq!(state.robots[0].desired_neighbours, 0b1110);
}

#[test]
fn oho_and_qp_fallback_flags_follow_the_statuses() {
    let mut state = LiveState::new(setup());
    let gamma = initial();
    // The start-up hello carries no OHO.
    state.on_agent_status(&status(2, u64::MAX, gamma[2], false));
    assert!(state.robots[2].said_hello);
    assert_eq!(state.robots[2].oho, None);
    assert_eq!(state.robots[2].status_tick, None);
    assert_eq!(state.events().len(), 0);

    state.on_agent_status(&status(2, 0, gamma[2], true));
    assert_eq!(state.robots[2].oho, Some(true));
    let mut lost = status(2, 5, gamma[2], false);
    lost.qp_fallback = 1;
    lost.neighbours_heard = 0b1000;
    state.on_agent_status(&lost);
    let r = &state.robots[2];
    assert_eq!((r.oho, r.lost_oho_ever, r.qp_fallback, r.neighbours_heard), (Some(false), true, true, 0b1000));
    state.on_agent_status(&status(2, 9, gamma[2], true));
    let r = &state.robots[2];
    assert_eq!((r.oho, r.lost_oho_ever, r.qp_fallback), (Some(true), true, false));
    assert_eq!(texts(&state, EventKind::Observability), vec!["tick 5: robot 3 lost one-hop observability", "tick 9: robot 3 regained one-hop observability"]);
    // A robot never seen without OHO is not marked.
    state.on_agent_status(&status(0, 9, gamma[0], true));
    assert!(!state.robots[0].lost_oho_ever);
}

#[test]
fn restarts_and_give_ups_come_from_the_supervisor_status() {
    let mut state = LiveState::new(setup());
    state.on_world_tick(&world_tick(40, &initial()));
    state.on_supervisor(&supervisor(all_running()));
    assert_eq!(state.processes.len(), ROBOTS + 2);
    assert_eq!(state.events().len(), 0);

    let mut p = all_running();
    p[2].state = ProcessState::BackingOff;
    p[2].restarts = 1;
    p[2].last_failure = Some(FailureKind::Signal(9));
    state.on_supervisor(&supervisor(p.clone()));
    let agent2 = state.agent_process(2).expect("agent-2");
    assert_eq!((agent2.state, agent2.restarts), (ProcessState::BackingOff, 1));
    assert_eq!(texts(&state, EventKind::Process), vec!["tick 40: agent-2 restarted (restart 1) after Signal(9)"]);
    // The same snapshot again logs nothing new.
    state.on_supervisor(&supervisor(p.clone()));
    assert_eq!(texts(&state, EventKind::Process).len(), 1);

    p[2].state = ProcessState::GaveUp;
    p[2].gave_up = true;
    p[2].restarts = 3;
    let mut status = supervisor(p);
    status.shutting_down = true;
    state.on_supervisor(&status);
    assert_eq!(
        texts(&state, EventKind::Process),
        vec!["tick 40: agent-2 restarted (restart 1) after Signal(9)", "tick 40: agent-2 restarted (restart 3) after Signal(9)", "tick 40: supervisor gave up on agent-2 after 3 restarts"]
    );
    assert!(state.shutting_down);
    let others: Vec<&str> = state.other_processes().map(|p| p.name.as_str()).collect();
    assert_eq!(others, vec!["world", "base_station"]);
}

#[test]
fn messages_outside_the_team_are_ignored_and_the_log_is_bounded() {
    let mut state = LiveState::new(setup());
    let before = state.clone();
    state.on_agent_status(&status(ROBOTS as u32 + 3, 1, 1, true));
    let mut bad_phase = graph(1, 0, &[], &initial(), Phase::Monitoring, Verdict::None);
    bad_phase.phase = 9;
    state.on_desired_graph(&bad_phase);
    assert_eq!(state, before);

    // Every tick robot 1 alternately loses and regains OHO: two events per pair of ticks.
    let n = runner::live_view::EVENT_LOG_CAPACITY as u64;
    for t in 0..=n + 10 {
        state.on_agent_status(&status(0, t, 0b11, t % 2 == 0));
    }
    assert_eq!(state.events().len(), runner::live_view::EVENT_LOG_CAPACITY);
    let last = state.events().last().expect("events");
    assert_eq!(last.tick, Some(n + 10), "the newest is kept");
    assert!(state.events().all(|e| e.tick.is_some_and(|t| t > 10)), "the oldest are dropped");
}

#[test]
fn events_arriving_out_of_tick_order_are_logged_in_tick_order() {
    let mut state = LiveState::new(setup());
    let gamma = initial();
    let mut gamma2 = gamma.clone();
    gamma2[1] &= !0b00100;
    state.on_desired_graph(&graph(1, u64::MAX, &[(0, 1)], &gamma, Phase::Monitoring, Verdict::None));
    state.on_world_tick(&world_tick(449, &gamma));
    state.on_agent_status(&status(1, 449, gamma[1], true));
    // One drain: the base station's decision of tick 452 is taken in before the world tick 450
    // and the agent status of tick 451.
    state.on_desired_graph(&graph(2, 452, &[(0, 1)], &gamma2, Phase::Monitoring, Verdict::Benign));
    state.on_world_tick(&world_tick(450, &gamma2));
    state.on_agent_status(&status(1, 451, gamma2[1], false));
    let ticks: Vec<Option<u64>> = state.events().map(|e| e.tick).collect();
    assert_eq!(ticks, vec![None, Some(450), Some(451), Some(451), Some(452)]);
    let kinds: Vec<EventKind> = state.events().map(|e| e.kind).collect();
    assert_eq!(kinds, vec![EventKind::Decision, EventKind::SensorSilent, EventKind::FaultDetected, EventKind::Observability, EventKind::Decision]);
}

fn screen(state: &LiveState, width: u16, height: u16) -> Vec<String> {
    let mut terminal = Terminal::new(TestBackend::new(width, height)).expect("test terminal");
    terminal.draw(|frame| render(state, frame)).expect("draw");
    let buffer = terminal.backend().buffer();
    (0..height).map(|y| (0..width).map(|x| buffer.cell((x, y)).map_or(" ", |c| c.symbol())).collect()).collect()
}

fn busy_state() -> LiveState {
    let mut state = LiveState::new(setup());
    let gamma = initial();
    let mut gamma2 = gamma.clone();
    gamma2[1] &= !0b00100;
    state.on_desired_graph(&graph(1, u64::MAX, &[(0, 1), (1, 2), (2, 3)], &gamma, Phase::Monitoring, Verdict::None));
    state.on_world_tick(&world_tick(152, &gamma2));
    state.on_desired_graph(&graph(2, 153, &[(0, 1), (0, 2), (2, 3)], &gamma2, Phase::Assembling, Verdict::Reconfigured));
    state.on_world_tick(&world_tick(153, &gamma2));
    for r in 0..ROBOTS as u32 {
        let mut s = status(r, 153, gamma2[r as usize], r != 1);
        s.neighbours_heard = if r == 0 { 0b0010 } else { 0 };
        s.qp_fallback = (r == 3) as u8;
        state.on_agent_status(&s);
    }
    let mut p = all_running();
    p[4].restarts = 2;
    state.on_supervisor(&supervisor(p));
    state
}

#[test]
fn the_view_at_100_by_30_shows_tick_phase_every_robot_and_the_events() {
    let state = busy_state();
    let lines = screen(&state, 100, 30);
    let text = lines.join("\n");
    assert!(text.contains("tick 153/1050"), "{text}");
    assert!(text.contains("ASSEMBLING since tick 153"), "{text}");
    assert!(text.contains("epoch 2"), "{text}");
    // One table row per robot: the row starts with its id right after the border.
    for id in 1..=ROBOTS {
        assert!(lines.iter().any(|l| l.starts_with(&format!("│{id:<5}"))), "no row for robot {id}:\n{text}");
    }
    let row2 = lines.iter().find(|l| l.starts_with("│2 ")).expect("row of robot 2");
    assert!(row2.contains("NO"), "robot 2 is not OHO: {row2}");
    let row4 = lines.iter().find(|l| l.starts_with("│4 ")).expect("row of robot 4");
    assert!(row4.contains("FALLBACK"), "robot 4's QP fell back: {row4}");
    assert!(row4.contains("running (r2)"), "agent-4 restarted twice: {row4}");
    assert!(text.contains("robot 2 lost sensor 3 ⇒ epoch 2: reconfigured"), "{text}");
    assert!(text.contains("world") && text.contains("base_station"), "{text}");
    assert!(text.contains("q or Ctrl-C: stop the run"), "{text}");
}

#[test]
fn a_tiny_terminal_renders_without_panicking() {
    let state = busy_state();
    let lines = screen(&state, 20, 5);
    assert_eq!(lines.len(), 5);
    let _ = screen(&state, 1, 1);
    let _ = screen(&LiveState::new(setup()), 20, 5);
}

#[test]
fn the_feed_takes_valid_messages_and_drops_invalid_ones() {
    let prefix = format!("lvfeed{}", runner::run::unique_prefix());
    struct Cleanup(String);
    impl Drop for Cleanup {
        fn drop(&mut self) {
            runner::files::remove_run_files(&self.0);
        }
    }
    let _cleanup = Cleanup(prefix.clone());
    let ctx = ValidationContext::new(ROBOTS as u32, SENSORS as u32, 6, 16).expect("context");
    let feed = LiveFeed::open(&prefix, &ctx).expect("feed");

    let config = iceoryx2_config(&prefix, ROBOTS as u32).expect("config");
    let names = ServiceNames::new(&prefix).expect("names");
    let node = create_node(&config, "lvtest").expect("node");
    let mut ticks = Outbox::<WorldTick>::create(&node, &names, &ctx).expect("tick outbox");
    let mut statuses = Outbox::<AgentStatus>::create(&node, &names, &ctx).expect("status outbox");
    let mut graphs = Outbox::<DesiredGraph>::create(&node, &names, &ctx).expect("graph outbox");
    let gamma = initial();
    graphs.send(&graph(1, u64::MAX, &[(0, 1)], &gamma, Phase::Monitoring, Verdict::None)).expect("send graph");
    ticks.send(&world_tick(7, &gamma)).expect("send tick");
    statuses.send(&status(3, 7, gamma[3], false)).expect("send status");
    // An invalid status (a robot outside the team), sent past the Outbox's own check.
    let raw = open_publish_subscribe::<AgentStatus>(&node, names.publish_subscribe(Channel::AgentStatus), &pubsub_qos(Channel::AgentStatus, ROBOTS as u32)).expect("service");
    let publisher = raw.publisher_builder().create().expect("publisher");
    let mut bad = status(0, 8, gamma[0], true);
    bad.robot = 77;
    publisher.send_copy(bad).expect("send invalid");

    let mut state = LiveState::new(setup());
    feed.drain_into(&mut state);
    assert_eq!(state.tick, Some(7));
    assert_eq!(state.graph.as_ref().map(|g| g.epoch), Some(1));
    assert_eq!(state.robots[3].oho, Some(false));
    assert_eq!(state.robots[0].status_tick, None, "the invalid status was not taken");
    assert_eq!((state.messages_received, state.messages_invalid), (3, 1));
}
