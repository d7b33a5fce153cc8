//! Property tests of the scenario parser and validator against malformed input: random
//! mutations of the paper scenario and of an explicit-matrix scenario (a key deleted, a value of
//! another type, negative/huge/NaN numbers, wrong matrix shapes, duplicated or unordered failure
//! ticks, out-of-range robot/sensor ids, truncated text, random bytes). Each case must end in an
//! error naming the mutated field, or in a scenario that is consistent (every index in range,
//! the failure schedule applicable, finite models) and survives `to_toml` → parse unchanged;
//! never in a panic or a hang.

use proptest::prelude::*;
use team_model::scenario::ScenarioFile;
use team_model::{Scenario, ScenarioError};
use toml::{Table, Value};

const PAPER: &str = team_model::embedded::PAPER.toml;

/// A small explicit process (a, b, initial_state) with `matrices` sensors: the other branch of
/// the format.
const EXPLICIT: &str = r#"
[process]
a = [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -0.5, -0.2]]
b = [[0.0], [0.0], [1.0]]
initial_state = [0.1, 0.0, -0.1]
process_noise_std = 0.01
[sensors]
matrices = [[[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], [[0.0, 0.0, 1.0]]]
[team]
gramian_horizon = 2.0
time_step = 0.05
ticks = 40
communication_range = 0.8
seed = 7
initial_edges = [[1, 2], [2, 3]]
[[robot]]
id = 1
pose = [0.0, 0.0, 0.0]
sensors = [1, 3]
[[robot]]
id = 2
pose = [0.5, 0.0, 1.0]
sensors = [2]
[[robot]]
id = 3
pose = [1.0, 0.2, 0.0]
sensors = [1]
[[failure]]
tick = 10
robot = 1
sensor = 3
[[failure]]
tick = 20
robot = 3
sensor = 1
"#;

fn base(which: bool) -> &'static str {
    if which { PAPER } else { EXPLICIT }
}

fn config(cases: u32) -> ProptestConfig {
    ProptestConfig { cases, failure_persistence: None, ..ProptestConfig::default() }
}

// ---------------------------------------------------------------------------------------------
// Paths into a TOML document

use toml_paths::{all_paths, get_mut, remove, Seg};

type Path = Vec<Seg>;

/// The names an error about `path` may use: the dotted key path of a `[section]` value
/// (`team.time_step`, `sensors.h`), or the key itself inside `[[robot]]`/`[[failure]]` entries
/// and arrays (`robot[3].pose`, `failure[2].tick`), or the section when the entry itself goes.
fn names_for(path: &[Seg]) -> Vec<String> {
    let keys: Vec<&str> = path.iter().filter_map(|s| if let Seg::Key(k) = s { Some(k.as_str()) } else { None }).collect();
    let mut names = vec![keys.join(".")];
    // A one-letter key (`a`, `b`, `h`) would match any text: only its dotted path counts.
    if let Some(last) = keys.last().filter(|k| k.len() > 1) {
        names.push((*last).to_string());
    }
    names
}

// ---------------------------------------------------------------------------------------------
// Mutations

#[derive(Debug, Clone)]
enum Mutation {
    Delete { pick: usize },
    Retype { pick: usize, to: u8 },
    Number { pick: usize, to: u8 },
    Shape { pick: usize, how: u8 },
    Id { pick: usize, to: u8 },
    DuplicateFailure { pick: usize },
    SwapFailures { a: usize, b: usize },
    RepeatFailureTick { pick: usize },
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        any::<usize>().prop_map(|pick| Mutation::Delete { pick }),
        (any::<usize>(), 0u8..7).prop_map(|(pick, to)| Mutation::Retype { pick, to }),
        (any::<usize>(), 0u8..14).prop_map(|(pick, to)| Mutation::Number { pick, to }),
        (any::<usize>(), 0u8..5).prop_map(|(pick, how)| Mutation::Shape { pick, how }),
        (any::<usize>(), 0u8..6).prop_map(|(pick, to)| Mutation::Id { pick, to }),
        any::<usize>().prop_map(|pick| Mutation::DuplicateFailure { pick }),
        (any::<usize>(), any::<usize>()).prop_map(|(a, b)| Mutation::SwapFailures { a, b }),
        any::<usize>().prop_map(|pick| Mutation::RepeatFailureTick { pick }),
    ]
}

fn number(to: u8) -> Value {
    match to {
        0 => Value::Integer(-1),
        1 => Value::Integer(0),
        2 => Value::Integer(i64::MAX),
        3 => Value::Integer(i64::MIN),
        4 => Value::Float(f64::NAN),
        5 => Value::Float(f64::INFINITY),
        6 => Value::Float(f64::NEG_INFINITY),
        7 => Value::Float(-1.0),
        8 => Value::Float(1e308),
        9 => Value::Float(0.0),
        10 => Value::Float(-0.0),
        11 => Value::Float(1e-300),
        12 => Value::Float(1e15),
        _ => Value::Integer(1 << 40),
    }
}

fn other_type(to: u8) -> Value {
    match to {
        0 => Value::String("five".into()),
        1 => Value::Boolean(true),
        2 => Value::Integer(3),
        3 => Value::Float(0.5),
        4 => Value::Array(vec![]),
        5 => Value::Table(Table::new()),
        _ => Value::Array(vec![Value::String("x".into())]),
    }
}

/// Applies `m`; returns the path it touched (for the error to name), if any.
fn apply(doc: &mut Table, m: &Mutation, robots: usize) -> Option<Path> {
    let paths = all_paths(doc);
    let leaves: Vec<Path> = paths.iter().filter(|p| matches!(get_mut(doc, p), Some(Value::Integer(_) | Value::Float(_)))).cloned().collect();
    let arrays: Vec<Path> = paths.iter().filter(|p| matches!(get_mut(doc, p), Some(Value::Array(_)))).cloned().collect();
    let failures = doc.get("failure").and_then(Value::as_array).map_or(0, Vec::len);
    match m {
        Mutation::Delete { pick } => {
            let path = paths[pick % paths.len()].clone();
            remove(doc, &path);
            Some(path)
        }
        Mutation::Retype { pick, to } => {
            let path = paths[pick % paths.len()].clone();
            *get_mut(doc, &path)? = other_type(*to);
            Some(path)
        }
        Mutation::Number { pick, to } => {
            let path = leaves[pick % leaves.len()].clone();
            *get_mut(doc, &path)? = number(*to);
            Some(path)
        }
        Mutation::Shape { pick, how } => {
            let path = arrays[pick % arrays.len()].clone();
            let Some(Value::Array(a)) = get_mut(doc, &path) else { return None };
            match how {
                0 => a.clear(),
                1 => {
                    a.pop();
                }
                2 => {
                    let extra = a.first().cloned().unwrap_or(Value::Float(1.0));
                    a.push(extra);
                }
                3 => a.push(Value::Float(0.25)),
                _ => {
                    let inner = std::mem::take(a);
                    a.push(Value::Array(inner));
                }
            }
            Some(path)
        }
        Mutation::Id { pick, to } => {
            // Robot ids, robot sensor ids, failure robot/sensor ids and edge ends.
            let ids: Vec<Path> = leaves
                .iter()
                .filter(|p| {
                    let keys = names_for(p);
                    matches!(keys[0].as_str(), "robot.id" | "robot.sensors" | "failure.robot" | "failure.sensor" | "team.initial_edges")
                })
                .cloned()
                .collect();
            if ids.is_empty() {
                return None;
            }
            let path = ids[pick % ids.len()].clone();
            let value = match to {
                0 => 0,
                1 => robots as i64 + 1,
                2 => 6,
                3 => 129,
                4 => i64::MAX,
                _ => 1,
            };
            *get_mut(doc, &path)? = Value::Integer(value);
            Some(path)
        }
        Mutation::DuplicateFailure { pick } if failures > 0 => {
            let list = doc.get_mut("failure")?.as_array_mut()?;
            let k = pick % list.len();
            let copy = list[k].clone();
            list.insert(k + 1, copy);
            Some(vec![Seg::Key("failure".into()), Seg::Index(k + 1), Seg::Key("tick".into())])
        }
        Mutation::SwapFailures { a, b } if failures > 1 => {
            let list = doc.get_mut("failure")?.as_array_mut()?;
            let (i, j) = (a % list.len(), b % list.len());
            list.swap(i, j);
            Some(vec![Seg::Key("failure".into())])
        }
        Mutation::RepeatFailureTick { pick } if failures > 1 => {
            let list = doc.get_mut("failure")?.as_array_mut()?;
            let k = 1 + pick % (list.len() - 1);
            let tick = list[k - 1].get("tick")?.clone();
            *list[k].get_mut("tick")? = tick;
            Some(vec![Seg::Key("failure".into()), Seg::Index(k), Seg::Key("tick".into())])
        }
        _ => None,
    }
}

// ---------------------------------------------------------------------------------------------
// What every outcome must satisfy

/// An error lists at least one problem, each with a field and a message, all in its Display.
fn check_error(e: &ScenarioError, origin: &str) -> Result<(), TestCaseError> {
    prop_assert!(!e.problems.is_empty(), "an error without problems");
    let text = e.to_string();
    prop_assert!(text.contains(origin), "{text}");
    for p in &e.problems {
        prop_assert!(!p.field.trim().is_empty() && !p.message.trim().is_empty(), "{p:?}");
        prop_assert!(text.contains(&p.field) && text.contains(&p.message), "{text}");
    }
    Ok(())
}

/// A scenario that loaded is consistent: every id in range, the failure schedule applies one
/// working sensor at a time, the models are finite and fit the runtime, and it round-trips.
fn check_scenario(s: &Scenario) -> Result<(), TestCaseError> {
    let n = s.robot_count();
    let r = s.team.sensor_count();
    let d = s.team.state_dim();
    prop_assert!((1..=128).contains(&n) && (1..=32).contains(&r) && (1..=64).contains(&d));
    prop_assert_eq!(s.initial_resources.len(), n);
    prop_assert_eq!(s.initial_graph.n(), n);
    prop_assert_eq!(s.initial_state.len(), d);
    prop_assert!(s.initial_state.iter().all(|v| v.is_finite()));
    prop_assert!(s.exogenous.a.iter().chain(s.exogenous.b.iter()).all(|v| v.is_finite()));
    let all = if r == 32 { u32::MAX } else { (1u32 << r) - 1 };
    let mut ids: Vec<usize> = s.file.robots.iter().map(|x| x.id).collect();
    ids.sort_unstable();
    prop_assert_eq!(ids, (1..=n).collect::<Vec<_>>());
    for (i, gamma) in s.initial_resources.iter().enumerate() {
        prop_assert_eq!(gamma & !all, 0, "robot {} has sensors beyond the catalogue", i + 1);
        let rows: usize = (0..r).filter(|k| gamma >> k & 1 == 1).map(|k| s.team.sensor_matrix(k).nrows()).sum();
        prop_assert!(rows <= 64, "robot {} produces {} rows", i + 1, rows);
    }
    let [x0, x1, y0, y1] = s.file.team.arena;
    for p in s.initial_poses() {
        prop_assert!(p.iter().all(|v| v.is_finite()) && (x0..=x1).contains(&p[0]) && (y0..=y1).contains(&p[1]));
    }
    for (i, j) in s.initial_graph.edges() {
        prop_assert!(i < n && j < n && i != j);
    }
    for k in 0..r {
        prop_assert!(s.team.sensor_gramian(k).iter().all(|v| v.is_finite()), "Θ_{} is not finite", k + 1);
    }
    let ticks = s.file.team.ticks;
    let mut last = 0;
    for (k, &(tick, robot, sensor)) in s.failures().iter().enumerate() {
        prop_assert!(tick > last && tick < ticks, "failure {} at tick {}", k + 1, tick);
        last = tick;
        prop_assert!(robot < n && sensor < r);
        let before = s.resources_after_failures(k);
        let after = s.resources_after_failures(k + 1);
        prop_assert!(before[robot] >> sensor & 1 == 1, "failure {} removes a sensor robot {} does not have", k + 1, robot + 1);
        prop_assert_eq!(after[robot].count_ones() + 1, before[robot].count_ones());
    }
    prop_assert!(s.team.collectively_observable(&s.initial_resources));
    // The process discretises at the scenario's time step (what the world and agents do first).
    let (ad, bd) = s.exogenous.discretise(s.file.team.time_step).map_err(|e| TestCaseError::fail(format!("discretise: {e}")))?;
    prop_assert!(ad.iter().chain(bd.iter()).all(|v| v.is_finite()), "A_d or B_d not finite");
    let text = s.to_toml();
    let again = Scenario::from_toml_str(&text, "round trip").map_err(|e| TestCaseError::fail(format!("to_toml output does not load: {e}\n{text}")))?;
    prop_assert_eq!(&again.file, &s.file);
    Ok(())
}

fn load(text: &str, origin: &str) -> Result<Option<Scenario>, TestCaseError> {
    match Scenario::from_toml_str(text, origin) {
        Ok(s) => {
            check_scenario(&s)?;
            Ok(Some(s))
        }
        Err(e) => {
            check_error(&e, origin)?;
            Ok(None)
        }
    }
}

fn document(which: bool) -> Table {
    base(which).parse::<Table>().expect("base scenario is TOML")
}

fn robots_of(doc: &Table) -> usize {
    doc.get("robot").and_then(Value::as_array).map_or(0, Vec::len)
}

proptest! {
    #![proptest_config(config(192))]

    /// One to three structural mutations of a valid scenario: an error naming the field touched
    /// (or, when the file stays valid, a consistent scenario).
    #[test]
    fn mutated_scenarios_fail_naming_the_field_or_load_consistently(which in any::<bool>(), muts in prop::collection::vec(mutation(), 1..=3)) {
        let mut doc = document(which);
        let robots = robots_of(&doc);
        let mut touched = Vec::new();
        for m in &muts {
            if let Some(path) = apply(&mut doc, m, robots) {
                touched.push(path);
            }
        }
        let text = toml::to_string(&doc).expect("a mutated table serialises");
        if let Err(e) = Scenario::from_toml_str(&text, "mutated.toml") {
            check_error(&e, "mutated.toml")?;
            // With a single mutation, the error is about the field it touched.
            if let [path] = touched.as_slice() {
                let names = names_for(path);
                let shown = e.to_string();
                let section = names[0].split('.').next().unwrap_or_default().to_string();
                prop_assert!(names.iter().chain([&section]).any(|n| !n.is_empty() && shown.contains(n.as_str())), "mutation {:?} at {:?}: the error does not name {:?}:\n{}", muts, path, names, shown);
            }
        } else {
            load(&text, "mutated.toml")?;
        }
    }

    /// Truncated text, bytes overwritten or inserted at random, and pure garbage.
    #[test]
    fn damaged_text_never_panics(which in any::<bool>(), cut in any::<usize>(), edits in prop::collection::vec((any::<usize>(), any::<u8>(), any::<bool>()), 0..6), garbage in prop::collection::vec(any::<u8>(), 0..200), kind in 0u8..3) {
        let text = base(which);
        let damaged = match kind {
            0 => {
                let mut end = cut % (text.len() + 1);
                while !text.is_char_boundary(end) {
                    end -= 1;
                }
                text[..end].to_string()
            }
            1 => {
                let mut bytes = text.as_bytes().to_vec();
                for &(at, byte, insert) in &edits {
                    let at = at % (bytes.len() + 1);
                    if insert || at == bytes.len() {
                        bytes.insert(at, byte);
                    } else {
                        bytes[at] = byte;
                    }
                }
                String::from_utf8_lossy(&bytes).into_owned()
            }
            _ => String::from_utf8_lossy(&garbage).into_owned(),
        };
        load(&damaged, "damaged.toml")?;
    }

    /// Valid variations (poses inside the arena, other seeds, θ, horizons, fewer failures, no
    /// listed edges) load, are consistent, and round-trip through `to_toml`.
    #[test]
    fn valid_variations_round_trip(which in any::<bool>(), seed in 0..=i64::MAX as u64, theta in 0.05f64..3.0, horizon in 0.1f64..5.0, keep in 0usize..7, drop_edges in any::<bool>(), nudges in prop::collection::vec((any::<usize>(), -0.05f64..0.05, -0.05f64..0.05, -3.0f64..3.0), 0..5)) {
        let mut file: ScenarioFile = toml::from_str(base(which)).expect("base parses");
        file.team.seed = seed;
        file.team.gramian_horizon = horizon;
        if file.exogenous.drones.is_some() {
            file.exogenous.theta = Some(theta);
        }
        file.failures.truncate(keep);
        if drop_edges {
            file.team.initial_edges = None;
        }
        let [x0, x1, y0, y1] = file.team.arena;
        let robots = file.robots.len();
        for (k, dx, dy, heading) in nudges {
            let p = &mut file.robots[k % robots].pose;
            *p = [(p[0] + dx).clamp(x0, x1), (p[1] + dy).clamp(y0, y1), heading];
        }
        let s = Scenario::from_file(file.clone(), "variation").map_err(|e| TestCaseError::fail(e.to_string()))?;
        check_scenario(&s)?;
        prop_assert_eq!(&s.file, &file);
    }
}

/// Programmatic scenarios with integers TOML cannot hold (above i64::MAX) are refused naming
/// the field, rather than accepted and then written as an empty `scenario.toml`.
#[test]
fn integers_beyond_toml_are_refused_naming_the_field() {
    for (field, edit) in [("team.seed", (|f: &mut ScenarioFile| f.team.seed = u64::MAX) as fn(&mut ScenarioFile)), ("team.ticks", |f: &mut ScenarioFile| f.team.ticks = i64::MAX as u64 + 1)] {
        let mut file: ScenarioFile = toml::from_str(PAPER).unwrap();
        edit(&mut file);
        let e = Scenario::from_file(file, "generated").err().expect("out of TOML's range");
        assert!(e.problems.iter().any(|p| p.field == field), "{e}");
    }
    let mut file: ScenarioFile = toml::from_str(PAPER).unwrap();
    file.team.ticks = i64::MAX as u64;
    let s = Scenario::from_file(file, "largest").expect("i64::MAX ticks fit");
    assert_eq!(Scenario::from_toml_str(&s.to_toml(), "again").unwrap().file, s.file);
}

/// Numbers that would overflow inside the validator or make the matrix exponential run away:
/// a clear error naming the field, in bounded time.
#[test]
fn overflowing_numbers_are_refused_naming_the_field() {
    let cases = [
        ("drones = 5", "drones = 9223372036854775807", "process.drones"),
        ("drones = 5", "drones = 6148914691236517206", "process.drones"),
        ("gramian_horizon = 1.0 ", "gramian_horizon = 1e300 ", "sensors (sensor 1)"),
        ("time_step = 0.033", "time_step = 1e300", "team.time_step"),
        // Magnitudes at which nalgebra's exp never returns (its squaring count overflows).
        ("gramian_horizon = 1.0 ", "gramian_horizon = 1e40 ", "sensors (sensor 1)"),
        ("time_step = 0.033", "time_step = 1e40", "team.time_step"),
        // Θ = ∫ exp(Aᵀτ) CᵀC exp(Aτ) dτ overflows with CᵀC.
        ("[1.0, 0.5, 0.0]", "[1e200, 0.5, 0.0]", "sensors (sensor 1)"),
    ];
    for (from, to, field) in cases {
        assert!(PAPER.contains(from), "{from}");
        let e = Scenario::from_toml_str(&PAPER.replacen(from, to, 1), "huge.toml").err().expect(to);
        assert!(e.problems.iter().any(|p| p.field == field), "{to}: {e}");
        let key = to.split(' ').next().unwrap_or_default();
        assert!(key.starts_with('[') || e.to_string().contains(key), "{to}: the error does not mention {key}: {e}");
    }
}

/// TOML-level errors (a value of the wrong type, a missing key) name the key, not just a line.
#[test]
fn type_errors_name_the_key() {
    let cases = [
        ("time_step = 0.033", "time_step = \"fast\"", "team.time_step"),
        ("ticks = 1050", "ticks = -5", "team.ticks"),
        ("id = 4\n", "id = 4.5\n", "robot.id"),
        ("sensors = [4]\n", "sensors = \"4\"\n", "robot.sensors"),
        ("tick = 450", "tick = true", "failure.tick"),
        ("ticks = 1050\n", "\n", "ticks"),
    ];
    for (from, to, key) in cases {
        assert!(PAPER.contains(from), "{from}");
        let e = Scenario::from_toml_str(&PAPER.replacen(from, to, 1), "typed.toml").err().expect(to);
        assert!(e.to_string().contains(key), "{to}: {e}");
    }
}
