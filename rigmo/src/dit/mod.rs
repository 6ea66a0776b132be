//! Motion-DiT (section 3.2 of the paper): a diffusion transformer that generates and
//! completes motion in the RigMo-VAE's latent space, conditioned on the rig. One file per
//! component: `config`, `schedule` (DDPM, v-prediction, DDIM), `condition` (anchor and
//! global tokens), `ista` (one block), `model`, `latents` (VAE-encoded data), `train`,
//! `sample`, `generate` (world-space bone tracks for the writers).
//!
//! Shapes: b = batch, k = bone, s = stream (K bones then the root), l = latent frame
//! (frame l + 1 of the window; frame 0 is the rest frame the rig comes from), h = width.
//!
//! Choices where the paper is silent, and why:
//! - The diffusion runs on each stream's own latent (D_dyn per bone, D_root for the root)
//!   divided by its RMS over the training latents; the width-H projection is inside the
//!   network. Diffusing the projected tensor would let a learned projection shrink the
//!   data the noise schedule is defined on.
//! - λ_lat weighs the v-prediction MSE (the objective v-parameterisation trains); the
//!   rotation, translation and vertex terms are taken on the decoded x̂₀.
//! - The rotation term is 1 − |⟨q̂, q⟩| = 1 − cos(θ/2), monotone in the geodesic angle θ
//!   and smooth at θ = 0, where acos is not.
//! - Frame-level cross-attention reads, per stream, a rest-frame key plus the clean
//!   observed frames, so it is defined when only the rest frame is observed.
//! - Observed frames' latents come from encoding a window whose unobserved frames are
//!   filled from the observed ones (linear between keys, held after the last), so nothing
//!   unobserved leaks into the conditioning.

pub mod condition;
pub mod config;
pub mod generate;
pub mod ista;
pub mod latents;
pub mod model;
pub mod sample;
pub mod schedule;
pub mod train;

pub use config::{DitConfig, Variant};
pub use model::{MotionDit, MotionLatents};
pub use schedule::NoiseSchedule;

#[cfg(test)]
mod tests;
