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
/// solves `(Σ_t A_tᵀA_t) p = Σ_t A_tᵀ(v_t − b_t)`, for any linear parts R_tj (the stretch
/// rounds' stretched motions too, [`super::scale::refine`]). The sums over frames of the pair
/// products come from [`PairMoments`] (over T frames, once per pair of bones that share a
/// vertex), so only `Σ_t R_tjᵀ v_t` is per vertex.
/// A tiny proximal term keeps the step a descent where the matrix is near singular.
///
/// `pull` (0 for none) adds `pull · |p − v_0|²` to each vertex's error, v_0 its position in
/// the input's first frame: it holds the bind pose near the first frame where the fit
/// hardly sees the difference ([`super::scale::DRIFT_COST`]).
pub fn update(seq: &Sequence, influences: &[Influences], world: &[Rigid], k: usize, pull: f64) -> Vec<DVec3> {
    let (n, frames) = (seq.vertices, seq.frame_count);
    let moments = PairMoments::among_influences(world, k, frames, influences);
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
                    let m = m + DMat3::IDENTITY * (lambda + pull);
                    let det = m.determinant();
                    if !(det.is_finite() && det > 0.0) {
                        return old;
                    }
                    let p = m.inverse() * (rhs + old * lambda + seq.pos(0, i) * pull);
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

/// Rounds per weight step: the other rounds move the bind positions and refit the tracks
/// only. The weight step is most of a round's cost (its block products and per-vertex
/// QPs), and with the bind positions moving a little each round, the weights they call for
/// move less. Against a weight step every round with the same bound, `rigmo convert` at the
/// defaults, seed 0, the same run: E_RMS 1.002× in geometric mean over five meshes of
/// 8,640-21,720 vertices from `tools/large_caches.py` for 0.91× the time, and 1.003× over
/// the 10 non-exact shared sequences for 0.95×; with the bound doubled as well (what `auto`
/// gives, [`super::SolverConfig::rest_limit`]), 0.990× for 1.02× and 0.990× for 1.05×
/// (session-28 note on issue 6).
pub const ROUNDS_PER_WEIGHT_STEP: usize = 2;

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

/// The bind-pose rounds' stall level: `cfg.tolerance` at an iteration bound of at least
/// [`super::AUTO_ITERATIONS_MAX`] (1e-4 when automatic), not at the alternation's own
/// bound. The alternation's level scales with its bound so that each bone layout gets
/// time to settle before a bone is swapped; a round swaps nothing and never raises the
/// error, so a slow gain is still worth its round, and `rounds` bounds them anyway. On a
/// large mesh, whose bound is 100-450, the alternation's level stopped the rounds at
/// 24-256 of them while they still gained. Against it (v0.15.0), `rigmo convert` at the
/// defaults, seed 0, same run: E_RMS 0.982× in geometric mean over seven meshes of
/// 8,640-41,154 vertices from `tools/large_caches.py`, every one lower (0.975-0.992×),
/// for 1.14× the time, the farthest bind position moving up to 1.16% of the diagonal
/// instead of 0.76%. A sequence whose bound is 1000 is unchanged (session-27 note on
/// issue 6).
pub fn rest_tolerance(cfg: &SolverConfig, vertices: usize, frames: usize) -> f64 {
    cfg.tolerance
        .at(cfg.iterations.limit(vertices, frames).max(super::AUTO_ITERATIONS_MAX))
}

/// Alternates bind-pose, weight and transform steps from a solved rig (the weight step in
/// one round of every [`ROUNDS_PER_WEIGHT_STEP`], from the first), at most `rounds` times,
/// stopping where a round gains less than [`rest_tolerance`] (relative) for
/// `cfg.patience` rounds in a row. Every step minimises the error over its own unknowns,
/// so the error never rises (the float32 rounding of the positions aside, which the best
/// rig kept guards against). `influences` and `world` are updated to the best rig, whose
/// error `err` was when it started. An exact fit (E_RMS under the solver's exactness level
/// against `diag`) is left as it is.
///
/// With `cfg.rest_extrapolation` above 0, each round first carries the tracks along their
/// last round's step, as the alternation's [`super::Momentum`] does; a round that ends
/// worse than it started is undone (bind pose, weights and tracks) and is no stall. The
/// bind pose this reaches fits better but lies further from the first frame: linear blend
/// skinning lets a bone's motion move into its vertices' bind positions at little cost,
/// and the carried steps walk that way (measured in the README's `--rest-extrapolation`).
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
    let mut best = Refined {
        rest: seq.rest.to_vec(),
        err,
        rounds: 0,
    };
    let mut rest = best.rest.clone();
    let (mut inf, mut wor) = (influences.clone(), world.clone());
    let mut momentum = super::Momentum::new(cfg.rest_extrapolation);
    // Σ|v − v̂|² of (rest, inf, wor): what an undone round goes back to.
    let mut err_now = err;
    let mut stalls = Stalls::new(cfg, seq);
    while best.rounds < rounds && crate::metrics::e_rms_from_sum(best.err, seq.vertices, seq.frame_count, diag) > super::EXACT_E_RMS {
        let now = Sequence { rest: &rest, ..*seq };
        let start = momentum.begin_round(&now, &inf, &mut wor, k);
        let moved = update(&now, &inf, &wor, k, 0.0);
        let moved_seq = Sequence { rest: &moved, ..*seq };
        if best.rounds.is_multiple_of(ROUNDS_PER_WEIGHT_STEP) {
            weights::update(&moved_seq, &wor, k, cfg, &mut inf);
        }
        let mut e = transforms::update(&moved_seq, &inf, &mut wor, k);
        let undone = momentum.end_round(start, e, err_now, &mut wor, &mut inf);
        if undone {
            e = err_now;
        } else {
            rest = moved;
        }
        err_now = e;
        best.rounds += 1;
        let gained = best.err - e;
        if e < best.err {
            best.rest.clone_from(&rest);
            best.err = e;
            influences.clone_from(&inf);
            world.clone_from(&wor);
        }
        progress(super::Progress::BindPose {
            round: best.rounds,
            of: rounds,
            e_rms: crate::metrics::e_rms_from_sum(best.err, seq.vertices, seq.frame_count, diag),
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

/// The stop rule of the rounds after the alternation (bind pose, scale): `cfg.patience`
/// rounds in a row that each take less than [`rest_tolerance`] of the best error off it.
pub(super) struct Stalls {
    tolerance: f64,
    patience: usize,
    in_a_row: usize,
}

impl Stalls {
    pub(super) fn new(cfg: &SolverConfig, seq: &Sequence) -> Self {
        Stalls {
            tolerance: rest_tolerance(cfg, seq.vertices, seq.frame_count),
            patience: cfg.patience.max(1),
            in_a_row: 0,
        }
    }

    /// After a round that took `gained` off the error, now at best `best`: whether the
    /// rounds stop here.
    pub(super) fn stop_after(&mut self, gained: f64, best: f64) -> bool {
        if gained < self.tolerance * best {
            self.in_a_row += 1;
        } else {
            self.in_a_row = 0;
        }
        self.in_a_row >= self.patience
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::e_rms_from_sum;
    use crate::skinning::skin_points_lbs;
    use crate::solver::synthetic::{bending_cylinder, random_motions};

    #[test]
    fn the_rounds_stall_at_the_level_of_a_long_bound() {
        use crate::solver::{Iterations, Tolerance};
        let auto = SolverConfig::default();
        // A large sequence: the alternation's bound is 100 and its level 1e-3, the rounds'
        // level that of 1000 iterations.
        assert_eq!(auto.iterations.limit(40_000, 120), 100);
        assert!((auto.tolerance.at(100) - 1e-3).abs() < 1e-15);
        assert!((rest_tolerance(&auto, 40_000, 120) - 1e-4).abs() < 1e-15);
        // A small one already has the bound of 1000, so nothing changes for it.
        assert_eq!(rest_tolerance(&auto, 300, 100), auto.tolerance.at(1000));
        // A bound above 1000 keeps its own, lower level; a fixed level is used as it is.
        let long = SolverConfig {
            iterations: Iterations::Fixed(4000),
            ..SolverConfig::default()
        };
        assert!((rest_tolerance(&long, 40_000, 120) - 2.5e-5).abs() < 1e-15);
        let fixed = SolverConfig {
            tolerance: Tolerance::Fixed(0.003),
            ..SolverConfig::default()
        };
        assert_eq!(rest_tolerance(&fixed, 40_000, 120), 0.003);
    }

    /// Two bones per vertex with weights that vary along the cylinder, so that every
    /// vertex's normal matrix mixes two rotations.
    fn blended_influences(rest: &[DVec3], k: usize) -> Vec<Influences> {
        rest.iter()
            .enumerate()
            .map(|(i, p)| {
                let mut inf = Influences::default();
                let w = 0.2 + 0.6 * (p.x / 3.0).clamp(0.0, 1.0);
                inf.bones[0] = (i % k) as u32;
                inf.weights[0] = w;
                inf.bones[1] = ((i + 1) % k) as u32;
                inf.weights[1] = 1.0 - w;
                inf
            })
            .collect()
    }

    /// A cylinder of `segments` bones' length, exactly skinned (as float32) by
    /// [`blended_influences`] over `k` random motions for `frames` frames: its rest pose,
    /// influences, motions [T, K] and cache [T, N].
    #[allow(clippy::type_complexity)]
    fn skinned_cylinder(segments: usize, k: usize, frames: usize, seed: u64) -> (Vec<DVec3>, Vec<Influences>, Vec<Rigid>, Vec<[f32; 3]>) {
        let (truth, _) = bending_cylinder(segments, 1);
        let world = random_motions(frames, k, seed);
        let influences = blended_influences(&truth, k);
        let cache = (0..frames)
            .flat_map(|t| skin_points_lbs(&truth, &influences, &world[t * k..(t + 1) * k]))
            .map(|p| [p.x as f32, p.y as f32, p.z as f32])
            .collect();
        (truth, influences, world, cache)
    }

    #[test]
    fn the_bind_pose_step_recovers_the_positions_the_motions_were_made_from() {
        let k = 4;
        let (truth, influences, world, cache) = skinned_cylinder(3, k, 12, 5);
        // The rest pose the step starts from is off by up to 0.05 on every axis.
        let mut rng = crate::network::data::Rng::new(9);
        let start: Vec<DVec3> = truth.iter().map(|p| *p + 0.05 * rng.unit_vector()).collect();
        let seq = Sequence::new(&start, &cache).unwrap();
        let moved = update(&seq, &influences, &world, k, 0.0);
        let worst = moved.iter().zip(&truth).map(|(a, b)| (*a - *b).length()).fold(0.0, f64::max);
        // The cache is float32, so the positions come back to its precision.
        assert!(worst < 1e-5, "farthest from the truth: {worst}");
        assert!(moved
            .iter()
            .all(|p| p.x as f32 as f64 == p.x && p.y as f32 as f64 == p.y && p.z as f32 as f64 == p.z));
    }

    #[test]
    fn the_pull_holds_the_bind_pose_towards_the_first_frame() {
        let k = 4;
        let (truth, influences, world, cache) = skinned_cylinder(3, k, 12, 5);
        let seq = Sequence::new(&truth, &cache).unwrap();
        // The random motions move frame 0 too, so the positions the motions were made from
        // are not the first frame.
        let off_first = |pull: f64| -> f64 {
            let moved = update(&seq, &influences, &world, k, pull);
            moved
                .iter()
                .enumerate()
                .map(|(i, p)| (*p - seq.pos(0, i)).length_squared())
                .sum::<f64>()
                .sqrt()
        };
        let free = off_first(0.0);
        assert!(free > 0.1, "the truth lies {free} off the first frame");
        // Each vertex's normal matrix is about T times the identity, so a pull of T goes
        // about half way; a far larger one lands on the first frame.
        let pulls = [1.0, 12.0, 100.0, 1e9];
        let off: Vec<f64> = pulls.iter().map(|&p| off_first(p)).collect();
        assert!(free > off[0] && off[0] > off[1] && off[1] > off[2], "{free} {off:?}");
        assert!(off[1] < 0.75 * free && off[1] > 0.25 * free, "a pull of T: {} of {free}", off[1]);
        assert!(off[3] < 1e-5, "a huge pull leaves {}", off[3]);
    }

    /// A bending cylinder whose first frame (the rest pose a solve starts from) carries
    /// noise of 0.01 per vertex: its clean first frame, its noisy first frame and the cache
    /// [T, N] that starts with it.
    #[allow(clippy::type_complexity)]
    fn noisy_cylinder() -> (Vec<DVec3>, Vec<DVec3>, Vec<[f32; 3]>) {
        let (_, frames) = bending_cylinder(3, 20);
        let n = frames.len() / 20;
        let to_points =
            |c: &[[f32; 3]]| -> Vec<DVec3> { c[..n].iter().map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)).collect() };
        let clean = to_points(&frames);
        let mut rng = crate::network::data::Rng::new(2);
        let noise: Vec<DVec3> = (0..n).map(|_| 0.01 * rng.unit_vector()).collect();
        let mut cache = frames.clone();
        for (p, d) in cache[..n].iter_mut().zip(&noise) {
            *p = [(p[0] as f64 + d.x) as f32, (p[1] as f64 + d.y) as f32, (p[2] as f64 + d.z) as f32];
        }
        (clean, to_points(&cache), cache)
    }

    /// The rig `cfg`'s solve of `seq` finds with the first frame as the bind pose: its
    /// influences, tracks [T, K], K, Σ|v − v̂|² and best E_RMS.
    fn solved_with_the_first_frame(seq: &Sequence, cfg: &SolverConfig) -> (Vec<Influences>, Vec<Rigid>, usize, f64, f64) {
        let (rig, report) = super::super::solve(seq, cfg, &mut |_| {}).unwrap();
        let before = report.e_rms_history.iter().cloned().fold(f64::INFINITY, f64::min);
        let k = rig.bone_count();
        let world: Vec<Rigid> = (0..seq.frame_count).flat_map(|t| rig.bone_transforms(t)).collect();
        let err = transforms::total_error(seq, &rig.influences, &world, k);
        (rig.influences, world, k, err, before)
    }

    /// A solve that ends at the alternation's rigid rig, where the bind-pose rounds start
    /// in the pipeline: no bind-pose rounds of its own and no stretch rounds, whose affine
    /// motions the rigid transform step of these rounds would only replace.
    fn cylinder_config() -> SolverConfig {
        SolverConfig {
            bones: 3,
            iterations: super::super::Iterations::Fixed(30),
            rest_iterations: super::super::Iterations::Fixed(0),
            scale_iterations: super::super::Iterations::Fixed(0),
            ..Default::default()
        }
    }

    /// Σ|v − v̂|² of `rest` deformed by the rig, computed afresh.
    fn reconstruction_error(seq: &Sequence, rest: &[DVec3], influences: &[Influences], world: &[Rigid], k: usize) -> f64 {
        (0..seq.frame_count)
            .map(|t| {
                let skinned = skin_points_lbs(rest, influences, &world[t * k..(t + 1) * k]);
                (0..seq.vertices)
                    .map(|i| (skinned[i] - seq.pos(t, i)).length_squared())
                    .sum::<f64>()
            })
            .sum()
    }

    #[test]
    fn refining_the_bind_pose_removes_noise_in_the_first_frame() {
        // With the first frame as the bind pose, every frame inherits its noise; solved
        // for, the bind pose loses it.
        let (clean, first, cache) = noisy_cylinder();
        let n = first.len();
        let seq = Sequence::new(&first, &cache).unwrap();
        let cfg = cylinder_config();
        let (mut influences, mut world, k, err, before) = solved_with_the_first_frame(&seq, &cfg);
        let diag = seq.diagonal();
        let refined = refine(&seq, &cfg, &mut influences, &mut world, k, err, 50, diag, &mut |_| {});
        let after = e_rms_from_sum(refined.err, n, seq.frame_count, diag);
        assert!(refined.rounds > 0);
        assert!(after < 0.5 * before, "E_RMS {before} with the first frame, {after} refined");
        // The bookkeeping is the rig's: the refined bind pose deformed by the kept rig.
        let recon = reconstruction_error(&seq, &refined.rest, &influences, &world, k);
        assert!(
            (recon - refined.err).abs() <= 1e-9 * (1.0 + recon),
            "{recon} against {}",
            refined.err
        );
        // The noise is what moved: the bind pose ends nearer the clean first frame.
        let off = |rest: &[DVec3]| rest.iter().zip(&clean).map(|(a, b)| (*a - *b).length_squared()).sum::<f64>();
        println!(
            "E_RMS {before} -> {after}; off the clean first frame {} -> {}",
            off(&first),
            off(&refined.rest)
        );
        assert!(
            off(&refined.rest) < 0.5 * off(&first),
            "{} against {}",
            off(&refined.rest),
            off(&first)
        );
    }

    #[test]
    fn the_second_round_moves_the_bind_pose_and_tracks_but_not_the_weights() {
        assert_eq!(ROUNDS_PER_WEIGHT_STEP, 2);
        let (_, first, cache) = noisy_cylinder();
        let seq = Sequence::new(&first, &cache).unwrap();
        let cfg = cylinder_config();
        let (influences, world, k, err, _) = solved_with_the_first_frame(&seq, &cfg);
        let diag = seq.diagonal();
        let run = |rounds: usize| {
            let (mut inf, mut wor) = (influences.clone(), world.clone());
            let refined = refine(&seq, &cfg, &mut inf, &mut wor, k, err, rounds, diag, &mut |_| {});
            (refined, inf, wor)
        };
        let (one, inf_one, world_one) = run(1);
        let (two, inf_two, world_two) = run(2);
        assert_eq!((one.rounds, two.rounds), (1, 2));
        assert!(one.err < err && two.err < one.err, "{err} -> {} -> {}", one.err, two.err);
        assert_ne!(inf_one, influences, "the first round solves the weights");
        assert_eq!(inf_two, inf_one, "the second round keeps them");
        assert_ne!(two.rest, one.rest);
        assert_ne!(world_two, world_one);
        // The kept rig is still the one its error was computed for.
        let recon = reconstruction_error(&seq, &two.rest, &inf_two, &world_two, k);
        assert!((recon - two.err).abs() <= 1e-9 * (1.0 + recon), "{recon} against {}", two.err);
    }

    #[test]
    fn extrapolated_rounds_fit_closer_and_keep_the_books() {
        let (_, first, cache) = noisy_cylinder();
        let seq = Sequence::new(&first, &cache).unwrap();
        let plain = cylinder_config();
        let carried = SolverConfig {
            rest_extrapolation: 1.0,
            ..plain.clone()
        };
        let (influences, world, k, err, _) = solved_with_the_first_frame(&seq, &plain);
        let diag = seq.diagonal();
        let run = |cfg: &SolverConfig| {
            let (mut inf, mut wor) = (influences.clone(), world.clone());
            let mut heard = 0;
            let refined = refine(&seq, cfg, &mut inf, &mut wor, k, err, 50, diag, &mut |p| {
                if let super::super::Progress::BindPose { .. } = p {
                    heard += 1;
                }
            });
            assert_eq!(heard, refined.rounds, "every round, undone or not, is reported");
            let recon = reconstruction_error(&seq, &refined.rest, &inf, &wor, k);
            assert!(
                (recon - refined.err).abs() <= 1e-9 * (1.0 + recon),
                "{recon} against {}",
                refined.err
            );
            refined
        };
        let (a, b) = (run(&plain), run(&carried));
        assert!(b.rounds > 0);
        assert!(b.err < a.err, "extrapolated {} against plain {}", b.err, a.err);
        // The same rig before the rounds, so the alternation is no part of the difference.
        let (_, _, _, err_again, _) = solved_with_the_first_frame(&seq, &carried);
        assert_eq!(err_again, err);
    }

    #[test]
    fn an_exact_fit_is_left_as_it_is() {
        let k = 3;
        let (truth, influences, world, cache) = skinned_cylinder(2, k, 6, 1);
        let seq = Sequence::new(&truth, &cache).unwrap();
        let (mut inf, mut wor) = (influences.clone(), world.clone());
        let err = transforms::total_error(&seq, &inf, &wor, k);
        let refined = refine(
            &seq,
            &SolverConfig::default(),
            &mut inf,
            &mut wor,
            k,
            err,
            10,
            seq.diagonal(),
            &mut |_| {},
        );
        assert_eq!(refined.rounds, 0);
        assert_eq!(refined.rest, truth);
        assert_eq!((inf, wor), (influences, world));
    }

    #[test]
    fn a_solve_of_no_iterations_keeps_the_first_frame_as_the_bind_pose() {
        let (rest, frames) = bending_cylinder(3, 10);
        let seq = Sequence::new(&rest, &frames).unwrap();
        let solve = |iterations: usize, rest_iterations: super::super::Iterations| {
            let cfg = SolverConfig {
                bones: 2,
                iterations: super::super::Iterations::Fixed(iterations),
                rest_iterations,
                ..Default::default()
            };
            let mut rounds_heard = 0;
            let mut bound_heard = None;
            let mut listen = |p: super::super::Progress| {
                if let super::super::Progress::BindPose { round, of, .. } = p {
                    rounds_heard += 1;
                    assert_eq!(round, rounds_heard);
                    bound_heard = Some(of);
                }
            };
            let (rig, report) = super::super::solve(&seq, &cfg, &mut listen).unwrap();
            // Every round is reported to the progress callback, with the bound they had.
            assert_eq!(rounds_heard, report.rest_iterations);
            assert!(
                bound_heard.is_none() || bound_heard == Some(report.rest_limit),
                "{bound_heard:?} {report:?}"
            );
            (rig, report)
        };
        use super::super::Iterations::{Auto, Fixed};
        let (rig, report) = solve(0, Fixed(20));
        assert_eq!(
            (rig.rest, report.rest_iterations, report.rest_limit, report.rest_moved),
            (None, 0, 0, 0.0)
        );
        let (rig, report) = solve(5, Fixed(0));
        assert_eq!((rig.rest, report.rest_iterations, report.rest_limit), (None, 0, 0));
        // Automatic rounds have twice the alternation's bound (half of them solve no weights).
        let (_, report) = solve(7, Auto);
        assert_eq!(report.rest_limit, 14);
        assert!(report.rest_iterations > 0 && report.rest_iterations <= 14, "{report:?}");
        let (rig, report) = solve(5, Fixed(20));
        assert_eq!(report.rest_limit, 20);
        assert!(report.rest_iterations > 0 && report.rest_moved > 0.0, "{report:?}");
        assert!(rig.rest.is_some());
        assert!(report.rest_e_rms < *report.e_rms_history.last().unwrap());
    }
}
