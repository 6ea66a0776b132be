use thiserror::Error;

/// Everything the rigmo crate can refuse. Asset-format errors live in the converter.
#[derive(Debug, Error)]
pub enum RigError {
    #[error("sequence has no vertices")]
    NoVertices,
    #[error("sequence has no frames")]
    NoFrames,
    #[error("frame data holds {got} positions, expected {frames} frames x {vertices} vertices")]
    FrameSizeMismatch { got: usize, frames: usize, vertices: usize },
    #[error("non-finite position at frame {frame}, vertex {vertex}")]
    NonFinite { frame: usize, vertex: usize },
    #[error("triangle {triangle} references vertex {index}, but there are only {vertices}")]
    IndexOutOfRange { triangle: usize, index: u32, vertices: usize },
    #[error("invalid option {name}: {reason}")]
    InvalidOption { name: &'static str, reason: String },
}
