//! The same bridge for a synchronous caller (the bench's step loop): it owns a small tokio
//! runtime and blocks on each call. Safe to use from several threads at once (one thread
//! stepping and streaming estimates, another waiting on a command).

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::broadcast;

use mavlink::dialects::ardupilotmega::{MavCmd, MavMessage};

use crate::control::CopterMode;
use crate::error::BridgeError;
use crate::link::{Bridge, BridgeConfig, NavOutcome, NavStats};
use crate::nav::NavEstimate;
use crate::telemetry::Telemetry;

/// A subscription to the telemetry events (see [`BlockingBridge::subscribe`]).
pub type TelemetryRx = broadcast::Receiver<Telemetry>;

#[derive(Clone)]
pub struct BlockingBridge {
    rt: Arc<tokio::runtime::Runtime>,
    inner: Bridge,
}

impl BlockingBridge {
    pub fn connect(url: &str, cfg: BridgeConfig) -> Result<BlockingBridge, BridgeError> {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("bridge")
            .enable_all()
            .build()
            .map_err(|source| BridgeError::Connect {
                url: url.to_string(),
                source,
            })?;
        let inner = rt.block_on(Bridge::connect(url, cfg))?;
        Ok(BlockingBridge {
            rt: Arc::new(rt),
            inner,
        })
    }

    /// The async bridge underneath, for callers that have a runtime of their own.
    pub fn bridge(&self) -> &Bridge {
        &self.inner
    }

    pub fn subscribe(&self) -> broadcast::Receiver<Telemetry> {
        self.inner.subscribe()
    }

    /// Drain the events that have arrived, without waiting.
    pub fn try_events(rx: &mut broadcast::Receiver<Telemetry>) -> Vec<Telemetry> {
        let mut out = Vec::new();
        loop {
            match rx.try_recv() {
                Ok(e) => out.push(e),
                Err(broadcast::error::TryRecvError::Lagged(_)) => continue,
                Err(_) => return out,
            }
        }
    }

    /// Write one message now, without waiting for any answer (the bench's lockstep loop sends
    /// a step's commands this way before it answers that step).
    pub fn send(&self, msg: &MavMessage) -> Result<(), BridgeError> {
        self.rt.block_on(self.inner.send(msg))
    }

    pub fn send_nav(&self, est: &NavEstimate, now_us: u64) -> Result<NavOutcome, BridgeError> {
        self.rt.block_on(self.inner.send_nav(est, now_us))
    }

    pub fn advance(&self, now_us: u64) -> Result<(), BridgeError> {
        self.rt.block_on(self.inner.advance(now_us))
    }

    /// Bytes written to the link so far ([`Bridge::bytes_sent`]).
    pub fn bytes_sent(&self) -> u64 {
        self.inner.bytes_sent()
    }

    pub fn nav_stats(&self) -> NavStats {
        self.inner.nav_stats()
    }

    pub fn wait_heartbeat(&self, timeout: Duration) -> Result<Telemetry, BridgeError> {
        self.rt.block_on(self.inner.wait_heartbeat(timeout))
    }

    pub fn set_param(&self, name: &str, value: f32) -> Result<(), BridgeError> {
        self.rt.block_on(self.inner.set_param(name, value))
    }

    pub fn get_param(&self, name: &str) -> Result<f32, BridgeError> {
        self.rt.block_on(self.inner.get_param(name))
    }

    pub fn set_origin(&self, lat_deg: f64, lon_deg: f64, alt_m: f64) -> Result<(), BridgeError> {
        self.rt
            .block_on(self.inner.set_origin(lat_deg, lon_deg, alt_m))
    }

    pub fn arm(&self) -> Result<(), BridgeError> {
        self.rt.block_on(self.inner.arm())
    }

    pub fn disarm(&self) -> Result<(), BridgeError> {
        self.rt.block_on(self.inner.disarm())
    }

    pub fn set_mode(&self, mode: CopterMode) -> Result<(), BridgeError> {
        self.rt.block_on(self.inner.set_mode(mode))
    }

    pub fn takeoff(&self, altitude_m: f32) -> Result<(), BridgeError> {
        self.rt.block_on(self.inner.takeoff(altitude_m))
    }

    pub fn goto_ned(&self, position_ned: [f32; 3], yaw_rad: f32) -> Result<(), BridgeError> {
        self.rt.block_on(self.inner.goto_ned(position_ned, yaw_rad))
    }

    pub fn land(&self) -> Result<(), BridgeError> {
        self.rt.block_on(self.inner.land())
    }

    pub fn command_nowait(&self, command: MavCmd, params: [f32; 7]) -> Result<(), BridgeError> {
        self.rt.block_on(self.inner.command_nowait(command, params))
    }

    pub fn set_param_nowait(&self, name: &str, value: f32) -> Result<(), BridgeError> {
        self.rt.block_on(self.inner.set_param_nowait(name, value))
    }

    pub fn close(&self) {
        self.inner.close();
    }
}
