//! JSON instances: parsing, planning through them, and the error for each kind of bad input.

use planner::instance::{outcome_json, Instance};
use planner::{plan, PlanRequest, Policy};
use serde_json::{json, Value};
use team_model::Scenario;

fn paper() -> Scenario {
    team_model::embedded::paper()
}

fn rows(m: &nalgebra::DMatrix<f64>) -> Value {
    json!((0..m.nrows()).map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect::<Vec<_>>()).collect::<Vec<_>>())
}

/// The paper scenario after failure 1 as a JSON instance.
fn paper_instance() -> Value {
    let s = paper();
    let gamma = s.resources_after_failures(1);
    let n = s.robot_count();
    let r = s.team.sensor_count();
    json!({
        "a": rows(s.team.a()),
        "sensors": (0..r).map(|k| rows(s.team.sensor_matrix(k))).collect::<Vec<_>>(),
        "horizon": s.team.horizon(),
        "resources": gamma.iter().map(|g| (0..r).map(|k| (g >> k) & 1).collect::<Vec<_>>()).collect::<Vec<_>>(),
        "adjacency": (0..n).map(|i| (0..n).map(|j| s.initial_graph.has_edge(i, j) as u8).collect::<Vec<_>>()).collect::<Vec<_>>(),
        "faulty_robot": 7,
    })
}

fn error_of(v: &Value) -> String {
    Instance::from_json_str(&v.to_string()).expect_err("must be rejected").to_string()
}

#[test]
fn json_instance_plans_like_the_scenario() {
    let s = paper();
    let inst = Instance::from_json_str(&paper_instance().to_string()).expect("valid instance");
    assert_eq!(inst.faulty_robot, Some(6));
    assert_eq!(inst.adjacency, s.initial_graph);
    let from_json = plan(&inst.request(), &Policy::Exact).expect("plan");
    let gamma = s.resources_after_failures(1);
    let direct = plan(&PlanRequest::new(&s.team, &gamma, &s.initial_graph), &Policy::Exact).expect("plan");
    assert_eq!(from_json.graph, direct.graph);
    let j = from_json.objective.expect("finite");
    assert!((j - direct.objective.expect("finite")).abs() <= 1e-9 * j);
    let out = outcome_json(&from_json, &Policy::Exact);
    assert_eq!(out["status"], "reconfigured");
    assert_eq!(out["lost_oho"], json!([8]));
    assert_eq!(out["regularised"], false);
    assert_eq!(out["oho"].as_array().map(|a| a.len()), Some(9));
    for e in out["added"].as_array().expect("list") {
        let (i, j) = (e[0].as_u64().expect("id"), e[1].as_u64().expect("id"));
        assert!(i < j && i >= 1 && j <= 9);
    }
}

#[test]
fn malformed_instances_name_the_field() {
    let base = paper_instance();
    let mut cases: Vec<(Value, &str)> = Vec::new();
    let edit = |f: &dyn Fn(&mut Value)| {
        let mut v = base.clone();
        f(&mut v);
        v
    };
    cases.push((edit(&|v| v["a"][0].as_array_mut().unwrap().push(json!(1.0))), "`a[2]`: has 15 entries, expected 16 like a[1] (ragged rows)"));
    cases.push((edit(&|v| {
        v["a"].as_array_mut().unwrap().pop();
    }), "`a`: must be square, got 14×15"));
    cases.push((edit(&|v| v["sensors"][1][2].as_array_mut().unwrap().truncate(3)), "`sensors[2][3]`: has 3 entries, expected 15"));
    cases.push((edit(&|v| v["resources"][3][1] = json!(2)), "`resources[4][2]`: must be 0 or 1, got 2"));
    cases.push((edit(&|v| v["resources"][0].as_array_mut().unwrap().push(json!(0))), "`resources[1]`: has 6 entries, expected 5 (one per sensor)"));
    cases.push((edit(&|v| v["adjacency"][0][4] = json!(1)), "`adjacency[1][5]`: is 1 but adjacency[5][1] is 0 (must be symmetric)"));
    cases.push((edit(&|v| v["adjacency"][2][2] = json!(1)), "`adjacency[3][3]`: must be 0 (no self-loops)"));
    cases.push((edit(&|v| {
        v["adjacency"].as_array_mut().unwrap().pop();
    }), "`adjacency`: has 8 rows, expected 9 (one per robot in resources)"));
    cases.push((edit(&|v| v["horizon"] = json!(-1.0)), "`horizon`: must be positive"));
    cases.push((edit(&|v| v["a"][2][2] = json!("x")), "`a[3][3]`: must be a number"));
    cases.push((edit(&|v| {
        v.as_object_mut().unwrap().remove("adjacency");
    }), "`adjacency`: is missing"));
    cases.push((edit(&|v| v["faulty_robot"] = json!(10)), "`faulty_robot`: must be a robot id in 1..=9, got 10"));
    cases.push((edit(&|v| v["positions"] = json!([[0.0, 0.0]])), "`positions`: has 1 entries, expected 9"));
    cases.push((edit(&|v| v["colour"] = json!(1)), "`colour`: unknown field"));
    for (v, want) in cases {
        let got = error_of(&v);
        assert!(got.contains(want), "expected `{want}` in `{got}`");
    }
    // NaN is not JSON: the parser's message, with the pseudo-field (json).
    let nan = base.to_string().replacen("1.0", "NaN", 1);
    assert!(Instance::from_json_str(&nan).unwrap_err().to_string().contains("(json)"));
    assert!(Instance::from_json_str("[1, 2]").unwrap_err().to_string().contains("must be a JSON object"));
}

#[test]
fn dead_robots_in_an_instance_are_planned_as_node_loss() {
    let mut v = paper_instance();
    v["dead_robots"] = json!([9]);
    let inst = Instance::from_json_str(&v.to_string()).expect("valid");
    let o = plan(&inst.request(), &Policy::Exact).expect("plan");
    assert_eq!(o.graph.degree(8), 0);
    assert!(!o.oho[8]);
    assert!(o.removed.iter().all(|&(i, j)| i == 8 || j == 8) && !o.removed.is_empty());
    assert!((0..8).all(|i| o.oho[i]));
}
