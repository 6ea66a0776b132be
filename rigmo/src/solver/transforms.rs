//! The transform step: each bone's per-frame rigid motion by weighted Procrustes against
//! what the other bones leave unexplained (block coordinate descent, bone by bone). Frames
//! are independent, so they run in parallel; within a frame the order is fixed, so the
//! result does not depend on the thread count.

use super::Sequence;
use crate::math::{AffineSource, ProcrustesSums, Rigid};
use crate::skinning::Influences;
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// Motions for hard (one-hot) labels over all frames: [T, K].
pub fn fit_hard(seq: &Sequence, labels: &[u32], k: usize) -> Vec<Rigid> {
    let mut world = vec![Rigid::IDENTITY; seq.frame_count * k];
    world.par_chunks_mut(k).enumerate().for_each(|(t, frame)| {
        let mut sums = vec![ProcrustesSums::default(); k];
        for (i, &l) in labels.iter().enumerate() {
            sums[l as usize].add(1.0, seq.rest[i], seq.pos(t, i));
        }
        for (m, s) in frame.iter_mut().zip(&sums) {
            *m = s.solve(&glam::DMat3::IDENTITY).unwrap_or_default();
        }
    });
    world
}

/// Bone supports: for each bone, the (vertex, weight) pairs that use it.
pub fn supports(influences: &[Influences], k: usize) -> Vec<Vec<(u32, f64)>> {
    let mut out = vec![Vec::new(); k];
    for (i, inf) in influences.iter().enumerate() {
        for (b, w) in inf.iter() {
            out[b as usize].push((i as u32, w));
        }
    }
    out
}

/// A bone's frame-independent sums over its support for one transform step (the weights
/// do not change within it): Σ w², Σ w² p, Σ w² p pᵀ and Σ w² |p|².
pub(super) struct SupportMoments {
    w2: f64,
    p: DVec3,
    ppt: DMat3,
    pp: f64,
}

impl SupportMoments {
    pub(super) fn new(rest: &[DVec3], support: &[(u32, f64)]) -> Self {
        let mut m = SupportMoments {
            w2: 0.0,
            p: DVec3::ZERO,
            ppt: DMat3::ZERO,
            pp: 0.0,
        };
        for &(i, w) in support {
            let p = rest[i as usize];
            let w2 = w * w;
            m.w2 += w2;
            m.p += w2 * p;
            m.ppt += DMat3::from_cols(w2 * p.x * p, w2 * p.y * p, w2 * p.z * p);
            m.pp += w2 * p.length_squared();
        }
        m
    }

    /// The w²-weighted centroid p̄ of the support and its spread Σ w² |p − p̄|², or `None`
    /// for a support without weight.
    pub(super) fn centroid_and_spread(&self) -> Option<(DVec3, f64)> {
        if !(self.w2 > 0.0) {
            return None;
        }
        let centroid = self.p / self.w2;
        Some((centroid, (self.pp - self.w2 * centroid.length_squared()).max(0.0)))
    }

    /// The centroid p̄ (as [`SupportMoments::centroid_and_spread`]) and the centred moment
    /// Σ w² (p − p̄)(p − p̄)ᵀ.
    pub(super) fn centred_moment(&self) -> Option<(DVec3, DMat3)> {
        let (centroid, cov, _) = self.centred()?;
        Some((centroid, cov))
    }

    /// The centroid p̄, the centred moment Σ w² (p − p̄)(p − p̄)ᵀ and the spread (its
    /// trace, as [`SupportMoments::centroid_and_spread`]), or `None` for a support without
    /// weight.
    fn centred(&self) -> Option<(DVec3, DMat3, f64)> {
        let (centroid, spread) = self.centroid_and_spread()?;
        let cov = self.ppt - DMat3::from_cols(centroid * centroid.x, centroid * centroid.y, centroid * centroid.z) * self.w2;
        Some((centroid, cov, spread))
    }

    /// The Procrustes sums of the residual step over the support: vertex i wants
    /// `w_i (R p_i + t) = q_i` with q_i = r_i + w_i·old(p_i), i.e. a pair of weight w_i² and
    /// target q_i / w_i. The `old` part comes from the moments, so only Σ w r and Σ w p rᵀ
    /// (`wr`, `wprt`, r = what the rig leaves unexplained) are summed per frame.
    fn sums(&self, old: &Rigid, wr: DVec3, wprt: &[[f64; 3]; 3]) -> ProcrustesSums {
        // Σ w² p (R p + t)ᵀ = (Σ w² p pᵀ) Rᵀ + (Σ w² p) tᵀ; column c of the product is row c of R.
        let prt = self.ppt * old.rot.transpose();
        let mut sum_pyt = *wprt;
        for (a, row) in sum_pyt.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v += prt.col(c)[a] + self.p[a] * old.trans[c];
            }
        }
        ProcrustesSums {
            weight: self.w2,
            sum_p: self.p,
            sum_y: wr + old.rot * self.p + self.w2 * old.trans,
            sum_pyt,
            sum_pp: self.pp,
        }
    }
}

/// [4, 3]: row a < 3 holds Σ w p_a (·)ᵀ, row 3 holds Σ w (·)ᵀ.
type Moment43 = [[f64; 3]; 4];

/// For every pair of bones that share a vertex (each bone with itself included), the
/// frame-independent sums `C_kj = Σ_i w_ik w_ij [p_i; 1][p_i; 1]ᵀ` ([4, 4]), stored by
/// row k. With them, what bone k's Procrustes needs of the
/// reconstruction, `Σ_i w_ik [p_i; 1] v̂_iᵀ`, is `Σ_j C_kj [R_j t_j]ᵀ`, and moving bone j
/// changes it by `C_kj [ΔR_j Δt_j]ᵀ`: the sweep over bones costs a few 4×4 products per
/// neighbouring pair instead of two passes over each bone's vertices.
/// One bone's row of [`OverlapMoments`]: the bones it overlaps and one moment per bone.
type OverlapRow = (Vec<u32>, Vec<[[f64; 4]; 4]>);

struct OverlapMoments {
    /// [K + 1]: row k is `start[k]..start[k + 1]`.
    start: Vec<usize>,
    bone: Vec<u32>,
    c: Vec<[[f64; 4]; 4]>,
}

impl OverlapMoments {
    /// Row k from bone k's support (vertices in index order, so each sum runs in a fixed
    /// order), the bones of a row in the order the support first meets them.
    fn new(rest: &[DVec3], influences: &[Influences], support: &[Vec<(u32, f64)>]) -> Self {
        let rows: Vec<OverlapRow> = support
            .par_iter()
            .map(|sup| {
                let mut bones: Vec<u32> = Vec::new();
                let mut sums: Vec<[[f64; 4]; 4]> = Vec::new();
                for &(i, w_k) in sup {
                    let p = rest[i as usize];
                    let q = [p.x, p.y, p.z, 1.0];
                    for (j, w_j) in influences[i as usize].iter() {
                        let slot = match bones.iter().position(|&b| b == j) {
                            Some(slot) => slot,
                            None => {
                                bones.push(j);
                                sums.push([[0.0; 4]; 4]);
                                bones.len() - 1
                            }
                        };
                        let w = w_k * w_j;
                        for (x, qx) in sums[slot].iter_mut().zip(q) {
                            for (y, qy) in x.iter_mut().zip(q) {
                                *y += w * qx * qy;
                            }
                        }
                    }
                }
                (bones, sums)
            })
            .collect();
        let mut out = OverlapMoments {
            start: Vec::with_capacity(support.len() + 1),
            bone: Vec::new(),
            c: Vec::new(),
        };
        out.start.push(0);
        for (bones, sums) in rows {
            out.bone.extend(bones);
            out.c.extend(sums);
            out.start.push(out.bone.len());
        }
        out
    }

    /// `Σ_{a,c} [R t]ᵀ[a][c] · x[a][c]`.
    #[inline]
    fn inner(m: &Rigid, x: &Moment43) -> f64 {
        let mut sum = 0.0;
        for c in 0..3 {
            sum += m.rot.col(0)[c] * x[0][c] + m.rot.col(1)[c] * x[1][c] + m.rot.col(2)[c] * x[2][c] + m.trans[c] * x[3][c];
        }
        sum
    }

    /// Adds `C · [R t]ᵀ` to `acc`.
    #[inline]
    fn add_product(acc: &mut Moment43, c: &[[f64; 4]; 4], m: &Rigid) {
        for (row, c_row) in acc.iter_mut().zip(c) {
            for (col, v) in row.iter_mut().enumerate() {
                // [R t]ᵀ[q][col] = R[col][q] for q < 3, t[col] for q = 3.
                *v += c_row[0] * m.rot.col(0)[col] + c_row[1] * m.rot.col(1)[col] + c_row[2] * m.rot.col(2)[col] + c_row[3] * m.trans[col];
            }
        }
    }
}

/// Sweeps over the bones per transform step. A frame's data sums are gathered once, so a
/// further sweep costs only the Procrustes solves and the 4×4 moment updates, and brings
/// the transforms closer to their optimum for the weights. Measured with
/// `tools/solver_ab.py` against one sweep on 10 non-exact shared sequences and a
/// 10,000-vertex soft-body cache at seeds 0-2 (session-9 note on issue 6): 3 sweeps lowered
/// E_RMS by 1.5%, 1.5% and 8% in geometric mean for 1.1-1.2× the time; 2 sweeps at seeds 1
/// and 2 by −0.4% and 5%.
pub const SWEEPS_PER_STEP: usize = 3;

/// [`SWEEPS_PER_STEP`] sweeps over bones in every frame; returns Σ_{t,i} |v − v̂|² after
/// the update.
///
/// Per frame, one pass over the vertices gathers each bone's data sums
/// `D_k = Σ_i w_ik [p_i; 1] v_iᵀ`; the reconstruction's part comes from [`OverlapMoments`]
/// and is kept up to date as the bones move in turn (block coordinate descent, the same
/// order in every frame); the frame's error comes from the same sums.
pub fn update(seq: &Sequence, influences: &[Influences], world: &mut [Rigid], k: usize) -> f64 {
    step(seq, influences, world, k, None)
}

/// The smallest and largest stretch (singular value of a bone's linear map)
/// [`update_scaled`] gives a bone. A bone's stretch stands in for what its rigid motion and
/// blends cannot follow (a bulge, a squash); fitted freely as a uniform scale from
/// v0.20.0's rigs of fox_run, morphsphere and a soft body, the scales stayed within
/// 0.89..1.15 (session 35), so this only keeps a bone whose support nearly vanishes along
/// an axis from collapsing or exploding.
pub const SCALE_RANGE: (f64, f64) = (0.5, 2.0);

/// Pairs of stretch and rotation steps per bone update in [`update_scaled`]
/// ([`crate::math::ProcrustesSums::solve_affine`]). Each update starts from the bone's last
/// motion, so the alternation goes on across sweeps and rounds; v0.23.0's fit along fixed
/// axes gave the same E_RMS and time to within 1% with 1 or 2 (session 36).
pub const STRETCH_ALTERNATIONS: usize = 2;

/// As [`update`], but a bone marked in `scaled` [K] moves by the best affine motion L p + t
/// with L's singular values within [`SCALE_RANGE`], each passed through `round`
/// ([`crate::math::round_to_f16_pair`] for what the files hold; the stretch rounds leave
/// them unrounded, `None`, until their end, [`round_stretches`]) and det L > 0
/// ([`crate::math::ProcrustesSums::solve_affine`]); the others stay rigid. Each update is
/// kept only where it fits better than the bone's last motion, so it never raises the
/// error.
pub fn update_scaled(
    seq: &Sequence,
    influences: &[Influences],
    world: &mut [Rigid],
    k: usize,
    scaled: &[bool],
    round: Option<fn(f64) -> f64>,
) -> f64 {
    step(seq, influences, world, k, Some((scaled, round)))
}

/// Rounds every stretch of `world` [T, K] to the nearest one the files hold
/// ([`crate::math::round_to_f16_pair`]; U and V kept, each bone's motion moved so that its
/// weighted rest centroid lands where it did) and returns Σ|v − v̂|² after. The stretch
/// rounds fit unrounded stretches, which they can improve by any amount; the rounding
/// moves each by at most 5e-7 of itself.
pub fn round_stretches(seq: &Sequence, influences: &[Influences], world: &mut [Rigid], k: usize) -> f64 {
    let (_, centroids) = super::weighted_centroids(seq.rest, influences, k);
    for (j, m) in world.iter_mut().enumerate() {
        if m.is_rotation() {
            continue;
        }
        let (u, sigma, v) = crate::math::singular_parts(&m.rot);
        let lin = u * DMat3::from_diagonal(DVec3::from_array(sigma.to_array().map(crate::math::round_to_f16_pair))) * v.transpose();
        *m = Rigid::new(lin, m.trans + (m.rot - lin) * centroids[j % k]);
    }
    total_error(seq, influences, world, k)
}

/// The bones an affine step marks [K] and how it rounds their stretches.
type AffineBones<'a> = (&'a [bool], Option<fn(f64) -> f64>);

fn step(seq: &Sequence, influences: &[Influences], world: &mut [Rigid], k: usize, scaled: Option<AffineBones>) -> f64 {
    let support = supports(influences, k);
    let moments: Vec<SupportMoments> = support.iter().map(|sup| SupportMoments::new(seq.rest, sup)).collect();
    let pairs = OverlapMoments::new(seq.rest, influences, &support);
    // [K] what the affine fit needs of each marked bone's support, which no frame changes.
    let sources: Vec<Option<AffineSource>> = match scaled {
        Some((marked, _)) => moments
            .iter()
            .zip(marked)
            .map(|(m, &on)| on.then(|| AffineSource::new(m.w2, m.p, &m.ppt)).flatten())
            .collect(),
        None => Vec::new(),
    };
    let errors: Vec<f64> = world
        .par_chunks_mut(k)
        .enumerate()
        .map_init(
            || (vec![[[0.0; 3]; 4]; k], vec![[[0.0; 3]; 4]; k]),
            |(data, model): &mut (Vec<Moment43>, Vec<Moment43>), (t, frame)| {
                data.iter_mut().for_each(|d| *d = [[0.0; 3]; 4]);
                let mut data_sq = 0.0;
                for (i, inf) in influences.iter().enumerate() {
                    let v = seq.pos(t, i);
                    data_sq += v.length_squared();
                    let p = seq.rest[i];
                    let q = [p.x, p.y, p.z, 1.0];
                    for (b, w) in inf.iter() {
                        let d = &mut data[b as usize];
                        for (row, qa) in d.iter_mut().zip(q) {
                            let s = w * qa;
                            row[0] += s * v.x;
                            row[1] += s * v.y;
                            row[2] += s * v.z;
                        }
                    }
                }
                for (b, acc) in model.iter_mut().enumerate() {
                    *acc = [[0.0; 3]; 4];
                    for e in pairs.start[b]..pairs.start[b + 1] {
                        OverlapMoments::add_product(acc, &pairs.c[e], &frame[pairs.bone[e] as usize]);
                    }
                }
                for b in (0..SWEEPS_PER_STEP).flat_map(|_| 0..k) {
                    if support[b].is_empty() {
                        continue;
                    }
                    let old = frame[b];
                    let (d, m) = (&data[b], &model[b]);
                    let wr = DVec3::new(d[3][0] - m[3][0], d[3][1] - m[3][1], d[3][2] - m[3][2]);
                    let mut wprt = [[0.0; 3]; 3];
                    for (a, row) in wprt.iter_mut().enumerate() {
                        for (c, v) in row.iter_mut().enumerate() {
                            *v = d[a][c] - m[a][c];
                        }
                    }
                    let sums = moments[b].sums(&old, wr, &wprt);
                    let new = match scaled {
                        Some((marked, round)) if marked[b] => sources[b]
                            .as_ref()
                            .and_then(|source| sums.solve_affine(source, &old, SCALE_RANGE, round, STRETCH_ALTERNATIONS)),
                        _ => sums.solve(&old.rot),
                    };
                    let Some(new) = new else {
                        continue;
                    };
                    let delta = Rigid {
                        rot: new.rot - old.rot,
                        trans: new.trans - old.trans,
                    };
                    // C is symmetric, so bone b's row also lists every bone whose sums it changes.
                    for e in pairs.start[b]..pairs.start[b + 1] {
                        let j = pairs.bone[e] as usize;
                        OverlapMoments::add_product(&mut model[j], &pairs.c[e], &delta);
                    }
                    frame[b] = new;
                }
                // Σ|v − v̂|² = Σ|v|² − 2 Σ_k ⟨[R_k t_k], D_k⟩ + Σ_k ⟨[R_k t_k], S_k⟩, with S_k the
                // model sums, now those of the moved bones. Where the fit is nearly exact
                // the difference would be rounding, so the vertices are summed instead.
                let mut cross = 0.0;
                let mut model_sq = 0.0;
                for (b, m) in frame.iter().enumerate() {
                    cross += OverlapMoments::inner(m, &data[b]);
                    model_sq += OverlapMoments::inner(m, &model[b]);
                }
                let by_moments = data_sq - 2.0 * cross + model_sq;
                if by_moments > 1e-9 * data_sq {
                    by_moments
                } else {
                    frame_error(seq, influences, frame, t)
                }
            },
        )
        .collect();
    errors.iter().sum()
}

/// Σ_i |v_ti − v̂_ti|² of one frame under its bone motions.
fn frame_error(seq: &Sequence, influences: &[Influences], frame: &[Rigid], t: usize) -> f64 {
    influences
        .iter()
        .enumerate()
        .map(|(i, inf)| {
            let p = seq.rest[i];
            let mut acc = DVec3::ZERO;
            for (b, w) in inf.iter() {
                acc += w * frame[b as usize].apply(p);
            }
            (seq.pos(t, i) - acc).length_squared()
        })
        .sum()
}

/// The tracks `now` carried `alpha` times further along their step from `last` (both
/// [T, K]), each bone about its weighted rest centroid: as rigid motions
/// ([`crate::math::extrapolate_rigid`]), or with `affine` as affine ones
/// ([`crate::math::extrapolate_affine`], within [`SCALE_RANGE`]).
pub fn extrapolate(
    rest: &[DVec3],
    influences: &[Influences],
    last: &[Rigid],
    now: &[Rigid],
    k: usize,
    alpha: f64,
    affine: bool,
) -> Vec<Rigid> {
    let (_, pivots) = super::weighted_centroids(rest, influences, k);
    last.iter()
        .zip(now)
        .enumerate()
        .map(|(j, (a, b))| {
            if affine {
                crate::math::extrapolate_affine(a, b, alpha, pivots[j % k], SCALE_RANGE)
            } else {
                crate::math::extrapolate_rigid(a, b, alpha, pivots[j % k])
            }
        })
        .collect()
}

/// Σ_t |v_ti − v̂_ti|² per vertex: [N].
pub fn vertex_errors(seq: &Sequence, influences: &[Influences], world: &[Rigid], k: usize) -> Vec<f64> {
    (0..seq.vertices)
        .into_par_iter()
        .map(|i| {
            let p = seq.rest[i];
            let mut e = 0.0;
            for t in 0..seq.frame_count {
                let mut acc = DVec3::ZERO;
                for (b, w) in influences[i].iter() {
                    acc += w * world[t * k + b as usize].apply(p);
                }
                e += (acc - seq.pos(t, i)).length_squared();
            }
            e
        })
        .collect()
}

/// Σ_{t,i} |v − v̂|² for the current rig.
pub fn total_error(seq: &Sequence, influences: &[Influences], world: &[Rigid], k: usize) -> f64 {
    let errors: Vec<f64> = world
        .par_chunks(k)
        .enumerate()
        .map(|(t, frame)| frame_error(seq, influences, frame, t))
        .collect();
    errors.iter().sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;

    fn reconstruct_frame(seq: &Sequence, influences: &[Influences], frame: &[Rigid], out: &mut [DVec3]) {
        for (i, (inf, o)) in influences.iter().zip(out.iter_mut()).enumerate() {
            let p = seq.rest[i];
            let mut acc = DVec3::ZERO;
            for (b, w) in inf.iter() {
                acc += w * frame[b as usize].apply(p);
            }
            *o = acc;
        }
    }

    /// Σ_i |v_ti − v̂_ti|² of one frame's reconstruction.
    fn frame_residual(seq: &Sequence, t: usize, recon: &[DVec3]) -> f64 {
        recon.iter().enumerate().map(|(i, r)| (seq.pos(t, i) - *r).length_squared()).sum()
    }

    /// The sweeps written directly: the reconstruction per vertex, each bone's residual sums
    /// over its support, and the reconstruction moved after each bone.
    fn sweep_by_vertices(seq: &Sequence, influences: &[Influences], world: &mut [Rigid], k: usize) -> f64 {
        let support = supports(influences, k);
        let moments: Vec<SupportMoments> = support.iter().map(|sup| SupportMoments::new(seq.rest, sup)).collect();
        let mut total = 0.0;
        for (t, frame) in world.chunks_mut(k).enumerate() {
            let mut recon = vec![DVec3::ZERO; seq.vertices];
            reconstruct_frame(seq, influences, frame, &mut recon);
            for (b, sup) in (0..SWEEPS_PER_STEP).flat_map(|_| support.iter().enumerate()) {
                if sup.is_empty() {
                    continue;
                }
                let old = frame[b];
                let (mut wr, mut wprt) = (DVec3::ZERO, [[0.0; 3]; 3]);
                for &(i, w) in sup {
                    let r = w * (seq.pos(t, i as usize) - recon[i as usize]);
                    let p = seq.rest[i as usize];
                    wr += r;
                    for (row, pa) in wprt.iter_mut().zip([p.x, p.y, p.z]) {
                        row[0] += pa * r.x;
                        row[1] += pa * r.y;
                        row[2] += pa * r.z;
                    }
                }
                let Some(new) = moments[b].sums(&old, wr, &wprt).solve(&old.rot) else {
                    continue;
                };
                for &(i, w) in sup {
                    let p = seq.rest[i as usize];
                    recon[i as usize] += w * (new.apply(p) - old.apply(p));
                }
                frame[b] = new;
            }
            total += frame_residual(seq, t, &recon);
        }
        total
    }

    #[test]
    fn the_pair_moment_sweep_is_the_sweep_over_vertices() {
        let (rest, frames) = crate::solver::synthetic::bending_cylinder(4, 9);
        let seq = Sequence::new(&rest, &frames).unwrap();
        let k = 5;
        // Up to three overlapping bones per vertex, by position along the cylinder, and one
        // bone (4) that no vertex uses.
        let influences: Vec<Influences> = rest
            .iter()
            .map(|p| {
                let x = (p.x.max(0.0) * 0.99).min(3.99);
                let b = x as u32;
                let f = x - b as f64;
                let mut inf = Influences::default();
                inf.bones[0] = b;
                inf.weights[0] = 0.6 + 0.2 * f;
                inf.bones[1] = (b + 1) % 4;
                inf.weights[1] = 0.3 - 0.2 * f;
                inf.bones[2] = (b + 3) % 4;
                inf.weights[2] = 0.1;
                inf
            })
            .collect();
        let start = arbitrary_motions(&seq, k);
        let (mut by_moments, mut by_vertices) = (start.clone(), start);
        let e_moments = update(&seq, &influences, &mut by_moments, k);
        let e_vertices = sweep_by_vertices(&seq, &influences, &mut by_vertices, k);
        assert!(
            (e_moments - e_vertices).abs() < 1e-9 * (1.0 + e_vertices),
            "{e_moments} vs {e_vertices}"
        );
        for (a, b) in by_moments.iter().zip(&by_vertices) {
            assert!((a.rot - b.rot).abs().to_cols_array().iter().all(|d| *d < 1e-9), "{a:?} vs {b:?}");
            assert!((a.trans - b.trans).length() < 1e-9, "{a:?} vs {b:?}");
        }
        // The sweep did something: the error fell below the start's.
        assert!(e_vertices < total_error(&seq, &influences, &arbitrary_motions(&seq, k), k));
    }

    /// [T, K] motions away from identity, different per frame and bone.
    fn arbitrary_motions(seq: &Sequence, k: usize) -> Vec<Rigid> {
        (0..seq.frame_count * k)
            .map(|j| {
                let a = 0.05 * j as f64;
                Rigid::from_quat_trans(
                    DQuat::from_rotation_y(a) * DQuat::from_rotation_x(0.3 * a),
                    DVec3::new(0.1 * a, a.sin(), 0.0),
                )
            })
            .collect()
    }

    #[test]
    fn support_moments_give_the_per_pair_procrustes_sums() {
        let rest: Vec<DVec3> = (0..7)
            .map(|i| DVec3::new(i as f64, (i * i) as f64 * 0.1, 1.0 - 0.3 * i as f64))
            .collect();
        let support: Vec<(u32, f64)> = (0..7).map(|i| (i as u32, 0.1 + 0.12 * i as f64)).collect();
        let residual: Vec<DVec3> = (0..7).map(|i| DVec3::new(0.2 * i as f64, -0.1, 0.05 * (i * i) as f64)).collect();
        let old = Rigid::from_quat_trans(
            DQuat::from_rotation_z(0.4) * DQuat::from_rotation_x(-0.7),
            DVec3::new(1.0, -2.0, 0.5),
        );
        // Reference: each vertex as a pair of weight w² with target q / w.
        let mut direct = ProcrustesSums::default();
        let (mut wr, mut wprt) = (DVec3::ZERO, [[0.0; 3]; 3]);
        for (&(i, w), r) in support.iter().zip(&residual) {
            let p = rest[i as usize];
            let q = *r + w * old.apply(p);
            direct.add(w * w, p, q / w);
            wr += w * *r;
            for (a, pa) in [p.x, p.y, p.z].into_iter().enumerate() {
                for (c, rc) in [r.x, r.y, r.z].into_iter().enumerate() {
                    wprt[a][c] += pa * w * rc;
                }
            }
        }
        let from_moments = SupportMoments::new(&rest, &support).sums(&old, wr, &wprt);
        let close = |a: f64, b: f64| (a - b).abs() < 1e-9 * (1.0 + a.abs());
        assert!(close(from_moments.weight, direct.weight) && close(from_moments.sum_pp, direct.sum_pp));
        for c in 0..3 {
            assert!(close(from_moments.sum_p[c], direct.sum_p[c]), "sum_p");
            assert!(
                close(from_moments.sum_y[c], direct.sum_y[c]),
                "sum_y {:?} vs {:?}",
                from_moments.sum_y,
                direct.sum_y
            );
            for a in 0..3 {
                assert!(close(from_moments.sum_pyt[a][c], direct.sum_pyt[a][c]), "sum_pyt[{a}][{c}]");
            }
        }
    }
}
