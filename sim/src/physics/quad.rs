//! The simulated quadrotor: motors, wind and the MuJoCo child behind one `step` call.
//!
//! The bench's clock is sim time in integer microseconds; each step advances it by the step's
//! `dt_us` and MuJoCo by the same amount. Everything here is deterministic: the same PWM
//! sequence gives the same states.

use std::time::{Duration, Instant};

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use scenes::Scenario;

use super::PhysicsError;
use super::client::{ChildOptions, PhysicsClient};
use super::mjcf::{self, Airframe, GRAVITY};
use super::motor::Motors;
use super::protocol::{Hello, Reply, Request};
use super::wind::Wind;
use crate::world::World;

/// The longest MuJoCo integration step, s: SITL's own physics rate (SIM_RATE_HZ = 1200).
pub const MAX_MUJOCO_STEP_S: f64 = 1.0 / 1200.0;

/// How to run the physics.
#[derive(Debug, Clone, PartialEq)]
pub struct PhysicsOptions {
    pub child: ChildOptions,
    /// MuJoCo steps per bench step at least (1: one MuJoCo step per servo frame). A step
    /// longer than [`MAX_MUJOCO_STEP_S`] is split further, so a flight controller that
    /// steps at 400 Hz still gets 1200 Hz integration.
    pub substeps: u32,
    /// Where the drone starts; `None`: resting on the floor at [`default_home`].
    pub start: Option<Pose>,
}

impl Default for PhysicsOptions {
    fn default() -> Self {
        PhysicsOptions {
            child: ChildOptions::default(),
            substeps: 1,
            start: None,
        }
    }
}

/// A pose in the world: body origin (ENU, m) and attitude (body FLU → ENU).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub position: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
}

impl Pose {
    /// Level, at `position`, nose towards ENU yaw `yaw` (0 = east).
    pub fn level(position: Vector3<f64>, yaw: f64) -> Pose {
        Pose {
            position,
            attitude: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        }
    }
}

/// What the drone touches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Contact {
    /// Bit [`mjcf::role_group`] set for each role touched (floor 0, ceiling 1, wall 2,
    /// obstacle 3); 0 when free.
    pub mask: u32,
    /// The most deeply touched solid, an index into `World::solids`.
    pub solid: Option<usize>,
}

impl Contact {
    pub fn any(&self) -> bool {
        self.mask != 0
    }
    pub fn touches(&self, role: crate::world::Role) -> bool {
        self.mask & (1 << mjcf::role_group(role)) != 0
    }
}

/// The true state after a step (ground truth for the bench, input to the sensor models).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// Sim time, µs.
    pub t_us: u64,
    /// Body origin, world ENU, m.
    pub position: Vector3<f64>,
    /// Body FLU → world ENU.
    pub attitude: UnitQuaternion<f64>,
    /// World ENU, m/s.
    pub velocity: Vector3<f64>,
    /// Body rates, FLU, rad/s.
    pub angular_velocity: Vector3<f64>,
    /// Specific force (what an ideal accelerometer reads), body FLU, m/s²: +g up at rest.
    /// Evaluated by MuJoCo during the step (at its start, with its forces applied).
    pub specific_force: Vector3<f64>,
    /// True distance along the body's −z axis to the first solid, m; `None`: nothing hit.
    pub range: Option<f64>,
    pub contact: Contact,
    /// Thrust of motors 1..4 over the step, N.
    pub thrust: [f64; 4],
    /// Air velocity over the step, world ENU, m/s.
    pub wind: Vector3<f64>,
}

/// The resting position of the scene's home: the centre of the first room (or the middle of
/// the first corridor, else the origin), on the floor.
pub fn default_home(s: &Scenario, air: &Airframe) -> Pose {
    let xy = if let Some(r) = s.world.rooms.first() {
        r.center
    } else if let Some(c) = s.world.corridors.first() {
        [(c.from[0] + c.to[0]) / 2.0, (c.from[1] + c.to[1]) / 2.0]
    } else {
        [0.0, 0.0]
    };
    Pose::level(
        Vector3::new(xy[0] as f64, xy[1] as f64, air.rest_height() + 1e-4),
        0.0,
    )
}

/// The quadrotor in its world, stepped in lockstep.
#[derive(Debug)]
pub struct Quad {
    client: PhysicsClient,
    motors: Motors,
    wind: Wind,
    air: Airframe,
    substeps: u32,
    drag_linear: f64,
    start: Pose,
    state: State,
}

impl Quad {
    /// Physics for a scene: its vehicle, its world and its wind faults.
    pub fn for_scenario(s: &Scenario, opts: &PhysicsOptions) -> Result<Quad, PhysicsError> {
        let params = s.vehicle.resolve().ok_or_else(|| {
            PhysicsError::Scene(format!(
                "unknown vehicle preset {:?}",
                s.vehicle.preset.as_deref().unwrap_or("")
            ))
        })?;
        let air = Airframe::new(params);
        let world = World::from_scenario(s);
        let start = opts.start.unwrap_or_else(|| default_home(s, &air));
        Quad::new(&world, air, Wind::from_faults(&s.faults), start, opts)
    }

    /// Physics for an airframe in a world.
    pub fn new(
        world: &World,
        air: Airframe,
        wind: Wind,
        start: Pose,
        opts: &PhysicsOptions,
    ) -> Result<Quad, PhysicsError> {
        let xml = mjcf::build(world, &air, start.position.into());
        let client = PhysicsClient::start(&xml, &opts.child)?;
        let mut q = Quad {
            client,
            motors: Motors::new(&air.params),
            wind,
            air,
            substeps: opts.substeps.max(1),
            drag_linear: air.params.drag_linear as f64,
            start,
            state: State {
                t_us: 0,
                position: start.position,
                attitude: start.attitude,
                velocity: Vector3::zeros(),
                angular_velocity: Vector3::zeros(),
                specific_force: Vector3::new(0.0, 0.0, GRAVITY),
                range: None,
                contact: Contact::default(),
                thrust: [0.0; 4],
                wind: Vector3::zeros(),
            },
        };
        q.reset()?;
        Ok(q)
    }

    /// Back to the start pose at rest, time 0, rotors stopped (a restart of the run).
    pub fn reset(&mut self) -> Result<&State, PhysicsError> {
        self.motors.stop();
        let p = self.start;
        self.set(true, &p, Vector3::zeros(), Vector3::zeros())
    }

    /// Put the drone at a pose with a velocity (ENU) and body rates (FLU), time going on.
    /// The rotors keep their speeds: call [`Quad::motors_mut`]`.settle(..)` for a drone
    /// already flying.
    pub fn place(
        &mut self,
        pose: &Pose,
        velocity: Vector3<f64>,
        rates: Vector3<f64>,
    ) -> Result<&State, PhysicsError> {
        self.set(false, pose, velocity, rates)
    }

    fn set(
        &mut self,
        reset: bool,
        pose: &Pose,
        velocity: Vector3<f64>,
        rates: Vector3<f64>,
    ) -> Result<&State, PhysicsError> {
        let q = pose.attitude;
        let rep = self.client.request(&Request::SetState {
            reset,
            pos: pose.position.into(),
            quat: [q.w, q.i, q.j, q.k],
            vel: velocity.into(),
            rate: rates.into(),
        })?;
        let t_us = if reset { 0 } else { self.state.t_us };
        self.absorb(
            t_us,
            &rep,
            self.motors.thrusts(),
            self.wind.velocity_at(t_us as f64 * 1e-6),
        )
    }

    /// Advance `dt_us` microseconds with motors 1..4 commanded at these PWM values (µs).
    pub fn step(&mut self, pwm: [f64; 4], dt_us: u64) -> Result<&State, PhysicsError> {
        let dt = dt_us as f64 * 1e-6;
        let thrust = self.motors.step(pwm, dt);
        let t0 = self.state.t_us;
        let wind = self.wind.velocity_at(t0 as f64 * 1e-6);
        let force = (wind * self.drag_linear).into();
        let n = self
            .substeps
            .max((dt / MAX_MUJOCO_STEP_S - 1e-9).ceil() as u32);
        let rep = self.client.step(n, dt, &thrust, &force)?;
        self.absorb(t0 + dt_us, &rep, thrust, wind)
    }

    fn absorb(
        &mut self,
        t_us: u64,
        r: &Reply,
        thrust: [f64; 4],
        wind: Vector3<f64>,
    ) -> Result<&State, PhysicsError> {
        let finite = r
            .qpos
            .iter()
            .chain(&r.qvel)
            .chain(&r.accel)
            .all(|v| v.is_finite());
        if !finite {
            return Err(PhysicsError::Diverged {
                t_s: t_us as f64 * 1e-6,
                what: format!("qpos {:?} qvel {:?}", r.qpos, r.qvel),
            });
        }
        let q = &r.qpos;
        self.state = State {
            t_us,
            position: Vector3::new(q[0], q[1], q[2]),
            attitude: UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[4], q[5], q[6])),
            velocity: Vector3::new(r.qvel[0], r.qvel[1], r.qvel[2]),
            angular_velocity: Vector3::new(r.qvel[3], r.qvel[4], r.qvel[5]),
            specific_force: Vector3::from(r.accel),
            range: (r.range >= 0.0).then_some(r.range),
            contact: Contact {
                mask: r.contact_mask,
                solid: usize::try_from(r.contact_geom).ok(),
            },
            thrust,
            wind,
        };
        Ok(&self.state)
    }

    /// The state after the last step.
    pub fn state(&self) -> &State {
        &self.state
    }

    /// The PWM (µs, fractional) at which the four motors together carry the vehicle's weight:
    /// the model's hover PWM.
    pub fn hover_pwm(&self) -> f64 {
        self.motors
            .pwm_for_total_thrust(self.air.params.mass as f64 * GRAVITY)
    }

    pub fn airframe(&self) -> &Airframe {
        &self.air
    }

    pub fn motors_mut(&mut self) -> &mut Motors {
        &mut self.motors
    }

    /// The pose the run starts from (home).
    pub fn start(&self) -> &Pose {
        &self.start
    }

    /// What the child reported at the handshake.
    pub fn hello(&self) -> &Hello {
        self.client.hello()
    }

    /// The physics child's process id (for tests that kill it).
    pub fn child_pid(&self) -> u32 {
        self.client.pid()
    }

    /// How the child's replies reached the bench so far.
    pub fn handovers(&self) -> super::Handovers {
        self.client.handovers()
    }

    /// See [`PhysicsClient::set_busy`]: the bench needs the cores for a while (the VO), so
    /// the lockstep stops spinning.
    pub fn set_busy(&self, busy: bool) {
        self.client.set_busy(busy);
    }

    /// See [`PhysicsClient::child_asleep`].
    pub fn child_asleep(&self) -> bool {
        self.client.child_asleep()
    }
}

/// The figures of [`bench_physics`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct BenchResult {
    /// MuJoCo steps integrated per wall-clock second, round trips included.
    pub steps_per_s: f64,
    /// Lockstep requests (process round trips) per second.
    pub round_trips_per_s: f64,
    pub steps: u64,
    pub substeps: u32,
    pub wall_s: f64,
    /// CPU time of the bench thread's process and the child together per MuJoCo step, µs:
    /// what a step costs regardless of how loaded the machine is (`None` off Linux).
    pub cpu_us_per_step: Option<f64>,
}

/// User + system CPU time of a process so far, s, from /proc (Linux).
fn cpu_seconds(pid: &str) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the parenthesised command name; utime and stime are the 12th and 13th.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    (hz > 0.0).then(|| ticks / hz)
}

/// Hover a scene's vehicle at its take-off altitude (the hold phase that makes up most of a
/// run) for `steps` MuJoCo steps at 1200 Hz (ArduPilot's SIM_RATE_HZ) and measure the rate,
/// child round trips included (start-up excluded).
pub fn bench_physics(
    s: &Scenario,
    steps: u64,
    substeps: u32,
    child: &ChildOptions,
) -> Result<BenchResult, PhysicsError> {
    let substeps = substeps.max(1);
    let params = s
        .vehicle
        .resolve()
        .ok_or_else(|| PhysicsError::Scene("unknown vehicle preset".into()))?;
    let altitude = s
        .mission
        .iter()
        .find_map(|m| match m {
            scenes::MissionStep::Takeoff { altitude, .. } => Some(*altitude as f64),
            _ => None,
        })
        .unwrap_or(1.0);
    let mut start = default_home(s, &Airframe::new(params));
    start.position.z += altitude;
    let opts = PhysicsOptions {
        child: child.clone(),
        substeps,
        start: Some(start),
    };
    let mut q = Quad::for_scenario(s, &opts)?;
    let pwm = [q.hover_pwm(); 4];
    q.motors_mut().settle(pwm);
    let requests = steps.div_ceil(substeps as u64).max(1);
    // One servo frame at 1200 Hz is 833 µs; a request of n sub-steps covers n frames.
    let dt_us = 833 * substeps as u64;
    for _ in 0..100 {
        q.step(pwm, dt_us)?; // warm up caches and the child's code paths
    }
    let child = q.child_pid().to_string();
    let cpu = || Some(cpu_seconds("self")? + cpu_seconds(&child)?);
    let cpu0 = cpu();
    let t = Instant::now();
    for _ in 0..requests {
        q.step(pwm, dt_us)?;
    }
    let wall = t.elapsed().max(Duration::from_nanos(1)).as_secs_f64();
    let total = requests * substeps as u64;
    let cpu_us_per_step = cpu0.zip(cpu()).map(|(a, b)| (b - a) * 1e6 / total as f64);
    Ok(BenchResult {
        steps_per_s: total as f64 / wall,
        round_trips_per_s: requests as f64 / wall,
        steps: total,
        substeps,
        wall_s: wall,
        cpu_us_per_step,
    })
}
