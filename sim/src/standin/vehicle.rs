//! The vehicle: one step per physics frame — predict, read MAVLink, decide, control, mix,
//! report. Everything here is a function of the JSON states and the MAVLink bytes read at
//! step boundaries.

use std::sync::atomic::{AtomicBool, Ordering};

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    ATTITUDE_DATA, COMMAND_ACK_DATA, COMMAND_LONG_DATA, EKF_STATUS_REPORT_DATA, EkfStatusFlags,
    GPS_GLOBAL_ORIGIN_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA, MavAutopilot, MavCmd,
    MavFrame, MavMessage, MavModeFlag, MavParamType, MavResult, MavSeverity, MavState, MavType,
    PARAM_VALUE_DATA, PositionTargetTypemask, STATUSTEXT_DATA,
};
use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::control::{Controller, Gains, NavState, Target};
use super::ekf::{Ekf, JitterCorrection, PosFusion, angle_noise, position_noise};
use super::mavlink_vehicle::MavlinkVehicle;
use super::mixer::{OutputStage, mix};
use super::params::{Params, SetResult};
use super::sitl_client::{PhysicsState, SitlClient};
use super::{IDENTITY, StandinConfig, StandinError};

/// ArduCopter mode numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Guided = 4,
    Loiter = 5,
    Land = 9,
}

/// External nav older than this fails the pre-arm check (ArduPilot: 300 ms).
const NAV_FRESH_US: u64 = 300_000;
/// In flight, external nav missing this long triggers the failsafe.
const NAV_FAILSAFE_US: u64 = 1_000_000;
const SOURCE_EXTNAV: f32 = 6.0;

/// What happened, for the run's report.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StandinReport {
    /// Always [`IDENTITY`]: reports must say which flight controller flew.
    pub identity: String,
    pub steps: u64,
    pub sim_time_s: f64,
    pub nav_samples: u64,
    pub nav_rejected: u64,
    pub failsafes: u32,
    pub statustext: Vec<String>,
    /// Sim time of the first arming, s since boot (the vehicle's own record: unlike telemetry
    /// it does not depend on when the bench happened to read it).
    pub armed_at_s: Option<f64>,
    /// Sim time of the first failsafe, s since boot.
    pub failsafe_at_s: Option<f64>,
    /// Every external-nav pose message that arrived: (sim time it was read, µs; its own time
    /// stamp, µs) — what the vehicle got, so link faults can be checked where they land.
    pub nav_received: Vec<(u64, u64)>,
}

/// The simulated barometer's rate (as SITL's, 100 Hz).
const BARO_PERIOD_US: u64 = 10_000;
/// External-nav height older than this gives way to the baro (EKF3: 500 ms).
const HEIGHT_FALLBACK_US: u64 = 500_000;

pub struct Vehicle {
    cfg: StandinConfig,
    mav: MavlinkVehicle,
    sitl: SitlClient,
    params: Params,
    ekf: Ekf,
    ctl: Controller,
    jitter: JitterCorrection,
    rng: ChaCha8Rng,
    mode: Mode,
    armed: bool,
    landed: bool,
    origin: Option<(i32, i32, i32)>,
    home: Vector3<f64>,
    target: Target,
    failsafe: bool,
    last_nav_us: Option<u64>,
    /// Baro height minus the EKF's, low-passed while another source gives the height, so the
    /// fall-back to baro starts where that source left off (EKF3's `calcFiltBaroOffset`).
    baro_offset: Option<f64>,
    next_baro_us: u64,
    nav_quality_low: bool,
    last_reset_counter: Option<u8>,
    land_timer_s: f64,
    now_us: u64,
    boot_us: Option<u64>,
    next_hb_us: u64,
    next_fast_us: u64,
    next_ekf_us: u64,
    pwm: [u16; 16],
    last_throttle: f64,
    warned_frame: bool,
    report: StandinReport,
}

fn text(severity: MavSeverity, s: &str) -> MavMessage {
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: s.into(),
        id: 0,
        chunk_seq: 0,
    })
}

impl Vehicle {
    pub fn new(cfg: StandinConfig, mav: MavlinkVehicle) -> Result<Vehicle, StandinError> {
        let mut params = Params::default();
        for (k, v) in &cfg.defaults {
            match params.set(k, *v) {
                SetResult::Accepted { .. } => {}
                SetResult::Refused { .. } => {
                    return Err(StandinError::Io(format!(
                        "default {k} = {v} is out of its range"
                    )));
                }
                SetResult::Unknown => {
                    return Err(StandinError::Io(format!("default {k}: no such parameter")));
                }
            }
        }
        let rate = params.get("SIM_RATE_HZ") as u16;
        let sitl = SitlClient::new(cfg.physics_addr, rate, cfg.physics_timeout)?;
        let ctl = Controller::new(gains(&params));
        Ok(Vehicle {
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            cfg,
            mav,
            sitl,
            params,
            ekf: Ekf::new(),
            ctl,
            jitter: JitterCorrection::default(),
            mode: Mode::Loiter,
            armed: false,
            landed: true,
            origin: None,
            home: Vector3::zeros(),
            target: Target::Position {
                pos: Vector3::zeros(),
                yaw: 0.0,
            },
            failsafe: false,
            last_nav_us: None,
            baro_offset: None,
            next_baro_us: 0,
            nav_quality_low: false,
            last_reset_counter: None,
            land_timer_s: 0.0,
            now_us: 0,
            boot_us: None,
            next_hb_us: 0,
            next_fast_us: 0,
            next_ekf_us: 0,
            pwm: [1000; 16],
            last_throttle: 0.0,
            warned_frame: false,
            report: StandinReport {
                identity: IDENTITY.into(),
                ..Default::default()
            },
        })
    }

    fn p(&self, name: &str) -> f32 {
        self.params.get(name)
    }

    fn say(&mut self, severity: MavSeverity, s: &str) {
        self.report.statustext.push(s.to_string());
        self.mav.send(&text(severity, s));
    }

    /// Wait for the MAVLink client, then step until stopped.
    pub fn run(mut self, stop: &AtomicBool) -> Result<StandinReport, StandinError> {
        self.mav.wait_client(self.cfg.client_timeout)?;
        self.say(MavSeverity::MAV_SEVERITY_INFO, IDENTITY);
        self.mav.flush();
        while !stop.load(Ordering::SeqCst) {
            let (st, dt) = self.sitl.step(&self.pwm)?;
            self.step(&st, dt);
            if let Some(max) = self.cfg.max_sim_time_s
                && self.report.sim_time_s >= max
            {
                break;
            }
        }
        Ok(self.report)
    }

    fn boot_ms(&self) -> u32 {
        ((self.now_us - self.boot_us.unwrap_or(self.now_us)) / 1000) as u32
    }

    fn nav_configured(&self) -> bool {
        self.p("VISO_TYPE") == 1.0
    }

    fn uses_extnav(&self) -> bool {
        self.nav_configured()
            && [
                self.p("EK3_SRC1_POSXY"),
                self.p("EK3_SRC1_VELXY"),
                self.p("EK3_SRC1_POSZ"),
                self.p("EK3_SRC1_YAW"),
            ]
            .contains(&SOURCE_EXTNAV)
    }

    fn nav_fresh(&self, within_us: u64) -> bool {
        self.last_nav_us
            .is_some_and(|t| self.now_us.saturating_sub(t) < within_us)
    }

    /// One physics frame.
    pub fn step(&mut self, st: &PhysicsState, dt: f64) {
        self.now_us = (st.timestamp * 1e6).round() as u64;
        let boot = *self.boot_us.get_or_insert(self.now_us);
        self.report.steps += 1;
        self.report.sim_time_s = (self.now_us - boot) as f64 * 1e-6;
        self.ekf
            .predict(self.now_us, dt, st.gyro_frd, st.accel_body_frd);
        self.simulated_sensors(st);
        for (h, m) in self.mav.poll_until(st.link_bytes) {
            self.handle(&h, &m);
        }
        self.check_failsafe();
        self.fly(st, dt);
        self.telemetry(st.gyro_frd);
        self.mav.flush();
    }

    /// SITL simulates its own barometer and compass from the state; so does the stand-in, with
    /// seeded noise, at 100 Hz, for the sources that name them (EK3_SRC1_POSZ=1,
    /// EK3_SRC1_YAW=1). As EKF3 does (`selectHeightForFusion`), the height falls back to the
    /// baro when its external-nav source has been silent for 500 ms — without it a failsafe
    /// landing on a blind VO would integrate the accelerometer alone and could climb.
    fn simulated_sensors(&mut self, st: &PhysicsState) {
        if self.now_us < self.next_baro_us {
            return;
        }
        self.next_baro_us = self.now_us + BARO_PERIOD_US;
        let baro = st.position_ned.z
            + Normal::new(0.0, 0.05)
                .expect("valid σ")
                .sample(&mut self.rng);
        match self.p("EK3_SRC1_POSZ") {
            1.0 => self.ekf.fuse_height_now(baro, 0.3),
            6.0 if self.nav_fresh(HEIGHT_FALLBACK_US) => {
                let off = self.ekf.position().z - baro;
                let o = self.baro_offset.get_or_insert(off);
                *o += 0.02 * (off - *o);
            }
            6.0 => {
                if let Some(o) = self.baro_offset {
                    self.ekf.fuse_height_now(baro + o, 0.3);
                }
            }
            _ => {}
        }
        if self.p("EK3_SRC1_YAW") == 1.0 {
            let n = Normal::new(0.0, 0.01)
                .expect("valid σ")
                .sample(&mut self.rng);
            let yaw = st.attitude.euler_angles().2 + n;
            self.ekf.fuse_yaw(self.now_us, yaw, 0.02);
        }
    }

    fn ack(&mut self, command: MavCmd, result: MavResult) {
        self.mav.send(&MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result,
            progress: 0,
            result_param2: 0,
            target_system: 0,
            target_component: 0,
        }));
    }

    fn param_value(&mut self, i: usize) {
        self.mav.send(&MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: self.params.value(i),
            param_count: self.params.count() as u16,
            param_index: i as u16,
            param_id: self.params.name(i).into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        }));
    }

    #[allow(deprecated)]
    fn handle(&mut self, _h: &MavHeader, m: &MavMessage) {
        match m {
            MavMessage::PARAM_SET(p) => {
                let name = bridge_text(&p.param_id[..]);
                match self.params.set(&name, p.param_value) {
                    SetResult::Accepted { index, .. } => {
                        self.ctl.gains = gains(&self.params);
                        self.param_value(index);
                    }
                    SetResult::Refused { index, .. } => {
                        self.say(
                            MavSeverity::MAV_SEVERITY_WARNING,
                            &format!("Param {name}: {} out of range", p.param_value),
                        );
                        self.param_value(index);
                    }
                    SetResult::Unknown => {} // ArduPilot answers nothing
                }
            }
            MavMessage::PARAM_REQUEST_READ(r) => {
                let i = if r.param_index >= 0 {
                    Some(r.param_index as usize).filter(|i| *i < self.params.count())
                } else {
                    self.params.index(&bridge_text(&r.param_id[..]))
                };
                if let Some(i) = i {
                    self.param_value(i);
                }
            }
            MavMessage::PARAM_REQUEST_LIST(_) => {
                for i in 0..self.params.count() {
                    self.param_value(i);
                }
            }
            MavMessage::SET_GPS_GLOBAL_ORIGIN(o) => {
                self.origin = Some((o.latitude, o.longitude, o.altitude));
                self.mav
                    .send(&MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                        latitude: o.latitude,
                        longitude: o.longitude,
                        altitude: o.altitude,
                        time_usec: self.now_us,
                    }));
                self.say(MavSeverity::MAV_SEVERITY_INFO, "EKF origin set");
            }
            MavMessage::COMMAND_LONG(c) => self.command(c),
            MavMessage::SET_MODE(s) => {
                let _ = self.set_mode(s.custom_mode);
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(t) => {
                if self.mode != Mode::Guided || !self.armed || self.failsafe {
                    return;
                }
                if t.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED
                    || t.type_mask
                        .contains(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE)
                {
                    self.say(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        "Stand-in: only LOCAL_NED position targets",
                    );
                    return;
                }
                let yaw = if t
                    .type_mask
                    .contains(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE)
                {
                    self.ekf.yaw()
                } else {
                    t.yaw as f64
                };
                self.target = Target::Position {
                    pos: Vector3::new(t.x as f64, t.y as f64, t.z as f64),
                    yaw,
                };
            }
            MavMessage::VISION_POSITION_ESTIMATE(v) => {
                self.report.nav_received.push((self.now_us, v.usec));
                let q =
                    UnitQuaternion::from_euler_angles(v.roll as f64, v.pitch as f64, v.yaw as f64);
                self.ext_nav_pose(v.usec, [v.x, v.y, v.z], q, &v.covariance, v.reset_counter);
            }
            MavMessage::VISION_SPEED_ESTIMATE(v) => {
                self.ext_nav_velocity(v.usec, Vector3::new(v.x as f64, v.y as f64, v.z as f64));
            }
            MavMessage::ODOMETRY(o) => {
                self.report.nav_received.push((self.now_us, o.time_usec));
                if o.frame_id != MavFrame::MAV_FRAME_LOCAL_FRD
                    || o.child_frame_id != MavFrame::MAV_FRAME_BODY_FRD
                {
                    if !self.warned_frame {
                        self.warned_frame = true;
                        self.say(
                            MavSeverity::MAV_SEVERITY_WARNING,
                            "VisOdom: ODOMETRY needs frame LOCAL_FRD, child BODY_FRD",
                        );
                    }
                    return;
                }
                if (o.quality as f32) < self.p("VISO_QUAL_MIN") {
                    self.report.nav_rejected += 1;
                    self.nav_quality_low = true;
                    return;
                }
                self.nav_quality_low = false;
                let q = crate::frames::quat_from_wxyz(o.q.map(f64::from));
                self.ext_nav_pose(
                    o.time_usec,
                    [o.x, o.y, o.z],
                    q,
                    &o.pose_covariance,
                    o.reset_counter,
                );
                let v_ned = q * Vector3::new(o.vx as f64, o.vy as f64, o.vz as f64);
                self.ext_nav_velocity(o.time_usec, v_ned);
            }
            _ => {}
        }
    }

    fn meas_time(&mut self, remote_us: u64) -> u64 {
        let t = self.jitter.correct(remote_us, self.now_us);
        t.saturating_sub((self.p("VISO_DELAY_MS") as u64) * 1000)
    }

    fn ext_nav_pose(
        &mut self,
        usec: u64,
        pos: [f32; 3],
        q: UnitQuaternion<f64>,
        cov: &[f32; 21],
        reset_counter: u8,
    ) {
        if !self.nav_configured() {
            return;
        }
        let t = self.meas_time(usec);
        self.report.nav_samples += 1;
        self.last_nav_us = Some(self.now_us);
        let reset = self.last_reset_counter.is_some_and(|r| r != reset_counter);
        if reset {
            self.say(
                MavSeverity::MAV_SEVERITY_INFO,
                "VisOdom: reset, EKF position reset",
            );
        }
        self.last_reset_counter = Some(reset_counter);
        let use_ = PosFusion {
            horizontal: self.p("EK3_SRC1_POSXY") == SOURCE_EXTNAV,
            vertical: self.p("EK3_SRC1_POSZ") == SOURCE_EXTNAV,
        };
        let sigma = position_noise(cov, self.p("VISO_POS_M_NSE") as f64);
        let p = Vector3::new(pos[0] as f64, pos[1] as f64, pos[2] as f64);
        if !self.ekf.fuse_nav_position(t, p, sigma, use_, reset) {
            self.report.nav_rejected += 1;
        }
        if self.p("EK3_SRC1_YAW") == SOURCE_EXTNAV {
            let s = angle_noise(cov, self.p("VISO_YAW_M_NSE") as f64);
            // A smaller angle error pulls harder; 0.2 rad → 5 % per sample.
            let gain = (0.01 / (s * s)).clamp(0.01, 0.5) * 0.2;
            self.ekf.fuse_yaw(t, q.euler_angles().2, gain);
        }
    }

    fn ext_nav_velocity(&mut self, usec: u64, v: Vector3<f64>) {
        if !self.nav_configured() || self.p("EK3_SRC1_VELXY") != SOURCE_EXTNAV {
            return;
        }
        let t = self.meas_time(usec);
        let vertical = self.p("EK3_SRC1_VELZ") == SOURCE_EXTNAV;
        self.ekf
            .fuse_nav_velocity(t, v, self.p("VISO_VEL_M_NSE") as f64, vertical);
    }

    /// ArduPilot's pre-arm checks that matter here; the reason goes out as STATUSTEXT.
    fn arming_failure(&self) -> Option<&'static str> {
        if self.p("ARMING_CHECK") == 0.0 {
            return None;
        }
        if self.mode == Mode::Land {
            return Some("Arm: Mode not armable");
        }
        if self.origin.is_none() {
            return Some("PreArm: Need Position Estimate (no EKF origin)");
        }
        if self.uses_extnav() && !self.nav_fresh(NAV_FRESH_US) {
            return Some("PreArm: VisOdom: not healthy (no data for 300 ms)");
        }
        if !self.ekf.healthy() {
            return Some("PreArm: EKF3 waiting for position estimate");
        }
        None
    }

    fn command(&mut self, c: &COMMAND_LONG_DATA) {
        let result = match c.command {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                if c.param1 == 1.0 {
                    if self.armed {
                        MavResult::MAV_RESULT_ACCEPTED
                    } else if let Some(why) = self.arming_failure() {
                        self.say(MavSeverity::MAV_SEVERITY_CRITICAL, why);
                        MavResult::MAV_RESULT_FAILED
                    } else {
                        self.arm();
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                } else if self.landed || c.param2 == 21196.0 {
                    self.disarm("Disarmed");
                    MavResult::MAV_RESULT_ACCEPTED
                } else {
                    self.say(MavSeverity::MAV_SEVERITY_CRITICAL, "Disarm: not landed");
                    MavResult::MAV_RESULT_FAILED
                }
            }
            MavCmd::MAV_CMD_DO_SET_MODE => self.set_mode(c.param2 as u32),
            MavCmd::MAV_CMD_NAV_TAKEOFF => {
                if self.mode == Mode::Guided && self.armed && self.landed && c.param7 > 0.0 {
                    let yaw = self.ekf.yaw();
                    let pos = self.home - Vector3::new(0.0, 0.0, c.param7 as f64);
                    self.target = Target::Position {
                        pos: Vector3::new(self.home.x, self.home.y, pos.z),
                        yaw,
                    };
                    self.say(
                        MavSeverity::MAV_SEVERITY_INFO,
                        &format!("Takeoff to {:.2} m", c.param7),
                    );
                    MavResult::MAV_RESULT_ACCEPTED
                } else {
                    MavResult::MAV_RESULT_FAILED
                }
            }
            MavCmd::MAV_CMD_NAV_LAND => self.set_mode(Mode::Land as u32),
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL | MavCmd::MAV_CMD_REQUEST_MESSAGE => {
                MavResult::MAV_RESULT_UNSUPPORTED
            }
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        };
        self.ack(c.command, result);
    }

    fn set_mode(&mut self, custom: u32) -> MavResult {
        let mode = match custom {
            4 => Mode::Guided,
            5 => Mode::Loiter,
            9 => Mode::Land,
            _ => {
                self.say(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    &format!("Stand-in: mode {custom} not supported"),
                );
                return MavResult::MAV_RESULT_FAILED;
            }
        };
        if mode != Mode::Land && (!self.ekf.healthy() || self.failsafe) && self.armed {
            self.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Mode change failed: requires position",
            );
            return MavResult::MAV_RESULT_FAILED;
        }
        if mode != self.mode {
            self.mode = mode;
            let hold = self.hold_here();
            match mode {
                Mode::Loiter | Mode::Land => self.target = hold,
                Mode::Guided => {
                    if self.armed {
                        self.target = hold;
                    }
                }
            }
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    fn hold_here(&self) -> Target {
        Target::Position {
            pos: self.ekf.position(),
            yaw: self.ekf.yaw(),
        }
    }

    fn arm(&mut self) {
        self.armed = true;
        self.report.armed_at_s.get_or_insert(self.report.sim_time_s);
        self.landed = true;
        self.failsafe = false;
        self.home = self.ekf.position();
        self.target = self.hold_here();
        self.ctl.reset();
        self.say(MavSeverity::MAV_SEVERITY_INFO, "Arming motors (stand-in)");
    }

    fn disarm(&mut self, why: &str) {
        self.armed = false;
        self.landed = true;
        self.ctl.reset();
        self.say(MavSeverity::MAV_SEVERITY_INFO, why);
    }

    fn check_failsafe(&mut self) {
        if !self.armed || self.landed || self.failsafe || !self.uses_extnav() {
            return;
        }
        if !self.nav_fresh(NAV_FAILSAFE_US) {
            self.failsafe = true;
            self.report.failsafes += 1;
            self.report
                .failsafe_at_s
                .get_or_insert(self.report.sim_time_s);
            self.mode = Mode::Land;
            let why = if self.nav_quality_low {
                "EKF Failsafe: external nav quality below VISO_QUAL_MIN: LAND, level"
            } else {
                "EKF Failsafe: external nav lost: LAND, level"
            };
            self.say(MavSeverity::MAV_SEVERITY_CRITICAL, why);
        }
    }

    fn fly(&mut self, st: &PhysicsState, dt: f64) {
        if !self.armed {
            self.pwm = [self.p("MOT_PWM_MIN") as u16; 16];
            return;
        }
        let out = OutputStage {
            expo: self.p("MOT_THST_EXPO") as f64,
            spin_arm: self.p("MOT_SPIN_ARM") as f64,
            spin_min: self.p("MOT_SPIN_MIN") as f64,
            spin_max: self.p("MOT_SPIN_MAX") as f64,
            pwm_min: self.p("MOT_PWM_MIN") as f64,
            pwm_max: self.p("MOT_PWM_MAX") as f64,
        };
        let pos = self.ekf.position();
        let vel = self.ekf.velocity();
        let mut target = self.target;
        if self.mode == Mode::Land {
            let speed = self.p("LAND_SPEED") as f64 / 100.0;
            target = match (self.failsafe, self.target) {
                (false, Target::Position { pos: p, yaw }) => {
                    // Descend at LAND_SPEED over the held point: move the target down with us.
                    Target::Position {
                        pos: Vector3::new(p.x, p.y, pos.z + speed),
                        yaw,
                    }
                }
                (_, Target::Position { yaw, .. }) | (_, Target::LevelDescend { yaw, .. }) => {
                    Target::LevelDescend { speed, yaw }
                }
            };
        }
        // On the ground with nothing asking to climb, idle at MOT_SPIN_ARM.
        let wants_up = match target {
            Target::Position { pos: p, .. } => p.z < self.home.z - 0.05,
            Target::LevelDescend { .. } => false,
        };
        if self.landed && !wants_up {
            let pwm = out.pwm(out.spin_arm);
            self.pwm = [self.p("MOT_PWM_MIN") as u16; 16];
            self.pwm[..4].fill(pwm);
            self.ctl.reset();
            return;
        }
        if self.landed && pos.z < self.home.z - 0.15 {
            self.landed = false;
        }
        let est = NavState {
            pos,
            vel,
            att: self.ekf.attitude(),
            rates: st.gyro_frd,
        };
        let d = self.ctl.update(target, &est, dt, self.landed);
        let (thrust, _sat) = mix(d.roll, d.pitch, d.yaw, d.throttle);
        self.last_throttle = d.throttle;
        self.pwm = [self.p("MOT_PWM_MIN") as u16; 16];
        for (i, t) in thrust.iter().enumerate() {
            self.pwm[i] = out.pwm(out.actuator(*t));
        }
        // Land detector: LAND, not moving vertically, collective well below hover, for 1 s.
        if self.mode == Mode::Land {
            let hover = self.p("MOT_THST_HOVER") as f64;
            if vel.z.abs() < 0.15 && d.throttle < 0.6 * hover {
                self.land_timer_s += dt;
            } else {
                self.land_timer_s = 0.0;
            }
            if self.land_timer_s > 1.0 {
                self.land_timer_s = 0.0;
                self.disarm("Landed: disarmed");
            }
        }
    }

    fn telemetry(&mut self, gyro: Vector3<f64>) {
        let t = self.now_us;
        if t >= self.next_hb_us {
            self.next_hb_us = t + 1_000_000;
            let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
            if self.armed {
                base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
            }
            self.mav.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: self.mode as u32,
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                // Not ArduPilot: a generic autopilot using ArduCopter's mode numbers.
                autopilot: MavAutopilot::MAV_AUTOPILOT_GENERIC,
                base_mode: base,
                system_status: if self.failsafe {
                    MavState::MAV_STATE_CRITICAL
                } else if self.armed {
                    MavState::MAV_STATE_ACTIVE
                } else {
                    MavState::MAV_STATE_STANDBY
                },
                mavlink_version: 3,
            }));
        }
        if t >= self.next_fast_us {
            self.next_fast_us = t + 20_000;
            let (p, v) = (self.ekf.position(), self.ekf.velocity());
            let ms = self.boot_ms();
            self.mav
                .send(&MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                    time_boot_ms: ms,
                    x: p.x as f32,
                    y: p.y as f32,
                    z: p.z as f32,
                    vx: v.x as f32,
                    vy: v.y as f32,
                    vz: v.z as f32,
                }));
            let (r, pi, y) = self.ekf.attitude().euler_angles();
            self.mav.send(&MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: ms,
                roll: r as f32,
                pitch: pi as f32,
                yaw: y as f32,
                rollspeed: gyro.x as f32,
                pitchspeed: gyro.y as f32,
                yawspeed: gyro.z as f32,
            }));
        }
        if t >= self.next_ekf_us {
            self.next_ekf_us = t + 200_000;
            let mut flags = EkfStatusFlags::empty();
            if self.ekf.healthy() {
                flags = EkfStatusFlags::EKF_ATTITUDE
                    | EkfStatusFlags::EKF_VELOCITY_HORIZ
                    | EkfStatusFlags::EKF_VELOCITY_VERT
                    | EkfStatusFlags::EKF_POS_HORIZ_REL
                    | EkfStatusFlags::EKF_POS_VERT_ABS
                    | EkfStatusFlags::EKF_PRED_POS_HORIZ_REL;
                if self.origin.is_some() {
                    flags |=
                        EkfStatusFlags::EKF_POS_HORIZ_ABS | EkfStatusFlags::EKF_PRED_POS_HORIZ_ABS;
                }
            } else {
                flags |= EkfStatusFlags::EKF_UNINITIALIZED;
            }
            let (h, vv) = self.ekf.pos_variance();
            self.mav
                .send(&MavMessage::EKF_STATUS_REPORT(EKF_STATUS_REPORT_DATA {
                    velocity_variance: self.ekf.vel_variance() as f32,
                    pos_horiz_variance: h as f32,
                    pos_vert_variance: vv as f32,
                    compass_variance: 0.0,
                    terrain_alt_variance: 0.0,
                    flags,
                    airspeed_variance: 0.0,
                }));
        }
    }
}

fn bridge_text(b: &[u8]) -> String {
    let end = b.iter().position(|c| *c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).into_owned()
}

fn gains(p: &Params) -> Gains {
    let g = |n: &str| p.get(n) as f64;
    Gains {
        pos_xy_p: g("PSC_POSXY_P"),
        vel_xy: (g("PSC_VELXY_P"), g("PSC_VELXY_I"), g("PSC_VELXY_D")),
        pos_z_p: g("PSC_POSZ_P"),
        vel_z: (g("PSC_VELZ_P"), g("PSC_VELZ_I")),
        ang_p: [g("ATC_ANG_RLL_P"), g("ATC_ANG_PIT_P"), g("ATC_ANG_YAW_P")],
        rate_rp: [
            (g("ATC_RAT_RLL_P"), g("ATC_RAT_RLL_I"), g("ATC_RAT_RLL_D")),
            (g("ATC_RAT_PIT_P"), g("ATC_RAT_PIT_I"), g("ATC_RAT_PIT_D")),
        ],
        rate_yaw: (g("ATC_RAT_YAW_P"), g("ATC_RAT_YAW_I")),
        lean_max: (g("ANGLE_MAX") / 100.0).to_radians(),
        speed_xy: g("WPNAV_SPEED") / 100.0,
        speed_up: g("WPNAV_SPEED_UP") / 100.0,
        speed_down: g("WPNAV_SPEED_DN") / 100.0,
        hover_throttle: g("MOT_THST_HOVER"),
    }
}
