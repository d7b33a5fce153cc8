//! Malformed input for the launch-file parser and every command line:
//! - random mutations of `deploy/runner/launch/paper.toml` (a key deleted, a value of another type,
//!   bad numbers and templates, duplicated processes) end in an error naming the field, or in a
//!   launch file whose expansion is consistent;
//! - random template strings expand exactly as an independent reference renderer says;
//! - `resmon` and the process binaries with bad arguments exit non-zero with an error line
//!   naming the problem and never panic (the process binaries must be built:
//!   `cargo build --workspace --bins`).

use supervisor::launch::{validate_process_name, ForEach, LaunchError, LaunchFile, ProcessTemplate, RestartPolicy, SupervisorSettings};
use proptest::prelude::*;
use std::collections::BTreeMap;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use toml::{Table, Value};

const PAPER_LAUNCH: &str = runner::DEFAULT_LAUNCH_TOML;
const PAPER_SCENARIO: &str = team_model::embedded::PAPER.toml;

fn config(cases: u32) -> ProptestConfig {
    ProptestConfig { cases, failure_persistence: None, ..ProptestConfig::default() }
}

/// The variables `resmon run` passes (every placeholder of the paper launch file but `robot`).
fn run_vars() -> BTreeMap<String, String> {
    [("scenario", "/tmp/s.toml"), ("run_dir", "/tmp/run"), ("prefix", "p1"), ("mode", "lockstep"), ("robot_lost_grace_s", "3")]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
}

// ---------------------------------------------------------------------------------------------
// A reference renderer for `{placeholder}` templates (written apart from launch.rs)

#[derive(Debug, PartialEq)]
enum Rendered {
    Text(String),
    Malformed,
    Missing(String),
}

/// `{{`/`}}` are literal braces, `{name}` (name: ASCII letters, digits, `_`) a variable; any
/// other brace is malformed. Malformed text wins over a missing variable.
fn reference_render(text: &str, vars: &dyn Fn(&str) -> Option<String>) -> Rendered {
    let chars: Vec<char> = text.chars().collect();
    let mut out = String::new();
    let mut missing = None;
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        let next = chars.get(i + 1).copied();
        if (c == '{' || c == '}') && next == Some(c) {
            out.push(c);
            i += 2;
        } else if c == '}' {
            return Rendered::Malformed;
        } else if c == '{' {
            let Some(len) = chars[i + 1..].iter().position(|&x| x == '}') else { return Rendered::Malformed };
            let name: String = chars[i + 1..i + 1 + len].iter().collect();
            if name.is_empty() || !name.chars().all(|x| x.is_ascii_alphanumeric() || x == '_') {
                return Rendered::Malformed;
            }
            match vars(&name) {
                Some(v) => out.push_str(&v),
                None => {
                    missing.get_or_insert(name);
                }
            }
            i += len + 2;
        } else {
            out.push(c);
            i += 1;
        }
    }
    match missing {
        Some(name) => Rendered::Missing(name),
        None => Rendered::Text(out),
    }
}

// ---------------------------------------------------------------------------------------------
// Mutations of the paper launch file

use toml_paths::{all_paths, get_mut, remove, Seg};

fn last_key(path: &[Seg]) -> String {
    path.iter().rev().find_map(|s| if let Seg::Key(k) = s { Some(k.clone()) } else { None }).unwrap_or_default()
}

#[derive(Debug, Clone)]
enum Mutation {
    Delete(usize),
    Retype(usize, u8),
    Number(usize, u8),
    Text(usize, u8),
    Env(usize, u8),
    DuplicateProcess(usize),
    ForEach(usize, u8),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        any::<usize>().prop_map(Mutation::Delete),
        (any::<usize>(), 0u8..6).prop_map(|(p, t)| Mutation::Retype(p, t)),
        (any::<usize>(), 0u8..10).prop_map(|(p, t)| Mutation::Number(p, t)),
        (any::<usize>(), 0u8..12).prop_map(|(p, t)| Mutation::Text(p, t)),
        (any::<usize>(), 0u8..6).prop_map(|(p, t)| Mutation::Env(p, t)),
        any::<usize>().prop_map(Mutation::DuplicateProcess),
        (any::<usize>(), 0u8..4).prop_map(|(p, t)| Mutation::ForEach(p, t)),
    ]
}

const BAD_TEXT: [&str; 12] = ["", " ", "{", "}", "{robot", "{unknown}", "{robot}", "{{x}}", "a/b", "é{x}", "{}", "RESMON_READY_FILE"];

/// Applies `m`; returns the key it touched (the error must name it) when there is one.
fn apply(doc: &mut Table, m: &Mutation) -> Option<String> {
    let paths = all_paths(doc);
    let kind = |pred: fn(&Value) -> bool, doc: &mut Table| -> Vec<Vec<Seg>> { paths.iter().filter(|p| get_mut(doc, p).is_some_and(|v| pred(v))).cloned().collect() };
    let processes = doc.get("process").and_then(Value::as_array).map_or(0, Vec::len);
    match m {
        Mutation::Delete(pick) => {
            let path = paths[pick % paths.len()].clone();
            remove(doc, &path);
            Some(last_key(&path))
        }
        Mutation::Retype(pick, to) => {
            let path = paths[pick % paths.len()].clone();
            *get_mut(doc, &path)? = match to {
                0 => Value::String("five".into()),
                1 => Value::Boolean(true),
                2 => Value::Integer(-3),
                3 => Value::Float(0.5),
                4 => Value::Array(vec![Value::Integer(1)]),
                _ => Value::Table(Table::new()),
            };
            Some(last_key(&path))
        }
        Mutation::Number(pick, to) => {
            let numbers = kind(|v| matches!(v, Value::Integer(_) | Value::Float(_)), doc);
            let path = numbers.get(pick % numbers.len().max(1))?.clone();
            *get_mut(doc, &path)? = match to {
                0 => Value::Float(f64::NAN),
                1 => Value::Float(f64::INFINITY),
                2 => Value::Float(-1.0),
                3 => Value::Float(0.0),
                4 => Value::Float(1e300),
                5 => Value::Integer(-1),
                6 => Value::Integer(i64::MAX),
                7 => Value::Float(1e-12),
                8 => Value::Float(f64::NEG_INFINITY),
                _ => Value::Integer(0),
            };
            Some(last_key(&path))
        }
        Mutation::Text(pick, to) => {
            let strings = kind(|v| matches!(v, Value::String(_)), doc);
            let path = strings.get(pick % strings.len().max(1))?.clone();
            *get_mut(doc, &path)? = Value::String(BAD_TEXT[*to as usize % BAD_TEXT.len()].into());
            Some(last_key(&path))
        }
        Mutation::Env(pick, to) if processes > 0 => {
            let list = doc.get_mut("process")?.as_array_mut()?;
            let at = pick % list.len();
            let p = list[at].as_table_mut()?;
            let (key, value) = match to {
                0 => ("RESMON_READY_FILE", "x"),
                1 => ("A=B", "x"),
                2 => ("", "x"),
                3 => ("OK_NAME", "{nope}"),
                4 => ("OK_NAME", "}"),
                _ => ("OK_NAME", "{{fine}}"),
            };
            let mut env = Table::new();
            env.insert(key.into(), Value::String(value.into()));
            p.insert("env".into(), Value::Table(env));
            Some("env".into())
        }
        Mutation::DuplicateProcess(pick) if processes > 0 => {
            let list = doc.get_mut("process")?.as_array_mut()?;
            let copy = list[pick % list.len()].clone();
            list.push(copy);
            Some("name".into())
        }
        Mutation::ForEach(pick, to) if processes > 0 => {
            let list = doc.get_mut("process")?.as_array_mut()?;
            let at = pick % list.len();
            let p = list[at].as_table_mut()?;
            match to {
                0 => p.insert("for_each".into(), Value::String("robot".into())),
                1 => p.insert("for_each".into(), Value::String("drone".into())),
                2 => p.remove("for_each"),
                _ => p.insert("restart".into(), Value::String("sometimes".into())),
            };
            Some(if *to == 3 { "restart".into() } else { "for_each".into() })
        }
        _ => None,
    }
}

/// A launch file that loaded expands into consistent processes (or an error naming a
/// placeholder or field), and every restart delay stays within its bounds.
fn check_expansion(file: &LaunchFile) -> Result<(), TestCaseError> {
    let ids: Vec<u32> = (1..=9).collect();
    match file.expand(&run_vars(), &ids) {
        Ok(specs) => {
            let mut names = std::collections::BTreeSet::new();
            for s in &specs {
                prop_assert!(validate_process_name(&s.name).is_ok(), "{}", s.name);
                prop_assert!(names.insert(s.name.clone()), "duplicate {}", s.name);
                prop_assert!(!s.command.trim().is_empty());
                prop_assert!(s.readiness_timeout > Duration::ZERO && s.restart_window > Duration::ZERO);
                prop_assert!(s.backoff_initial <= s.backoff_max);
                for k in [0, 1, 5, 31, 32, 64, u32::MAX] {
                    let d = s.backoff_delay(k);
                    prop_assert!(d <= s.backoff_max && (d >= s.backoff_initial || d == s.backoff_max), "{:?}", d);
                }
                prop_assert!(s.env.keys().all(|k| !k.is_empty() && !k.contains('=') && !k.starts_with("RESMON_")));
            }
        }
        Err(e) => {
            let text = e.to_string();
            prop_assert!(matches!(e, LaunchError::UnknownPlaceholder { .. } | LaunchError::Invalid { .. } | LaunchError::DuplicateName { .. }), "{text}");
            prop_assert!(text.contains("process[") || text.contains("duplicate"), "{text}");
        }
    }
    Ok(())
}

fn template(name: &str, command: &str, args: Vec<String>, for_each: Option<ForEach>) -> ProcessTemplate {
    ProcessTemplate {
        name: name.into(),
        for_each,
        command: command.into(),
        args,
        env: BTreeMap::new(),
        restart: RestartPolicy::Never,
        max_restarts: 3,
        restart_window_s: 30.0,
        backoff_initial_s: 0.1,
        backoff_max_s: 2.0,
        readiness_timeout_s: None,
        liveness_timeout_s: None,
        wait_ready: true,
        critical: None,
    }
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn mutated_launch_files_fail_naming_the_field_or_expand_consistently(muts in prop::collection::vec(mutation(), 1..=3)) {
        let mut doc: Table = PAPER_LAUNCH.parse().expect("the paper launch file is TOML");
        let touched: Vec<String> = muts.iter().filter_map(|m| apply(&mut doc, m)).collect();
        let text = toml::to_string(&doc).expect("serialises");
        match LaunchFile::from_toml_str(&text) {
            Ok(file) => check_expansion(&file)?,
            Err(e) => {
                let shown = e.to_string();
                prop_assert!(shown.starts_with("launch file"), "{shown}");
                if let [key] = touched.as_slice() {
                    // The key, or the section / process that lost or broke it.
                    let named = [key.as_str(), "process", "supervisor"].iter().any(|n| !n.is_empty() && shown.contains(n));
                    prop_assert!(named, "mutations {:?} touched `{}`, but the error does not name it:\n{}", muts, key, shown);
                }
            }
        }
    }

    /// Random text in `command`, `args` and `env` values: the file loads exactly when every
    /// template is well formed, and expands exactly as the reference renderer says.
    #[test]
    fn templates_expand_as_the_reference_says(command in "[a-z{}_/ é]{1,10}", args in prop::collection::vec("[a-z{}_0-9]{0,10}|\\{(scenario|prefix|robot|nope)\\}", 0..4), per_robot in any::<bool>()) {
        let name = if per_robot { "agent-{robot}" } else { "world" };
        let for_each = per_robot.then_some(ForEach::Robot);
        let file = LaunchFile { supervisor: SupervisorSettings::default(), processes: vec![template(name, &command, args.clone(), for_each)] };
        let vars = run_vars();
        let ids = [3u32, 7];
        let lookup = |robot: Option<u32>| move |k: &str| if k == "robot" { robot.map(|r| r.to_string()) } else { run_vars().get(k).cloned() };
        let texts: Vec<&str> = std::iter::once(command.as_str()).chain(args.iter().map(String::as_str)).collect();
        let malformed = texts.iter().any(|t| reference_render(t, &|_| Some(String::new())) == Rendered::Malformed);
        let command_blank = command.trim().is_empty();
        match file.validate() {
            Ok(()) => prop_assert!(!malformed && !command_blank, "accepted a malformed template in {:?}", texts),
            Err(e) => {
                prop_assert!(malformed || command_blank, "refused well-formed templates {:?}: {}", texts, e);
                prop_assert!(e.to_string().contains("process[0]"), "{}", e);
                return Ok(());
            }
        }
        let robots: Vec<Option<u32>> = if per_robot { ids.iter().map(|&r| Some(r)).collect() } else { vec![None] };
        let expected: Vec<Vec<Rendered>> = robots.iter().map(|&r| texts.iter().map(|t| reference_render(t, &lookup(r))).collect()).collect();
        match file.expand(&vars, &ids) {
            Ok(specs) => {
                prop_assert_eq!(specs.len(), robots.len());
                for (spec, want) in specs.iter().zip(&expected) {
                    let got: Vec<Rendered> = std::iter::once(&spec.command).chain(&spec.args).map(|s| Rendered::Text(s.clone())).collect();
                    prop_assert_eq!(&got, want);
                }
            }
            Err(LaunchError::UnknownPlaceholder { placeholder, field, .. }) => {
                let first_missing = expected.iter().flatten().find_map(|r| if let Rendered::Missing(n) = r { Some(n.clone()) } else { None });
                prop_assert_eq!(Some(placeholder), first_missing);
                prop_assert!(field.starts_with("process[0]"), "{}", field);
            }
            Err(e) => prop_assert!(false, "unexpected {e}"),
        }
    }

    /// Process names: accepted exactly when the rendered name is `[A-Za-z0-9_-]+`.
    #[test]
    fn process_names_are_checked(name in "[a-zA-Z0-9_\\-{}./ ]{0,12}") {
        let file = LaunchFile { supervisor: SupervisorSettings::default(), processes: vec![template(&name, "process_sim", vec![], None)] };
        let plain = !name.is_empty() && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        match file.validate() {
            Ok(()) => prop_assert!(plain, "accepted name {:?}", name),
            Err(e) => {
                prop_assert!(!plain, "refused plain name {:?}: {}", name, e);
                prop_assert!(e.to_string().contains(".name"), "{}", e);
            }
        }
    }

    /// Durations: NaN, infinities, negatives, zero where it must be positive and values beyond
    /// `Duration` are refused naming the field.
    #[test]
    fn durations_are_checked(value in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(-1.0), Just(0.0), Just(1e-12), Just(1e300), Just(1e20), 0.0f64..100.0], which in 0usize..6) {
        let mut t = template("world", "process_sim", vec![], None);
        let mut supervisor = SupervisorSettings::default();
        let field = match which {
            0 => { supervisor.grace_period_s = value; "grace_period_s" }
            1 => { supervisor.readiness_timeout_s = value; "readiness_timeout_s" }
            2 => { t.restart_window_s = value; "restart_window_s" }
            3 => { t.backoff_max_s = value; t.backoff_initial_s = 0.0; "backoff_max_s" }
            4 => { t.liveness_timeout_s = Some(value); "liveness_timeout_s" }
            _ => { supervisor.robot_lost_grace_s = Some(value); "robot_lost_grace_s" }
        };
        let positive = matches!(which, 1 | 2 | 4);
        let fits = value.is_finite() && value >= 0.0 && Duration::try_from_secs_f64(value).is_ok_and(|d| !positive || !d.is_zero());
        let file = LaunchFile { supervisor, processes: vec![t] };
        match file.validate() {
            Ok(()) => {
                prop_assert!(fits, "accepted {field} = {value}");
                check_expansion(&file)?;
            }
            Err(e) => {
                prop_assert!(!fits, "refused {field} = {value}: {e}");
                prop_assert!(e.to_string().contains(field), "{}", e);
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Command lines

/// The directory of the workspace binaries: this test runs from `<target>/<profile>/deps/`.
fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    exe.parent().and_then(Path::parent).expect("target/<profile>").to_path_buf()
}

fn binary(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(p.exists(), "{} is missing: build the workspace's binaries first (`cargo build --workspace --bins`)", p.display());
    p
}

/// Runs `program args` in its own process group with a time limit (the group is killed on
/// timeout); returns exit status and stderr.
fn run(program: &Path, args: &[&str], cwd: &Path) -> (Option<i32>, String) {
    let mut child = Command::new(program)
        .args(args)
        .current_dir(cwd)
        .env("OPENBLAS_NUM_THREADS", "1")
        .env_remove("RESMON_READY_FILE")
        .env_remove("RESMON_HEARTBEAT_FILE")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .expect("spawn");
    let deadline = Instant::now() + Duration::from_secs(60);
    while child.try_wait().expect("wait").is_none() {
        if Instant::now() > deadline {
            // SAFETY: plain syscall on the process group this test created.
            unsafe { libc::kill(-(child.id() as i32), libc::SIGKILL) };
            let _ = child.wait();
            panic!("{} {args:?} did not finish within 60 s", program.display());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().expect("output");
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
}

/// Asserts a clean refusal: a non-zero exit, no panic, and stderr naming every `expected` part.
fn refused(program: &Path, args: &[&str], cwd: &Path, expected: &[&str]) {
    let (code, stderr) = run(program, args, cwd);
    let what = format!("{} {args:?}", program.file_name().unwrap_or_default().to_string_lossy());
    assert!(!stderr.contains("panicked"), "{what} panicked:\n{stderr}");
    assert!(code.is_some_and(|c| c != 0), "{what} exited with {code:?}:\n{stderr}");
    // clap answers a missing subcommand with the usage and the list of commands.
    let usage_only = args.is_empty() && stderr.contains("Usage:");
    assert!(usage_only || stderr.lines().any(|l| l.to_lowercase().contains("error")), "{what}: no error line:\n{stderr}");
    for part in expected {
        assert!(stderr.contains(part), "{what}: stderr does not name `{part}`:\n{stderr}");
    }
}

/// Scratch files for the command-line cases: a valid scenario, malformed ones, a directory.
struct Files {
    dir: tempfile::TempDir,
}

impl Files {
    fn new() -> Self {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path();
        std::fs::write(p.join("paper.toml"), PAPER_SCENARIO).unwrap();
        std::fs::write(p.join("bad-field.toml"), PAPER_SCENARIO.replace("time_step = 0.033", "time_step = -1.0")).unwrap();
        std::fs::write(p.join("bad-type.toml"), PAPER_SCENARIO.replace("ticks = 1050", "ticks = \"many\"")).unwrap();
        std::fs::write(p.join("empty.toml"), "").unwrap();
        std::fs::write(p.join("binary.toml"), [0xff, 0xfe, 0x00, 0x9c, b'[', 0x80]).unwrap();
        std::fs::write(p.join("bad-launch.toml"), PAPER_LAUNCH.replace("restart = \"on-failure\"", "restart = \"sometimes\"")).unwrap();
        std::fs::write(p.join("bad-instance.json"), "{\"a\": [[1, 2], [3]]").unwrap();
        std::fs::create_dir(p.join("a-directory.toml")).unwrap();
        std::fs::create_dir(p.join("run")).unwrap();
        Self { dir }
    }
    fn path(&self, name: &str) -> String {
        self.dir.path().join(name).display().to_string()
    }
}

#[test]
fn resmon_refuses_bad_command_lines_cleanly() {
    let resmon = Path::new(env!("CARGO_BIN_EXE_resmon"));
    let f = Files::new();
    let cwd = f.dir.path();
    let out = f.path("out");
    let (missing, dir, bad_field, bad_type, empty, binary_file) = (f.path("missing.toml"), f.path("a-directory.toml"), f.path("bad-field.toml"), f.path("bad-type.toml"), f.path("empty.toml"), f.path("binary.toml"));
    let (bad_launch, bad_instance) = (f.path("bad-launch.toml"), f.path("bad-instance.json"));
    let cases: Vec<(Vec<&str>, Vec<&str>)> = vec![
        (vec![], vec!["Usage"]),
        (vec!["frobnicate"], vec!["frobnicate"]),
        (vec!["model", "--bogus"], vec!["--bogus"]),
        (vec!["model", &missing], vec!["missing.toml", "cannot read"]),
        (vec!["model", &dir], vec!["a-directory.toml", "cannot read"]),
        (vec!["model", &bad_field], vec!["team.time_step", "must be positive"]),
        (vec!["model", &bad_type], vec!["ticks"]),
        (vec!["model", &empty], vec!["missing field"]),
        (vec!["model", &binary_file], vec!["binary.toml", "UTF-8"]),
        (vec!["plan"], vec!["required", "<INSTANCE>"]),
        (vec!["plan", "--scenario", "paper", "--after-failures", "abc"], vec!["--after-failures", "abc"]),
        (vec!["plan", "--scenario", "paper", "--after-failures", "-1"], vec!["-1"]),
        (vec!["plan", "--scenario", "paper", "--after-failures", "0"], vec!["--after-failures must be in 1..=6"]),
        (vec!["plan", "--scenario", "paper", "--after-failures", "99"], vec!["got 99"]),
        (vec!["plan", "--scenario", "paper", "--after-failures", "1", "--policy", "nope"], vec!["nope"]),
        (vec!["plan", "--scenario", "paper", "--after-failures", "1", "--budget", "many"], vec!["--budget"]),
        (vec!["plan", "--scenario", &dir, "--after-failures", "1"], vec!["a-directory.toml"]),
        (vec!["plan", &missing], vec!["missing.toml"]),
        (vec!["plan", &bad_instance], vec!["bad-instance.json"]),
        (vec!["run", &missing, "--out", &out], vec!["missing.toml"]),
        (vec!["run", &dir, "--out", &out], vec!["a-directory.toml"]),
        (vec!["run", &bad_field, "--out", &out], vec!["team.time_step"]),
        (vec!["run", "--mode", "warp"], vec!["warp"]),
        (vec!["run", "--launch", &missing, "--out", &out], vec!["missing.toml"]),
        (vec!["run", "--launch", &bad_launch, "--out", &out], vec!["sometimes"]),
        (vec!["run", "--launch", &dir, "--out", &out], vec!["a-directory.toml"]),
        (vec!["run", "--prefix", "bad/prefix", "--out", &out], vec!["/"]),
        (vec!["run", "--prefix", "", "--out", &out], vec!["prefix"]),
        (vec!["study", "tolerance", "--sequences", "abc"], vec!["--sequences"]),
        (vec!["study", "tolerance", "--policies", "exact,nope", "--out", &out], vec!["nope"]),
        (vec!["study", "tolerance", "--scenario", &missing, "--out", &out], vec!["missing.toml"]),
        (vec!["study", "tolerance", "--sequences", "0", "--out", &out], vec!["at least 1"]),
        (vec!["study", "density", "--densities", "nan", "--out", &out], vec!["density"]),
        (vec!["study", "density", "--densities", "-1", "--out", &out], vec!["-1"]),
        (vec!["study", "density", "--densities", "100", "--out", &out], vec!["density 100"]),
        (vec!["study", "density", "--densities", "x", "--out", &out], vec!["x"]),
        (vec!["bench", "loop", "--robots", "1", "--out", &out], vec!["--robots 1"]),
        (vec!["bench", "loop", "--robots", "999", "--out", &out], vec!["--robots 999"]),
        (vec!["bench", "loop", "--ticks", "0", "--out", &out], vec!["--ticks"]),
        (vec!["bench", "loop", "--ticks", "18446744073709551616", "--out", &out], vec!["--ticks"]),
        // Passes clap, then the generated scenario refuses ticks TOML cannot hold.
        (vec!["bench", "loop", "--robots", "9", "--ticks", "18446744073709551615", "--out", &out], vec!["team.ticks"]),
        (vec!["bench", "ipc", "--iterations", "0", "--out", &out], vec!["--iterations"]),
        (vec!["bench", "ipc", "--iterations", "-5"], vec!["-5"]),
    ];
    for (args, expected) in &cases {
        refused(resmon, args, cwd, expected);
    }
}

/// Shared-memory files of a prefix, removed on drop (also when an assertion fails).
struct PrefixFiles(String);

impl Drop for PrefixFiles {
    fn drop(&mut self) {
        runner::files::remove_run_files(&self.0);
    }
}

fn unique_prefix(tag: &str) -> String {
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.subsec_nanos()).unwrap_or(0);
    format!("lf{tag}{}x{nanos}", std::process::id())
}

#[test]
fn process_binaries_refuse_bad_arguments_cleanly() {
    let f = Files::new();
    let cwd = f.dir.path();
    let run_dir = f.path("run");
    let (paper, missing, dir, bad_field, bad_type) = (f.path("paper.toml"), f.path("missing.toml"), f.path("a-directory.toml"), f.path("bad-field.toml"), f.path("bad-type.toml"));
    let long_prefix = "p".repeat(300);
    for name in ["process_sim", "robot_agent", "base_station"] {
        let program = binary(name);
        let robot: &[&str] = if name == "robot_agent" { &["--robot", "1"] } else { &[] };
        let with = |rest: &[&str]| -> Vec<String> { robot.iter().chain(rest).map(|s| s.to_string()).collect() };
        let prefix = unique_prefix(&name[..2]);
        let _cleanup = PrefixFiles(prefix.clone());
        let common = ["--run-dir", run_dir.as_str(), "--prefix", prefix.as_str()];
        let mut cases: Vec<(Vec<String>, Vec<&str>)> = vec![
            (vec![], vec!["--scenario"]),
            (with(&["--scenario", &paper, "--run-dir", &run_dir]), vec!["--prefix"]),
            (with(&["--scenario", &missing, "--run-dir", &run_dir, "--prefix", &prefix]), vec!["missing.toml", "cannot read"]),
            (with(&["--scenario", &dir, "--run-dir", &run_dir, "--prefix", &prefix]), vec!["a-directory.toml"]),
            (with(&["--scenario", &bad_field, "--run-dir", &run_dir, "--prefix", &prefix]), vec!["team.time_step"]),
            (with(&["--scenario", &bad_type, "--run-dir", &run_dir, "--prefix", &prefix]), vec!["ticks"]),
            (with(&["--scenario", &paper, "--run-dir", &run_dir, "--prefix", "bad/prefix"]), vec!["prefix", "/"]),
            (with(&["--scenario", &paper, "--run-dir", &run_dir, "--prefix", "two words"]), vec!["prefix"]),
            (with(&["--scenario", &paper, "--run-dir", &run_dir, "--prefix", ""]), vec!["prefix"]),
            (with(&["--scenario", &paper, "--run-dir", &run_dir, "--prefix", &long_prefix]), vec!["prefix"]),
            (with(&["--scenario", &paper, "--mode", "warp"]), vec!["warp"]),
            (with(&["--scenario", &paper, "--deadline-ms", "soon"]), vec!["--deadline-ms"]),
            (with(&["--scenario", &paper, "--deadline-ms", "18446744073709551615"]), vec!["--deadline-ms"]),
            (with(&["--scenario", &paper, "--spin-us", "10001"]), vec!["--spin-us", "10001"]),
            (with(&["--scenario", &paper, "--spin-us", "-5"]), vec!["-5"]),
            (with(&["--scenario", &paper, "--bogus"]), vec!["--bogus"]),
        ];
        match name {
            "robot_agent" => {
                let rest: Vec<String> = ["--scenario", paper.as_str()].iter().chain(&common).map(|s| s.to_string()).collect();
                for (id, message) in [("0", "--robot 0 is not in the scenario's team 1..=9"), ("10", "--robot 10 is not in the scenario's team"), ("999", "--robot 999")] {
                    cases.push((["--robot", id].iter().map(|s| s.to_string()).chain(rest.clone()).collect(), vec![message]));
                }
                cases.push((["--robot", "-1"].iter().map(|s| s.to_string()).chain(rest.clone()).collect(), vec!["-1"]));
                cases.push((["--robot", "one"].iter().map(|s| s.to_string()).chain(rest.clone()).collect(), vec!["one"]));
                cases.push((rest.clone(), vec!["--robot"]));
            }
            "base_station" => {
                let base: Vec<String> = ["--scenario", paper.as_str()].iter().chain(&common).map(|s| s.to_string()).collect();
                // clap takes "-1" for a flag and names it; the others reach the range check.
                for (grace, named) in [("nan", "--robot-lost-grace-s"), ("-1", "'-1'"), ("0", "--robot-lost-grace-s"), ("inf", "--robot-lost-grace-s"), ("1e30", "--robot-lost-grace-s")] {
                    cases.push((base.iter().cloned().chain(["--robot-lost-grace-s".into(), grace.into()]).collect(), vec![named]));
                }
                cases.push((base.iter().cloned().chain(["--policy".into(), "bogus".into()]).collect(), vec!["bogus"]));
            }
            _ => {
                let base: Vec<String> = ["--scenario", paper.as_str()].iter().chain(&common).map(|s| s.to_string()).collect();
                for (timeout, named) in [("18446744073709551615", "--startup-timeout-s"), ("0", "--startup-timeout-s"), ("-3", "'-3'")] {
                    cases.push((base.iter().cloned().chain(["--startup-timeout-s".into(), timeout.into()]).collect(), vec![named]));
                }
            }
        }
        for (args, expected) in &cases {
            let args: Vec<&str> = args.iter().map(String::as_str).collect();
            refused(&program, &args, cwd, expected);
        }
        // A refused start leaves nothing behind in shared memory.
        let left = runner::files::run_files(&prefix);
        assert!(left.is_empty(), "{name} left {left:?}");
    }
}
