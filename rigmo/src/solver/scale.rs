//! The scale rounds: after the bind-pose rounds, each bone's per-frame motion may also
//! carry a uniform scale about its support, fitted with the weights (weighted Umeyama in
//! the transform step, [`transforms::update_scaled`]).
//!
//! Linear blend skinning with rigid bones cannot follow a bulging muscle, a squashing soft
//! body or a morph that swells a region: the bones around it can only blend rigid
//! motions. glTF 2.0 and UsdSkel both animate a joint's scale, and every client skins with
//! the joint's full matrix, so a scale per bone and frame is 1 more number per key that
//! any engine plays. Each scale is a float16 value (UsdSkel's half3 joint scales hold it
//! exactly, so USD and glTF play the same rig), and most bones keep exactly 1 in every
//! frame, so the writers give only the others a scale track.
//!
//! Shapes: frames [T, N], world [T, K] (i = vertex, t = frame, k = bone).

use super::{transforms, weights, Sequence, SolverConfig};
use crate::math::Rigid;
use crate::skinning::Influences;

/// What [`refine`] did: rounds run and Σ|v − v̂|² at their end.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Refined {
    pub rounds: usize,
    pub err: f64,
}

/// Alternates scaled transform steps and weight steps (a weight step in one round of
/// every [`super::rest::ROUNDS_PER_WEIGHT_STEP`], from the first) on the bind pose `seq.rest`, at
/// most `rounds` times, stopping where a round gains less than
/// [`super::rest::rest_tolerance`] (relative) for `cfg.patience` rounds in a row, as the
/// bind-pose rounds do. Each step minimises the error over its own unknowns (a rigid
/// motion is a similarity of scale 1, so the first round starts from the rigid rig's
/// error), so the error never rises. `influences` and `world` end at the best rig; `err`
/// is the error they start at. An exact fit is left as it is.
#[allow(clippy::too_many_arguments)]
pub fn refine(
    seq: &Sequence,
    cfg: &SolverConfig,
    influences: &mut Vec<Influences>,
    world: &mut Vec<Rigid>,
    k: usize,
    err: f64,
    rounds: usize,
    diag: f64,
    progress: &mut dyn FnMut(super::Progress),
) -> Refined {
    let mut best = Refined { rounds: 0, err };
    let (mut inf, mut wor) = (influences.clone(), world.clone());
    let tolerance = super::rest::rest_tolerance(cfg, seq.vertices, seq.frame_count);
    let e_rms = |err: f64| crate::metrics::e_rms_from_sum(err, seq.vertices, seq.frame_count, diag);
    let mut stalls = 0;
    while best.rounds < rounds && e_rms(best.err) > super::EXACT_E_RMS {
        if best.rounds.is_multiple_of(super::rest::ROUNDS_PER_WEIGHT_STEP) {
            weights::update(seq, &wor, k, cfg, &mut inf);
        }
        let e = transforms::update_scaled(seq, &inf, &mut wor, k);
        best.rounds += 1;
        let gained = best.err - e;
        if e < best.err {
            best.err = e;
            influences.clone_from(&inf);
            world.clone_from(&wor);
        }
        progress(super::Progress::Scale {
            round: best.rounds,
            of: rounds,
            e_rms: e_rms(best.err),
        });
        if gained < tolerance * best.err {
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
