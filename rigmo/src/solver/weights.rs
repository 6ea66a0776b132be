//! The weight step: for each vertex, the convex combination of candidate bone motions that
//! best reproduces its trajectory over all frames (non-negative, summing to one, at most
//! `max_influences` non-zero). Vertices are independent, so they run in parallel.

use super::qp::{simplex_qp, Start};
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
    sub_gram: Vec<f64>,
    sub_rhs: Vec<f64>,
}

/// One block of vertices for the cross-term product.
#[derive(Default)]
struct Block {
    /// [rows, 3T] the block's trajectories, vertex-major.
    trajectories: Vec<f64>,
    /// [rows, 4K] their cross terms with every bone.
    cross: Vec<f64>,
}

/// Sums over all frames for a pair of bones (j, l), shared by every vertex's normal
/// equations: with x_tj = R_tj p + t_tj, `Σ_t x_tj·x_tl = p·(A p) + p·u + s` for
/// `A = Σ_t R_tjᵀ R_tl`, `u = Σ_t (R_tjᵀ t_tl + R_tlᵀ t_tj)` and `s = Σ_t t_tj·t_tl`.
/// Building them costs K²·T once per step instead of T·m² per vertex.
pub(crate) struct PairMoments {
    pub(crate) k: usize,
    /// [K, K], row j.
    pub(crate) a: Vec<DMat3>,
    pub(crate) u: Vec<DVec3>,
    s: Vec<f64>,
}

impl PairMoments {
    /// Every pair of bones.
    pub(crate) fn new(world: &[Rigid], k: usize, frames: usize) -> Self {
        let all: Vec<u32> = (0..k as u32).collect();
        Self::build(world, k, frames, &|_| &all)
    }

    /// Only the pairs of bones that share a vertex of `influences` [N] (each bone with
    /// itself included); the others hold zero. The bind-pose step needs no more, and on a
    /// small mesh the K²·T products of every pair were most of its cost.
    pub(crate) fn among_influences(world: &[Rigid], k: usize, frames: usize, influences: &[Influences]) -> Self {
        let mut shared = vec![vec![false; k]; k];
        for inf in influences {
            for (j, _) in inf.iter() {
                for (l, _) in inf.iter() {
                    shared[j as usize][l as usize] = true;
                }
            }
        }
        let lists: Vec<Vec<u32>> = shared
            .iter()
            .map(|row| (0..k as u32).filter(|&l| row[l as usize]).collect())
            .collect();
        Self::build(world, k, frames, &|j| &lists[j])
    }

    /// Row j sums the pairs (j, l) for l in `partners(j)` (a symmetric relation), each
    /// over the frames in order. The sums are symmetric, A_lj = A_jlᵀ, u_lj = u_jl and
    /// s_lj = s_jl, term by term in the same order (a product's transpose, a sum of two
    /// terms swapped, a dot product), so only l ≥ j is summed and the rest mirrored: the
    /// same bits in half the work.
    fn build<'a>(world: &[Rigid], k: usize, frames: usize, partners: &(dyn Fn(usize) -> &'a [u32] + Sync)) -> Self {
        let rows: Vec<Vec<(usize, DMat3, DVec3, f64)>> = (0..k)
            .into_par_iter()
            .map(|j| {
                let upper: Vec<usize> = partners(j).iter().map(|&l| l as usize).filter(|&l| l >= j).collect();
                let mut sums = vec![(DMat3::ZERO, DVec3::ZERO, 0.0); upper.len()];
                for t in 0..frames {
                    let mj = &world[t * k + j];
                    let rjt = mj.rot.transpose();
                    for (&l, (a, u, s)) in upper.iter().zip(sums.iter_mut()) {
                        let ml = &world[t * k + l];
                        *a += rjt * ml.rot;
                        *u += rjt * ml.trans + ml.rot.transpose() * mj.trans;
                        *s += mj.trans.dot(ml.trans);
                    }
                }
                upper.into_iter().zip(sums).map(|(l, (a, u, s))| (l, a, u, s)).collect()
            })
            .collect();
        let mut out = PairMoments {
            k,
            a: vec![DMat3::ZERO; k * k],
            u: vec![DVec3::ZERO; k * k],
            s: vec![0.0; k * k],
        };
        for (j, row) in rows.into_iter().enumerate() {
            for (l, a, u, s) in row {
                out.a[j * k + l] = a;
                out.a[l * k + j] = a.transpose();
                out.u[j * k + l] = u;
                out.u[l * k + j] = u;
                out.s[j * k + l] = s;
                out.s[l * k + j] = s;
            }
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

/// Every frame's bone motions as one matrix, so that a block of vertex trajectories times
/// it gives each vertex's cross terms with every bone in one product: [3T, 4K] row-major,
/// row (t, a), column (k, c): `R_tk[a][c]` for c < 3 and `t_tk[a]` for c = 3. For vertex
/// i with trajectory v, `Σ_t (R_tk p + t_tk)·v_t = [p, 1]·(vᵀ B)[4k..4k+4]`.
fn motion_matrix(world: &[Rigid], k: usize, frames: usize) -> Vec<f64> {
    let cols = 4 * k;
    let mut b = vec![0.0; 3 * frames * cols];
    for t in 0..frames {
        for (bone, m) in world[t * k..(t + 1) * k].iter().enumerate() {
            for a in 0..3 {
                let row = &mut b[(3 * t + a) * cols + 4 * bone..][..4];
                row[0] = m.rot.col(0)[a];
                row[1] = m.rot.col(1)[a];
                row[2] = m.rot.col(2)[a];
                row[3] = m.trans[a];
            }
        }
    }
    b
}

/// Vertices per block product: enough rows for the product to run at matrix speed, few
/// enough that a block's trajectories (3T doubles per vertex) stay near 1 MB. A function of
/// the frame count only, so the result does not depend on the thread count.
fn block_rows(frames: usize) -> usize {
    (131_072 / (3 * frames).max(1)).clamp(16, 256)
}

/// Updates `influences` in place; returns each vertex's squared error Σ_t |v − v̂|².
///
/// The cross terms Σ_t x_tk·v_t of every vertex with every bone come from one matrix
/// product per block of vertices ([rows, 3T] trajectories × [3T, 4K] motions, f64), which
/// also ranks the candidates by their error over all frames.
pub fn update(seq: &Sequence, world: &[Rigid], k: usize, cfg: &SolverConfig, influences: &mut [Influences]) -> Vec<f64> {
    let keep = cfg.max_influences.min(MAX_INFLUENCES);
    let extra = cfg.candidates.min(k);
    let frames = seq.frame_count;
    let moments = PairMoments::new(world, k, frames);
    let motions = motion_matrix(world, k, frames);
    let rows = block_rows(frames);
    let errors: Vec<Vec<f64>> = influences
        .par_chunks_mut(rows)
        .enumerate()
        .map_init(
            || {
                let scratch = Scratch {
                    candidate_err: Vec::with_capacity(k),
                    cands: Vec::with_capacity(extra + MAX_INFLUENCES),
                    gram: Vec::new(),
                    rhs: Vec::new(),
                    w: Vec::new(),
                    sub_gram: Vec::new(),
                    sub_rhs: Vec::new(),
                };
                (scratch, Block::default())
            },
            |(s, blk), (index, infs)| {
                let first = index * rows;
                cross_terms(seq, &motions, k, first, infs.len(), blk);
                let width = 3 * frames;
                infs.iter_mut()
                    .enumerate()
                    .map(|(r, inf)| {
                        let c: f64 = blk.trajectories[r * width..(r + 1) * width].iter().map(|x| x * x).sum();
                        let cross = &blk.cross[r * 4 * k..(r + 1) * 4 * k];
                        solve_vertex(seq, &moments, cross, c, k, keep, extra, first + r, inf, s)
                    })
                    .collect::<Vec<f64>>()
            },
        )
        .collect();
    errors.into_iter().flatten().collect()
}

/// Fills `s.trajectories` ([rows, 3T], vertex-major) for vertices `first..first+rows` and
/// `s.cross` ([rows, 4K]) with their product with the motion matrix.
fn cross_terms(seq: &Sequence, motions: &[f64], k: usize, first: usize, rows: usize, s: &mut Block) {
    let frames = seq.frame_count;
    let width = 3 * frames;
    s.trajectories.clear();
    s.trajectories.resize(rows * width, 0.0);
    for t in 0..frames {
        let frame = &seq.frames[t * seq.vertices + first..][..rows];
        for (r, v) in frame.iter().enumerate() {
            let dst = &mut s.trajectories[r * width + 3 * t..][..3];
            dst[0] = v[0] as f64;
            dst[1] = v[1] as f64;
            dst[2] = v[2] as f64;
        }
    }
    super::block_product(&mut s.cross, &s.trajectories, motions, rows, width, 4 * k, false);
}

/// One vertex's weights. `cross`: [4K], its cross terms with every bone (see
/// [`motion_matrix`]); `c`: Σ_t |v_t|².
#[allow(clippy::too_many_arguments)]
fn solve_vertex(
    seq: &Sequence,
    moments: &PairMoments,
    cross: &[f64],
    c: f64,
    k: usize,
    keep: usize,
    extra: usize,
    i: usize,
    inf: &mut Influences,
    s: &mut Scratch,
) -> f64 {
    let p = seq.rest[i];
    let h = |b: usize| p.x * cross[4 * b] + p.y * cross[4 * b + 1] + p.z * cross[4 * b + 2] + cross[4 * b + 3];
    // Candidates: the bones whose rigid motion alone fits the trajectory best over all
    // frames (|x − v|² = G_bb − 2 h_b + c), plus the bones the vertex already uses (so the
    // step can never lose the current solution).
    s.candidate_err.clear();
    for b in 0..k {
        s.candidate_err.push((moments.gram(b, b, p) - 2.0 * h(b), b as u32));
    }
    // Only the set of the best `extra` matters (the candidates are sorted by bone below), so
    // they are selected, not sorted (the order is total: error, then bone).
    let order = |a: &(f64, u32), b: &(f64, u32)| a.0.partial_cmp(&b.0).unwrap_or(std::cmp::Ordering::Equal).then(a.1.cmp(&b.1));
    if extra > 0 && extra < s.candidate_err.len() {
        s.candidate_err.select_nth_unstable_by(extra - 1, order);
    }
    s.candidate_err.truncate(extra);
    s.cands.clear();
    for (b, _) in inf.iter() {
        if !s.cands.contains(&b) {
            s.cands.push(b);
        }
    }
    for &(_, b) in &s.candidate_err {
        if !s.cands.contains(&b) {
            s.cands.push(b);
        }
    }
    s.cands.sort_unstable();
    let m = s.cands.len();

    // Normal equations over all frames: G_jl = Σ_t x_j·x_l (from the pair moments),
    // h_j = Σ_t x_j·v (from the cross terms), c = Σ_t |v|².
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
    s.rhs.extend(s.cands.iter().map(|&b| h(b as usize)));
    // Start from the current weights: the step moves them little, so the active-set
    // method reaches the (unique) minimiser in fewer iterations than from one bone.
    s.w.clear();
    s.w.resize(m, 0.0);
    for (b, weight) in inf.iter() {
        if let Ok(slot) = s.cands.binary_search(&b) {
            s.w[slot] += weight;
        }
    }
    simplex_qp(&s.gram, &s.rhs, m, &mut s.w, Start::Given);

    // More than `keep` non-zero weights: keep the largest and solve again on those. Then
    // one exchange: the candidate ranked just below the cut in place of the kept bone with
    // the least weight, kept where it fits the vertex better. Measured with
    // tools/solver_ab.py on 10 non-exact shared sequences and a soft-body cache at seeds
    // 0-4 (session-9 note on issue 6): E_RMS 0.951, 0.970, 1.018, 0.979 and 1.009 in
    // geometric mean at the same time, and 0.909 on a 40,000-vertex sheet.
    let nonzero = s.w.iter().filter(|w| **w > 0.0).count();
    let mut chosen = [0usize; MAX_INFLUENCES];
    let mut chosen_w = [0.0f64; MAX_INFLUENCES];
    let mut used;
    let mut err;
    if nonzero > keep {
        let mut all = [0usize; 32];
        for (a, slot) in all.iter_mut().enumerate().take(m) {
            *slot = a;
        }
        let all = &mut all[..m];
        all.sort_by(|&a, &b| s.w[b].partial_cmp(&s.w[a]).unwrap_or(std::cmp::Ordering::Equal).then(a.cmp(&b)));
        chosen[..keep].copy_from_slice(&all[..keep]);
        chosen[..keep].sort_unstable();
        let kept_err;
        (chosen_w, kept_err) = subset_solve(s, m, c, &chosen[..keep]);
        let weakest = (0..keep).min_by(|&a, &b| chosen_w[a].total_cmp(&chosen_w[b])).expect("keep >= 1");
        let mut exchanged = chosen;
        exchanged[weakest] = all[keep];
        exchanged[..keep].sort_unstable();
        let (exchanged_w, exchanged_err) = subset_solve(s, m, c, &exchanged[..keep]);
        if exchanged_err < kept_err {
            (chosen, chosen_w, err) = (exchanged, exchanged_w, exchanged_err);
        } else {
            err = kept_err;
        }
        used = keep;
        // The bones the vertex uses now, solved again, where they fit it better: the cut
        // may drop a bone the vertex needs, and then the step would leave it worse off
        // than it started. Measured against the cut alone (session 17 note on issue 6):
        // E_RMS 0.966, 0.924 and 0.892 in geometric mean over the 10 non-exact shared
        // sequences at seeds 0-2, and 0.797 and 0.796 over five larger caches at seeds
        // 0-1 (none of those worse), for 1.25x their time.
        let mut current = [0usize; MAX_INFLUENCES];
        let mut count = 0;
        for (b, _) in inf.iter() {
            if let Ok(slot) = s.cands.binary_search(&b) {
                if !current[..count].contains(&slot) {
                    current[count] = slot;
                    count += 1;
                }
            }
        }
        current[..count].sort_unstable();
        if (1..=keep).contains(&count) && current[..count] != chosen[..used] {
            let (current_w, current_err) = subset_solve(s, m, c, &current[..count]);
            if current_err < err {
                (chosen, chosen_w, err, used) = (current, current_w, current_err, count);
            }
        }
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
        err = subset_error(s, m, c, &chosen[..used], &chosen_w[..used]);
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

/// The simplex QP restricted to the candidate slots `subset` (sorted), from the best single
/// bone; returns the weights (in `subset`'s order) and the vertex's error with them.
fn subset_solve(s: &mut Scratch, m: usize, c: f64, subset: &[usize]) -> ([f64; MAX_INFLUENCES], f64) {
    s.sub_gram.clear();
    s.sub_rhs.clear();
    for &a in subset {
        s.sub_rhs.push(s.rhs[a]);
        for &b in subset {
            s.sub_gram.push(s.gram[a * m + b]);
        }
    }
    let mut w = [0.0f64; MAX_INFLUENCES];
    simplex_qp(&s.sub_gram, &s.sub_rhs, subset.len(), &mut w[..subset.len()], Start::Vertex);
    let err = subset_error(s, m, c, subset, &w[..subset.len()]);
    (w, err)
}

/// Residual from the normal equations, |Aw − v|² = wᵀGw − 2hᵀw + c, for weights `w` on the
/// candidate slots `subset`.
fn subset_error(s: &Scratch, m: usize, c: f64, subset: &[usize], w: &[f64]) -> f64 {
    let mut err = c;
    for (a, &sa) in subset.iter().enumerate() {
        err -= 2.0 * w[a] * s.rhs[sa];
        for (b, &sb) in subset.iter().enumerate() {
            err += w[a] * w[b] * s.gram[sa * m + sb];
        }
    }
    err
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::synthetic::random_motions;
    use glam::DQuat;

    /// Vertex `i`'s normal equations over `bones`, written out: G_jl = Σ_t x_j·x_l and
    /// h_j = Σ_t x_j·v.
    fn normal_equations(seq: &Sequence, world: &[Rigid], k: usize, i: usize, bones: &[usize]) -> (Vec<f64>, Vec<f64>) {
        let x = |t: usize, b: usize| world[t * k + b].apply(seq.rest[i]);
        let gram = bones
            .iter()
            .flat_map(|&a| bones.iter().map(move |&b| (a, b)))
            .map(|(a, b)| (0..seq.frame_count).map(|t| x(t, a).dot(x(t, b))).sum())
            .collect();
        let rhs = bones
            .iter()
            .map(|&b| (0..seq.frame_count).map(|t| x(t, b).dot(seq.pos(t, i))).sum())
            .collect();
        (gram, rhs)
    }

    /// Vertex `i`'s best weights on at most four `bones`, from the simplex QP.
    fn weights_on(seq: &Sequence, world: &[Rigid], k: usize, i: usize, bones: &[usize]) -> Influences {
        let (gram, rhs) = normal_equations(seq, world, k, i, bones);
        let mut w = vec![0.0; bones.len()];
        simplex_qp(&gram, &rhs, bones.len(), &mut w, Start::Vertex);
        let mut inf = Influences::default();
        for (slot, (&b, &wb)) in bones.iter().zip(&w).enumerate() {
            inf.bones[slot] = b as u32;
            inf.weights[slot] = wb;
        }
        inf
    }

    #[test]
    fn the_top_four_cut_is_no_worse_than_keeping_the_largest_weights() {
        // Every bone is a candidate (K ≤ --candidates), and the motions are unrelated to the
        // cylinder's, so the full QP spreads most vertices over more than four bones.
        let (rest, frames) = crate::solver::synthetic::bending_cylinder(2, 9);
        let seq = Sequence::new(&rest, &frames).unwrap();
        let k = 8;
        let world = random_motions(seq.frame_count, k, 3);
        let cfg = SolverConfig::default();
        let mut influences = vec![Influences::one_hot(0); seq.vertices];
        let errors = update(&seq, &world, k, &cfg, &mut influences);
        let mut plain_rule = Vec::with_capacity(seq.vertices);
        for i in 0..seq.vertices {
            // The plain rule, written out: the QP over all bones, its four largest weights,
            // the QP again on those.
            let all: Vec<usize> = (0..k).collect();
            let (gram, rhs) = normal_equations(&seq, &world, k, i, &all);
            let mut w = vec![0.0; k];
            simplex_qp(&gram, &rhs, k, &mut w, Start::Vertex);
            let mut order = all.clone();
            order.sort_by(|&a, &b| w[b].total_cmp(&w[a]).then(a.cmp(&b)));
            let mut largest = order[..MAX_INFLUENCES].to_vec();
            largest.sort_unstable();
            let inf = weights_on(&seq, &world, k, i, &largest);
            plain_rule.push(inf);
        }
        // The weight step's own answer, the error it reports for it, and the plain rule's.
        let got = crate::solver::transforms::vertex_errors(&seq, &influences, &world, k);
        let plain = crate::solver::transforms::vertex_errors(&seq, &plain_rule, &world, k);
        let mut improved = 0;
        for i in 0..seq.vertices {
            let tol = 1e-9 * (1.0 + plain[i]);
            assert!(
                (got[i] - errors[i]).abs() < tol,
                "vertex {i}: reported {} for {}",
                errors[i],
                got[i]
            );
            assert!(
                got[i] <= plain[i] + tol,
                "vertex {i}: {} above the plain rule's {}",
                got[i],
                plain[i]
            );
            improved += (got[i] < plain[i] - tol) as usize;
        }
        assert!(improved > 0, "the exchange never found a better set");
    }

    #[test]
    fn the_weight_step_never_leaves_a_vertex_worse_than_its_current_bones() {
        // Each vertex starts on its best four bones of eight (by trying all 70 sets), with
        // their best weights; the QP over all eight spreads wider, and its cut alone can
        // miss that set.
        let (rest, frames) = crate::solver::synthetic::bending_cylinder(2, 9);
        let seq = Sequence::new(&rest, &frames).unwrap();
        let k = 8;
        let world = random_motions(seq.frame_count, k, 11);
        let mut best_sets = Vec::with_capacity(seq.vertices);
        for i in 0..seq.vertices {
            let x = |t: usize, b: usize| world[t * k + b].apply(seq.rest[i]);
            let mut best = (f64::INFINITY, Influences::default());
            for mask in 0u32..(1 << k) {
                if mask.count_ones() != MAX_INFLUENCES as u32 {
                    continue;
                }
                let set: Vec<usize> = (0..k).filter(|b| mask & (1 << b) != 0).collect();
                let inf = weights_on(&seq, &world, k, i, &set);
                let err: f64 = (0..seq.frame_count)
                    .map(|t| (inf.iter().map(|(b, wb)| wb * x(t, b as usize)).sum::<DVec3>() - seq.pos(t, i)).length_squared())
                    .sum();
                if err < best.0 {
                    best = (err, inf);
                }
            }
            best_sets.push(best.1);
        }
        let before = crate::solver::transforms::vertex_errors(&seq, &best_sets, &world, k);
        let mut influences = best_sets.clone();
        update(&seq, &world, k, &SolverConfig::default(), &mut influences);
        let after = crate::solver::transforms::vertex_errors(&seq, &influences, &world, k);
        for i in 0..seq.vertices {
            assert!(
                after[i] <= before[i] * (1.0 + 1e-9) + 1e-12,
                "vertex {i}: {} -> {}",
                before[i],
                after[i]
            );
        }
    }

    #[test]
    fn cross_terms_from_the_block_product_are_the_per_frame_sums() {
        let (rest, frames) = crate::solver::synthetic::bending_cylinder(2, 7);
        let seq = Sequence::new(&rest, &frames).unwrap();
        let k = 3;
        let world: Vec<Rigid> = (0..seq.frame_count * k)
            .map(|j| {
                let a = 0.3 * j as f64;
                Rigid::from_quat_trans(
                    DQuat::from_rotation_z(a) * DQuat::from_rotation_x(0.5 - a),
                    DVec3::new(a, -1.0, 0.2 * a),
                )
            })
            .collect();
        let motions = motion_matrix(&world, k, seq.frame_count);
        // A block that starts mid-mesh and is not a multiple of the kernel's tile.
        let (first, rows) = (5, 37);
        let mut block = Block::default();
        cross_terms(&seq, &motions, k, first, rows, &mut block);
        for r in 0..rows {
            let i = first + r;
            let p = seq.rest[i];
            for b in 0..k {
                let direct: f64 = (0..seq.frame_count).map(|t| world[t * k + b].apply(p).dot(seq.pos(t, i))).sum();
                let c = &block.cross[r * 4 * k + 4 * b..][..4];
                let from_block = p.x * c[0] + p.y * c[1] + p.z * c[2] + c[3];
                assert!(
                    (direct - from_block).abs() < 1e-9 * (1.0 + direct.abs()),
                    "vertex {i} bone {b}: {direct} vs {from_block}"
                );
            }
        }
    }

    #[test]
    fn the_pair_moments_among_influences_are_the_full_ones_on_the_pairs_that_share_a_vertex() {
        let (k, frames) = (5, 6);
        let world = random_motions(frames, k, 11);
        // Bones 0-1 and 1-2 share vertices, bone 3 has a vertex alone, bone 4 none.
        let pair = |a: u32, b: u32| Influences {
            bones: [a, b, 0, 0],
            weights: [0.5, 0.5, 0.0, 0.0],
        };
        let influences = [pair(0, 1), pair(1, 2), Influences::one_hot(3)];
        let full = PairMoments::new(&world, k, frames);
        let among = PairMoments::among_influences(&world, k, frames, &influences);
        let shared = [(0, 0), (0, 1), (1, 0), (1, 1), (1, 2), (2, 1), (2, 2), (3, 3)];
        for j in 0..k {
            for l in 0..k {
                let idx = j * k + l;
                if shared.contains(&(j, l)) {
                    // The same sums in the same order, so the same bits.
                    assert_eq!((among.a[idx], among.u[idx], among.s[idx]), (full.a[idx], full.u[idx], full.s[idx]));
                    assert!(full.a[idx] != DMat3::ZERO, "({j}, {l})");
                } else {
                    assert_eq!(
                        (among.a[idx], among.u[idx], among.s[idx]),
                        (DMat3::ZERO, DVec3::ZERO, 0.0),
                        "({j}, {l})"
                    );
                }
            }
        }
    }
}
