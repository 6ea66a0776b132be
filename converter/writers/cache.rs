//! The reconstruction as plain caches (PC2, OBJ folder), so users can diff the skinned
//! result against the input in any DCC.

use crate::readers::pc2::{write_pc2, PointCache};
use glam::DVec3;
use rigmo::Rig;
use std::fmt::Write;

/// [T, N] skinned positions of every frame.
pub fn reconstruct(rest: &[DVec3], rig: &Rig) -> Vec<[f32; 3]> {
    (0..rig.frame_count())
        .flat_map(|t| rig.deform(rest, t).into_iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]))
        .collect()
}

pub fn pc2_bytes(points: usize, frames: Vec<[f32; 3]>) -> Vec<u8> {
    write_pc2(&PointCache {
        points,
        frames,
        start_frame: 0.0,
        sample_rate: 1.0,
    })
}

/// One OBJ frame: `v` lines then 1-based `f` lines, shortest round-trip floats.
pub fn obj_text(positions: &[[f32; 3]], triangles: &[[u32; 3]]) -> String {
    let mut s = String::with_capacity(positions.len() * 32 + triangles.len() * 24);
    for p in positions {
        let _ = writeln!(s, "v {} {} {}", p[0], p[1], p[2]);
    }
    for t in triangles {
        let _ = writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    s
}
