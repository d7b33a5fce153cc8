//! Shared by the integration tests: scenarios and run outputs.

#![allow(dead_code)]

use serde_json::Value;
use std::path::Path;
use team_model::Scenario;

pub const PAPER_TOML: &str = team_model::embedded::PAPER.toml;

pub fn paper() -> Scenario {
    Scenario::from_toml_str(PAPER_TOML, "paper").expect("paper scenario")
}

/// The paper scenario cut to `ticks` ticks and the failures before them, written to `dir`.
pub fn shortened_paper(dir: &Path, ticks: u64) -> std::path::PathBuf {
    let mut f = paper().file;
    f.team.ticks = ticks;
    f.failures.retain(|x| x.tick < ticks);
    let s = Scenario::from_file(f, "shortened").expect("valid shortened scenario");
    let path = dir.join("scenario.toml");
    std::fs::write(&path, s.to_toml()).expect("write scenario");
    path
}

pub fn read_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{} is not JSON: {e}", path.display()))
}

/// The JSON lines of a record file.
pub fn read_jsonl(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| serde_json::from_str(l).expect("record is JSON"))
        .collect()
}

/// `timeseries.csv` as rows of fields.
pub fn read_timeseries(dir: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(dir.join("timeseries.csv")).expect("timeseries.csv");
    let mut lines = text.lines();
    let header = lines.next().expect("header").split(',').map(String::from).collect();
    (header, lines.map(|l| l.split(',').map(String::from).collect()).collect())
}

/// The summary without its fields that depend on the machine's load (`decision_ms`,
/// `recorder_dropped`), for comparing runs.
pub fn without_timings(mut v: Value) -> Value {
    if let Some(o) = v.as_object_mut() {
        o.remove("recorder_dropped");
    }
    if let Some(faults) = v["faults"].as_array_mut() {
        for f in faults {
            if let Some(o) = f.as_object_mut() {
                o.remove("decision_ms");
            }
        }
    }
    v
}
