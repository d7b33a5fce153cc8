//! Finding and signalling processes from outside (chaos runs, tests).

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

/// Pids of the live processes whose command line contains `text` anywhere (in one argument).
pub fn pids_mentioning(text: &str) -> Vec<i32> {
    let Ok(entries) = std::fs::read_dir("/proc") else { return Vec::new() };
    let needle = text.as_bytes();
    let mut pids: Vec<i32> = entries
        .flatten()
        .filter_map(|e| e.file_name().to_string_lossy().parse::<i32>().ok())
        .filter(|pid| std::fs::read(format!("/proc/{pid}/cmdline")).is_ok_and(|raw| raw.split(|b| *b == 0).any(|arg| arg.windows(needle.len().max(1)).any(|w| w == needle))))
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

/// The name of a process's executable (`/proc/PID/comm`, at most 15 bytes), `None` once it
/// ended.
pub fn process_name(pid: i32) -> Option<String> {
    std::fs::read_to_string(format!("/proc/{pid}/comm")).ok().map(|s| s.trim_end_matches('\n').to_string())
}

/// Sends `signal` to a process.
pub fn send_signal(pid: i32, signal: i32) -> bool {
    // SAFETY: plain syscall.
    unsafe { libc::kill(pid, signal) == 0 }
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
        assert_eq!(pids_mentioning("0.12"), vec![pid], "part of an argument");
        assert!(pids_mentioning("30.1234").is_empty());
        assert_eq!(process_name(pid).as_deref(), Some("sleep"));
        assert!(send_signal(pid, libc::SIGKILL));
        child.wait().unwrap();
        assert!(!pid_alive(pid));
        assert_eq!(process_name(pid), None, "reaped: no such process");
    }
}
