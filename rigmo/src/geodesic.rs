//! Geodesic-aware weight refinement (paper §3.1.3): weights of bones whose anchor is not
//! reachable within τ along mesh edges are masked out.
//!
//! The edge graph is built on vertices welded by position: real assets split vertices at UV
//! seams and normal creases, and without welding every seam would cut the surface apart.

use crate::skinning::{normalize_weights, resize_influences, Influences};
use glam::DVec3;
use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};

/// Default τ as a fraction of the rest-pose bounding-box diagonal. A quarter of the
/// diagonal is longer than any one limb segment of a humanoid or quadruped (so a bone keeps
/// its whole neighbourhood) but shorter than the walk hand → shoulder → hip → thigh, which
/// is the contact the mask exists to cut.
pub const DEFAULT_TAU_FRACTION: f64 = 0.25;

/// Welding tolerance as a fraction of the mesh's size (its bounding-box diagonal, or the
/// unit cube a network window is normalised into): vertices split at UV seams are joined,
/// distinct ones are not.
pub const WELD_TOLERANCE_FRACTION: f64 = 1e-7;

/// Vertex graph over welded positions. Vertex i maps to node `node_of[i]`.
pub struct SurfaceGraph {
    pub node_of: Vec<u32>,
    /// CSR adjacency of nodes with edge lengths.
    offsets: Vec<u32>,
    neighbours: Vec<(u32, f64)>,
    nodes: usize,
}

impl SurfaceGraph {
    /// Welds vertices whose positions are equal after rounding to `weld_tolerance`, then
    /// links the nodes of every triangle edge.
    pub fn new(points: &[DVec3], triangles: &[[u32; 3]], weld_tolerance: f64) -> SurfaceGraph {
        let inv = if weld_tolerance > 0.0 { 1.0 / weld_tolerance } else { 0.0 };
        let mut map: HashMap<(i64, i64, i64), u32> = HashMap::new();
        let mut node_of = Vec::with_capacity(points.len());
        for p in points {
            let key = if inv > 0.0 {
                ((p.x * inv).round() as i64, (p.y * inv).round() as i64, (p.z * inv).round() as i64)
            } else {
                (p.x.to_bits() as i64, p.y.to_bits() as i64, p.z.to_bits() as i64)
            };
            let next = map.len() as u32;
            node_of.push(*map.entry(key).or_insert(next));
        }
        let nodes = map.len();
        let mut node_pos = vec![DVec3::ZERO; nodes];
        for (i, &n) in node_of.iter().enumerate() {
            node_pos[n as usize] = points[i];
        }
        let mut edges: Vec<(u32, u32)> = Vec::with_capacity(triangles.len() * 6);
        for tri in triangles {
            for e in 0..3 {
                let a = node_of[tri[e] as usize];
                let b = node_of[tri[(e + 1) % 3] as usize];
                if a != b {
                    edges.push((a, b));
                    edges.push((b, a));
                }
            }
        }
        edges.sort_unstable();
        edges.dedup();
        let mut offsets = vec![0u32; nodes + 1];
        for &(a, _) in &edges {
            offsets[a as usize + 1] += 1;
        }
        for n in 0..nodes {
            offsets[n + 1] += offsets[n];
        }
        let neighbours = edges
            .iter()
            .map(|&(a, b)| (b, (node_pos[a as usize] - node_pos[b as usize]).length()))
            .collect();
        SurfaceGraph {
            node_of,
            offsets,
            neighbours,
            nodes,
        }
    }

    pub fn node_count(&self) -> usize {
        self.nodes
    }

    /// Shortest edge-path distances from `source` vertex to every vertex, stopping past
    /// `limit` (unreached vertices get +∞).
    pub fn distances_from(&self, source: usize, limit: f64) -> Vec<f64> {
        let mut dist = vec![f64::INFINITY; self.nodes];
        self.settle_from(source, limit, |n, d| {
            dist[n as usize] = d;
            true
        });
        self.node_of.iter().map(|&n| dist[n as usize]).collect()
    }

    /// Dijkstra from `source` vertex: calls `visit(node, distance)` once per node in order
    /// of distance (ties by node), until the distance passes `limit` or `visit` returns
    /// false. Callers that need only the nearest few nodes stop early.
    pub fn settle_from(&self, source: usize, limit: f64, mut visit: impl FnMut(u32, f64) -> bool) {
        let mut dist = vec![f64::INFINITY; self.nodes];
        let mut heap = BinaryHeap::new();
        let s = self.node_of[source];
        dist[s as usize] = 0.0;
        heap.push(HeapItem(0.0, s));
        while let Some(HeapItem(d, n)) = heap.pop() {
            if d > dist[n as usize] {
                continue;
            }
            if d > limit || !visit(n, d) {
                return;
            }
            let (lo, hi) = (self.offsets[n as usize] as usize, self.offsets[n as usize + 1] as usize);
            for &(m, len) in &self.neighbours[lo..hi] {
                let nd = d + len;
                if nd < dist[m as usize] {
                    dist[m as usize] = nd;
                    heap.push(HeapItem(nd, m));
                }
            }
        }
    }
}

#[derive(PartialEq)]
struct HeapItem(f64, u32);
impl Eq for HeapItem {}
impl PartialOrd for HeapItem {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for HeapItem {
    fn cmp(&self, other: &Self) -> Ordering {
        // Min-heap on distance, ties by node for a deterministic order.
        other.0.partial_cmp(&self.0).unwrap_or(Ordering::Equal).then(other.1.cmp(&self.1))
    }
}

/// Applies the mask `M_ik = [d_g(v_i, a_k) < τ]` to dense raw weights [N, K] in place,
/// renormalises with ε = 1e-8, and gives vertices that reach no anchor a one-hot weight on
/// the Euclidean-nearest anchor. `anchors`: the vertex index of each bone's anchor.
pub fn refine_weights_geodesic(graph: &SurfaceGraph, points: &[DVec3], anchors: &[usize], tau: f64, weights: &mut [f64]) {
    let k = anchors.len();
    let dists: Vec<Vec<f64>> = anchors.iter().map(|&a| graph.distances_from(a, tau)).collect();
    for (i, row) in weights.chunks_mut(k).enumerate() {
        let mut any = false;
        for (kk, w) in row.iter_mut().enumerate() {
            if dists[kk][i] < tau {
                any = any || *w > 0.0;
            } else {
                *w = 0.0;
            }
        }
        if !any {
            let nearest = (0..k)
                .min_by(|&a, &b| {
                    let da = (points[anchors[a]] - points[i]).length_squared();
                    let db = (points[anchors[b]] - points[i]).length_squared();
                    da.partial_cmp(&db).unwrap_or(Ordering::Equal).then(a.cmp(&b))
                })
                .unwrap_or(0);
            row.fill(0.0);
            row[nearest] = 1.0;
        }
    }
    normalize_weights(weights, k, 1e-8);
}

/// The full weight pipeline of the paper: Gaussian raw weights → geodesic mask → top-K_s.
pub fn rig_weights(
    graph: &SurfaceGraph,
    points: &[DVec3],
    bones: &[crate::gaussian::GaussianBone],
    tau: f64,
    max_influences: usize,
) -> Vec<Influences> {
    let mut dense = crate::gaussian::gaussian_weights(points, bones);
    let anchors: Vec<usize> = bones.iter().map(|b| nearest_vertex(points, b.center)).collect();
    refine_weights_geodesic(graph, points, &anchors, tau, &mut dense);
    resize_influences(&dense, bones.len(), max_influences)
}

/// Index of the point nearest to `target` (lowest index on ties).
pub fn nearest_vertex(points: &[DVec3], target: DVec3) -> usize {
    let mut best = (f64::INFINITY, 0);
    for (i, p) in points.iter().enumerate() {
        let d = (*p - target).length_squared();
        if d < best.0 {
            best = (d, i);
        }
    }
    best.1
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two parallel strips 0.1 apart, not connected: Euclidean-close, geodesically far.
    fn two_strips() -> (Vec<DVec3>, Vec<[u32; 3]>) {
        let mut pts = Vec::new();
        let mut tris = Vec::new();
        for strip in 0..2 {
            let base = pts.len() as u32;
            for i in 0..10 {
                pts.push(DVec3::new(i as f64, 0.1 * strip as f64, 0.0));
                pts.push(DVec3::new(i as f64, 0.1 * strip as f64, 1.0));
            }
            for i in 0..9u32 {
                let a = base + 2 * i;
                tris.push([a, a + 1, a + 2]);
                tris.push([a + 1, a + 3, a + 2]);
            }
        }
        (pts, tris)
    }

    #[test]
    fn seams_are_welded() {
        // Two triangles sharing an edge only through duplicated (seam) vertices.
        let pts = vec![DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::X, DVec3::Y, DVec3::ONE];
        let g = SurfaceGraph::new(&pts, &[[0, 1, 2], [3, 5, 4]], 1e-9);
        assert_eq!(g.node_count(), 4);
        assert!(g.distances_from(0, f64::INFINITY)[5].is_finite());
    }

    #[test]
    fn mask_cuts_disconnected_but_close_parts() {
        let (pts, tris) = two_strips();
        let g = SurfaceGraph::new(&pts, &tris, 1e-9);
        let anchors = [0usize, 20];
        let mut w = vec![0.5; pts.len() * 2];
        refine_weights_geodesic(&g, &pts, &anchors, 100.0, &mut w);
        for i in 0..20 {
            assert!((w[2 * i] - 1.0).abs() < 1e-6 && w[2 * i + 1] == 0.0);
        }
        for i in 20..40 {
            assert!(w[2 * i] == 0.0 && (w[2 * i + 1] - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn unreachable_vertices_go_to_nearest_anchor() {
        let (pts, tris) = two_strips();
        let g = SurfaceGraph::new(&pts, &tris, 1e-9);
        let mut w = vec![0.5; pts.len() * 2];
        // τ so small that only the anchors reach themselves.
        refine_weights_geodesic(&g, &pts, &[0, 20], 1e-6, &mut w);
        // Vertex 19 is (9, 0, 1): squared distance 82 to anchor 0 and 82.01 to anchor 20.
        assert!((w[2 * 19] - 1.0).abs() < 1e-6);
        assert!((w[2 * 39 + 1] - 1.0).abs() < 1e-6);
    }
}
