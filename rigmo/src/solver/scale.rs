//! The stretch rounds: after the bind-pose rounds, each bone's per-frame motion may be any
//! affine map the files can hold, fitted with the weights ([`transforms::update_scaled`]).
//!
//! Linear blend skinning with rigid bones cannot follow a bulging muscle, a squashing soft
//! body or a morph that swells a region: the bones around it can only blend rigid
//! motions. glTF 2.0 and UsdSkel both animate a joint's scale, and every client skins with
//! the joints' full matrices, parents' included. A node's scale acts along the node's own
//! axes, so a bone written as a joint (rotation W) under a node of its own (translation,
//! rotation U, scale σ) moves by T·U·diag(σ)·W: with W = Vᵀ, any linear map of positive
//! determinant through its singular value decomposition, stretch axes turning from frame
//! to frame included. Each singular value is the product of two float16 values (UsdSkel's
//! half3 joint scales hold them on two joints, glTF's float32 the product, so USD and glTF
//! play the same rig; [`crate::math::split_to_f16_pair`]); bones whose stretch gains too
//! little keep rigid motions, and the writers give only the others the second node.
//! Against v0.23.0's stretch along three fixed axes per bone, E_RMS fell to 0.44× in
//! geometric mean over the 10 non-exact shared sequences, for 1.35× the .glb (session 38,
//! README).
//!
//! Shapes: frames [T, N], world [T, K] (i = vertex, t = frame, k = bone).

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
/// [`DRIFT_COST`]), affine transform steps and weight
/// steps (in one round of every [`super::rest::ROUNDS_PER_WEIGHT_STEP`], from the first),
/// from the bind pose `rest`, at most `rounds` times, stopping where a round gains less
/// than [`super::rest::rest_tolerance`] (relative) for `cfg.patience` rounds in a row, as
/// the bind-pose rounds do. Each step minimises the error over its own unknowns (a rigid
/// motion is a stretch of 1, so the first round starts from the rigid rig's error; the
/// bind-pose step is the same least squares for any linear bone motion). The bind pose
/// the rigid rounds found suits rigid bones: moved on with the stretches, E_RMS fell a
/// further 0.90× in geometric mean on five shared sequences for 1.35× the time (session
/// 36). With `cfg.scale_extrapolation` above 0 each round first carries the affine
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
    let scaled = vec![true; k];
    let mut momentum = super::Momentum::affine(cfg.scale_extrapolation);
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
        let mut e = transforms::update_scaled(&at, &inf, &mut wor, k, &scaled, None);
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

/// How many times the bind-pose rounds' automatic bound the stretch rounds get. They gain
/// long after the bind-pose rounds stop (every articulated or soft sequence ran to its
/// bound at 1): against 1, with v0.25.0's faster rounds, in one run (session 40) fox_walk
/// 0.000389 → 0.000302, fox_run 0.000764 → 0.000581, cesiumman_walk 0.01039 → 0.00983
/// and a 10,000-vertex soft body (`tools/large_caches.py jelly`) 0.00603 → 0.00490, for
/// 1.39×, 1.59×, 1.25× and 1.33× the time. At 2 (v0.25.0) four still ran to the bound;
/// at 4 (session 45) fox_run stalls at 5034 rounds (0.000581 → 0.000529), morphsphere at
/// 4472 (0.00997 → 0.00894), dembones_bone at 4008 (0.00939 → 0.00938) and jelly at 5858
/// (0.00490 → 0.00386, 0.79×, where the time doubles), so the bound is now a guard for
/// soft bodies that keep gaining, and the stall level ends the rest. Sequences that stall
/// under the old bound write the same bytes.
pub const AUTO_ROUNDS_FACTOR: usize = 4;

/// What the extrapolated stretch rounds' bind-pose steps charge for moving the bind pose off the
/// input's first frame: a move of RMS δ (a fraction of the bounding-box diagonal) costs
/// `DRIFT_COST · δ²` of the error the round starts at (a pull of `DRIFT_COST · err /
/// (N · diag²)` on each vertex, [`super::rest::update`]), so a 1% move must take more than
/// 10% off the error. Linear blend skinning lets a bone's motion move into its vertices'
/// bind positions at little cost to the fit, and extrapolated rounds walk that way. Without
/// a charge (session 37, v0.23.0's stretch along fixed axes, `rigmo convert` at the defaults, seed 0) the bind positions moved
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

/// The share of the rig's numbers one bone's stretch adds: 7 per frame (its node's scale
/// and the joint's rotation under it) of about 7 per vertex (bind position and weights)
/// and 7 per bone and frame (translation and rotation). What a file stores per number
/// differs little between them (float32 mostly), so this is about the share of the file
/// too.
pub fn track_share(vertices: usize, frames: usize, bones: usize) -> f64 {
    frames as f64 / (vertices as f64 + (bones * frames) as f64).max(1.0)
}

/// Makes rigid the motions of bones whose stretch lowers Σ|v − v̂|² by less than
/// [`SCALE_GAIN_PER_SHARE`] × [`track_share`] of `err` (each bone with the others held),
/// and returns the error after (summed again over the vertices where a bone was made
/// rigid, as the bones' supports overlap). A stretched bone costs 28 bytes a frame in the
/// file whatever it gains: on sydney_md2, whose error is mostly its 8-bit vertex noise,
/// every one of 48 bones took a uniform scale for 0.970× the E_RMS and 1.38× the .glb
/// (session 35). A bone's map L is replaced by its nearest rotation R = U·Vᵀ (the polar
/// factor) and its translation moved so that the w²-weighted centroid p̄ of its support
/// lands where it did; with the weights and the other bones fixed and L the bone's best
/// map, that costs Σ_t Σ_i w_i² |(L_t − R_t)(p_i − p̄)|² = Σ_t tr((L_t − R_t) C (L_t − R_t)ᵀ),
/// C the support's centred moment (the first-order term vanishes at the best map).
/// Refitting the rotation could only lower that cost, so a kept stretch may gain a little
/// less than the rule asks.
pub fn drop_small_scales(seq: &Sequence, influences: &[Influences], world: &mut [Rigid], k: usize, err: f64) -> f64 {
    let frames = seq.frame_count;
    let share = SCALE_GAIN_PER_SHARE * track_share(seq.vertices, frames, k);
    let support = transforms::supports(influences, k);
    let mut dropped = false;
    for (b, sup) in support.iter().enumerate() {
        let Some((centroid, moment)) = transforms::SupportMoments::new(seq.rest, sup).centred_moment() else {
            continue;
        };
        let rigid: Vec<DMat3> = (0..frames)
            .map(|t| {
                let (u, _, v) = crate::math::singular_parts(&world[t * k + b].rot);
                u * v.transpose()
            })
            .collect();
        if (0..frames).all(|t| world[t * k + b].stretch() == DVec3::ONE) {
            continue;
        }
        let cost: f64 = (0..frames)
            .map(|t| {
                let d = world[t * k + b].rot - rigid[t];
                let m = d * moment * d.transpose();
                m.x_axis.x + m.y_axis.y + m.z_axis.z
            })
            .sum();
        if cost >= share * err {
            continue;
        }
        for (t, rot) in rigid.into_iter().enumerate() {
            let m = &mut world[t * k + b];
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
