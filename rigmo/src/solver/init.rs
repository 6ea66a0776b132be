//! Initialisation by motion-aware clustering: vertices are grouped by which rigid motion
//! explains their trajectory (Lloyd iterations where a cluster's "centre" is its per-frame
//! rigid transform), and clusters grow by splitting the worst-fit one (LBG-style), so the
//! bone count climbs to K instead of collapsing.

use super::{Progress, Sequence};
use crate::math::{ProcrustesSums, Rigid};
use glam::DVec3;
use rayon::prelude::*;
use std::cmp::Ordering;

const LLOYD_ITERATIONS: usize = 12;

/// Cluster label per vertex, labels 0..K' with K' ≤ `k`.
pub fn cluster(seq: &Sequence, samples: &[usize], k: usize, seed: u64, progress: &mut dyn FnMut(Progress)) -> Vec<u32> {
    cluster_from(seq, samples, vec![0; seq.vertices], 1, k, seed, progress)
}

/// As [`cluster`], starting from a partition `labels` into `kc` parts (for example each
/// vertex's strongest bone under the RigMo network's weights) instead of one part: Lloyd
/// iterations move vertices to the part whose motion explains them, and splitting tops the
/// count back up to `k` where parts emptied.
pub fn cluster_from(
    seq: &Sequence,
    samples: &[usize],
    mut labels: Vec<u32>,
    mut kc: usize,
    k: usize,
    seed: u64,
    progress: &mut dyn FnMut(Progress),
) -> Vec<u32> {
    let n = seq.vertices;
    let s = samples.len();
    let diag = seq.diagonal();
    // A cluster whose RMS residual is below 1e-6 of the diagonal is already exact.
    let exact = (1e-6 * diag).powi(2) * s as f64;
    let mut round = 0u64;
    loop {
        progress(Progress::Clustering { clusters: kc, target: k });
        let motions;
        (kc, motions) = lloyd(seq, samples, &mut labels, kc);
        if kc >= k {
            break;
        }
        let errors = vertex_errors(seq, samples, &motions, kc, &labels);
        let mut cluster_err = vec![0.0; kc];
        let mut size = vec![0usize; kc];
        for i in 0..n {
            cluster_err[labels[i] as usize] += errors[i];
            size[labels[i] as usize] += 1;
        }
        let mut order: Vec<usize> = (0..kc).collect();
        order.sort_by(|&a, &b| {
            cluster_err[b]
                .partial_cmp(&cluster_err[a])
                .unwrap_or(Ordering::Equal)
                .then(a.cmp(&b))
        });
        let target = (2 * kc).min(k);
        let mut next = kc;
        for c in order {
            if next >= target {
                break;
            }
            if size[c] < 2 || cluster_err[c] <= exact * size[c] as f64 {
                continue;
            }
            split(
                seq,
                &errors,
                &mut labels,
                c as u32,
                next as u32,
                derived_seed(seed, STEP_SALT, round),
            );
            next += 1;
        }
        round += 1;
        if next == kc {
            break;
        }
        kc = next;
    }
    labels
}

/// Lloyd iterations from `labels` over `kc` clusters: each vertex moves to the cluster whose
/// rigid motion best explains its trajectory, until nothing moves. Empty clusters are
/// dropped and labels renumbered. Returns the cluster count and the motions [S, Kc].
pub fn lloyd(seq: &Sequence, samples: &[usize], labels: &mut [u32], kc: usize) -> (usize, Vec<Rigid>) {
    let mut kc = compact(labels, kc);
    let mut motions = fit(seq, samples, labels, kc);
    for _ in 0..LLOYD_ITERATIONS {
        let changed = reassign(seq, samples, &motions, kc, labels);
        kc = compact(labels, kc);
        motions = fit(seq, samples, labels, kc);
        if changed == 0 {
            break;
        }
    }
    (kc, motions)
}

/// Keeps the `keep` largest parts of a partition into `kc` (of equal sizes, the lower
/// label) and gives every vertex of the others to the kept part whose rest-pose centroid
/// is nearest; Lloyd iterations afterwards move it on where another part's motion fits it
/// better. Leaves labels 0..keep in the kept parts' order.
pub fn merge_smallest(rest: &[DVec3], labels: &mut [u32], kc: usize, keep: usize) {
    if kc <= keep || keep == 0 {
        return;
    }
    let mut size = vec![0usize; kc];
    let mut sum = vec![DVec3::ZERO; kc];
    for (p, &l) in rest.iter().zip(labels.iter()) {
        size[l as usize] += 1;
        sum[l as usize] += *p;
    }
    let mut order: Vec<usize> = (0..kc).collect();
    order.sort_by(|&a, &b| size[b].cmp(&size[a]).then(a.cmp(&b)));
    let mut kept: Vec<usize> = order[..keep].to_vec();
    kept.sort_unstable();
    let mut new_label = vec![u32::MAX; kc];
    for (j, &c) in kept.iter().enumerate() {
        new_label[c] = j as u32;
    }
    let centroid: Vec<DVec3> = kept.iter().map(|&c| sum[c] / size[c].max(1) as f64).collect();
    for (p, l) in rest.iter().zip(labels.iter_mut()) {
        *l = match new_label[*l as usize] {
            u32::MAX => nearest_point(&centroid, *p) as u32,
            j => j,
        };
    }
}

/// Index of the point of `points` nearest to `p` (of equal ones, the first; 0 for none).
pub(crate) fn nearest_point(points: &[DVec3], p: DVec3) -> usize {
    (0..points.len())
        .min_by(|&a, &b| {
            points[a]
                .distance_squared(p)
                .total_cmp(&points[b].distance_squared(p))
                .then(a.cmp(&b))
        })
        .unwrap_or(0)
}

/// Per-cluster rigid motion at each sampled frame: [S, Kc].
fn fit(seq: &Sequence, samples: &[usize], labels: &[u32], kc: usize) -> Vec<Rigid> {
    samples
        .par_iter()
        .flat_map_iter(|&t| {
            let mut sums = vec![ProcrustesSums::default(); kc];
            for (i, &l) in labels.iter().enumerate() {
                sums[l as usize].add(1.0, seq.rest[i], seq.pos(t, i));
            }
            sums.into_iter()
                .map(|s| s.solve(&glam::DMat3::IDENTITY).unwrap_or_default())
                .collect::<Vec<_>>()
        })
        .collect()
}

fn trajectory_error(seq: &Sequence, samples: &[usize], motions: &[Rigid], kc: usize, c: usize, i: usize) -> f64 {
    let p = seq.rest[i];
    let mut e = 0.0;
    for (j, &t) in samples.iter().enumerate() {
        e += (motions[j * kc + c].apply(p) - seq.pos(t, i)).length_squared();
    }
    e
}

fn vertex_errors(seq: &Sequence, samples: &[usize], motions: &[Rigid], kc: usize, labels: &[u32]) -> Vec<f64> {
    (0..seq.vertices)
        .into_par_iter()
        .map(|i| trajectory_error(seq, samples, motions, kc, labels[i] as usize, i))
        .collect()
}

/// The clusters' motions at the sampled frames, laid out so that ranking the clusters for
/// one vertex is a contiguous dot product per cluster: Σ_s |R_s p + t_s − v_s|² equals
/// `S|p|² + Σ_s |v_s|² + 2 p·u + τ − 2 Σ_s (R_s : v_s pᵀ + t_s·v_s)` with
/// `u = Σ_s R_sᵀ t_s`, `τ = Σ_s |t_s|²`, and only the last three terms depend on the
/// cluster. The expanded form can cancel badly, so it only ranks; whether a vertex moves
/// is decided on [`trajectory_error`].
struct PackedMotions {
    /// [Kc, S·12]: per sample, R row-major then t.
    packed: Vec<f64>,
    u: Vec<DVec3>,
    tau: Vec<f64>,
    stride: usize,
}

impl PackedMotions {
    fn new(motions: &[Rigid], kc: usize, s: usize) -> Self {
        let stride = 12 * s;
        let mut m = PackedMotions {
            packed: Vec::with_capacity(kc * stride),
            u: vec![DVec3::ZERO; kc],
            tau: vec![0.0; kc],
            stride,
        };
        for c in 0..kc {
            for j in 0..s {
                let r = &motions[j * kc + c];
                let rows = r.rot.transpose();
                for row in [rows.x_axis, rows.y_axis, rows.z_axis] {
                    m.packed.extend_from_slice(&[row.x, row.y, row.z]);
                }
                m.packed.extend_from_slice(&[r.trans.x, r.trans.y, r.trans.z]);
                m.u[c] += rows * r.trans;
                m.tau[c] += r.trans.length_squared();
            }
        }
        m
    }

    /// Appends the vertex's sampled trajectory against its rest point `p` to `out`: per
    /// sample, v pᵀ (row-major) then v.
    fn pack_trajectory(seq: &Sequence, samples: &[usize], i: usize, out: &mut Vec<f64>) {
        let p = seq.rest[i];
        for &t in samples {
            let v = seq.pos(t, i);
            for a in [v.x, v.y, v.z] {
                out.extend_from_slice(&[a * p.x, a * p.y, a * p.z]);
            }
            out.extend_from_slice(&[v.x, v.y, v.z]);
        }
    }

    /// Writes the cluster-dependent part of every cluster's trajectory error into
    /// `scores` ([rows, Kc]) for the vertices `first..first+rows`, the dot products from one
    /// matrix product of their packed trajectories ([rows, 12S], built in `traj`) with the
    /// packed motions.
    fn rank_scores(&self, seq: &Sequence, samples: &[usize], first: usize, rows: usize, traj: &mut Vec<f64>, scores: &mut Vec<f64>) {
        let kc = self.u.len();
        let width = self.stride;
        traj.clear();
        for i in first..first + rows {
            Self::pack_trajectory(seq, samples, i, traj);
        }
        super::block_product(scores, traj, &self.packed, rows, width, kc, true);
        for (r, row) in scores.chunks_exact_mut(kc).enumerate() {
            let p = seq.rest[first + r];
            for (c, score) in row.iter_mut().enumerate() {
                *score = 2.0 * p.dot(self.u[c]) + self.tau[c] - 2.0 * *score;
            }
        }
    }
}

/// Vertices per ranking product: a function of the sample count only, so the result does
/// not depend on the thread count.
fn rank_block_rows(samples: usize) -> usize {
    (131_072 / (12 * samples).max(1)).clamp(16, 256)
}

/// `per_vertex(i, scores)` for every vertex i, where `scores` [Kc] ranks the clusters'
/// motions for it ([`PackedMotions::rank_scores`]), computed block by block in parallel
/// (fixed blocks, so the result does not depend on the thread count).
fn map_ranked<T: Send>(
    seq: &Sequence,
    samples: &[usize],
    motions: &[Rigid],
    kc: usize,
    per_vertex: impl Fn(usize, &[f64]) -> T + Sync,
) -> Vec<T> {
    let packed = PackedMotions::new(motions, kc, samples.len());
    let rows = rank_block_rows(samples.len());
    let blocks: Vec<usize> = (0..seq.vertices.div_ceil(rows)).collect();
    blocks
        .par_iter()
        .map_init(
            || (Vec::new(), Vec::new()),
            |(traj, scores), &block| {
                let first = block * rows;
                let count = rows.min(seq.vertices - first);
                packed.rank_scores(seq, samples, first, count, traj, scores);
                (0..count)
                    .map(|r| per_vertex(first + r, &scores[r * kc..(r + 1) * kc]))
                    .collect::<Vec<T>>()
            },
        )
        .flatten()
        .collect()
}

/// Moves each vertex to the cluster whose motion fits it best; a vertex only moves when
/// the gain is real, so clusters with identical motion keep their members. Returns how
/// many moved.
fn reassign(seq: &Sequence, samples: &[usize], motions: &[Rigid], kc: usize, labels: &mut [u32]) -> usize {
    let current: &[u32] = labels;
    let moves = map_ranked(seq, samples, motions, kc, |i, scores| {
        let own = current[i] as usize;
        let mut best = (f64::INFINITY, own);
        for (c, &score) in scores.iter().enumerate() {
            if score < best.0 {
                best = (score, c);
            }
        }
        if best.1 == own {
            return None;
        }
        let own_err = trajectory_error(seq, samples, motions, kc, own, i);
        let e = trajectory_error(seq, samples, motions, kc, best.1, i);
        (e < own_err * (1.0 - 1e-9)).then_some(best.1 as u32)
    });
    let mut moved = 0;
    for (label, to) in labels.iter_mut().zip(moves) {
        if let Some(to) = to {
            *label = to;
            moved += 1;
        }
    }
    moved
}

/// For each vertex, the cluster other than its own whose motion fits it best, and its
/// trajectory error under that motion (`u32::MAX` and infinity where there is no other).
fn runner_up(seq: &Sequence, samples: &[usize], motions: &[Rigid], kc: usize, labels: &[u32]) -> Vec<(u32, f64)> {
    map_ranked(seq, samples, motions, kc, |i, scores| {
        let own = labels[i];
        let mut best = (f64::INFINITY, u32::MAX);
        for (c, &score) in scores.iter().enumerate() {
            if c as u32 != own && score < best.0 {
                best = (score, c as u32);
            }
        }
        match best.1 {
            u32::MAX => (u32::MAX, f64::INFINITY),
            c => (c, trajectory_error(seq, samples, motions, kc, c as usize, i)),
        }
    })
}

/// Merge-and-split exchanges tried on one partition at most.
const EXCHANGE_TRIALS: usize = 16;

/// Local search over a partition (labels 0..K'): the part whose vertices the other parts'
/// motions explain at the least added error is dissolved into them, and the worst-fit part
/// is split in its place; the exchange is kept when the partition, after Lloyd iterations,
/// fits the sampled frames better, and the search stops at the first that does not.
/// Lloyd iterations never merge parts that move alike (a vertex only moves for a real
/// gain), so a partition drawn from the rest shape (the RigMo network's bones) can spend
/// several parts on one rigid piece while another piece is left with one part.
pub fn exchange_parts(seq: &Sequence, samples: &[usize], mut labels: Vec<u32>, seed: u64) -> Vec<u32> {
    let kc = labels.iter().copied().max().map_or(0, |m| m as usize + 1);
    if kc < 3 {
        return labels;
    }
    let n = seq.vertices;
    let diag = seq.diagonal();
    let exact = (1e-6 * diag).powi(2) * samples.len() as f64;
    let (mut kc_now, mut motions) = lloyd(seq, samples, &mut labels, kc);
    let mut errors = vertex_errors(seq, samples, &motions, kc_now, &labels);
    let mut total: f64 = errors.iter().sum();
    for trial in 0..EXCHANGE_TRIALS {
        if kc_now < 3 || total <= exact * n as f64 {
            break;
        }
        let others = runner_up(seq, samples, &motions, kc_now, &labels);
        let mut dissolve_cost = vec![0.0; kc_now];
        let mut part_err = vec![0.0; kc_now];
        let mut size = vec![0usize; kc_now];
        for i in 0..n {
            let c = labels[i] as usize;
            dissolve_cost[c] += others[i].1 - errors[i];
            part_err[c] += errors[i];
            size[c] += 1;
        }
        let cheapest = (0..kc_now)
            .min_by(|&a, &b| dissolve_cost[a].total_cmp(&dissolve_cost[b]).then(a.cmp(&b)))
            .expect("kc >= 3");
        let worst = (0..kc_now)
            .filter(|&c| c != cheapest && size[c] >= 2 && part_err[c] > exact * size[c] as f64)
            .max_by(|&a, &b| part_err[a].total_cmp(&part_err[b]).then(b.cmp(&a)));
        // A split wins back at most the error its part holds, so an exchange whose
        // dissolving costs more cannot pay.
        let Some(worst) = worst.filter(|&c| part_err[c] > dissolve_cost[cheapest]) else {
            break;
        };
        let mut trial_labels = labels.clone();
        for i in 0..n {
            if labels[i] as usize == cheapest {
                trial_labels[i] = others[i].0;
            }
        }
        split(
            seq,
            &errors,
            &mut trial_labels,
            worst as u32,
            cheapest as u32,
            derived_seed(seed, STEP_SALT, trial as u64),
        );
        let (trial_kc, trial_motions) = lloyd(seq, samples, &mut trial_labels, kc_now);
        let trial_errors = vertex_errors(seq, samples, &trial_motions, trial_kc, &trial_labels);
        let trial_total: f64 = trial_errors.iter().sum();
        if trial_kc < kc_now || !(trial_total < total * (1.0 - 1e-6)) {
            break;
        }
        (labels, kc_now, motions, errors, total) = (trial_labels, trial_kc, trial_motions, trial_errors, trial_total);
    }
    labels
}

/// Renumbers labels to 0..K' after clusters emptied, keeping their order.
fn compact(labels: &mut [u32], kc: usize) -> usize {
    let mut used = vec![false; kc];
    for &l in labels.iter() {
        used[l as usize] = true;
    }
    let mut remap = vec![0u32; kc];
    let mut next = 0u32;
    for c in 0..kc {
        if used[c] {
            remap[c] = next;
            next += 1;
        }
    }
    for l in labels.iter_mut() {
        *l = remap[*l as usize];
    }
    next as usize
}

/// Splits cluster `c`: the half of its vertices nearest (in the rest pose) to one of its
/// worst-fit vertices becomes cluster `new`.
fn split(seq: &Sequence, errors: &[f64], labels: &mut [u32], c: u32, new: u32, seed: u64) {
    let mut members: Vec<usize> = (0..labels.len()).filter(|&i| labels[i] == c).collect();
    members.sort_by(|&a, &b| errors[b].partial_cmp(&errors[a]).unwrap_or(Ordering::Equal).then(a.cmp(&b)));
    // Seed 0 takes the worst vertex; other seeds pick among the few worst.
    let pick = if seed == 0 {
        0
    } else {
        (splitmix(seed) % members.len().min(8) as u64) as usize
    };
    let anchor = seq.rest[members[pick]];
    let mut by_distance: Vec<(f64, usize)> = members.iter().map(|&i| ((seq.rest[i] - anchor).length_squared(), i)).collect();
    let half = by_distance.len() / 2;
    by_distance.select_nth_unstable_by(half.max(1) - 1, |a, b| {
        a.0.partial_cmp(&b.0).unwrap_or(Ordering::Equal).then(a.1.cmp(&b.1))
    });
    for &(_, i) in &by_distance[..half.max(1)] {
        labels[i] = new;
    }
}

/// Told apart by [`derived_seed`]: the seeds of a solve's restarts, those of the steps
/// (split rounds, exchange trials) within one clustering, and those of a large mesh's
/// coarse searches ([`coarse_seed`]).
const RESTART_SALT: u64 = 0x5EED_0000_0000_0001;
const STEP_SALT: u64 = 0x5EED_0000_0000_0002;
const COARSE_SALT: u64 = 0x5EED_0000_0000_0003;

/// The seed of restart `restart` of a solve whose seed is `seed` ([`super::SolverConfig::seed`]):
/// `seed` itself for the first, a hash of both for the others.
pub fn restart_seed(seed: u64, restart: usize) -> u64 {
    derived_seed(seed, RESTART_SALT, restart as u64)
}

/// The seed of coarse search `index` ([`super::SolverConfig::coarse_tries`]) of a solve
/// whose seed is `seed`: `seed` itself for the first, a hash of both for the others, so
/// that they do not repeat the searches of whole tries with seeds `seed + 1`, ....
pub fn coarse_seed(seed: u64, index: usize) -> u64 {
    derived_seed(seed, COARSE_SALT, index as u64)
}

/// `seed` for index 0, otherwise a hash of seed, salt and index. Sums (`seed + index`, as
/// before v0.12.0) made restart r of seed s restart 0 of seed s + r, and round q + 1 of
/// one restart split with the seed of round q of the next: nearby seeds shared starts,
/// and of seeds 0-3, two or more ended at the same rig on dolphin_md2, morphsphere and
/// sydney_md2 (session-21 note on issue 6).
fn derived_seed(seed: u64, salt: u64, index: u64) -> u64 {
    if index == 0 {
        seed
    } else {
        // The salt is hashed first: salt ^ index alone would repeat across salts that
        // differ in the low bits.
        splitmix(seed ^ splitmix(splitmix(salt) ^ index))
    }
}

fn splitmix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;

    /// Four rigid blocks of 27 points, each with its own motion: [T·N] positions.
    fn four_blocks(frames: usize) -> (Vec<DVec3>, Vec<[f32; 3]>) {
        let mut rest = Vec::new();
        for b in 0..4 {
            for (x, y, z) in (0..27).map(|j| (j % 3, (j / 3) % 3, j / 9)) {
                rest.push(DVec3::new(4.0 * b as f64 + x as f64, y as f64, z as f64));
            }
        }
        let mut out = Vec::new();
        for t in 0..frames {
            for (i, p) in rest.iter().enumerate() {
                let b = (i / 27) as f64;
                let a = 0.1 * t as f64 * (b + 1.0);
                let m = Rigid::from_quat_trans(
                    DQuat::from_euler(glam::EulerRot::XYZ, a, 0.5 * a * (b - 1.5), 0.3 * a),
                    DVec3::new(a.sin() * b, a.cos() - 1.0, 0.2 * a * b),
                );
                let q = m.apply(*p);
                out.push([q.x as f32, q.y as f32, q.z as f32]);
            }
        }
        (rest, out)
    }

    #[test]
    fn exchange_moves_a_part_from_a_split_block_to_two_merged_ones() {
        let (rest, frames) = four_blocks(12);
        let seq = Sequence::new(&rest, &frames).unwrap();
        let samples: Vec<usize> = (0..seq.frame_count).collect();
        // Block 0 in two parts, block 1 in one, blocks 2 and 3 sharing one: no exchange
        // of single vertices (Lloyd) can fix that, one merge and one split can.
        let labels: Vec<u32> = (0..seq.vertices)
            .map(|i| match i / 27 {
                0 => (i % 2) as u32,
                1 => 2,
                _ => 3,
            })
            .collect();
        let total = |labels: &[u32]| {
            let motions = fit(&seq, &samples, labels, 4);
            vertex_errors(&seq, &samples, &motions, 4, labels).iter().sum::<f64>()
        };
        let before = total(&labels);
        let after_labels = exchange_parts(&seq, &samples, labels, 0);
        let after = total(&after_labels);
        assert!(before > 1.0, "the start must be a poor fit: {before}");
        assert!(after < 1e-8 * before, "{before} -> {after}");
        for b in 0..4 {
            let block = &after_labels[27 * b..27 * (b + 1)];
            assert!(block.iter().all(|&l| l == block[0]), "block {b}: {block:?}");
        }
        let mut firsts: Vec<u32> = (0..4).map(|b| after_labels[27 * b]).collect();
        firsts.sort_unstable();
        firsts.dedup();
        assert_eq!(firsts.len(), 4, "{after_labels:?}");
    }

    #[test]
    fn solves_with_nearby_seeds_share_no_split_seed() {
        // Every split seed of restarts 0-2 and rounds 0-9 of solves with seeds 0-15: with
        // sums, seed 1's second restart repeated seed 2's first, round for round.
        let mut seen = std::collections::HashMap::new();
        for seed in 0..16u64 {
            for restart in 0..3 {
                for round in 0..10u64 {
                    let used = derived_seed(restart_seed(seed, restart), STEP_SALT, round);
                    if let Some(before) = seen.insert(used, (seed, restart, round)) {
                        panic!("seed {seed} restart {restart} round {round} repeats {before:?}");
                    }
                }
            }
        }
        // The first restart's first split keeps the solve's own seed (seed 0: the worst vertex).
        assert_eq!(derived_seed(restart_seed(0, 0), STEP_SALT, 0), 0);
    }

    #[test]
    fn exchange_keeps_an_exact_partition() {
        let (rest, frames) = four_blocks(12);
        let seq = Sequence::new(&rest, &frames).unwrap();
        let samples: Vec<usize> = (0..seq.frame_count).collect();
        let labels: Vec<u32> = (0..seq.vertices).map(|i| (i / 27) as u32).collect();
        assert_eq!(exchange_parts(&seq, &samples, labels.clone(), 0), labels);
    }

    #[test]
    fn packed_ranking_differs_from_the_trajectory_error_by_a_per_vertex_constant() {
        let (rest, frames) = super::super::synthetic::bending_cylinder(3, 12);
        let seq = Sequence::new(&rest, &frames).unwrap();
        let samples: Vec<usize> = (0..seq.frame_count).step_by(2).collect();
        let kc = 3;
        // Arbitrary motions per (sample, cluster), far from identity.
        let motions: Vec<Rigid> = (0..samples.len() * kc)
            .map(|j| {
                let a = 0.3 * j as f64;
                Rigid::from_quat_trans(
                    DQuat::from_euler(glam::EulerRot::XYZ, a.sin(), 0.7 * a.cos(), 0.2 * a),
                    DVec3::new(a.cos(), 2.0 * a.sin(), 0.5 - 0.1 * a),
                )
            })
            .collect();
        let packed = PackedMotions::new(&motions, kc, samples.len());
        // A block that starts mid-mesh and is not a multiple of the kernel's tile.
        let (first, rows) = (5, 37);
        let (mut traj, mut scores) = (Vec::new(), Vec::new());
        packed.rank_scores(&seq, &samples, first, rows, &mut traj, &mut scores);
        for r in 0..rows {
            let i = first + r;
            let offsets: Vec<f64> = (0..kc)
                .map(|c| trajectory_error(&seq, &samples, &motions, kc, c, i) - scores[r * kc + c])
                .collect();
            let scale = (0..kc)
                .map(|c| trajectory_error(&seq, &samples, &motions, kc, c, i))
                .fold(1.0, f64::max);
            for c in 1..kc {
                assert!((offsets[c] - offsets[0]).abs() < 1e-9 * scale, "vertex {i}: offsets {offsets:?}");
            }
        }
    }
}
