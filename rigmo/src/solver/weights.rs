//! The weight step: for each vertex, the convex combination of candidate bone motions that
//! best reproduces its trajectory over all frames (non-negative, summing to one, at most
//! `max_influences` non-zero). Vertices are independent, so they run in parallel.

use super::qp::simplex_qp;
use super::{Sequence, SolverConfig};
use crate::math::Rigid;
use crate::skinning::{canonical_influences, Influences, MAX_INFLUENCES};
use glam::{DMat3, DVec3};
use rayon::prelude::*;

struct Scratch {
    candidate_err: Vec<(f64, u32)>,
    cands: Vec<u32>,
    gram: Vec<f64>,
    rhs: Vec<f64>,
    w: Vec<f64>,
    qp: Vec<f64>,
    sub_gram: Vec<f64>,
    sub_rhs: Vec<f64>,
}

/// Sums over all frames for a pair of bones (j, l), shared by every vertex's normal
/// equations: with x_tj = R_tj p + t_tj, `Σ_t x_tj·x_tl = p·(A p) + p·u + s` for
/// `A = Σ_t R_tjᵀ R_tl`, `u = Σ_t (R_tjᵀ t_tl + R_tlᵀ t_tj)` and `s = Σ_t t_tj·t_tl`.
/// Building them costs K²·T once per step instead of T·m² per vertex.
struct PairMoments {
    k: usize,
    /// [K, K], row j.
    a: Vec<DMat3>,
    u: Vec<DVec3>,
    s: Vec<f64>,
}

impl PairMoments {
    fn new(world: &[Rigid], k: usize, frames: usize) -> Self {
        let rows: Vec<(Vec<DMat3>, Vec<DVec3>, Vec<f64>)> = (0..k)
            .into_par_iter()
            .map(|j| {
                let mut a = vec![DMat3::ZERO; k];
                let mut u = vec![DVec3::ZERO; k];
                let mut s = vec![0.0; k];
                for t in 0..frames {
                    let mj = &world[t * k + j];
                    let rjt = mj.rot.transpose();
                    for l in 0..k {
                        let ml = &world[t * k + l];
                        a[l] += rjt * ml.rot;
                        u[l] += rjt * ml.trans + ml.rot.transpose() * mj.trans;
                        s[l] += mj.trans.dot(ml.trans);
                    }
                }
                (a, u, s)
            })
            .collect();
        let mut out = PairMoments {
            k,
            a: Vec::with_capacity(k * k),
            u: Vec::with_capacity(k * k),
            s: Vec::with_capacity(k * k),
        };
        for (a, u, s) in rows {
            out.a.extend(a);
            out.u.extend(u);
            out.s.extend(s);
        }
        out
    }

    /// Σ_t x_tj·x_tl for the rest point `p`.
    #[inline]
    fn gram(&self, j: usize, l: usize, p: DVec3) -> f64 {
        let idx = j * self.k + l;
        p.dot(self.a[idx] * p) + p.dot(self.u[idx]) + self.s[idx]
    }
}

/// Updates `influences` in place; returns each vertex's squared error Σ_t |v − v̂|².
pub fn update(seq: &Sequence, samples: &[usize], world: &[Rigid], k: usize, cfg: &SolverConfig, influences: &mut [Influences]) -> Vec<f64> {
    let keep = cfg.max_influences.min(MAX_INFLUENCES);
    let extra = cfg.candidates.min(k);
    let moments = PairMoments::new(world, k, seq.frame_count);
    influences
        .par_iter_mut()
        .enumerate()
        .map_init(
            || Scratch {
                candidate_err: Vec::with_capacity(k),
                cands: Vec::with_capacity(extra + MAX_INFLUENCES),
                gram: Vec::new(),
                rhs: Vec::new(),
                w: Vec::new(),
                qp: Vec::new(),
                sub_gram: Vec::new(),
                sub_rhs: Vec::new(),
            },
            |s, (i, inf)| solve_vertex(seq, samples, world, &moments, k, keep, extra, i, inf, s),
        )
        .collect()
}

#[allow(clippy::too_many_arguments)]
fn solve_vertex(
    seq: &Sequence,
    samples: &[usize],
    world: &[Rigid],
    moments: &PairMoments,
    k: usize,
    keep: usize,
    extra: usize,
    i: usize,
    inf: &mut Influences,
    s: &mut Scratch,
) -> f64 {
    let p = seq.rest[i];
    // Candidates: the bones whose rigid motion alone fits the sampled trajectory best, plus
    // the bones the vertex already uses (so the step can never lose the current solution).
    s.candidate_err.clear();
    for b in 0..k {
        let mut e = 0.0;
        for &t in samples {
            e += (world[t * k + b].apply(p) - seq.pos(t, i)).length_squared();
        }
        s.candidate_err.push((e, b as u32));
    }
    s.candidate_err
        .sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap_or(std::cmp::Ordering::Equal).then(a.1.cmp(&b.1)));
    s.cands.clear();
    for (b, _) in inf.iter() {
        if !s.cands.contains(&b) {
            s.cands.push(b);
        }
    }
    for &(_, b) in s.candidate_err.iter().take(extra) {
        if !s.cands.contains(&b) {
            s.cands.push(b);
        }
    }
    s.cands.sort_unstable();
    let m = s.cands.len();

    // Normal equations over all frames: G_jl = Σ_t x_j·x_l (from the pair moments),
    // h_j = Σ_t x_j·v, c = Σ_t |v|².
    s.gram.clear();
    s.gram.resize(m * m, 0.0);
    for j in 0..m {
        for l in j..m {
            let g = moments.gram(s.cands[j] as usize, s.cands[l] as usize, p);
            s.gram[j * m + l] = g;
            s.gram[l * m + j] = g;
        }
    }
    s.rhs.clear();
    s.rhs.resize(m, 0.0);
    let mut c = 0.0;
    for t in 0..seq.frame_count {
        let v = seq.pos(t, i);
        c += v.length_squared();
        let frame = &world[t * k..(t + 1) * k];
        for (h, &b) in s.rhs.iter_mut().zip(&s.cands) {
            *h += frame[b as usize].apply(p).dot(v);
        }
    }
    s.w.clear();
    s.w.resize(m, 0.0);
    simplex_qp(&s.gram, &s.rhs, m, &mut s.w, &mut s.qp);

    // More than `keep` non-zero weights: keep the largest and solve again on those.
    let nonzero = s.w.iter().filter(|w| **w > 0.0).count();
    let mut chosen = [0usize; MAX_INFLUENCES];
    let mut chosen_w = [0.0f64; MAX_INFLUENCES];
    let used;
    if nonzero > keep {
        let mut all = [0usize; 32];
        for (a, slot) in all.iter_mut().enumerate().take(m) {
            *slot = a;
        }
        let all = &mut all[..m];
        all.sort_by(|&a, &b| s.w[b].partial_cmp(&s.w[a]).unwrap_or(std::cmp::Ordering::Equal).then(a.cmp(&b)));
        let order = &mut all[..keep];
        order.sort_unstable();
        s.sub_gram.clear();
        s.sub_rhs.clear();
        for &a in order.iter() {
            s.sub_rhs.push(s.rhs[a]);
            for &b in order.iter() {
                s.sub_gram.push(s.gram[a * m + b]);
            }
        }
        let mut sub_w = [0.0f64; MAX_INFLUENCES];
        simplex_qp(&s.sub_gram, &s.sub_rhs, keep, &mut sub_w[..keep], &mut s.qp);
        for (slot, &a) in order.iter().enumerate() {
            chosen[slot] = a;
            chosen_w[slot] = sub_w[slot];
        }
        used = keep;
    } else {
        let mut slot = 0;
        for a in 0..m {
            if s.w[a] > 0.0 {
                chosen[slot] = a;
                chosen_w[slot] = s.w[a];
                slot += 1;
            }
        }
        used = slot;
    }

    // Residual from the normal equations: |Aw − v|² = wᵀGw − 2hᵀw + c.
    let mut err = c;
    for a in 0..used {
        err -= 2.0 * chosen_w[a] * s.rhs[chosen[a]];
        for b in 0..used {
            err += chosen_w[a] * chosen_w[b] * s.gram[chosen[a] * m + chosen[b]];
        }
    }
    let mut out = Influences::default();
    let mut sum = 0.0;
    for slot in 0..used {
        if chosen_w[slot] > 0.0 {
            out.bones[slot] = s.cands[chosen[slot]];
            out.weights[slot] = chosen_w[slot];
            sum += chosen_w[slot];
        }
    }
    if sum > 0.0 {
        for w in out.weights.iter_mut() {
            *w /= sum;
        }
        *inf = canonical_influences(&out);
    }
    err.max(0.0)
}
