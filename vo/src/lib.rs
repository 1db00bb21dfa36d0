//! Monocular visual odometry for an indoor drone: camera frames (plus an optional downward
//! rangefinder and IMU samples) in; body pose, velocity, covariance and a quality figure out.
//!
//! This crate depends on no other crate of the bench and never sees ground truth, so it could
//! run on a real drone's companion computer.

pub mod align;
pub mod bundle;
pub mod camera;
pub mod error;
pub mod fast;
pub mod five_point;
pub mod frontend;
pub mod image;
pub mod imu_scale;
pub mod klt;
pub mod orb;
pub mod pipeline;
pub mod pnp;
pub mod pyramid;
pub mod ransac;
pub mod scale;
pub mod scale_filter;
pub mod triangulate;
pub mod window;

pub use camera::CameraIntrinsics;
pub use error::VoError;
pub use frontend::Frontend;
pub use image::{GrayImage, ImageView};
pub use pipeline::{
    FrameInput, ImuSample, RangeReading, ScaleStatus, TrackedPoint, TrackingState, Vo, VoConfig,
    VoEstimate,
};
