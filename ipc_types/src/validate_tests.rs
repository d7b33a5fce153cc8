//! Validation of every message type: a good message passes, each kind of bad field is rejected
//! and named.

use crate::*;

/// 4 robots, 3 sensors, state dimension 6, at most 8 rows per robot.
fn ctx() -> ValidationContext {
    ValidationContext::new(4, 3, 6, 8).expect("valid context")
}

/// Asserts that `msg` fails with an error naming `field`, and returns the error.
fn rejected<T: Validate>(msg: &T, ctx: &ValidationContext, field: &str) -> InvalidMessage {
    match msg.validate(ctx) {
        Ok(()) => panic!("message with bad `{field}` was accepted"),
        Err(e) => {
            assert_eq!(e.field(), field, "error {e} names the wrong field");
            assert!(
                e.to_string().contains(field),
                "message {e:?} does not name {field}"
            );
            e
        }
    }
}

fn good_tick() -> WorldTick {
    let mut t = WorldTick::zeroed();
    t.tick = 17;
    t.time_s = 1.7;
    t.robot_count = 4;
    t.drone_count = 1;
    for i in 0..4 {
        t.poses[i] = [i as f64, -(i as f64), 0.5];
    }
    t.readings[0].set(0b101, &[1.0, 2.0, 3.0]).expect("fits");
    t.readings[2].set(0b010, &[4.0]).expect("fits");
    t.alive = 0b1111;
    t
}

#[test]
fn world_tick_good_passes_and_unused_entries_are_ignored() {
    let mut t = good_tick();
    assert_eq!(t.validate(&ctx()), Ok(()));
    // Entries beyond the counts are not part of the message.
    t.poses[4] = [f64::NAN; 3];
    t.readings[0].values[3] = f64::NAN;
    t.readings[5].row_count = 999;
    assert_eq!(t.validate(&ctx()), Ok(()));
}

#[test]
fn world_tick_bad_fields_are_named() {
    let c = ctx();
    let mut t = good_tick();
    t.time_s = f64::NAN;
    assert!(matches!(
        rejected(&t, &c, "time_s"),
        InvalidMessage::NonFinite { .. }
    ));

    let mut t = good_tick();
    t.robot_count = 5;
    assert_eq!(
        rejected(&t, &c, "robot_count"),
        InvalidMessage::Mismatch {
            field: "robot_count".into(),
            value: 5,
            expected: 4
        }
    );

    let mut t = good_tick();
    t.drone_count = 22; // more drones than a MAX_STATE-sized swarm holds
    assert!(matches!(
        rejected(&t, &c, "drone_count"),
        InvalidMessage::TooLarge {
            value: 22,
            limit: 21,
            ..
        }
    ));

    let mut t = good_tick();
    t.poses[2][1] = f64::INFINITY;
    rejected(&t, &c, "poses[2][1]");

    let mut t = good_tick();
    t.readings[0].sensors_with_data = 0b1001; // sensor index 3 does not exist
    assert!(matches!(
        rejected(&t, &c, "readings[0].sensors_with_data"),
        InvalidMessage::MaskBeyondRange { count: 3, .. }
    ));

    let mut t = good_tick();
    t.readings[0].row_count = 9;
    assert!(matches!(
        rejected(&t, &c, "readings[0].row_count"),
        InvalidMessage::TooLarge { limit: 8, .. }
    ));

    // Two sensors cannot produce a single row.
    let mut t = good_tick();
    t.readings[0].row_count = 1;
    assert!(matches!(
        rejected(&t, &c, "readings[0].row_count"),
        InvalidMessage::RowsInconsistent {
            row_count: 1,
            min: 2,
            max: 8,
            ..
        }
    ));

    // No sensor, but rows.
    let mut t = good_tick();
    t.readings[1].row_count = 2;
    assert!(matches!(
        rejected(&t, &c, "readings[1].row_count"),
        InvalidMessage::RowsInconsistent { min: 0, max: 0, .. }
    ));

    let mut t = good_tick();
    t.readings[0].values[2] = f64::NEG_INFINITY;
    rejected(&t, &c, "readings[0].values[2]");

    let mut t = good_tick();
    t.alive |= 1 << 4;
    rejected(&t, &c, "alive");
}

#[test]
fn rows_per_sensor_makes_row_counts_exact() {
    let c = ctx().with_rows_per_sensor(&[1, 2, 1]).expect("valid table");
    assert_eq!(c.rows_per_sensor(), Some(&[1u32, 2, 1][..]));
    let mut t = good_tick();
    // sensors 0 and 2: 1 + 1 rows expected, 3 given.
    assert!(matches!(
        rejected(&t, &c, "readings[0].row_count"),
        InvalidMessage::RowsInconsistent {
            row_count: 3,
            min: 2,
            max: 2,
            ..
        }
    ));
    t.readings[0].set(0b101, &[1.0, 2.0]).expect("fits");
    // sensor 1: 2 rows expected, 1 given.
    rejected(&t, &c, "readings[2].row_count");
    t.readings[2].set(0b010, &[4.0, 5.0]).expect("fits");
    assert_eq!(t.validate(&c), Ok(()));

    assert!(
        ctx().with_rows_per_sensor(&[1, 2]).is_err(),
        "table shorter than sensor_count"
    );
    assert!(
        ctx().with_rows_per_sensor(&[1, 0, 1]).is_err(),
        "sensor without rows"
    );
    assert!(
        ctx().with_rows_per_sensor(&[1, 9, 1]).is_err(),
        "more rows than max_rows_per_robot"
    );
}

#[test]
fn world_truth() {
    let c = ctx();
    let mut good = WorldTruth::zeroed();
    good.time_s = 0.1;
    good.set_state(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
        .expect("fits");
    assert_eq!(good.validate(&c), Ok(()));

    let mut t = good;
    t.state_dim = 5;
    rejected(&t, &c, "state_dim");
    let mut t = good;
    t.state[3] = f64::NAN;
    rejected(&t, &c, "state[3]");
    let mut t = good;
    t.time_s = f64::INFINITY;
    rejected(&t, &c, "time_s");
}

#[test]
fn velocity_command() {
    let c = ctx();
    let good = VelocityCommand {
        robot: 3,
        tick: 5,
        v: 0.1,
        omega: -0.2,
        epoch: 2,
    };
    assert_eq!(good.validate(&c), Ok(()));
    let mut m = good;
    m.robot = 4;
    assert_eq!(
        rejected(&m, &c, "robot"),
        InvalidMessage::OutOfRange {
            field: "robot".into(),
            value: 4,
            limit: 4
        }
    );
    let mut m = good;
    m.v = f64::NAN;
    rejected(&m, &c, "v");
    let mut m = good;
    m.omega = f64::NEG_INFINITY;
    rejected(&m, &c, "omega");
}

#[test]
fn shared_measurement() {
    let c = ctx();
    let empty = SharedMeasurement {
        robot: 1,
        tick: 3,
        epoch: 1,
        ..SharedMeasurement::zeroed()
    };
    assert_eq!(empty.validate(&c), Ok(()), "an empty measurement is valid");
    let mut good = empty;
    good.set_rows(0b011, &[0.5, 0.25]).expect("fits");
    assert_eq!(good.validate(&c), Ok(()));

    let mut m = good;
    m.robot = 7;
    rejected(&m, &c, "robot");
    let mut m = good;
    m.sensors = 0b1000;
    rejected(&m, &c, "sensors");
    let mut m = good;
    m.row_count = 0;
    rejected(&m, &c, "row_count");
    let mut m = good;
    m.values[1] = f64::NAN;
    rejected(&m, &c, "values[1]");
}

#[test]
fn fault_report_and_ack() {
    let c = ctx();
    let report = FaultReport {
        robot: 2,
        sensor: 2,
        detected_tick: 40,
        report_id: 1,
    };
    assert_eq!(report.validate(&c), Ok(()));
    let mut m = report;
    m.robot = 4;
    rejected(&m, &c, "robot");
    let mut m = report;
    m.sensor = 3;
    rejected(&m, &c, "sensor");

    let ack = FaultAck {
        robot: 0,
        sensor: 1,
        report_id: 9,
    };
    assert_eq!(ack.validate(&c), Ok(()));
    let mut m = ack;
    m.robot = u32::MAX;
    rejected(&m, &c, "robot");
    let mut m = ack;
    m.sensor = 32;
    rejected(&m, &c, "sensor");
}

fn good_graph() -> DesiredGraph {
    let mut g = DesiredGraph::zeroed();
    g.epoch = 3;
    g.robot_count = 4;
    for (i, j) in [(0, 1), (1, 2), (2, 3)] {
        assert!(g.set_edge(i, j, true));
    }
    g.resources[..4].copy_from_slice(&[0b001, 0b011, 0b100, 0b111]);
    g.alive = 0b1011;
    g.decided_tick = 12;
    g.phase = Phase::Assembling.into();
    g.last_verdict = Verdict::Reconfigured.into();
    g
}

#[test]
fn desired_graph_good_and_helpers() {
    let g = good_graph();
    assert_eq!(g.validate(&ctx()), Ok(()));
    assert!(g.has_edge(1, 0) && g.has_edge(0, 1) && !g.has_edge(0, 2));
    assert!(!g.has_edge(0, 200), "out-of-range index is no edge");
    assert_eq!(g.phase(), Ok(Phase::Assembling));
    assert_eq!(g.last_verdict(), Ok(Verdict::Reconfigured));
    let mut h = g;
    assert!(!h.set_edge(2, 2, true), "self-loop refused");
    assert!(!h.set_edge(0, 128, true), "out of range refused");
    assert_eq!(h, g, "refused edits change nothing");
    assert!(h.set_edge(1, 2, false));
    assert!(!h.has_edge(1, 2) && !h.has_edge(2, 1));
}

#[test]
fn desired_graph_bad_fields_are_named() {
    let c = ctx();
    let mut g = good_graph();
    g.robot_count = 3;
    rejected(&g, &c, "robot_count");

    let mut g = good_graph();
    g.adjacency[2] |= 1 << 2;
    assert!(matches!(
        rejected(&g, &c, "adjacency[2]"),
        InvalidMessage::SelfLoop { robot: 2, .. }
    ));

    let mut g = good_graph();
    g.adjacency[0] |= 1 << 3; // row 3 lacks bit 0
    assert!(matches!(
        rejected(&g, &c, "adjacency"),
        InvalidMessage::Asymmetric { from: 0, to: 3, .. }
    ));

    // An edge to robot 5 (outside a team of 4), even if symmetric.
    let mut g = good_graph();
    g.adjacency[0] |= 1 << 5;
    g.adjacency[5] |= 1;
    assert!(matches!(
        rejected(&g, &c, "adjacency[0]"),
        InvalidMessage::MaskBeyondRange { count: 4, .. }
    ));

    let mut g = good_graph();
    g.adjacency[6] = 1 << 7;
    rejected(&g, &c, "adjacency[6]");

    let mut g = good_graph();
    g.resources[1] = 0b1000;
    rejected(&g, &c, "resources[1]");
    let mut g = good_graph();
    g.resources[7] = 1;
    rejected(&g, &c, "resources[7]");

    let mut g = good_graph();
    g.alive = 1 << 4;
    rejected(&g, &c, "alive");

    let mut g = good_graph();
    g.phase = 3;
    assert_eq!(
        rejected(&g, &c, "phase"),
        InvalidMessage::InvalidEnum {
            field: "phase".into(),
            kind: "Phase",
            value: 3
        }
    );
    let mut g = good_graph();
    g.last_verdict = 4;
    rejected(&g, &c, "last_verdict");
}

#[test]
fn adjacency_full_team_of_128() {
    // Bits up to 127 must be accepted for a full team (no overflow in the range check).
    let c = ValidationContext::new(128, 1, 1, 1).expect("valid");
    let mut g = DesiredGraph::zeroed();
    g.robot_count = 128;
    assert!(g.set_edge(0, 127, true) && g.set_edge(126, 127, true));
    g.alive = u128::MAX;
    assert_eq!(g.validate(&c), Ok(()));
    g.adjacency[127] |= 1 << 127;
    rejected(&g, &c, "adjacency[127]");
}

fn good_status() -> AgentStatus {
    let mut s = AgentStatus::zeroed();
    s.robot = 2;
    s.tick = 10;
    s.epoch = 1;
    s.healthy_sensors = 0b110;
    s.oho = 1;
    s.qp_fallback = 0;
    s.lambda_min = 0.3;
    s.neighbours_heard = 0b1011;
    s.set_estimate(&[0.1, 0.2, 0.3, 0.4]).expect("fits");
    s.unacked_reports = 1;
    s
}

#[test]
fn agent_status() {
    let c = ctx();
    assert_eq!(good_status().validate(&c), Ok(()));
    let no_estimate = AgentStatus {
        estimate_dim: 0,
        ..good_status()
    };
    assert_eq!(no_estimate.validate(&c), Ok(()), "no estimate yet is valid");

    let mut s = good_status();
    s.robot = 4;
    rejected(&s, &c, "robot");
    let mut s = good_status();
    s.healthy_sensors = 0b1000;
    rejected(&s, &c, "healthy_sensors");
    let mut s = good_status();
    s.oho = 2;
    assert_eq!(
        rejected(&s, &c, "oho"),
        InvalidMessage::InvalidFlag {
            field: "oho".into(),
            value: 2
        }
    );
    let mut s = good_status();
    s.qp_fallback = 255;
    rejected(&s, &c, "qp_fallback");
    let mut s = good_status();
    s.lambda_min = f64::NAN;
    rejected(&s, &c, "lambda_min");
    let mut s = good_status();
    s.neighbours_heard = 1 << 4;
    rejected(&s, &c, "neighbours_heard");
    let mut s = good_status();
    s.estimate_dim = 7;
    rejected(&s, &c, "estimate_dim");
    let mut s = good_status();
    s.estimate[1] = f64::INFINITY;
    rejected(&s, &c, "estimate[1]");
}

#[test]
fn enums_convert_both_ways_and_refuse_unknown_values() {
    for p in [Phase::Monitoring, Phase::Planning, Phase::Assembling] {
        assert_eq!(Phase::try_from(u32::from(p)), Ok(p));
    }
    for v in [
        Verdict::None,
        Verdict::Benign,
        Verdict::Reconfigured,
        Verdict::Catastrophic,
    ] {
        assert_eq!(Verdict::try_from(u32::from(v)), Ok(v));
    }
    assert_eq!(
        Phase::try_from(3),
        Err(InvalidEnumValue {
            kind: "Phase",
            value: 3
        })
    );
    assert_eq!(
        Verdict::try_from(u32::MAX),
        Err(InvalidEnumValue {
            kind: "Verdict",
            value: u32::MAX
        })
    );
}

#[test]
fn context_rejects_impossible_runs() {
    for (args, field) in [
        ((0, 1, 1, 1), "robot_count"),
        ((129, 1, 1, 1), "robot_count"),
        ((1, 0, 1, 1), "sensor_count"),
        ((1, 33, 1, 1), "sensor_count"),
        ((1, 1, 65, 1), "state_dim"),
        ((1, 1, 1, 65), "max_rows_per_robot"),
    ] {
        let err =
            ValidationContext::new(args.0, args.1, args.2, args.3).expect_err("must be refused");
        assert_eq!(err.field, field);
    }
    let full = ValidationContext::new(128, 32, 64, 64).expect("capacities are allowed");
    assert_eq!(
        (
            full.robot_count(),
            full.sensor_count(),
            full.state_dim(),
            full.max_rows_per_robot()
        ),
        (128, 32, 64, 64)
    );
}

#[test]
fn hostile_counts_never_panic_in_accessors() {
    let mut r = RobotReadings::zeroed();
    r.row_count = u32::MAX;
    assert_eq!(r.values().len(), MAX_ROWS_PER_ROBOT);
    let mut s = AgentStatus::zeroed();
    s.estimate_dim = 1000;
    assert_eq!(s.estimate().len(), MAX_STATE);
    assert!(s.validate(&ctx()).is_err());
    let too_long = vec![0.0; MAX_ROWS_PER_ROBOT + 1];
    assert!(matches!(
        r.set(1, &too_long),
        Err(InvalidMessage::TooLarge {
            value: 65,
            limit: 64,
            ..
        })
    ));
    assert_eq!(r.row_count, u32::MAX, "a refused set changes nothing");
}

#[test]
fn setters_zero_the_unused_tail() {
    let mut m = SharedMeasurement::zeroed();
    m.set_rows(0b111, &[1.0; 5]).expect("fits");
    m.set_rows(0b001, &[2.0]).expect("fits");
    assert_eq!(m.values(), &[2.0]);
    assert!(m.values[1..].iter().all(|&v| v == 0.0));
}

#[test]
fn type_names_carry_the_protocol_version() {
    use iceoryx2::prelude::ZeroCopySend;
    let expected_prefix = format!("resmon::v{PROTOCOL_VERSION}::");
    // SAFETY: type_name only returns the static name given in #[type_name].
    let names = unsafe {
        [
            <WorldTick as ZeroCopySend>::type_name(),
            <WorldTruth as ZeroCopySend>::type_name(),
            <VelocityCommand as ZeroCopySend>::type_name(),
            <SharedMeasurement as ZeroCopySend>::type_name(),
            <FaultReport as ZeroCopySend>::type_name(),
            <FaultAck as ZeroCopySend>::type_name(),
            <DesiredGraph as ZeroCopySend>::type_name(),
            <AgentStatus as ZeroCopySend>::type_name(),
            <RecorderProgress as ZeroCopySend>::type_name(),
            <BaseDecision as ZeroCopySend>::type_name(),
        ]
    };
    for (name, short) in names.iter().zip([
        "WorldTick",
        "WorldTruth",
        "VelocityCommand",
        "SharedMeasurement",
        "FaultReport",
        "FaultAck",
        "DesiredGraph",
        "AgentStatus",
        "RecorderProgress",
        "BaseDecision",
    ]) {
        assert_eq!(*name, format!("{expected_prefix}{short}"));
    }
}

#[test]
fn epoch_guard_accepts_only_strictly_newer_epochs() {
    let mut g = EpochGuard::new();
    assert_eq!(g.latest(), None);
    assert_eq!(g.accept(5), Ok(()), "any first epoch");
    assert_eq!(g.latest(), Some(5));
    assert_eq!(g.accept(5), Err(StaleEpoch::Repeated { received: 5 }));
    assert_eq!(
        g.accept(4),
        Err(StaleEpoch::Older {
            received: 4,
            latest: 5
        })
    );
    assert_eq!(g.latest(), Some(5), "a rejected epoch is not recorded");
    assert_eq!(g.check(9), Ok(()));
    assert_eq!(g.latest(), Some(5), "check does not record");
    assert_eq!(g.accept(9), Ok(()));
    assert_eq!(
        g.accept(6),
        Err(StaleEpoch::Older {
            received: 6,
            latest: 9
        })
    );
    assert!(
        StaleEpoch::Older {
            received: 6,
            latest: 9
        }
        .to_string()
        .contains("older")
    );
}

#[test]
fn run_prefixes_are_checked() {
    assert_eq!(validate_run_prefix(""), Err(PrefixError::Empty));
    assert!(matches!(
        validate_run_prefix("run/1"),
        Err(PrefixError::InvalidCharacter { found: '/', .. })
    ));
    assert!(matches!(
        validate_run_prefix("a.b"),
        Err(PrefixError::InvalidCharacter { found: '.', .. })
    ));
    let long = "x".repeat(MAX_RUN_PREFIX_LEN + 1);
    assert!(matches!(
        validate_run_prefix(&long),
        Err(PrefixError::TooLong { len: 49, .. })
    ));
    assert_eq!(validate_run_prefix(&"x".repeat(MAX_RUN_PREFIX_LEN)), Ok(()));
    assert_eq!(validate_run_prefix("Run_2-b"), Ok(()));
}

#[test]
fn service_names_are_distinct_and_under_the_run() {
    let names = ServiceNames::new("r1").expect("valid prefix");
    let mut all = Vec::new();
    for c in Channel::ALL {
        let ps = names.publish_subscribe(c).as_str().to_string();
        assert_eq!(ps, format!("resmon/r1/{}", c.path()));
        assert_eq!(names.event(c).as_str(), format!("{ps}/event"));
        all.push(ps);
        all.push(names.event(c).as_str().to_string());
    }
    all.sort();
    all.dedup();
    assert_eq!(all.len(), 2 * Channel::ALL.len());
    assert!(ServiceNames::new("bad prefix").is_err());
}

#[test]
fn config_isolates_runs_and_sizes_the_team() {
    let cfg = iceoryx2_config("runA", 10).expect("valid");
    assert_eq!(cfg.global.prefix.to_string(), "rsm.runA.");
    assert!(cfg.defaults.publish_subscribe.max_nodes >= 18);
    assert!(cfg.defaults.publish_subscribe.max_publishers >= 14);
    assert!(cfg.defaults.event.max_listeners >= 14);
    assert_ne!(
        iceoryx2_config("runB", 10).expect("valid").global.prefix,
        cfg.global.prefix
    );
    assert!(matches!(
        iceoryx2_config("runA", 0),
        Err(ConfigError::RobotCount(0))
    ));
    assert!(matches!(
        iceoryx2_config("runA", 129),
        Err(ConfigError::RobotCount(129))
    ));
    assert!(matches!(
        iceoryx2_config("", 3),
        Err(ConfigError::Prefix(PrefixError::Empty))
    ));
}

#[test]
fn the_bridge_config_defaults_are_the_bridged_profile_of_every_channel() {
    // A bridge (the zenoh link tunnel) creates mirrors with its config's defaults and opens the
    // local services asking for them; resmon ports ask for their profile's values. Equal
    // settings let both open whoever created the service.
    for n in [1, 9, 64, 128] {
        let bridge = iceoryx2_bridge_config("runA", n).expect("valid");
        assert_eq!(bridge.global, iceoryx2_config("runA", n).expect("valid").global, "same domain");
        let (ps, ev) = (&bridge.defaults.publish_subscribe, &bridge.defaults.event);
        let names = ServiceNames::new("runA").expect("names").with_qos(QosProfile::Bridged);
        for c in Channel::ALL {
            let q = names.pubsub_qos(c, n);
            assert_eq!(
                (q.max_publishers, q.max_subscribers, q.max_nodes, q.history_size, q.subscriber_max_buffer_size, q.subscriber_max_borrowed_samples, q.enable_safe_overflow),
                (ps.max_publishers, ps.max_subscribers, ps.max_nodes, ps.publisher_history_size, ps.subscriber_max_buffer_size, ps.subscriber_max_borrowed_samples, ps.enable_safe_overflow),
                "{c:?} n={n}"
            );
            for e in [names.event_qos(c, n), names.doorbell_qos(n)] {
                assert_eq!((e.max_notifiers, e.max_listeners, e.max_nodes, e.event_id_max_value), (ev.max_notifiers, ev.max_listeners, ev.max_nodes, ev.event_id_max_value), "{c:?} n={n}");
            }
            // The bridged profile covers every role of the local one.
            let local = pubsub_qos(c, n);
            assert!(q.max_publishers >= local.max_publishers && q.max_subscribers >= local.max_subscribers && q.max_nodes >= local.max_nodes, "{c:?} n={n}");
            // Except the history of fault reports: one bridged history depth serves every
            // channel, and deeper would hold old ticks too. Across hosts a restarted station gets
            // each agent's last report from the history, and older ones by the agent's retry.
            assert!(q.history_size >= local.history_size || (matches!(c, Channel::FaultReport | Channel::BaseDecision) && q.history_size >= 1), "{c:?} n={n}");
            assert!(q.subscriber_max_buffer_size >= local.subscriber_max_buffer_size, "{c:?} n={n}");
            let local_event = event_qos(c, n);
            assert!(names.event_qos(c, n).max_notifiers >= local_event.max_notifiers && names.event_qos(c, n).max_listeners >= local_event.max_listeners, "{c:?}");
        }
        // A tick of every robot's commands through one mirror connection, twice.
        assert!(bridged_backlog(n) >= 2 * n as usize);
        assert_eq!((ev.deadline, ev.notifier_created_event, ev.notifier_dropped_event, ev.notifier_dead_event), (None, None, None, None));
    }
    assert_eq!(ServiceNames::new("runA").expect("names").qos_profile(), QosProfile::Local);
    assert_eq!(ServiceNames::new("runA").expect("names").pubsub_qos(Channel::WorldTick, 9), pubsub_qos(Channel::WorldTick, 9));
}

#[test]
fn qos_fits_the_team() {
    let n = 10;
    for c in Channel::ALL {
        let q = pubsub_qos(c, n);
        assert!(q.max_nodes >= n as usize + 8, "{c:?}");
        assert!(q.enable_safe_overflow);
        assert!(q.subscriber_max_buffer_size >= 1 && q.subscriber_max_buffer_size > q.history_size);
        let e = event_qos(c, n);
        // A per-sender channel's one event service has a notifier for every robot's publisher.
        let notifiers = if c.per_sender() { n as usize + 4 } else { q.max_publishers };
        assert!(e.max_notifiers >= notifiers, "{c:?}");
        assert_eq!(e.max_listeners, q.max_subscribers, "{c:?}");
    }
    // One publisher per robot's measurement service (plus a restarted one); any robot may follow.
    let share = pubsub_qos(Channel::AgentMeasurement, n);
    assert!(share.max_publishers >= 2 && share.max_subscribers >= n as usize + 4);
    assert_eq!(Channel::ALL.iter().filter(|c| c.per_sender()).count(), 1);
    // Every agent may publish its status; only the world, the base station and tools read it.
    let status = pubsub_qos(Channel::AgentStatus, n);
    assert!(status.max_publishers >= n as usize + 4 && status.max_subscribers >= 6);
    for c in [
        Channel::AgentCommand,
        Channel::FaultReport,
    ] {
        let q = pubsub_qos(c, n);
        assert!(
            q.max_publishers >= n as usize + 4 && q.max_subscribers >= n as usize + 4,
            "{c:?}"
        );
    }
    assert_eq!(pubsub_qos(Channel::DesiredGraph, n).history_size, 1);
    assert!(pubsub_qos(Channel::WorldTick, n).max_subscribers >= n as usize + 4);
}

#[test]
fn world_tick_flags_beyond_the_known_bits_are_rejected() {
    let ctx = ValidationContext::new(2, 1, 3, 4).unwrap();
    let mut t = WorldTick::zeroed();
    t.robot_count = 2;
    for ok in [crate::WORLD_TICK_FINAL, crate::WORLD_TICK_GRAPH_SEEN, crate::WORLD_TICK_FINAL | crate::WORLD_TICK_GRAPH_SEEN] {
        t.flags = ok;
        assert!(t.validate(&ctx).is_ok(), "flags {ok}");
    }
    for bad in [4, 5, 1 << 31] {
        t.flags = bad;
        assert_eq!(t.validate(&ctx).unwrap_err().field(), "flags", "flags {bad}");
    }
}

#[test]
fn the_graph_of_the_previous_tick_covers_a_tick() {
    // Nothing received yet: no tick is covered.
    assert!(!graph_covers_tick(None, 0));
    // The start-up graph is in force at tick 0 only.
    assert!(graph_covers_tick(Some(u64::MAX), 0));
    assert!(!graph_covers_tick(Some(u64::MAX), 1));
    // The graph decided at tick t-1 is in force at tick t; a newer one covers it too.
    assert!(graph_covers_tick(Some(4), 5));
    assert!(graph_covers_tick(Some(5), 5));
    assert!(!graph_covers_tick(Some(3), 5));
    assert!(graph_covers_tick(Some(0), 0) && graph_covers_tick(Some(0), 1) && !graph_covers_tick(Some(0), 2));
}

#[test]
fn an_older_graph_never_takes_back_a_newer_one() {
    assert_eq!(newest_decided(None, u64::MAX), u64::MAX);
    assert_eq!(newest_decided(None, 7), 7);
    assert_eq!(newest_decided(Some(u64::MAX), 0), 0, "any decided graph is newer than the start-up one");
    assert_eq!(newest_decided(Some(7), u64::MAX), 7, "a start-up graph sent again by a restarted base station");
    assert_eq!(newest_decided(Some(7), 5), 7, "a late older graph");
    assert_eq!(newest_decided(Some(7), 7), 7);
    assert_eq!(newest_decided(Some(7), 9), 9);
}

#[test]
fn verdicts_have_one_spelling() {
    for v in Verdict::ALL {
        assert_eq!(Verdict::from_name(v.name()), Some(v));
        assert_eq!(serde_json::to_string(&v).unwrap(), format!("\"{}\"", v.name()));
        assert_eq!(serde_json::from_str::<Verdict>(&format!("\"{v}\"")).unwrap(), v);
    }
    assert_eq!(Verdict::Reconfigured.name(), "reconfigured");
    let e = serde_json::from_str::<Verdict>("\"Reconfigured\"").unwrap_err().to_string();
    assert!(e.contains("unknown verdict") && e.contains("benign"), "{e}");
}
