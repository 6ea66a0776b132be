//! Linear blend skinning and the weight helpers every path shares (solver, network,
//! writers). Index letters: i = vertex, k = bone, t = frame.

use crate::math::Rigid;
use glam::DVec3;

/// Influence slots per vertex: what glTF's `JOINTS_0`/`WEIGHTS_0` and the paper's
/// top-K_s sparsification hold.
pub const MAX_INFLUENCES: usize = 4;

/// Up to four (bone, weight) pairs of one vertex. Unused slots hold bone 0 and weight 0.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Influences {
    pub bones: [u32; MAX_INFLUENCES],
    pub weights: [f64; MAX_INFLUENCES],
}

/// The bone with the largest weight (of equal ones, the later slot; bone 0 for none).
pub fn strongest_bone(influences: &Influences) -> u32 {
    influences.iter().max_by(|a, b| a.1.total_cmp(&b.1)).map_or(0, |(b, _)| b)
}

impl Influences {
    pub fn one_hot(bone: u32) -> Self {
        let mut inf = Influences::default();
        inf.bones[0] = bone;
        inf.weights[0] = 1.0;
        inf
    }

    /// Non-zero slots.
    pub fn iter(&self) -> impl Iterator<Item = (u32, f64)> + '_ {
        self.bones
            .iter()
            .copied()
            .zip(self.weights.iter().copied())
            .filter(|(_, w)| *w > 0.0)
    }

    pub fn count(&self) -> usize {
        self.weights.iter().filter(|w| **w > 0.0).count()
    }
}

/// Skins rest points with per-bone transforms of one frame.
///
/// `rest`: [N], `influences`: [N], `transforms`: [K] → returns [N].
pub fn skin_points_lbs(rest: &[DVec3], influences: &[Influences], transforms: &[Rigid]) -> Vec<DVec3> {
    rest.iter()
        .zip(influences)
        .map(|(p, inf)| {
            let mut out = DVec3::ZERO;
            for (k, w) in inf.iter() {
                out += w * transforms[k as usize].apply(*p);
            }
            out
        })
        .collect()
}

/// Divides each row of a dense weight matrix by its sum (`eps` guards empty rows, as in the
/// paper's refinement with ε = 1e-8). `weights`: [N, K] row-major.
pub fn normalize_weights(weights: &mut [f64], bones: usize, eps: f64) {
    for row in weights.chunks_mut(bones) {
        let sum: f64 = row.iter().sum();
        let inv = 1.0 / (sum + eps);
        for w in row.iter_mut() {
            *w *= inv;
        }
    }
}

/// Keeps the `max_influences` largest weights of each dense row [N, K] and renormalises
/// them to sum to one. Ties go to the lower bone index, so the result is deterministic.
pub fn resize_influences(weights: &[f64], bones: usize, max_influences: usize) -> Vec<Influences> {
    let keep = max_influences.clamp(1, MAX_INFLUENCES);
    weights
        .chunks(bones)
        .map(|row| {
            let mut order: Vec<usize> = (0..bones).collect();
            order.sort_by(|&a, &b| row[b].partial_cmp(&row[a]).unwrap_or(std::cmp::Ordering::Equal).then(a.cmp(&b)));
            let mut inf = Influences::default();
            let mut sum = 0.0;
            for (slot, &k) in order.iter().take(keep).enumerate() {
                if row[k] > 0.0 {
                    inf.bones[slot] = k as u32;
                    inf.weights[slot] = row[k];
                    sum += row[k];
                }
            }
            if sum > 0.0 {
                for w in inf.weights.iter_mut() {
                    *w /= sum;
                }
            } else if bones > 0 {
                inf = Influences::one_hot(order[0] as u32);
            }
            inf
        })
        .collect()
}

/// Sorts the non-zero slots by descending weight (ties by bone) and clears the rest, the
/// canonical form writers and tests compare.
pub fn canonical_influences(inf: &Influences) -> Influences {
    let mut pairs: Vec<(u32, f64)> = inf.iter().collect();
    pairs.sort_by(|a, b| b.1.partial_cmp(&a.1).unwrap_or(std::cmp::Ordering::Equal).then(a.0.cmp(&b.0)));
    let mut out = Influences::default();
    for (slot, (k, w)) in pairs.into_iter().enumerate() {
        out.bones[slot] = k;
        out.weights[slot] = w;
    }
    out
}

/// The influences left when some bones go: `renumber` gives each kept bone's new index
/// (`None` drops it); the remaining weights are scaled to sum to one, in canonical form.
/// `None` when no weight is left.
pub fn retain_influences(inf: &Influences, renumber: impl Fn(u32) -> Option<u32>) -> Option<Influences> {
    let mut out = Influences::default();
    let mut total = 0.0;
    for (slot, (b, w)) in inf.iter().filter_map(|(b, w)| renumber(b).map(|nb| (nb, w))).enumerate() {
        out.bones[slot] = b;
        out.weights[slot] = w;
        total += w;
    }
    if total <= 0.0 {
        return None;
    }
    out.weights.iter_mut().for_each(|w| *w /= total);
    Some(canonical_influences(&out))
}

/// Quantises weights that sum to one into integers summing exactly to `scale`; the
/// rounding remainder goes to the largest weight.
pub fn quantize_weights(weights: &[f64; 4], scale: u32) -> [u32; 4] {
    let mut q = [0u32; 4];
    for (o, w) in q.iter_mut().zip(weights) {
        *o = (w.max(0.0) * scale as f64).round() as u32;
    }
    let sum: i64 = q.iter().map(|v| *v as i64).sum();
    let largest = (0..4)
        .max_by(|&a, &b| {
            weights[a]
                .partial_cmp(&weights[b])
                .unwrap_or(std::cmp::Ordering::Equal)
                .then(b.cmp(&a))
        })
        .unwrap();
    q[largest] = (q[largest] as i64 + scale as i64 - sum).max(0) as u32;
    q
}

/// The influences as a file with integer weights summing to `scale` carries them (255 for
/// 8-bit, 65535 for 16-bit): weights rounded by [`quantize_weights`], slots that round to
/// zero dropped, in canonical order. Applying it twice changes nothing.
pub fn quantize_influences(inf: &Influences, scale: u32) -> Influences {
    let q = quantize_weights(&inf.weights, scale);
    let mut out = Influences::default();
    for slot in 0..MAX_INFLUENCES {
        if q[slot] > 0 {
            out.bones[slot] = inf.bones[slot];
            out.weights[slot] = q[slot] as f64 / scale as f64;
        }
    }
    canonical_influences(&out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;

    #[test]
    fn lbs_blends_two_transforms() {
        let rest = [DVec3::new(1.0, 0.0, 0.0)];
        let inf = Influences {
            bones: [0, 1, 0, 0],
            weights: [0.25, 0.75, 0.0, 0.0],
        };
        let t = [
            Rigid::translation(DVec3::new(0.0, 4.0, 0.0)),
            Rigid::from_quat_trans(DQuat::from_rotation_z(std::f64::consts::FRAC_PI_2), DVec3::ZERO),
        ];
        let out = skin_points_lbs(&rest, &[inf], &t);
        let expect = 0.25 * DVec3::new(1.0, 4.0, 0.0) + 0.75 * DVec3::new(0.0, 1.0, 0.0);
        assert!((out[0] - expect).length() < 1e-12);
    }

    #[test]
    fn resize_keeps_largest_and_renormalises() {
        let w = [0.1, 0.4, 0.05, 0.2, 0.25];
        let inf = resize_influences(&w, 5, 2);
        assert_eq!(&inf[0].bones[..2], &[1, 4]);
        assert!((inf[0].weights[0] - 0.4 / 0.65).abs() < 1e-12);
        assert!((inf[0].weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert_eq!(inf[0].weights[2], 0.0);
    }

    #[test]
    fn normalize_handles_empty_rows() {
        let mut w = vec![0.0, 0.0, 1.0, 3.0];
        normalize_weights(&mut w, 2, 1e-8);
        assert_eq!(&w[..2], &[0.0, 0.0]);
        assert!((w[2] - 0.25).abs() < 1e-8);
    }

    #[test]
    fn quantized_weights_sum_exactly() {
        for w in [
            [1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0, 0.0],
            [0.5, 0.25, 0.125, 0.125],
            [0.9999, 0.0001, 0.0, 0.0],
        ] {
            for scale in [255, 65535] {
                let q = quantize_weights(&w, scale);
                assert_eq!(q.iter().sum::<u32>(), scale, "{w:?}");
            }
        }
    }

    #[test]
    fn quantized_influences_are_idempotent_and_drop_tiny_slots() {
        let inf = Influences {
            bones: [3, 7, 1, 0],
            weights: [0.7, 0.3 - 1e-7, 1e-7, 0.0],
        };
        for scale in [255, 65535] {
            let q = quantize_influences(&inf, scale);
            assert_eq!(q.count(), 2, "{q:?}");
            assert!((q.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            assert_eq!(quantize_influences(&q, scale), q);
        }
    }
}
