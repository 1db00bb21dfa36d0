//! vobench — the test engineer of the bench: it flies scenes, compares what the drone believed
//! with what really happened, and reports. It alone sees both ground truth and estimates, so
//! every metric lives here.

pub mod closed_loop;
pub mod cmd;
pub mod cpu;
pub mod dataset;
pub mod faults;
pub mod metrics;
pub mod mission;
pub mod outcome;
pub mod plot;
pub mod progress;
pub mod rerun_log;
pub mod suite;
pub mod sweep;
pub mod traj;
