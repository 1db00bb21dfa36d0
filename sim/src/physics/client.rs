//! The physics child process: `physics.py` run by the venv's Python, driven in lockstep: the
//! handshake over its stdin/stdout pipes, then each step through the shared [`Mailbox`] page,
//! the pipes carrying only wake-up bytes and end of file.
//!
//! Every wait has a timeout (poll(2) on the pipe), so a child that hangs is killed and
//! reported; a child that dies is noticed within a sleep slice (its stdout closes) and
//! reported with its exit status and its last stderr lines, which a thread keeps. Dropping
//! the client kills the child and reaps it: no orphan, no zombie. Should the bench itself die,
//! the child reads end of input and exits.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, ErrorKind, Read, Write};
use std::os::fd::AsRawFd;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};

use super::PhysicsError;
use super::mailbox::{self, Mailbox};
use super::protocol::{self, HELLO_FIXED, Hello, REP_SIZE, REQ_SIZE, Reply, Request};

/// The child program, embedded so the bench binary runs from anywhere.
pub const SCRIPT: &str = include_str!("../../python/physics.py");

/// How many stderr lines of the child an error quotes.
const STDERR_LINES: usize = 20;

/// How the child is started and how long the bench waits for it.
#[derive(Debug, Clone, PartialEq)]
pub struct ChildOptions {
    /// The Python interpreter; `None`: `VOBENCH_PYTHON`, else `<workspace>/.venv/bin/python`.
    pub python: Option<PathBuf>,
    /// Longest wait for the handshake (importing MuJoCo and compiling the model).
    pub handshake_timeout: Duration,
    /// Longest wait for one step's reply.
    pub step_timeout: Duration,
    /// How long each side spins on the mailbox before it sleeps on its pipe (zero: every
    /// hand-over sleeps and is woken, as over a pipe). Default: `VOBENCH_PHYSICS_SPIN_US`, else
    /// 300 µs; always zero off x86-64.
    pub spin: Duration,
}

impl Default for ChildOptions {
    fn default() -> Self {
        ChildOptions {
            python: None,
            handshake_timeout: Duration::from_secs(30),
            step_timeout: Duration::from_secs(5),
            spin: mailbox::spin_budget(),
        }
    }
}

/// The Python interpreter to run the child with: `VOBENCH_PYTHON`, else the workspace's
/// `.venv/bin/python`; an error saying how to get one when it is missing.
pub fn find_python() -> Result<PathBuf, PhysicsError> {
    let (path, from) = match std::env::var_os("VOBENCH_PYTHON") {
        Some(p) if !p.is_empty() => (PathBuf::from(p), "VOBENCH_PYTHON"),
        _ => (
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("..")
                .join(".venv/bin/python"),
            "the workspace venv",
        ),
    };
    if path.is_file() {
        Ok(path)
    } else {
        Err(PhysicsError::NoPython {
            path,
            from: from.to_string(),
        })
    }
}

/// How the replies of a client's steps reached it, counted (see [`super::mailbox`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Handovers {
    /// Replies seen while spinning.
    pub spun: u64,
    /// Replies waited for asleep on the pipe.
    pub slept: u64,
    /// Sleep slices that ran out without a wake-up byte (a flag raised just as the child
    /// looked; each costs up to [`super::mailbox::SLEEP_SLICE`]).
    pub slices_expired: u64,
}

/// A running physics child.
pub struct PhysicsClient {
    child: Child,
    stdin: ChildStdin,
    stdout: ChildStdout,
    tail: Arc<Mutex<VecDeque<String>>>,
    stderr_done: mpsc::Receiver<()>,
    step_timeout: Duration,
    hello: Hello,
    req: [u8; REQ_SIZE],
    rep: [u8; REP_SIZE],
    mailbox: Mailbox,
    /// Sequence number of the last request posted.
    seq: u32,
    /// How long to spin for a reply before sleeping on the pipe.
    spin: Duration,
    handovers: Handovers,
    /// Set once the child failed: every later call repeats the error instead of waiting.
    dead: Option<String>,
}

impl std::fmt::Debug for PhysicsClient {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PhysicsClient")
            .field("pid", &self.child.id())
            .field("hello", &self.hello)
            .finish()
    }
}

impl PhysicsClient {
    /// Start the child and hand it the model.
    pub fn start(mjcf: &str, opts: &ChildOptions) -> Result<PhysicsClient, PhysicsError> {
        let python = match &opts.python {
            Some(p) if p.is_file() => p.clone(),
            Some(p) => {
                return Err(PhysicsError::NoPython {
                    path: p.clone(),
                    from: "the physics options".into(),
                });
            }
            None => find_python()?,
        };
        let spawn_err = |e: std::io::Error| PhysicsError::Spawn {
            python: python.clone(),
            source: e,
        };
        let mailbox = Mailbox::new().map_err(spawn_err)?;
        let shm_fd = mailbox.raw_fd();
        let spin = if mailbox::CAN_SPIN {
            opts.spin
        } else {
            Duration::ZERO
        };
        let mut cmd = Command::new(&python);
        // SAFETY: between fork and exec only fcntl(2), which is async-signal-safe, runs: it
        // lets this one child (not the bench's other children) inherit the mailbox.
        unsafe {
            cmd.pre_exec(move || {
                if libc::fcntl(shm_fd, libc::F_SETFD, 0) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let mut child = cmd
            .arg("-c")
            .arg(SCRIPT)
            .env(mailbox::FD_ENV, shm_fd.to_string())
            .env(mailbox::SPIN_ENV, spin.as_micros().to_string())
            // numpy's OpenBLAS otherwise starts a worker per core whose threads spin between
            // calls: 9 % of a lockstep run's CPU on 2 cores, for a child that does no linear
            // algebra of its own (MuJoCo integrates in C).
            .env("OPENBLAS_NUM_THREADS", "1")
            .env("OMP_NUM_THREADS", "1")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(spawn_err)?;
        let stdin = child.stdin.take().expect("piped stdin");
        let stdout = child.stdout.take().expect("piped stdout");
        let stderr = child.stderr.take().expect("piped stderr");
        let tail = Arc::new(Mutex::new(VecDeque::new()));
        let (done_tx, stderr_done) = mpsc::channel();
        {
            let tail = Arc::clone(&tail);
            std::thread::Builder::new()
                .name("physics-stderr".into())
                .spawn(move || {
                    let mut r = BufReader::new(stderr);
                    let mut line = String::new();
                    while matches!(r.read_line(&mut line), Ok(n) if n > 0) {
                        let mut t = tail.lock().unwrap_or_else(|p| p.into_inner());
                        if t.len() == STDERR_LINES {
                            t.pop_front();
                        }
                        t.push_back(line.trim_end().to_string());
                        line.clear();
                    }
                    let _ = done_tx.send(());
                })
                .map_err(|e| PhysicsError::Spawn {
                    python: python.clone(),
                    source: e,
                })?;
        }
        let mut c = PhysicsClient {
            child,
            stdin,
            stdout,
            tail,
            stderr_done,
            step_timeout: opts.step_timeout,
            hello: Hello {
                version: 0,
                ngeom: 0,
                nbody: 0,
                nsensordata: 0,
                mujoco_version: String::new(),
            },
            req: [0; REQ_SIZE],
            rep: [0; REP_SIZE],
            mailbox,
            seq: 0,
            spin,
            handovers: Handovers::default(),
            dead: None,
        };
        c.handshake(mjcf, opts.handshake_timeout)?;
        Ok(c)
    }

    fn handshake(&mut self, mjcf: &str, timeout: Duration) -> Result<(), PhysicsError> {
        let msg = protocol::encode_handshake(mjcf);
        if let Err(e) = self.stdin.write_all(&msg).and_then(|_| self.stdin.flush()) {
            return Err(self.fail(&format!("refused the model ({e})")));
        }
        let mut fixed = [0u8; HELLO_FIXED];
        self.read_exact_within(&mut fixed, timeout, "the handshake")?;
        let (mut hello, n) = protocol::decode_hello_fixed(&fixed).map_err(|e| self.fail(&e))?;
        let mut ver = vec![0u8; n];
        self.read_exact_within(&mut ver, timeout, "the handshake")?;
        hello.mujoco_version = String::from_utf8_lossy(&ver).into_owned();
        self.hello = hello;
        Ok(())
    }

    /// What the child reported at the handshake (MuJoCo version, model sizes).
    pub fn hello(&self) -> &Hello {
        &self.hello
    }

    /// The child's process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// How the replies so far reached the bench.
    pub fn handovers(&self) -> Handovers {
        self.handovers
    }

    /// Whether the bench is busy with other work that needs the cores until further notice
    /// (the loop says so while the VO runs on a frame, between two requests): meanwhile the
    /// child, spinning since its last reply, goes to sleep and is woken by the next request,
    /// so the core goes to the VO's threads instead of a `sched_yield` loop. Only wall time
    /// changes, never what a step computes.
    pub fn set_busy(&self, busy: bool) {
        self.mailbox.set_bench_busy(busy);
    }

    /// Whether the child sleeps on its pipe (it has stopped spinning on the mailbox).
    pub fn child_asleep(&self) -> bool {
        self.mailbox.child_sleeping()
    }

    /// One lockstep round trip.
    pub fn request(&mut self, req: &Request) -> Result<Reply, PhysicsError> {
        req.encode(&mut self.req);
        self.round_trip()
    }

    /// One step: the hot path, without allocation.
    pub fn step(
        &mut self,
        substeps: u32,
        dt: f64,
        thrust: &[f64; 4],
        force: &[f64; 3],
    ) -> Result<Reply, PhysicsError> {
        Request::encode_step(&mut self.req, substeps, dt, thrust, force);
        self.round_trip()
    }

    fn round_trip(&mut self) -> Result<Reply, PhysicsError> {
        if let Some(e) = &self.dead {
            return Err(PhysicsError::Dead(e.clone()));
        }
        self.seq = self.seq.wrapping_add(1);
        if self.mailbox.post(&self.req, self.seq)
            && let Err(e) = self.stdin.write_all(&[1])
        {
            return Err(self.fail(&format!("stopped reading its requests ({e})")));
        }
        self.await_reply()?;
        Ok(Reply::decode(&self.rep))
    }

    /// Wait for the reply to the request just posted: spin (yielding the core now and then)
    /// for the spin budget, then sleep on the child's stdout in slices, with our "sleeping"
    /// flag raised so the child writes a wake-up byte. End of file there means it died.
    fn await_reply(&mut self) -> Result<(), PhysicsError> {
        let start = Instant::now();
        let mut spins = 0u32;
        while start.elapsed() < self.spin {
            if self.mailbox.reply(self.seq, &mut self.rep) {
                self.handovers.spun += 1;
                return Ok(());
            }
            spins += 1;
            if spins.is_multiple_of(64) {
                std::thread::yield_now();
            } else {
                std::hint::spin_loop();
            }
        }
        let deadline = start + self.step_timeout;
        self.handovers.slept += 1;
        self.mailbox.set_bench_sleeping(true);
        let got = loop {
            if self.mailbox.reply(self.seq, &mut self.rep) {
                break Ok(());
            }
            let now = Instant::now();
            if now >= deadline {
                break Err(None);
            }
            let slice = mailbox::SLEEP_SLICE.min(deadline - now);
            match self.wait_readable(slice) {
                Ok(true) => {
                    let mut drain = [0u8; 64];
                    match self.stdout.read(&mut drain) {
                        Ok(0) => break Err(Some("closed its output during a step".to_string())),
                        Ok(_) => {}
                        Err(e) if e.kind() == ErrorKind::Interrupted => {}
                        Err(e) => break Err(Some(format!("output failed during a step ({e})"))),
                    }
                }
                Ok(false) => self.handovers.slices_expired += 1,
                Err(e) => break Err(Some(e)),
            }
        };
        self.mailbox.set_bench_sleeping(false);
        match got {
            Ok(()) => Ok(()),
            Err(Some(what)) => Err(self.fail(&what)),
            Err(None) => Err(self.hung("a step", self.step_timeout)),
        }
    }

    /// Whether the child's stdout becomes readable (data or end of file) within `timeout`.
    fn wait_readable(&self, timeout: Duration) -> Result<bool, String> {
        let mut pfd = libc::pollfd {
            fd: self.stdout.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ms = timeout.as_millis().clamp(1, i32::MAX as u128) as i32;
        // SAFETY: one valid pollfd for the duration of the call.
        let rc = unsafe { libc::poll(&mut pfd, 1, ms) };
        if rc < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() == ErrorKind::Interrupted {
                return Ok(false);
            }
            return Err(format!("could not be waited on ({e})"));
        }
        Ok(rc > 0)
    }

    /// Fill `buf` from the child's stdout within `timeout`; death or a hang is an error.
    fn read_exact_within(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
        during: &str,
    ) -> Result<(), PhysicsError> {
        let deadline = Instant::now() + timeout;
        let mut got = 0;
        while got < buf.len() {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(self.hung(during, timeout));
            }
            match self.wait_readable(left) {
                Ok(true) => {}
                Ok(false) => continue, // the deadline check above decides
                Err(e) => return Err(self.fail(&e)),
            }
            match self.stdout.read(&mut buf[got..]) {
                Ok(0) => return Err(self.fail(&format!("closed its output during {during}"))),
                Ok(n) => got += n,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(self.fail(&format!("output failed during {during} ({e})"))),
            }
        }
        Ok(())
    }

    fn hung(&mut self, during: &str, timeout: Duration) -> PhysicsError {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = self.stderr_done.recv_timeout(Duration::from_millis(300));
        let e = format!(
            "the physics child (pid {}) did not answer {during} within {timeout:?}; killed it. {}",
            self.child.id(),
            self.stderr_report()
        );
        self.dead = Some(e.clone());
        PhysicsError::Hung(e)
    }

    /// The child failed (died or broke the protocol): reap it and describe it.
    fn fail(&mut self, what: &str) -> PhysicsError {
        // A dying child closes its pipes just before it exits: give it a moment.
        let mut status = None;
        let until = Instant::now() + Duration::from_millis(500);
        while Instant::now() < until {
            match self.child.try_wait() {
                Ok(Some(s)) => {
                    status = Some(s);
                    break;
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(2)),
                Err(_) => break,
            }
        }
        if status.is_none() {
            let _ = self.child.kill();
            status = self.child.wait().ok();
        }
        let _ = self.stderr_done.recv_timeout(Duration::from_millis(300));
        let status = status.map_or_else(|| "unknown status".to_string(), describe_status);
        let e = format!(
            "the physics child (pid {}) {what}; it {status}. {}",
            self.child.id(),
            self.stderr_report()
        );
        self.dead = Some(e.clone());
        PhysicsError::Died(e)
    }

    fn stderr_report(&self) -> String {
        let t = self.tail.lock().unwrap_or_else(|p| p.into_inner());
        if t.is_empty() {
            "It wrote nothing to stderr.".to_string()
        } else {
            let lines: Vec<&str> = t.iter().map(String::as_str).collect();
            let mut s = format!("Its last stderr lines:\n  {}", lines.join("\n  "));
            if lines.iter().any(|l| l.contains("No module named")) {
                s.push_str("\n(run ci/setup.sh to create the venv with MuJoCo)");
            }
            s
        }
    }
}

fn describe_status(s: std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (s.code(), s.signal()) {
        (Some(c), _) => format!("exited with status {c}"),
        (None, Some(sig)) => format!("was killed by signal {sig}"),
        _ => format!("ended ({s})"),
    }
}

impl Drop for PhysicsClient {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}
