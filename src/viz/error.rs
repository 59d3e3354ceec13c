//! What can stop a picture, an animation or an export: the file, the encoder, the size,
//! or the replay it is drawn from — each naming the file or the trace.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum VizError {
    /// The file could not be created or written.
    #[error("{}: {source}", path.display())]
    File { path: PathBuf, source: std::io::Error },
    /// The encoder (PNG, GIF, MCAP) refused what it was given.
    #[error("{}: {reason}", path.display())]
    Encode { path: PathBuf, reason: String },
    /// A GIF side is at most 65535 pixels.
    #[error("{}: the animation is too {side} ({pixels} pixels; 65535 at most)", path.display())]
    TooLarge { path: PathBuf, side: &'static str, pixels: usize },
    #[error("{}: a {width}x{height} frame in a {animation_width}x{animation_height} animation", path.display())]
    FrameSize { path: PathBuf, width: usize, height: usize, animation_width: usize, animation_height: usize },
    /// The trace could not be replayed (the error names it).
    #[error(transparent)]
    Replay(#[from] crate::trace::TraceError),
    /// The replay did not reproduce the recording: nothing is drawn from it.
    #[error("{trace}: the replay diverged at step {step} ({kind}){then}")]
    Diverged { trace: String, step: u32, kind: String, then: &'static str },
    /// The replay ended without the episode's result.
    #[error("{trace}: the replay ended without a result")]
    NoResult { trace: String },
}
