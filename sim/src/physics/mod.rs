//! Flight dynamics: the airframe and the room as MuJoCo sees them, integrated by MuJoCo in a
//! lockstep Python child.
//!
//! - [`mjcf`]: the MJCF model, built from the scene's vehicle and [`crate::world::World`].
//! - [`motor`]: PWM → rotor speed (first-order lag) → thrust (∝ speed², MOT_THST_EXPO curve).
//! - [`wind`]: steady wind and gusts from the scene's faults.
//! - [`client`] + [`protocol`] + `mailbox`: the child process, its binary lockstep protocol,
//!   and the shared page each step's request and reply cross.
//! - [`Quad`]: all of these together — PWM in, [`State`] out, one call per step.
//! - [`bench_physics`]: steps per second including the process round trip.

pub mod client;
mod mailbox;
pub mod mjcf;
pub mod motor;
pub mod protocol;
mod quad;
pub mod wind;

use std::path::PathBuf;

pub use client::{ChildOptions, Handovers, PhysicsClient, find_python};
pub use mjcf::{Airframe, GRAVITY};
pub use motor::Motors;
pub use quad::{
    BenchResult, Contact, PhysicsOptions, Pose, Quad, State, bench_physics, default_home,
};
pub use wind::Wind;

/// What can go wrong with the physics.
#[derive(Debug, thiserror::Error)]
pub enum PhysicsError {
    #[error(
        "no Python interpreter at {path} (from {from}); run ci/setup.sh to create the venv, or set VOBENCH_PYTHON"
    )]
    NoPython { path: PathBuf, from: String },
    #[error("could not start the physics child with {python}: {source}")]
    Spawn {
        python: PathBuf,
        source: std::io::Error,
    },
    /// The child died or broke the protocol; the message has its status and last stderr lines.
    #[error("{0}")]
    Died(String),
    /// The child did not answer in time and was killed.
    #[error("{0}")]
    Hung(String),
    /// A call after the child had already failed.
    #[error("physics is gone after an earlier failure: {0}")]
    Dead(String),
    /// The scene cannot be simulated (e.g. an unknown vehicle preset).
    #[error("cannot simulate this scene: {0}")]
    Scene(String),
    /// MuJoCo produced a non-finite state (the simulation blew up).
    #[error("physics diverged at t = {t_s} s: {what}")]
    Diverged { t_s: f64, what: String },
}
