//! The error type of the renderer and the image writers.

use std::path::PathBuf;

use thiserror::Error;

/// Everything that can go wrong when configuring the renderer or writing images.
#[derive(Debug, Error)]
pub enum RenderError {
    /// The camera or lighting configuration cannot produce an image.
    #[error("invalid render configuration: {reason}")]
    InvalidConfig {
        /// What is wrong, naming the field and its value.
        reason: String,
    },
    /// Raw pixels do not match the stated dimensions.
    #[error("frame of {width}×{height} needs {expected} RGB bytes, got {got}")]
    FrameData {
        /// Width (pixels).
        width: u32,
        /// Height (pixels).
        height: u32,
        /// `3·width·height`.
        expected: usize,
        /// Bytes given.
        got: usize,
    },
    /// A frame added to an animation does not have the animation's size.
    #[error("frame is {got_width}×{got_height}, the animation is {width}×{height}")]
    FrameSize {
        /// Animation width.
        width: u32,
        /// Animation height.
        height: u32,
        /// The frame's width.
        got_width: u32,
        /// The frame's height.
        got_height: u32,
    },
    /// The image is too large (or empty) for the format.
    #[error("cannot write a {width}×{height} image as {format}: {reason}")]
    ImageSize {
        /// `PNG` or `GIF`.
        format: &'static str,
        /// Width (pixels).
        width: u32,
        /// Height (pixels).
        height: u32,
        /// Which limit it breaks.
        reason: &'static str,
    },
    /// A file-system operation failed.
    #[error("cannot {action} `{}`: {source}", .path.display())]
    Io {
        /// What was being done (`create a temporary file in`, `rename … to`, …).
        action: &'static str,
        /// The path it was done to.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The encoder failed.
    #[error("cannot encode {format} `{}`: {message}", .path.display())]
    Encode {
        /// `PNG` or `GIF`.
        format: &'static str,
        /// The destination.
        path: PathBuf,
        /// The encoder's message.
        message: String,
    },
}
