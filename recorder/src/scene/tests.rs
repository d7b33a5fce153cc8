use super::*;
use crate::json::{PoseJson, WorldTruthJson};
use ipc_types::Verdict;
use prost::Message;

fn scenario() -> Scenario {
    team_model::embedded::load_scenario(None).expect("the paper scenario")
}

fn world(s: &Scenario, tick: u64, alive: &[usize]) -> Captured {
    let poses = s.initial_poses().iter().enumerate().map(|(i, p)| PoseJson { robot: i + 1, x: p[0] + tick as f64 * 0.01, y: p[1], heading: p[2] }).collect();
    let w = WorldTickJson { tick, time_s: tick as f64 * s.file.team.time_step, is_final: false, drone_count: 5, alive: alive.to_vec(), poses, readings: vec![] };
    Captured::new(Payload::WorldTick(w), tick)
}

fn truth(s: &Scenario, tick: u64) -> Captured {
    Captured::new(Payload::WorldTruth(WorldTruthJson { tick, time_s: 0.0, state: s.initial_state.clone() }), tick)
}

fn status(robot: usize, tick: u64, healthy: &[usize], heard: &[usize], estimate: Vec<f64>) -> Captured {
    let st = AgentStatusJson { robot, tick: Some(tick), epoch: 1, healthy_sensors: healthy.to_vec(), oho: true, qp_fallback: false, lambda_min: 0.5 + robot as f64, neighbours_heard: heard.to_vec(), estimate, unacked_reports: 0 };
    Captured::new(Payload::Status(st), tick)
}

fn graph(epoch: u64, decided: Option<u64>, edges: &[[usize; 2]]) -> Captured {
    let g = DesiredGraphJson { epoch, robot_count: 9, decided_tick: decided, alive: (1..=9).collect(), edges: edges.to_vec(), resources: vec![], phase: "assembling".into(), last_verdict: Verdict::Reconfigured };
    Captured::new(Payload::DesiredGraph(g), decided.unwrap_or(0))
}

/// The paper's initial graph, 1-based, and the same with each of `more` added in turn.
fn initial_edges_and(s: &Scenario, more: &[[usize; 2]]) -> Vec<Vec<[usize; 2]>> {
    let mut edges: Vec<[usize; 2]> = s.initial_graph.edges().into_iter().map(|(i, j)| [i + 1, j + 1]).collect();
    let mut out = vec![edges.clone()];
    for &e in more {
        edges.push(e);
        out.push(edges.clone());
    }
    out
}

/// The world's tick and truth, and every robot's status of it; what goes out then.
fn complete_tick(b: &mut SceneBuilder, s: &Scenario, tick: u64) -> Vec<(String, SceneMessage)> {
    b.handle(&world(s, tick, &(1..=9).collect::<Vec<_>>()));
    b.handle(&truth(s, tick));
    for i in 1..=9 {
        b.handle(&status(i, tick, &[1], &[], vec![]));
    }
    drain(b)
}

fn drain(b: &mut SceneBuilder) -> Vec<(String, SceneMessage)> {
    let topics: Vec<String> = b.channels().iter().map(|c| c.topic.clone()).collect();
    std::iter::from_fn(|| b.poll_message()).map(|m| (topics[m.channel].clone(), m)).collect()
}

fn team_at(out: &[(String, SceneMessage)], tick: u64) -> SceneUpdate {
    let (_, m) = out.iter().find(|(t, m)| t == "/scene/team" && m.tick == tick).unwrap_or_else(|| panic!("no /scene/team at tick {tick}"));
    SceneUpdate::decode(m.data.as_slice()).expect("a SceneUpdate")
}

fn sensors_at(out: &[(String, SceneMessage)], tick: u64) -> Option<SceneUpdate> {
    out.iter().find(|(t, m)| t == "/scene/sensors" && m.tick == tick).map(|(_, m)| SceneUpdate::decode(m.data.as_slice()).expect("a SceneUpdate"))
}

fn entity<'a>(u: &'a SceneUpdate, id: &str) -> &'a SceneEntity {
    u.entities.iter().find(|e| e.id == id).unwrap_or_else(|| panic!("no entity {id}"))
}

fn meta(e: &SceneEntity, key: &str) -> String {
    e.metadata.iter().find(|kv| kv.key == key).map(|kv| kv.value.clone()).unwrap_or_default()
}

#[test]
fn a_tick_goes_out_once_every_alive_robots_status_is_in() {
    let s = scenario();
    let mut b = SceneBuilder::new(&s);
    let alive: Vec<usize> = (1..=9).filter(|&i| i != 4).collect();
    b.handle(&world(&s, 0, &alive));
    b.handle(&truth(&s, 0));
    for &i in alive.iter().take(7) {
        b.handle(&status(i, 0, &[1], &[], vec![]));
    }
    assert!(drain(&mut b).is_empty(), "one alive robot's status is missing");
    // The last alive robot's status completes the tick; robot 4 is not waited for.
    b.handle(&status(9, 0, &[1], &[], vec![]));
    let out = drain(&mut b);
    let topics: Vec<&str> = out.iter().map(|(t, _)| t.as_str()).collect();
    for t in ["/tf", "/scene/robots", "/scene/drones", "/scene/team", "/scene/metrics", "/scene/robot_1/delta_disk"] {
        assert!(topics.contains(&t), "{t} missing from {topics:?}");
    }
    assert!(out.iter().all(|(_, m)| m.tick == 0));
    let lost = entity(&team_at(&out, 0), "robot/4").clone();
    assert_eq!(meta(&lost, "alive"), "false");
}

#[test]
fn a_tick_without_every_status_goes_out_when_the_world_is_far_enough_ahead_and_the_final_message_is_no_tick() {
    let s = scenario();
    let mut b = SceneBuilder::new(&s);
    let all: Vec<usize> = (1..=9).collect();
    for tick in 0..SCENE_TICK_LAG {
        b.handle(&world(&s, tick, &all));
    }
    assert!(drain(&mut b).is_empty());
    b.handle(&world(&s, SCENE_TICK_LAG, &all));
    let out = drain(&mut b);
    assert!(out.iter().all(|(_, m)| m.tick == 0) && !out.is_empty(), "tick 0 goes out, later ones wait");
    let mut last = world(&s, SCENE_TICK_LAG + 1, &all);
    if let Payload::WorldTick(w) = &mut last.payload {
        w.is_final = true;
    }
    b.handle(&last);
    b.finish();
    let ticks: std::collections::BTreeSet<u64> = drain(&mut b).iter().map(|(_, m)| m.tick).collect();
    assert_eq!(ticks, (1..=SCENE_TICK_LAG).collect(), "the rest at the end, the final message none");
}

#[test]
fn poses_sensors_and_metrics_are_the_messages_of_the_tick() {
    let s = scenario();
    let mut b = SceneBuilder::new(&s);
    let all: Vec<usize> = (1..=9).collect();
    b.handle(&world(&s, 5, &all));
    b.handle(&truth(&s, 5));
    let mut estimate = s.initial_state.clone();
    estimate[0] += 0.3;
    // Robot 3 started with sensors 2, 3, 5 and lost 3.
    for i in 1..=9 {
        let healthy = if i == 3 { vec![2, 5] } else { s.file.robots[i - 1].sensors.clone() };
        b.handle(&status(i, 5, &healthy, &[], if i == 1 { estimate.clone() } else { vec![] }));
    }
    let out = drain(&mut b);
    let team = team_at(&out, 5);
    let r3 = entity(&team, "robot/3");
    let p = s.initial_poses()[2];
    let pos = r3.cylinders[0].pose.as_ref().unwrap().position.as_ref().unwrap();
    assert!((pos.x - (p[0] + 0.05)).abs() < 1e-12 && (pos.y - p[1]).abs() < 1e-12);
    assert_eq!(meta(r3, "healthy_sensors"), "2,5");
    let pies = sensors_at(&out, 5).expect("the first tick draws the pies");
    let pie = entity(&pies, "sensors/3");
    assert_eq!((pie.frame_id.as_str(), pie.frame_locked), ("robot_3", true), "the pie follows the robot");
    assert_eq!(pie.triangles.len(), 3, "one sector per sensor it started with");
    let grey = rgba(FAILED_SENSOR_RGB, 1.0);
    let colours: Vec<bool> = pie.triangles.iter().map(|t| t.color.as_ref() == Some(&grey)).collect();
    assert_eq!(colours, vec![false, true, false], "sensor 3 greyed");
    assert_eq!(pie.triangles[0].color, Some(rgba(sensor_rgb(1), 1.0)), "sensor 2 in its colour");
    // Each sector is a fan of triangles over the disc of the robot's body.
    let sector = &pie.triangles[1];
    assert_eq!(sector.indices.len(), 3 * PIE_STEPS);
    assert!(sector.indices.iter().all(|&k| (k as usize) < sector.points.len()));
    let angles: Vec<f64> = sector.points[1..].iter().map(|p| p.y.atan2(p.x).rem_euclid(2.0 * std::f64::consts::PI)).collect();
    let third = 2.0 * std::f64::consts::PI / 3.0;
    assert!((angles[0] - third).abs() < 1e-12 && (angles[PIE_STEPS] - 2.0 * third).abs() < 1e-12, "the second of three sectors: {angles:?}");
    assert!(sector.points[1..].iter().all(|p| (p.x.hypot(p.y) - ROBOT_RADIUS).abs() < 1e-12));
    assert_eq!(entity(&team, "drone/1").spheres[0].pose.as_ref().unwrap().position.as_ref().unwrap().z, s.initial_state[2]);

    let (_, m) = out.iter().find(|(t, _)| t == "/scene/metrics").unwrap();
    let metrics: MetricsJson = serde_json::from_slice(&m.data).unwrap();
    assert_eq!(metrics.robots.len(), 9);
    assert_eq!(metrics.robots[0].lambda_min, Some(1.5));
    let e = metrics.robots[0].error_xyz.unwrap();
    assert!((e[0] - 0.3 / 5.0).abs() < 1e-12 && e[1] == 0.0 && e[2] == 0.0, "{e:?}: the x error over 5 drones");
    assert_eq!(metrics.robots[1].error, None, "no estimate, no error");
    let (_, m) = out.iter().find(|(t, _)| t == "/scene/robot_1/estimate").unwrap();
    let est = PosesInFrame::decode(m.data.as_slice()).unwrap();
    assert_eq!(est.poses.len(), 5);
    assert!(!out.iter().any(|(t, _)| t == "/scene/robot_2/estimate"), "robot 2 sent no estimate");
}

#[test]
fn the_pies_go_out_when_a_sensor_fails_and_with_what_changes_rarely() {
    let s = scenario();
    let mut b = SceneBuilder::new(&s);
    let all: Vec<usize> = (1..=9).collect();
    let initial = |i: usize| s.file.robots[i - 1].sensors.clone();
    let ticks = 0..=STATIC_EVERY_TICKS + 1;
    for tick in ticks.clone() {
        b.handle(&world(&s, tick, &all));
        b.handle(&truth(&s, tick));
        for i in 1..=9 {
            // Robot 7 loses its sensor 4 at tick 10.
            let healthy = if i == 7 && tick >= 10 { initial(7).into_iter().filter(|&k| k != 4).collect() } else { initial(i) };
            b.handle(&status(i, tick, &healthy, &[], vec![]));
        }
    }
    let out = drain(&mut b);
    let sent: Vec<u64> = ticks.filter(|&t| sensors_at(&out, t).is_some()).collect();
    assert_eq!(sent, vec![0, 10, STATIC_EVERY_TICKS], "the first tick, the failure, the periodic send");
    let pies = sensors_at(&out, 10).unwrap();
    assert_eq!(pies.entities.len(), 9, "every robot's pie in each message");
    assert_eq!(meta(entity(&pies, "sensors/7"), "healthy_sensors"), ids(&initial(7).into_iter().filter(|&k| k != 4).collect::<Vec<_>>()));
    assert!(team_at(&out, 10).entities.iter().all(|e| e.triangles.is_empty()), "no pie in the per-tick team");
}

#[test]
fn edges_are_in_force_when_heard_added_when_new_and_assembling_otherwise() {
    let s = scenario();
    let mut b = SceneBuilder::new(&s);
    let all: Vec<usize> = (1..=9).collect();
    let mut edges = s.initial_graph.edges().into_iter().map(|(i, j)| [i + 1, j + 1]).collect::<Vec<_>>();
    b.handle(&graph(1, None, &edges));
    edges.push([5, 8]);
    // Decided at tick 3: tick 2 still shows epoch 1, tick 3 epoch 2 with (5,8) added.
    b.handle(&graph(2, Some(3), &edges));
    for tick in 2..=3 {
        b.handle(&world(&s, tick, &all));
        b.handle(&truth(&s, tick));
        for i in 1..=9 {
            let heard: Vec<usize> = if i == 1 { vec![2] } else { vec![] };
            b.handle(&status(i, tick, &[1], &heard, vec![]));
        }
    }
    let out = drain(&mut b);
    let shown = |u: &SceneUpdate, id: &str| meta(entity(u, id), "edges");
    let before = team_at(&out, 2);
    assert_eq!(shown(&before, "edges/added"), "none");
    let after = team_at(&out, 3);
    assert_eq!(shown(&after, "edges/added"), "(5,8)");
    assert_eq!(shown(&after, "edges/in_force"), "(1,2)", "robot 1 heard robot 2");
    assert!(shown(&after, "edges/assembling").contains("(1,6)"));
    assert_eq!(entity(&after, "edges/added").lines[0].points.len(), 2);
}

#[test]
fn fault_reports_and_decisions_are_log_lines() {
    let s = scenario();
    let mut b = SceneBuilder::new(&s);
    let report = FaultReportJson { robot: 7, sensor: 4, detected_tick: 150, report_id: 1 };
    b.handle(&Captured::new(Payload::FaultReport(report), 152));
    let record = BaseRecord::Assembled { epoch: 2, tick: 300 };
    b.handle(&Captured::new(Payload::Decision(DecisionJson { seq: 3, record }), 300));
    let out = drain(&mut b);
    let logs: Vec<(u64, Log)> = out.iter().filter(|(t, _)| t == "/scene/events").map(|(_, m)| (m.tick, Log::decode(m.data.as_slice()).unwrap())).collect();
    assert_eq!(logs.len(), 2);
    assert_eq!(logs[0].0, 152);
    assert!(logs[0].1.message.contains("robot 7 reports sensor 4 failed"), "{}", logs[0].1.message);
    assert_eq!(logs[0].1.level, log::Level::Warning as i32);
    assert!(logs[1].1.message.contains("epoch 2"));
    assert_eq!(logs[1].1.timestamp.unwrap().sec(), (300.0 * s.file.team.time_step) as u32);
}

#[test]
fn every_channel_has_a_schema_and_the_sensor_colours_are_distinct() {
    let s = scenario();
    let b = SceneBuilder::new(&s);
    assert_eq!(b.channels().len(), 7 + 2 * 9);
    for c in b.channels() {
        assert!(!c.schema.data.is_empty(), "{}", c.topic);
        assert_eq!(c.message_encoding, if c.topic == "/scene/metrics" { "json" } else { "protobuf" });
    }
    let colours: std::collections::BTreeSet<[u8; 3]> = (0..20).map(sensor_rgb).collect();
    assert_eq!(colours.len(), 20);
    assert!(!colours.contains(&FAILED_SENSOR_RGB) && !colours.contains(&ADDED_EDGE_RGB));
}

#[test]
fn a_status_or_the_truth_received_before_the_worlds_tick_belongs_to_that_tick() {
    let s = scenario();
    let mut b = SceneBuilder::new(&s);
    let all: Vec<usize> = (1..=9).collect();
    b.handle(&status(9, 0, &[1], &[], vec![]));
    b.handle(&truth(&s, 0));
    assert!(drain(&mut b).is_empty(), "no scene before the world's tick");
    b.handle(&world(&s, 0, &all));
    for i in 1..=8 {
        b.handle(&status(i, 0, &[1], &[], vec![]));
    }
    let out = drain(&mut b);
    let (_, m) = out.iter().find(|(t, _)| t == "/scene/metrics").expect("tick 0 complete");
    let metrics: MetricsJson = serde_json::from_slice(&m.data).unwrap();
    assert_eq!(metrics.robots[8].lambda_min, Some(9.5), "robot 9's early status is in");
    let (_, m) = out.iter().find(|(t, _)| t == "/scene/drones").unwrap();
    assert_eq!(PosesInFrame::decode(m.data.as_slice()).unwrap().poses.len(), 5, "the early truth is in");
}

#[test]
fn a_graph_republished_every_tick_keeps_what_its_epoch_added_and_old_graphs_are_forgotten() {
    let s = scenario();
    let mut b = SceneBuilder::new(&s);
    let graphs = initial_edges_and(&s, &[[5, 8], [3, 5]]);
    // As in lockstep: the station republishes the graph in force with every tick's decided tick;
    // epoch 2 is decided at tick 100, epoch 3 at tick 300.
    let (ticks, mut longest) = (400u64, 0);
    let mut out = Vec::new();
    b.handle(&graph(1, None, &graphs[0]));
    for tick in 0..ticks {
        let epoch = match tick {
            0..100 => 1,
            100..300 => 2,
            _ => 3,
        };
        b.handle(&graph(epoch, Some(tick), &graphs[epoch as usize - 1]));
        out.extend(complete_tick(&mut b, &s, tick));
        longest = longest.max(b.graphs.len());
    }
    assert!(longest <= SCENE_TICK_LAG as usize + 2, "{longest} graphs kept at once");
    let added = |tick| meta(entity(&team_at(&out, tick), "edges/added"), "edges");
    assert_eq!(added(99), "none");
    for tick in [100, 150, 299] {
        assert_eq!(added(tick), "(5,8)", "tick {tick}: epoch 2 added (5,8)");
    }
    for tick in [300, 399] {
        assert_eq!(added(tick), "(3,5)", "tick {tick}: epoch 3 added (3,5) to epoch 2, long forgotten");
    }
    assert!(meta(entity(&team_at(&out, 399), "edges/assembling"), "edges").contains("(5,8)"));
}

#[test]
fn a_tick_whose_truth_the_recorder_takes_after_the_statuses_waits_for_it() {
    let s = scenario();
    let mut b = SceneBuilder::new(&s);
    let all: Vec<usize> = (1..=9).collect();
    b.handle(&world(&s, 0, &all));
    for i in 1..=9 {
        b.handle(&status(i, 0, &[1], &[], vec![]));
    }
    assert!(drain(&mut b).is_empty(), "every status is in, the truth is not");
    b.handle(&truth(&s, 0));
    let out = drain(&mut b);
    let (_, m) = out.iter().find(|(t, _)| t == "/scene/drones").expect("tick 0 complete with its truth");
    assert_eq!(PosesInFrame::decode(m.data.as_slice()).unwrap().poses.len(), 5, "the drones are drawn");
}

#[test]
fn a_tick_waits_for_the_graph_the_station_decides_at_it_while_the_station_keeps_up() {
    let s = scenario();
    let mut b = SceneBuilder::new(&s);
    let graphs = initial_edges_and(&s, &[[5, 8]]);
    let complete = |b: &mut SceneBuilder, tick| complete_tick(b, &s, tick);
    b.handle(&graph(1, Some(0), &graphs[0]));
    assert!(!complete(&mut b, 0).is_empty(), "tick 0 has its graph");
    assert!(complete(&mut b, 1).is_empty(), "the station keeps up: tick 1 waits for its graph");
    // The station decides epoch 2 at tick 1; the recorder takes it after the statuses.
    b.handle(&graph(2, Some(1), &graphs[1]));
    let out = drain(&mut b);
    assert_eq!(meta(entity(&team_at(&out, 1), "edges/added"), "edges"), "(5,8)");
    // A station that stopped (its newest graph is of tick 1) holds up the tick after it until the
    // world is far enough ahead, and no later tick after that.
    for tick in 2..2 + SCENE_TICK_LAG {
        assert!(complete(&mut b, tick).is_empty(), "tick {tick} waits behind tick 2");
    }
    let ticks: std::collections::BTreeSet<u64> = complete(&mut b, 2 + SCENE_TICK_LAG).iter().map(|(_, m)| m.tick).collect();
    assert_eq!(ticks, (2..=2 + SCENE_TICK_LAG).collect());
}
