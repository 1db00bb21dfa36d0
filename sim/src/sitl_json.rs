//! sitl_json
