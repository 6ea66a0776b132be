//! The transform step: each bone's per-frame rigid motion by weighted Procrustes against
//! what the other bones leave unexplained (block coordinate descent, bone by bone). Frames
//! are independent, so they run in parallel; within a frame the order is fixed, so the
//! result does not depend on the thread count.

use super::Sequence;
use crate::math::{ProcrustesSums, Rigid};
use crate::skinning::Influences;
use glam::DVec3;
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

/// One sweep over bones in every frame; returns Σ_{t,i} |v − v̂|² after the update.
pub fn update(seq: &Sequence, influences: &[Influences], world: &mut [Rigid], k: usize) -> f64 {
    let support = supports(influences, k);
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
                    let mut sums = ProcrustesSums::default();
                    for &(i, w) in sup {
                        let i = i as usize;
                        let p = seq.rest[i];
                        let q = seq.pos(t, i) - recon[i] + w * old.apply(p);
                        sums.add_weighted_target(w, p, q);
                    }
                    let Some(new) = sums.solve(&old.rot) else { continue };
                    for &(i, w) in sup {
                        let i = i as usize;
                        let p = seq.rest[i];
                        recon[i] += w * (new.apply(p) - old.apply(p));
                    }
                    frame[b] = new;
                }
                frame_residual(seq, t, recon)
            },
        )
        .collect();
    errors.iter().sum()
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
