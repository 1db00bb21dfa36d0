"""The physics child: MuJoCo integrates the quadrotor in lockstep with the bench.

The bench (sim::physics::client) starts this with the venv's interpreter and speaks a fixed-size
little-endian binary protocol over stdin/stdout, one request and one reply per step, so that a
round trip costs a few microseconds. Nothing is copied per step: readv scatters each request
straight into MuJoCo's ctrl and xfrc_applied, writev gathers each reply straight from qpos,
qvel and sensordata.

Handshake (bench -> child): b"VOPH", u32 version, u32 xml_len, xml (MJCF, UTF-8).
Handshake (child -> bench): b"VOPH", u32 version, u32 ngeom, u32 nbody, u32 nsensordata,
                            u16 len, MuJoCo version (ASCII).
Request, 112 bytes: u32 op, u32 nsub, f64 payload[13]
  op 1 STEP:      payload = dt_total, thrust[4] (N, actuator order), force[3] (N, world),
                  torque[3] (N m, world); integrates nsub sub-steps of dt_total / nsub.
  op 2 SET_STATE: payload = pos[3], quat[4] (w x y z), linvel[3] (world), angvel[3] (body);
                  no integration; nsub bit 0 set also resets MuJoCo's data (time 0).
  op 3 QUIT.
Reply, 176 bytes: f64 time, qpos[7], qvel[6], accel[3], gyro[3], range, u32 contact_mask,
                  i32 contact_geom.
  accel/gyro/range are MuJoCo's sensors as evaluated during the last sub-step (the state at its
  start, with the commanded forces), range < 0 means the ray hit nothing. contact_mask has bit
  `geom_group` set for every geom the drone touches; contact_geom is the deepest-touched
  non-drone geom id, -1 when there is no contact.

Errors go to stderr and end the process with a non-zero status; the bench reports the last
stderr lines. End of input ends the process quietly (the bench went away: no orphan).
"""

import os
import struct
import sys

VERSION = 1
MAGIC = b"VOPH"
REQ_SIZE = 112
REP_SIZE = 176
OP_STEP, OP_SET_STATE, OP_QUIT = 1, 2, 3


def read_exact(raw, view, n):
    """Fill view[:n] from the raw stdin; False on end of input."""
    got = 0
    while got < n:
        k = raw.readinto(view[got:n])
        if not k:
            return False
        got += k
    return True


def write_all(fd, data):
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def main():
    raw_in = sys.stdin.buffer.raw
    out_fd = sys.stdout.fileno()

    head = bytearray(12)
    if not read_exact(raw_in, memoryview(head), 12):
        return 0
    magic, version, xml_len = struct.unpack("<4sII", head)
    if magic != MAGIC or version != VERSION:
        sys.stderr.write(f"physics.py: bad handshake {magic!r} v{version}, want {MAGIC!r} v{VERSION}\n")
        return 2
    xml_buf = bytearray(xml_len)
    if not read_exact(raw_in, memoryview(xml_buf), xml_len):
        sys.stderr.write("physics.py: input ended inside the model\n")
        return 2

    import numpy as np  # imported after the handshake header so a bad start fails fast
    import mujoco

    try:
        m = mujoco.MjModel.from_xml_string(xml_buf.decode("utf-8"))
    except Exception as e:  # MuJoCo's compiler message names the element and attribute
        sys.stderr.write(f"physics.py: MuJoCo rejected the model: {e}\n")
        return 3
    d = mujoco.MjData(m)

    # Per-dof drag: a free joint's linear dofs are world-frame velocity, its angular dofs
    # body-frame rates, so joint damping is exactly linear and rotational drag in still air
    # (wind arrives as an external force). MuJoCo's Euler integrator treats it implicitly.
    def numeric(name, default):
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, name)
        return float(m.numeric_data[m.numeric_adr[i]]) if i >= 0 else default

    m.dof_damping[0:3] = numeric("drag_linear", 0.0)
    m.dof_damping[3:6] = numeric("drag_angular", 0.0)
    drone = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "drone")
    if drone < 0 or m.nq != 7 or m.nu != 4 or m.nsensordata != 7:
        sys.stderr.write(
            f"physics.py: model needs body 'drone' with a free joint, 4 actuators and "
            f"accelerometer+gyro+rangefinder (nq={m.nq} nu={m.nu} nsensordata={m.nsensordata})\n"
        )
        return 3
    mujoco.mj_forward(m, d)

    ver = mujoco.__version__.encode("ascii")
    write_all(out_fd, MAGIC + struct.pack("<IIIIH", VERSION, m.ngeom, m.nbody, m.nsensordata, len(ver)) + ver)

    qpos, qvel, ctrl, sens = d.qpos, d.qvel, d.ctrl, d.sensordata
    xfrc = d.xfrc_applied[drone]
    geom_body, geom_group = m.geom_bodyid, m.geom_group
    opt = m.opt
    step = mujoco.mj_step

    # Scatter each request straight into MuJoCo's ctrl and xfrc_applied, gather each reply
    # straight from qpos, qvel and sensordata: one readv and one writev per step, no copies.
    head = bytearray(16)  # u32 op, u32 nsub, f64 dt (or the first SET_STATE value)
    # memoryview casts index to plain Python ints and floats (cheaper than numpy scalars).
    head_u32 = memoryview(head)[0:8].cast("I")
    head_f64 = memoryview(head)[8:16].cast("d")
    pad = bytearray(16)
    req_bufs = [head, memoryview(ctrl).cast("B"), memoryview(xfrc).cast("B"), pad]
    assert sum(len(memoryview(b)) for b in req_bufs) == REQ_SIZE

    time_out = np.zeros(1)
    time_mv = memoryview(time_out)
    contact_out = np.array([0, -1], dtype=np.int32)
    rep_bufs = [time_out, qpos, qvel, sens, contact_out]
    assert sum(a.nbytes for a in rep_bufs) == REP_SIZE
    in_fd = raw_in.fileno()
    readv, writev = os.readv, os.writev
    h_now = opt.timestep

    while True:
        n = readv(in_fd, req_bufs)
        if n != REQ_SIZE:
            if n == 0 or not finish_short_read(raw_in, req_bufs, n):
                return 0
        op = head_u32[0]
        if op == OP_STEP:
            nsub = head_u32[1] or 1
            h = head_f64[0] / nsub
            if h != h_now:
                if not h > 0.0:
                    sys.stderr.write(f"physics.py: step dt must be > 0, got {head_f64[0]}\n")
                    return 4
                opt.timestep = h_now = h
            step(m, d, nsub)
        elif op == OP_SET_STATE:
            # The payload landed in ctrl/xfrc: take it out, then clear the forces.
            pay = np.concatenate([[head_f64[0]], ctrl, xfrc, np.frombuffer(pad, dtype=np.float64)])
            ctrl[:] = 0.0
            xfrc[:] = 0.0
            if head_u32[1] & 1:  # a restart: time 0, no forces, no warm start
                mujoco.mj_resetData(m, d)
            qpos[0:7] = pay[0:7]
            qvel[0:6] = pay[7:13]
            mujoco.mj_forward(m, d)
        elif op == OP_QUIT:
            return 0
        else:
            sys.stderr.write(f"physics.py: unknown op {op}\n")
            return 4

        time_mv[0] = d.time
        ncon = d.ncon
        if ncon:
            mask, deepest, best = 0, -1, 1e9
            con = d.contact
            for k in range(ncon):
                g1, g2 = con.geom[k]
                other = g2 if geom_body[g1] == drone else g1
                if geom_body[other] == drone:
                    continue
                mask |= 1 << int(geom_group[other])
                if con.dist[k] < best:
                    best, deepest = con.dist[k], int(other)
            contact_out[0] = mask
            contact_out[1] = deepest
        elif contact_out[1] != -1:
            contact_out[0] = 0
            contact_out[1] = -1
        if writev(out_fd, rep_bufs) != REP_SIZE:
            sys.stderr.write("physics.py: short write of a reply\n")
            return 5


def finish_short_read(raw, bufs, n):
    """A request split across reads (rare on a pipe): read the rest and scatter it."""
    total = sum(len(memoryview(b).cast("B")) for b in bufs)
    rest = bytearray(total - n)
    if not read_exact(raw, memoryview(rest), len(rest)):
        return False
    data = bytearray()
    for b in bufs:
        data += memoryview(b).cast("B")
    data[n:] = rest
    off = 0
    for b in bufs:
        v = memoryview(b).cast("B")
        v[:] = data[off:off + len(v)]
        off += len(v)
    return True

if __name__ == "__main__":
    try:
        sys.exit(main())
    except BrokenPipeError:
        sys.exit(0)
    except KeyboardInterrupt:
        sys.exit(130)
