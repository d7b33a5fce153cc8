//! Launch files: parsing, template expansion, the shipped paper launch file and every
//! validation error.

use std::collections::BTreeMap;
use std::time::Duration;

use supervisor::launch::{ForEach, LaunchError, LaunchFile, RestartPolicy};

fn paper_path() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../runner/launch/paper.toml")
}

fn vars(pairs: &[(&str, &str)]) -> BTreeMap<String, String> {
    pairs
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
}

fn paper_vars() -> BTreeMap<String, String> {
    vars(&[
        ("scenario", "s.toml"),
        ("run_dir", "/tmp/run"),
        ("prefix", "px"),
        ("mode", "live"),
        ("robot_lost_grace_s", "3"),
        ("policy", "exact"),
    ])
}

/// One process with `extra` lines appended to its table.
fn one_process(extra: &str) -> String {
    format!("[[process]]\nname = \"p\"\ncommand = \"/bin/true\"\n{extra}\n")
}

fn error(text: &str) -> String {
    LaunchFile::from_toml_str(text)
        .expect_err("the launch file is invalid")
        .to_string()
}

fn assert_error(text: &str, fragments: &[&str]) {
    let message = error(text);
    for fragment in fragments {
        assert!(
            message.contains(fragment),
            "error `{message}` lacks `{fragment}`"
        );
    }
}

#[test]
fn the_paper_launch_file_starts_world_recorder_agents_then_base_station() {
    let launch = LaunchFile::load(paper_path()).unwrap();
    assert_eq!(launch.supervisor.robot_lost_grace_s, Some(3.0));
    assert_eq!(
        launch.supervisor.grace_period().unwrap(),
        Duration::from_secs(2)
    );
    let specs = launch.expand(&paper_vars(), &[1, 2, 3]).unwrap();
    let names: Vec<&str> = specs.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(
        names,
        vec!["world", "recorder", "agent-1", "agent-2", "agent-3", "base_station"]
    );

    let common = [
        "--scenario",
        "s.toml",
        "--run-dir",
        "/tmp/run",
        "--prefix",
        "px",
        "--mode",
        "live",
    ];
    assert_eq!(specs[0].command, "process_sim");
    assert_eq!(specs[0].args, common);
    assert_eq!((specs[1].command.as_str(), &specs[1].args[..]), ("recorder", &common.map(String::from)[..]));
    assert_eq!(specs[5].command, "base_station");
    let mut base_args: Vec<&str> = common.to_vec();
    base_args.extend(["--policy", "exact", "--robot-lost-grace-s", "3"]);
    assert_eq!(specs[5].args, base_args);
    for (spec, robot) in specs[2..5].iter().zip(1u32..) {
        assert_eq!(spec.command, "robot_agent");
        assert_eq!(spec.robot, Some(robot));
        let mut expected = vec!["--robot".to_string(), robot.to_string()];
        expected.extend(common.iter().map(|s| s.to_string()));
        assert_eq!(spec.args, expected);
    }

    assert_eq!(specs[0].restart, RestartPolicy::Never);
    assert!(specs[0].critical);
    // The recorder: never restarted (a restart would start run.mcap anew) and not critical.
    assert_eq!(specs[1].restart, RestartPolicy::Never);
    assert!(!specs[1].critical);
    for spec in &specs[2..] {
        assert_eq!(spec.restart, RestartPolicy::OnFailure);
        assert_eq!(
            (spec.max_restarts, spec.restart_window),
            (3, Duration::from_secs(30))
        );
    }
    assert!(specs[2..5].iter().all(|s| !s.critical));
    // The world is not watched for heartbeats; the recorder, agents and the base station are.
    assert_eq!(specs[0].liveness_timeout, None);
    assert!(
        specs[1..]
            .iter()
            .all(|s| s.liveness_timeout == Some(Duration::from_secs(10)))
    );
    assert!(specs[5].critical);
    assert!(
        specs
            .iter()
            .all(|s| s.readiness_timeout == Duration::from_secs(10) && s.wait_ready)
    );
}

#[test]
fn defaults_overrides_and_escaped_braces() {
    let text = r#"
        [supervisor]
        readiness_timeout_s = 4.0
        [[process]]
        name = "plain"
        command = "/bin/sh"
        args = ["-c", "echo ${{HOME}} {{literal}} {x}"]
        [[process]]
        name = "tuned-{robot}"
        for_each = "robot"
        command = "{bin}/agent"
        restart = "always"
        max_restarts = 0
        restart_window_s = 5.0
        backoff_initial_s = 0.0
        backoff_max_s = 1.5
        readiness_timeout_s = 1.0
        liveness_timeout_s = 0.5
        wait_ready = false
        critical = true
        env = { ROBOT = "r{robot}" }
    "#;
    let launch = LaunchFile::from_toml_str(text).unwrap();
    assert_eq!(launch.processes[1].for_each, Some(ForEach::Robot));
    let specs = launch
        .expand(&vars(&[("x", "X"), ("bin", "/opt")]), &[7])
        .unwrap();
    let plain = &specs[0];
    assert_eq!(plain.args, vec!["-c", "echo ${HOME} {literal} X"]);
    assert_eq!(plain.restart, RestartPolicy::Never);
    assert_eq!(plain.readiness_timeout, Duration::from_secs(4));
    assert_eq!(plain.liveness_timeout, None);
    assert_eq!(
        (
            plain.max_restarts,
            plain.wait_ready,
            plain.critical,
            plain.robot
        ),
        (3, true, true, None)
    );
    assert_eq!(plain.backoff_initial, Duration::from_millis(100));
    assert_eq!(plain.backoff_max, Duration::from_secs(2));

    let tuned = &specs[1];
    assert_eq!(tuned.name, "tuned-7");
    assert_eq!(tuned.command, "/opt/agent");
    assert_eq!(tuned.env.get("ROBOT").map(String::as_str), Some("r7"));
    assert_eq!(
        (tuned.restart, tuned.max_restarts),
        (RestartPolicy::Always, 0)
    );
    assert_eq!(tuned.restart_window, Duration::from_secs(5));
    assert_eq!(tuned.backoff_initial, Duration::ZERO);
    assert_eq!(tuned.readiness_timeout, Duration::from_secs(1));
    assert_eq!(tuned.liveness_timeout, Some(Duration::from_millis(500)));
    assert!(!tuned.wait_ready && tuned.critical);
}

#[test]
fn for_each_expands_in_the_given_robot_order_and_over_no_robots() {
    let text = r#"
        [[process]]
        name = "a-{robot}"
        for_each = "robot"
        command = "/bin/true"
        [[process]]
        name = "z"
        command = "/bin/true"
    "#;
    let launch = LaunchFile::from_toml_str(text).unwrap();
    let names = |ids: &[u32]| -> Vec<String> {
        launch
            .expand(&BTreeMap::new(), ids)
            .unwrap()
            .into_iter()
            .map(|s| s.name)
            .collect()
    };
    assert_eq!(names(&[3, 1, 2]), vec!["a-3", "a-1", "a-2", "z"]);
    assert_eq!(names(&[]), vec!["z"]);
    let duplicate_ids = launch
        .expand(&BTreeMap::new(), &[1, 1])
        .unwrap_err()
        .to_string();
    assert!(duplicate_ids.contains("robot id 1"), "{duplicate_ids}");
    let robot_var = launch
        .expand(&vars(&[("robot", "9")]), &[1])
        .unwrap_err()
        .to_string();
    assert!(robot_var.contains("`robot`"), "{robot_var}");
}

#[test]
fn an_unknown_placeholder_is_named_with_its_field() {
    let launch = LaunchFile::load(paper_path()).unwrap();
    let mut incomplete = paper_vars();
    incomplete.remove("prefix");
    let err = launch.expand(&incomplete, &[1]).unwrap_err();
    match &err {
        LaunchError::UnknownPlaceholder {
            field,
            placeholder,
            known,
        } => {
            assert_eq!(placeholder, "prefix");
            assert_eq!(field, "process[0] (world).args[5]");
            assert!(
                known.contains("{scenario}") && !known.contains("{prefix}"),
                "{known}"
            );
        }
        other => panic!("unexpected error {other}"),
    }
    assert!(err.to_string().contains("{prefix}"));

    let text = one_process(r#"args = ["{scenaro}"]"#);
    let err = LaunchFile::from_toml_str(&text)
        .unwrap()
        .expand(&vars(&[("scenario", "s")]), &[])
        .unwrap_err();
    assert!(
        err.to_string().contains("unknown placeholder `{scenaro}`"),
        "{err}"
    );
    assert!(err.to_string().contains("args[0]"), "{err}");
}

#[test]
fn robot_placeholder_rules_are_checked_on_load() {
    assert_error(
        "[[process]]\nname = \"agent\"\nfor_each = \"robot\"\ncommand = \"/bin/true\"\n",
        &["process[0] (agent).name", "{robot}"],
    );
    assert_error(
        "[[process]]\nname = \"agent-{robot}\"\ncommand = \"/bin/true\"\n",
        &["process[0] (agent-{robot}).name", "for_each"],
    );
    assert_error(
        "[[process]]\nname = \"agent-{mode}\"\ncommand = \"/bin/true\"\n",
        &["name", "{mode}"],
    );
    // `{robot}` in the args of a non-for_each process has no value at expansion.
    let launch = LaunchFile::from_toml_str(&one_process(r#"args = ["{robot}"]"#)).unwrap();
    let err = launch
        .expand(&BTreeMap::new(), &[1])
        .unwrap_err()
        .to_string();
    assert!(err.contains("unknown placeholder `{robot}`"), "{err}");
}

#[test]
fn duplicate_names_are_rejected_in_the_file_and_after_expansion() {
    let twice = format!("{}{}", one_process(""), one_process(""));
    assert_error(&twice, &["duplicate process name `p`"]);
    let clash = r#"
        [[process]]
        name = "agent-{robot}"
        for_each = "robot"
        command = "/bin/true"
        [[process]]
        name = "agent-2"
        command = "/bin/true"
    "#;
    let launch = LaunchFile::from_toml_str(clash).unwrap();
    assert!(launch.expand(&BTreeMap::new(), &[1]).is_ok());
    let err = launch
        .expand(&BTreeMap::new(), &[1, 2])
        .unwrap_err()
        .to_string();
    assert!(err.contains("duplicate process name `agent-2`"), "{err}");
}

#[test]
fn bad_values_are_rejected_naming_the_field() {
    assert_error(
        &one_process(r#"restart = "sometimes""#),
        &["restart", "sometimes", "on-failure"],
    );
    assert_error(
        &one_process(r#"for_each = "drone""#),
        &["for_each", "drone"],
    );
    assert_error(&one_process("max_restarts = -1"), &["max_restarts"]);
    assert_error(
        &one_process("colour = \"red\""),
        &["unknown field `colour`"],
    );
    assert_error(
        &format!("[supervisor]\nspeed = 1.0\n{}", one_process("")),
        &["unknown field `speed`"],
    );
    assert_error("[runner]\nx = 1\n", &["unknown field `runner`"]);
    assert_error("[supervisor]\n", &["no [[process]]"]);
    assert_error("[[process]]\nname = \"p\"\n", &["command"]);
    assert_error(
        &one_process("").replace("\"p\"", "\"has space\""),
        &["name", "has space"],
    );
    assert_error(
        &one_process("").replace("\"/bin/true\"", "\" \""),
        &["command", "empty"],
    );
    assert_error(
        &one_process(r#"args = ["{open"]"#),
        &["args[0]", "unclosed"],
    );
    assert_error(&one_process(r#"args = ["a}"]"#), &["args[0]", "unmatched"]);
    assert_error(
        &one_process(r#"env = { RESMON_READY_FILE = "x" }"#),
        &["env.RESMON_READY_FILE", "reserved"],
    );
    assert_error("[[process]]\nname = \"p\"\ncommand = 3\n", &["command"]);
}

#[test]
fn negative_zero_and_non_finite_durations_are_rejected() {
    let cases = [
        (
            "backoff_initial_s = -0.1",
            "process[0] (p).backoff_initial_s",
            ">= 0",
        ),
        (
            "backoff_max_s = -1.0",
            "process[0] (p).backoff_max_s",
            ">= 0",
        ),
        (
            "backoff_initial_s = 3.0",
            "process[0] (p).backoff_max_s",
            "backoff_initial_s",
        ),
        (
            "restart_window_s = 0.0",
            "process[0] (p).restart_window_s",
            "> 0",
        ),
        (
            "readiness_timeout_s = -2.0",
            "process[0] (p).readiness_timeout_s",
            "> 0",
        ),
        (
            "liveness_timeout_s = 0.0",
            "process[0] (p).liveness_timeout_s",
            "> 0",
        ),
        (
            "liveness_timeout_s = nan",
            "process[0] (p).liveness_timeout_s",
            "NaN",
        ),
        (
            "restart_window_s = inf",
            "process[0] (p).restart_window_s",
            "inf",
        ),
    ];
    for (line, field, hint) in cases {
        assert_error(&one_process(line), &[field, hint]);
    }
    for (line, field) in [
        ("grace_period_s = -1.0", "supervisor.grace_period_s"),
        (
            "readiness_timeout_s = 0.0",
            "supervisor.readiness_timeout_s",
        ),
        ("robot_lost_grace_s = -3.0", "supervisor.robot_lost_grace_s"),
    ] {
        assert_error(
            &format!("[supervisor]\n{line}\n{}", one_process("")),
            &[field],
        );
    }
}

#[test]
fn load_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.toml");
    let err = LaunchFile::load(&missing).unwrap_err().to_string();
    assert!(err.contains("missing.toml"), "{err}");
    let broken = dir.path().join("broken.toml");
    std::fs::write(&broken, one_process("restart = \"sometimes\"")).unwrap();
    let err = LaunchFile::load(&broken).unwrap_err().to_string();
    assert!(
        err.contains("broken.toml") && err.contains("sometimes"),
        "{err}"
    );
}
