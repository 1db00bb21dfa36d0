//! Errors the VO reports to its caller instead of panicking.

/// What went wrong with an input or a configuration.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum VoError {
    /// The image buffer does not match the stated size.
    #[error(
        "image buffer holds {len} bytes, but {width}x{height} with stride {stride} needs {needed}"
    )]
    ImageSize {
        len: usize,
        width: usize,
        height: usize,
        stride: usize,
        needed: usize,
    },
    /// A frame with a different size than the first one (the pyramid and grid are sized once).
    #[error("frame is {got_w}x{got_h}, but the VO was configured for {want_w}x{want_h}")]
    FrameSizeChanged {
        got_w: usize,
        got_h: usize,
        want_w: usize,
        want_h: usize,
    },
    /// Frames must arrive in capture order.
    #[error("frame time {t_us} us is not after the previous frame time {prev_us} us")]
    TimeNotIncreasing { t_us: u64, prev_us: u64 },
    /// A configuration value out of its valid range.
    #[error("invalid VO configuration: {0}")]
    Config(String),
}
