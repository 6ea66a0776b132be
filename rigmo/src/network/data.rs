//! Network inputs: normalised windows (frame 0's bounding box centred and scaled into the
//! unit cube, as the paper does), subdivision of small meshes and farthest point sampling
//! to the encoder size, neighbour tables (along the surface for meshes, `resample.rs`),
//! bone anchors, batching into tensors; and the procedural training data
//! (random articulated capsule figures with smooth skinning, joint and root motion, and a
//! little non-rigid wobble).

use super::Config;
use candle_core::{Device, Result, Tensor};

/// One prepared window: [T, N, 3] normalised points (frame-major), [N, J] neighbours
/// (nearest first, the point itself included), [K] anchor point indices.
#[derive(Clone, Debug)]
pub struct Window {
    pub frames: Vec<[f32; 3]>,
    pub points: usize,
    pub neighbors: Vec<u32>,
    pub anchors: Vec<u32>,
}

/// x_norm = (x − centre) · scale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Normalization {
    pub centre: [f64; 3],
    pub scale: f64,
}

impl Normalization {
    pub fn of(points: &[[f32; 3]]) -> Normalization {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in points {
            for c in 0..3 {
                lo[c] = lo[c].min(p[c] as f64);
                hi[c] = hi[c].max(p[c] as f64);
            }
        }
        let longest = (0..3).map(|c| hi[c] - lo[c]).fold(0.0, f64::max);
        Normalization {
            centre: [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, (lo[2] + hi[2]) / 2.0],
            scale: if longest > 0.0 { 1.0 / longest } else { 1.0 },
        }
    }

    pub fn apply(&self, p: [f32; 3]) -> [f32; 3] {
        [0, 1, 2].map(|c| ((p[c] as f64 - self.centre[c]) * self.scale) as f32)
    }
}

/// Farthest point sampling from point 0: `count` indices, deterministic.
pub fn farthest_points(points: &[[f32; 3]], count: usize) -> Vec<u32> {
    let n = points.len();
    if count >= n {
        return (0..n as u32).collect();
    }
    let d2 = |a: [f32; 3], b: [f32; 3]| (0..3).map(|c| (a[c] - b[c]) * (a[c] - b[c])).sum::<f32>();
    let mut chosen = vec![0u32];
    let mut dist: Vec<f32> = points.iter().map(|p| d2(*p, points[0])).collect();
    // A chosen point is never chosen again, even where the rest all share chosen
    // positions (seams, welded copies): then the lowest unchosen index goes next.
    dist[0] = f32::NEG_INFINITY;
    while chosen.len() < count {
        let (best, _) = dist
            .iter()
            .enumerate()
            .fold((0, f32::NEG_INFINITY), |acc, (i, &d)| if d > acc.1 { (i, d) } else { acc });
        chosen.push(best as u32);
        dist[best] = f32::NEG_INFINITY;
        for (i, p) in points.iter().enumerate() {
            dist[i] = dist[i].min(d2(*p, points[best]));
        }
    }
    chosen
}

/// [N, J] nearest neighbours (brute force; N is at most the encoder size).
pub fn nearest_neighbors(points: &[[f32; 3]], slots: usize) -> Vec<u32> {
    let n = points.len();
    let mut out = Vec::with_capacity(n * slots);
    let mut order: Vec<(f32, u32)> = Vec::with_capacity(n);
    for p in points {
        order.clear();
        order.extend(
            points
                .iter()
                .enumerate()
                .map(|(j, q)| ((0..3).map(|c| (p[c] - q[c]) * (p[c] - q[c])).sum::<f32>(), j as u32)),
        );
        order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for s in 0..slots {
            out.push(order[s.min(n - 1)].1);
        }
    }
    out
}

/// What connects a window's points, which decides the encoder's neighbourhoods.
#[derive(Clone, Copy, Debug)]
pub enum Surface<'a> {
    /// Unconnected points (the generated figures): nearest neighbours in 3D.
    Points,
    /// The input's triangles: meshes under the encoder size are subdivided first, and
    /// neighbours are nearest along the surface (paper §4). No triangles means `Points`.
    Mesh(&'a [[u32; 3]]),
}

/// Prepares a window from [T, N_full, 3] positions: normalisation from frame 0, (for a
/// small mesh) subdivision, farthest point sampling to `cfg.points`, neighbours and
/// `cfg.bones` anchors. Returns the window, the normalisation and the indices of the
/// sampled points in the (possibly subdivided) input.
pub fn prepare_window(frames: &[[f32; 3]], n_full: usize, surface: Surface, cfg: &Config) -> (Window, Normalization, Vec<u32>) {
    let triangles = match surface {
        Surface::Mesh(t) if !t.is_empty() => Some(t),
        _ => None,
    };
    let subdivided;
    let (frames, n_full, triangles) = match triangles {
        Some(t) if n_full < cfg.points => {
            subdivided = super::resample::subdivide_until(frames, n_full, t, cfg.points);
            (&subdivided.0[..], subdivided.1, Some(&subdivided.2[..]))
        }
        _ => (frames, n_full, triangles),
    };
    let t = frames.len() / n_full;
    let norm = Normalization::of(&frames[..n_full]);
    let rest: Vec<[f32; 3]> = frames[..n_full].iter().map(|p| norm.apply(*p)).collect();
    let picked = farthest_points(&rest, cfg.points);
    let n = picked.len();
    let mut out = Vec::with_capacity(t * n);
    for f in 0..t {
        out.extend(picked.iter().map(|&i| norm.apply(frames[f * n_full + i as usize])));
    }
    let sampled_rest = &out[..n];
    let neighbors = match triangles {
        Some(tris) => super::resample::geodesic_neighbors(&rest, tris, &picked, cfg.neighbors),
        None => nearest_neighbors(sampled_rest, cfg.neighbors),
    };
    let anchors = farthest_points(sampled_rest, cfg.bones.min(n));
    (
        Window {
            frames: out,
            points: n,
            neighbors,
            anchors,
        },
        norm,
        picked,
    )
}

/// Tensors for a batch of windows with the same point count and bone count.
pub struct Batch {
    /// [B, T, N, 3]
    pub frames: Tensor,
    /// Flat neighbour rows into [B·N] and into [B·(T−1)·N].
    pub neighbors_rig: Tensor,
    pub neighbors_motion: Tensor,
    /// Flat anchor rows into [B·N] and [B·(T−1)·N].
    pub anchors_rig: Tensor,
    pub anchors_motion: Tensor,
    /// [B, K, 3]
    pub anchor_xyz: Tensor,
    pub slots: usize,
}

pub fn batch(windows: &[Window], slots: usize, device: &Device) -> Result<Batch> {
    let b = windows.len();
    let n = windows[0].points;
    let t = windows[0].frames.len() / n;
    let k = windows[0].anchors.len();
    let steps = t - 1;
    let mut frames: Vec<f32> = Vec::with_capacity(b * t * n * 3);
    let mut nr = Vec::with_capacity(b * n * slots);
    let mut nm = Vec::with_capacity(b * steps * n * slots);
    let mut ar = Vec::with_capacity(b * k);
    let mut am = Vec::with_capacity(b * steps * k);
    let mut axyz = Vec::with_capacity(b * k * 3);
    for (bi, w) in windows.iter().enumerate() {
        assert_eq!(
            (w.points, w.frames.len() / w.points, w.anchors.len()),
            (n, t, k),
            "windows of one batch must match in size"
        );
        frames.extend(w.frames.iter().flatten());
        nr.extend(w.neighbors.iter().map(|&j| j + (bi * n) as u32));
        for s in 0..steps {
            let base = ((bi * steps + s) * n) as u32;
            nm.extend(w.neighbors.iter().map(|&j| j + base));
            am.extend(w.anchors.iter().map(|&a| a + base));
        }
        ar.extend(w.anchors.iter().map(|&a| a + (bi * n) as u32));
        for &a in &w.anchors {
            axyz.extend(w.frames[a as usize]);
        }
    }
    Ok(Batch {
        frames: Tensor::from_vec(frames, (b, t, n, 3), device)?,
        neighbors_rig: Tensor::from_vec(nr, b * n * slots, device)?,
        neighbors_motion: Tensor::from_vec(nm, b * steps * n * slots, device)?,
        anchors_rig: Tensor::from_vec(ar, b * k, device)?,
        anchors_motion: Tensor::from_vec(am, b * steps * k, device)?,
        anchor_xyz: Tensor::from_vec(axyz, (b, k, 3), device)?,
        slots,
    })
}

/// SplitMix64: small, seedable, and the same on every platform.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed ^ 0x9e37_79b9_7f4a_7c15)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
    /// Standard normal (Box-Muller).
    pub fn gaussian(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// A tensor of standard normal values, from this generator (so seeds reproduce).
    pub fn normal_like(&mut self, like: &candle_core::Tensor) -> candle_core::Result<candle_core::Tensor> {
        let n = like.elem_count();
        let v: Vec<f32> = (0..n).map(|_| self.gaussian() as f32).collect();
        candle_core::Tensor::from_vec(v, like.shape(), like.device())
    }

    pub fn unit_vector(&mut self) -> glam::DVec3 {
        loop {
            let v = glam::DVec3::new(self.range(-1.0, 1.0), self.range(-1.0, 1.0), self.range(-1.0, 1.0));
            let l = v.length();
            if l > 1e-3 && l <= 1.0 {
                return v / l;
            }
        }
    }
}

/// Most capsules of a generated figure by default ([`generate_sequence`]): the shipped
/// weights were trained on figures of 2-8.
pub const DEFAULT_MAX_PARTS: usize = 8;

/// Most capsules a generated figure may have: at the `cpu` config's 256 points, four
/// surface samples per capsule, below which a part is no longer a shape.
pub const MAX_PARTS_LIMIT: usize = 64;

/// A random articulated figure animated over `frames` frames: [T, N, 3] frame-major.
/// A kinematic tree of 2-[`DEFAULT_MAX_PARTS`] capsules (random lengths, radii,
/// branching), points sampled on their surfaces, smooth skinning by distance to each
/// segment, sinusoidal joint rotations, root rotation and drift, and a small per-point
/// wobble.
pub fn generate_sequence(rng: &mut Rng, points: usize, frames: usize) -> Vec<[f32; 3]> {
    generate_sequence_at(rng, points, frames, 1.0, DEFAULT_MAX_PARTS)
}

/// As [`generate_sequence`], with the motion's clock scaled by `tempo` and 2-`max_parts`
/// capsules (at least 2). At a tempo of 1 the window spans 0.5-3 cycles of each joint;
/// real 30 fps captures move far less per frame, so the Motion-DiT trains on a spread of
/// tempos. Characters have more parts than eight; figures of up to 24 were tried as
/// training data and gave no better solver start (the model card, session 24).
pub fn generate_sequence_at(rng: &mut Rng, points: usize, frames: usize, tempo: f64, max_parts: usize) -> Vec<[f32; 3]> {
    use glam::{DQuat, DVec3};
    let bones = 2 + (rng.uniform() * (max_parts.max(2) - 1) as f64) as usize;
    let mut start = vec![DVec3::ZERO; bones];
    let mut end = vec![DVec3::ZERO; bones];
    let mut parent = vec![usize::MAX; bones];
    let mut radius = vec![0.0; bones];
    for b in 0..bones {
        if b > 0 {
            parent[b] = (rng.uniform() * b as f64) as usize;
            start[b] = end[parent[b]];
        }
        end[b] = start[b] + rng.unit_vector() * rng.range(0.2, 0.6);
        radius[b] = rng.range(0.04, 0.12);
    }
    // Surface samples, proportional to each capsule's length.
    let lengths: Vec<f64> = (0..bones).map(|b| (end[b] - start[b]).length()).collect();
    let total: f64 = lengths.iter().sum();
    let mut rest = Vec::with_capacity(points);
    for i in 0..points {
        let mut pick = rng.uniform() * total;
        let mut b = 0;
        while b + 1 < bones && pick > lengths[b] {
            pick -= lengths[b];
            b += 1;
        }
        let axis = (end[b] - start[b]).normalize();
        let u = axis.any_orthonormal_vector();
        let v = axis.cross(u);
        let along = rng.range(-0.1, 1.1);
        let theta = rng.range(0.0, std::f64::consts::TAU);
        let _ = i;
        rest.push(start[b] + (end[b] - start[b]) * along + (u * theta.cos() + v * theta.sin()) * radius[b]);
    }
    // Smooth weights by distance to each segment.
    let seg_dist = |p: DVec3, b: usize| {
        let d = end[b] - start[b];
        let s = ((p - start[b]).dot(d) / d.length_squared()).clamp(0.0, 1.0);
        (p - (start[b] + d * s)).length()
    };
    let weights: Vec<Vec<f64>> = rest
        .iter()
        .map(|p| {
            let mut w: Vec<f64> = (0..bones)
                .map(|b| (-(seg_dist(*p, b) / (radius[b] * 1.5)).powi(2)).exp() + 1e-12)
                .collect();
            let s: f64 = w.iter().sum();
            w.iter_mut().for_each(|x| *x /= s);
            w
        })
        .collect();
    // Motion.
    let axes: Vec<DVec3> = (0..bones).map(|_| rng.unit_vector()).collect();
    let amp: Vec<f64> = (0..bones).map(|_| rng.range(0.1, 1.2)).collect();
    let freq: Vec<f64> = (0..bones).map(|_| rng.range(0.5, 3.0)).collect();
    let phase: Vec<f64> = (0..bones).map(|_| rng.range(0.0, std::f64::consts::TAU)).collect();
    let root_axis = rng.unit_vector();
    let root_amp = rng.range(0.0, 0.8);
    let drift = rng.unit_vector() * rng.range(0.0, 0.5);
    let wobble = rng.range(0.0, 0.01);
    let mut out = Vec::with_capacity(points * frames);
    for f in 0..frames {
        let time = tempo * f as f64 / frames.max(2) as f64;
        // Forward kinematics: each bone rotates about its start joint.
        let mut world: Vec<(DQuat, DVec3)> = vec![(DQuat::IDENTITY, DVec3::ZERO); bones];
        for b in 0..bones {
            let local = DQuat::from_axis_angle(
                axes[b],
                amp[b] * (freq[b] * time * std::f64::consts::TAU + phase[b]).sin() - amp[b] * phase[b].sin(),
            );
            let (pr, pt) = if parent[b] == usize::MAX {
                (DQuat::from_axis_angle(root_axis, root_amp * time), drift * time)
            } else {
                world[parent[b]]
            };
            // x ↦ pr·(local·(x − s) + s) + pt
            let rot = pr * local;
            let trans = pr * (start[b] - local * start[b]) + pt;
            world[b] = (rot, trans);
        }
        for (i, p) in rest.iter().enumerate() {
            let mut acc = DVec3::ZERO;
            for b in 0..bones {
                acc += weights[i][b] * (world[b].0 * *p + world[b].1);
            }
            let w = DVec3::new(
                (i as f64 * 0.37 + time * 9.0).sin(),
                (i as f64 * 0.73 + time * 7.0).cos(),
                (i as f64 * 0.11 + time * 5.0).sin(),
            );
            acc += w * wobble;
            out.push([acc.x as f32, acc.y as f32, acc.z as f32]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn farthest_points_spread_first_and_never_repeat_where_positions_coincide() {
        // Six distinct positions, four of them with copies (as at welded seams).
        let distinct = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [1.0, 1.0, 0.0],
            [0.5, 0.5, 0.5],
        ];
        let points: Vec<[f32; 3]> = distinct.iter().chain(distinct[..4].iter()).copied().collect();
        let picked = farthest_points(&points, 9);
        let mut unique = picked.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), 9, "{picked:?}");
        // Every distinct position is taken before any copy.
        let first: Vec<[f32; 3]> = picked[..6].iter().map(|&i| points[i as usize]).collect();
        assert!(distinct.iter().all(|p| first.contains(p)), "{picked:?}");
    }

    #[test]
    fn the_default_part_count_draws_the_figures_the_shipped_weights_were_trained_on() {
        // A checksum of six figures from seed 11, taken before the part count became a
        // parameter: `rigmo train` without --max-parts must draw the same figures, or the
        // model card's commands would no longer reproduce its weights.
        let mut rng = Rng::new(11);
        let (mut sum, mut weighted) = (0.0f64, 0.0f64);
        for _ in 0..6 {
            let figure = generate_sequence_at(&mut rng, 64, 4, 1.0, DEFAULT_MAX_PARTS);
            for (i, p) in figure.iter().enumerate() {
                sum += p[0] as f64 + 2.0 * p[1] as f64 + 3.0 * p[2] as f64;
                weighted += (i % 7) as f64 * p[0] as f64;
            }
        }
        assert!((sum - 5.571884764e1).abs() < 1e-4, "{sum:.9e}");
        assert!((weighted + 3.525231722e2).abs() < 1e-4, "{weighted:.9e}");
        // More parts draw other figures from the same seed.
        let mut a = Rng::new(11);
        let mut b = Rng::new(11);
        assert_ne!(
            generate_sequence_at(&mut a, 64, 4, 1.0, 24),
            generate_sequence_at(&mut b, 64, 4, 1.0, DEFAULT_MAX_PARTS)
        );
    }
}
