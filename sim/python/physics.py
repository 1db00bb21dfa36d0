"""The physics child: MuJoCo integrates the quadrotor in lockstep with the bench.

The bench (sim::physics::client) starts this with the venv's interpreter. The handshake goes
over stdin/stdout; then each step's fixed-size little-endian request and reply go through a
shared memory page (sim::physics::mailbox, descriptor in $VOBENCH_PHYSICS_SHM_FD), so that a
round trip needs no system call: each side posts its message, bumps a sequence number, and
the other spins on it for $VOBENCH_PHYSICS_SPIN_US (yielding the core) before it sleeps on its
pipe with its "sleeping" flag raised; the sender then writes one wake-up byte to that pipe.
Each sleep lasts at most 1 ms (a flag raised just as the other side looked can be missed).

Mailbox layout (bytes): 0 u32 request seq (bench), 64 u32 reply seq (child), 128 u32 child
sleeping, 192 u32 bench sleeping, 256 request, 512 reply, 768 u32 bench busy (no spinning
while set: the bench's next request will be long in coming).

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

import mmap
import os
import select
import struct
import sys
import time

VERSION = 2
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

    shm = mmap.mmap(int(os.environ["VOBENCH_PHYSICS_SHM_FD"]), 4096)
    words = memoryview(shm).cast("I")  # u32 view: [0] req seq, [16] rep seq, [32], [48], [192] flags
    REQ_SEQ, REP_SEQ, CHILD_SLEEPING, BENCH_SLEEPING, BENCH_BUSY = 0, 16, 32, 48, 192
    req = np.frombuffer(shm, dtype=np.uint8, count=REQ_SIZE, offset=256)
    req_u32 = req[0:8].view(np.uint32)
    req_f64 = req[8:].view(np.float64)  # dt (or the first SET_STATE value), ctrl, xfrc, pad
    rep = np.frombuffer(shm, dtype=np.uint8, count=REP_SIZE, offset=512)
    rep_f64 = rep[0:168].view(np.float64)  # time, qpos, qvel, sensordata
    rep_i32 = rep[168:176].view(np.int32)  # contact mask, deepest geom
    # The bench sends 0 where spinning is unsafe (it relies on x86's ordered stores).
    spin_s = int(os.environ.get("VOBENCH_PHYSICS_SPIN_US", "0")) * 1e-6
    in_fd = raw_in.fileno()
    poller = select.poll()
    poller.register(in_fd, select.POLLIN)
    clock, yield_now = time.perf_counter, os.sched_yield
    contact_mask, contact_geom = 0, -1
    h_now = opt.timestep
    seq = 0

    while True:
        # Wait for the next request: spin, then sleep on stdin with our flag raised.
        if words[REQ_SEQ] == seq:
            until = clock() + spin_s
            # Not while the bench says it is busy: the core is the VO's.
            while words[REQ_SEQ] == seq and clock() < until and not words[BENCH_BUSY]:
                yield_now()
            if words[REQ_SEQ] == seq:
                words[CHILD_SLEEPING] = 1
                while words[REQ_SEQ] == seq:
                    if poller.poll(1) and not os.read(in_fd, 64):
                        return 0  # the bench went away
                words[CHILD_SLEEPING] = 0
        seq = words[REQ_SEQ]
        op = int(req_u32[0])
        if op == OP_STEP:
            nsub = int(req_u32[1]) or 1
            dt = float(req_f64[0])
            h = dt / nsub
            if h != h_now:
                if not h > 0.0:
                    sys.stderr.write(f"physics.py: step dt must be > 0, got {dt}\n")
                    return 4
                opt.timestep = h_now = h
            ctrl[:] = req_f64[1:5]
            xfrc[:] = req_f64[5:11]
            step(m, d, nsub)
        elif op == OP_SET_STATE:
            pay = req_f64.copy()
            ctrl[:] = 0.0
            xfrc[:] = 0.0
            if req_u32[1] & 1:  # a restart: time 0, no forces, no warm start
                mujoco.mj_resetData(m, d)
            qpos[0:7] = pay[0:7]
            qvel[0:6] = pay[7:13]
            mujoco.mj_forward(m, d)
        elif op == OP_QUIT:
            return 0
        else:
            sys.stderr.write(f"physics.py: unknown op {op}\n")
            return 4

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
            contact_mask, contact_geom = mask, deepest
        else:
            contact_mask, contact_geom = 0, -1
        rep_f64[0] = d.time
        rep_f64[1:8] = qpos
        rep_f64[8:14] = qvel
        rep_f64[14:21] = sens
        rep_i32[0] = contact_mask
        rep_i32[1] = contact_geom
        words[REP_SEQ] = seq  # after the reply: x86 keeps stores in order
        if words[BENCH_SLEEPING]:
            os.write(out_fd, b"\x01")


if __name__ == "__main__":
    try:
        sys.exit(main())
    except BrokenPipeError:
        sys.exit(0)
    except KeyboardInterrupt:
        sys.exit(130)
