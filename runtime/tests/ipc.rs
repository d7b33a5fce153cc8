//! Single-process iceoryx2 round trips under a unique run prefix per test, plus one child process
//! for the dead-node cleanup.

use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use iceoryx2::prelude::*;
use ipc_types::*;
use runtime::*;

/// A run prefix no other test or test run uses: pid, counter, nanoseconds.
fn unique_prefix() -> String {
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    format!(
        "t{}-{}-{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed),
        nanos
    )
}

const ROBOTS: u32 = 3;

fn ctx() -> ValidationContext {
    ValidationContext::new(ROBOTS, 4, 5, 16).expect("valid context")
}

struct Run {
    config: iceoryx2::config::Config,
    names: ServiceNames,
    prefix: String,
}

/// Removes the run's files (iceoryx2 leaves its global management file behind).
impl Drop for Run {
    fn drop(&mut self) {
        let Ok(file_prefix) = iceoryx2_file_prefix(&self.prefix) else { return };
        for dir in ["/dev/shm", "/tmp/iceoryx2"] {
            remove_matching(std::path::Path::new(dir), &file_prefix);
        }
    }
}

fn remove_matching(dir: &std::path::Path, file_prefix: &str) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            remove_matching(&p, file_prefix);
        } else if e.file_name().to_string_lossy().starts_with(file_prefix) {
            let _ = std::fs::remove_file(p);
        }
    }
}

fn new_run() -> Run {
    let prefix = unique_prefix();
    Run {
        config: iceoryx2_config(&prefix, ROBOTS).expect("valid config"),
        names: ServiceNames::new(&prefix).expect("valid prefix"),
        prefix,
    }
}

fn drain_all<T: Message>(inbox: &Inbox<T>) -> Vec<T> {
    let mut got = Vec::new();
    inbox.drain(&ctx(), |m| got.push(*m));
    got
}

/// Sends `msgs` through a fresh Outbox and checks an Inbox created before it gets them in order.
fn round_trip<T: Message + PartialEq>(node: &Node<ipc::Service>, names: &ServiceNames, msgs: &[T]) {
    let inbox = Inbox::<T>::create(node, names, &ctx()).expect("inbox");
    let mut outbox = Outbox::<T>::create(node, names, &ctx()).expect("outbox");
    for m in msgs {
        assert_eq!(outbox.send(m).expect("send"), 1, "one subscriber reached");
    }
    assert_eq!(outbox.sent(), msgs.len() as u64);
    let got = drain_all(&inbox);
    assert_eq!(got.as_slice(), msgs, "{:?}", T::CHANNEL);
    assert_eq!(inbox.stats().received, msgs.len() as u64);
    assert_eq!(inbox.stats().delivered, msgs.len() as u64);
    assert_eq!(inbox.stats().invalid, 0);
    assert!(drain_all(&inbox).is_empty(), "drained twice");
}

fn tick(n: u64) -> WorldTick {
    let mut t = WorldTick::zeroed();
    t.tick = n;
    t.time_s = n as f64 * 0.033;
    t.robot_count = ROBOTS;
    t.drone_count = 1;
    for i in 0..ROBOTS as usize {
        t.poses[i] = [i as f64 + 0.5, n as f64, -1.25];
    }
    t.readings[1].set(0b1010, &[0.1, 0.2, 0.3]).expect("fits");
    t.alive = 0b111;
    t
}

fn graph(epoch: u64) -> DesiredGraph {
    let mut g = DesiredGraph::zeroed();
    g.epoch = epoch;
    g.robot_count = ROBOTS;
    g.set_edge(0, 1, true);
    if epoch.is_multiple_of(2) {
        g.set_edge(1, 2, true);
    }
    g.resources[..3].copy_from_slice(&[0b1, 0b110, 0b1000]);
    g.alive = 0b111;
    g.decided_tick = epoch * 10;
    g.phase = Phase::Planning.into();
    g.last_verdict = Verdict::Benign.into();
    g
}

#[test]
fn every_channel_round_trips() {
    let run = new_run();
    let node = create_node(&run.config, "roundtrip").expect("node");
    round_trip(&node, &run.names, &[tick(1), tick(2)]);

    let mut truth = WorldTruth {
        tick: 4,
        time_s: 0.4,
        ..WorldTruth::zeroed()
    };
    truth.set_state(&[1.0, -2.0, 3.5, 0.0, 1e-9]).expect("fits");
    round_trip(&node, &run.names, &[truth]);

    round_trip(
        &node,
        &run.names,
        &[
            VelocityCommand {
                robot: 0,
                tick: 4,
                v: 0.1,
                omega: -0.3,
                epoch: 2,
            },
            VelocityCommand {
                robot: 2,
                tick: 4,
                v: 0.0,
                omega: 0.7,
                epoch: 2,
            },
        ],
    );

    let mut meas = SharedMeasurement {
        robot: 1,
        tick: 4,
        epoch: 2,
        ..SharedMeasurement::zeroed()
    };
    let empty = meas;
    meas.set_rows(0b0011, &[9.0, 8.0, 7.0]).expect("fits");
    // Per-sender channel: robot 1's own service.
    let inbox = SenderInboxes::<SharedMeasurement>::create(&run.names, &ctx());
    inbox.follow(&node, 0b10).expect("follow");
    let mut outbox = Outbox::<SharedMeasurement>::create_for_robot(&node, &run.names, &ctx(), 1).expect("outbox");
    for m in [&meas, &empty] {
        assert_eq!(outbox.send(m).expect("send"), 1, "one subscriber reached");
    }
    let mut got = Vec::new();
    inbox.drain(&ctx(), |m| got.push(*m));
    assert_eq!(got, vec![meas, empty]);

    round_trip(
        &node,
        &run.names,
        &[FaultReport {
            robot: 2,
            sensor: 3,
            detected_tick: 50,
            report_id: 7,
        }],
    );
    round_trip(
        &node,
        &run.names,
        &[FaultAck {
            robot: 2,
            sensor: 3,
            report_id: 7,
        }],
    );
    round_trip(&node, &run.names, &[graph(1), graph(2)]);

    let mut status = AgentStatus {
        robot: 1,
        tick: 4,
        epoch: 2,
        healthy_sensors: 0b11,
        oho: 1,
        ..AgentStatus::zeroed()
    };
    status.lambda_min = 0.125;
    status.neighbours_heard = 0b101;
    status.set_estimate(&[0.5; 5]).expect("fits");
    round_trip(&node, &run.names, &[status]);
}

#[test]
fn invalid_raw_message_is_dropped_and_counted() {
    let run = new_run();
    let node = create_node(&run.config, "invalid").expect("node");
    let inbox = Inbox::<FaultReport>::create(&node, &run.names, &ctx()).expect("inbox");

    // A peer that bypasses Outbox validation.
    let name = run.names.publish_subscribe(Channel::FaultReport);
    let raw = open_publish_subscribe::<FaultReport>(
        &node,
        name,
        &pubsub_qos(Channel::FaultReport, ROBOTS),
    )
    .expect("open raw");
    let publisher = raw.publisher_builder().create().expect("raw publisher");
    let bad = FaultReport {
        robot: ROBOTS,
        sensor: 0,
        detected_tick: 1,
        report_id: 1,
    };
    let good = FaultReport {
        robot: 1,
        sensor: 0,
        detected_tick: 1,
        report_id: 2,
    };
    publisher.send_copy(bad).expect("send bad");
    publisher.send_copy(good).expect("send good");

    assert_eq!(drain_all(&inbox), vec![good]);
    let stats = inbox.stats();
    assert_eq!((stats.received, stats.delivered, stats.invalid), (2, 1, 1));
    assert_eq!(
        stats.last_invalid.as_ref().map(|e| e.field()),
        Some("robot")
    );

    // The Outbox refuses to send it at all.
    let mut outbox = Outbox::<FaultReport>::create(&node, &run.names, &ctx()).expect("outbox");
    let err = outbox
        .send(&bad)
        .expect_err("invalid message must be refused");
    assert!(matches!(err, IpcError::InvalidOutgoing { .. }), "{err}");
    assert!(err.to_string().contains("resmon::v1::FaultReport"), "{err}");
    assert_eq!(outbox.sent(), 0);
}

#[test]
fn different_prefixes_do_not_see_each_other() {
    let run_a = new_run();
    let run_b = new_run();
    let node_a = create_node(&run_a.config, "a").expect("node a");
    let node_b = create_node(&run_b.config, "b").expect("node b");
    // Same service names in both configs: only global.prefix separates them.
    let inbox_b = Inbox::<VelocityCommand>::create(&node_b, &run_a.names, &ctx()).expect("inbox b");
    let mut outbox_a =
        Outbox::<VelocityCommand>::create(&node_a, &run_a.names, &ctx()).expect("outbox a");
    let cmd = VelocityCommand {
        robot: 1,
        tick: 1,
        v: 0.2,
        omega: 0.0,
        epoch: 1,
    };
    assert_eq!(
        outbox_a.send(&cmd).expect("send"),
        0,
        "no subscriber in run a yet"
    );
    let inbox_a = Inbox::<VelocityCommand>::create(&node_a, &run_a.names, &ctx()).expect("inbox a");
    assert_eq!(outbox_a.send(&cmd).expect("send"), 1);
    assert_eq!(drain_all(&inbox_a), vec![cmd]);
    assert!(drain_all(&inbox_b).is_empty());
    assert_eq!(inbox_b.stats().received, 0);

    // Node listings are per run as well.
    let listed_b = cleanup_stale_resources(&run_b.config).expect("list b");
    assert_eq!((listed_b.alive, listed_b.dead), (1, 0));
}

#[test]
fn late_subscriber_gets_the_last_desired_graph() {
    let run = new_run();
    let base = create_node(&run.config, "base").expect("base node");
    let mut outbox = Outbox::<DesiredGraph>::create(&base, &run.names, &ctx()).expect("outbox");
    outbox.send(&graph(1)).expect("send 1");
    outbox.send(&graph(2)).expect("send 2");

    // A (re)starting agent: its own node, created after the graph was published.
    let agent = create_node(&run.config, "agent").expect("agent node");
    let inbox = Inbox::<DesiredGraph>::create(&agent, &run.names, &ctx()).expect("inbox");
    assert!(
        outbox.update_connections().expect("update"),
        "the new subscriber is seen"
    );
    assert!(
        !outbox.update_connections().expect("update"),
        "and only once"
    );
    assert_eq!(
        drain_all(&inbox),
        vec![graph(2)],
        "history of 1: only the newest graph"
    );
}

#[test]
fn a_restarted_base_station_gets_the_reports_its_predecessor_did_not_journal() {
    let run = new_run();
    let agent = create_node(&run.config, "agent").expect("agent node");
    let mut outbox = Outbox::<FaultReport>::create(&agent, &run.names, &ctx()).expect("outbox");
    assert!(FAULT_REPORT_HISTORY > 0);
    let report = |sensor: u32, report_id: u64| FaultReport { robot: 1, sensor, detected_tick: 150, report_id };
    {
        let base = create_node(&run.config, "base").expect("base node");
        let inbox = Inbox::<FaultReport>::create(&base, &run.names, &ctx()).expect("inbox");
        outbox.update_connections().expect("update");
        for id in 1..=FAULT_REPORT_HISTORY as u64 + 1 {
            outbox.send(&report(id as u32 % 4, id)).expect("send");
        }
        assert_eq!(drain_all(&inbox).len(), FAULT_REPORT_HISTORY + 1, "the first station received them all, then died");
    }
    let restarted = create_node(&run.config, "base2").expect("restarted base node");
    let inbox = Inbox::<FaultReport>::create(&restarted, &run.names, &ctx()).expect("inbox");
    assert!(drain_all(&inbox).is_empty(), "nothing before the agent's publisher sees the new station");
    // The count of subscribers is back where it was, so this does not report (or notify) a new
    // one; the connection, and with it the history, is made all the same.
    outbox.update_connections().expect("update");
    let ids: Vec<u64> = drain_all(&inbox).iter().map(|r| r.report_id).collect();
    assert_eq!(ids, (2..=FAULT_REPORT_HISTORY as u64 + 1).collect::<Vec<_>>(), "the newest FAULT_REPORT_HISTORY reports, in order");
}

#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("resmon::v2::FaultAck")]
struct FaultAckFromNewerBinary {
    robot: u32,
    sensor: u32,
    report_id: u64,
}

#[test]
fn other_type_name_on_a_service_is_refused_as_other_protocol() {
    assert_eq!(size_of::<FaultAckFromNewerBinary>(), size_of::<FaultAck>());
    assert_eq!(
        align_of::<FaultAckFromNewerBinary>(),
        align_of::<FaultAck>()
    );
    let run = new_run();
    let node = create_node(&run.config, "proto").expect("node");
    let _existing = Outbox::<FaultAck>::create(&node, &run.names, &ctx()).expect("outbox");
    let name = run.names.publish_subscribe(Channel::FaultAck);
    let err = open_publish_subscribe::<FaultAckFromNewerBinary>(
        &node,
        name,
        &pubsub_qos(Channel::FaultAck, ROBOTS),
    )
    .expect_err("another type name must be refused");
    assert!(
        matches!(&err, IpcError::IncompatibleTypes { service, .. } if service == name.as_str()),
        "{err:?}"
    );
    let text = err.to_string();
    assert!(
        text.contains("peer binary speaks another protocol version"),
        "{text}"
    );
    assert!(text.contains("resmon::v2::FaultAck"), "{text}");
}

#[test]
fn larger_team_on_an_existing_service_is_refused_with_a_clear_error() {
    let run = new_run();
    let node = create_node(&run.config, "qos").expect("node");
    let _small = Inbox::<FaultReport>::create(&node, &run.names, &ctx()).expect("inbox");
    let bigger = ValidationContext::new(ROBOTS + 5, 4, 5, 16).expect("valid");
    let err = Outbox::<FaultReport>::create(&node, &run.names, &bigger)
        .expect_err("must be refused");
    assert!(matches!(err, IpcError::IncompatibleQos { .. }), "{err:?}");
    assert!(err.to_string().contains("same robot_count"), "{err}");
}

#[test]
fn invalid_node_name_is_an_error() {
    let run = new_run();
    let long = "n".repeat(200);
    assert!(matches!(
        create_node(&run.config, &long),
        Err(IpcError::NodeName { .. })
    ));
}

#[test]
fn waiter_wakes_on_a_message_from_another_thread_then_sleeps() {
    let run = new_run();
    let node = create_node(&run.config, "waiter").expect("node");
    let inbox = Inbox::<FaultReport>::create(&node, &run.names, &ctx()).expect("inbox");
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .expect("waitset");
    let waiter = runtime::wait::Waiter::new(&waitset, &[&inbox]).expect("attach");

    let expected = FaultReport { robot: 2, sensor: 1, detected_tick: 99, report_id: 3 };
    let (done_tx, done_rx) = mpsc::channel::<()>();
    let sender_config = run.config.clone();
    let sender_names = run.names.clone();
    let sender = std::thread::spawn(move || -> Result<(), String> {
        let node = create_node(&sender_config, "sender").map_err(|e| e.to_string())?;
        let mut outbox = Outbox::<FaultReport>::create(&node, &sender_names, &ctx())
            .map_err(|e| e.to_string())?;
        outbox.send(&expected).map_err(|e| e.to_string())?;
        // Keep the publisher alive until the receiver is done (bounded, so it cannot hang).
        let _ = done_rx.recv_timeout(Duration::from_secs(30));
        Ok(())
    });

    let mut got = Vec::new();
    let end = waiter
        .wait_until(Instant::now() + Duration::from_secs(30), || {
            inbox.drain(&ctx(), |m| got.push(*m));
            !got.is_empty()
        })
        .expect("wait");
    assert_eq!(end, runtime::wait::WaitEnd::Ready);
    assert_eq!(got, vec![expected], "the Waiter woke and drain delivered the message");

    // The wake-up was consumed: with nothing more sent, the next wait sleeps until its deadline
    // (looking again only on its sweep timeouts: 1, 2, 4, 8, 16 ms, then every 25 ms) instead
    // of spinning on a listener that stays readable.
    let mut looks = 0;
    let started = Instant::now();
    let end = waiter
        .wait_until(started + Duration::from_millis(200), || {
            looks += 1;
            inbox.drain(&ctx(), |m| got.push(*m));
            false
        })
        .expect("wait");
    assert_eq!(end, runtime::wait::WaitEnd::Deadline);
    assert!(started.elapsed() >= Duration::from_millis(200));
    assert!(looks <= 30, "ready() ran {looks} times in 200 ms of waiting: the wait spins");
    assert_eq!(got.len(), 1, "nothing else arrived");
    let _ = done_tx.send(());
    sender.join().expect("sender thread").expect("sender");
}

#[test]
fn a_spinning_wait_counts_its_looks_yields_and_waits() {
    let run = new_run();
    let node = create_node(&run.config, "spinner").expect("node");
    let inbox = Inbox::<FaultReport>::create(&node, &run.names, &ctx()).expect("inbox");
    let waitset = WaitSetBuilder::new().create::<ipc::Service>().expect("waitset");
    let waiter = runtime::wait::Waiter::new(&waitset, &[&inbox]).expect("attach").spinning_for(Duration::from_millis(20));
    // Nothing arrives: the wait spins for 20 ms (yielding between looks), then sleeps until its
    // sweep timeouts and the deadline.
    let mut looks = 0u64;
    let end = waiter
        .wait_until(Instant::now() + Duration::from_millis(80), || {
            looks += 1;
            false
        })
        .expect("wait");
    assert_eq!(end, runtime::wait::WaitEnd::Deadline);
    let c = waiter.counts();
    assert!(c.yields > 0 && c.blocks > 0, "{c:?}");
    // Each look but the first followed a yield or a wait on the WaitSet.
    assert_eq!((c.looks, c.yields + c.blocks + 1), (looks, looks), "{c:?}");
}

#[test]
fn send_to_rings_only_the_doorbells_asked_for_among_those_set() {
    let run = new_run();
    let node = create_node(&run.config, "robots").expect("node");
    let doorbells: Vec<Doorbell> = (0..ROBOTS as usize)
        .map(|r| Doorbell::create::<SharedMeasurement>(&node, &run.names, &ctx(), r).expect("doorbell"))
        .collect();
    let followers: Vec<SenderInboxes<SharedMeasurement>> = (0..ROBOTS).map(|_| SenderInboxes::create(&run.names, &ctx())).collect();
    for inbox in &followers {
        inbox.follow(&node, 1 << 0).expect("follow robot 0");
    }
    let mut outbox = Outbox::<SharedMeasurement>::create_for_robot(&node, &run.names, &ctx(), 0).expect("outbox");
    // Robot 0 rings robots 1 and 2 (its neighbours), not itself; bits beyond the team are ignored.
    assert!(outbox.set_doorbells(&node, 0b110 | 1 << 90).expect("doorbells"));
    assert!(!outbox.set_doorbells(&node, 0b110).expect("same set"), "an unchanged set is no change");
    let mut msg = SharedMeasurement { robot: 0, tick: 5, ..SharedMeasurement::zeroed() };
    msg.set_rows(0b1, &[1.0]).expect("fits");
    let reached = outbox.send_to(&msg, 0b011).expect("send");
    assert_eq!(reached, ROBOTS as usize, "the sample reaches every follower");

    let rung = |d: &Doorbell| runtime::WakeupSource::listener(d).try_wait(|_| {}).expect("try_wait") > 0;
    assert!(!rung(&doorbells[0]), "robot 0's doorbell is not among those set");
    assert!(rung(&doorbells[1]), "robot 1 was asked for");
    assert!(!rung(&doorbells[2]), "robot 2 was not asked for this time");
    // A plain send rings every doorbell set.
    outbox.send(&msg).expect("send");
    assert_eq!(doorbells.iter().map(rung).collect::<Vec<_>>(), vec![false, true, true]);
    for (i, inbox) in followers.iter().enumerate() {
        assert_eq!(inbox.drain(&ctx(), |_| {}), 2, "follower {i} has both samples");
    }
    // Dropping robot 2's doorbell: it is not rung any more.
    assert!(outbox.set_doorbells(&node, 0b010).expect("doorbells"));
    outbox.send(&msg).expect("send");
    assert_eq!(doorbells.iter().map(rung).collect::<Vec<_>>(), vec![false, true, false]);
}

#[test]
fn sender_inboxes_receive_only_the_followed_robots() {
    let run = new_run();
    let node = create_node(&run.config, "followers").expect("node");
    let mut outboxes: Vec<Outbox<SharedMeasurement>> = (0..ROBOTS as usize)
        .map(|r| Outbox::create_for_robot(&node, &run.names, &ctx(), r).expect("outbox"))
        .collect();
    let inbox = SenderInboxes::<SharedMeasurement>::create(&run.names, &ctx());
    // Bits beyond the team are ignored.
    assert!(inbox.follow(&node, 0b10 | 1 << 100).expect("follow"));
    assert_eq!(inbox.following(), 0b10);
    assert!(!inbox.follow(&node, 0b10).expect("same set"), "an unchanged set is no change");
    let send_all = |outboxes: &mut Vec<Outbox<SharedMeasurement>>, tick: u64| {
        for (r, out) in outboxes.iter_mut().enumerate() {
            let mut m = SharedMeasurement { robot: r as u32, tick, ..SharedMeasurement::zeroed() };
            m.set_rows(0b1, &[r as f64]).expect("fits");
            out.send(&m).expect("send");
        }
    };
    let heard = |inbox: &SenderInboxes<SharedMeasurement>| {
        let mut got = Vec::new();
        inbox.drain(&ctx(), |m| got.push((m.robot, m.tick)));
        got
    };
    send_all(&mut outboxes, 1);
    assert_eq!(heard(&inbox), vec![(1, 1)], "only robot 1 is followed");

    // Following robot 2 as well: its latest sample arrives from the history once its publisher
    // updates its connections (the agents do so while they wait).
    assert!(inbox.follow(&node, 0b110).expect("follow"));
    for out in &mut outboxes {
        out.update_connections().expect("update");
    }
    assert_eq!(heard(&inbox), vec![(2, 1)], "robot 2's history");
    send_all(&mut outboxes, 2);
    assert_eq!(heard(&inbox), vec![(1, 2), (2, 2)], "robots 1 and 2, in robot order");
    send_all(&mut outboxes, 3);
    let mut from_2 = Vec::new();
    assert_eq!(inbox.drain_from(&ctx(), 0b101, |m| from_2.push((m.robot, m.tick))), 1);
    assert_eq!(from_2, vec![(2, 3)], "robot 0 is not followed, robot 1 not asked for");
    assert_eq!(heard(&inbox), vec![(1, 3)], "robot 1's sample waited in its queue");

    // Taking one sample per robot: a robot's queue is left once it is no longer wanted.
    send_all(&mut outboxes, 4);
    send_all(&mut outboxes, 5);
    let (mut wanted, mut got) = (0b110u128, Vec::new());
    let taken = inbox.drain_wanted(&ctx(), wanted, |m| {
        got.push((m.robot, m.tick));
        if m.robot == 2 {
            wanted &= !0b100; // robot 1 stays wanted: both of its samples are taken
        }
        wanted
    });
    assert_eq!((taken, got), (3, vec![(1, 4), (1, 5), (2, 4)]));
    assert_eq!(heard(&inbox), vec![(2, 5)], "robot 2's later sample waited in its queue");

    // Dropping robot 1 disconnects from its service.
    assert!(inbox.follow(&node, 0b100).expect("follow"));
    send_all(&mut outboxes, 6);
    assert_eq!(heard(&inbox), vec![(2, 6)]);
    let stats = inbox.stats();
    assert_eq!((stats.delivered, stats.invalid), (11, 0));
}

#[test]
fn a_sample_naming_another_sender_than_its_service_is_invalid() {
    let run = new_run();
    let node = create_node(&run.config, "impostor").expect("node");
    let mut robot_1 = Outbox::<SharedMeasurement>::create_for_robot(&node, &run.names, &ctx(), 1).expect("outbox");
    let inbox = SenderInboxes::<SharedMeasurement>::create(&run.names, &ctx());
    inbox.follow(&node, 0b10).expect("follow");
    let mut forged = SharedMeasurement { robot: 2, tick: 7, ..SharedMeasurement::zeroed() };
    forged.set_rows(0b1, &[1.0]).expect("fits");
    robot_1.send(&forged).expect("send");
    assert_eq!(inbox.drain(&ctx(), |_| panic!("a forged sample was delivered")), 0);
    let stats = inbox.stats();
    assert_eq!((stats.received, stats.invalid), (1, 1));
    let text = stats.last_invalid.expect("reason").to_string();
    assert!(text.contains("`robot` = 2") && text.contains("expected 1"), "{text}");
}

#[test]
fn a_per_sender_channel_without_a_sender_is_a_clear_error() {
    let run = new_run();
    let node = create_node(&run.config, "nosender").expect("node");
    let err = Outbox::<SharedMeasurement>::create(&node, &run.names, &ctx()).expect_err("refused");
    assert!(matches!(err, IpcError::SenderRequired { channel: "agent/measurement" }), "{err:?}");
    assert!(err.to_string().contains("one service per sending robot"), "{err}");
    let err = Inbox::<SharedMeasurement>::create(&node, &run.names, &ctx()).expect_err("refused");
    assert!(err.to_string().contains("SenderInboxes"), "{err}");
}

const CHILD_ENV: &str = "RESMON_IPC_TYPES_CHILD_PREFIX";

/// Helper run as a child process by `dead_nodes_are_cleaned_up`: opens a node with services and
/// dies without cleanup.
#[test]
#[ignore = "run only as the child of dead_nodes_are_cleaned_up"]
fn child_dies_holding_a_node() {
    let Ok(prefix) = std::env::var(CHILD_ENV) else {
        return;
    };
    let config = iceoryx2_config(&prefix, ROBOTS).expect("config");
    let names = ServiceNames::new(&prefix).expect("names");
    let node = create_node(&config, "doomed").expect("node");
    let outbox = Outbox::<FaultReport>::create(&node, &names, &ctx()).expect("outbox");
    std::hint::black_box(&outbox);
    std::process::abort();
}

#[test]
fn dead_nodes_are_cleaned_up() {
    let run = new_run();
    let exe = std::env::current_exe().expect("test binary path");
    let status = std::process::Command::new(exe)
        .args([
            "--ignored",
            "--exact",
            "child_dies_holding_a_node",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_ENV, run.names.prefix())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .expect("spawn child");
    assert!(!status.success(), "the child must die by abort");

    let first = cleanup_stale_resources(&run.config).expect("cleanup");
    assert_eq!(
        first,
        CleanupReport {
            alive: 0,
            dead: 1,
            removed: 1,
            failed: vec![],
            unknown: 0
        }
    );
    let second = cleanup_stale_resources(&run.config).expect("cleanup again");
    assert_eq!(second, CleanupReport::default(), "nothing left");

    // The dead node's service can be reused with the same capacities.
    let node = create_node(&run.config, "heir").expect("node");
    let inbox = Inbox::<FaultReport>::create(&node, &run.names, &ctx()).expect("inbox");
    let mut outbox = Outbox::<FaultReport>::create(&node, &run.names, &ctx()).expect("outbox");
    let report = FaultReport {
        robot: 0,
        sensor: 1,
        detected_tick: 3,
        report_id: 1,
    };
    outbox.send(&report).expect("send");
    assert_eq!(drain_all(&inbox), vec![report]);
}

/// Opens `name` the way iceoryx2's zenoh link tunnel does: with every setting taken from its
/// config's defaults (iceoryx2-link `PublishSubscribeSettings::from_config`, `apply_settings`).
fn open_like_the_tunnel(node: &Node<ipc::Service>, name: &ServiceName, bridge: &iceoryx2::config::Config) -> Result<(), String> {
    let d = &bridge.defaults.publish_subscribe;
    node.service_builder(name)
        .publish_subscribe::<FaultReport>()
        .max_subscribers(d.max_subscribers)
        .max_publishers(d.max_publishers)
        .max_nodes(d.max_nodes)
        .history_size(d.publisher_history_size)
        .subscriber_max_buffer_size(d.subscriber_max_buffer_size)
        .subscriber_max_borrowed_samples(d.subscriber_max_borrowed_samples)
        .enable_safe_overflow(d.enable_safe_overflow)
        .open_or_create()
        .map(|_| ())
        .map_err(|e| format!("{e:?}"))
}

fn open_event_like_the_tunnel(node: &Node<ipc::Service>, name: &ServiceName, bridge: &iceoryx2::config::Config) -> Result<(), String> {
    let d = &bridge.defaults.event;
    node.service_builder(name)
        .event()
        .max_notifiers(d.max_notifiers)
        .max_listeners(d.max_listeners)
        .max_nodes(d.max_nodes)
        .event_id_max_value(d.event_id_max_value)
        .disable_deadline()
        .disable_notifier_created_event()
        .disable_notifier_dropped_event()
        .disable_notifier_dead_event()
        .open_or_create()
        .map(|_| ())
        .map_err(|e| format!("{e:?}"))
}

#[test]
fn bridged_services_and_the_tunnel_open_each_other_whoever_comes_first() {
    for resmon_first in [true, false] {
        let run = new_run();
        let names = run.names.clone().with_qos(QosProfile::Bridged);
        let bridge = iceoryx2_bridge_config(&run.prefix, ROBOTS).expect("bridge config");
        let node = create_node(&run.config, "resmon").expect("node");
        let tunnel = create_node(&bridge, "tunnel").expect("tunnel node");
        let data = names.publish_subscribe(Channel::FaultReport);
        let event = names.event(Channel::FaultReport);
        if resmon_first {
            let _inbox = Inbox::<FaultReport>::create(&node, &names, &ctx()).expect("resmon inbox");
            assert_eq!(open_like_the_tunnel(&tunnel, data, &bridge), Ok(()));
            assert_eq!(open_event_like_the_tunnel(&tunnel, event, &bridge), Ok(()));
        } else {
            open_like_the_tunnel(&tunnel, data, &bridge).expect("tunnel creates the mirror");
            open_event_like_the_tunnel(&tunnel, event, &bridge).expect("tunnel creates the event mirror");
            Inbox::<FaultReport>::create(&node, &names, &ctx()).expect("resmon opens the mirror");
            Outbox::<FaultReport>::create(&node, &names, &ctx()).expect("resmon publishes on the mirror");
        }
    }
    // The local profile's per-role sizes are what the tunnel could not open (the failure the
    // bridged profile exists for).
    let run = new_run();
    let bridge = iceoryx2_bridge_config(&run.prefix, ROBOTS).expect("bridge config");
    let node = create_node(&run.config, "resmon").expect("node");
    let tunnel = create_node(&bridge, "tunnel").expect("tunnel node");
    let _graphs = Inbox::<DesiredGraph>::create(&node, &run.names, &ctx()).expect("local inbox");
    let err = open_like_the_tunnel(&tunnel, run.names.publish_subscribe(Channel::DesiredGraph), &bridge);
    assert!(err.is_err(), "a local-profile service must refuse the tunnel's settings");
}
