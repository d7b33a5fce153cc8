//! Finding and signalling a run's processes from outside (chaos runs, tests), and the files a
//! run leaves in shared memory.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// Pids of the processes whose command line contains every one of `args` as whole arguments,
/// in order of appearance (e.g. `["--robot", "3"]` plus the run's prefix).
pub fn pids_with_args(args: &[&str]) -> Vec<i32> {
    let Ok(entries) = std::fs::read_dir("/proc") else { return Vec::new() };
    let mut pids: Vec<i32> = entries
        .flatten()
        .filter_map(|e| e.file_name().to_string_lossy().parse::<i32>().ok())
        .filter(|pid| {
            let Ok(raw) = std::fs::read(format!("/proc/{pid}/cmdline")) else { return false };
            let argv: Vec<&[u8]> = raw.split(|b| *b == 0).collect();
            args.iter().all(|needle| {
                let parts: Vec<&str> = needle.split(' ').collect();
                argv.windows(parts.len()).any(|w| w.iter().zip(&parts).all(|(a, p)| *a == p.as_bytes()))
            })
        })
        .filter(|&pid| pid_alive(pid))
        .collect();
    pids.sort();
    pids
}

/// Whether a process exists and is not a zombie.
pub fn pid_alive(pid: i32) -> bool {
    // SAFETY: signal 0 only checks for existence.
    let exists = unsafe { libc::kill(pid, 0) == 0 };
    exists
        && !std::fs::read_to_string(format!("/proc/{pid}/stat"))
            .map(|s| s.rsplit(')').next().is_some_and(|rest| rest.trim_start().starts_with('Z')))
            .unwrap_or(true)
}

/// Sends `signal` to a process.
pub fn send_signal(pid: i32, signal: i32) -> bool {
    // SAFETY: plain syscall.
    unsafe { libc::kill(pid, signal) == 0 }
}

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
}

impl RunChild {
    /// Starts `RESMON run <args> --out OUT --prefix PREFIX --quiet` with extra environment.
    pub fn start(resmon: &Path, out: &Path, prefix: &str, args: &[&str], env: &[(&str, &str)]) -> std::io::Result<Self> {
        let mut cmd = Command::new(resmon);
        cmd.arg("run").args(args).arg("--out").arg(out).arg("--prefix").arg(prefix).arg("--quiet");
        cmd.env("OPENBLAS_NUM_THREADS", "1").envs(env.iter().copied()).stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped()).process_group(0);
        let child = cmd.spawn()?;
        Ok(Self { child: Some(child), prefix: prefix.to_string(), out: out.to_path_buf() })
    }

    pub fn pid(&self) -> u32 {
        self.child.as_ref().map(|c| c.id()).unwrap_or(0)
    }

    /// Whether the run has ended (or was already waited for).
    pub fn has_exited(&mut self) -> bool {
        self.child.as_mut().is_none_or(|c| matches!(c.try_wait(), Ok(Some(_))))
    }

    /// Waits for the run to end (killing its group after `timeout`); returns status, stdout,
    /// stderr.
    pub fn wait(&mut self, timeout: Duration) -> std::io::Result<(ExitStatus, String, String)> {
        let mut child = self.child.take().ok_or_else(|| std::io::Error::other("the run was already waited for"))?;
        let deadline = Instant::now() + timeout;
        while !matches!(child.try_wait(), Ok(Some(_))) {
            if Instant::now() >= deadline {
                kill_group(child.id());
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

    #[test]
    fn finds_a_child_by_its_arguments() {
        let mut child = std::process::Command::new("sleep").arg("30.123").spawn().unwrap();
        let pid = child.id() as i32;
        // The new image's command line appears once exec has completed, which spawn does not
        // always wait for here: poll for it.
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
        while pids_with_args(&["30.123"]).is_empty() && std::time::Instant::now() < deadline {
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        assert_eq!(pids_with_args(&["30.123"]), vec![pid]);
        assert!(pids_with_args(&["30.123", "--robot 9"]).is_empty());
        assert!(send_signal(pid, libc::SIGKILL));
        child.wait().unwrap();
        assert!(!pid_alive(pid));
    }
}
