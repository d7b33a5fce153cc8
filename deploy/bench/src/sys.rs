//! Linux facts the benchmarks report or use: CPU placement and scheduling policy, the machine,
//! a monotonic clock shared by processes, per-process CPU time from /proc, and the shared memory
//! a run's files occupy.

use std::path::Path;

/// CLOCK_MONOTONIC in nanoseconds: one clock for every process of the machine, so a timestamp
/// taken in one process can be compared with one taken in another.
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes only the timespec we pass; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The CPUs the calling thread may run on (sched_getaffinity).
pub fn affinity() -> std::io::Result<Vec<usize>> {
    // SAFETY: cpu_set_t is plain data; sched_getaffinity writes at most size_of::<cpu_set_t>() bytes.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    if unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok((0..libc::CPU_SETSIZE as usize).filter(|&c| unsafe { libc::CPU_ISSET(c, &set) }).collect())
}

/// Restricts the calling thread (and children it starts afterwards) to `cpus` (sched_setaffinity).
pub fn set_affinity(cpus: &[usize]) -> std::io::Result<()> {
    // SAFETY: as above; CPU_SET only touches bits below CPU_SETSIZE, which we check.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &c in cpus {
        if c >= libc::CPU_SETSIZE as usize {
            return Err(std::io::Error::new(std::io::ErrorKind::InvalidInput, format!("CPU {c} is out of range")));
        }
        unsafe { libc::CPU_SET(c, &mut set) };
    }
    if unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// Compact CPU list, e.g. `0-1` or `0,2,5`.
pub fn cpu_list(cpus: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < cpus.len() {
        let start = cpus[i];
        let mut end = start;
        while i + 1 < cpus.len() && cpus[i + 1] == end + 1 {
            i += 1;
            end = cpus[i];
        }
        parts.push(if start == end { start.to_string() } else { format!("{start}-{end}") });
        i += 1;
    }
    parts.join(",")
}

/// The calling thread's scheduling policy and priority, e.g. `SCHED_OTHER nice 0` or `SCHED_FIFO 50`.
pub fn scheduling_policy() -> String {
    // SAFETY: plain syscalls on the calling thread; sched_param is written by the kernel.
    let policy = unsafe { libc::sched_getscheduler(0) };
    let mut param = libc::sched_param { sched_priority: 0 };
    unsafe { libc::sched_getparam(0, &mut param) };
    let nice = unsafe { libc::getpriority(libc::PRIO_PROCESS, 0) };
    match policy {
        libc::SCHED_FIFO => format!("SCHED_FIFO priority {}", param.sched_priority),
        libc::SCHED_RR => format!("SCHED_RR priority {}", param.sched_priority),
        libc::SCHED_BATCH => format!("SCHED_BATCH nice {nice}"),
        libc::SCHED_IDLE => "SCHED_IDLE".into(),
        libc::SCHED_OTHER => format!("SCHED_OTHER nice {nice}"),
        other => format!("policy {other}"),
    }
}

/// The CPU model name from /proc/cpuinfo.
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| t.lines().find(|l| l.starts_with("model name")).and_then(|l| l.split_once(':')).map(|(_, v)| v.trim().to_string()))
        .unwrap_or_else(|| "unknown CPU".into())
}

/// Online CPUs of the machine (not of this thread's affinity mask, which the IPC benchmark narrows).
pub fn core_count() -> usize {
    // SAFETY: sysconf only reads a system value.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    if n > 0 { n as usize } else { std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1) }
}

/// `load average 1.2 0.9 0.8` from /proc/loadavg (other tenants' load explains tails).
pub fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .map(|t| format!("load average {}", t.split_whitespace().take(3).collect::<Vec<_>>().join(" ")))
        .unwrap_or_else(|| "load unknown".into())
}

pub fn kernel_release() -> String {
    std::fs::read_to_string("/proc/sys/kernel/osrelease").map(|s| s.trim().to_string()).unwrap_or_else(|_| "unknown".into())
}

/// The files in `dir` whose names start with `file_prefix`. iceoryx2 sizes its segments for the
/// worst case; allocated bytes are the pages actually touched. Each service's dynamic config,
/// each publisher's data segment, each publisher–subscriber connection and each event's
/// management segment is a file of its own, so the count says how many the team's services hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SharedMemory {
    pub files: u64,
    pub bytes: u64,
    pub allocated_bytes: u64,
}

pub fn shared_memory_of(dir: &Path, file_prefix: &str) -> SharedMemory {
    use std::os::unix::fs::MetadataExt;
    let mut total = SharedMemory::default();
    let Ok(entries) = std::fs::read_dir(dir) else { return total };
    for e in entries.flatten() {
        if !e.file_name().to_string_lossy().starts_with(file_prefix) {
            continue;
        }
        if let Ok(m) = e.metadata() {
            if m.is_file() {
                total.files += 1;
                total.bytes += m.len();
                total.allocated_bytes += m.blocks() * 512;
            }
        }
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_lists_are_compact() {
        assert_eq!(cpu_list(&[0, 1]), "0-1");
        assert_eq!(cpu_list(&[0, 2, 3, 4, 7]), "0,2-4,7");
        assert_eq!(cpu_list(&[]), "");
    }

    #[test]
    fn machine_facts_are_read() {
        assert!(!affinity().unwrap().is_empty());
        assert!(scheduling_policy().starts_with("SCHED_"));
        let a = now_ns();
        assert!(now_ns() >= a);
    }

    #[test]
    fn shared_memory_sums_only_matching_files() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("rsm.x.a"), vec![1u8; 5000]).unwrap();
        std::fs::write(dir.path().join("rsm.x.b"), vec![1u8; 3000]).unwrap();
        std::fs::write(dir.path().join("rsm.y.a"), vec![1u8; 100]).unwrap();
        let m = shared_memory_of(dir.path(), "rsm.x.");
        assert_eq!((m.files, m.bytes), (2, 8000));
        assert!(m.allocated_bytes >= 8000);
    }
}
