//! `resmon model` end to end: the JSON object for the embedded paper scenario, checked against
//! independent computations, and clear errors for broken scenarios.

use serde_json::Value;
use std::process::Command;
use team_model::gramian::observability_gramian_by_quadrature;
use team_model::Scenario;

fn resmon(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_resmon")).args(args).output().expect("resmon runs")
}

fn paper() -> Scenario {
    Scenario::from_toml_str(team_model::embedded::PAPER.toml, "paper").unwrap()
}

#[test]
fn model_json_for_the_paper_scenario() {
    let out = resmon(&["model", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["state_dim"], 15);
    let s = paper();

    // Sensor traces against Gramians computed by quadrature (an independent method), 1e-9 relative.
    let sensors = v["sensors"].as_array().unwrap();
    assert_eq!(sensors.len(), 5);
    for (k, js) in sensors.iter().enumerate() {
        assert_eq!(js["id"], k + 1);
        let quad = observability_gramian_by_quadrature(s.team.a(), s.team.sensor_matrix(k), 1.0, 64);
        let t = js["trace"].as_f64().unwrap();
        assert!((t - quad.trace()).abs() <= 1e-9 * quad.trace(), "sensor {}: {t} vs {}", k + 1, quad.trace());
        assert!(js["lambda_min"].as_f64().unwrap() <= js["lambda_max"].as_f64().unwrap());
    }

    // Observable sets: sorted by size then lexicographically, closed under supersets, and each
    // one checked by the direct rank test.
    let sets: Vec<Vec<usize>> = serde_json::from_value(v["observable_sensor_sets"].clone()).unwrap();
    assert!(!sets.is_empty());
    for w in sets.windows(2) {
        assert!((w[0].len(), &w[0]) < (w[1].len(), &w[1]), "{w:?}");
    }
    let masks: Vec<u32> = sets.iter().map(|s| s.iter().fold(0, |m, k| m | 1 << (k - 1))).collect();
    for &m in &masks {
        assert!(s.team.is_set_observable_direct(m));
        for k in 0..5 {
            assert!(masks.contains(&(m | 1 << k)), "superset of {m:05b} missing");
        }
    }
    assert_eq!(masks.len(), (1..32u32).filter(|&m| s.team.is_set_observable_direct(m)).count());

    // Robots: the scenario's sensors and graph, OHO ⇔ finite trace ⇔ λ_min > 0; J is the mean.
    let robots = v["robots"].as_array().unwrap();
    assert_eq!(robots.len(), 9);
    let sensors_of_robot_1: Vec<usize> = team_model::sensors::set_members(s.initial_resources[0]).map(|k| k + 1).collect();
    let neighbours_of_robot_1: Vec<usize> = (1..9).filter(|&j| s.initial_graph.has_edge(0, j)).map(|j| j + 1).collect();
    assert_eq!(robots[0]["sensors"], serde_json::json!(sensors_of_robot_1));
    assert_eq!(robots[0]["neighbours"], serde_json::json!(neighbours_of_robot_1));
    let mut sum = 0.0;
    for r in robots {
        assert_eq!(r["oho"], true);
        let ti = r["trace_inverse"].as_f64().unwrap();
        let lmin = r["lambda_min"].as_f64().unwrap();
        assert!(lmin > 0.0 && ti >= 1.0 / lmin, "trace(O⁻¹) ≥ 1/λ_min");
        sum += ti;
    }
    assert_eq!(v["collectively_observable"], true);
    assert_eq!(v["team_oho"], true);
    let j = v["objective"].as_f64().unwrap();
    assert!((j - sum / 9.0).abs() <= 1e-12 * j);
}

#[test]
fn model_table_is_readable() {
    let out = resmon(&["model"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("state dimension: 15"));
    assert!(text.contains("team OHO: yes"));
}

#[test]
fn broken_scenario_names_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("broken.toml");
    let text = team_model::embedded::PAPER.toml.replace("tick = 300\nrobot = 9", "tick = 300\nrobot = 19");
    std::fs::write(&path, text).unwrap();
    let out = resmon(&["model", path.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("failure[2].robot") && err.contains("unknown robot 19"), "{err}");

    let out = resmon(&["model", "/nonexistent/scenario.toml"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot read"));
}
