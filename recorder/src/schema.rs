//! The topics of a recording and the JSON Schema of each (schema encoding `jsonschema`, message
//! encoding `json`, as Foxglove Studio reads them). The schemas describe the types of
//! [`crate::json`] exactly: every property is required and no other is allowed (a decision's
//! record is one of three such objects, by its kind).

use ipc_types::{Channel, DecisionKind, Verdict};
use serde_json::{Value, json};

/// Whether a recording holds `channel`: every channel but the recorder's own
/// [`Channel::RecorderProgress`], which only says how far the others were received.
pub fn is_recorded(channel: Channel) -> bool {
    channel != Channel::RecorderProgress
}

/// The channels a recording holds, in [`Channel::ALL`] order.
pub fn recorded_channels() -> impl Iterator<Item = Channel> {
    Channel::ALL.into_iter().filter(|c| is_recorded(*c))
}

/// The MCAP topic of a channel: `/` + its service path, e.g. `/world/tick`.
pub fn topic(channel: Channel) -> String {
    format!("/{}", channel.path())
}

/// The channel whose topic is `topic`.
pub fn channel_of_topic(topic: &str) -> Option<Channel> {
    recorded_channels().find(|c| topic.strip_prefix('/') == Some(c.path()))
}

/// The schema name of a channel's messages, e.g. `resmon.WorldTick`.
pub fn schema_name(channel: Channel) -> &'static str {
    match channel {
        Channel::WorldTick => "resmon.WorldTick",
        Channel::WorldTruth => "resmon.WorldTruth",
        Channel::AgentCommand => "resmon.VelocityCommand",
        Channel::AgentMeasurement => "resmon.SharedMeasurement",
        Channel::AgentStatus => "resmon.AgentStatus",
        Channel::FaultReport => "resmon.FaultReport",
        Channel::FaultAck => "resmon.FaultAck",
        Channel::DesiredGraph => "resmon.DesiredGraph",
        Channel::BaseDecision => "resmon.BaseDecision",
        Channel::RecorderProgress => "resmon.RecorderProgress",
    }
}

fn object(description: &str, properties: &[(&str, Value)]) -> Value {
    let props: serde_json::Map<String, Value> = properties.iter().map(|(k, v)| (k.to_string(), v.clone())).collect();
    let required: Vec<&str> = properties.iter().map(|(k, _)| *k).collect();
    json!({ "type": "object", "description": description, "properties": props, "required": required, "additionalProperties": false })
}

fn integer(description: &str) -> Value {
    json!({ "type": "integer", "minimum": 0, "description": description })
}

fn nullable_tick(description: &str) -> Value {
    json!({ "type": ["integer", "null"], "minimum": 0, "description": description })
}

fn number(description: &str) -> Value {
    json!({ "type": "number", "description": description })
}

fn boolean(description: &str) -> Value {
    json!({ "type": "boolean", "description": description })
}

fn numbers(description: &str) -> Value {
    json!({ "type": "array", "items": { "type": "number" }, "description": description })
}

fn ids(description: &str) -> Value {
    json!({ "type": "array", "items": { "type": "integer", "minimum": 1 }, "description": description })
}

fn id(description: &str) -> Value {
    json!({ "type": "integer", "minimum": 1, "description": description })
}

fn names(values: &[&str], description: &str) -> Value {
    json!({ "type": "string", "enum": values, "description": description })
}

fn edges(description: &str) -> Value {
    json!({ "type": "array", "description": description, "items": { "type": "array", "items": { "type": "integer", "minimum": 1 }, "minItems": 2, "maxItems": 2 } })
}

/// A `base.jsonl` record of one kind: its `kind` tag and `properties`.
fn record_of(kind: DecisionKind, description: &str, properties: &[(&str, Value)]) -> Value {
    let mut all = vec![("kind", names(&[kind.name()], "what was decided"))];
    all.extend_from_slice(properties);
    object(description, &all)
}

/// The `base.jsonl` record of a decision, one of its three kinds.
fn base_record() -> Value {
    let fault_verdicts: Vec<&str> = Verdict::ALL.into_iter().filter(|v| *v != Verdict::None).map(Verdict::name).collect();
    let fault = record_of(
        DecisionKind::Fault,
        "A fault accepted and decided",
        &[
            ("tick", integer("tick the fault was detected at")),
            ("robot", id("faulty robot")),
            ("sensor", id("faulty sensor")),
            ("verdict", names(&fault_verdicts, "outcome of the decision")),
            ("lost_oho", ids("robots not one-hop observable after the fault")),
            ("added", edges("edges [i, j], i < j, added to the desired graph")),
            ("removed", edges("edges [i, j], i < j, removed from the desired graph")),
            ("decision_ms", number("wall-clock planning time, ms")),
            ("epoch", integer("desired-graph epoch the decision starts")),
            ("decided_tick", integer("tick the fault was decided at")),
            ("objective", json!({ "type": ["number", "null"], "description": "the planner's objective of the decided team; null if it has none" })),
        ],
    );
    let team_changed = record_of(
        DecisionKind::TeamChanged,
        "Robots declared lost (silent past the grace period) or back, and the team re-planned",
        &[
            ("tick", integer("tick the team was re-planned at")),
            ("lost", ids("robots declared lost")),
            ("rejoined", ids("robots back")),
            ("added", edges("edges [i, j], i < j, added to the desired graph")),
            ("removed", edges("edges [i, j], i < j, removed from the desired graph")),
            ("epoch", integer("desired-graph epoch the decision starts")),
            ("alive", ids("robots in the team after it")),
        ],
    );
    let assembled = record_of(
        DecisionKind::Assembled,
        "Every edge of the desired graph of an epoch is realised by the robots' poses",
        &[("epoch", integer("desired-graph epoch assembled")), ("tick", integer("tick whose poses realise it"))],
    );
    json!({ "description": "the record, as the base station wrote it to base.jsonl", "oneOf": [fault, team_changed, assembled] })
}

/// The JSON Schema (draft 2020-12) of a channel's messages.
pub fn schema(channel: Channel) -> Value {
    let mut s = match channel {
        Channel::WorldTick => object(
            "One simulation tick as every process sees it: poses and sensor readings of each robot",
            &[
                ("tick", integer("tick number")),
                ("time_s", number("simulated time, s")),
                ("final", boolean("the run is over (sent once, after the last tick)")),
                ("drone_count", integer("drones of the monitored swarm")),
                ("alive", ids("robots whose bodies are commanded")),
                (
                    "poses",
                    json!({ "type": "array", "description": "one per robot, in id order", "items": object("pose of one robot", &[
                        ("robot", id("robot id")),
                        ("x", number("m")),
                        ("y", number("m")),
                        ("heading", number("rad")),
                    ]) }),
                ),
                (
                    "readings",
                    json!({ "type": "array", "description": "one per robot, in id order", "items": object("one robot's readings", &[
                        ("robot", id("robot id")),
                        ("sensors", ids("sensors that produced data")),
                        ("values", numbers("their rows, in ascending sensor order")),
                    ]) }),
                ),
            ],
        ),
        Channel::WorldTruth => object(
            "Ground truth of the monitored process",
            &[("tick", integer("tick number")), ("time_s", number("simulated time, s")), ("state", numbers("true process state"))],
        ),
        Channel::AgentCommand => object(
            "Unicycle velocity command of one robot",
            &[
                ("robot", id("commanded robot")),
                ("tick", integer("tick the command answers")),
                ("v", number("linear velocity, m/s")),
                ("omega", number("angular velocity, rad/s")),
                ("epoch", integer("desired-graph epoch in force")),
            ],
        ),
        Channel::AgentMeasurement => object(
            "Measurement rows one robot shares with its neighbours in one tick",
            &[
                ("robot", id("sending robot")),
                ("tick", integer("tick the rows belong to")),
                ("epoch", integer("desired-graph epoch in force at the sender")),
                ("sensors", ids("sensors whose rows are included")),
                ("values", numbers("rows in ascending sensor order")),
            ],
        ),
        Channel::AgentStatus => object(
            "One agent's state after a tick",
            &[
                ("robot", id("reporting robot")),
                ("tick", nullable_tick("last tick handled; null for the hello sent before tick 0")),
                ("epoch", integer("desired-graph epoch in force")),
                ("healthy_sensors", ids("sensors the agent considers healthy")),
                ("oho", boolean("one-hop observable")),
                ("qp_fallback", boolean("the controller's QP fell back to a slack or stop solution")),
                ("lambda_min", number("smallest eigenvalue of the one-hop Gramian")),
                ("neighbours_heard", ids("robots whose measurements of this tick were fused")),
                ("estimate", numbers("state estimate")),
                ("unacked_reports", integer("fault reports not yet acknowledged")),
            ],
        ),
        Channel::FaultReport => object(
            "A sensor fault an agent detected",
            &[
                ("robot", id("reporting robot")),
                ("sensor", id("faulty sensor")),
                ("detected_tick", integer("first tick the sensor gave no data")),
                ("report_id", integer("per-agent report number")),
            ],
        ),
        Channel::FaultAck => object(
            "The base station's acknowledgement of a fault report",
            &[("robot", id("robot of the report")), ("sensor", id("sensor of the report")), ("report_id", integer("report number"))],
        ),
        Channel::DesiredGraph => object(
            "The communication graph and resource allocation the team shall assemble",
            &[
                ("epoch", integer("version of the graph")),
                ("robot_count", integer("robots in the run")),
                ("decided_tick", nullable_tick("tick the graph was decided at; null for the initial graph")),
                ("alive", ids("robots in the team")),
                ("edges", edges("edges [i, j], i < j")),
                ("resources", json!({ "type": "array", "description": "each robot's sensors (Γ), in id order", "items": { "type": "array", "items": { "type": "integer", "minimum": 1 } } })),
                ("phase", names(&crate::json::PHASES, "reconfiguration phase")),
                ("last_verdict", names(&Verdict::ALL.map(Verdict::name), "outcome of the last fault handled")),
            ],
        ),
        Channel::BaseDecision => object(
            "One base-station decision, sent when the base station writes its record",
            &[("seq", integer("position of the record in base.jsonl; a restarted base station sends its records again")), ("record", base_record())],
        ),
        Channel::RecorderProgress => object(
            "How far the recorder has received the run",
            &[("tick", nullable_tick("newest world tick received; null for the hello sent before any"))],
        ),
    };
    if let Some(o) = s.as_object_mut() {
        o.insert("$schema".into(), json!("https://json-schema.org/draft/2020-12/schema"));
        o.insert("title".into(), json!(schema_name(channel)));
    }
    s
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::json::*;
    use ipc_types::*;

    /// Checks `value` against the subset of JSON Schema the schemas above use (type, enum,
    /// minimum, properties/required/additionalProperties, items, minItems/maxItems); returns
    /// the first violation with its path.
    pub(crate) fn check(schema: &Value, value: &Value, path: &str) -> Result<(), String> {
        if let Some(options) = schema["oneOf"].as_array() {
            let matching = options.iter().filter(|o| check(o, value, path).is_ok()).count();
            return if matching == 1 { Ok(()) } else { Err(format!("{path}: {value} matches {matching} of the {} alternatives", options.len())) };
        }
        let types: Vec<&str> = match &schema["type"] {
            Value::String(t) => vec![t.as_str()],
            Value::Array(ts) => ts.iter().filter_map(Value::as_str).collect(),
            _ => return Err(format!("{path}: schema without a type")),
        };
        let matches = |t: &str| match t {
            "object" => value.is_object(),
            "array" => value.is_array(),
            "string" => value.is_string(),
            "boolean" => value.is_boolean(),
            "null" => value.is_null(),
            "integer" => value.is_u64() || value.is_i64(),
            "number" => value.is_number(),
            _ => false,
        };
        if !types.iter().any(|t| matches(t)) {
            return Err(format!("{path}: {value} is not of type {types:?}"));
        }
        if let (Some(min), Some(v)) = (schema["minimum"].as_f64(), value.as_f64())
            && v < min
        {
            return Err(format!("{path}: {v} < minimum {min}"));
        }
        if let Some(allowed) = schema["enum"].as_array()
            && !allowed.contains(value)
        {
            return Err(format!("{path}: {value} not in {allowed:?}"));
        }
        if let Some(obj) = value.as_object() {
            let props = schema["properties"].as_object().ok_or(format!("{path}: no properties"))?;
            for r in schema["required"].as_array().into_iter().flatten() {
                let r = r.as_str().unwrap_or_default();
                if !obj.contains_key(r) {
                    return Err(format!("{path}: missing {r}"));
                }
            }
            for (k, v) in obj {
                match props.get(k) {
                    Some(p) => check(p, v, &format!("{path}.{k}"))?,
                    None if schema["additionalProperties"] == false => return Err(format!("{path}: unexpected {k}")),
                    None => {}
                }
            }
        }
        if let Some(items) = value.as_array() {
            if let Some(min) = schema["minItems"].as_u64()
                && (items.len() as u64) < min
            {
                return Err(format!("{path}: fewer than {min} items"));
            }
            if let Some(max) = schema["maxItems"].as_u64()
                && items.len() as u64 > max
            {
                return Err(format!("{path}: more than {max} items"));
            }
            for (i, item) in items.iter().enumerate() {
                check(&schema["items"], item, &format!("{path}[{i}]"))?;
            }
        }
        Ok(())
    }

    /// One filled message of each channel, as JSON.
    pub(crate) fn samples() -> Vec<(Channel, Value)> {
        let mut tick = WorldTick::zeroed();
        tick.robot_count = 2;
        tick.alive = 0b11;
        tick.readings[1].set(0b11, &[0.5, 1.5]).unwrap();
        let mut truth = WorldTruth::zeroed();
        truth.set_state(&[1.0, 2.0]).unwrap();
        let mut share = SharedMeasurement::zeroed();
        share.set_rows(1, &[3.0]).unwrap();
        let mut status = AgentStatus::zeroed();
        status.tick = BEFORE_TICK_0;
        status.set_estimate(&[0.25]).unwrap();
        let mut graph = DesiredGraph::zeroed();
        graph.robot_count = 3;
        graph.set_edge(0, 2, true);
        graph.decided_tick = BEFORE_TICK_0;
        let v = |x: serde_json::Result<Value>| x.unwrap();
        vec![
            (Channel::WorldTick, v(serde_json::to_value(WorldTickJson::from(&tick)))),
            (Channel::WorldTruth, v(serde_json::to_value(WorldTruthJson::from(&truth)))),
            (Channel::AgentCommand, v(serde_json::to_value(VelocityCommandJson::from(&VelocityCommand { robot: 1, tick: 3, v: 0.1, omega: 0.2, epoch: 1 })))),
            (Channel::AgentMeasurement, v(serde_json::to_value(SharedMeasurementJson::from(&share)))),
            (Channel::AgentStatus, v(serde_json::to_value(AgentStatusJson::from(&status)))),
            (Channel::FaultReport, v(serde_json::to_value(FaultReportJson::from(&FaultReport { robot: 0, sensor: 2, detected_tick: 5, report_id: 1 })))),
            (Channel::FaultAck, v(serde_json::to_value(FaultAckJson::from(&FaultAck { robot: 0, sensor: 2, report_id: 1 })))),
            (Channel::BaseDecision, v(serde_json::to_value(&decisions()[0]))),
            (Channel::DesiredGraph, v(serde_json::to_value(DesiredGraphJson::from(&graph)))),
        ]
    }

    /// A decision of each kind, from messages, in a run of 3 robots and 4 sensors.
    pub(crate) fn decisions() -> Vec<DecisionJson> {
        use runtime::records::BaseRecord;
        let ctx = ValidationContext::new(3, 4, 6, 8).unwrap();
        let records = [
            BaseRecord::Fault { tick: 150, robot: 2, sensor: 4, verdict: Verdict::Reconfigured, lost_oho: vec![3], added: vec![[1, 3]], removed: vec![], decision_ms: 0.25, epoch: 2, decided_tick: 152, objective: None },
            BaseRecord::TeamChanged { tick: 40, lost: vec![2], rejoined: vec![], added: vec![[1, 3]], removed: vec![[1, 2]], epoch: 3, alive: vec![1, 3] },
            BaseRecord::Assembled { epoch: 2, tick: 190 },
        ];
        records.iter().enumerate().map(|(seq, r)| DecisionJson::new(&r.decision(seq as u64, &ctx).unwrap(), &ctx).unwrap()).collect()
    }

    #[test]
    fn every_kind_of_decision_fits_the_schema_and_only_its_own_properties() {
        let s = schema(Channel::BaseDecision);
        for d in decisions() {
            let v = serde_json::to_value(&d).unwrap();
            check(&s, &v, "decision").unwrap();
            assert_eq!(serde_json::from_value::<DecisionJson>(v).unwrap(), d, "the recording reads back the record");
        }
        let mut v = serde_json::to_value(&decisions()[2]).unwrap();
        v["record"]["verdict"] = json!("benign");
        assert!(check(&s, &v, "decision").unwrap_err().contains("matches 0"), "an assembly has no verdict");
        let mut v = serde_json::to_value(&decisions()[0]).unwrap();
        v["record"]["verdict"] = json!("none");
        assert!(check(&s, &v, "decision").is_err(), "a fault has an outcome");
        assert_eq!(decisions()[0].tick(), 152, "stamped with the tick it was decided at");
    }

    #[test]
    fn every_channel_has_a_topic_and_a_schema_its_messages_satisfy() {
        let samples = samples();
        assert_eq!(samples.len(), recorded_channels().count());
        for (channel, value) in samples {
            let s = schema(channel);
            check(&s, &value, schema_name(channel)).unwrap();
            assert_eq!(channel_of_topic(&topic(channel)), Some(channel));
            assert_eq!(s["title"], schema_name(channel));
        }
        assert_eq!(topic(Channel::WorldTick), "/world/tick");
        assert_eq!(channel_of_topic("/no/such"), None);
    }

    #[test]
    fn the_checker_rejects_what_the_schemas_forbid() {
        // The check above can fail: missing, extra and mistyped properties are caught.
        let s = schema(Channel::FaultAck);
        let good = json!({ "robot": 1, "sensor": 2, "report_id": 3 });
        assert!(check(&s, &good, "ack").is_ok());
        assert!(check(&s, &json!({ "robot": 1, "sensor": 2 }), "ack").unwrap_err().contains("missing report_id"));
        assert!(check(&s, &json!({ "robot": 1, "sensor": 2, "report_id": 3, "x": 0 }), "ack").unwrap_err().contains("unexpected x"));
        assert!(check(&s, &json!({ "robot": 0, "sensor": 2, "report_id": 3 }), "ack").unwrap_err().contains("minimum"));
        assert!(check(&s, &json!({ "robot": 1.5, "sensor": 2, "report_id": 3 }), "ack").is_err());
        let g = schema(Channel::DesiredGraph);
        let mut v = samples().pop().unwrap().1;
        v["phase"] = json!("dancing");
        assert!(check(&g, &v, "graph").unwrap_err().contains("not in"));
    }
}
