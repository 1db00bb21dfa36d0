//! ArduPilot's JSON SITL physics backend: the bench is the physics, ArduPilot SITL (or the
//! stand-in flight controller, speaking the same protocol) is the UDP client.
//!
//! SITL sends servo packets (`u16 magic, u16 frame_rate, u32 frame_count, u16 pwm[16|32]`,
//! little-endian); the backend steps physics by the packet's frame time and answers to the
//! packet's source with `"\n" + compact JSON + "\n"`. A repeated `frame_count` (SITL resends
//! after ~1 s without an answer) gets the same answer again without stepping; a
//! `frame_count` that goes back means SITL restarted, and the physics restarts with it.
//! Malformed packets are counted and ignored.
//!
//! The bench keeps control: [`SitlJsonBackend::serve_step`] handles packets until one step
//! was taken (or a timeout passed) and returns it, so the caller renders frames and runs VO
//! between physics steps in lockstep.

use std::fmt::Write as _;
use std::io::ErrorKind;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::{Duration, Instant};

use nalgebra::Vector3;

use crate::frames;
use crate::physics::{PhysicsError, Quad, State};
use crate::sensors::{Readings, Sensors};

/// Magic of a 16-channel servo packet (40 bytes).
pub const MAGIC_16: u16 = 18458;
/// Magic of a 32-channel servo packet (72 bytes, `SERVO_32_ENABLE=1`).
pub const MAGIC_32: u16 = 29569;

/// One servo packet from SITL.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServoPacket {
    /// The physics rate SITL wants, Hz (the step is 1 / frame_rate).
    pub frame_rate: u16,
    /// Counts up by one per frame; back to 0 when SITL restarts.
    pub frame_count: u32,
    /// 16 or 32.
    pub channels: usize,
    /// PWM in µs; only the first `channels` are meaningful.
    pub pwm: [u16; 32],
}

impl ServoPacket {
    /// The packet's bytes, as SITL sends them (16 or 32 channels).
    pub fn encode(&self) -> Vec<u8> {
        let magic = if self.channels == 32 {
            MAGIC_32
        } else {
            MAGIC_16
        };
        let n = if self.channels == 32 { 32 } else { 16 };
        let mut v = Vec::with_capacity(8 + 2 * n);
        v.extend_from_slice(&magic.to_le_bytes());
        v.extend_from_slice(&self.frame_rate.to_le_bytes());
        v.extend_from_slice(&self.frame_count.to_le_bytes());
        for p in &self.pwm[..n] {
            v.extend_from_slice(&p.to_le_bytes());
        }
        v
    }

    /// Motors 1..4 (servo channels 1..4) as PWM µs.
    pub fn motors(&self) -> [f64; 4] {
        [0, 1, 2, 3].map(|i| f64::from(self.pwm[i]))
    }
}

/// Why a datagram is not a servo packet.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PacketError {
    #[error("{0} bytes is too short for a servo packet")]
    TooShort(usize),
    #[error("unknown magic {0} (want {MAGIC_16} or {MAGIC_32})")]
    BadMagic(u16),
    #[error("{len} bytes for magic {magic}, want {want}")]
    WrongLength { magic: u16, len: usize, want: usize },
    #[error("frame_rate 0")]
    ZeroFrameRate,
}

/// Parse one datagram exactly as ArduPilot's SIM_JSON sends it.
pub fn parse_servo_packet(b: &[u8]) -> Result<ServoPacket, PacketError> {
    if b.len() < 8 {
        return Err(PacketError::TooShort(b.len()));
    }
    let magic = u16::from_le_bytes([b[0], b[1]]);
    let channels = match magic {
        MAGIC_16 => 16,
        MAGIC_32 => 32,
        m => return Err(PacketError::BadMagic(m)),
    };
    let want = 8 + 2 * channels;
    if b.len() != want {
        return Err(PacketError::WrongLength {
            magic,
            len: b.len(),
            want,
        });
    }
    let frame_rate = u16::from_le_bytes([b[2], b[3]]);
    if frame_rate == 0 {
        return Err(PacketError::ZeroFrameRate);
    }
    let mut pwm = [0u16; 32];
    for (i, p) in pwm.iter_mut().take(channels).enumerate() {
        *p = u16::from_le_bytes([b[8 + 2 * i], b[9 + 2 * i]]);
    }
    Ok(ServoPacket {
        frame_rate,
        frame_count: u32::from_le_bytes([b[4], b[5], b[6], b[7]]),
        channels,
        pwm,
    })
}

/// The fields of one answer, already in ArduPilot's frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JsonState {
    /// Physics time, s.
    pub timestamp: f64,
    /// Body FRD, rad/s.
    pub gyro: Vector3<f64>,
    /// Specific force, body FRD, m/s².
    pub accel_body: Vector3<f64>,
    /// NED from home, m.
    pub position: Vector3<f64>,
    /// NED, m/s.
    pub velocity: Vector3<f64>,
    /// Body FRD → NED, [w, x, y, z].
    pub quaternion: [f64; 4],
    /// Rangefinder 1, m; `Some(-1.0)` reports "no reading" to a vehicle that has one.
    pub rng_1: Option<f64>,
}

impl JsonState {
    /// ArduPilot's view of a true state and the sensors' readings, positions from `home`.
    pub fn from_state(
        state: &State,
        readings: &Readings,
        home: Vector3<f64>,
        has_rng: bool,
    ) -> Self {
        JsonState {
            timestamp: state.t_us as f64 * 1e-6,
            gyro: frames::flu_to_frd(readings.imu.gyro),
            accel_body: frames::flu_to_frd(readings.imu.accel),
            position: frames::enu_to_ned(state.position - home),
            velocity: frames::enu_to_ned(state.velocity),
            quaternion: frames::quat_wxyz(&frames::att_enu_flu_to_ned_frd(state.attitude)),
            rng_1: has_rng.then(|| readings.range.map_or(-1.0, |r| r.metres)),
        }
    }

    /// `"\n" + compact JSON + "\n"`, as SIM_JSON's loose parser wants it (no spaces).
    pub fn to_line(&self) -> String {
        let mut s = String::with_capacity(320);
        let v3 = |s: &mut String, v: &Vector3<f64>| {
            let _ = write!(s, "[{},{},{}]", num(v.x), num(v.y), num(v.z));
        };
        let _ = write!(
            s,
            "\n{{\"timestamp\":{},\"imu\":{{\"gyro\":",
            num(self.timestamp)
        );
        v3(&mut s, &self.gyro);
        s.push_str(",\"accel_body\":");
        v3(&mut s, &self.accel_body);
        s.push_str("},\"position\":");
        v3(&mut s, &self.position);
        s.push_str(",\"velocity\":");
        v3(&mut s, &self.velocity);
        let q = self.quaternion;
        let _ = write!(
            s,
            ",\"quaternion\":[{},{},{},{}]",
            num(q[0]),
            num(q[1]),
            num(q[2]),
            num(q[3])
        );
        if let Some(r) = self.rng_1 {
            let _ = write!(s, ",\"rng_1\":{}", num(r));
        }
        s.push_str("}\n");
        s
    }
}

/// A finite number as JSON (shortest round-trip form); non-finite becomes 0 (never sent:
/// the physics refuses a diverged state first).
fn num(v: f64) -> String {
    if v.is_finite() {
        format!("{v}")
    } else {
        "0".to_string()
    }
}

/// What a servo packet asks of the physics, given the frames seen so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameAction {
    /// A new frame: step. `missed` frames were skipped since the last one.
    Step { missed: u32 },
    /// The last frame again: resend the last answer.
    Resend,
    /// `frame_count` went back: SITL restarted; restart the physics, then step.
    Restart,
}

/// Tracks `frame_count` across packets.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameTracker {
    last: Option<u32>,
}

impl FrameTracker {
    pub fn classify(&mut self, frame_count: u32) -> FrameAction {
        let action = match self.last {
            None => FrameAction::Step { missed: 0 },
            Some(l) if frame_count == l => FrameAction::Resend,
            Some(l) if frame_count < l => FrameAction::Restart,
            Some(l) => FrameAction::Step {
                missed: frame_count - l - 1,
            },
        };
        self.last = Some(frame_count);
        action
    }
}

/// Counters of everything the backend saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Stats {
    pub packets: u64,
    pub steps: u64,
    pub resends: u64,
    pub malformed: u64,
    pub restarts: u64,
    pub missed_frames: u64,
}

/// One physics step the backend took and answered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    pub packet: ServoPacket,
    /// The true state after the step.
    pub state: State,
    /// What the sensors read (FLU), as sent (converted) to SITL.
    pub readings: Readings,
    /// Whether this step began a restarted run (time back at 0).
    pub restarted: bool,
}

/// Why serving stopped.
#[derive(Debug, thiserror::Error)]
pub enum SitlError {
    #[error("JSON SITL backend socket: {0}")]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Physics(#[from] PhysicsError),
    #[error("no servo packet for {0:?}: the flight controller stopped sending")]
    Silent(Duration),
}

/// The UDP server ArduPilot SITL's `--model JSON` talks to.
#[derive(Debug)]
pub struct SitlJsonBackend {
    socket: UdpSocket,
    quad: Quad,
    sensors: Sensors,
    fresh_sensors: Sensors,
    has_rng: bool,
    home: Vector3<f64>,
    tracker: FrameTracker,
    last_reply: Vec<u8>,
    /// Where the answer to the step last taken goes, while the caller still holds it back.
    pending: Option<SocketAddr>,
    /// The clock in whole µs at the current frame rate: t = base + n·1e6/rate, so a 1200 Hz
    /// run keeps exact time with 833/834 µs steps.
    rate: u16,
    rate_base_us: u64,
    rate_steps: u64,
    stats: Stats,
    buf: Vec<u8>,
}

impl SitlJsonBackend {
    /// Listen on `addr` (e.g. `127.0.0.1:9002`, or port 0 for any free one) with this physics
    /// and these sensors. Positions are reported from the physics' start pose (home).
    pub fn bind(addr: impl ToSocketAddrs, quad: Quad, sensors: Sensors) -> Result<Self, SitlError> {
        let socket = UdpSocket::bind(addr)?;
        let home = quad.start().position;
        let has_rng = sensors.rangefinder.is_some();
        Ok(SitlJsonBackend {
            socket,
            quad,
            fresh_sensors: sensors.clone(),
            sensors,
            has_rng,
            home,
            tracker: FrameTracker::default(),
            last_reply: Vec::new(),
            pending: None,
            rate: 0,
            rate_base_us: 0,
            rate_steps: 0,
            stats: Stats::default(),
            buf: vec![0; 2048],
        })
    }

    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    pub fn stats(&self) -> Stats {
        self.stats
    }

    pub fn quad(&self) -> &Quad {
        &self.quad
    }

    /// The physics, e.g. to place the drone before SITL connects.
    pub fn quad_mut(&mut self) -> &mut Quad {
        &mut self.quad
    }

    /// Serve packets until one physics step was taken and answered, and return it; `None`
    /// when `timeout` passed without one (resends and malformed packets are answered or
    /// counted meanwhile).
    pub fn serve_step(&mut self, timeout: Duration) -> Result<Option<Step>, SitlError> {
        let step = self.step_deferred(timeout)?;
        self.answer()?;
        Ok(step)
    }

    /// Like [`serve_step`](Self::serve_step), but hold the answer back until
    /// [`answer`](Self::answer): whatever the caller sends the flight controller for this step
    /// (MAVLink) is then written before the flight controller can take its next step, which
    /// makes a lockstep run repeatable.
    pub fn step_deferred(&mut self, timeout: Duration) -> Result<Option<Step>, SitlError> {
        self.answer()?;
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            self.socket.set_read_timeout(Some(left))?;
            let (n, from) = match self.socket.recv_from(&mut self.buf) {
                Ok(x) => x,
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    return Ok(None);
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                // A previous answer's destination was gone (ICMP): not our problem.
                Err(e) if e.kind() == ErrorKind::ConnectionRefused => continue,
                Err(e) => return Err(e.into()),
            };
            self.stats.packets += 1;
            let pkt = match parse_servo_packet(&self.buf[..n]) {
                Ok(p) => p,
                Err(_) => {
                    self.stats.malformed += 1;
                    continue;
                }
            };
            if let Some(step) = self.handle(pkt, from)? {
                return Ok(Some(step));
            }
        }
    }

    /// Serve steps until `on_step` returns false. A gap of `idle_timeout` without a new frame
    /// is [`SitlError::Silent`]: the flight controller died or hung.
    pub fn serve(
        &mut self,
        idle_timeout: Duration,
        mut on_step: impl FnMut(&Step) -> bool,
    ) -> Result<(), SitlError> {
        loop {
            match self.serve_step(idle_timeout)? {
                Some(step) => {
                    if !on_step(&step) {
                        return Ok(());
                    }
                }
                None => return Err(SitlError::Silent(idle_timeout)),
            }
        }
    }

    /// Handle one parsed packet from `from`; `Some` when it stepped.
    fn handle(&mut self, pkt: ServoPacket, from: SocketAddr) -> Result<Option<Step>, SitlError> {
        let mut restarted = false;
        match self.tracker.classify(pkt.frame_count) {
            FrameAction::Resend => {
                self.stats.resends += 1;
                if !self.last_reply.is_empty() {
                    self.send(from)?;
                }
                return Ok(None);
            }
            FrameAction::Restart => {
                self.stats.restarts += 1;
                self.quad.reset()?;
                self.sensors = self.fresh_sensors.clone();
                self.rate = 0;
                self.rate_base_us = 0;
                self.rate_steps = 0;
                restarted = true;
            }
            FrameAction::Step { missed } => self.stats.missed_frames += u64::from(missed),
        }
        let now = self.quad.state().t_us;
        if pkt.frame_rate != self.rate {
            self.rate = pkt.frame_rate;
            self.rate_base_us = now;
            self.rate_steps = 0;
        }
        self.rate_steps += 1;
        let next = self.rate_base_us + self.rate_steps * 1_000_000 / u64::from(self.rate);
        let state = *self.quad.step(pkt.motors(), next - now)?;
        let readings = self.sensors.read(&state);
        self.stats.steps += 1;
        let line = JsonState::from_state(&state, &readings, self.home, self.has_rng).to_line();
        self.last_reply.clear();
        self.last_reply.extend_from_slice(line.as_bytes());
        self.pending = Some(from);
        Ok(Some(Step {
            packet: pkt,
            state,
            readings,
            restarted,
        }))
    }

    /// Send the answer held back by [`step_deferred`](Self::step_deferred) (no-op if none).
    pub fn answer(&mut self) -> Result<(), SitlError> {
        match self.pending.take() {
            Some(to) => self.send(to),
            None => Ok(()),
        }
    }

    /// [`answer`](Self::answer), telling the flight controller how many MAVLink bytes the
    /// bench has written to it so far (`"link_bytes"`, a key ArduPilot's parser skips). The
    /// stand-in reads MAVLink until it has them before it steps, so what a step sees does not
    /// depend on loopback delivery timing: the lockstep is deterministic.
    pub fn answer_with_link_bytes(&mut self, link_bytes: u64) -> Result<(), SitlError> {
        let Some(to) = self.pending.take() else {
            return Ok(());
        };
        let text = std::str::from_utf8(&self.last_reply).unwrap_or_default();
        let line = text.trim_end();
        let tail = &text[line.len()..];
        if let Some(body) = line.strip_suffix('}') {
            let marked = format!("{body},\"link_bytes\":{link_bytes}}}{tail}");
            self.last_reply.clear();
            self.last_reply.extend_from_slice(marked.as_bytes());
        }
        self.send(to)
    }

    fn send(&self, to: SocketAddr) -> Result<(), SitlError> {
        match self.socket.send_to(&self.last_reply, to) {
            Ok(_) => Ok(()),
            // SITL went away between its packet and our answer: it resends if it comes back.
            Err(e) if e.kind() == ErrorKind::ConnectionRefused => Ok(()),
            Err(e) => Err(e.into()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn packet(channels: usize, frame_count: u32) -> ServoPacket {
        let mut pwm = [1000u16; 32];
        pwm[0] = 1500;
        pwm[31] = 1999;
        ServoPacket {
            frame_rate: 1200,
            frame_count,
            channels,
            pwm,
        }
    }

    #[test]
    fn parses_both_magics_at_their_sizes() {
        let p16 = packet(16, 7);
        let b = p16.encode();
        assert_eq!(b.len(), 40);
        let got = parse_servo_packet(&b).unwrap();
        assert_eq!((got.channels, got.frame_count, got.pwm[0]), (16, 7, 1500));
        assert_eq!(
            got.pwm[31], 0,
            "channels beyond 16 are not in a 16-channel packet"
        );
        let b = packet(32, 9).encode();
        assert_eq!(b.len(), 72);
        assert_eq!(parse_servo_packet(&b).unwrap(), packet(32, 9));
    }

    #[test]
    fn rejects_truncated_long_and_foreign_packets() {
        let b = packet(16, 1).encode();
        assert_eq!(
            parse_servo_packet(&b[..39]),
            Err(PacketError::WrongLength {
                magic: MAGIC_16,
                len: 39,
                want: 40
            })
        );
        assert_eq!(parse_servo_packet(&b[..3]), Err(PacketError::TooShort(3)));
        let mut long = packet(32, 1).encode();
        long.push(0);
        assert!(parse_servo_packet(&long).is_err());
        let mut foreign = b.clone();
        foreign[0] ^= 1;
        assert!(matches!(
            parse_servo_packet(&foreign),
            Err(PacketError::BadMagic(_))
        ));
        let mut zero_rate = b;
        zero_rate[2] = 0;
        zero_rate[3] = 0;
        assert_eq!(
            parse_servo_packet(&zero_rate),
            Err(PacketError::ZeroFrameRate)
        );
    }

    #[test]
    fn frame_counts_step_resend_and_restart() {
        let mut t = FrameTracker::default();
        assert_eq!(t.classify(0), FrameAction::Step { missed: 0 });
        assert_eq!(t.classify(1), FrameAction::Step { missed: 0 });
        assert_eq!(t.classify(1), FrameAction::Resend);
        assert_eq!(t.classify(4), FrameAction::Step { missed: 2 });
        assert_eq!(t.classify(0), FrameAction::Restart);
        assert_eq!(t.classify(1), FrameAction::Step { missed: 0 });
    }

    #[test]
    fn the_answer_is_compact_json_with_the_required_fields() {
        let s = JsonState {
            timestamp: 0.5,
            gyro: Vector3::new(0.0, 0.0, 0.1),
            accel_body: Vector3::new(0.0, 0.0, -9.80665),
            position: Vector3::new(1.0, 2.0, -3.0),
            velocity: Vector3::zeros(),
            quaternion: [1.0, 0.0, 0.0, 0.0],
            rng_1: Some(3.0),
        };
        let line = s.to_line();
        assert!(line.starts_with('\n') && line.ends_with("}\n"));
        assert!(!line.contains(' '), "compact: {line}");
        let v: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
        assert_eq!(v["timestamp"], 0.5);
        assert_eq!(v["imu"]["accel_body"][2], -9.80665);
        assert_eq!(v["position"][2], -3.0);
        assert_eq!(v["quaternion"][0], 1.0);
        assert_eq!(v["rng_1"], 3.0);
        let none = JsonState { rng_1: None, ..s }.to_line();
        assert!(!none.contains("rng_1"));
    }
}
