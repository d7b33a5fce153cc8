//! The JSON planning instance of `resmon plan` and the JSON form of a decision (1-based ids).
//!
//! Instance: `{"a": n×n A_e, "sensors": [r_1, …] (each a list of rows of length n), "horizon": T,
//! "resources": N×r of 0/1, "adjacency": N×N of 0/1 (symmetric, zero diagonal)}` plus optional
//! `"positions": [[x, y], …]`, `"faulty_robot": i`, `"dead_robots": [i, …]` (node loss) and
//! `"distance_weight": λ`. Every problem is reported with the field it concerns.

use super::{PlanOutcome, PlanRequest, Policy};
use nalgebra::DMatrix;
use serde_json::{json, Map, Value};
use team_model::sensors::MAX_SENSOR_TYPES;
use team_model::team::TeamError;
use team_model::{Graph, RobotSet, SensorSet, TeamModel, MAX_PLANNER_ROBOTS};
use thiserror::Error;

const KNOWN_FIELDS: [&str; 9] = ["a", "sensors", "horizon", "resources", "adjacency", "positions", "faulty_robot", "dead_robots", "distance_weight"];

#[derive(Debug, Clone, Error, PartialEq)]
#[error("instance field `{field}`: {message}")]
pub struct InstanceError {
    pub field: String,
    pub message: String,
}

fn fail<T>(field: impl Into<String>, message: impl Into<String>) -> Result<T, InstanceError> {
    Err(InstanceError { field: field.into(), message: message.into() })
}

/// A parsed and validated planning instance (0-based inside).
#[derive(Debug, Clone)]
pub struct Instance {
    pub model: TeamModel,
    pub resources: Vec<SensorSet>,
    pub adjacency: Graph,
    pub positions: Option<Vec<[f64; 2]>>,
    pub faulty_robot: Option<usize>,
    pub dead_robots: Vec<usize>,
    pub distance_weight: f64,
}

impl Instance {
    pub fn from_json_str(text: &str) -> Result<Self, InstanceError> {
        let root: Value = serde_json::from_str(text).map_err(|e| InstanceError { field: "(json)".into(), message: format!("not valid JSON: {e}") })?;
        let Some(obj) = root.as_object() else {
            return fail("(json)", "the instance must be a JSON object");
        };
        if let Some(k) = obj.keys().find(|k| !KNOWN_FIELDS.contains(&k.as_str())) {
            return fail(k.as_str(), format!("unknown field; expected one of {}", KNOWN_FIELDS.join(", ")));
        }
        let a = matrix(required(obj, "a")?, "a", None)?;
        let n = a.len();
        if a[0].len() != n {
            return fail("a", format!("must be square, got {}×{}", n, a[0].len()));
        }
        let sensors_v = required(obj, "sensors")?;
        let Some(sensor_list) = sensors_v.as_array() else {
            return fail("sensors", "must be a list of sensor matrices");
        };
        if sensor_list.is_empty() || sensor_list.len() > MAX_SENSOR_TYPES {
            return fail("sensors", format!("must hold 1..={MAX_SENSOR_TYPES} sensor matrices, got {}", sensor_list.len()));
        }
        let mut sensors = Vec::with_capacity(sensor_list.len());
        for (k, s) in sensor_list.iter().enumerate() {
            let rows = matrix(s, &format!("sensors[{}]", k + 1), Some(n))?;
            sensors.push(to_dmatrix(&rows));
        }
        let r = sensors.len();
        let horizon = number(required(obj, "horizon")?, "horizon")?;
        if horizon <= 0.0 {
            return fail("horizon", format!("must be positive, got {horizon}"));
        }
        let resources_rows = binary_matrix(required(obj, "resources")?, "resources", r, "one per sensor")?;
        let robots = resources_rows.len();
        if robots > MAX_PLANNER_ROBOTS {
            return fail("resources", format!("at most {MAX_PLANNER_ROBOTS} robots, got {robots}"));
        }
        let resources: Vec<SensorSet> = resources_rows.iter().map(|row| row.iter().enumerate().fold(0, |s, (k, &b)| if b { s | (1 << k) } else { s })).collect();
        let adj_rows = binary_matrix(required(obj, "adjacency")?, "adjacency", robots, "one per robot")?;
        if adj_rows.len() != robots {
            return fail("adjacency", format!("has {} rows, expected {robots} (one per robot in resources)", adj_rows.len()));
        }
        let mut adjacency = Graph::empty(robots).map_err(|e| InstanceError { field: "adjacency".into(), message: e.to_string() })?;
        for (i, row) in adj_rows.iter().enumerate() {
            if row[i] {
                return fail(format!("adjacency[{}][{}]", i + 1, i + 1), "must be 0 (no self-loops)");
            }
            for j in i + 1..robots {
                if row[j] != adj_rows[j][i] {
                    return fail(
                        format!("adjacency[{}][{}]", i + 1, j + 1),
                        format!("is {} but adjacency[{}][{}] is {} (must be symmetric)", row[j] as u8, j + 1, i + 1, adj_rows[j][i] as u8),
                    );
                }
                if row[j] {
                    adjacency.add_edge(i, j);
                }
            }
        }
        let positions = match obj.get("positions") {
            None | Some(Value::Null) => None,
            Some(v) => {
                let rows = matrix(v, "positions", Some(2))?;
                if rows.len() != robots {
                    return fail("positions", format!("has {} entries, expected {robots} (one per robot)", rows.len()));
                }
                Some(rows.iter().map(|p| [p[0], p[1]]).collect())
            }
        };
        let faulty_robot = match obj.get("faulty_robot") {
            None | Some(Value::Null) => None,
            Some(v) => Some(robot_id(v, "faulty_robot", robots)?),
        };
        let dead_robots = match obj.get("dead_robots") {
            None | Some(Value::Null) => Vec::new(),
            Some(Value::Array(ids)) => ids.iter().enumerate().map(|(k, v)| robot_id(v, &format!("dead_robots[{}]", k + 1), robots)).collect::<Result<_, _>>()?,
            Some(_) => return fail("dead_robots", "must be a list of robot ids"),
        };
        let distance_weight = match obj.get("distance_weight") {
            None | Some(Value::Null) => 0.0,
            Some(v) => {
                let w = number(v, "distance_weight")?;
                if w < 0.0 {
                    return fail("distance_weight", format!("must not be negative, got {w}"));
                }
                if w > 0.0 && positions.is_none() {
                    return fail("distance_weight", "a positive weight needs `positions`");
                }
                w
            }
        };
        let model = TeamModel::new(to_dmatrix(&a), sensors, horizon).map_err(|e| {
            let field = match e {
                TeamError::NotSquare(..) => "a".to_string(),
                TeamError::BadHorizon(_) | TeamError::GramianOverflow { .. } => "horizon".to_string(),
                TeamError::SensorColumns { sensor, .. } | TeamError::EmptySensor(sensor) | TeamError::NonFinite(sensor) => format!("sensors[{sensor}]"),
                TeamError::SensorCount(_) => "sensors".to_string(),
            };
            InstanceError { field, message: e.to_string() }
        })?;
        Ok(Self { model, resources, adjacency, positions, faulty_robot, dead_robots, distance_weight })
    }

    /// The alive robots, `None` when no robot is dead.
    pub fn alive(&self) -> Option<RobotSet> {
        if self.dead_robots.is_empty() {
            None
        } else {
            let mut alive = RobotSet::all(self.resources.len());
            self.dead_robots.iter().for_each(|&d| alive.remove(d));
            Some(alive)
        }
    }

    /// The planning request of this instance.
    pub fn request(&self) -> PlanRequest<'_> {
        PlanRequest {
            model: &self.model,
            resources: &self.resources,
            previous: &self.adjacency,
            alive: self.alive(),
            faulty_robot: self.faulty_robot,
            positions: self.positions.as_deref(),
            distance_weight: self.distance_weight,
            node_limit: None,
        }
    }
}

fn required<'v>(obj: &'v Map<String, Value>, field: &str) -> Result<&'v Value, InstanceError> {
    match obj.get(field) {
        Some(Value::Null) | None => fail(field, "is missing"),
        Some(v) => Ok(v),
    }
}

fn number(v: &Value, field: &str) -> Result<f64, InstanceError> {
    match v.as_f64() {
        Some(x) if x.is_finite() => Ok(x),
        Some(x) => fail(field, format!("must be finite, got {x}")),
        None => fail(field, format!("must be a number, got {v}")),
    }
}

fn robot_id(v: &Value, field: &str, robots: usize) -> Result<usize, InstanceError> {
    match v.as_u64() {
        Some(i) if i >= 1 && (i as usize) <= robots => Ok(i as usize - 1),
        _ => fail(field, format!("must be a robot id in 1..={robots}, got {v}")),
    }
}

/// A non-empty list of equally long rows of finite numbers (`ncols` when given).
fn matrix(v: &Value, field: &str, ncols: Option<usize>) -> Result<Vec<Vec<f64>>, InstanceError> {
    let Some(rows) = v.as_array() else {
        return fail(field, "must be a list of rows");
    };
    if rows.is_empty() {
        return fail(field, "must have at least one row");
    }
    let mut out = Vec::with_capacity(rows.len());
    for (i, row) in rows.iter().enumerate() {
        let f = format!("{field}[{}]", i + 1);
        let Some(entries) = row.as_array() else {
            return fail(f, "must be a list of numbers");
        };
        let width = ncols.unwrap_or_else(|| rows[0].as_array().map_or(0, |r| r.len()));
        if width == 0 {
            return fail(f, "must not be empty");
        }
        if entries.len() != width {
            let why = if ncols.is_some() { String::new() } else { format!(" like {field}[1] (ragged rows)") };
            return fail(f, format!("has {} entries, expected {width}{why}", entries.len()));
        }
        out.push(entries.iter().enumerate().map(|(j, x)| number(x, &format!("{field}[{}][{}]", i + 1, j + 1))).collect::<Result<Vec<_>, _>>()?);
    }
    Ok(out)
}

/// A matrix of 0/1 with `ncols` columns.
fn binary_matrix(v: &Value, field: &str, ncols: usize, what: &str) -> Result<Vec<Vec<bool>>, InstanceError> {
    let rows = matrix(v, field, Some(ncols)).map_err(|e| if e.message.starts_with("has ") { InstanceError { message: format!("{} ({what})", e.message), ..e } } else { e })?;
    rows.iter()
        .enumerate()
        .map(|(i, row)| {
            row.iter()
                .enumerate()
                .map(|(j, &x)| match x {
                    0.0 => Ok(false),
                    1.0 => Ok(true),
                    _ => fail(format!("{field}[{}][{}]", i + 1, j + 1), format!("must be 0 or 1, got {x}")),
                })
                .collect()
        })
        .collect()
}

fn to_dmatrix(rows: &[Vec<f64>]) -> DMatrix<f64> {
    DMatrix::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
}

fn edges_json(edges: &[(usize, usize)]) -> Value {
    Value::Array(edges.iter().map(|&(i, j)| json!([i.min(j) + 1, i.max(j) + 1])).collect())
}

/// The decision as the `resmon plan` JSON object (1-based robot ids).
pub fn outcome_json(outcome: &PlanOutcome, policy: &Policy) -> Value {
    json!({
        "policy": policy.to_string(),
        "status": outcome.status.as_str(),
        "added": edges_json(&outcome.added),
        "removed": edges_json(&outcome.removed),
        "edges": edges_json(&outcome.graph.edges()),
        "objective": outcome.objective,
        "oho": outcome.oho,
        "proved_optimal": outcome.proved_optimal,
        "nodes": outcome.nodes,
        "gap": if outcome.gap.is_finite() { Some(outcome.gap) } else { None },
        "solve_ms": outcome.solve_time.as_secs_f64() * 1e3,
        "lost_oho": outcome.lost_oho.iter().map(|i| i + 1).collect::<Vec<_>>(),
        "regularised": outcome.regularised,
    })
}
