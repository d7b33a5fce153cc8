//! A release build of the whole workspace (the tunnel, the benchmarks) reuses what
//! `scripts/main.sh` built only if cargo resolves the same features for every dependency in both
//! selections; the workspace-hack crate (cargo-hakari) makes it so. A dependency change without
//! `cargo hakari generate` shows up here as a crate whose features differ between the two.

use std::collections::BTreeSet;
use std::path::Path;
use std::process::Command;

/// The packages `scripts/main.sh` builds.
const MAIN_JOB_PACKAGES: [&str; 5] = ["deploy", "process_sim", "robot_agent", "base_station", "recorder"];

fn resolved(selection: &[&str], edges: &str) -> BTreeSet<String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .current_dir(root)
        .args(["tree", "--locked", "--offline", "--prefix", "none", "-f", "{p} {f}", "-e", edges])
        .args(selection)
        .output()
        .expect("cargo tree runs");
    assert!(out.status.success(), "cargo tree failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).expect("utf-8").lines().map(|l| l.trim_end_matches(" (*)").to_string()).collect()
}

#[test]
fn the_main_job_resolves_the_features_of_the_test_build() {
    let main_job: Vec<String> = MAIN_JOB_PACKAGES.iter().flat_map(|p| ["-p".to_string(), p.to_string()]).collect();
    let main_job: Vec<&str> = main_job.iter().map(String::as_str).collect();
    let built_by_main = resolved(&main_job, "normal,build");
    let built_by_tests = resolved(&["--workspace"], "normal,build,dev");
    let differing: Vec<&String> = built_by_main.iter().filter(|l| !built_by_tests.contains(*l)).collect();
    assert!(
        differing.is_empty(),
        "these crates get other features in scripts/main.sh than in a workspace build, which would rebuild them (run `cargo hakari generate`):\n{differing:#?}"
    );
    assert!(built_by_main.iter().any(|l| l.starts_with("workspace-hack ")), "the main job builds the workspace-hack crate");
}
