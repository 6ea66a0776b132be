//! Reconstruction metrics, defined exactly as the project's judge defines them:
//! D = diagonal of the truth's first-frame bounding box;
//! E_RMS = 1000·sqrt(Σ|v−v̂|²/(3NT))/D; max error = 1000·max|v−v̂|/D;
//! Chamfer L1/L2 per frame after mapping the truth's first frame into the unit cube
//! (centre at the origin, divide by the longest side), averaged over frames.

use glam::DVec3;

#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Metrics {
    pub e_rms: f64,
    pub max_error: f64,
    pub chamfer_l1: f64,
    pub chamfer_l2: f64,
}

/// Bounding box of the first frame: (min, max).
pub fn bbox(points: &[DVec3]) -> (DVec3, DVec3) {
    let mut lo = DVec3::splat(f64::INFINITY);
    let mut hi = DVec3::splat(f64::NEG_INFINITY);
    for p in points {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    (lo, hi)
}

/// Accumulates position errors frame by frame so callers never hold all reconstructions.
#[derive(Clone, Debug)]
pub struct ErrorAccumulator {
    diag: f64,
    sum_sq: f64,
    max_sq: f64,
    count: usize,
}

impl ErrorAccumulator {
    pub fn new(first_frame: &[DVec3]) -> Self {
        let (lo, hi) = bbox(first_frame);
        Self {
            diag: (hi - lo).length(),
            sum_sq: 0.0,
            max_sq: 0.0,
            count: 0,
        }
    }

    pub fn add_frame(&mut self, truth: &[DVec3], recon: &[DVec3]) {
        for (a, b) in truth.iter().zip(recon) {
            let d = (*a - *b).length_squared();
            self.sum_sq += d;
            self.max_sq = self.max_sq.max(d);
        }
        self.count += truth.len();
    }

    pub fn e_rms(&self) -> f64 {
        scaled(self.diag, (self.sum_sq / (3.0 * self.count.max(1) as f64)).sqrt())
    }

    pub fn max_error(&self) -> f64 {
        scaled(self.diag, self.max_sq.sqrt())
    }
}

fn scaled(diag: f64, value: f64) -> f64 {
    if diag > 0.0 {
        1000.0 * value / diag
    } else {
        0.0
    }
}

/// E_RMS from an already summed squared error over `n` vertices and `t` frames.
pub fn e_rms_from_sum(sum_sq: f64, n: usize, t: usize, diag: f64) -> f64 {
    scaled(diag, (sum_sq / (3.0 * (n * t).max(1) as f64)).sqrt())
}

/// Unit-cube normalisation of the judge's Chamfer: centre and 1/longest side of `first`.
pub fn chamfer_normalisation(first: &[DVec3]) -> (DVec3, f64) {
    let (lo, hi) = bbox(first);
    let side = (hi - lo).max_element();
    ((lo + hi) * 0.5, if side > 0.0 { 1.0 / side } else { 1.0 })
}

/// (CD-L1, CD-L2) of one frame, both point sets already normalised.
pub fn chamfer_frame(a: &[DVec3], b: &[DVec3]) -> (f64, f64) {
    let ta = KdTree::new(a);
    let tb = KdTree::new(b);
    let (mut l1a, mut l2a) = (0.0, 0.0);
    for p in a {
        let d2 = tb.nearest_sq(*p);
        l1a += d2.sqrt();
        l2a += d2;
    }
    let (mut l1b, mut l2b) = (0.0, 0.0);
    for p in b {
        let d2 = ta.nearest_sq(*p);
        l1b += d2.sqrt();
        l2b += d2;
    }
    let (na, nb) = (a.len().max(1) as f64, b.len().max(1) as f64);
    (0.5 * (l1a / na + l1b / nb), 0.5 * (l2a / na + l2b / nb))
}

/// A static 3D kd-tree over a point slice, for nearest-neighbour queries.
pub struct KdTree {
    points: Vec<DVec3>,
    /// Implicit balanced tree: node = median of its range, split axis = depth % 3.
    order: Vec<u32>,
}

impl KdTree {
    pub fn new(points: &[DVec3]) -> KdTree {
        let mut order: Vec<u32> = (0..points.len() as u32).collect();
        build(points, &mut order, 0);
        KdTree {
            points: points.to_vec(),
            order,
        }
    }

    /// Squared distance to the nearest point (∞ for an empty tree).
    pub fn nearest_sq(&self, q: DVec3) -> f64 {
        let mut best = f64::INFINITY;
        self.search(q, 0, self.order.len(), 0, &mut best);
        best
    }

    fn search(&self, q: DVec3, lo: usize, hi: usize, depth: usize, best: &mut f64) {
        if lo >= hi {
            return;
        }
        let mid = (lo + hi) / 2;
        let p = self.points[self.order[mid] as usize];
        let d2 = (p - q).length_squared();
        if d2 < *best {
            *best = d2;
        }
        let axis = depth % 3;
        let diff = q[axis] - p[axis];
        let (near, far) = if diff < 0.0 {
            ((lo, mid), (mid + 1, hi))
        } else {
            ((mid + 1, hi), (lo, mid))
        };
        self.search(q, near.0, near.1, depth + 1, best);
        if diff * diff < *best {
            self.search(q, far.0, far.1, depth + 1, best);
        }
    }
}

fn build(points: &[DVec3], order: &mut [u32], depth: usize) {
    if order.len() <= 1 {
        return;
    }
    let axis = depth % 3;
    let mid = order.len() / 2;
    order.select_nth_unstable_by(mid, |&a, &b| {
        points[a as usize][axis]
            .partial_cmp(&points[b as usize][axis])
            .unwrap_or(std::cmp::Ordering::Equal)
            .then(a.cmp(&b))
    });
    let (left, right) = order.split_at_mut(mid);
    build(points, left, depth + 1);
    build(points, &mut right[1..], depth + 1);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kd_tree_matches_brute_force() {
        let pts: Vec<DVec3> = (0..500)
            .map(|i| {
                let f = i as f64;
                DVec3::new((f * 0.91).sin(), (f * 1.7).cos(), (f * 0.13).sin() * 2.0)
            })
            .collect();
        let tree = KdTree::new(&pts);
        for j in 0..50 {
            let q = DVec3::new(j as f64 * 0.05 - 1.0, 0.3, -0.2);
            let brute = pts.iter().map(|p| (*p - q).length_squared()).fold(f64::INFINITY, f64::min);
            assert_eq!(tree.nearest_sq(q), brute);
        }
    }

    #[test]
    fn e_rms_of_uniform_offset() {
        let truth = vec![DVec3::ZERO, DVec3::new(3.0, 4.0, 0.0)];
        let recon: Vec<DVec3> = truth.iter().map(|p| *p + DVec3::new(0.0, 0.0, 0.5)).collect();
        let mut acc = ErrorAccumulator::new(&truth);
        acc.add_frame(&truth, &recon);
        // D = 5; per-vertex error 0.5; RMS per coordinate = 0.5/sqrt(3).
        assert!((acc.e_rms() - 1000.0 * 0.5 / 3f64.sqrt() / 5.0).abs() < 1e-9);
        assert!((acc.max_error() - 100.0).abs() < 1e-9);
    }

    #[test]
    fn chamfer_of_identical_sets_is_zero() {
        let a = vec![DVec3::ZERO, DVec3::X, DVec3::Y];
        assert_eq!(chamfer_frame(&a, &a), (0.0, 0.0));
        let b = vec![DVec3::new(0.0, 0.0, 0.1)];
        let (l1, l2) = chamfer_frame(&a[..1], &b);
        assert!((l1 - 0.1).abs() < 1e-12 && (l2 - 0.01).abs() < 1e-12);
    }
}
