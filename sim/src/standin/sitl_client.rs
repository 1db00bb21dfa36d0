//! The stand-in's side of ArduPilot's JSON SITL physics interface: it is the UDP client, as
//! `arducopter --model JSON` is. 40-byte servo packets out (`u16 magic 18458, u16 frame_rate,
//! u32 frame_count, u16 pwm[16]`, little-endian), `"\n{json}\n"` state back.

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use nalgebra::{UnitQuaternion, Vector3};

use super::StandinError;

pub const SERVO_MAGIC: u16 = 18458;

/// One JSON state, in ArduPilot's frames (NED from home, body FRD).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhysicsState {
    /// Absolute physics time, s.
    pub timestamp: f64,
    pub gyro_frd: Vector3<f64>,
    pub accel_body_frd: Vector3<f64>,
    pub position_ned: Vector3<f64>,
    pub velocity_ned: Vector3<f64>,
    /// Body(FRD)→NED.
    pub attitude: UnitQuaternion<f64>,
    /// `rng_1`, m, if sent.
    pub range: Option<f64>,
    /// `link_bytes`: MAVLink bytes the simulation has written to us before this state (see
    /// `SitlJsonBackend::answer_with_link_bytes`); `None` from other simulators.
    pub link_bytes: Option<u64>,
}

/// Encode a servo packet.
pub fn servo_packet(frame_rate: u16, frame_count: u32, pwm: &[u16; 16]) -> [u8; 40] {
    let mut b = [0u8; 40];
    b[0..2].copy_from_slice(&SERVO_MAGIC.to_le_bytes());
    b[2..4].copy_from_slice(&frame_rate.to_le_bytes());
    b[4..8].copy_from_slice(&frame_count.to_le_bytes());
    for (i, p) in pwm.iter().enumerate() {
        b[8 + 2 * i..10 + 2 * i].copy_from_slice(&p.to_le_bytes());
    }
    b
}

fn vec3(v: &serde_json::Value, key: &str) -> Result<Vector3<f64>, String> {
    let a = v
        .as_array()
        .filter(|a| a.len() == 3)
        .ok_or_else(|| format!("`{key}` is not a 3-vector"))?;
    let f = |i: usize| {
        a[i].as_f64()
            .ok_or_else(|| format!("`{key}`[{i}] is not a number"))
    };
    Ok(Vector3::new(f(0)?, f(1)?, f(2)?))
}

/// Parse the physics reply the way SITL needs it: the required fields (a missing one stops
/// SITL, so here it is an error naming the field); `quaternion` wins over `attitude`.
pub fn parse_state(text: &str) -> Result<PhysicsState, String> {
    let v: serde_json::Value = serde_json::from_str(text.trim())
        .map_err(|e| format!("physics reply is not JSON ({e}): {text:.120}"))?;
    let get = |k: &str| {
        v.get(k)
            .ok_or_else(|| format!("physics reply lacks required `{k}`"))
    };
    let timestamp = get("timestamp")?
        .as_f64()
        .ok_or("`timestamp` is not a number")?;
    let imu = get("imu")?;
    let gyro_frd = vec3(
        imu.get("gyro").ok_or("physics reply lacks `imu.gyro`")?,
        "imu.gyro",
    )?;
    let accel_body_frd = vec3(
        imu.get("accel_body")
            .ok_or("physics reply lacks `imu.accel_body`")?,
        "imu.accel_body",
    )?;
    let position_ned = vec3(get("position")?, "position")?;
    let velocity_ned = vec3(get("velocity")?, "velocity")?;
    let attitude = if let Some(q) = v.get("quaternion") {
        let a = q
            .as_array()
            .filter(|a| a.len() == 4)
            .ok_or("`quaternion` is not [w, x, y, z]")?;
        let c: Vec<f64> = a.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect();
        crate::frames::quat_from_wxyz([c[0], c[1], c[2], c[3]])
    } else if let Some(e) = v.get("attitude") {
        let e = vec3(e, "attitude")?;
        UnitQuaternion::from_euler_angles(e.x, e.y, e.z)
    } else {
        return Err("physics reply lacks `quaternion` and `attitude`".into());
    };
    let range = v.get("rng_1").and_then(|r| r.as_f64());
    let link_bytes = v.get("link_bytes").and_then(|r| r.as_u64());
    Ok(PhysicsState {
        link_bytes,
        timestamp,
        gyro_frd,
        accel_body_frd,
        position_ned,
        velocity_ned,
        attitude,
        range,
    })
}

/// The UDP client, stepping the physics in lockstep.
pub struct SitlClient {
    sock: UdpSocket,
    physics: SocketAddr,
    frame_rate: u16,
    frame_count: u32,
    last_timestamp: Option<f64>,
    give_up_after: Duration,
    buf: Vec<u8>,
    /// Duplicate answers dropped (see [`SitlClient::step`]).
    pub duplicates: u64,
}

impl SitlClient {
    pub fn new(
        physics: SocketAddr,
        frame_rate: u16,
        give_up_after: Duration,
    ) -> Result<SitlClient, StandinError> {
        let sock = UdpSocket::bind("127.0.0.1:0")
            .map_err(|e| StandinError::Io(format!("binding the JSON client socket: {e}")))?;
        // SITL resends the same frame (same count) after about 1 s without a reply.
        sock.set_read_timeout(Some(Duration::from_millis(1000)))
            .map_err(|e| StandinError::Io(e.to_string()))?;
        Ok(SitlClient {
            sock,
            physics,
            frame_rate,
            frame_count: 0,
            last_timestamp: None,
            give_up_after,
            buf: vec![0; 65536],
            duplicates: 0,
        })
    }

    /// Send `pwm`, wait for the state (resending each second, as SITL does, and giving up with
    /// an error after `give_up_after`). Returns the state and the step in seconds (0 on the
    /// first frame; a physics reset, time going backwards, restarts the clock).
    pub fn step(&mut self, pwm: &[u16; 16]) -> Result<(PhysicsState, f64), StandinError> {
        let pkt = servo_packet(self.frame_rate, self.frame_count, pwm);
        let start = Instant::now();
        loop {
            self.sock.send_to(&pkt, self.physics).map_err(|e| {
                StandinError::Io(format!("sending servo packet to {}: {e}", self.physics))
            })?;
            loop {
                match self.sock.recv_from(&mut self.buf) {
                    Ok((n, from)) if from == self.physics => {
                        let text = String::from_utf8_lossy(&self.buf[..n]);
                        let st = parse_state(&text).map_err(StandinError::Physics)?;
                        // The physics' second answer to a frame we resent (its first came
                        // late): taking it as the next frame's state would put us a step
                        // behind the physics for the rest of the run.
                        if self.last_timestamp == Some(st.timestamp) {
                            self.duplicates += 1;
                            continue;
                        }
                        let dt = match self.last_timestamp {
                            None => 0.0,
                            Some(t) if st.timestamp > t => st.timestamp - t,
                            Some(_) => 0.0,
                        };
                        self.last_timestamp = Some(st.timestamp);
                        self.frame_count = self.frame_count.wrapping_add(1);
                        return Ok((st, dt));
                    }
                    Ok(_) => continue,
                    Err(e)
                        if matches!(
                            e.kind(),
                            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                        ) =>
                    {
                        break;
                    }
                    // ICMP port unreachable while the server is not up yet: keep trying.
                    Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {
                        std::thread::sleep(Duration::from_millis(50));
                        break;
                    }
                    Err(e) => {
                        return Err(StandinError::Io(format!("receiving physics state: {e}")));
                    }
                }
            }
            if start.elapsed() >= self.give_up_after {
                return Err(StandinError::Physics(format!(
                    "no physics state from {} for {:?} (frame {})",
                    self.physics, self.give_up_after, self.frame_count
                )));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(t: f64) -> String {
        format!(
            "\n{{\"timestamp\":{t},\"imu\":{{\"gyro\":[0,0,0],\"accel_body\":[0,0,-9.8]}},\"position\":[0,0,0],\"velocity\":[0,0,0],\"quaternion\":[1,0,0,0]}}\n"
        )
    }

    #[test]
    fn a_late_answer_and_its_replay_do_not_put_the_client_a_step_behind() {
        let server = UdpSocket::bind("127.0.0.1:0").unwrap();
        let addr = server.local_addr().unwrap();
        let t = std::thread::spawn(move || {
            let mut c = SitlClient::new(addr, 1200, Duration::from_secs(10)).unwrap();
            let a = c.step(&[1000; 16]).unwrap().0.timestamp;
            let b = c.step(&[1000; 16]).unwrap().0.timestamp;
            (a, b, c.duplicates)
        });
        let mut buf = [0u8; 128];
        // Frame 0 arrives; we answer only after the client has resent it (~1 s), and then
        // answer both packets, as a lockstep physics that replays its last state does.
        let (_, from) = server.recv_from(&mut buf).unwrap();
        let (_, again) = server.recv_from(&mut buf).unwrap();
        assert_eq!(from, again);
        server.send_to(state(0.001).as_bytes(), from).unwrap();
        server.send_to(state(0.001).as_bytes(), from).unwrap();
        // Frame 1 gets its own state.
        let (n, _) = server.recv_from(&mut buf).unwrap();
        assert_eq!(n, 40);
        server.send_to(state(0.002).as_bytes(), from).unwrap();
        let (a, b, dup) = t.join().unwrap();
        assert_eq!(
            (a, b),
            (0.001, 0.002),
            "the replayed state was taken for frame 1"
        );
        assert_eq!(dup, 1);
    }

    #[test]
    fn servo_packet_layout_is_ardupilots() {
        let mut pwm = [1000u16; 16];
        pwm[0] = 1234;
        let b = servo_packet(1200, 7, &pwm);
        assert_eq!(u16::from_le_bytes([b[0], b[1]]), 18458);
        assert_eq!(u16::from_le_bytes([b[2], b[3]]), 1200);
        assert_eq!(u32::from_le_bytes([b[4], b[5], b[6], b[7]]), 7);
        assert_eq!(u16::from_le_bytes([b[8], b[9]]), 1234);
        assert_eq!(u16::from_le_bytes([b[38], b[39]]), 1000);
    }

    #[test]
    fn parses_compact_json_and_names_missing_fields() {
        let t = "\n{\"timestamp\":1.5,\"imu\":{\"gyro\":[0,0,0.1],\"accel_body\":[0,0,-9.81]},\"position\":[1,2,-3],\"velocity\":[0,0,0],\"quaternion\":[1,0,0,0],\"rng_1\":3.0}\n";
        let s = parse_state(t).unwrap();
        assert_eq!(s.timestamp, 1.5);
        assert_eq!(s.position_ned, Vector3::new(1.0, 2.0, -3.0));
        assert_eq!(s.accel_body_frd.z, -9.81);
        assert_eq!(s.range, Some(3.0));
        let e = parse_state("{\"timestamp\":1,\"imu\":{\"gyro\":[0,0,0],\"accel_body\":[0,0,0]},\"position\":[0,0,0],\"quaternion\":[1,0,0,0]}").unwrap_err();
        assert!(e.contains("velocity"), "{e}");
    }
}
