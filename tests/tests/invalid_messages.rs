//! Invalid messages injected on the run's services are dropped and counted, and nothing crashes:
//! the run completes with the same decisions as without them.

mod common;

use iceoryx2::prelude::*;
use ipc_types::{iceoryx2_config, pubsub_qos, event_qos, Channel, DesiredGraph, FaultReport, RecorderProgress, ServiceNames, VelocityCommand};
use runtime::{open_event, open_publish_subscribe};
use resmon_tests::ResmonRun;
use std::time::{Duration, Instant};

/// A raw publisher (no validation on the way out) with its event notifier.
struct Injector<T: ZeroCopySend + std::fmt::Debug + Copy + 'static> {
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
}

impl<T: ZeroCopySend + std::fmt::Debug + Copy + 'static> Injector<T> {
    fn new(node: &Node<ipc::Service>, names: &ServiceNames, channel: Channel, robots: u32) -> Self {
        let svc = open_publish_subscribe::<T>(node, names.publish_subscribe(channel), &pubsub_qos(channel, robots)).expect("open service");
        let event = open_event(node, names.event(channel), &event_qos(channel, robots)).expect("event");
        Self { publisher: svc.publisher_builder().create().expect("publisher"), notifier: event.notifier_builder().create().expect("notifier") }
    }

    fn send(&self, m: T) -> bool {
        let ok = self.publisher.send_copy(m).is_ok();
        let _ = self.notifier.notify();
        ok
    }
}

#[test]
fn injected_invalid_messages_are_dropped_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = common::shortened_paper(dir.path(), 320);
    let out = dir.path().join("run");
    let mut run = ResmonRun::start(&out, &[scenario.to_str().unwrap()]);

    // Wait until the world is ticking, then inject from a node of our own under the run's prefix.
    let world = out.join("data/world.jsonl");
    let start = Instant::now();
    while std::fs::metadata(&world).map(|m| m.len() < 20_000).unwrap_or(true) {
        assert!(start.elapsed() < Duration::from_secs(120), "the run never started ticking");
        std::thread::sleep(Duration::from_millis(50));
    }
    let config = iceoryx2_config(&run.prefix, 9).unwrap();
    let names = ServiceNames::new(&run.prefix).unwrap();
    let node = NodeBuilder::new().config(&config).create::<ipc::Service>().expect("node");

    let bad_command = VelocityCommand { robot: 200, tick: 0, v: 0.1, omega: 0.0, epoch: 1 };
    let nan_command = VelocityCommand { robot: 3, tick: 0, v: f64::NAN, omega: 0.0, epoch: 1 };
    let bad_report = FaultReport { robot: 2, sensor: 17, detected_tick: 5, report_id: 1 };
    let mut bad_graph = DesiredGraph::zeroed();
    bad_graph.epoch = 1000;
    bad_graph.robot_count = 9;
    bad_graph.adjacency[0] = 1 << 1; // asymmetric: robot 2 does not list robot 1
    let commands = Injector::<VelocityCommand>::new(&node, &names, Channel::AgentCommand, 9);
    let reports = Injector::<FaultReport>::new(&node, &names, Channel::FaultReport, 9);
    let graphs = Injector::<DesiredGraph>::new(&node, &names, Channel::DesiredGraph, 9);
    // Claims a tick the world has not reached: ignored (it would let the world outrun the recorder).
    let progress = Injector::<RecorderProgress>::new(&node, &names, Channel::RecorderProgress, 9);
    let future_progress = RecorderProgress { tick: 1_000_000 };
    // Repeated for a while: a new publisher reaches a subscriber once the connection is made.
    let mut sent = 0;
    for _ in 0..10 {
        sent += [commands.send(bad_command), commands.send(nan_command), reports.send(bad_report), graphs.send(bad_graph), progress.send(future_progress)].iter().filter(|ok| **ok).count();
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(sent, 50);
    drop((commands, reports, graphs, progress, node));

    let (status, stdout, stderr) = run.wait(Duration::from_secs(300));
    assert!(status.success(), "run failed: {stdout}\n{stderr}");
    let summary = common::read_json(&out.join("summary.json"));
    // The world drops both commands; the base station the report; the world and all nine agents
    // the graph (each receiver counts what it drops).
    let invalid = summary["invalid_messages"].as_u64().unwrap();
    assert!(invalid >= 2 + 1 + 10, "invalid messages counted: {invalid}");
    // The world: both commands, the graph and the implausible progress.
    let world = common::read_json(&out.join("data/world.stats.json"));
    assert!(world["invalid"].as_u64().unwrap() >= 2 + 1 + 1, "{world}");
    assert_eq!(summary["deadline_misses"], 0, "the world never waited on the forged progress");
    // Nothing of it reached a decision: the two scheduled faults, as without injection.
    let faults = summary["faults"].as_array().unwrap();
    assert_eq!(faults.len(), 2);
    assert_eq!(faults[0]["verdict"], "reconfigured");
    assert_eq!(faults[1]["verdict"], "benign");
    assert_eq!(summary["final_team_oho"], true);
    assert!(resmon_tests::run_files(&run.prefix).is_empty(), "shared memory left behind");
}
