//! The Rerun SDK under one name: `re_sdk` (recording streams, blueprints) and the logged
//! types of `re_sdk_types`, as the `rerun` crate re-exports them.

pub use re_sdk::*;
pub use re_sdk_types::archetypes::*;
pub use re_sdk_types::components::{Color, TextLogLevel};
pub use re_sdk_types::datatypes::{ChannelDatatype, Quaternion, Rgba32};
