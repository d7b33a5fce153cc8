//! Real-time scheduling of supervised processes: `SCHED_FIFO` at a priority, as robot stacks
//! run their control loops. A process at a real-time priority runs as soon as it wakes, ahead of
//! every normal process (a viewer, a build, a logger), and is not time-sliced against them; the
//! kernel's real-time throttling (`/proc/sys/kernel/sched_rt_runtime_us`) still leaves the
//! normal processes a share of each second.
//!
//! Needs `CAP_SYS_NICE` or an `RLIMIT_RTPRIO` of at least the priority: [`check_rt_priority`]
//! says so before anything starts.

use std::io;

/// The highest `SCHED_FIFO` priority Linux accepts (and 1 the lowest).
pub const MAX_RT_PRIORITY: u8 = 99;

/// Why a real-time priority cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum RtPriorityError {
    #[error("a real-time priority of {0} is out of range (1..={MAX_RT_PRIORITY})")]
    OutOfRange(u8),
    #[error(
        "cannot run processes at SCHED_FIFO priority {priority}: {source} (it needs CAP_SYS_NICE, \
         e.g. root, or an RLIMIT_RTPRIO of at least {priority}; this process's is {rlimit}: \
         see `ulimit -r` and /etc/security/limits.conf)"
    )]
    Denied { priority: u8, rlimit: String, source: io::Error },
}

/// Sets the calling thread (between fork and exec: the new process) to `SCHED_FIFO` at
/// `priority`. Async-signal-safe: one system call.
pub(crate) fn set_fifo(priority: u8) -> io::Result<()> {
    let param = libc::sched_param { sched_priority: priority as libc::c_int };
    // SAFETY: a plain system call on the calling thread with a valid parameter.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

/// Whether this process may start processes at `priority`: a short-lived thread of its own
/// takes it (a thread's policy is its own), so nothing of the caller changes.
pub fn check_rt_priority(priority: u8) -> Result<(), RtPriorityError> {
    if priority == 0 || priority > MAX_RT_PRIORITY {
        return Err(RtPriorityError::OutOfRange(priority));
    }
    let probe = std::thread::spawn(move || set_fifo(priority)).join().unwrap_or_else(|_| Err(io::Error::other("the probe thread panicked")));
    probe.map_err(|source| RtPriorityError::Denied { priority, rlimit: rtprio_limit(), source })
}

fn rtprio_limit() -> String {
    let mut l = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit writes the struct it is given.
    if unsafe { libc::getrlimit(libc::RLIMIT_RTPRIO, &mut l) } != 0 {
        return "unknown".into();
    }
    if l.rlim_cur == libc::RLIM_INFINITY { "unlimited".into() } else { l.rlim_cur.to_string() }
}

/// A process's scheduling policy and real-time priority (`SCHED_OTHER` has priority 0).
pub fn scheduling_of(pid: u32) -> io::Result<(libc::c_int, u8)> {
    // SAFETY: plain system calls reading another process's scheduling.
    let policy = unsafe { libc::sched_getscheduler(pid as libc::pid_t) };
    if policy < 0 {
        return Err(io::Error::last_os_error());
    }
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: as above; sched_getparam writes the struct it is given.
    if unsafe { libc::sched_getparam(pid as libc::pid_t, &mut param) } != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok((policy, param.sched_priority as u8))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_priority_out_of_range_is_refused_and_the_probe_leaves_the_caller_as_it_was() {
        assert!(matches!(check_rt_priority(0), Err(RtPriorityError::OutOfRange(0))));
        assert!(check_rt_priority(100).unwrap_err().to_string().contains("1..=99"));
        let before = scheduling_of(std::process::id()).unwrap();
        // As root (CI) the probe succeeds; otherwise the error names the limit. Either way the
        // caller's own scheduling is untouched.
        match check_rt_priority(5) {
            Ok(()) => {}
            Err(e) => assert!(e.to_string().contains("RLIMIT_RTPRIO"), "{e}"),
        }
        assert_eq!(scheduling_of(std::process::id()).unwrap(), before);
    }
}
