//! The RigMo-VAE (section 3.1 of the paper) in candle, CPU: a feed-forward network that
//! reads a short deforming point sequence and predicts Gaussian bones and per-frame SE(3)
//! motion. One file per component; each has a `Config`-driven `new(cfg, vb)` and `forward`.
//!
//! Index letters: b = batch, i = point, k = bone, t = frame (t = 1..T-1 are predicted from
//! frame 0), h = attention head, j = neighbour slot.
//!
//! Deviations from the paper, and why (the authors' code notes are in
//! ../shared/paper/authors-code-notes.md):
//! - Neighbourhoods of the (farthest-point-sampled) encoder points are the k sampled points
//!   nearest along the full-resolution mesh's edges (`resample.rs`), not 1-rings: after
//!   sampling there is no mesh left to walk, and the paper's "geodesic neighbourhood
//!   preservation" asks for surface distance. Generated training figures are point clouds
//!   and use 3D distance; so does any input without triangles.
//! - Meshes under the encoder size are midpoint-subdivided until they reach it, as the
//!   paper does; point clouds that small are used as they are (attention is local or
//!   through bone tokens, so any N works).
//! - Bone tokens are picked by farthest point sampling over frame-0 xyz (the paper's
//!   description), not over features (the authors' code), so bones do not move with the
//!   window's features.
//! - The rig is deterministic (no rig KL), as in the authors' code.

pub mod config;
pub mod data;
pub mod decoder;
pub mod infer;
pub mod layers;
pub mod motion_branch;
pub mod resample;
pub mod rig_branch;
pub mod skinning_layer;
pub mod train;
pub mod vae;

pub use config::Config;
pub use vae::{RigMoVae, VaeOutput};
