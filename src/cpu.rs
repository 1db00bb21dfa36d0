//! CPU time over a run, by who spent it: the loop thread (VO, lockstep, bookkeeping), the
//! renderer's worker threads (lavapipe shades on the CPU), the MuJoCo child, the flight
//! controller and the MAVLink link.
//!
//! Why not per-frame timers: on 2 cores lavapipe's threads shade a frame *beside* the loop, so
//! a frame's blocking wait is short while its cost shows up as every other thread waiting for
//! a core. Only CPU time says where a loop second goes. Linux only (`/proc`, with scheduler
//! statistics); elsewhere [`Sample::now`] gives `None` and the figures are left out.

use std::collections::BTreeMap;
use std::path::Path;

/// The roles a thread's CPU time is counted under.
pub const ROLES: [&str; 6] = [
    "loop",
    "render",
    "physics",
    "flight_controller",
    "mavlink",
    "other",
];

/// CPU seconds so far per thread (by thread id) and for the process as a whole.
#[derive(Debug, Clone)]
pub struct Sample {
    /// (thread id, role, CPU seconds)
    threads: Vec<(u32, &'static str, f64)>,
    /// The whole process, threads that have ended included.
    process_s: f64,
    /// The physics child process, when there is one.
    child_s: Option<f64>,
}

/// CPU seconds between two samples, per role (see [`ROLES`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Split {
    pub by_role: BTreeMap<&'static str, f64>,
}

impl Split {
    pub fn total(&self) -> f64 {
        self.by_role.values().sum()
    }
}

impl Sample {
    /// This process's threads now, and the physics child's (by pid) when given.
    pub fn now(physics_child: Option<u32>) -> Option<Sample> {
        // Kernels without scheduler statistics have no per-thread times to split by.
        schedstat_s(Path::new("/proc/self"))?;
        let me = std::process::id();
        let mut threads = Vec::new();
        for entry in std::fs::read_dir("/proc/self/task").ok()? {
            let Ok(entry) = entry else { continue };
            let Some(tid) = entry
                .file_name()
                .to_str()
                .and_then(|s| s.parse::<u32>().ok())
            else {
                continue;
            };
            let dir = entry.path();
            let (Some(cpu), Ok(comm)) =
                (schedstat_s(&dir), std::fs::read_to_string(dir.join("comm")))
            else {
                continue;
            };
            threads.push((tid, role_of(tid == me, comm.trim()), cpu));
        }
        let process_s = stat_s(Path::new("/proc/self"))?;
        let child_s =
            physics_child.and_then(|pid| stat_s(&Path::new("/proc").join(pid.to_string())));
        Some(Sample {
            threads,
            process_s,
            child_s,
        })
    }

    /// What was spent from `start` to `self`. Threads that began in between count from zero;
    /// threads that ended in between are in `other` (the process total keeps them): the VO's
    /// KLT helper (`vo-track`), which lives for one frame's tracking, is one.
    pub fn since(&self, start: &Sample) -> Split {
        let mut by_role: BTreeMap<&'static str, f64> = BTreeMap::new();
        for &(tid, role, cpu) in &self.threads {
            let before = start
                .threads
                .iter()
                .find(|(t, ..)| *t == tid)
                .map_or(0.0, |(.., c)| *c);
            *by_role.entry(role).or_default() += (cpu - before).max(0.0);
        }
        let named: f64 = by_role.values().sum();
        // The process total ticks at 10 ms: never let its rounding make `other` negative.
        let other = (self.process_s - start.process_s - named).max(0.0);
        *by_role.entry("other").or_default() += other;
        if let (Some(a), Some(b)) = (start.child_s, self.child_s) {
            by_role.insert("physics", (b - a).max(0.0));
        }
        Split { by_role }
    }
}

/// Which role a thread of ours plays, by its name.
fn role_of(is_main: bool, comm: &str) -> &'static str {
    if is_main {
        "loop"
    } else if comm.starts_with("llvmpipe") || comm.starts_with("lavapipe") {
        "render"
    } else if comm.starts_with("standin") {
        "flight_controller"
    } else if comm.starts_with("bridge") {
        "mavlink"
    } else {
        "other"
    }
}

/// A thread's time on a CPU, from `schedstat` (nanoseconds).
fn schedstat_s(task: &Path) -> Option<f64> {
    let s = std::fs::read_to_string(task.join("schedstat")).ok()?;
    let ns: f64 = s.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

/// A process's user + system time, from `stat` (clock ticks of 1/100 s, Linux's `USER_HZ`).
fn stat_s(proc_dir: &Path) -> Option<f64> {
    let s = std::fs::read_to_string(proc_dir.join("stat")).ok()?;
    // The command name may hold spaces and parentheses: the fields start after the last ')'.
    let rest = &s[s.rfind(')')? + 1..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    // After ')': state is field 3 of stat(5), so utime (14) and stime (15) are at 11 and 12.
    let utime: f64 = f.get(11)?.parse().ok()?;
    let stime: f64 = f.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_busy_thread_shows_up_under_its_role_and_the_split_adds_up() {
        let Some(start) = Sample::now(None) else {
            return; // not Linux, or no scheduler statistics
        };
        // A thread named like the stand-in's burns 0.15 s of its own CPU time, then waits
        // (still alive) while it is sampled.
        let (burnt_tx, burnt_rx) = std::sync::mpsc::channel();
        let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
        let worker = std::thread::Builder::new()
            .name("standin-test".into())
            .spawn(move || {
                let me = Path::new("/proc/thread-self");
                let mut x = 0u64;
                while schedstat_s(me).unwrap_or(1.0) < 0.15 {
                    for _ in 0..10_000 {
                        x = std::hint::black_box(x.wrapping_mul(6364136223846793005) + 1);
                    }
                }
                burnt_tx.send(()).unwrap();
                done_rx.recv().ok();
                x
            })
            .unwrap();
        burnt_rx.recv().unwrap();
        let end = Sample::now(None).unwrap();
        done_tx.send(()).unwrap();
        worker.join().unwrap();
        let split = end.since(&start);
        let fc = split
            .by_role
            .get("flight_controller")
            .copied()
            .unwrap_or(0.0);
        assert!((0.15..1.0).contains(&fc), "the busy thread's CPU: {fc} s");
        assert!(split.total() >= fc);
        assert!(split.by_role.keys().all(|r| ROLES.contains(r)));
    }

    #[test]
    fn stat_fields_are_read_after_a_name_with_spaces_and_parentheses() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("stat"),
            "42 (a (b) c) S 1 42 42 0 -1 4194560 100 0 0 0 250 50 0 0 20 0 1 0",
        )
        .unwrap();
        assert_eq!(stat_s(dir.path()), Some(3.0));
    }
}
