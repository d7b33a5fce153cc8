//! The paper's experiment end to end as real processes in lockstep mode: the decisions equal
//! what `resmon plan` returns for the same state, the run is reproducible, each robot fuses
//! exactly its current neighbours' measurements, and the estimates stay accurate while OHO.

mod common;

use resmon_tests::{binary, ResmonRun};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::Duration;
use team_model::graph::{distance, reference_point};
use team_model::Graph;

/// Upper bound on any mean absolute error per axis while a robot is OHO: ten times the
/// steady-state error of the scenario's noise levels (≈ 0.015 m).
const OHO_ERROR_BOUND: f64 = 0.15;

fn plan(scenario: &Path, k: usize) -> Value {
    let out = Command::new(binary("resmon"))
        .args(["plan", "--scenario", scenario.to_str().unwrap(), "--after-failures", &k.to_string()])
        .output()
        .expect("resmon plan runs");
    assert!(out.status.success(), "resmon plan failed: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("plan prints JSON")
}

#[test]
fn paper_experiment_in_lockstep() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let mut run_a = ResmonRun::start(&a, &[]);
    let mut run_b = ResmonRun::start(&b, &[]);
    for (run, name) in [(&mut run_a, "a"), (&mut run_b, "b")] {
        let (status, stdout, stderr) = run.wait(Duration::from_secs(900));
        assert!(status.success(), "run {name} failed:\n{stdout}\n{stderr}");
        assert!(stdout.contains("team OHO at the end: yes"), "{stdout}");
    }

    // Reproducible: the same scenario and seed give the same outputs (the wall-clock decision
    // times aside).
    let sa = common::read_json(&a.join("summary.json"));
    let sb = common::read_json(&b.join("summary.json"));
    assert_eq!(common::without_timings(sa.clone()), common::without_timings(sb));
    assert_eq!(std::fs::read(a.join("timeseries.csv")).unwrap(), std::fs::read(b.join("timeseries.csv")).unwrap());
    assert_eq!(sa["deadline_misses"], 0);
    assert_eq!(sa["invalid_messages"], 0);

    // Every decision equals the planner's on the same state.
    let faults = sa["faults"].as_array().unwrap();
    assert_eq!(faults.len(), 6);
    let expected_ticks = [150, 300, 450, 600, 750, 900];
    for (k, f) in faults.iter().enumerate() {
        assert_eq!(f["tick"], expected_ticks[k]);
        let p = plan(&a.join("scenario.toml"), k + 1);
        let verdict = match p["status"].as_str().unwrap() {
            "unchanged" => "benign",
            "reconfigured" => "reconfigured",
            _ => "catastrophic",
        };
        assert_eq!(f["verdict"], verdict, "fault {}", k + 1);
        assert_eq!(f["added"], p["added"], "fault {}", k + 1);
        assert_eq!(f["removed"], p["removed"], "fault {}", k + 1);
        assert_eq!(f["lost_oho"], p["lost_oho"], "fault {}", k + 1);
        if verdict == "reconfigured" {
            let at = f["assembled_tick"].as_u64().expect("reconfiguration assembled");
            assert!(at > f["tick"].as_u64().unwrap() && at < f["tick"].as_u64().unwrap() + 150, "fault {} assembled at {at}", k + 1);
        }
    }
    // The paper's narrative: only failures 1, 3, 5 need a reconfiguration; robot 8 loses OHO at 1.
    let verdicts: Vec<&str> = faults.iter().map(|f| f["verdict"].as_str().unwrap()).collect();
    assert_eq!(verdicts, ["reconfigured", "benign", "reconfigured", "benign", "reconfigured", "benign"]);
    assert_eq!(faults[0]["lost_oho"], serde_json::json!([8]));
    // The decisions the paper reports (Application section): (5,8) at ξ1, (1,3) and (3,9) at ξ3,
    // and ξ5 takes OHO from robot 8 only.
    assert_eq!(faults[0]["added"], serde_json::json!([[5, 8]]));
    assert_eq!(faults[2]["added"], serde_json::json!([[1, 3], [3, 9]]));
    assert_eq!(faults[4]["lost_oho"], serde_json::json!([8]));

    // Every robot OHO at the end, and accurate while OHO.
    let (header, rows) = common::read_timeseries(&a);
    assert_eq!(header, ["tick", "robot", "oho", "lambda_min", "err_x", "err_y", "err_z", "x", "y", "heading", "neighbours_heard"]);
    assert_eq!(rows.len(), 9 * 1050);
    let last: Vec<&Vec<String>> = rows.iter().filter(|r| r[0] == "1049").collect();
    assert_eq!(last.len(), 9);
    assert!(last.iter().all(|r| r[2] == "1"));
    for r in rows.iter().filter(|r| r[2] == "1") {
        for e in &r[4..7] {
            let e: f64 = e.parse().unwrap();
            assert!(e < OHO_ERROR_BOUND, "robot {} at tick {}: error {e}", r[1], r[0]);
        }
        assert!(r[3].parse::<f64>().unwrap() > 0.0, "OHO ⇒ λ_min(O_i) > 0");
    }
    // Every filter starts from its own draw of the prior N(x₀, σ₀² I) and converges: the error
    // at tick 0 is well above its level before the first fault.
    let mean_abs_error = |ticks: std::ops::Range<u64>| {
        let errs: Vec<f64> = rows.iter().filter(|r| ticks.contains(&r[0].parse::<u64>().unwrap())).flat_map(|r| r[4..7].iter().map(|e| e.parse::<f64>().unwrap().abs())).collect();
        errs.iter().sum::<f64>() / errs.len() as f64
    };
    let (first, settled) = (mean_abs_error(0..1), mean_abs_error(100..150));
    assert!(first > 2.0 * settled, "tick 0 error {first} vs ticks 100..150 {settled}: the filter did not start from a prior");
    for r in sa["robots"].as_array().unwrap() {
        assert!(r["mean_error_before_first_fault"].as_f64().unwrap() < 0.05, "{r}");
        assert!(r["mean_error_after_last_assembly"].as_f64().unwrap() < 0.05, "{r}");
    }

    // A robot fuses exactly the measurements of its neighbours in the graph in force that are
    // within Δ: rebuild each epoch's graph from the decisions and each tick's poses.
    let s = common::paper();
    let mut graphs: BTreeMap<u64, Graph> = BTreeMap::from([(1, s.initial_graph.clone())]);
    let mut g = s.initial_graph.clone();
    for f in faults {
        for e in f["added"].as_array().unwrap() {
            g.add_edge(e[0].as_u64().unwrap() as usize - 1, e[1].as_u64().unwrap() as usize - 1);
        }
        graphs.insert(f["epoch"].as_u64().unwrap(), g.clone());
    }
    let world = common::read_jsonl(&a.join("data/world.jsonl"));
    let poses = |tick: usize, i: usize| -> [f64; 3] {
        let p = &world[tick]["poses"][i];
        [p[0].as_f64().unwrap(), p[1].as_f64().unwrap(), p[2].as_f64().unwrap()]
    };
    for i in 0..9 {
        for rec in common::read_jsonl(&a.join(format!("data/agent-{}.jsonl", i + 1))) {
            let tick = rec["tick"].as_u64().unwrap() as usize;
            let graph = &graphs[&rec["epoch"].as_u64().unwrap()];
            let me = reference_point(poses(tick, i));
            let expected: Vec<u64> = graph.neighbours(i).filter(|&j| distance(me, reference_point(poses(tick, j))) <= 0.8).map(|j| j as u64 + 1).collect();
            let heard: Vec<u64> = rec["neighbours_heard"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
            assert_eq!(heard, expected, "robot {} at tick {tick}", i + 1);
        }
    }
    assert!(resmon_tests::run_files(&run_a.prefix).is_empty() && resmon_tests::run_files(&run_b.prefix).is_empty());
}
