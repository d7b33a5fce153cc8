//! The machine's floors for the IPC benchmark: a raw shared-memory ping-pong with nothing but a
//! sequence word and the payload per direction.
//!
//! - `shm_floor` (poll): the receiver spins on the other side's sequence word. For payloads up to
//!   48 B word and payload share one cache line, so a round trip is two cache-line transfers:
//!   the hardware's floor for any shared-memory transport.
//! - `wake_floor` (block): the receiver sleeps in FUTEX_WAIT on that word and the sender calls
//!   FUTEX_WAKE after every message: one syscall each way on each side, the kernel's floor for
//!   a sleeping receiver.
//!
//! The region is a memfd the peer inherits (its number is on the peer's command line), so
//! nothing is left in /dev/shm if either process dies.

use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Instant;

/// Each direction starts on its own pair of cache lines (the adjacent-line prefetcher pulls
/// lines in pairs), so the two directions never share one.
const DIRECTION_ALIGN: usize = 128;
/// The payload follows the sequence word at this offset, which is also its alignment: every
/// payload type must divide it (the wire types' `u128` bitsets need 16).
pub const PAYLOAD_OFFSET: usize = 16;

/// Which way a message goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Benchmark process → peer.
    Ping = 0,
    /// Peer → benchmark process.
    Pong = 1,
}

/// A shared mapping of two directions, each a `u32` sequence word followed by `payload` bytes.
pub struct FloorRegion {
    fd: OwnedFd,
    base: *mut u8,
    len: usize,
    payload: usize,
}

impl FloorRegion {
    fn stride(payload: usize) -> usize {
        (PAYLOAD_OFFSET + payload).div_ceil(DIRECTION_ALIGN) * DIRECTION_ALIGN
    }

    /// A new zeroed region for `payload`-byte messages, in a memfd that children inherit.
    pub fn create(payload: usize) -> std::io::Result<Self> {
        // SAFETY: the name is a valid C string; no MFD_CLOEXEC, so the peer inherits the fd.
        let raw = unsafe { libc::memfd_create(c"resmon-bench-floor".as_ptr(), 0) };
        if raw < 0 {
            return Err(std::io::Error::last_os_error());
        }
        // SAFETY: memfd_create returned a new fd that nothing else owns.
        let fd = unsafe { OwnedFd::from_raw_fd(raw) };
        let len = 2 * Self::stride(payload);
        // SAFETY: ftruncate on the fd we own; a new memfd reads as zeros.
        if unsafe { libc::ftruncate(fd.as_raw_fd(), len as libc::off_t) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
        Self::map(fd, payload)
    }

    /// The region an inherited fd holds (the peer's side).
    ///
    /// # Safety
    /// `fd` must be an open memfd made by [`Self::create`] for the same `payload`, owned by no
    /// one else in this process.
    pub unsafe fn inherit(fd: RawFd, payload: usize) -> std::io::Result<Self> {
        // SAFETY: the caller hands over ownership of the fd.
        let fd = unsafe { OwnedFd::from_raw_fd(fd) };
        let mut stat: libc::stat = unsafe { std::mem::zeroed() };
        // SAFETY: fstat writes only the stat buffer.
        if unsafe { libc::fstat(fd.as_raw_fd(), &mut stat) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
        if stat.st_size as usize != 2 * Self::stride(payload) {
            return Err(std::io::Error::new(std::io::ErrorKind::InvalidInput, format!("floor region of {} bytes is not for {payload}-byte payloads", stat.st_size)));
        }
        Self::map(fd, payload)
    }

    fn map(fd: OwnedFd, payload: usize) -> std::io::Result<Self> {
        let len = 2 * Self::stride(payload);
        // SAFETY: a fresh shared mapping of the whole file; unmapped on drop.
        let base = unsafe { libc::mmap(std::ptr::null_mut(), len, libc::PROT_READ | libc::PROT_WRITE, libc::MAP_SHARED, fd.as_raw_fd(), 0) };
        if base == libc::MAP_FAILED {
            return Err(std::io::Error::last_os_error());
        }
        Ok(Self { fd, base: base.cast(), len, payload })
    }

    /// The fd number a child started now inherits.
    pub fn raw_fd(&self) -> RawFd {
        self.fd.as_raw_fd()
    }

    fn sequence(&self, d: Direction) -> &AtomicU32 {
        // SAFETY: the word lies inside the mapping, 128-aligned, and is only accessed atomically.
        unsafe { &*(self.base.add(d as usize * Self::stride(self.payload)) as *const AtomicU32) }
    }

    /// The payload bytes of direction `d`. Only one process writes a direction, and only while
    /// the other is not reading it (ping-pong), so no access races with another.
    pub fn payload_ptr(&self, d: Direction) -> *mut u8 {
        // SAFETY: inside the mapping (stride ≥ PAYLOAD_OFFSET + payload).
        unsafe { self.base.add(d as usize * Self::stride(self.payload) + PAYLOAD_OFFSET) }
    }

    /// Publishes direction `d`'s payload (already written) as message `seq`; with `wake`, wakes a
    /// receiver sleeping on it.
    pub fn release(&self, d: Direction, seq: u32, wake: bool) {
        let word = self.sequence(d);
        word.store(seq, Ordering::Release);
        if wake {
            // SAFETY: FUTEX_WAKE on a word of a shared mapping (not FUTEX_PRIVATE: two processes).
            unsafe { libc::syscall(libc::SYS_futex, word.as_ptr(), libc::FUTEX_WAKE, 1, std::ptr::null::<libc::timespec>(), std::ptr::null::<u32>(), 0) };
        }
    }

    /// Waits until direction `d`'s sequence differs from `seen` and returns it, or `None` once
    /// `deadline` passed: spinning, or (with `block`) sleeping in FUTEX_WAIT.
    pub fn acquire(&self, d: Direction, seen: u32, block: bool, deadline: Instant) -> Option<u32> {
        let word = self.sequence(d);
        let mut spins = 0u32;
        loop {
            let now = word.load(Ordering::Acquire);
            if now != seen {
                return Some(now);
            }
            if block {
                let left = deadline.checked_duration_since(Instant::now())?;
                let timeout = libc::timespec { tv_sec: left.as_secs() as libc::time_t, tv_nsec: left.subsec_nanos() as libc::c_long };
                // SAFETY: FUTEX_WAIT on a word of a shared mapping with a relative timeout; it
                // returns at once if the word is no longer `seen`.
                unsafe { libc::syscall(libc::SYS_futex, word.as_ptr(), libc::FUTEX_WAIT, seen, &timeout as *const libc::timespec, std::ptr::null::<u32>(), 0) };
            } else {
                spins += 1;
                if spins % 1024 == 0 && Instant::now() >= deadline {
                    return None;
                }
                std::hint::spin_loop();
            }
        }
    }
}

impl Drop for FloorRegion {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `map`, of `len` bytes; nothing refers to it past drop.
        unsafe { libc::munmap(self.base.cast(), self.len) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn directions_do_not_share_cache_lines_and_small_payloads_share_the_word_s_line() {
        let r = FloorRegion::create(24).unwrap();
        let (ping, pong) = (r.payload_ptr(Direction::Ping) as usize, r.payload_ptr(Direction::Pong) as usize);
        assert_eq!(pong - ping, DIRECTION_ALIGN);
        assert_eq!(ping % 64 + 24 <= 64, true);
        assert_eq!(FloorRegion::stride(65536 + 8), 65536 + 128);
    }

    #[test]
    fn a_released_sequence_is_acquired_and_a_silent_one_times_out() {
        let r = FloorRegion::create(64).unwrap();
        let soon = || Instant::now() + Duration::from_millis(20);
        assert_eq!(r.acquire(Direction::Ping, 0, true, soon()), None);
        assert_eq!(r.acquire(Direction::Ping, 0, false, soon()), None);
        r.release(Direction::Ping, 1, true);
        assert_eq!(r.acquire(Direction::Ping, 0, true, soon()), Some(1));
        assert_eq!(r.acquire(Direction::Ping, 0, false, soon()), Some(1));
        assert_eq!(r.acquire(Direction::Pong, 0, false, soon()), None);
    }
}
