//! The stretch rounds: after the bind-pose rounds, each bone's per-frame motion may also
//! stretch along three fixed axes of its own ([`transforms::stretch_axes`]), fitted with
//! the weights ([`transforms::update_scaled`]).
//!
//! Linear blend skinning with rigid bones cannot follow a bulging muscle, a squashing soft
//! body or a morph that swells a region: the bones around it can only blend rigid
//! motions. glTF 2.0 and UsdSkel both animate a joint's scale, and every client skins with
//! the joint's full matrix. A joint's scale acts along the joint's own axes, so with the
//! bone's axes as its bind orientation a per-axis scale per frame is exactly a stretch
//! along them: the 3 numbers of the scale key glTF stores for a uniform scale too. Each
//! scale is a float16 value (UsdSkel's half3 joint scales hold it exactly, so USD and glTF
//! play the same rig); bones whose stretch gains too little keep exactly 1 in every frame,
//! and the writers give only the others a scale track.
//!
//! Shapes: frames [T, N], world [T, K], axes [K] (i = vertex, t = frame, k = bone).

use super::{transforms, weights, Sequence, SolverConfig};
use crate::math::Rigid;
use crate::skinning::Influences;
use glam::{DMat3, DVec3};

/// What [`refine`] did: rounds run and Σ|v − v̂|² at their end.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Refined {
    pub rounds: usize,
    pub err: f64,
}

/// Alternates bind-pose steps (where `move_rest`, held near the first frame by
/// [`DRIFT_COST`]), stretched transform steps (each bone along its `axes` [K]) and weight
/// steps (in one round of every [`super::rest::ROUNDS_PER_WEIGHT_STEP`], from the first),
/// from the bind pose `rest`, at most `rounds` times, stopping where a round gains less
/// than [`super::rest::rest_tolerance`] (relative) for `cfg.patience` rounds in a row, as
/// the bind-pose rounds do. Each step minimises the error over its own unknowns (a rigid
/// motion is a stretch of 1, so the first round starts from the rigid rig's error; the
/// bind-pose step is the same least squares for any linear bone motion). The bind pose
/// the rigid rounds found suits rigid bones: moved on with the stretches, E_RMS fell a
/// further 0.90× in geometric mean on five shared sequences for 1.35× the time (session
/// 36). With `cfg.scale_extrapolation` above 0 each round first carries the stretched
/// tracks along their last round's step ([`super::Momentum`]); a round that ends worse
/// than it started is undone (bind pose, weights and tracks) and is no stall. `rest`,
/// `influences` and `world` end at the best rig; `err` is the error they start at. An
/// exact fit is left as it is.
#[allow(clippy::too_many_arguments)]
pub fn refine(
    seq: &Sequence,
    rest: &mut Vec<DVec3>,
    cfg: &SolverConfig,
    influences: &mut Vec<Influences>,
    world: &mut Vec<Rigid>,
    k: usize,
    axes: &[DMat3],
    move_rest: bool,
    err: f64,
    rounds: usize,
    diag: f64,
    progress: &mut dyn FnMut(super::Progress),
) -> Refined {
    let mut best = Refined { rounds: 0, err };
    let (mut inf, mut wor) = (influences.clone(), world.clone());
    let e_rms = |err: f64| crate::metrics::e_rms_from_sum(err, seq.vertices, seq.frame_count, diag);
    let mut stalls = super::rest::Stalls::new(cfg, seq);
    let stretch: Vec<Option<DMat3>> = axes.iter().map(|&u| Some(u)).collect();
    let mut momentum = super::Momentum::stretched(cfg.scale_extrapolation, axes);
    // The bind pose of (inf, wor), and their Σ|v − v̂|²: what an undone round goes back to.
    let mut now = rest.clone();
    let mut err_now = err;
    while best.rounds < rounds && e_rms(best.err) > super::EXACT_E_RMS {
        let start = momentum.begin_round(&Sequence { rest: &now, ..*seq }, &inf, &mut wor, k);
        let moved = if move_rest {
            // Plain rounds hardly move the bind pose (v0.22.0's rigs: at most 0.6% of the
            // diagonal on the shared sequences), so only carried ones are charged.
            let pull = if momentum.on() {
                DRIFT_COST * err_now / (seq.vertices as f64 * diag * diag)
            } else {
                0.0
            };
            super::rest::update(&Sequence { rest: &now, ..*seq }, &inf, &wor, k, pull)
        } else {
            now.clone()
        };
        let at = Sequence { rest: &moved, ..*seq };
        if best.rounds.is_multiple_of(super::rest::ROUNDS_PER_WEIGHT_STEP) {
            weights::update(&at, &wor, k, cfg, &mut inf);
        }
        let mut e = transforms::update_scaled(&at, &inf, &mut wor, k, &stretch);
        let undone = momentum.end_round(start, e, err_now, &mut wor, &mut inf);
        if undone {
            e = err_now;
        } else {
            now = moved;
        }
        err_now = e;
        best.rounds += 1;
        let gained = best.err - e;
        if e < best.err {
            best.err = e;
            influences.clone_from(&inf);
            world.clone_from(&wor);
            rest.clone_from(&now);
        }
        progress(super::Progress::Scale {
            round: best.rounds,
            of: rounds,
            e_rms: e_rms(best.err),
        });
        // An undone round is not a stall: the next one is a plain step.
        if undone {
            continue;
        }
        if stalls.stop_after(gained, best.err) {
            break;
        }
    }
    best
}

/// What the extrapolated stretch rounds' bind-pose steps charge for moving the bind pose off the
/// input's first frame: a move of RMS δ (a fraction of the bounding-box diagonal) costs
/// `DRIFT_COST · δ²` of the error the round starts at (a pull of `DRIFT_COST · err /
/// (N · diag²)` on each vertex, [`super::rest::update`]), so a 1% move must take more than
/// 10% off the error. Linear blend skinning lets a bone's motion move into its vertices'
/// bind positions at little cost to the fit, and extrapolated rounds walk that way. Without
/// a charge (session 37, `rigmo convert` at the defaults, seed 0) the bind positions moved
/// up to 11.6% of the diagonal on dolphin_md2 (2.6% in RMS) and 7.1% on faerie_md2 for
/// E_RMS 0.5721 and 0.4964; at 1000, up to 1.1% and 1.9% for 0.5662 and 0.4965, and where a
/// move buys much (fox_run 0.0056, 1.6%; cesiumman_walk 0.0192, 2.6%) it still happens.
/// 300 let dolphin_md2 move 2.7%. A pull relative to each vertex's normal matrix instead
/// of the error held the MD2 characters only where it also gave back more than half of
/// fox_run's gain (0.0071, against 0.0082 plain).
pub const DRIFT_COST: f64 = 1000.0;

/// How many times its share of the rig's numbers a bone's scale track must take off the
/// squared error to be kept ([`drop_small_scales`]): 1, the break-even of error against
/// size in their relative terms. On sydney_md2, 0 (every track kept), 1 and 4 gave E_RMS
/// 0.4920, 0.4960 and 0.5027 (0.5072 rigid) for 441, 405 and 365 KiB (319 rigid)
/// (session 35, `rigmo convert` at the defaults).
pub const SCALE_GAIN_PER_SHARE: f64 = 1.0;

/// The share of the rig's numbers one scale track adds: T of about 7 per vertex (bind
/// position and weights) and 7 per bone and frame (translation and rotation). What a file
/// stores per number differs little between them (float32 mostly), so this is about the
/// share of the file too.
pub fn track_share(vertices: usize, frames: usize, bones: usize) -> f64 {
    frames as f64 / (7.0 * vertices as f64 + 7.0 * (bones * frames) as f64).max(1.0)
}

/// Sets to 1 the scales of bones whose scale track lowers Σ|v − v̂|² by less than
/// [`SCALE_GAIN_PER_SHARE`] × [`track_share`] of `err` (each bone with the others held,
/// its rotation kept and its translation refitted for no stretch), and returns the error
/// after (summed again over the vertices where a track was dropped, as the bones'
/// supports overlap). A track costs 12 bytes a frame in the file whatever it gains: on
/// sydney_md2, whose error is mostly its 8-bit vertex noise, every one of 48 bones took a
/// uniform scale for 0.970× the E_RMS and 1.38× the .glb. With the weights, the rotation
/// and the other bones fixed, a bone's error is one parabola per axis j with curvature
/// d_j = Σ_i w_i² (u_j·(p_i − p̄))² (p̄ the w²-weighted centroid, the same in every
/// frame), least at the fitted s_tj, so no stretch costs Σ_t Σ_j d_j (s_tj − 1)² (to the
/// float16 rounding of s_tj), and the translation for it moves by (L_t − R_t)·p̄.
/// Refitting the rotation too could only lower that cost, so a kept track may gain a
/// little less than the rule asks.
pub fn drop_small_scales(seq: &Sequence, influences: &[Influences], world: &mut [Rigid], k: usize, axes: &[DMat3], err: f64) -> f64 {
    let frames = seq.frame_count;
    let share = SCALE_GAIN_PER_SHARE * track_share(seq.vertices, frames, k);
    let support = transforms::supports(influences, k);
    let mut dropped = false;
    for (b, sup) in support.iter().enumerate() {
        let Some((centroid, curvature)) = transforms::SupportMoments::new(seq.rest, sup).axis_spreads(&axes[b]) else {
            continue;
        };
        let scales: Vec<DVec3> = (0..frames)
            .map(|t| DVec3::from_array(world[t * k + b].axis_scales(&axes[b]).to_array().map(crate::math::round_to_f16)))
            .collect();
        if scales.iter().all(|&s| s == DVec3::ONE) {
            continue;
        }
        let cost: f64 = scales.iter().map(|s| ((*s - DVec3::ONE) * (*s - DVec3::ONE)).dot(curvature)).sum();
        if cost >= share * err {
            continue;
        }
        for (t, s) in scales.iter().enumerate() {
            let m = &mut world[t * k + b];
            let unstretch = axes[b] * DMat3::from_diagonal(DVec3::ONE / *s) * axes[b].transpose();
            let rot = m.rot * unstretch;
            *m = Rigid::new(rot, m.trans + (m.rot - rot) * centroid);
        }
        dropped = true;
    }
    if dropped {
        transforms::vertex_errors(seq, influences, world, k).iter().sum()
    } else {
        err
    }
}
