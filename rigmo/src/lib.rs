//! rigmo: the RigMo rig representation (Gaussian bones, geodesic-aware skinning, root and
//! per-bone SE(3) tracks, LBS) and the per-sequence solver that finds such a rig for one
//! vertex cache. This crate never reads or writes asset formats; the converter does.

// `!(x > 0.0)` is how this crate rejects NaN together with the values out of range.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// The numeric kernels index several arrays with one loop variable, as their formulas do.
#![allow(clippy::needless_range_loop)]

pub mod dit;
pub mod error;
pub mod gaussian;
pub mod geodesic;
pub mod math;
pub mod metrics;
pub mod network;
pub mod rig;
pub mod skinning;
pub mod solver;

pub use error::RigError;
pub use gaussian::GaussianBone;
pub use math::Rigid;
pub use rig::{BoneKey, Rig};
pub use skinning::{Influences, MAX_INFLUENCES};
pub use solver::{solve, solve_from_influences, Iterations, Progress, Sequence, SolveReport, SolverConfig, Tolerance};
