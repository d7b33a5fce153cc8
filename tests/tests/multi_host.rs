//! The paper experiment across hosts: `resmon run --hosts` with the base station, world and
//! recorder on one simulated host and the nine agents on two others (network namespaces joined
//! by iceoryx2's zenoh link tunnel) gives the single-host run's decisions and time series.
//! Needs root (network namespaces) and iproute2, which scripts/setup-system.sh installs.

mod common;

use runner::files::RunChild;
use resmon_tests::{binary, unique_prefix, ResmonRun, SweepNamespacesOnDrop};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root").to_path_buf()
}

fn layout() -> String {
    workspace().join("deploy/runner/launch/hosts-paper.toml").display().to_string()
}

#[test]
fn the_paper_run_across_three_hosts_matches_the_single_host_run() {
    let _sweep = SweepNamespacesOnDrop;
    let dir = tempfile::tempdir().unwrap();
    let (single, hosts) = (dir.path().join("single"), dir.path().join("hosts"));
    let layout = layout();
    let mut spread = RunChild::start(&binary("resmon"), &hosts, &unique_prefix("h"), &["--hosts", &layout], &[]).expect("resmon starts");
    let mut local = ResmonRun::start(&single, &[]);
    let (status, stdout, stderr) = local.wait(Duration::from_secs(900));
    assert!(status.success(), "single-host run failed:\n{stdout}\n{stderr}");
    let pid = spread.pid();
    let (status, stdout, stderr) = spread.wait(Duration::from_secs(1200)).expect("output");
    let log = |name: &str| std::fs::read_to_string(hosts.join(supervisor::supervisor::LOG_DIR).join(name)).unwrap_or_default();
    assert!(status.success(), "multi-host run failed:\n{stdout}\n{stderr}\nhost base:\n{}\nhost team-a:\n{}", log("host-base.log"), log("host-team-a.log"));
    assert!(stdout.contains("team OHO at the end: yes"), "{stdout}");

    // Same decisions, same estimates, tick by tick: lockstep keeps its determinism across hosts.
    let (a, b) = (common::read_json(&single.join("summary.json")), common::read_json(&hosts.join("summary.json")));
    assert_eq!(common::without_timings(b.clone()), common::without_timings(a));
    assert_eq!(b["faults"].as_array().map(Vec::len), Some(6));
    assert_eq!(b["deadline_misses"], 0, "no tick waited out its deadline");
    assert_eq!(std::fs::read(hosts.join("timeseries.csv")).unwrap(), std::fs::read(single.join("timeseries.csv")).unwrap());

    // Each host ran its share in its own domain, beside its own tunnel.
    let agents = |ids: std::ops::RangeInclusive<u32>| ids.map(|i| format!("agent-{i}")).collect::<Vec<_>>();
    let shares = [("base", vec!["world".to_string(), "recorder".into(), "base_station".into()]), ("team-a", agents(1..=5)), ("team-b", agents(6..=9))];
    for (host, processes) in shares {
        assert!(hosts.join(format!("hosts/{host}/config/iceoryx2.toml")).is_file(), "{host}'s tunnel config");
        let tunnel_log = log(&format!("tunnel-{host}.log"));
        assert!(tunnel_log.contains("resmon_tunnel: started"), "tunnel of {host}:\n{tunnel_log}");
        assert!(!tunnel_log.contains("failed"), "tunnel of {host}:\n{tunnel_log}");
        for p in processes {
            let text = log(&format!("{p}.log"));
            assert!(text.contains(&format!("--domain {}-{host}", spread.prefix)) && text.contains("--qos bridged"), "{p} on {host}:\n{text}");
        }
    }
    assert_eq!(hosts::netns::leftovers_of(pid), Vec::<String>::new(), "the run removed its namespaces and host directories");
}

#[test]
fn without_the_rights_to_make_namespaces_the_run_says_so_and_stops() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    // Root without CAP_SYS_ADMIN and CAP_NET_ADMIN, as in a restricted container.
    let result = Command::new("setpriv")
        .args(["--bounding-set", "-sys_admin,-net_admin", "--inh-caps", "-sys_admin,-net_admin", "--"])
        .arg(binary("resmon"))
        .args(["run", "--hosts", &layout(), "--quiet", "--prefix", &unique_prefix("n"), "--out"])
        .arg(&out)
        .output()
        .expect("setpriv runs");
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(!result.status.success());
    assert!(stderr.contains("`resmon run --hosts` simulates each host as a Linux network namespace, which cannot be set up here"), "{stderr}");
    assert!(stderr.contains("CAP_SYS_ADMIN"), "{stderr}");
    assert!(!out.join("data").exists(), "nothing started");
}

#[test]
fn a_fault_script_that_names_no_host_of_the_layout_is_refused_before_anything_starts() {
    let dir = tempfile::tempdir().unwrap();
    let (script, out) = (dir.path().join("faults.json"), dir.path().join("run"));
    std::fs::write(&script, r#"{"host": "team-z", "at_tick": 10, "steps": [{"after_ms": 0, "action": "link-down"}, {"after_ms": 500, "action": "link-up"}]}"#).unwrap();
    let result = Command::new(binary("resmon"))
        .args(["run", "--hosts", &layout(), "--quiet", "--prefix", &unique_prefix("f"), "--faults"])
        .arg(&script)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("resmon runs");
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(!result.status.success());
    assert!(stderr.contains("the fault script names host `team-z`, which is not in the layout (hosts: base, team-a, team-b)"), "{stderr}");
    assert!(!out.join("data").exists(), "nothing started");
    // Without --hosts there is nothing to play it on.
    let result = Command::new(binary("resmon")).args(["run", "--quiet", "--faults"]).arg(&script).output().expect("resmon runs");
    assert!(!result.status.success());
    assert!(String::from_utf8_lossy(&result.stderr).contains("--hosts"), "{}", String::from_utf8_lossy(&result.stderr));
}
