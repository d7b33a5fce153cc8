//! The team's 3D scene for Foxglove, checked with clients independent of resmon (installed by
//! scripts/setup-test-clients.sh): the recording read back with Python's `mcap` and its protobuf
//! decoder (tests/clients/check_scene.py), and the live server with Foxglove's own client library
//! on Node (tests/clients/live_client.mjs). A viewer that connects and then stalls does not hold
//! the run: the lockstep run with two viewers connected is bit-identical to the one without.

mod common;

use resmon_tests::{binary, ResmonRun};
use serde_json::Value;
use std::collections::BTreeMap;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("the tests crate is in the workspace").to_path_buf()
}

fn clients() -> PathBuf {
    repo().join("tests/clients")
}

fn python() -> PathBuf {
    let p = repo().join("target/test-clients/venv/bin/python");
    assert!(p.exists(), "{} is missing: run scripts/setup-test-clients.sh (scripts/test.sh does)", p.display());
    p
}

fn node_client_installed() {
    let m = clients().join("node_modules/@foxglove/ws-protocol");
    assert!(m.exists(), "{} is missing: run scripts/setup-test-clients.sh (scripts/test.sh does)", m.display());
}

/// A child process killed when dropped (a failing test leaves no client behind).
struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).expect("a free port").port()
}

fn run_paper(out: &Path, extra: &[&str]) {
    let mut args = vec!["--mode", "lockstep"];
    args.extend_from_slice(extra);
    let mut run = ResmonRun::start(out, &args);
    let (status, stdout, stderr) = run.wait(Duration::from_secs(900));
    assert!(status.success(), "run failed:\n{stdout}\n{stderr}");
}

/// The CSV's rows by (tick, robot).
fn timeseries(dir: &Path) -> BTreeMap<(u64, usize), BTreeMap<String, String>> {
    let text = std::fs::read_to_string(dir.join("timeseries.csv")).expect("timeseries.csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    lines
        .map(|l| {
            let row: BTreeMap<String, String> = header.iter().map(|h| h.to_string()).zip(l.split(',').map(str::to_string)).collect();
            ((row["tick"].parse().unwrap(), row["robot"].parse().unwrap()), row)
        })
        .collect()
}

#[test]
fn the_recording_holds_the_scene_and_a_live_viewer_sees_it_while_a_stalled_one_holds_nothing_back() {
    let py = python();
    node_client_installed();
    let dir = tempfile::tempdir().unwrap();
    let (plain, live) = (dir.path().join("plain"), dir.path().join("live"));

    // The recording, read by an independent reader.
    run_paper(&plain, &[]);
    let o = Command::new(&py).arg(clients().join("check_scene.py")).arg(&plain).output().expect("python runs");
    assert!(o.status.success(), "check_scene.py failed:\n{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    let report: Value = serde_json::from_slice(&o.stdout).expect("check_scene.py prints JSON");
    let s = common::paper();
    assert_eq!(report["ticks_checked"], s.file.team.ticks, "{report}");
    let summary = common::read_json(&plain.join("summary.json"));
    assert_eq!(report["final_edges_shown"], summary["final_edges"]);

    // The layout beside the recording is `resmon layout`'s, and the committed one the paper team's.
    let layout = |args: &[&str]| {
        let o = Command::new(binary("resmon")).arg("layout").args(args).output().expect("resmon layout runs");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8(o.stdout).unwrap()
    };
    assert_eq!(std::fs::read_to_string(plain.join("resmon-layout.json")).unwrap(), layout(&[]));
    assert_eq!(std::fs::read_to_string(repo().join("deploy/foxglove/resmon-layout.json")).unwrap(), layout(&["--robot", "8"]), "regenerate deploy/foxglove/resmon-layout.json with `resmon layout --robot 8`");

    // Live: one viewer decodes the scene, another subscribes to everything and stops reading.
    let port = free_port();
    let url = format!("ws://127.0.0.1:{port}");
    let (collected, stalled) = (dir.path().join("collected.json"), dir.path().join("stalled.json"));
    let topics = "/scene/team,/scene/robots,/tf,/scene/metrics";
    let client = |out: &Path, mode: &str, topics: &str| {
        Killed(
            Command::new("node")
                .arg(clients().join("live_client.mjs"))
                .args([url.as_str(), out.to_str().unwrap(), mode, topics, "30"])
                .current_dir(clients())
                .stdout(Stdio::null())
                .spawn()
                .expect("node runs (Node.js is on the machine)"),
        )
    };
    let _stalled_client = client(&stalled, "stall", "/scene/team,/scene/robots,/tf,/scene/metrics,/scene/events,/scene/drones");
    let mut viewer = client(&collected, "collect", topics);
    let addr = format!("127.0.0.1:{port}");
    // With the loop at a real-time priority where this machine allows it (root: CI), as a lab
    // would run it beside a viewer; the lockstep run is the same either way.
    let rt = supervisor::scheduling::check_rt_priority(5).is_ok();
    let mut args = vec!["--foxglove", addr.as_str()];
    if rt {
        args.extend(["--rt-priority", "5"]);
    }
    run_paper(&live, &args);
    let status = viewer.0.wait().expect("the viewer ends");
    assert!(status.success(), "the live viewer failed");

    // The stalled viewer was subscribed during the run, and the run is the one without viewers.
    let st = common::read_json(&stalled);
    assert!(st["subscribed"].as_array().is_some_and(|t| t.len() == 6), "the stalled viewer never subscribed: {st}");
    assert_eq!(std::fs::read(live.join("timeseries.csv")).unwrap(), std::fs::read(plain.join("timeseries.csv")).unwrap(), "viewers (or the real-time priority) changed the lockstep run");
    if rt {
        let log = |name: &str| std::fs::read_to_string(live.join(format!("logs/{name}.log"))).unwrap();
        for p in ["world", "agent-1", "agent-9", "base_station"] {
            assert!(log(p).contains("(SCHED_FIFO 5)"), "{p} did not run at the real-time priority:\n{}", log(p));
        }
        assert!(!log("recorder").contains("SCHED_FIFO"), "the recorder and its live server stay at normal priority");
    }
    let live_summary = common::read_json(&live.join("summary.json"));
    assert_eq!(live_summary["recorder_dropped"], 0, "the recorder dropped messages with viewers connected");
    assert_eq!(live_summary["deadline_misses"], 0);

    // What the viewer decoded is the run's: schema names, robot poses and λ_min by tick.
    let got = common::read_json(&collected);
    let advertised: BTreeMap<String, String> = got["advertised"].as_array().unwrap().iter().map(|c| (c["topic"].as_str().unwrap().to_string(), c["schemaName"].as_str().unwrap().to_string())).collect();
    assert_eq!(advertised["/scene/team"], "foxglove.SceneUpdate");
    assert_eq!(advertised["/tf"], "foxglove.FrameTransforms");
    assert_eq!(advertised["/scene/robots"], "foxglove.PosesInFrame");
    let rows = timeseries(&live);
    let dt = s.file.team.time_step;
    let tick_of = |m: &Value| (m["log_time_ns"].as_f64().unwrap() / 1e9 / dt).round() as u64;
    let n = s.robot_count();
    for topic in ["/scene/robots", "/scene/metrics", "/tf"] {
        assert!(got["messages"][topic].as_array().is_some_and(|m| !m.is_empty()), "the viewer got no {topic}");
    }
    for m in got["messages"]["/scene/robots"].as_array().unwrap() {
        let tick = tick_of(m);
        let poses = m["message"]["poses"].as_array().unwrap();
        assert_eq!(poses.len(), n, "tick {tick}");
        for (i, p) in poses.iter().enumerate() {
            let row = &rows[&(tick, i + 1)];
            for (axis, col) in [("x", "x"), ("y", "y")] {
                let (a, b) = (p["position"][axis].as_f64().unwrap(), row[col].parse::<f64>().unwrap());
                assert!((a - b).abs() <= 5e-7, "tick {tick} robot {}: {axis} {a} live, {b} in the CSV", i + 1);
            }
        }
    }
    for m in got["messages"]["/scene/metrics"].as_array().unwrap() {
        let tick = m["message"]["tick"].as_u64().unwrap();
        assert_eq!(tick, tick_of(m));
        for r in m["message"]["robots"].as_array().unwrap() {
            let row = &rows[&(tick, r["robot"].as_u64().unwrap() as usize)];
            let (a, b) = (r["lambda_min"].as_f64().unwrap(), row["lambda_min"].parse::<f64>().unwrap());
            assert!((a - b).abs() <= 1e-6 * b.abs(), "tick {tick}: λ_min {a} live, {b} in the CSV");
        }
    }
    let team = got["messages"]["/scene/team"].as_array().unwrap();
    // Up to the 30 asked for: a channel goes out at about 30 messages a second of wall-clock
    // time, and a lockstep run can be over in about a second.
    assert!((1..=30).contains(&team.len()), "{} /scene/team messages", team.len());
    let robots_drawn = team[0]["message"]["entities"].as_array().unwrap().iter().filter(|e| e["id"].as_str().unwrap().starts_with("robot/")).count();
    assert_eq!(robots_drawn, n);
}

#[test]
fn a_busy_port_or_a_bad_address_is_refused_before_anything_starts() {
    let dir = tempfile::tempdir().unwrap();
    let busy = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = busy.local_addr().unwrap().to_string();
    let out = dir.path().join("run");
    let o = Command::new(binary("resmon")).args(["run", "--quiet", "--out", out.to_str().unwrap(), "--foxglove", &addr]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains(&format!("--foxglove {addr}: cannot listen there")), "{err}");
    assert!(!out.exists(), "the run started: {} exists", out.display());

    let o = Command::new(binary("resmon")).args(["run", "--quiet", "--foxglove", "localhost"]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("invalid value 'localhost' for '--foxglove"), "{err}");

    for bad in ["0", "100"] {
        let o = Command::new(binary("resmon")).args(["run", "--quiet", "--rt-priority", bad]).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(&format!("invalid value '{bad}' for '--rt-priority")) && err.contains("1..=99"), "{err}");
    }
}
