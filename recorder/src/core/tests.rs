use super::*;
use crate::Payload;

const STATS_WAIT: Duration = Duration::from_secs(5);

fn core(t0: Instant) -> RecorderCore {
    let ctx = ValidationContext::new(2, 3, 6, 8).expect("valid context");
    RecorderCore::new(RecorderConfig { robots: 2, ctx, stats_wait: STATS_WAIT }, t0)
}

fn tick(c: &mut RecorderCore, tick: u64, flags: u32) {
    let mut t = Box::new(WorldTick::zeroed());
    t.tick = tick;
    t.flags = flags;
    c.handle_world_tick(&t);
}

fn outputs(c: &mut RecorderCore) -> Vec<Output> {
    std::iter::from_fn(|| c.poll_output()).collect()
}

fn captures(c: &mut RecorderCore) -> Vec<Captured> {
    std::iter::from_fn(|| c.poll_capture()).collect()
}

fn ending(c: &RecorderCore) -> Ending {
    c.ending(&[], |_| 0, 0, (0.0, 0), None).expect("serialisable")
}

const MS: Duration = Duration::from_millis(1);

#[test]
fn the_hello_goes_out_at_once_and_again_until_the_first_tick() {
    let t0 = Instant::now();
    let mut c = core(t0);
    assert_eq!(outputs(&mut c), [Output::Progress { tick: RecorderProgress::HELLO, wake: true }]);
    assert_eq!((c.waiting_for(), c.poll_timeout()), (Waiting::Ticks, Some(t0 + STARTUP_REPEAT)));
    // No tick within the wait: the world may have come up after the hello.
    assert!(!c.wait_over());
    c.handle_wait_end(t0 + STARTUP_REPEAT);
    assert_eq!(outputs(&mut c), [Output::Progress { tick: RecorderProgress::HELLO, wake: false }]);
    assert_eq!(c.poll_timeout(), Some(t0 + 2 * STARTUP_REPEAT));
    // Once a tick came, a quiet wait repeats nothing and lasts longer.
    tick(&mut c, 0, 0);
    c.handle_wait_end(t0 + 60 * MS);
    c.handle_wait_end(t0 + 60 * MS + IDLE_WAIT);
    assert_eq!(outputs(&mut c), [Output::Progress { tick: 0, wake: false }]);
    assert_eq!(c.poll_timeout(), Some(t0 + 60 * MS + 2 * IDLE_WAIT));
}

#[test]
fn progress_wakes_the_world_only_after_falling_behind() {
    let t0 = Instant::now();
    let mut c = core(t0);
    outputs(&mut c);
    tick(&mut c, 0, 0);
    assert!(c.wait_over(), "a tick ends the wait");
    c.handle_wait_end(t0 + MS);
    tick(&mut c, 1, 0);
    tick(&mut c, 2, 0);
    c.handle_wait_end(t0 + 2 * MS);
    assert_eq!(outputs(&mut c), [Output::Progress { tick: 0, wake: false }, Output::Progress { tick: 2, wake: true }]);
}

#[test]
fn reports_and_acks_are_stamped_with_the_newest_tick_received() {
    let mut c = core(Instant::now());
    tick(&mut c, 7, 0);
    tick(&mut c, 5, 0); // late, older
    c.handle_fault_report(&FaultReport { robot: 1, sensor: 2, detected_tick: 3, report_id: 1 });
    c.handle_fault_ack(&FaultAck { robot: 1, sensor: 2, report_id: 1 });
    let cmd = VelocityCommand { robot: 0, tick: 6, ..VelocityCommand::zeroed() };
    c.handle_command(&cmd);
    let got: Vec<(Channel, u64)> = captures(&mut c).iter().map(|k| (k.payload.channel(), k.tick)).collect();
    assert_eq!(got, [(Channel::WorldTick, 7), (Channel::WorldTick, 5), (Channel::FaultReport, 7), (Channel::FaultAck, 7), (Channel::AgentCommand, 6)]);
}

#[test]
fn gaps_in_the_world_stream_are_losses_and_agent_gaps_are_reported_apart() {
    let mut c = core(Instant::now());
    for t in [0, 1, 4] {
        tick(&mut c, t, 0);
    }
    let mut hello = Box::new(AgentStatus::zeroed());
    hello.robot = 1;
    hello.tick = BEFORE_TICK_0;
    c.handle_status(&hello);
    for t in [3, 4, 7] {
        hello.tick = t;
        c.handle_status(&hello);
    }
    let e = ending(&c);
    assert_eq!(e.recorder["world_stream_gaps"], r#"{"world/tick":2}"#);
    assert_eq!(e.recorder["agent_stream_gaps"], r#"{"agent/status/2":2}"#, "a hello is no tick; the stream may start late");
    assert_eq!(e.stats.dropped, 2, "only the world's gaps are losses");
}

#[test]
fn refused_captures_are_counted_as_dropped() {
    let mut c = core(Instant::now());
    tick(&mut c, 0, 0);
    assert!(matches!(c.poll_capture(), Some(Captured { payload: Payload::WorldTick(_), tick: 0 })));
    c.handle_refused(Refused::QueueFull);
    c.handle_refused(Refused::QueueFull);
    c.handle_refused(Refused::WriterGone);
    let e = c.ending(&[], |_| 0, 4, (0.0, 0), None).unwrap();
    assert_eq!((e.recorder["queue_full"].as_str(), e.recorder["write_failures"].as_str()), ("2", "4"));
    assert_eq!(e.stats.dropped, 2 + 1 + 4);
}

#[test]
fn the_final_tick_ends_the_run_after_the_stats_files_or_the_wait() {
    let t0 = Instant::now();
    let mut c = core(t0);
    assert!(c.stats_missing().is_empty(), "no stats are looked for while recording");
    tick(&mut c, 0, WORLD_TICK_FINAL);
    assert!(c.wait_over());
    c.handle_wait_end(t0 + MS);
    assert_eq!((c.waiting_for(), c.poll_timeout()), (Waiting::Stats, Some(t0 + MS + STATS_WAIT)));
    assert_eq!(c.stats_missing(), ["world", "base_station", "agent-1", "agent-2"]);
    let stats = |p: &str| serde_json::to_string_pretty(&ProcessStats { process: p.into(), received: 3, ..Default::default() }).unwrap();
    assert!(!c.handle_stats_file("world", "{\"process\": \"wor"), "a file being written is not taken");
    assert!(c.handle_stats_file("world", &stats("world")));
    assert!(!c.handle_stats_file("world", &stats("world")), "once");
    assert!(!c.handle_stats_file("agent-3", &stats("agent-3")), "not of this run");
    assert!(c.handle_stats_file("base_station", &stats("base_station")));
    assert!(c.handle_stats_file("agent-1", &stats("agent-1")));
    assert!(!c.wait_over());
    // The wait ends without agent-2's.
    c.handle_wait_end(t0 + MS + STATS_WAIT);
    assert_eq!((c.waiting_for(), c.poll_timeout()), (Waiting::Finished, None));
    let e = ending(&c);
    assert_eq!(e.process_stats.keys().collect::<Vec<_>>(), ["agent-1", "base_station", "recorder", "world"]);
    assert_eq!(e.process_stats["world"], serde_json::to_string(&ProcessStats { process: "world".into(), received: 3, ..Default::default() }).unwrap(), "compact");
    assert_eq!(e.recorder["ended_by"], "final tick");
}

#[test]
fn every_stats_file_in_ends_the_wait_early() {
    let t0 = Instant::now();
    let mut c = core(t0);
    tick(&mut c, 0, WORLD_TICK_FINAL);
    c.handle_wait_end(t0);
    for name in c.stats_missing() {
        c.handle_stats_file(&name, &serde_json::to_string(&ProcessStats { process: name.clone(), ..Default::default() }).unwrap());
    }
    assert!(c.wait_over());
    c.handle_wait_end(t0 + MS);
    assert_eq!(c.waiting_for(), Waiting::Finished);
}

#[test]
fn a_signal_takes_the_stats_already_there_and_ends_by_signal() {
    let t0 = Instant::now();
    let mut c = core(t0);
    tick(&mut c, 0, 0);
    c.handle_wait_end(t0 + MS);
    outputs(&mut c);
    c.handle_signal(t0 + 2 * MS);
    assert!(outputs(&mut c).is_empty(), "no progress after a signal");
    assert_eq!((c.waiting_for(), c.poll_timeout()), (Waiting::Stats, Some(t0 + 2 * MS)), "no stats wait");
    c.handle_wait_end(t0 + 2 * MS);
    assert_eq!(c.waiting_for(), Waiting::Finished);
    assert_eq!(ending(&c).recorder["ended_by"], "signal");
}

#[test]
fn the_closing_metadata_counts_every_topic_and_the_recorders_stats() {
    let c = core(Instant::now());
    let ticks = InboxStats { received: 5, delivered: 4, invalid: 1, receive_errors: 2, ..Default::default() };
    let acks = InboxStats { received: 1, delivered: 1, ..Default::default() };
    let written = |ch: Channel| if ch == Channel::WorldTick { 4 } else { 1 };
    let e = c.ending(&[(Channel::WorldTick, ticks), (Channel::FaultAck, acks)], written, 0, (12.5, 2048), None).unwrap();
    let topics: serde_json::Value = serde_json::from_str(&e.recorder["topics"]).unwrap();
    assert_eq!(topics, serde_json::json!({
        topic(Channel::WorldTick): { "received": 5, "invalid": 1, "written": 4 },
        topic(Channel::FaultAck): { "received": 1, "invalid": 0, "written": 1 },
    }));
    let own = ProcessStats { process: RECORDER_PROCESS.into(), received: 6, invalid: 1, dropped: 2, cpu_ms: 12.5, max_rss_kib: 2048, ..Default::default() };
    assert_eq!(e.stats, own);
    assert_eq!(e.process_stats[RECORDER_PROCESS], serde_json::to_string(&own).unwrap());
    let keys: Vec<&str> = e.recorder.keys().map(String::as_str).collect();
    assert_eq!(keys, ["agent_stream_gaps", "ended_by", "queue_full", "topics", "world_stream_gaps", "write_failures"]);
}

#[test]
fn the_stats_wait_and_the_queue_capacity_are_checked_with_clear_errors() {
    assert_eq!(stats_wait(5.0), Ok(Duration::from_secs(5)));
    assert_eq!(stats_wait(0.0), Ok(Duration::ZERO));
    for bad in [-1.0, f64::NAN, f64::INFINITY, 1e30] {
        assert!(stats_wait(bad).unwrap_err().contains("--stats-wait-s"), "{bad}");
    }
    assert_eq!(queue_capacity(1), Ok(1));
    assert!(queue_capacity(0).unwrap_err().contains("--queue-capacity"));
}
