//! The world around the drone and the flight controller that stands in for ArduPilot.
//!
//! On a real drone this is everything that is not the companion computer: the room and its
//! light, the air, the airframe, the camera, IMU and rangefinder — and, where ArduPilot SITL is
//! not installed, the stand-in flight controller. It turns a `scenes::Scenario` into a
//! [`world::World`] that both the wgpu renderer and MuJoCo consume, so the drone hits the very
//! wall it sees.

pub mod ardupilot;
pub mod camera;
pub mod flight_path;
pub mod frames;
pub mod physics;
pub mod ray_cast;
pub mod render;
pub mod sensors;
pub mod sitl_json;
pub mod standin;
pub mod world;
