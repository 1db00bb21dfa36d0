//! Telemetry from the flight controller as typed events.

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{MavCmd, MavMessage, MavModeFlag, MavResult};

/// One message from the vehicle that the bench acts on.
#[derive(Debug, Clone, PartialEq)]
pub enum Telemetry {
    Heartbeat {
        system_id: u8,
        component_id: u8,
        /// MAV_TYPE, raw.
        mav_type: u32,
        /// MAV_AUTOPILOT, raw.
        autopilot: u32,
        /// Flight mode (ArduCopter numbering: 4 GUIDED, 5 LOITER, 9 LAND).
        custom_mode: u32,
        armed: bool,
        /// MAV_STATE, raw.
        system_status: u32,
    },
    LocalPosition {
        time_boot_ms: u32,
        position_ned: [f32; 3],
        velocity_ned: [f32; 3],
    },
    Attitude {
        time_boot_ms: u32,
        roll: f32,
        pitch: f32,
        yaw: f32,
        rates_frd: [f32; 3],
    },
    EkfStatus {
        /// EKF_STATUS_FLAGS bits.
        flags: u16,
        velocity_variance: f32,
        pos_horiz_variance: f32,
        pos_vert_variance: f32,
        compass_variance: f32,
    },
    StatusText {
        severity: u8,
        text: String,
    },
    CommandAck {
        command: MavCmd,
        result: MavResult,
    },
    ParamValue {
        name: String,
        value: f32,
        index: u16,
        count: u16,
    },
    GpsGlobalOrigin {
        latitude_e7: i32,
        longitude_e7: i32,
        altitude_mm: i32,
    },
    /// The link went down; nothing more will arrive.
    Disconnected {
        reason: String,
    },
}

impl Telemetry {
    /// The event for `msg`, `None` for messages the bench does not use.
    pub fn from_mavlink(header: &MavHeader, msg: &MavMessage) -> Option<Telemetry> {
        Some(match msg {
            MavMessage::HEARTBEAT(h) => Telemetry::Heartbeat {
                system_id: header.system_id as u8,
                component_id: header.component_id,
                mav_type: h.mavtype as u32,
                autopilot: h.autopilot as u32,
                custom_mode: h.custom_mode,
                armed: h
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
                system_status: h.system_status as u32,
            },
            MavMessage::LOCAL_POSITION_NED(p) => Telemetry::LocalPosition {
                time_boot_ms: p.time_boot_ms,
                position_ned: [p.x, p.y, p.z],
                velocity_ned: [p.vx, p.vy, p.vz],
            },
            MavMessage::ATTITUDE(a) => Telemetry::Attitude {
                time_boot_ms: a.time_boot_ms,
                roll: a.roll,
                pitch: a.pitch,
                yaw: a.yaw,
                rates_frd: [a.rollspeed, a.pitchspeed, a.yawspeed],
            },
            MavMessage::EKF_STATUS_REPORT(e) => Telemetry::EkfStatus {
                flags: e.flags.bits(),
                velocity_variance: e.velocity_variance,
                pos_horiz_variance: e.pos_horiz_variance,
                pos_vert_variance: e.pos_vert_variance,
                compass_variance: e.compass_variance,
            },
            MavMessage::STATUSTEXT(s) => Telemetry::StatusText {
                severity: s.severity as u8,
                text: char_array_text(&s.text[..]),
            },
            MavMessage::COMMAND_ACK(a) => Telemetry::CommandAck {
                command: a.command,
                result: a.result,
            },
            MavMessage::PARAM_VALUE(p) => Telemetry::ParamValue {
                name: char_array_text(&p.param_id[..]),
                value: p.param_value,
                index: p.param_index,
                count: p.param_count,
            },
            MavMessage::GPS_GLOBAL_ORIGIN(o) => Telemetry::GpsGlobalOrigin {
                latitude_e7: o.latitude,
                longitude_e7: o.longitude,
                altitude_mm: o.altitude,
            },
            _ => return None,
        })
    }
}

/// A NUL-padded MAVLink char array as text.
pub fn char_array_text(bytes: &[u8]) -> String {
    let end = bytes.iter().position(|b| *b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}
