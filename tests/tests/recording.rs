//! The recorder and `resmon replay`: the paper run in lockstep leaves a `run.mcap` with one
//! channel per topic and a JSON Schema each, holding every message the processes sent (counted
//! against the processes' own record files), and replaying it alone reproduces the run's
//! `summary.json` (the base station's decisions with their `decision_ms` included) and
//! `timeseries.csv` byte for byte. An
//! interrupted run still leaves a finished recording; files that are no recording are refused
//! with a clear error.

mod common;

use reports::replay::{self, mcap, read_recording, recorder, ReplayError};
use resmon_tests::{binary, pids_with_arg, run_files, signal, wait_for_ticks, world_ticks_so_far, ResmonRun};
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

const TOPICS: [&str; 9] = ["/world/tick", "/world/truth", "/agent/command", "/agent/measurement", "/agent/status", "/base/fault_report", "/base/fault_ack", "/base/desired_graph", "/base/decision"];

/// Every message of a recording's resmon topics as (topic, log time, JSON), read with the MCAP
/// crate alone (the scene's channels are checked by tests/foxglove.rs).
fn messages(bytes: &[u8]) -> Vec<(String, u64, Value)> {
    mcap::MessageStream::new(bytes)
        .expect("an MCAP file")
        .filter_map(|m| {
            let m = m.expect("a readable message");
            TOPICS.contains(&m.channel.topic.as_str()).then(|| (m.channel.topic.clone(), m.log_time, serde_json::from_slice(&m.data).expect("JSON message")))
        })
        .collect()
}

fn replay_cli(recording: &Path, out: &Path) -> String {
    let o = Command::new(binary("resmon")).arg("replay").arg(recording).arg("--out").arg(out).env("OPENBLAS_NUM_THREADS", "1").output().expect("resmon replay runs");
    assert!(o.status.success(), "resmon replay failed:\n{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into()
}

#[test]
fn the_paper_run_is_recorded_and_its_recording_replays_to_the_same_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("run"), dir.path().join("replayed"));
    let mut run = ResmonRun::start(&a, &["--mode", "lockstep"]);
    let (status, stdout, stderr) = run.wait(Duration::from_secs(900));
    assert!(status.success(), "run failed:\n{stdout}\n{stderr}");
    let s = common::paper();
    let (n, ticks) = (s.robot_count() as u64, s.file.team.ticks);

    // One channel per topic, each with its JSON Schema.
    let bytes = std::fs::read(a.join("run.mcap")).expect("the run wrote run.mcap");
    let summary = mcap::Summary::read(&bytes).unwrap().expect("the recording is finished: it has a summary section");
    let (resmon, scene): (Vec<_>, Vec<_>) = summary.channels.values().partition(|c| recorder::schema::channel_of_topic(&c.topic).is_some());
    let by_topic: BTreeMap<String, u16> = resmon.iter().map(|c| (c.topic.clone(), c.id)).collect();
    assert_eq!(by_topic.keys().map(String::as_str).collect::<BTreeSet<_>>(), TOPICS.into_iter().collect());
    assert!(scene.iter().all(|c| c.topic == "/tf" || c.topic.starts_with("/scene/")), "the other channels are the scene's");
    for c in resmon {
        assert_eq!(c.message_encoding, "json", "{}", c.topic);
        let schema = c.schema.as_ref().unwrap_or_else(|| panic!("{} has no schema", c.topic));
        assert_eq!(schema.encoding, "jsonschema", "{}", c.topic);
        let parsed: Value = serde_json::from_slice(&schema.data).expect("the schema is JSON");
        assert_eq!(parsed["type"], "object", "{}", c.topic);
        assert!(parsed["properties"].as_object().is_some_and(|p| !p.is_empty()), "{}", c.topic);
    }

    // Every message, counted against the processes' own records.
    let world_records = common::read_jsonl(&a.join("data/world.jsonl"));
    let agent_records: Vec<Vec<Value>> = (1..=n).map(|i| common::read_jsonl(&a.join(format!("data/agent-{i}.jsonl")))).collect();
    let base_records = common::read_jsonl(&a.join("data/base.jsonl"));
    let run_summary = common::read_json(&a.join("summary.json"));
    assert_eq!(run_summary["deadline_misses"], 0);
    let recorder_stats = common::read_json(&a.join("data/recorder.stats.json"));
    assert_eq!(recorder_stats["process"], "recorder");
    assert_eq!(recorder_stats["invalid"], 0);
    assert_eq!(recorder_stats["dropped"], 0, "the recorder fell behind: {recorder_stats}");
    // Off the loop's critical path, it blocks at once: it never spins or yields.
    let waits = &recorder_stats["loop_waits"];
    assert!(waits["blocks"].as_u64().is_some_and(|b| b > 0) && waits["yields"] == 0, "{recorder_stats}");
    assert_eq!(world_records.len() as u64, ticks);

    let all = messages(&bytes);
    let on = |topic: &'static str| all.iter().filter(move |(t, _, _)| t == topic).map(|(_, time, v)| (*time, v));
    let stats = summary.stats.as_ref().expect("statistics");
    for topic in TOPICS {
        assert_eq!(stats.channel_message_counts.get(&by_topic[topic]).copied().unwrap_or(0), on(topic).count() as u64, "{topic}");
    }
    let world_ticks: Vec<&Value> = on("/world/tick").map(|(_, v)| v).collect();
    assert_eq!(world_ticks.len() as u64, ticks + 1, "every tick and the final one");
    assert!(world_ticks.iter().take(ticks as usize).enumerate().all(|(t, v)| v["tick"] == t as u64 && v["final"] == false));
    assert_eq!(world_ticks[ticks as usize]["final"], true);
    // Simulated time: log time = tick × dt.
    let dt = s.file.team.time_step;
    for (time, v) in on("/world/truth") {
        assert_eq!(time, (v["tick"].as_u64().unwrap() as f64 * dt * 1e9).round() as u64);
    }
    // The truth and poses are the world's, tick by tick.
    let truths: Vec<&Value> = on("/world/truth").map(|(_, v)| v).collect();
    assert_eq!(truths.len(), world_records.len());
    for (rec, (truth, tick)) in world_records.iter().zip(truths.iter().zip(&world_ticks)) {
        assert_eq!(truth["state"], rec["state"]);
        let poses: Vec<Value> = tick["poses"].as_array().unwrap().iter().map(|p| serde_json::json!([p["x"], p["y"], p["heading"]])).collect();
        assert_eq!(Value::Array(poses), rec["poses"]);
    }
    let statuses: Vec<&Value> = on("/agent/status").map(|(_, v)| v).filter(|v| !v["tick"].is_null()).collect();
    assert_eq!(statuses.len() as u64, n * ticks, "one status per robot per tick (hellos aside)");
    assert_eq!(statuses.len(), agent_records.iter().map(Vec::len).sum::<usize>());
    for records in &agent_records {
        for rec in records {
            let st = statuses.iter().find(|v| v["robot"] == rec["robot"] && v["tick"] == rec["tick"]).unwrap_or_else(|| panic!("no status for {rec}"));
            assert_eq!((&st["estimate"], &st["lambda_min"], &st["neighbours_heard"], &st["oho"]), (&rec["estimate"], &rec["lambda_min"], &rec["neighbours_heard"], &rec["oho"]));
        }
    }
    assert!(on("/agent/status").filter(|(_, v)| v["tick"].is_null()).count() as u64 >= n, "every agent's hello");
    assert_eq!(on("/agent/measurement").count() as u64, n * ticks);
    assert_eq!(on("/agent/command").count() as u64, n * ticks);
    assert_eq!(on("/base/desired_graph").count() as u64, ticks + 1, "the initial graph and one decision per tick");
    // Each fault reported (retries allowed) and every report acknowledged.
    let faults: BTreeSet<(u64, u64)> = base_records.iter().filter(|r| r["kind"] == "fault").map(|r| (r["robot"].as_u64().unwrap(), r["sensor"].as_u64().unwrap())).collect();
    let reported: BTreeSet<(u64, u64)> = on("/base/fault_report").map(|(_, v)| (v["robot"].as_u64().unwrap(), v["sensor"].as_u64().unwrap())).collect();
    assert_eq!(reported, faults);
    assert_eq!(faults.len(), s.file.failures.len());
    assert_eq!(on("/base/fault_ack").count(), on("/base/fault_report").count());
    // Every base-station record, as the station wrote it, numbered by its line.
    let decisions: Vec<&Value> = on("/base/decision").map(|(_, v)| v).collect();
    assert_eq!(decisions.iter().map(|d| &d["record"]).collect::<Vec<_>>(), base_records.iter().collect::<Vec<_>>());
    assert!(decisions.iter().enumerate().all(|(i, d)| d["seq"] == i as u64));

    // The recording alone gives the same outputs.
    let rec = read_recording(&a.join("run.mcap")).unwrap();
    assert_eq!(rec.scenario_toml, std::fs::read_to_string(a.join("scenario.toml")).unwrap());
    assert!(rec.incomplete.is_none());
    assert_eq!(rec.recorder_facts.get("ended_by").map(String::as_str), Some("final tick"));
    let line = replay_cli(&a.join("run.mcap"), &b);
    assert!(line.contains("resmon replay:") && line.contains(&format!("{ticks} ticks")), "{line}");
    assert!(!line.contains("warning"), "{line}");
    // Byte for byte, the wall-clock decision_ms included.
    assert_eq!(std::fs::read_to_string(b.join("summary.json")).unwrap(), std::fs::read_to_string(a.join("summary.json")).unwrap(), "summary.json differs");
    assert!(run_summary["faults"].as_array().unwrap().iter().all(|f| f["decision_ms"].as_f64().is_some_and(|ms| ms > 0.0)), "{run_summary}");
    assert_eq!(std::fs::read(b.join("timeseries.csv")).unwrap(), std::fs::read(a.join("timeseries.csv")).unwrap(), "timeseries.csv differs");
    // ... and the same figures, pixel for pixel.
    let figures = |dir: &Path| -> Vec<(String, Vec<u8>)> {
        let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir.join("figures")).unwrap().flatten().map(|e| (e.file_name().to_string_lossy().into_owned(), std::fs::read(e.path()).unwrap())).collect();
        v.sort();
        v
    };
    let (run_figures, replayed_figures) = (figures(&a), figures(&b));
    assert!(run_figures.len() >= 3, "the run wrote its figures");
    assert_eq!(run_figures.iter().map(|f| &f.0).collect::<Vec<_>>(), replayed_figures.iter().map(|f| &f.0).collect::<Vec<_>>());
    for ((name, x), (_, y)) in run_figures.iter().zip(&replayed_figures) {
        assert!(x == y, "figure {name} differs between the run and its replay");
    }
    assert!(run_files(&run.prefix).is_empty());
}

/// A lockstep paper run into `out` (with `extra` arguments), once its world has recorded
/// `ticks` ticks.
fn lockstep_run_past_tick(out: &Path, ticks: usize, extra: &[&str]) -> ResmonRun {
    let run = ResmonRun::start(out, &[&["--mode", "lockstep"], extra].concat());
    assert!(wait_for_ticks(out, ticks, Duration::from_secs(120)), "the run never started ticking");
    run
}

#[test]
fn an_interrupted_run_still_leaves_a_finished_recording() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let mut run = lockstep_run_past_tick(&out, 60, &[]);
    signal(run.pid(), libc::SIGINT);
    let (status, stdout, _) = run.wait(Duration::from_secs(60));
    assert!(!status.success(), "{stdout}");
    let bytes = std::fs::read(out.join("run.mcap")).unwrap();
    assert!(mcap::Summary::read(&bytes).unwrap().is_some(), "the recorder wrote the summary section on SIGTERM");
    let rec = read_recording(&out.join("run.mcap")).unwrap();
    assert!(rec.incomplete.is_none(), "{:?}", rec.incomplete);
    assert_eq!(rec.recorder_facts.get("ended_by").map(String::as_str), Some("signal"));
    assert!(rec.truths.len() >= 60 && rec.world_ticks.iter().all(|t| !t.is_final), "recorded up to the interruption");
    assert!(rec.stats.iter().any(|st| st.process == "recorder"));
    assert!(run_files(&run.prefix).is_empty());
}

/// The embedded launch file, written into `dir` with the world's lockstep deadline set.
fn launch_with_world_deadline(dir: &Path, deadline_ms: u64) -> std::path::PathBuf {
    let text = supervisor::launch::with_appended_args(runner::DEFAULT_LAUNCH_TOML, |name| name == "world", &["--deadline-ms".into(), deadline_ms.to_string()]).unwrap();
    let path = dir.join("launch.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// The pid of the run's recorder process.
fn recorder_pid(run: &ResmonRun) -> u32 {
    let prefix = format!("--prefix {}", run.prefix);
    let pids: Vec<i32> = pids_with_arg(&prefix).into_iter().filter(|pid| std::fs::read_to_string(format!("/proc/{pid}/comm")).is_ok_and(|c| c.trim() == "recorder")).collect();
    assert_eq!(pids.len(), 1, "one recorder in the run: {pids:?}");
    pids[0] as u32
}

#[test]
fn a_paused_recorder_holds_the_lockstep_world_back_and_loses_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    // The world's lockstep deadline (after which it would go on without the recorder) at 5 s,
    // so the pause can outlast the agents' 1 s idle wait: a held world must not make them
    // repeat statuses.
    let launch = launch_with_world_deadline(dir.path(), 5000);
    let mut run = lockstep_run_past_tick(&out, 100, &["--launch", launch.to_str().unwrap()]);
    let recorder = recorder_pid(&run);
    signal(recorder, libc::SIGSTOP);
    // The world stops within RECORDER_LAG_TICKS ticks of the recorder.
    std::thread::sleep(Duration::from_millis(300));
    let held = world_ticks_so_far(&out);
    std::thread::sleep(Duration::from_millis(2000));
    let still = world_ticks_so_far(&out);
    signal(recorder, libc::SIGCONT);
    let (status, stdout, stderr) = run.wait(Duration::from_secs(900));
    assert!(status.success(), "run failed:\n{stdout}\n{stderr}");
    assert_eq!(still, held, "the world went on while the recorder was stopped");
    let s = common::paper();
    let (n, ticks) = (s.robot_count() as u64, s.file.team.ticks);
    assert!((held as u64) < ticks, "the pause came before the end of the run");
    assert_eq!(common::read_json(&out.join("summary.json"))["deadline_misses"], 0);
    let recorder_stats = common::read_json(&out.join("data/recorder.stats.json"));
    assert_eq!(recorder_stats["dropped"], 0, "{recorder_stats}");
    let all = messages(&std::fs::read(out.join("run.mcap")).unwrap());
    let count = |topic: &str| all.iter().filter(|(t, _, v)| t == topic && !v["tick"].is_null()).count() as u64;
    assert_eq!((count("/world/truth"), count("/agent/status"), count("/agent/measurement")), (ticks, n * ticks, n * ticks));
    assert!(run_files(&run.prefix).is_empty());
}

#[test]
fn a_killed_recorder_costs_the_lockstep_world_one_deadline_and_the_run_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let mut run = lockstep_run_past_tick(&out, 100, &[]);
    signal(recorder_pid(&run), libc::SIGKILL);
    let (_, stdout, stderr) = run.wait(Duration::from_secs(900));
    let ticks = common::paper().file.team.ticks;
    assert_eq!(world_ticks_so_far(&out) as u64, ticks, "the world ran to the end:\n{stdout}\n{stderr}");
    let world = common::read_json(&out.join("data/world.stats.json"));
    assert_eq!(world["deadline_misses"], 1, "{world}");
    let log = std::fs::read_to_string(out.join("logs/world.log")).unwrap();
    assert!(log.contains("no longer waiting for it"), "{log}");
    assert!(run_files(&run.prefix).is_empty());
}

fn small_recording(scenario: Option<&str>, ticks: u64) -> Vec<u8> {
    use recorder::json::{WorldTickJson, WorldTruthJson};
    let mut w = recorder::RecordingWriter::create(std::io::Cursor::new(Vec::new()), 1.0 / 30.0).unwrap();
    if let Some(text) = scenario {
        w.attach_scenario(text).unwrap();
    }
    for t in 0..ticks {
        let truth = WorldTruthJson { tick: t, time_s: t as f64 / 30.0, state: vec![t as f64; 15] };
        w.write(&recorder::Captured::new(recorder::Payload::WorldTruth(truth), 0)).unwrap();
        let tick = WorldTickJson { tick: t, time_s: t as f64 / 30.0, is_final: false, drone_count: 5, alive: vec![], poses: vec![], readings: vec![] };
        w.write(&recorder::Captured::new(recorder::Payload::WorldTick(tick), 0)).unwrap();
        if t % 50 == 49 {
            w.flush().unwrap(); // several chunks, as in a long run
        }
    }
    w.finish().unwrap().into_inner()
}

#[test]
fn replay_refuses_what_is_not_a_recording_with_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, bytes: &[u8]| {
        let p = dir.path().join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    };
    let text = write("notes.mcap", b"tick,robot\n1,2\n");
    let e = read_recording(&text).unwrap_err();
    assert!(matches!(e, ReplayError::NotMcap { .. }) && e.to_string().contains("notes.mcap") && e.to_string().contains("not an MCAP file"), "{e}");
    assert!(matches!(read_recording(&write("empty.mcap", b"")).unwrap_err(), ReplayError::NotMcap { .. }));
    let e = read_recording(&dir.path().join("missing.mcap")).unwrap_err();
    assert!(matches!(e, ReplayError::Read { .. }) && e.to_string().contains("missing.mcap"), "{e}");

    let no_scenario = write("no-scenario.mcap", &small_recording(None, 3));
    let e = read_recording(&no_scenario).unwrap_err();
    assert!(matches!(e, ReplayError::NoScenario { .. }) && e.to_string().contains("scenario.toml"), "{e}");
    let bad_scenario = write("bad-scenario.mcap", &small_recording(Some("[team]\nticks = \"many\"\n"), 3));
    let e = read_recording(&bad_scenario).unwrap_err();
    assert!(matches!(e, ReplayError::Scenario { .. }), "{e}");
    // The CLI says so and fails, without a panic.
    let o = Command::new(binary("resmon")).arg("replay").arg(&no_scenario).output().unwrap();
    assert!(!o.status.success());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.starts_with("error: ") && stderr.contains("no scenario") && !stderr.contains("panicked"), "{stderr}");

    // A message that does not fit its topic's type is named.
    let mut w = mcap::Writer::new(std::io::Cursor::new(Vec::new())).unwrap();
    w.attach(&mcap::Attachment { log_time: 0, create_time: 0, name: "scenario.toml".into(), media_type: "application/toml".into(), data: common::PAPER_TOML.as_bytes().into() }).unwrap();
    let ch = w.add_channel(0, "/world/truth", "json", &BTreeMap::new()).unwrap();
    w.write_to_known_channel(&mcap::records::MessageHeader { channel_id: ch, sequence: 0, log_time: 0, publish_time: 0 }, br#"{"tick":"zero"}"#).unwrap();
    w.finish().unwrap();
    let bad_message = write("bad-message.mcap", &w.into_inner().into_inner());
    let e = read_recording(&bad_message).unwrap_err();
    assert!(matches!(e, ReplayError::BadMessage { .. }) && e.to_string().contains("/world/truth"), "{e}");
}

#[test]
fn a_recording_cut_short_replays_up_to_where_it_ends() {
    let whole = small_recording(Some(common::PAPER_TOML), 300);
    let full = {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("run.mcap");
        std::fs::write(&p, &whole).unwrap();
        read_recording(&p).unwrap()
    };
    assert!(full.incomplete.is_none());
    assert_eq!(full.truths.len(), 300);
    let dir = tempfile::tempdir().unwrap();
    let cut = dir.path().join("run.mcap");
    // Two thirds into the data section: the summary section after it repeats every schema.
    let footer = &whole[whole.len() - 28..];
    let summary_start = u64::from_le_bytes(footer[..8].try_into().unwrap()) as usize;
    std::fs::write(&cut, &whole[..summary_start * 2 / 3]).unwrap();
    let rec = read_recording(&cut).unwrap();
    assert!(rec.incomplete.as_deref().is_some_and(|w| w.contains("did not finish")), "{:?}", rec.incomplete);
    assert!(!rec.truths.is_empty() && rec.truths.len() < 300, "{} of 300 ticks", rec.truths.len());
    assert!(rec.truths.iter().enumerate().all(|(t, m)| m.tick == t as u64), "the ticks before the cut, in order");
    // And the command writes outputs from it, saying it is incomplete.
    let out = dir.path().join("out");
    let line = replay::run(&replay::ReplayArgs { recording: cut, out: Some(out.clone()) }).unwrap();
    assert!(line.starts_with("warning: the recording"), "{line}");
    let summary = common::read_json(&out.join("summary.json"));
    // A world record needs the tick's truth and poses; the cut may fall between the two.
    let complete_ticks = rec.truths.iter().filter(|t| rec.world_ticks.iter().any(|w| w.tick == t.tick)).count();
    assert!(complete_ticks + 1 >= rec.truths.len());
    assert_eq!(summary["ticks"], complete_ticks);
    assert_eq!(std::fs::read_to_string(out.join("scenario.toml")).unwrap(), common::PAPER_TOML);
}
