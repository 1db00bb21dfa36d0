//! The stand-in's MAVLink endpoint: a TCP server on loopback, like SITL's port 5760 (+10 per
//! instance). Reads are non-blocking and happen only when the control loop asks, at a step
//! boundary in sim time, so what the vehicle does depends on what had arrived by then and not
//! on a reader thread's timing.

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavHeader, MavlinkReader};

use super::StandinError;

pub struct MavlinkVehicle {
    listener: TcpListener,
    stream: Option<TcpStream>,
    rx: Vec<u8>,
    tx: Vec<u8>,
    seq: u8,
    system_id: u8,
    component_id: u8,
    /// Frames that failed their CRC or named an unknown message.
    pub bad_frames: u64,
    /// Bytes received from the current client.
    received: u64,
    /// Steps at which the bytes the simulation said it had sent did not all arrive in time.
    pub late_steps: u64,
}

/// Acknowledge at once what has been read. The bench's MAVLink library leaves Nagle's algorithm
/// on, so its next small message waits for our ACK, and Linux delays ACKs by up to 40 ms: in
/// a lockstep where each step waits for the bench's bytes that would cost milliseconds a step.
/// Linux clears the flag after each receive, so it is set again after every read.
fn quick_ack(s: &TcpStream) {
    #[cfg(target_os = "linux")]
    {
        use std::os::fd::AsRawFd;
        let one: libc::c_int = 1;
        // SAFETY: a valid socket fd and a correctly sized option value.
        unsafe {
            libc::setsockopt(
                s.as_raw_fd(),
                libc::IPPROTO_TCP,
                libc::TCP_QUICKACK,
                (&one as *const libc::c_int).cast(),
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            );
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = s;
}

/// How long a step waits for MAVLink bytes the simulation says it has already written.
const LINK_WAIT: Duration = Duration::from_secs(2);

/// Length of the complete MAVLink frame at the start of `b`, `None` if more bytes are needed.
fn frame_len(b: &[u8]) -> Option<usize> {
    match b.first()? {
        0xFD => {
            let len = *b.get(1)? as usize;
            let signed = b.get(2)? & 0x01 != 0;
            Some(12 + len + if signed { 13 } else { 0 })
        }
        0xFE => Some(8 + *b.get(1)? as usize),
        _ => Some(1), // garbage byte: skip it
    }
}

impl MavlinkVehicle {
    pub fn bind(
        addr: SocketAddr,
        system_id: u8,
        component_id: u8,
    ) -> Result<MavlinkVehicle, StandinError> {
        let listener = TcpListener::bind(addr)
            .map_err(|e| StandinError::Io(format!("binding MAVLink TCP {addr}: {e}")))?;
        listener
            .set_nonblocking(true)
            .map_err(|e| StandinError::Io(e.to_string()))?;
        Ok(MavlinkVehicle {
            listener,
            stream: None,
            rx: Vec::new(),
            tx: Vec::new(),
            seq: 0,
            system_id,
            component_id,
            bad_frames: 0,
            received: 0,
            late_steps: 0,
        })
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.listener
            .local_addr()
            .expect("bound listener has an address")
    }

    /// Wait for the companion / ground station to connect, as SITL does before its main loop.
    pub fn wait_client(&mut self, timeout: Duration) -> Result<(), StandinError> {
        let start = Instant::now();
        loop {
            match self.listener.accept() {
                Ok((s, _)) => {
                    s.set_nonblocking(true)
                        .map_err(|e| StandinError::Io(e.to_string()))?;
                    s.set_nodelay(true)
                        .map_err(|e| StandinError::Io(e.to_string()))?;
                    quick_ack(&s);
                    self.stream = Some(s);
                    return Ok(());
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => {
                    if start.elapsed() > timeout {
                        return Err(StandinError::NoClient {
                            addr: self.local_addr(),
                            after: timeout,
                        });
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(e) => return Err(StandinError::Io(format!("accepting MAVLink client: {e}"))),
            }
        }
    }

    /// Everything that has arrived since the last call, in order. A client that went away
    /// is replaced by the next one to connect (as SITL accepts a reconnect).
    pub fn poll(&mut self) -> Vec<(MavHeader, MavMessage)> {
        self.poll_until(None)
    }

    /// [`poll`](Self::poll), but first wait (up to [`LINK_WAIT`]) until `until` bytes in all
    /// have arrived from the client: the simulation's word for what it wrote before this step.
    pub fn poll_until(&mut self, until: Option<u64>) -> Vec<(MavHeader, MavMessage)> {
        let mut closed = false;
        let deadline = Instant::now() + LINK_WAIT;
        if let Some(s) = self.stream.as_mut() {
            let mut buf = [0u8; 8192];
            loop {
                let short = until.is_some_and(|u| self.received < u);
                let left = deadline.saturating_duration_since(Instant::now());
                // Drain without blocking; but bytes the simulation says it sent and that are
                // still in loopback's queue are waited for (woken the moment they land).
                let blocking = short && !left.is_zero();
                let got = if blocking {
                    let r = s
                        .set_nonblocking(false)
                        .and_then(|()| s.set_read_timeout(Some(left)))
                        .and_then(|()| s.read(&mut buf));
                    let _ = s.set_nonblocking(true);
                    r
                } else {
                    s.read(&mut buf)
                };
                match got {
                    Ok(0) => {
                        closed = true;
                        break;
                    }
                    Ok(n) => {
                        self.rx.extend_from_slice(&buf[..n]);
                        self.received += n as u64;
                        quick_ack(s);
                    }
                    Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                        if short {
                            self.late_steps += 1;
                        }
                        break;
                    }
                    Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                    Err(_) => {
                        closed = true;
                        break;
                    }
                }
            }
        }
        if closed {
            self.stream = None;
            self.rx.clear();
            self.received = 0;
        }
        if self.stream.is_none()
            && let Ok((s, _)) = self.listener.accept()
            && s.set_nonblocking(true).is_ok()
        {
            let _ = s.set_nodelay(true);
            quick_ack(&s);
            self.stream = Some(s);
        }
        let mut out = Vec::new();
        let mut at = 0;
        while at < self.rx.len() {
            let Some(n) = frame_len(&self.rx[at..]) else {
                break;
            };
            if at + n > self.rx.len() {
                break;
            }
            let frame = &self.rx[at..at + n];
            if n > 1 {
                match MavlinkReader::new(frame).read_any_message::<MavMessage>() {
                    Ok(m) => out.push(m),
                    Err(_) => self.bad_frames += 1,
                }
            }
            at += n;
        }
        self.rx.drain(..at);
        out
    }

    /// Queue a message (MAVLink 2) for the client; written by [`flush`](Self::flush).
    pub fn send(&mut self, msg: &MavMessage) {
        let header = MavHeader {
            system_id: self.system_id as u32,
            component_id: self.component_id,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        if self.stream.is_some() {
            let _ = mavlink::write_v2_msg(&mut self.tx, header, msg);
        }
    }

    /// Write what the socket takes now; the rest waits for the next step (never blocks).
    pub fn flush(&mut self) {
        let Some(s) = self.stream.as_mut() else {
            self.tx.clear();
            return;
        };
        while !self.tx.is_empty() {
            match s.write(&self.tx) {
                Ok(0) => break,
                Ok(n) => {
                    self.tx.drain(..n);
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(_) => {
                    self.stream = None;
                    self.tx.clear();
                    break;
                }
            }
        }
        // A client that stopped reading must not make us hoard telemetry without bound.
        if self.tx.len() > 4 << 20 {
            self.tx.clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_lengths() {
        assert_eq!(frame_len(&[0xFD, 10, 0]), Some(22));
        assert_eq!(frame_len(&[0xFD, 10, 1]), Some(35));
        assert_eq!(frame_len(&[0xFE, 9]), Some(17));
        assert_eq!(frame_len(&[0x00]), Some(1));
        assert_eq!(frame_len(&[0xFD]), None);
    }
}
