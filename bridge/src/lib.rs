//! The companion computer's MAVLink side: external navigation out, telemetry in, and the
//! commands that configure and fly the vehicle.
//!
//! It depends on no crate of ours, so its API speaks MAVLink's own frames (local NED, body
//! FRD); the bench converts with `sim::frames`. Everything the bench decides runs on the sim
//! time it passes in ([`Bridge::send_nav`], [`Bridge::advance`]); only the waits for
//! acknowledgements use the wall clock, as bounds.

pub mod blocking;
pub mod control;
pub mod error;
pub mod faults;
pub mod link;
pub mod nav;
pub mod telemetry;

pub use blocking::{BlockingBridge, TelemetryRx};
pub use control::CopterMode;
pub use error::BridgeError;
pub use faults::{Fate, FaultKind, FaultWindow, LinkFaults};
pub use link::{Bridge, BridgeConfig, NavOutcome, NavStats, heartbeat};
pub use mavlink;
pub use nav::{NavEstimate, NavFormat, RateLimiter, encode};
pub use telemetry::Telemetry;
