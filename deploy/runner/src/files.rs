//! The files a run leaves in shared memory, and a `resmon run` child that removes them.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};
use supervisor::procs::send_signal;

/// Files of a run prefix in shared memory and the iceoryx2 directory.
pub fn run_files(prefix: &str) -> Vec<PathBuf> {
    let Ok(file_prefix) = ipc_types::iceoryx2_file_prefix(prefix) else { return Vec::new() };
    let mut found = Vec::new();
    for dir in [Path::new("/dev/shm"), Path::new("/tmp/iceoryx2")] {
        collect(dir, &file_prefix, &mut found);
    }
    found
}

fn collect(dir: &Path, prefix: &str, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            collect(&p, prefix, out);
        } else if e.file_name().to_string_lossy().starts_with(prefix) {
            out.push(p);
        }
    }
}

/// Removes the run's files; returns how many.
pub fn remove_run_files(prefix: &str) -> usize {
    run_files(prefix).into_iter().filter(|p| std::fs::remove_file(p).is_ok()).count()
}

/// A `resmon run` child in its own process group, under its own service prefix. Dropping it
/// kills the group and removes the run's shared-memory files, so a failing test or chaos run
/// leaves nothing behind.
pub struct RunChild {
    child: Option<Child>,
    pub prefix: String,
    pub out: PathBuf,
    killed_on_timeout: bool,
}

impl RunChild {
    /// Starts `RESMON run <args> --out OUT --prefix PREFIX --quiet` with extra environment.
    pub fn start(resmon: &Path, out: &Path, prefix: &str, args: &[&str], env: &[(&str, &str)]) -> std::io::Result<Self> {
        let mut cmd = Command::new(resmon);
        cmd.arg("run").args(args).arg("--out").arg(out).arg("--prefix").arg(prefix).arg("--quiet");
        cmd.env("OPENBLAS_NUM_THREADS", "1").envs(env.iter().copied()).stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped()).process_group(0);
        let child = cmd.spawn()?;
        Ok(Self { child: Some(child), prefix: prefix.to_string(), out: out.to_path_buf(), killed_on_timeout: false })
    }

    pub fn pid(&self) -> u32 {
        self.child.as_ref().map(|c| c.id()).unwrap_or(0)
    }

    /// Whether the run has ended (or was already waited for).
    pub fn has_exited(&mut self) -> bool {
        self.child.as_mut().is_none_or(|c| matches!(c.try_wait(), Ok(Some(_))))
    }

    /// Whether [`RunChild::wait`] had to kill the run on its timeout.
    pub fn killed_on_timeout(&self) -> bool {
        self.killed_on_timeout
    }

    /// Waits for the run to end (killing its group after `timeout`); returns status, stdout,
    /// stderr.
    pub fn wait(&mut self, timeout: Duration) -> std::io::Result<(ExitStatus, String, String)> {
        let mut child = self.child.take().ok_or_else(|| std::io::Error::other("the run was already waited for"))?;
        let deadline = Instant::now() + timeout;
        while !matches!(child.try_wait(), Ok(Some(_))) {
            if Instant::now() >= deadline {
                kill_group(child.id());
                self.killed_on_timeout = true;
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let out = child.wait_with_output()?;
        Ok((out.status, String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into()))
    }
}

/// SIGKILL to the process group `pid` leads.
fn kill_group(pid: u32) {
    send_signal(-(pid as i32), libc::SIGKILL);
}

impl Drop for RunChild {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            kill_group(child.id());
            let _ = child.wait();
        }
        remove_run_files(&self.prefix);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    /// A stand-in for `resmon` that ignores its arguments and runs `body`.
    fn fake_resmon(dir: &Path, name: &str, body: &str) -> PathBuf {
        let path = dir.join(name);
        std::fs::write(&path, format!("#!/bin/sh\n{body}\n")).unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
        path
    }

    #[test]
    fn a_run_killed_on_its_timeout_says_so_and_one_that_ends_by_itself_does_not() {
        let dir = tempfile::tempdir().unwrap();
        let (hangs, fails) = (fake_resmon(dir.path(), "hangs", "sleep 30"), fake_resmon(dir.path(), "fails", "exit 3"));
        let mut child = RunChild::start(&hangs, dir.path(), "rsm_test_timeout", &[], &[]).unwrap();
        let (status, _, _) = child.wait(Duration::from_millis(200)).unwrap();
        assert!(!status.success() && child.killed_on_timeout(), "{status}");
        let mut child = RunChild::start(&fails, dir.path(), "rsm_test_exit", &[], &[]).unwrap();
        let (status, _, _) = child.wait(Duration::from_secs(30)).unwrap();
        assert_eq!(status.code(), Some(3));
        assert!(!child.killed_on_timeout());
    }
}
