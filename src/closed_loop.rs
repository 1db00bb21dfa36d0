//! One closed-loop run in simulated time: the flight controller steps MuJoCo through the JSON
//! SITL backend; between its steps the bench reads the sensors, captures frames, runs the VO,
//! delivers estimates over MAVLink after their modelled latency, and flies the mission.
//!
//! Determinism with the stand-in: everything the bench sends for a step is written before that
//! step is answered ([`SitlJsonBackend::step_deferred`]), and the stand-in reads MAVLink only at
//! step boundaries; decisions here use sim time and the truth only.

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow};
#[allow(deprecated)]
use bridge::mavlink::dialects::ardupilotmega::{
    MavCmd, MavMessage, MavModeFlag, SET_GPS_GLOBAL_ORIGIN_DATA,
};
use bridge::{BlockingBridge, BridgeConfig, CopterMode, NavEstimate, NavFormat, Telemetry};
use nalgebra::{Isometry3, Matrix3, Translation3, Vector3};
use scenes::Scenario;
use sim::frames;
use sim::physics::{PhysicsOptions, Pose, Quad};
use sim::sensors::Sensors;
use sim::sitl_json::SitlJsonBackend;
use sim::standin::{self, StandinConfig};

use crate::metrics::{TruthSample, VoDiag, VoSample};
use crate::mission::{FcCommand, Mission};

/// Where the external navigation comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NavSource {
    /// The VO under test.
    Vo,
    /// Ground truth at the camera rate: a perfect VO, to test the loop without it.
    Truth,
}

/// Which flight controller flies.
#[derive(Debug, Clone, Default)]
pub enum Autopilot {
    /// The bench's stand-in (`sim::standin`): deterministic, always there.
    #[default]
    Standin,
    /// ArduPilot SITL: this `arducopter` binary, run in `workdir`.
    ArduPilot {
        binary: std::path::PathBuf,
        workdir: std::path::PathBuf,
    },
}

/// Called about every sim second with the sim time, for a progress bar.
pub type ProgressFn = Arc<dyn Fn(f64) + Send + Sync>;

/// How to fly.
#[derive(Clone)]
pub struct LoopOptions {
    pub nav: NavSource,
    pub autopilot: Autopilot,
    pub seed: u64,
    pub duration: f64,
    pub progress: Option<ProgressFn>,
    /// Set from outside (Ctrl-C) to end the run at the next physics step; what was recorded
    /// up to then is kept and the run reports itself interrupted.
    pub cancel: Option<Arc<AtomicBool>>,
    /// Record each frame and its VO estimate for the Rerun viewer (`None`: no work at all).
    pub rerun: Option<crate::rerun_log::Recorder>,
    /// Write the frames, IMU, rangefinder and the camera's true poses the VO flew on as a
    /// EuRoC sequence here, for `vobench vo` to replay.
    pub record_sequence: Option<std::path::PathBuf>,
}

impl LoopOptions {
    pub fn new(nav: NavSource, seed: u64, duration: f64) -> LoopOptions {
        LoopOptions {
            nav,
            autopilot: Autopilot::Standin,
            seed,
            duration,
            progress: None,
            cancel: None,
            rerun: None,
            record_sequence: None,
        }
    }

    fn cancelled(&self) -> bool {
        self.cancel
            .as_ref()
            .is_some_and(|c| c.load(Ordering::Relaxed))
    }
}

/// Everything a run recorded, kept even when the run fails part-way.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    pub truth: Vec<TruthSample>,
    /// True body poses (ENU/FLU) at the truth rate.
    pub gt: Vec<(f64, Isometry3<f64>)>,
    /// VO (or truth-as-nav) estimates as delivered, world frame, by capture time.
    pub nav: Vec<(f64, Isometry3<f64>)>,
    /// The true body pose at each delivered estimate's capture time (pairs with `nav`).
    pub nav_truth: Vec<Isometry3<f64>>,
    pub vo_samples: Vec<VoSample>,
    /// The frontend the VO ran with, as its own configuration says (`None`: truth as nav).
    pub vo_frontend: Option<&'static str>,
    /// The flight controller's belief (LOCAL_POSITION_NED, converted), by its own time stamp.
    pub ekf: Vec<(f64, Vector3<f64>)>,
    pub vo_ms: Vec<f64>,
    /// Wall ms the loop thread spent on each frame's rendering (submit and the wait for it).
    pub render_ms: Vec<f64>,
    /// Wall ms from each rendered frame's capture to its VO's start: the image rendering
    /// beside the lockstep, which steps on to the estimate's due time (the VO starts at the
    /// later of the two). A frame's wall time is this, its VO, and the lockstep from the VO's
    /// end to the next capture.
    pub capture_to_vo_ms: Vec<f64>,
    pub events: Vec<(f64, String)>,
    /// First contact with a wall, box or pillar: (sim time, what).
    pub collision: Option<(f64, String)>,
    pub landed_at: Option<f64>,
    /// How each goto and yaw step of the mission ended.
    pub step_ends: Vec<crate::mission::StepEnd>,
    pub armed_ever: bool,
    pub sim_time: f64,
    pub wall_s: f64,
    /// Wall time before the first step: the renderer, materials, physics and flight
    /// controller starting.
    pub setup_s: f64,
    /// CPU time from the first step to the last, by who spent it (Linux only).
    pub cpu: Option<crate::cpu::Split>,
    /// The run was stopped from outside (Ctrl-C) before its end.
    pub interrupted: bool,
    /// Failsafes the flight controller entered (its own count, when it reports one).
    pub failsafes: u32,
    /// When the first failsafe began, s (the flight controller's own record).
    pub failsafe_at: Option<f64>,
    /// Every STATUSTEXT the flight controller sent, in order (its own record).
    pub fc_statustext: Vec<String>,
    /// Every external-nav pose message the flight controller got: (sim time it read it, its
    /// time stamp), µs (its own record).
    pub fc_nav_received: Vec<(u64, u64)>,
    pub vo_resets: u32,
    pub vo_frames: u64,
    pub vo_tracked_frames: u64,
    pub flight_controller: String,
    /// The GPU adapter that rendered, when frames were rendered.
    pub adapter: Option<String>,
}

impl Recording {
    /// The flight controller's failsafe messages (its STATUSTEXT, without the `FC: ` mark),
    /// with the sim time each arrived.
    pub fn failsafe_messages(&self) -> impl Iterator<Item = (f64, &str)> {
        self.events.iter().filter_map(|(t, e)| {
            e.strip_prefix("FC: ")
                .filter(|m| m.to_lowercase().contains("failsafe"))
                .map(|m| (*t, m))
        })
    }
}

/// The stand-in steps at ArduCopter's main-loop rate (SCHED_LOOP_RATE = 400 Hz) rather than
/// SITL's 1200 Hz physics rate: a third of the lockstep round trips, each integrated in 1200 Hz
/// MuJoCo sub-steps (`sim::physics::MAX_MUJOCO_STEP_S`), so the air and the airframe are
/// integrated as finely as before. ArduPilot SITL keeps its own rate.
const STANDIN_RATE_HZ: f32 = 400.0;
/// The truth is recorded at this rate (and at every frame), Hz.
const TRUTH_RATE_HZ: f64 = 50.0;
/// Above this height (m) the drone has flown; back below 0.05 m and slower than
/// [`AT_REST_M_S`] it has landed.
const AIRBORNE_M: f64 = 0.2;
const AT_REST_M_S: f64 = 0.05;
/// How long the bench waits for the flight controller's next servo packet (wall clock).
const FC_TIMEOUT: Duration = Duration::from_secs(10);
/// The EKF origin (any fixed point: there is no GPS indoors).
const ORIGIN: (f64, f64, f64) = (-35.363261, 149.165230, 584.0);

/// The parameters a run gives the flight controller: external nav for position, velocity,
/// height and yaw; no GPS (ARDUPILOT.md).
pub fn external_nav_params() -> Vec<(String, f32)> {
    [
        ("VISO_TYPE", 1.0),
        ("EK3_SRC1_POSXY", 6.0),
        ("EK3_SRC1_VELXY", 6.0),
        ("EK3_SRC1_POSZ", 6.0),
        // No vertical velocity source: "GPS" (ArduPilot's default) refuses to arm without one.
        ("EK3_SRC1_VELZ", 0.0),
        ("EK3_SRC1_YAW", 6.0),
        ("GPS1_TYPE", 0.0),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

/// Fly `scene` with the flight controller `opts.autopilot` names. On failure the error comes
/// (boxed) with what was recorded up to then.
pub fn fly(
    scene: &Scenario,
    opts: &LoopOptions,
) -> Result<Recording, Box<(anyhow::Error, Recording)>> {
    let mut rec = Recording {
        flight_controller: match opts.autopilot {
            Autopilot::Standin => standin::IDENTITY.to_string(),
            Autopilot::ArduPilot { .. } => "ArduPilot SITL".to_string(),
        },
        ..Default::default()
    };
    let started = Instant::now();
    let result = fly_inner(scene, opts, &mut rec, started);
    rec.wall_s = started.elapsed().as_secs_f64();
    match result {
        Ok(()) => Ok(rec),
        Err(e) => Err(Box::new((e, rec))),
    }
}

/// The flight controller flying a run. Both speak the same two interfaces (JSON physics as
/// the UDP client, MAVLink as a TCP server); they differ in how they start and stop and in
/// who keeps the record of what happened.
enum Fc {
    Standin(standin::StandinHandle),
    ArduPilot(sim::ardupilot::ArduPilotHandle),
}

impl Fc {
    fn start(scene: &Scenario, opts: &LoopOptions, physics_addr: SocketAddr) -> Result<Fc> {
        Ok(match &opts.autopilot {
            Autopilot::Standin => Fc::Standin(
                standin::spawn(StandinConfig {
                    mavlink_addr: SocketAddr::from(([127, 0, 0, 1], 0)),
                    physics_addr,
                    seed: opts.seed,
                    defaults: {
                        let mut d = external_nav_params();
                        d.push(("SIM_RATE_HZ".into(), STANDIN_RATE_HZ));
                        d
                    },
                    client_timeout: Duration::from_secs(10),
                    physics_timeout: FC_TIMEOUT,
                    max_sim_time_s: Some(opts.duration + 1.0),
                })
                .map_err(|e| anyhow!("{e}"))?,
            ),
            Autopilot::ArduPilot { binary, workdir } => {
                let mut params = external_nav_params();
                params.extend(ardupilot_vehicle_params(scene));
                Fc::ArduPilot(
                    sim::ardupilot::spawn(&sim::ardupilot::ArduPilotConfig {
                        binary: binary.clone(),
                        workdir: workdir.clone(),
                        physics_port: physics_addr.port(),
                        params,
                        home: (ORIGIN.0, ORIGIN.1, ORIGIN.2, 90.0),
                        start_timeout: Duration::from_secs(20),
                    })
                    .map_err(|e| anyhow!("{e}"))?,
                )
            }
        })
    }

    fn mavlink_addr(&self) -> SocketAddr {
        match self {
            Fc::Standin(h) => h.mavlink_addr,
            Fc::ArduPilot(h) => h.mavlink_addr,
        }
    }
}

/// ArduPilot's motor parameters for the scene's airframe, so its mixer linearises the same
/// thrust curve the physics flies (the stand-in reads them from the scene itself).
fn ardupilot_vehicle_params(scene: &Scenario) -> Vec<(String, f32)> {
    let mut p = vec![("SIM_RATE_HZ".to_string(), 1200.0)];
    if let Some(v) = scene.vehicle.resolve() {
        p.push(("MOT_THST_EXPO".into(), v.thrust_expo));
    }
    p
}

fn fly_inner(
    scene: &Scenario,
    opts: &LoopOptions,
    rec: &mut Recording,
    started: Instant,
) -> Result<()> {
    // Physics: the drone rests on the floor at the origin, nose east (the scene convention).
    let air = sim::physics::Airframe::new(
        scene
            .vehicle
            .resolve()
            .ok_or_else(|| anyhow!("unknown vehicle preset"))?,
    );
    let home = Pose::level(Vector3::new(0.0, 0.0, air.rest_height() + 1e-4), 0.0);
    let physics = PhysicsOptions {
        start: Some(home),
        ..PhysicsOptions::default()
    };
    let quad = Quad::for_scenario(scene, &physics).context("starting MuJoCo physics")?;
    let sensors = Sensors::for_scenario(scene, opts.seed);
    let mut backend = SitlJsonBackend::bind("127.0.0.1:0", quad, sensors)
        .context("binding the JSON SITL backend")?;
    let physics_addr = backend.local_addr()?;

    // The renderer first: its set-up takes seconds on a loaded machine, and the flight
    // controller gives up on physics that does not answer for FC_TIMEOUT once it runs.
    let mut camera = match opts.nav {
        NavSource::Vo => Some(CameraInLoop::new(scene, opts, opts.rerun.as_ref())?),
        NavSource::Truth => None,
    };
    if let Some(c) = &camera {
        rec.adapter = Some(c.adapter.clone());
        rec.vo_frontend = Some(c.vo.config().frontend.name());
    }
    let mut fc = Some(Fc::start(scene, opts, physics_addr)?);
    let is_standin = matches!(fc, Some(Fc::Standin(_)));
    let mavlink_addr = fc.as_ref().map(Fc::mavlink_addr).expect("started");
    let link = BlockingBridge::connect(
        &format!("tcpout:{mavlink_addr}"),
        BridgeConfig {
            nav_format: match scene.link.message {
                scenes::NavMessage::VisionPosition => NavFormat::VisionPosition,
                scenes::NavMessage::Odometry => NavFormat::Odometry,
            },
            faults: crate::faults::link_faults(scene, opts.seed),
            ..BridgeConfig::default()
        },
    )
    .map_err(|e| anyhow!("connecting to the flight controller at {mavlink_addr}: {e}"))?;
    let mut telemetry = link.subscribe();

    let home_xyz = home.position;
    let mut mission = Mission::new(&scene.mission);
    if !is_standin {
        mission = mission.wait_for_armed();
    }
    let mut fc_armed = false;
    let mut airborne = false;
    let duration_us = (opts.duration * 1e6) as u64;
    let link_period_us = (1e6 / scene.link.rate as f64).round() as u64;
    let latency_us = (scene.vo.latency as f64 * 1e6).round() as u64;
    let mut next_frame_us = 0u64;
    let mut next_truth_us = 0u64;
    let mut next_progress = 1.0;
    let mut offer = NavOffer {
        last_us: None,
        period_us: link_period_us,
        latency_us,
    };
    // (deliver at, estimate, its world pose, the truth at capture)
    let mut pending: PendingNav = VecDeque::new();
    let mut origin_sent = false;
    let mut next_origin_us = 0u64;
    let mut last_t;
    // Each fault's start and end, logged at the first step at or after its time.
    let mut fault_events: VecDeque<(f64, String)> =
        crate::faults::events(scene, opts.duration).into();

    rec.setup_s = started.elapsed().as_secs_f64();
    let physics_pid = backend.quad().child_pid();
    let cpu_at_start = crate::cpu::Sample::now(Some(physics_pid));
    loop {
        let step = backend
            .step_deferred(FC_TIMEOUT)
            .map_err(|e| anyhow!("physics backend: {e}"))?
            .ok_or_else(|| {
                anyhow!(
                    "the flight controller sent no servo packet for {FC_TIMEOUT:?}: it died or hung"
                )
            })?;
        let s = step.state;
        let t_us = s.t_us;
        let t = t_us as f64 * 1e-6;
        last_t = t;
        let pose = Isometry3::from_parts(Translation3::from(s.position - home_xyz), s.attitude);

        if let Some(c) = camera.as_mut() {
            c.remember_pose(
                t_us,
                Isometry3::from_parts(Translation3::from(s.position), s.attitude),
            );
        }
        if let Some(c) = camera.as_mut()
            && scene.vo.use_imu
        {
            let imu = step.readings.imu;
            c.imu.push(vo::ImuSample {
                t_us: imu.t_us,
                gyro: [imu.gyro.x, imu.gyro.y, imu.gyro.z],
                accel: [imu.accel.x, imu.accel.y, imu.accel.z],
            });
        }

        while fault_events.front().is_some_and(|(at, _)| *at <= t) {
            rec.events
                .push(fault_events.pop_front().expect("front exists"));
        }

        // ArduPilot takes the origin only once its EKF runs: resend it each second until armed.
        if !origin_sent || (!is_standin && !fc_armed && t_us >= next_origin_us) {
            next_origin_us = t_us + 1_000_000;
            if !origin_sent && !is_standin {
                // Its version string (STATUSTEXT) names the flight controller in the report.
                link_send(
                    &link,
                    &command_long(MavCmd::MAV_CMD_DO_SEND_BANNER, [0.0; 7]),
                )?;
            }
            link_send(&link, &origin_msg())?;
            origin_sent = true;
        }

        // Collisions: anything but the floor counts.
        if rec.collision.is_none() && s.contact.any() {
            let what = [
                (sim::world::Role::Wall, "a wall"),
                (sim::world::Role::Obstacle, "an obstacle"),
                (sim::world::Role::Ceiling, "the ceiling"),
            ]
            .iter()
            .find(|(r, _)| s.contact.touches(*r))
            .map(|(_, w)| *w);
            if let Some(what) = what {
                rec.collision = Some((t, what.to_string()));
                rec.events.push((t, format!("collision with {what}")));
            }
        }

        if t_us >= next_truth_us {
            rec.truth.push(TruthSample {
                t,
                position: pose.translation.vector,
                hold_setpoint: mission.hold_setpoint(),
            });
            rec.gt.push((t, pose));
            next_truth_us += (1e6 / TRUTH_RATE_HZ) as u64;
        }

        // A camera frame: the estimate is ready `latency` later.
        if t_us >= next_frame_us {
            next_frame_us = sim::render::next_frame_us(scene, next_frame_us);
            match opts.nav {
                NavSource::Truth => {
                    if offer.due(t_us) {
                        let est = truth_nav(t_us, &pose, &s.velocity);
                        pending.push_back((t_us + latency_us, est, pose, pose));
                    }
                }
                NavSource::Vo => {
                    let cam = camera.as_mut().expect("camera in the loop with --nav vo");
                    // A frame still in the renderer is finished first (never later than due).
                    if let Some(done) = finish_frame(cam, &backend, rec)? {
                        offer.take(done, rec, &mut pending);
                    }
                    let world_from_body =
                        Isometry3::from_parts(Translation3::from(s.position), s.attitude);
                    let range = scene
                        .vo
                        .use_rangefinder
                        .then_some(step.readings.range)
                        .flatten();
                    // The optical centre's velocity: the body's plus its turn × the lever.
                    let lever = cam.model.body_from_camera.translation.vector;
                    let velocity = s.velocity + s.attitude * s.angular_velocity.cross(&lever);
                    cam.begin(scene, t_us, &world_from_body, range, pose, velocity)?;
                }
            }
        }
        // The VO runs on a frame when its estimate is due (capture + latency), so the renderer
        // works on it meanwhile, beside the physics; delivery times are the same either way.
        if let Some(cam) = camera.as_mut()
            && cam.due(t_us, latency_us)
            && let Some(done) = finish_frame(cam, &backend, rec)?
        {
            offer.take(done, rec, &mut pending);
        }
        while pending.front().is_some_and(|(due, ..)| *due <= t_us) {
            let (_, est, world_pose, truth) = pending.pop_front().unwrap();
            link.send_nav(&est, t_us).map_err(|e| anyhow!("{e}"))?;
            rec.nav.push((est.time_usec as f64 * 1e-6, world_pose));
            rec.nav_truth.push(truth);
        }
        link.advance(t_us).map_err(|e| anyhow!("{e}"))?;

        // The mission.
        let (_, _, yaw) = s.attitude.euler_angles();
        mission.set_armed(fc_armed);
        for cmd in mission.update(t, pose.translation.vector, yaw) {
            if !matches!(cmd, FcCommand::Target { .. }) {
                rec.events.push((t, format!("{cmd:?}")));
            }
            link_send(&link, &command_msg(&cmd))?;
        }
        for e in &mission.step_ends()[rec.step_ends.len()..] {
            let what = match (e.reached, e.miss_m) {
                (true, _) => "reached".to_string(),
                (false, Some(m)) => format!("not reached: {m:.2} m from its end, moving on"),
                (false, None) => "heading not reached, moving on".to_string(),
            };
            rec.events
                .push((e.at, format!("mission step {} {what}", e.index + 1)));
            rec.step_ends.push(e.clone());
        }
        if rec.landed_at.is_none()
            && let Some(l) = mission.landed_at()
        {
            rec.landed_at = Some(l);
            rec.events.push((l, "landed".into()));
        }

        // Telemetry: the flight controller's belief, modes, refusals.
        for ev in BlockingBridge::try_events(&mut telemetry) {
            if let Telemetry::Disconnected { reason } = ev {
                return Err(anyhow!(
                    "MAVLink link to the flight controller lost: {reason}"
                ));
            }
            if let Telemetry::Heartbeat { armed, .. } = &ev {
                fc_armed = *armed;
            }
            record_telemetry(rec, ev, t);
        }
        // Landed is landed, whoever flew it down: a failsafe landing that comes to rest on the
        // ground before the mission's own land step counts (the land step's touchdown above is
        // the other way). Judged on the truth, not on telemetry, whose arrival step varies.
        let z = pose.translation.vector.z;
        airborne |= z > AIRBORNE_M;
        if rec.landed_at.is_none() && airborne && z < 0.05 && s.velocity.norm() < AT_REST_M_S {
            rec.landed_at = Some(t);
            rec.events
                .push((t, "landed (at rest on the ground after flying)".into()));
        }

        // The run ends at its duration, a second after landing, a second after a crash (what
        // follows a crash measures nothing a user needs), or on Ctrl-C. The stand-in is told
        // before this step is answered, so it ends after exactly this step, every time.
        let cancelled = opts.cancelled();
        let last = cancelled
            || t_us >= duration_us + (mission.clock_offset() * 1e6) as u64
            || (mission.is_done() && mission.landed_at().is_some_and(|l| t > l + 1.0))
            || rec.collision.as_ref().is_some_and(|(c, _)| t > c + 1.0);
        // CPU is read while the stand-in and the physics child still wait on this step.
        if last
            && let (Some(a), Some(b)) = (&cpu_at_start, crate::cpu::Sample::now(Some(physics_pid)))
        {
            rec.cpu = Some(b.since(a));
        }
        // Everything for this step is written; the stand-in reads it all before stepping.
        match fc.as_ref() {
            Some(Fc::Standin(h)) => {
                if last {
                    h.stop();
                }
                backend.answer_with_link_bytes(link.bytes_sent())
            }
            _ => backend.answer(),
        }
        .map_err(|e| anyhow!("physics backend: {e}"))?;
        if t >= next_progress {
            if let Some(p) = &opts.progress {
                p(t);
            }
            next_progress += 1.0;
        }
        if cancelled {
            rec.interrupted = true;
            rec.events.push((t, "interrupted".into()));
        }
        if last {
            break;
        }
    }
    rec.sim_time = last_t;
    // The last frame's estimate comes too late to deliver, but it is the VO's answer to a
    // frame it saw: record it.
    if let Some(cam) = camera.as_mut()
        && let Some(done) = cam.finish(rec)?
    {
        offer.take(done, rec, &mut pending);
    }
    if let Some(seq) = camera.as_mut().and_then(|c| c.sequence.as_mut()) {
        let mav0 = seq.finish()?;
        rec.events
            .push((last_t, format!("sequence recorded in {}", mav0.display())));
    }
    match fc.take().expect("started") {
        Fc::Standin(h) => {
            let report = h.join().map_err(|e| anyhow!("{e}"))?;
            drain_telemetry(rec, &mut telemetry, last_t);
            link.close();
            rec.events
                .push((last_t, format!("flight controller: {}", report.identity)));
            // The flight controller's own record, not telemetry, decides what the verdict
            // uses: what the bench read when depends on loopback timing.
            rec.armed_ever = report.armed_at_s.is_some();
            rec.failsafes = report.failsafes;
            rec.failsafe_at = report.failsafe_at_s;
            rec.fc_statustext = report.statustext;
            rec.fc_nav_received = report.nav_received;
        }
        Fc::ArduPilot(h) => {
            // SITL keeps no report: its telemetry is the record (read as it came). Killing
            // it closes the link, which ends the drain.
            let tail = h.finish();
            drain_telemetry(rec, &mut telemetry, last_t);
            link.close();
            rec.fc_statustext = rec
                .events
                .iter()
                .filter_map(|(_, e)| e.strip_prefix("FC: ").map(str::to_string))
                .collect();
            if let Some(v) = rec
                .fc_statustext
                .iter()
                .find(|t| t.starts_with("ArduCopter V"))
            {
                rec.flight_controller = format!("ArduPilot SITL: {v}");
            }
            let failsafes: Vec<f64> = rec.failsafe_messages().map(|(t, _)| t).collect();
            rec.failsafes = failsafes.len() as u32;
            rec.failsafe_at = failsafes.first().copied();
            rec.events.push((
                last_t,
                format!(
                    "flight controller: {}; its last output:\n{tail}",
                    rec.flight_controller
                ),
            ));
        }
    }
    Ok(())
}

/// After the flight controller stopped and closed the link, take in every message it sent,
/// so the recording does not depend on how far the reader had got.
fn drain_telemetry(rec: &mut Recording, telemetry: &mut bridge::TelemetryRx, last_t: f64) {
    let deadline = Instant::now() + Duration::from_secs(2);
    'drain: while Instant::now() < deadline {
        for ev in BlockingBridge::try_events(telemetry) {
            if matches!(ev, Telemetry::Disconnected { .. }) {
                break 'drain;
            }
            record_telemetry(rec, ev, last_t);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Take in one telemetry message received at bench time `t`.
fn record_telemetry(rec: &mut Recording, ev: Telemetry, t: f64) {
    match ev {
        Telemetry::LocalPosition {
            time_boot_ms,
            position_ned,
            ..
        } => {
            let p = frames::ned_to_enu(Vector3::new(
                position_ned[0] as f64,
                position_ned[1] as f64,
                position_ned[2] as f64,
            ));
            rec.ekf.push((time_boot_ms as f64 * 1e-3, p));
        }
        Telemetry::StatusText { text, .. } => rec.events.push((t, format!("FC: {text}"))),
        Telemetry::Heartbeat { armed, .. } => rec.armed_ever |= armed,
        Telemetry::CommandAck { command, result }
            if result
                != bridge::mavlink::dialects::ardupilotmega::MavResult::MAV_RESULT_ACCEPTED =>
        {
            rec.events
                .push((t, format!("FC refused {command:?}: {result:?}")));
        }
        _ => {}
    }
}

/// Finish the frame in flight (the VO runs on it) with the lockstep told the bench is busy
/// meanwhile: the physics child, which spins on the mailbox after each reply, sleeps instead,
/// leaving both cores to the VO's threads.
fn finish_frame(
    cam: &mut CameraInLoop,
    backend: &SitlJsonBackend,
    rec: &mut Recording,
) -> Result<Option<Estimated>> {
    backend.quad().set_busy(true);
    let done = cam.finish(rec);
    backend.quad().set_busy(false);
    done
}

/// The camera and the VO riding on the drone: renders each frame from the pose at capture
/// (with the faults in force), then runs the VO on it.
struct CameraInLoop {
    world: sim::world::World,
    renderer: sim::render::Renderer,
    /// The camera the renderer draws (the truth).
    model: sim::camera::CameraModel,
    /// The scene's faults (a miscalibration changes what the VO is told).
    faults: Vec<scenes::Fault>,
    vo: vo::Vo,
    imu: Vec<vo::ImuSample>,
    last: Vec<u8>,
    frame_index: u64,
    adapter: String,
    /// The body's recent world poses, for motion blur over the exposure.
    recent: PoseHistory,
    in_flight: Option<InFlight>,
    rerun: Option<crate::rerun_log::FrameLog>,
    sequence: Option<SequenceOut>,
}

/// The flight being written as a EuRoC sequence (`--record-sequence`); a run that fails
/// part-way still writes what it flew (on drop).
struct SequenceOut {
    writer: Option<crate::dataset::euroc_writer::EurocWriter>,
    imu: scenes::Imu,
    rangefinder: Option<scenes::Rangefinder>,
}

impl SequenceOut {
    /// Writes the CSV files; returns the `mav0` folder (once: a second call is an error).
    fn finish(&mut self) -> Result<std::path::PathBuf> {
        let w = self
            .writer
            .take()
            .ok_or_else(|| anyhow!("the sequence was already written"))?;
        w.finish(
            &self.imu,
            "vobench simulated IMU of the body flying in the closed loop (FLU)",
            self.rangefinder.as_ref(),
        )
    }
}

impl Drop for SequenceOut {
    fn drop(&mut self) {
        if self.writer.is_some()
            && let Err(e) = self.finish()
        {
            eprintln!("--record-sequence: {e:#}");
        }
    }
}

/// The body's world poses at the last physics steps, by sim time.
#[derive(Default)]
struct PoseHistory(VecDeque<(u64, Isometry3<f64>)>);

impl PoseHistory {
    fn push(&mut self, t_us: u64, world_from_body: Isometry3<f64>) {
        self.0.push_back((t_us, world_from_body));
        while self
            .0
            .front()
            .is_some_and(|(t, _)| t + BLUR_HISTORY_US < t_us)
        {
            self.0.pop_front();
        }
    }

    /// The pose at `t_us`, interpolated between the steps around it; the oldest one before the
    /// history, `None` after its end.
    fn at(&self, t_us: f64) -> Option<Isometry3<f64>> {
        let k = self.0.iter().position(|(t, _)| *t as f64 >= t_us)?;
        let (t1, p1) = self.0[k];
        if k == 0 || t1 as f64 == t_us {
            return Some(p1);
        }
        let (t0, p0) = self.0[k - 1];
        let a = (t_us - t0 as f64) / (t1 - t0).max(1) as f64;
        Some(p0.lerp_slerp(&p1, a))
    }
}

/// The scene's `[vo]` settings on a VO configuration: what the loop flies with, and what
/// `vobench vo` replays a recorded flight with.
pub fn apply_vo_settings(cfg: &mut vo::VoConfig, s: &scenes::VoSettings) {
    cfg.max_features = s.max_features as usize;
    cfg.frontend = vo_frontend(s.frontend);
    if let Some(p) = s.triangulation_parallax {
        cfg.triangulation_parallax_deg = p as f64;
    }
    if let Some(k) = s.local_ba_keyframes {
        cfg.local_ba_keyframes = k as usize;
    }
}

/// What `--record-sequence` writes beside `mav0/` as `vo.toml`: the VO's settings and seed
/// in the flight, so `vobench vo` replays it with the same VO.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReplaySettings {
    pub seed: u64,
    pub vo: scenes::VoSettings,
}

/// The replay settings' file name, in the sequence's folder.
pub const REPLAY_SETTINGS: &str = "vo.toml";

/// The scene's `vo.frontend` as the VO crate names it.
pub fn vo_frontend(f: scenes::Frontend) -> vo::Frontend {
    match f {
        scenes::Frontend::Klt => vo::Frontend::Klt,
        scenes::Frontend::Orb => vo::Frontend::Orb,
    }
}

/// How much pose history motion blur may reach back over, µs.
const BLUR_HISTORY_US: u64 = 200_000;

impl CameraInLoop {
    fn new(
        scene: &Scenario,
        opts: &LoopOptions,
        rerun: Option<&crate::rerun_log::Recorder>,
    ) -> Result<CameraInLoop> {
        let seed = opts.seed;
        let world = sim::world::World::from_scenario(scene);
        let gpu = std::sync::Arc::new(sim::render::Gpu::new().map_err(|e| anyhow!("{e}"))?);
        let adapter = gpu.adapter_info();
        let renderer = sim::render::Renderer::new(
            gpu,
            &world,
            &scene.camera,
            sim::render::RenderOptions::default(),
        )
        .map_err(|e| anyhow!("{e}"))?;
        let model = sim::camera::CameraModel::from_scene(&scene.camera);
        let mut cfg = vo::VoConfig::new(crate::faults::told_camera(&model, &scene.faults, 0.0));
        cfg.body_from_camera = model.body_from_camera;
        apply_vo_settings(&mut cfg, &scene.vo);
        // With a rangefinder, claim only metric positions (the flight controller flies on them).
        cfg.require_metric_scale = scene.rangefinder.is_some() && scene.vo.use_rangefinder;
        cfg.seed = seed;
        let vo = vo::Vo::new(cfg).map_err(|e| anyhow!("VO configuration: {e}"))?;
        let rerun = rerun
            .map(|r| crate::rerun_log::FrameLog::new(r, crate::rerun_log::TRUTH, &(&model).into()))
            .transpose()?;
        let sequence = opts
            .record_sequence
            .as_ref()
            .map(|dir| -> Result<SequenceOut> {
                let sheet = crate::dataset::euroc_writer::CameraSheet {
                    source: &format!("vobench run of {} (seed {seed})", scene.name),
                    rate_hz: scene.camera.rate,
                    // What the VO is told at the start (a miscalibration included).
                    intrinsics: vo.config().camera,
                    body_from_camera: model.body_from_camera,
                };
                let rangefinder = scene.rangefinder.filter(|_| scene.vo.use_rangefinder);
                let settings = ReplaySettings {
                    seed,
                    vo: scene.vo.clone(),
                };
                let writer = crate::dataset::euroc_writer::EurocWriter::create(
                    dir,
                    &sheet,
                    rangefinder.is_some(),
                )?;
                let text = format!(
                    "# The VO's settings and seed flying {} in the closed loop: `vobench vo` \
                     replays the sequence with them.\n{}",
                    scene.name,
                    toml::to_string(&settings).context("writing the VO settings")?
                );
                let file = dir.join(REPLAY_SETTINGS);
                std::fs::write(&file, text)
                    .with_context(|| format!("writing {}", file.display()))?;
                Ok(SequenceOut {
                    writer: Some(writer),
                    imu: scene.imu,
                    rangefinder,
                })
            })
            .transpose()?;
        Ok(CameraInLoop {
            world,
            renderer,
            model,
            faults: scene.faults.clone(),
            vo,
            imu: Vec::new(),
            last: Vec::new(),
            frame_index: 0,
            adapter,
            recent: PoseHistory::default(),
            in_flight: None,
            rerun,
            sequence,
        })
    }

    fn remember_pose(&mut self, t_us: u64, world_from_body: Isometry3<f64>) {
        self.recent.push(t_us, world_from_body);
    }

    /// Capture a frame at `t_us`: its image is rendered (submitted to the renderer, not waited
    /// for) or, under a camera fault, made at once; the VO runs on it in [`finish`].
    fn begin(
        &mut self,
        scene: &Scenario,
        t_us: u64,
        world_from_body: &Isometry3<f64>,
        range: Option<sim::sensors::RangeReading>,
        truth: Isometry3<f64>,
        velocity: Vector3<f64>,
    ) -> Result<()> {
        let t = t_us as f64 * 1e-6;
        let cond = sim::render::Conditions::at(scene, &self.world, t);
        let pose = self.model.world_from_camera(world_from_body);
        let started = Instant::now();
        let (w, h) = (self.model.width as usize, self.model.height as usize);
        let mut rendering = false;
        if cond.freeze && !self.last.is_empty() {
            // The camera repeats its last frame.
        } else if cond.blackout {
            self.last.clear();
            self.last.resize(w * h, 0);
        } else {
            // Motion blur: sub-frames over the exposure, which ends at capture (the loop has
            // no future poses; `vobench render` centres it on the flight path instead).
            let shift = cond.blur_exposure.map_or(0.0, |e| e as f64 / 2.0);
            let times = cond.subframe_times(t, scene.camera.blur_samples);
            let poses: Vec<Isometry3<f64>> = if times.len() < 2 {
                vec![pose]
            } else {
                times
                    .into_iter()
                    .map(|ts| {
                        self.recent
                            .at((ts - shift) * 1e6)
                            .map_or(pose, |b| self.model.world_from_camera(&b))
                    })
                    .collect()
            };
            let mut req = sim::render::FrameRequest::still(&pose, &cond.lights, self.frame_index);
            req.poses = &poses;
            req.exposure_scale = cond.exposure_scale;
            req.plain_surfaces = &cond.plain_surfaces;
            self.renderer
                .submit(&req)
                .map_err(|e| anyhow!("render: {e}"))?;
            rendering = true;
        }
        self.frame_index += 1;
        self.in_flight = Some(InFlight {
            t_us,
            range,
            imu: std::mem::take(&mut self.imu),
            truth,
            velocity,
            rendering,
            render_ms: started.elapsed().as_secs_f64() * 1e3,
            submitted: started,
        });
        Ok(())
    }

    /// Whether the frame in flight must be finished now: its estimate is due.
    fn due(&self, t_us: u64, latency_us: u64) -> bool {
        self.in_flight
            .as_ref()
            .is_some_and(|f| t_us >= f.t_us + latency_us)
    }

    /// Collect the frame in flight (if any) and run the VO on it.
    fn finish(&mut self, rec: &mut Recording) -> Result<Option<Estimated>> {
        let Some(f) = self.in_flight.take() else {
            return Ok(None);
        };
        let (w, h) = (self.model.width as usize, self.model.height as usize);
        let mut render_ms = f.render_ms;
        if f.rendering {
            let started = Instant::now();
            let frame = self
                .renderer
                .collect()
                .map_err(|e| anyhow!("render: {e}"))?;
            self.last.clear();
            self.last.extend_from_slice(frame.gray);
            render_ms += started.elapsed().as_secs_f64() * 1e3;
            rec.capture_to_vo_ms
                .push(f.submitted.elapsed().as_secs_f64() * 1e3);
        }
        rec.render_ms.push(render_ms);
        let told = crate::faults::told_camera(&self.model, &self.faults, f.t_us as f64 * 1e-6);
        if told != self.vo.config().camera {
            self.vo
                .set_camera(told)
                .map_err(|e| anyhow!("VO calibration: {e}"))?;
        }
        let started = Instant::now();
        let image = vo::ImageView::new(&self.last, w, h, w).map_err(|e| anyhow!("{e}"))?;
        let est = self
            .vo
            .process(&vo::FrameInput {
                t_us: f.t_us,
                image,
                range: f.range.map(|r| vo::RangeReading {
                    t_us: r.t_us,
                    metres: r.metres as f32,
                }),
                imu: &f.imu,
            })
            .map_err(|e| anyhow!("VO: {e}"))?;
        let vo_ms = started.elapsed().as_secs_f64() * 1e3;
        rec.vo_ms.push(vo_ms);
        if let Some(w) = self.sequence.as_mut().and_then(|s| s.writer.as_mut()) {
            let size = (self.model.width, self.model.height);
            let cam = self.model.world_from_camera(&f.truth);
            w.frame(f.t_us, size, &self.last, &cam, &f.velocity)?;
            for s in &f.imu {
                w.imu(s);
            }
            if let Some(r) = f.range {
                w.range(r.t_us, r.metres);
            }
        }
        if let Some(log) = self.rerun.as_mut() {
            log.camera_frame(&self.last, &est, &f.truth, vo_ms, render_ms)?;
        }
        Ok(Some(Estimated {
            t_us: f.t_us,
            est,
            truth: f.truth,
        }))
    }
}

/// A captured frame the renderer is working on.
struct InFlight {
    t_us: u64,
    range: Option<sim::sensors::RangeReading>,
    /// The IMU samples since the previous frame, up to this one's capture.
    imu: Vec<vo::ImuSample>,
    /// The true body pose at capture.
    truth: Isometry3<f64>,
    /// The camera's true velocity at capture (world).
    velocity: Vector3<f64>,
    /// Submitted to the renderer (else the image is already in `last`).
    rendering: bool,
    /// Wall ms spent submitting.
    render_ms: f64,
    /// When it was captured (wall): the start of its `capture_to_vo_ms`.
    submitted: Instant,
}

/// The VO's estimate for the frame captured at `t_us`.
struct Estimated {
    t_us: u64,
    est: vo::VoEstimate,
    truth: Isometry3<f64>,
}

/// Turns estimates (VO or truth) into nav messages: rate-limited to the link's rate and queued
/// for delivery at capture + latency; VO estimates are recorded too.
struct NavOffer {
    last_us: Option<u64>,
    period_us: u64,
    latency_us: u64,
}

type PendingNav = VecDeque<(u64, NavEstimate, Isometry3<f64>, Isometry3<f64>)>;

impl NavOffer {
    /// Whether an estimate captured at `t_us` may go out (the link's rate); if so, it counts
    /// as sent. Captures happen on physics steps, so their spacing jitters by a step around
    /// the camera period: a quarter period of slack keeps a link as fast as the camera from
    /// dropping every other frame, and still halves a camera twice the link's rate. (The
    /// bridge enforces the EKF's 20 ms minimum itself.)
    fn due(&mut self, t_us: u64) -> bool {
        let slack = self.period_us / 4;
        let due = self
            .last_us
            .is_none_or(|l| t_us + slack >= l + self.period_us);
        if due {
            self.last_us = Some(t_us);
        }
        due
    }

    fn take(&mut self, e: Estimated, rec: &mut Recording, pending: &mut PendingNav) {
        let Estimated { t_us, est, truth } = e;
        rec.vo_frames += 1;
        rec.vo_resets = est.reset_counter;
        let claims = est.quality > 0;
        rec.vo_tracked_frames += u64::from(claims);
        rec.vo_samples.push(VoSample {
            t: t_us as f64 * 1e-6,
            position: est.pose.translation.vector,
            truth: truth.translation.vector,
            covariance: position_block(&est.pose_covariance),
            quality: est.quality,
            tracking: claims,
            diag: VoDiag {
                state: match est.state {
                    vo::TrackingState::Initializing => "initializing",
                    vo::TrackingState::Tracking => "tracking",
                    vo::TrackingState::RotationOnly => "rotation_only",
                    vo::TrackingState::Lost => "lost",
                },
                tracks: est.num_tracks as u32,
                landmarks: est.num_landmarks as u32,
                inliers: est.num_inliers as u32,
                resets: est.reset_counter,
                keyframe: est.keyframe,
                scale: match est.scale {
                    vo::ScaleStatus::Metric {
                        metres_per_unit,
                        relative_spread,
                    } => Some((metres_per_unit, relative_spread)),
                    vo::ScaleStatus::Unknown => None,
                },
            },
        });
        // A VO that cannot see stops claiming a pose; the flight controller's failsafe then
        // takes over, as it would on a real drone.
        if claims && self.due(t_us) {
            pending.push_back((t_us + self.latency_us, vo_nav(&est), est.pose, truth));
        }
    }
}

/// A VO estimate in MAVLink's frames. The VO's world is the body at its first frame, which is
/// the drone at rest at home, level and facing east: the world ENU frame about home.
fn vo_nav(est: &vo::VoEstimate) -> NavEstimate {
    let mut n = nav_in_mavlink_frames(est.t_us, &est.pose, &est.velocity);
    // Position variances swap x/y from ENU to NED; angles keep their magnitudes.
    let c = &est.pose_covariance;
    let var = [
        c[(1, 1)],
        c[(0, 0)],
        c[(2, 2)],
        c[(3, 3)],
        c[(4, 4)],
        c[(5, 5)],
    ];
    let mut cov = [0.0f32; 21];
    for (k, &i) in bridge::nav::UPPER6_DIAG.iter().enumerate() {
        cov[i] = var[k] as f32;
    }
    n.pose_covariance = cov;
    let vc = &est.velocity_covariance;
    n.velocity_covariance = [
        vc[(1, 1)] as f32,
        0.0,
        0.0,
        vc[(0, 0)] as f32,
        0.0,
        vc[(2, 2)] as f32,
    ];
    n.reset_counter = (est.reset_counter % 256) as u8;
    n.quality = est.quality.min(100) as i8;
    n
}

/// Ground truth as a perfect VO would report it, in MAVLink's frames.
fn truth_nav(t_us: u64, pose: &Isometry3<f64>, velocity_enu: &Vector3<f64>) -> NavEstimate {
    nav_in_mavlink_frames(t_us, pose, velocity_enu)
        .with_pose_sigma(0.01, 0.01)
        .with_velocity_sigma(0.05)
}

/// A body pose (ENU/FLU) and velocity (ENU) as an estimate in MAVLink's frames (NED/FRD),
/// with unknown covariance.
pub fn nav_in_mavlink_frames(
    t_us: u64,
    pose: &Isometry3<f64>,
    velocity_enu: &Vector3<f64>,
) -> NavEstimate {
    let p = frames::enu_to_ned(pose.translation.vector);
    let v = frames::enu_to_ned(*velocity_enu);
    let q = frames::quat_wxyz(&frames::att_enu_flu_to_ned_frd(pose.rotation));
    NavEstimate::new(
        t_us,
        [p.x as f32, p.y as f32, p.z as f32],
        [v.x as f32, v.y as f32, v.z as f32],
        q.map(|c| c as f32),
    )
}

fn link_send(link: &BlockingBridge, msg: &MavMessage) -> Result<()> {
    link.send(msg).map_err(|e| anyhow!("MAVLink send: {e}"))
}

#[allow(deprecated)]
fn origin_msg() -> MavMessage {
    MavMessage::SET_GPS_GLOBAL_ORIGIN(SET_GPS_GLOBAL_ORIGIN_DATA {
        latitude: (ORIGIN.0 * 1e7).round() as i32,
        longitude: (ORIGIN.1 * 1e7).round() as i32,
        altitude: (ORIGIN.2 * 1e3).round() as i32,
        target_system: 1,
        time_usec: 0,
    })
}

fn command_long(command: MavCmd, params: [f32; 7]) -> MavMessage {
    bridge::control::command_long(1, 1, command, params, 0)
}

/// The MAVLink message for a mission command (world ENU → local NED here, at the boundary).
fn command_msg(cmd: &FcCommand) -> MavMessage {
    let custom = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32;
    match cmd {
        FcCommand::Guided => command_long(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [
                custom,
                CopterMode::Guided as u32 as f32,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
            ],
        ),
        FcCommand::Land => command_long(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [
                custom,
                CopterMode::Land as u32 as f32,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
            ],
        ),
        FcCommand::Arm => command_long(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        FcCommand::Takeoff { altitude } => command_long(
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0, *altitude],
        ),
        FcCommand::Target { position, yaw } => {
            let ned = frames::enu_to_ned(*position);
            // ENU yaw (from east, counter-clockwise) → NED yaw (from north, clockwise).
            let yaw_ned = std::f64::consts::FRAC_PI_2 - yaw;
            bridge::control::position_target(
                1,
                1,
                [ned.x as f32, ned.y as f32, ned.z as f32],
                yaw_ned as f32,
            )
        }
    }
}

/// The 3×3 position block of a 6×6 covariance.
pub fn position_block(c: &nalgebra::Matrix6<f64>) -> Matrix3<f64> {
    c.fixed_view::<3, 3>(0, 0).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Frames through the camera in the loop at `times`, the body sliding north 1 cm per
    /// frame so every rendered frame differs: (image, the camera the VO was told).
    fn frames_through_the_loop(
        faults: &str,
        times: &[f64],
    ) -> Vec<(Vec<u8>, vo::CameraIntrinsics, sim::camera::CameraModel)> {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/office_hover.toml");
        let text = std::fs::read_to_string(&path).unwrap() + faults;
        let scene = scenes::load_str(&text, &path).unwrap_or_else(|e| panic!("{e}"));
        let opts = LoopOptions::new(NavSource::Vo, 1, 1.0);
        let mut cam = CameraInLoop::new(&scene, &opts, None).unwrap();
        let mut rec = Recording::default();
        times
            .iter()
            .enumerate()
            .map(|(i, &t)| {
                let t_us = (t * 1e6) as u64;
                let body = sim::camera::level_body([0.0, 0.01 * i as f64, 1.2], 0.0);
                cam.remember_pose(t_us, body);
                cam.begin(
                    &scene,
                    t_us,
                    &body,
                    Some(sim::sensors::RangeReading { metres: 1.2, t_us }),
                    body,
                    Vector3::zeros(),
                )
                .unwrap();
                cam.finish(&mut rec).unwrap();
                (cam.last.clone(), cam.vo.config().camera, cam.model)
            })
            .collect()
    }

    #[test]
    fn the_link_limiter_passes_every_frame_of_a_camera_at_its_rate_and_halves_a_faster_one() {
        // 30 Hz camera, captures on 400 Hz physics steps (each at the first step ≥ nominal).
        let captures = |hz: f64| -> Vec<u64> {
            (0..90)
                .map(|k| ((k as f64 * 1e6 / hz / 2500.0).ceil() * 2500.0) as u64)
                .collect()
        };
        let passed = |hz: f64| {
            let mut o = NavOffer {
                last_us: None,
                period_us: 33_333,
                latency_us: 0,
            };
            captures(hz).into_iter().filter(|&t| o.due(t)).count()
        };
        assert_eq!(passed(30.0), 90);
        assert_eq!(passed(60.0), 45);
    }

    #[test]
    fn a_frozen_camera_repeats_its_frame_and_a_blacked_out_one_is_black() {
        let f = frames_through_the_loop(
            "[[faults]]\nkind = \"camera_freeze\"\nat = 1.0\nduration = 0.5\n\
             [[faults]]\nkind = \"camera_blackout\"\nat = 2.0\nduration = 0.5\n",
            &[0.9, 1.0, 1.2, 1.4, 1.6, 2.1, 2.6],
        );
        let img = |i: usize| &f[i].0;
        assert_ne!(img(0), img(4), "moving frames differ");
        // Frozen from 1.0 s: the frame before the freeze, again and again.
        assert_eq!(img(1), img(0));
        assert_eq!(img(2), img(0));
        assert_eq!(img(3), img(0));
        assert!(img(5).iter().all(|&v| v == 0), "blackout is black");
        let lit = img(6).iter().map(|&v| v as f64).sum::<f64>() / img(6).len() as f64;
        assert!(
            lit > 30.0,
            "the picture comes back after the blackout: mean {lit}"
        );
    }

    #[test]
    fn a_miscalibration_tells_the_vo_a_camera_other_than_the_rendered_one() {
        let f = frames_through_the_loop(
            "[[faults]]\nkind = \"miscalibration\"\nat = 1.0\nduration = 1.0\n\
             focal_scale = 1.02\nignore_distortion = true\n",
            &[0.5, 1.5, 2.5],
        );
        let (_, told, truth) = &f[0];
        assert_eq!((told.fx, told.fy, told.cx), (truth.fx, truth.fy, truth.cx));
        let (_, told, truth) = &f[1];
        assert!(
            (told.fx / truth.fx - 1.02).abs() < 1e-6,
            "{told:?} vs {truth:?}"
        );
        assert!(
            (told.fy / truth.fy - 1.02).abs() < 1e-6,
            "{told:?} vs {truth:?}"
        );
        let (_, told, truth) = &f[2];
        assert_eq!(told.fx, truth.fx, "told the truth again after the fault");
    }

    #[test]
    fn motion_blur_poses_interpolate_between_physics_steps() {
        let mut h = PoseHistory::default();
        for k in 0..400u64 {
            let x = k as f64 * 0.001; // 1 mm per 1 ms step
            h.push(k * 1000, Isometry3::translation(x, 0.0, 0.0));
        }
        // Only the last 200 ms are kept.
        assert!((h.at(0.0).unwrap().translation.x - 0.199).abs() < 1e-12);
        let mid = h.at(350_500.0).unwrap();
        assert!((mid.translation.x - 0.3505).abs() < 1e-9, "{mid}");
        assert_eq!(h.at(399_000.0).unwrap().translation.x, 0.399);
        assert!(h.at(400_001.0).is_none(), "no poses from the future");
    }
}
