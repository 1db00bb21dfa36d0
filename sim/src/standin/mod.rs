//! The stand-in flight controller: for machines without ArduPilot SITL (CI), a vehicle that
//! speaks SITL's two interfaces the same way — it is the JSON-SITL physics backend's UDP
//! client (servo packets at SIM_RATE_HZ of sim time, JSON state back) and a MAVLink vehicle on
//! loopback TCP (5760 + 10·instance) that takes the messages and parameters the bench sends
//! ArduPilot. Inside: [`ekf`] (IMU prediction, delayed external-nav fusion), [`control`]
//! (position → velocity → acceleration → lean → attitude → rate), [`mixer`] (X quad, ArduPilot
//! motor order), modes GUIDED / LOITER / LAND, arming checks, and an external-nav failsafe.
//!
//! It is not ArduPilot and says so: its HEARTBEAT names MAV_AUTOPILOT_GENERIC, it announces
//! itself in STATUSTEXT, and its report says "stand-in".
//!
//! Determinism: it acts on sim time only. MAVLink input is read once per step, right after the
//! physics state for that step arrives; the bench makes a run repeatable by writing what it
//! sends for a step before it answers that step's servo packet.

pub mod control;
pub mod ekf;
pub mod mavlink_vehicle;
pub mod mixer;
pub mod params;
pub mod sitl_client;
mod vehicle;

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

pub use vehicle::{StandinReport, Vehicle};

/// Announced at boot and in every report.
pub const IDENTITY: &str = "vobench stand-in flight controller 0.1 (not ArduPilot)";

#[derive(Debug, thiserror::Error)]
pub enum StandinError {
    #[error("stand-in: {0}")]
    Io(String),
    #[error("stand-in: physics backend: {0}")]
    Physics(String),
    #[error("stand-in: no MAVLink client connected to {addr} within {after:?}")]
    NoClient { addr: SocketAddr, after: Duration },
}

/// Where the stand-in listens and talks, and how long it waits.
#[derive(Debug, Clone)]
pub struct StandinConfig {
    /// MAVLink TCP server address (SITL: 127.0.0.1:5760 + 10·instance). Port 0 picks one.
    pub mavlink_addr: SocketAddr,
    /// The JSON physics server (SITL: 127.0.0.1:9002 + 10·instance).
    pub physics_addr: SocketAddr,
    /// Seeds the simulated barometer and compass noise.
    pub seed: u64,
    /// Parameter values to start from (like SITL's `--defaults` file).
    pub defaults: Vec<(String, f32)>,
    /// How long to wait for the MAVLink client before the loop starts (SITL waits too).
    pub client_timeout: Duration,
    /// How long without a physics reply before giving up (SITL resends each second).
    pub physics_timeout: Duration,
    /// Stop after this much sim time, s (`None`: until stopped).
    pub max_sim_time_s: Option<f64>,
}

impl StandinConfig {
    /// SITL's ports for instance `n`: MAVLink 5760 + 10n, physics 9002 + 10n.
    pub fn instance(n: u16) -> StandinConfig {
        StandinConfig {
            mavlink_addr: SocketAddr::from(([127, 0, 0, 1], 5760 + 10 * n)),
            physics_addr: SocketAddr::from(([127, 0, 0, 1], 9002 + 10 * n)),
            seed: 0,
            defaults: Vec::new(),
            client_timeout: Duration::from_secs(30),
            physics_timeout: Duration::from_secs(10),
            max_sim_time_s: None,
        }
    }
}

/// A running stand-in.
pub struct StandinHandle {
    /// Where the MAVLink server listens (connect the bridge with `tcpout:{mavlink_addr}`).
    pub mavlink_addr: SocketAddr,
    stop: Arc<AtomicBool>,
    join: Option<JoinHandle<Result<StandinReport, StandinError>>>,
}

impl StandinHandle {
    /// Ask it to stop at its next step.
    pub fn stop(&self) {
        self.stop.store(true, Ordering::SeqCst);
    }

    /// Wait for it to finish (after [`stop`](Self::stop), `max_sim_time_s`, or an error).
    pub fn join(mut self) -> Result<StandinReport, StandinError> {
        match self.join.take().expect("joined once").join() {
            Ok(r) => r,
            Err(_) => Err(StandinError::Io("the stand-in thread panicked".into())),
        }
    }
}

impl Drop for StandinHandle {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
    }
}

/// Bind the MAVLink server now (so its address is known and a busy port is an error here),
/// then run the stand-in on its own thread: wait for the MAVLink client, then step physics.
pub fn spawn(cfg: StandinConfig) -> Result<StandinHandle, StandinError> {
    let mav = mavlink_vehicle::MavlinkVehicle::bind(cfg.mavlink_addr, 1, 1)?;
    let mavlink_addr = mav.local_addr();
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = stop.clone();
    let join = std::thread::Builder::new()
        .name("standin".into())
        .spawn(move || Vehicle::new(cfg, mav)?.run(&stop2))
        .map_err(|e| StandinError::Io(format!("starting the stand-in thread: {e}")))?;
    Ok(StandinHandle {
        mavlink_addr,
        stop,
        join: Some(join),
    })
}
