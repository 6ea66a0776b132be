//! The transform step: each bone's per-frame rigid motion by weighted Procrustes against
//! what the other bones leave unexplained (block coordinate descent, bone by bone). Frames
//! are independent, so they run in parallel; within a frame the order is fixed, so the
//! result does not depend on the thread count.

use super::Sequence;
use crate::math::{ProcrustesSums, Rigid};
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

/// A bone's frame-independent sums over its support for one transform step (the weights
/// do not change within it): Σ w², Σ w² p, Σ w² p pᵀ and Σ w² |p|².
struct SupportMoments {
    w2: f64,
    p: DVec3,
    ppt: DMat3,
    pp: f64,
}

impl SupportMoments {
    fn new(rest: &[DVec3], support: &[(u32, f64)]) -> Self {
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

/// One sweep over bones in every frame; returns Σ_{t,i} |v − v̂|² after the update.
pub fn update(seq: &Sequence, influences: &[Influences], world: &mut [Rigid], k: usize) -> f64 {
    let support = supports(influences, k);
    let moments: Vec<SupportMoments> = support.iter().map(|sup| SupportMoments::new(seq.rest, sup)).collect();
    let errors: Vec<f64> = world
        .par_chunks_mut(k)
        .enumerate()
        .map_init(
            || vec![DVec3::ZERO; seq.vertices],
            |recon, (t, frame)| {
                reconstruct_frame(seq, influences, frame, recon);
                for (b, sup) in support.iter().enumerate() {
                    if sup.is_empty() {
                        continue;
                    }
                    let old = frame[b];
                    let mut wr = DVec3::ZERO;
                    let mut wprt = [[0.0; 3]; 3];
                    for &(i, w) in sup {
                        let i = i as usize;
                        let r = w * (seq.pos(t, i) - recon[i]);
                        let p = seq.rest[i];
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
                    let d_rot = new.rot - old.rot;
                    let d_trans = new.trans - old.trans;
                    for &(i, w) in sup {
                        let i = i as usize;
                        recon[i] += w * (d_rot * seq.rest[i] + d_trans);
                    }
                    frame[b] = new;
                }
                frame_residual(seq, t, recon)
            },
        )
        .collect();
    errors.iter().sum()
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
        .map_init(
            || vec![DVec3::ZERO; seq.vertices],
            |recon, (t, frame)| {
                reconstruct_frame(seq, influences, frame, recon);
                frame_residual(seq, t, recon)
            },
        )
        .collect();
    errors.iter().sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;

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
