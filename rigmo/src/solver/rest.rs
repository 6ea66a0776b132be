//! The bind-pose step: with the weights and bone motions fixed, each vertex's rest position
//! is the point whose skinned trajectory best follows the input over all frames.
//!
//! The alternation fits the rig to the first frame taken as the bind pose, so whatever that
//! frame holds that no bone motion makes (a capture's noise, a soft body's sag, a blend
//! between bones that the weights cannot repeat) is carried into every frame. Moving the
//! bind positions too gives the least-squares fit 3N more unknowns, each found in closed
//! form, and the file stores bind positions anyway: glTF's POSITION and UsdSkel's points
//! are the mesh the joints bind, not a frame of the animation.
//!
//! Shapes: rest [N], frames [T, N], world [T, K] (i = vertex, t = frame, k = bone).

use super::weights::PairMoments;
use super::{transforms, weights, Sequence, SolverConfig};
use crate::math::Rigid;
use crate::skinning::{Influences, MAX_INFLUENCES};
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// Vertices per parallel chunk: each chunk walks the frames in order, so it reads each
/// frame's positions for its vertices as one contiguous run.
const CHUNK: usize = 256;

/// Weight of the pull towards the current position, relative to the mean eigenvalue of a
/// vertex's normal matrix: it keeps the step defined where the blended rotations leave the
/// matrix singular, and is far below anything a fit can see elsewhere.
const PROXIMAL: f64 = 1e-9;

/// One bind-pose step: [N] new rest positions, each rounded to float32 (the precision a
/// file stores), from the current `seq.rest`, weights and motions `world` [T, K].
///
/// For vertex i with weights w_j, frame t reconstructs `A_t p + b_t` with
/// `A_t = Σ_j w_j R_tj` and `b_t = Σ_j w_j t_tj`; the minimiser of Σ_t |A_t p + b_t − v_t|²
/// solves `(Σ_t A_tᵀA_t) p = Σ_t A_tᵀ(v_t − b_t)`. The sums over frames of the pair
/// products come from [`PairMoments`] (K²·T once), so only `Σ_t R_tjᵀ v_t` is per vertex.
/// A tiny proximal term keeps the step a descent where the matrix is near singular.
pub fn update(seq: &Sequence, influences: &[Influences], world: &[Rigid], k: usize) -> Vec<DVec3> {
    let (n, frames) = (seq.vertices, seq.frame_count);
    let moments = PairMoments::new(world, k, frames);
    let chunks: Vec<Vec<DVec3>> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let first = c * CHUNK;
            let count = CHUNK.min(n - first);
            // [count, 4] Σ_t R_tjᵀ v_t for each of the vertex's influence slots.
            let mut pulled = vec![[DVec3::ZERO; MAX_INFLUENCES]; count];
            for t in 0..frames {
                let frame = &world[t * k..(t + 1) * k];
                for (r, acc) in pulled.iter_mut().enumerate() {
                    let v = seq.pos(t, first + r);
                    for (slot, (j, _)) in influences[first + r].iter().enumerate() {
                        acc[slot] += frame[j as usize].rot.transpose() * v;
                    }
                }
            }
            pulled
                .iter()
                .enumerate()
                .map(|(r, acc)| {
                    let i = first + r;
                    let inf = &influences[i];
                    let mut m = DMat3::ZERO;
                    let mut rhs = DVec3::ZERO;
                    for (slot, (j, wj)) in inf.iter().enumerate() {
                        rhs += acc[slot] * wj;
                        for (l, wl) in inf.iter() {
                            let idx = j as usize * moments.k + l as usize;
                            m += moments.a[idx] * (wj * wl);
                            rhs -= moments.u[idx] * (0.5 * wj * wl);
                        }
                    }
                    let old = seq.rest[i];
                    let lambda = PROXIMAL * (m.x_axis.x + m.y_axis.y + m.z_axis.z) / 3.0;
                    let m = m + DMat3::IDENTITY * lambda;
                    let det = m.determinant();
                    if !(det.is_finite() && det > 0.0) {
                        return old;
                    }
                    let p = m.inverse() * (rhs + old * lambda);
                    if !p.is_finite() {
                        return old;
                    }
                    DVec3::new(p.x as f32 as f64, p.y as f32 as f64, p.z as f32 as f64)
                })
                .collect()
        })
        .collect();
    chunks.into_iter().flatten().collect()
}

/// What [`refine`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct Refined {
    /// [N] the bind positions the weights and motions fit.
    pub rest: Vec<DVec3>,
    /// Σ|v − v̂|² with them.
    pub err: f64,
    /// Rounds of bind-pose, weight and transform steps run.
    pub rounds: usize,
}

/// Alternates bind-pose, weight and transform steps from a solved rig, at most `rounds`
/// times, stopping where a round gains less than `cfg.tolerance` (relative) for
/// `cfg.patience` rounds in a row. Every step minimises the error over its own unknowns,
/// so the error never rises (the float32 rounding of the positions aside, which the best
/// rig kept guards against). `influences` and `world` are updated to the best rig, whose
/// error `err` was when it started. An exact fit (E_RMS under the solver's exactness level
/// against `diag`) is left as it is.
pub fn refine(
    seq: &Sequence,
    cfg: &SolverConfig,
    influences: &mut Vec<Influences>,
    world: &mut Vec<Rigid>,
    k: usize,
    err: f64,
    rounds: usize,
    diag: f64,
) -> Refined {
    let mut best = Refined {
        rest: seq.rest.to_vec(),
        err,
        rounds: 0,
    };
    let mut rest = best.rest.clone();
    let (mut inf, mut wor) = (influences.clone(), world.clone());
    let mut stalls = 0;
    let mut done = 0;
    while done < rounds && crate::metrics::e_rms_from_sum(best.err, seq.vertices, seq.frame_count, diag) > super::EXACT_E_RMS {
        let now = Sequence { rest: &rest, ..*seq };
        let moved = update(&now, &inf, &wor, k);
        let moved_seq = Sequence { rest: &moved, ..*seq };
        weights::update(&moved_seq, &wor, k, cfg, &mut inf);
        let e = transforms::update(&moved_seq, &inf, &mut wor, k);
        rest = moved;
        done += 1;
        let gained = best.err - e;
        if e < best.err {
            best.rest.clone_from(&rest);
            best.err = e;
            influences.clone_from(&inf);
            world.clone_from(&wor);
        }
        best.rounds = done;
        if gained < cfg.tolerance * best.err {
            stalls += 1;
            if stalls >= cfg.patience.max(1) {
                break;
            }
        } else {
            stalls = 0;
        }
    }
    best
}
