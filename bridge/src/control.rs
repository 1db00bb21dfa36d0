//! Vehicle control with acknowledgements, retries and timeouts — what a companion computer
//! does to configure and fly ArduPilot (or the stand-in) over MAVLink.
//!
//! Waits are in wall-clock time: they bound how long the bench waits for a flight controller
//! that has hung or refuses, and decide nothing about the flight itself.

use std::time::Duration;

#[allow(deprecated)]
use mavlink::dialects::ardupilotmega::{
    COMMAND_LONG_DATA, MavCmd, MavFrame, MavMessage, MavModeFlag, MavParamType, MavResult,
    PARAM_REQUEST_READ_DATA, PARAM_SET_DATA, PositionTargetTypemask, SET_GPS_GLOBAL_ORIGIN_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use tokio::sync::broadcast;
use tokio::time::Instant;

use crate::error::BridgeError;
use crate::link::Bridge;
use crate::telemetry::Telemetry;

/// ArduCopter flight modes the bench uses (HEARTBEAT.custom_mode numbering).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CopterMode {
    Guided = 4,
    Loiter = 5,
    Land = 9,
}

impl CopterMode {
    pub fn from_custom_mode(m: u32) -> Option<CopterMode> {
        match m {
            4 => Some(CopterMode::Guided),
            5 => Some(CopterMode::Loiter),
            9 => Some(CopterMode::Land),
            _ => None,
        }
    }
}

/// Relative tolerance of a parameter read back (they travel as f32).
const PARAM_TOL: f32 = 1e-5;

impl Bridge {
    /// Send COMMAND_LONG once without waiting: for a bench that must act at fixed sim times
    /// (repeatable runs) and reads the COMMAND_ACK from [`subscribe`](Bridge::subscribe).
    pub async fn command_nowait(
        &self,
        command: MavCmd,
        params: [f32; 7],
    ) -> Result<(), BridgeError> {
        let cfg = self.config();
        self.send(&command_long(
            cfg.target_system,
            cfg.target_component,
            command,
            params,
            0,
        ))
        .await
    }

    /// Send PARAM_SET once without waiting (the PARAM_VALUE answer arrives as an event).
    pub async fn set_param_nowait(&self, name: &str, value: f32) -> Result<(), BridgeError> {
        let id = param_id(name)?;
        let cfg = self.config();
        self.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: value,
            target_system: cfg.target_system,
            target_component: cfg.target_component,
            param_id: id.as_str().into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        }))
        .await
    }

    /// Wait (wall clock) for the first event `pick` accepts.
    pub async fn wait_for<T>(
        &self,
        rx: &mut broadcast::Receiver<Telemetry>,
        timeout: Duration,
        mut pick: impl FnMut(&Telemetry) -> Option<T>,
    ) -> Option<T> {
        let deadline = Instant::now() + timeout;
        loop {
            let ev = match tokio::time::timeout_at(deadline, rx.recv()).await {
                Err(_) => return None,
                Ok(Err(broadcast::error::RecvError::Lagged(_))) => continue,
                Ok(Err(broadcast::error::RecvError::Closed)) => return None,
                Ok(Ok(ev)) => ev,
            };
            if let Some(t) = pick(&ev) {
                return Some(t);
            }
            if matches!(ev, Telemetry::Disconnected { .. }) {
                return None;
            }
        }
    }

    /// Wait for the vehicle's first heartbeat (the link is up and someone answers).
    pub async fn wait_heartbeat(&self, timeout: Duration) -> Result<Telemetry, BridgeError> {
        let mut rx = self.subscribe();
        self.wait_for(&mut rx, timeout, |e| {
            matches!(e, Telemetry::Heartbeat { .. }).then(|| e.clone())
        })
        .await
        .ok_or(BridgeError::Timeout {
            what: "waiting for a HEARTBEAT".into(),
            attempts: 1,
            after: timeout,
        })
    }

    /// Read one parameter.
    pub async fn get_param(&self, name: &str) -> Result<f32, BridgeError> {
        let id = param_id(name)?;
        let cfg = self.config().clone();
        let mut rx = self.subscribe();
        for _ in 0..cfg.attempts {
            self.send(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: cfg.target_system,
                target_component: cfg.target_component,
                param_id: id.as_str().into(),
            }))
            .await?;
            if let Some(v) = self
                .wait_for(&mut rx, cfg.ack_timeout, |e| param_value_of(e, &id))
                .await
            {
                return Ok(v);
            }
        }
        Err(BridgeError::Timeout {
            what: format!("reading parameter {name}"),
            attempts: cfg.attempts,
            after: cfg.ack_timeout * cfg.attempts,
        })
    }

    /// Set a parameter, then read it back. A value the flight controller answers with but
    /// does not take is `ParamRefused`; no answer at all (an unknown name) is `Timeout`.
    pub async fn set_param(&self, name: &str, value: f32) -> Result<(), BridgeError> {
        let id = param_id(name)?;
        let cfg = self.config().clone();
        let mut rx = self.subscribe();
        let mut answered = None;
        for _ in 0..cfg.attempts {
            self.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: value,
                target_system: cfg.target_system,
                target_component: cfg.target_component,
                param_id: id.as_str().into(),
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            }))
            .await?;
            if let Some(v) = self
                .wait_for(&mut rx, cfg.ack_timeout, |e| param_value_of(e, &id))
                .await
            {
                answered = Some(v);
                break;
            }
        }
        let Some(echo) = answered else {
            return Err(BridgeError::Timeout {
                what: format!("setting parameter {name} = {value}"),
                attempts: cfg.attempts,
                after: cfg.ack_timeout * cfg.attempts,
            });
        };
        if !same(echo, value) {
            return Err(BridgeError::ParamRefused {
                name: id,
                wanted: value,
                got: echo,
            });
        }
        let back = self.get_param(name).await?;
        if !same(back, value) {
            return Err(BridgeError::ParamRefused {
                name: id,
                wanted: value,
                got: back,
            });
        }
        Ok(())
    }

    /// Send COMMAND_LONG until acknowledged: `Ok` on MAV_RESULT_ACCEPTED, `CommandRejected`
    /// (with any STATUSTEXT that came with it, such as ArduPilot's "PreArm: ...") otherwise.
    pub async fn command(&self, command: MavCmd, params: [f32; 7]) -> Result<(), BridgeError> {
        let cfg = self.config().clone();
        let mut rx = self.subscribe();
        let mut texts = Vec::new();
        for attempt in 0..cfg.attempts {
            let msg = command_long(
                cfg.target_system,
                cfg.target_component,
                command,
                params,
                attempt.min(255) as u8,
            );
            self.send(&msg).await?;
            let got = self
                .wait_for(&mut rx, cfg.ack_timeout, |e| match e {
                    Telemetry::StatusText { text, .. } => {
                        texts.push(text.clone());
                        None
                    }
                    Telemetry::CommandAck { command: c, result } if *c == command => {
                        (*result != MavResult::MAV_RESULT_IN_PROGRESS).then_some(*result)
                    }
                    _ => None,
                })
                .await;
            match got {
                Some(MavResult::MAV_RESULT_ACCEPTED) => return Ok(()),
                Some(result) => {
                    // A STATUSTEXT explaining a refusal may trail the ACK slightly.
                    let _ = self
                        .wait_for(&mut rx, Duration::from_millis(50), |e| match e {
                            Telemetry::StatusText { text, .. } => {
                                texts.push(text.clone());
                                None::<()>
                            }
                            _ => None,
                        })
                        .await;
                    return Err(BridgeError::CommandRejected {
                        command,
                        result,
                        text: texts.join("; "),
                    });
                }
                None => continue,
            }
        }
        Err(BridgeError::Timeout {
            what: format!("{command:?}"),
            attempts: cfg.attempts,
            after: cfg.ack_timeout * cfg.attempts,
        })
    }

    pub async fn arm(&self) -> Result<(), BridgeError> {
        self.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
        .await
    }

    pub async fn disarm(&self) -> Result<(), BridgeError> {
        self.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0; 7])
            .await
    }

    pub async fn set_mode(&self, mode: CopterMode) -> Result<(), BridgeError> {
        let custom = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32;
        self.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [custom, mode as u32 as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
        .await
    }

    /// Take off to `altitude_m` above the arming point (GUIDED, armed).
    pub async fn takeoff(&self, altitude_m: f32) -> Result<(), BridgeError> {
        self.command(
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0, altitude_m],
        )
        .await
    }

    /// Land where it is (mode LAND, as ArduPilot's own scripts do).
    pub async fn land(&self) -> Result<(), BridgeError> {
        self.set_mode(CopterMode::Land).await
    }

    /// Fly to a local NED point with heading `yaw_rad` (GUIDED). MAVLink has no
    /// acknowledgement for SET_POSITION_TARGET_LOCAL_NED: watch LOCAL_POSITION_NED.
    pub async fn goto_ned(&self, position_ned: [f32; 3], yaw_rad: f32) -> Result<(), BridgeError> {
        let cfg = self.config();
        self.send(&position_target(
            cfg.target_system,
            cfg.target_component,
            position_ned,
            yaw_rad,
        ))
        .await
    }

    /// Set the EKF origin (no GPS indoors: ArduPilot has none otherwise and will not arm).
    /// Confirmed by the GPS_GLOBAL_ORIGIN the vehicle sends back. MAVLink marks the message
    /// superseded by MAV_CMD_DO_SET_GLOBAL_ORIGIN, but ArduPilot 4.7 still takes it.
    #[allow(deprecated)]
    pub async fn set_origin(
        &self,
        lat_deg: f64,
        lon_deg: f64,
        alt_m: f64,
    ) -> Result<(), BridgeError> {
        let cfg = self.config().clone();
        let (lat, lon, alt) = (
            (lat_deg * 1e7).round() as i32,
            (lon_deg * 1e7).round() as i32,
            (alt_m * 1e3).round() as i32,
        );
        let mut rx = self.subscribe();
        for _ in 0..cfg.attempts {
            self.send(&MavMessage::SET_GPS_GLOBAL_ORIGIN(
                SET_GPS_GLOBAL_ORIGIN_DATA {
                    latitude: lat,
                    longitude: lon,
                    altitude: alt,
                    target_system: cfg.target_system,
                    time_usec: 0,
                },
            ))
            .await?;
            let ok = self
                .wait_for(&mut rx, cfg.ack_timeout, |e| match e {
                    Telemetry::GpsGlobalOrigin {
                        latitude_e7,
                        longitude_e7,
                        ..
                    } => Some(*latitude_e7 == lat && *longitude_e7 == lon),
                    _ => None,
                })
                .await;
            if ok == Some(true) {
                return Ok(());
            }
        }
        Err(BridgeError::Timeout {
            what: "setting the EKF origin (SET_GPS_GLOBAL_ORIGIN)".into(),
            attempts: cfg.attempts,
            after: cfg.ack_timeout * cfg.attempts,
        })
    }
}

/// SET_POSITION_TARGET_LOCAL_NED for a position (local NED, m) and heading (rad from north);
/// velocity, acceleration and yaw-rate fields are ignored.
pub fn position_target(
    target_system: u8,
    target_component: u8,
    position_ned: [f32; 3],
    yaw_rad: f32,
) -> MavMessage {
    let mask = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
    let [x, y, z] = position_ned;
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: 0,
        x,
        y,
        z,
        vx: 0.0,
        vy: 0.0,
        vz: 0.0,
        afx: 0.0,
        afy: 0.0,
        afz: 0.0,
        yaw: yaw_rad,
        yaw_rate: 0.0,
        type_mask: mask,
        target_system,
        target_component,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    })
}

/// COMMAND_LONG to a vehicle component.
pub fn command_long(
    target_system: u8,
    target_component: u8,
    command: MavCmd,
    p: [f32; 7],
    confirmation: u8,
) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command,
        target_system,
        target_component,
        confirmation,
    })
}

fn param_id(name: &str) -> Result<String, BridgeError> {
    if name.len() > 16 || name.is_empty() {
        return Err(BridgeError::ParamName(name.to_string()));
    }
    Ok(name.to_string())
}

fn param_value_of(e: &Telemetry, id: &str) -> Option<f32> {
    match e {
        Telemetry::ParamValue { name, value, .. } if name == id => Some(*value),
        _ => None,
    }
}

fn same(a: f32, b: f32) -> bool {
    (a - b).abs() <= PARAM_TOL * b.abs().max(1.0)
}
