//! Resolution handling (paper §4): meshes under the encoder size are subdivided until they
//! pass it, and the encoder points' neighbourhoods follow the surface (geodesic distance
//! along mesh edges) rather than straight lines, so a hand resting on a thigh does not
//! attend to the thigh.
//!
//! Index letters: i = input vertex, s = sampled (encoder) point, j = neighbour slot,
//! t = frame.

use crate::geodesic::{SurfaceGraph, WELD_TOLERANCE_FRACTION};
use glam::DVec3;
use std::collections::HashMap;

/// Subdivision passes at most: each pass has 4× the triangles, so 8 passes take even a
/// single triangle past any encoder size.
const MAX_PASSES: usize = 8;

/// Midpoint (1 → 4) subdivision of [T, N, 3] frames until there are at least `target`
/// vertices. New vertices are edge midpoints in every frame, so the motion is that of the
/// input surface. Triangles naming a vertex beyond N are ignored; with no usable triangles
/// the input comes back unchanged. Returns the frames [T, N', 3], N' and the triangles.
pub fn subdivide_until(frames: &[[f32; 3]], n: usize, triangles: &[[u32; 3]], target: usize) -> (Vec<[f32; 3]>, usize, Vec<[u32; 3]>) {
    let t_count = frames.len().checked_div(n).unwrap_or(0);
    let mut frames = frames.to_vec();
    let mut n = n;
    let mut tris: Vec<[u32; 3]> = triangles.iter().copied().filter(|t| t.iter().all(|&v| (v as usize) < n)).collect();
    for _ in 0..MAX_PASSES {
        if n >= target || tris.is_empty() {
            break;
        }
        // Midpoints in order of first use, so the output depends only on the input.
        let mut midpoint: HashMap<(u32, u32), u32> = HashMap::new();
        let mut edges: Vec<(u32, u32)> = Vec::new();
        let mut mid = |a: u32, b: u32| -> u32 {
            if a == b {
                return a;
            }
            let key = (a.min(b), a.max(b));
            let next = (n + edges.len()) as u32;
            *midpoint.entry(key).or_insert_with(|| {
                edges.push(key);
                next
            })
        };
        let mut next_tris = Vec::with_capacity(tris.len() * 4);
        for &[a, b, c] in &tris {
            let (ab, bc, ca) = (mid(a, b), mid(b, c), mid(c, a));
            next_tris.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
        }
        if edges.is_empty() {
            break;
        }
        let n_next = n + edges.len();
        let mut next = Vec::with_capacity(t_count * n_next);
        for f in 0..t_count {
            let frame = &frames[f * n..(f + 1) * n];
            next.extend_from_slice(frame);
            next.extend(edges.iter().map(|&(a, b)| {
                let (p, q) = (frame[a as usize], frame[b as usize]);
                [0, 1, 2].map(|c| 0.5 * (p[c] + q[c]))
            }));
        }
        frames = next;
        n = n_next;
        tris = next_tris;
    }
    (frames, n, tris)
}

/// [S, J] neighbours of the sampled points `picked` (indices into `rest`): for each, itself
/// and then the sampled points nearest along the surface of `triangles`. A point whose
/// connected part holds fewer than J samples is topped up with the nearest samples in 3D
/// (small detached parts, such as eyes, still get a full row); with fewer than J samples
/// in all, the last entry repeats, as in `nearest_neighbors`.
pub fn geodesic_neighbors(rest: &[[f32; 3]], triangles: &[[u32; 3]], picked: &[u32], slots: usize) -> Vec<u32> {
    let points: Vec<DVec3> = rest.iter().map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)).collect();
    let usable: Vec<[u32; 3]> = triangles
        .iter()
        .copied()
        .filter(|t| t.iter().all(|&v| (v as usize) < rest.len()))
        .collect();
    // The window is normalised into the unit cube, so the fraction is the tolerance.
    let graph = SurfaceGraph::new(&points, &usable, WELD_TOLERANCE_FRACTION);
    let mut samples_at: Vec<Vec<u32>> = vec![Vec::new(); graph.node_count()];
    for (s, &i) in picked.iter().enumerate() {
        samples_at[graph.node_of[i as usize] as usize].push(s as u32);
    }
    let mut out = Vec::with_capacity(picked.len() * slots);
    let mut row: Vec<u32> = Vec::with_capacity(slots);
    for (s, &i) in picked.iter().enumerate() {
        row.clear();
        row.push(s as u32);
        if slots > 1 {
            graph.settle_from(i as usize, f64::INFINITY, |node, _| {
                for &o in &samples_at[node as usize] {
                    if o as usize != s && row.len() < slots {
                        row.push(o);
                    }
                }
                row.len() < slots
            });
        }
        if row.len() < slots {
            let here = points[i as usize];
            let mut rest_by_distance: Vec<(f64, u32)> = (0..picked.len() as u32)
                .filter(|o| !row.contains(o))
                .map(|o| (points[picked[o as usize] as usize].distance_squared(here), o))
                .collect();
            rest_by_distance.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            row.extend(rest_by_distance.iter().take(slots - row.len()).map(|&(_, o)| o));
        }
        let last = *row.last().unwrap();
        row.resize(slots, last);
        out.extend_from_slice(&row);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two parallel 1 × 1 squares (two triangles each), 0.1 apart in z: close in space,
    /// unconnected on the surface.
    fn two_sheets() -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        let mut pts = Vec::new();
        for z in [0.0, 0.1] {
            pts.extend([[0.0, 0.0, z], [1.0, 0.0, z], [1.0, 1.0, z], [0.0, 1.0, z]]);
        }
        (pts, vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    }

    #[test]
    fn subdivision_keeps_the_surface_and_its_motion() {
        let (rest, tris) = two_sheets();
        // A second frame: everything moved by (1, 2, 3).
        let moved: Vec<[f32; 3]> = rest.iter().map(|p| [p[0] + 1.0, p[1] + 2.0, p[2] + 3.0]).collect();
        let frames: Vec<[f32; 3]> = rest.iter().chain(moved.iter()).copied().collect();
        let (out, n, out_tris) = subdivide_until(&frames, 8, &tris, 30);
        // One pass: 8 + 5 edges per sheet = 18 vertices; two passes: 18 + 16 per sheet = 50.
        assert_eq!(n, 50);
        assert_eq!(out_tris.len(), 4 * 4 * 4);
        assert_eq!(out.len(), 2 * n);
        assert_eq!(&out[..8], &rest[..]);
        for i in 0..n {
            let (p, q) = (out[i], out[n + i]);
            assert_eq!([q[0] - p[0], q[1] - p[1], q[2] - p[2]], [1.0, 2.0, 3.0], "vertex {i}");
            // New vertices stay on their sheet, inside the square.
            assert!(p[2] == 0.0 || p[2] == 0.1);
            assert!((0.0..=1.0).contains(&p[0]) && (0.0..=1.0).contains(&p[1]));
        }
        for t in &out_tris {
            assert!(t.iter().all(|&v| (v as usize) < n));
            let area2 = {
                let (a, b, c) = (out[t[0] as usize], out[t[1] as usize], out[t[2] as usize]);
                let u = [b[0] - a[0], b[1] - a[1]];
                let v = [c[0] - a[0], c[1] - a[1]];
                (u[0] * v[1] - u[1] * v[0]).abs()
            };
            // Two passes cut each half-square (area 1/2) into 16 equal triangles of area 1/32.
            assert!((area2 - 1.0 / 16.0).abs() < 1e-6, "{area2}");
        }
    }

    #[test]
    fn subdivision_without_triangles_or_when_large_enough_is_a_no_op() {
        let (rest, tris) = two_sheets();
        assert_eq!(subdivide_until(&rest, 8, &[], 100), (rest.clone(), 8, vec![]));
        assert_eq!(subdivide_until(&rest, 8, &tris, 8), (rest.clone(), 8, tris.clone()));
        // A triangle with an index beyond the mesh is ignored, not a panic.
        let (_, n, _) = subdivide_until(&rest, 8, &[[0, 1, 99]], 100);
        assert_eq!(n, 8);
    }

    #[test]
    fn neighbours_follow_the_surface_not_straight_lines() {
        let (rest, tris) = two_sheets();
        let (frames, n, tris) = subdivide_until(&rest, 8, &tris, 30);
        let all: Vec<u32> = (0..n as u32).collect();
        let nb = geodesic_neighbors(&frames[..n], &tris, &all, 6);
        for s in 0..n {
            let row = &nb[s * 6..(s + 1) * 6];
            assert_eq!(row[0] as usize, s);
            // Each sheet has 25 vertices, so all six neighbours come from the same sheet, although
            // the other sheet is only 0.1 away and most same-sheet points are farther.
            let z = frames[s][2];
            assert!(row.iter().all(|&o| frames[o as usize][2] == z), "vertex {s}: {row:?}");
        }
        // A detached part with fewer samples than slots is topped up from the nearest in 3D.
        let few: Vec<u32> = vec![0, 1, 4];
        let nb = geodesic_neighbors(&rest, &two_sheets().1, &few, 3);
        // Sample 2 (vertex 4) is alone on its sheet: its row continues with vertex 0 (0.1 away).
        assert_eq!(&nb[6..9], &[2, 0, 1]);
        // Sample 0 (vertex 0): vertex 1 along the surface, then vertex 4 in 3D.
        assert_eq!(&nb[0..3], &[0, 1, 2]);
    }

    #[test]
    fn welded_seams_connect() {
        // One square split along its diagonal into two triangles with their own vertices, as
        // a UV seam leaves it, and a separate triangle 0.1 above vertex 1.
        let pts: Vec<[f32; 3]> = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
            [1.0, 0.0, 0.1],
            [2.0, 0.0, 0.1],
            [2.0, 1.0, 0.1],
        ];
        let tris = vec![[0, 1, 2], [3, 4, 5], [6, 7, 8]];
        let nb = geodesic_neighbors(&pts, &tris, &[1, 5, 6], 2);
        // Vertex 1 reaches vertex 5 through the welded diagonal, although vertex 6 is nearer
        // in 3D; unwelded, the 3D fallback would have given vertex 6.
        assert_eq!(&nb[0..4], &[0, 1, 1, 0]);
        assert_eq!(&nb[4..6], &[2, 0]);
    }
}
