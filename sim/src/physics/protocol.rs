//! The lockstep wire format between the bench and `sim/python/physics.py`: fixed-size,
//! little-endian, one request and one reply per step, exchanged through the shared
//! [`super::mailbox`] page after a handshake over the pipes. The layout is documented in
//! `physics.py`'s header; both sides change together (bump [`VERSION`]).

/// Handshake magic, both directions.
pub const MAGIC: &[u8; 4] = b"VOPH";
/// Protocol version, checked in the handshake.
pub const VERSION: u32 = 2;
/// Request size, bytes.
pub const REQ_SIZE: usize = 112;
/// Reply size, bytes.
pub const REP_SIZE: usize = 176;

const OP_STEP: u32 = 1;
const OP_SET_STATE: u32 = 2;
const OP_QUIT: u32 = 3;

/// One request to the child.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Request {
    /// Integrate `dt` seconds in `substeps` equal MuJoCo steps with these actuator thrusts (N)
    /// and an external world-frame force (N) and torque (N·m) on the drone.
    Step {
        substeps: u32,
        dt: f64,
        thrust: [f64; 4],
        force: [f64; 3],
        torque: [f64; 3],
    },
    /// Put the drone at a state (position ENU, attitude w x y z body→ENU, velocity ENU,
    /// body rates FLU); `reset` also zeroes MuJoCo's time and forces.
    SetState {
        reset: bool,
        pos: [f64; 3],
        quat: [f64; 4],
        vel: [f64; 3],
        rate: [f64; 3],
    },
    /// End the child.
    Quit,
}

impl Request {
    pub fn encode(&self, out: &mut [u8; REQ_SIZE]) {
        out.fill(0);
        let (op, n, pay): (u32, u32, Vec<f64>) = match *self {
            Request::Step {
                substeps,
                dt,
                thrust,
                force,
                torque,
            } => {
                let mut p = vec![dt];
                p.extend(thrust);
                p.extend(force);
                p.extend(torque);
                (OP_STEP, substeps, p)
            }
            Request::SetState {
                reset,
                pos,
                quat,
                vel,
                rate,
            } => {
                let mut p = pos.to_vec();
                p.extend(quat);
                p.extend(vel);
                p.extend(rate);
                (OP_SET_STATE, u32::from(reset), p)
            }
            Request::Quit => (OP_QUIT, 0, Vec::new()),
        };
        out[0..4].copy_from_slice(&op.to_le_bytes());
        out[4..8].copy_from_slice(&n.to_le_bytes());
        for (i, v) in pay.iter().enumerate() {
            out[8 + 8 * i..16 + 8 * i].copy_from_slice(&v.to_le_bytes());
        }
    }

    /// Encode a step without allocating (the hot path).
    pub fn encode_step(
        out: &mut [u8; REQ_SIZE],
        substeps: u32,
        dt: f64,
        thrust: &[f64; 4],
        force: &[f64; 3],
    ) {
        out[0..4].copy_from_slice(&OP_STEP.to_le_bytes());
        out[4..8].copy_from_slice(&substeps.to_le_bytes());
        let vals = [dt, thrust[0], thrust[1], thrust[2], thrust[3]];
        for (i, v) in vals.iter().chain(force).enumerate() {
            out[8 + 8 * i..16 + 8 * i].copy_from_slice(&v.to_le_bytes());
        }
        out[72..96].fill(0); // no external torque
    }
}

/// One reply from the child: MuJoCo's state after the request.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reply {
    /// MuJoCo's time, s.
    pub time: f64,
    /// Free-joint position: x y z (ENU), quaternion w x y z (body→ENU).
    pub qpos: [f64; 7],
    /// Free-joint velocity: linear (ENU world), angular (body FLU).
    pub qvel: [f64; 6],
    /// Accelerometer: specific force, body FLU, m/s².
    pub accel: [f64; 3],
    /// Gyro, body FLU, rad/s.
    pub gyro: [f64; 3],
    /// Ray distance down the body's −z axis, m; negative when nothing was hit.
    pub range: f64,
    /// Bit `group` set for every geom group the drone touches.
    pub contact_mask: u32,
    /// The deepest-touched non-drone geom, −1 for none.
    pub contact_geom: i32,
}

impl Reply {
    pub fn decode(b: &[u8; REP_SIZE]) -> Reply {
        let f = |i: usize| f64::from_le_bytes(b[8 * i..8 * i + 8].try_into().expect("8 bytes"));
        let arr = |a: usize, out: &mut [f64]| {
            for (k, o) in out.iter_mut().enumerate() {
                *o = f(a + k);
            }
        };
        let mut r = Reply {
            time: f(0),
            range: f(20),
            contact_mask: u32::from_le_bytes(b[168..172].try_into().expect("4 bytes")),
            contact_geom: i32::from_le_bytes(b[172..176].try_into().expect("4 bytes")),
            ..Reply::default()
        };
        arr(1, &mut r.qpos);
        arr(8, &mut r.qvel);
        arr(14, &mut r.accel);
        arr(17, &mut r.gyro);
        r
    }
}

/// The child's handshake answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Hello {
    pub version: u32,
    pub ngeom: u32,
    pub nbody: u32,
    pub nsensordata: u32,
    pub mujoco_version: String,
}

/// The handshake the bench sends: magic, version, the MJCF.
pub fn encode_handshake(mjcf: &str) -> Vec<u8> {
    let mut v = Vec::with_capacity(12 + mjcf.len());
    v.extend_from_slice(MAGIC);
    v.extend_from_slice(&VERSION.to_le_bytes());
    v.extend_from_slice(&(mjcf.len() as u32).to_le_bytes());
    v.extend_from_slice(mjcf.as_bytes());
    v
}

/// Size of the fixed part of the child's hello.
pub const HELLO_FIXED: usize = 4 + 4 * 4 + 2;

/// Decode the fixed part of the hello; returns it and the length of the version string.
pub fn decode_hello_fixed(b: &[u8; HELLO_FIXED]) -> Result<(Hello, usize), String> {
    if &b[0..4] != MAGIC {
        return Err(format!("bad hello magic {:?}", &b[0..4]));
    }
    let u = |i: usize| u32::from_le_bytes(b[i..i + 4].try_into().expect("4 bytes"));
    let hello = Hello {
        version: u(4),
        ngeom: u(8),
        nbody: u(12),
        nsensordata: u(16),
        mujoco_version: String::new(),
    };
    if hello.version != VERSION {
        return Err(format!(
            "child speaks protocol v{}, bench v{VERSION}",
            hello.version
        ));
    }
    let n = u16::from_le_bytes([b[20], b[21]]) as usize;
    Ok((hello, n))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_encodings_agree() {
        let (mut a, mut b) = ([0u8; REQ_SIZE], [0u8; REQ_SIZE]);
        let thrust = [1.0, 2.0, 3.0, 4.0];
        let force = [0.5, -0.5, 0.25];
        Request::Step {
            substeps: 3,
            dt: 0.001,
            thrust,
            force,
            torque: [0.0; 3],
        }
        .encode(&mut a);
        Request::encode_step(&mut b, 3, 0.001, &thrust, &force);
        assert_eq!(a, b);
        assert_eq!(u32::from_le_bytes(a[0..4].try_into().unwrap()), OP_STEP);
        assert_eq!(f64::from_le_bytes(a[16..24].try_into().unwrap()), 1.0);
    }

    #[test]
    fn reply_decodes_fields_at_their_offsets() {
        let mut b = [0u8; REP_SIZE];
        for i in 0..21 {
            b[8 * i..8 * i + 8].copy_from_slice(&(i as f64).to_le_bytes());
        }
        b[168..172].copy_from_slice(&5u32.to_le_bytes());
        b[172..176].copy_from_slice(&(-1i32).to_le_bytes());
        let r = Reply::decode(&b);
        assert_eq!(r.time, 0.0);
        assert_eq!(r.qpos, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
        assert_eq!(r.qvel[5], 13.0);
        assert_eq!(r.accel, [14.0, 15.0, 16.0]);
        assert_eq!(r.gyro, [17.0, 18.0, 19.0]);
        assert_eq!(r.range, 20.0);
        assert_eq!((r.contact_mask, r.contact_geom), (5, -1));
    }
}
