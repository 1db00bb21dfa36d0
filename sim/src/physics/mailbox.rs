//! The lockstep mailbox: one shared memory page between the bench and the physics child, so a
//! step's request and reply cross without a system call.
//!
//! A pipe round trip costs two sleeps and two wake-ups; on this 2-core VM that is ~37 µs of
//! kernel time per step, five times MuJoCo's own step. Here each side publishes its message
//! and bumps a sequence number; the other side spins on it for a short while (yielding the
//! core to anyone runnable) and only then sleeps in poll(2) on its pipe, after raising its
//! "sleeping" flag so the sender knows to write a wake-up byte. The pipes stay: they carry
//! the handshake, the wake-up bytes, and end of file when either side dies.
//!
//! Layout (offsets in bytes, little-endian, each counter on its own cache line):
//! `0` u32 request sequence (bench writes), `64` u32 reply sequence (child writes),
//! `128` u32 child sleeping, `192` u32 bench sleeping, `256` the request
//! ([`REQ_SIZE`]), `512` the reply ([`REP_SIZE`]), `768` u32 bench busy. `physics.py` maps
//! the same page.
//!
//! "Bench busy" says the next request will be long in coming (the VO runs, on both cores):
//! the child stops spinning and sleeps, so the core goes to the VO's threads instead of a
//! spinner's `sched_yield`; the next request wakes it with a byte. In the loop this took a
//! frame's VO from 0.77 to 0.64 ms (office_hover, 2 cores).
//!
//! A flag raised just as the other side looked can be missed (Python has no memory fence);
//! each sleep therefore lasts at most [`SLEEP_SLICE`], after which the sleeper looks again.
//! Timing never changes what a step computes, only how soon it is seen.

use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::sync::atomic::{AtomicU32, Ordering, fence};
use std::time::Duration;

use super::protocol::{REP_SIZE, REQ_SIZE};

/// Bytes mapped.
pub const SIZE: usize = 4096;
const REQ_SEQ: usize = 0;
const REP_SEQ: usize = 64;
const CHILD_SLEEPING: usize = 128;
const BENCH_SLEEPING: usize = 192;
const REQ: usize = 256;
const REP: usize = 512;
const BENCH_BUSY: usize = 768;

/// The longest a sleeper waits before it looks at the mailbox again.
pub const SLEEP_SLICE: Duration = Duration::from_millis(1);

/// The environment variable that hands the child its descriptor of the page.
pub const FD_ENV: &str = "VOBENCH_PHYSICS_SHM_FD";

/// The environment variable that sets how long each side spins before it sleeps, µs
/// (`0`: always sleep, as a pipe would); the bench passes its choice on to the child.
pub const SPIN_ENV: &str = "VOBENCH_PHYSICS_SPIN_US";

/// Spin before sleeping, µs, unless [`SPIN_ENV`] says otherwise. Long enough to cover a
/// MuJoCo step and the bench's work between two steps; spinning yields the core to any other
/// runnable thread, so on a busy machine it costs little.
pub const DEFAULT_SPIN_US: u64 = 300;

/// Spinning relies on x86's ordered stores (Python cannot issue a fence); elsewhere every
/// hand-over goes through the pipe, whose system calls order memory.
pub const CAN_SPIN: bool = cfg!(target_arch = "x86_64");

/// The spin budget asked for: [`SPIN_ENV`] or [`DEFAULT_SPIN_US`] (the client zeroes it
/// where [`CAN_SPIN`] is false, and passes the child the budget in force).
pub fn spin_budget() -> Duration {
    let us = std::env::var(SPIN_ENV)
        .ok()
        .and_then(|v| v.trim().parse::<u64>().ok())
        .unwrap_or(DEFAULT_SPIN_US);
    Duration::from_micros(us)
}

/// The bench's mapping of the page.
pub struct Mailbox {
    ptr: *mut u8,
    fd: OwnedFd,
}

// SAFETY: the mapping is owned by this value; all access goes through &self/&mut self and the
// atomics below, the child's side being another process.
unsafe impl Send for Mailbox {}

impl Mailbox {
    /// A fresh zeroed page in an anonymous memory file (close-on-exec: only the physics
    /// child gets it, see [`Mailbox::raw_fd`]).
    pub fn new() -> io::Result<Mailbox> {
        // SAFETY: a NUL-terminated name; the returned descriptor is checked and owned.
        let raw = unsafe { libc::memfd_create(c"vobench-physics".as_ptr(), libc::MFD_CLOEXEC) };
        if raw < 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: raw is a fresh descriptor we own.
        let fd = unsafe { OwnedFd::from_raw_fd(raw) };
        // SAFETY: plain calls on a valid descriptor.
        if unsafe { libc::ftruncate(fd.as_raw_fd(), SIZE as libc::off_t) } != 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: a shared read-write mapping of the whole file; checked below.
        let ptr = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                SIZE,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                fd.as_raw_fd(),
                0,
            )
        };
        if ptr == libc::MAP_FAILED {
            return Err(io::Error::last_os_error());
        }
        Ok(Mailbox {
            ptr: ptr.cast(),
            fd,
        })
    }

    /// The page's descriptor, for the child to map (its close-on-exec flag is cleared in the
    /// child only, between fork and exec).
    pub fn raw_fd(&self) -> RawFd {
        self.fd.as_raw_fd()
    }

    fn word(&self, off: usize) -> &AtomicU32 {
        // SAFETY: off is one of the aligned counter offsets inside the mapping, which lives
        // as long as self; the other process accesses it with plain aligned 4-byte loads and
        // stores, which are atomic on every target.
        unsafe { &*(self.ptr.add(off) as *const AtomicU32) }
    }

    /// Publish a request under sequence number `seq`; true when the child said it sleeps
    /// (the caller then writes it a wake-up byte).
    pub fn post(&mut self, req: &[u8; REQ_SIZE], seq: u32) -> bool {
        // SAFETY: the request area lies inside the mapping; the child reads it only after it
        // sees the new sequence number, which is stored after the copy (Release).
        unsafe { std::ptr::copy_nonoverlapping(req.as_ptr(), self.ptr.add(REQ), REQ_SIZE) };
        self.word(REQ_SEQ).store(seq, Ordering::Release);
        fence(Ordering::SeqCst);
        self.word(CHILD_SLEEPING).load(Ordering::Relaxed) != 0
    }

    /// The reply to request `seq`, if the child has posted it.
    pub fn reply(&self, seq: u32, out: &mut [u8; REP_SIZE]) -> bool {
        if self.word(REP_SEQ).load(Ordering::Acquire) != seq {
            return false;
        }
        // SAFETY: the reply area lies inside the mapping and the child wrote it before it
        // stored the sequence number we just read (Acquire).
        unsafe { std::ptr::copy_nonoverlapping(self.ptr.add(REP), out.as_mut_ptr(), REP_SIZE) };
        true
    }

    /// Say whether the bench will be slow to send its next requests (the child then sleeps
    /// at once after each reply instead of spinning).
    pub fn set_bench_busy(&self, busy: bool) {
        self.word(BENCH_BUSY)
            .store(u32::from(busy), Ordering::Relaxed);
    }

    /// Whether the child has stopped spinning and sleeps on its pipe until a byte wakes it.
    pub fn child_sleeping(&self) -> bool {
        self.word(CHILD_SLEEPING).load(Ordering::Relaxed) != 0
    }

    /// Say whether the bench is about to sleep (the child then writes a wake-up byte).
    pub fn set_bench_sleeping(&self, sleeping: bool) {
        self.word(BENCH_SLEEPING)
            .store(u32::from(sleeping), Ordering::Relaxed);
        fence(Ordering::SeqCst);
    }
}

impl Drop for Mailbox {
    fn drop(&mut self) {
        // SAFETY: the mapping made in new(), unmapped once.
        unsafe { libc::munmap(self.ptr.cast(), SIZE) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_request_is_seen_at_its_offset_and_a_reply_only_under_its_sequence() {
        let mut m = Mailbox::new().unwrap();
        let mut req = [0u8; REQ_SIZE];
        req[0] = 7;
        assert!(!m.post(&req, 1), "nobody said they sleep");
        // SAFETY: reading the mapping we own, at the layout's offsets.
        unsafe {
            assert_eq!(*m.ptr.add(REQ), 7);
            assert_eq!(*(m.ptr.add(REQ_SEQ) as *const u32), 1);
        }
        let mut out = [0u8; REP_SIZE];
        assert!(!m.reply(1, &mut out), "no reply posted yet");
        // SAFETY: playing the child: reply first, then its sequence number.
        unsafe {
            *m.ptr.add(REP) = 9;
            *(m.ptr.add(REP_SEQ) as *mut u32) = 1;
            *(m.ptr.add(CHILD_SLEEPING) as *mut u32) = 1;
        }
        assert!(m.reply(1, &mut out));
        assert_eq!(out[0], 9);
        assert!(m.post(&req, 2), "the child said it sleeps");
        m.set_bench_busy(true);
        // SAFETY: reading the mapping we own, at the layout's offset (physics.py's word 192).
        assert_eq!(unsafe { *(m.ptr.add(BENCH_BUSY) as *const u32) }, 1);
        assert_eq!(BENCH_BUSY / 4, 192);
        m.set_bench_busy(false);
        // SAFETY: as above.
        assert_eq!(unsafe { *(m.ptr.add(BENCH_BUSY) as *const u32) }, 0);
    }
}
