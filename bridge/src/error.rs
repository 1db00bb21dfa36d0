use std::time::Duration;

use mavlink::dialects::ardupilotmega::{MavCmd, MavResult};

/// What can go wrong talking to the flight controller. Every wait ends in one of these.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error("cannot connect to `{url}`: {source}")]
    Connect { url: String, source: std::io::Error },
    #[error("connecting to `{url}` timed out after {after:?}")]
    ConnectTimeout { url: String, after: Duration },
    #[error("MAVLink send failed: {0}")]
    Send(String),
    #[error("the link is down: {0}")]
    Disconnected(String),
    #[error(
        "{what}: no answer from the flight controller after {attempts} attempts over {after:?}"
    )]
    Timeout {
        what: String,
        attempts: u32,
        after: Duration,
    },
    #[error("parameter {name}: the flight controller refused {wanted} and kept {got}")]
    ParamRefused { name: String, wanted: f32, got: f32 },
    #[error("parameter name `{0}` is longer than MAVLink's 16 characters")]
    ParamName(String),
    #[error("{command:?} refused: {result:?}{}", if text.is_empty() { String::new() } else { format!(" ({text})") })]
    CommandRejected {
        command: MavCmd,
        result: MavResult,
        text: String,
    },
}
