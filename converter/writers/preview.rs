//! Preview data: what `tools/preview.py` (carried in the binary) draws. Built here without
//! I/O; the CLI writes it to a temporary JSON file and runs the script with Python.
//!
//! JSON fields: `size` [w, h] of the PNG; `rest` [N·3]; `triangles` [F·3];
//! `dominant_bone` [N] (the bone with the largest weight); `bones` [{center, scale,
//! rotation (x, y, z, w)}]; `worst_frame` t with the largest squared error;
//! `worst_frame_positions` [N·3] (the skinned result there); `error` [N] per-vertex error
//! at that frame ×1000 / first-frame bbox diagonal.

use crate::ir::AnimatedMesh;
use glam::DVec3;
use rigmo::Rig;
use serde_json::{json, Value};

pub const PREVIEW_PY: &str = include_str!("../../tools/preview.py");
pub const PREVIEW_SIZE: [u32; 2] = [1500, 500];

pub fn build(mesh: &AnimatedMesh, rest: &[DVec3], rig: &Rig) -> Value {
    let (lo, hi) = rigmo::metrics::bbox(rest);
    let diag = (hi - lo).length().max(f64::MIN_POSITIVE);
    let truth = |t: usize| mesh.frame(t).iter().map(crate::driver::to_dvec);
    let mut worst = (0, -1.0);
    for t in 0..mesh.frame_count() {
        let e: f64 = rig
            .deform(rest, t)
            .iter()
            .zip(truth(t))
            .map(|(a, b)| (*a - b).length_squared())
            .sum();
        if e > worst.1 {
            worst = (t, e);
        }
    }
    let recon = rig.deform(rest, worst.0);
    let error: Vec<f64> = recon
        .iter()
        .zip(truth(worst.0))
        .map(|(a, b)| 1000.0 * (*a - b).length() / diag)
        .collect();
    let dominant: Vec<u32> = rig
        .influences
        .iter()
        .map(|inf| {
            let best = (0..4)
                .max_by(|&a, &b| inf.weights[a].total_cmp(&inf.weights[b]).then(b.cmp(&a)))
                .unwrap();
            inf.bones[best]
        })
        .collect();
    let bones: Vec<Value> = rig
        .bones
        .iter()
        .map(|b| {
            let q = b.rotation.normalize();
            json!({"center": b.center.to_array(), "scale": b.scale.to_array(), "rotation": [q.x, q.y, q.z, q.w]})
        })
        .collect();
    json!({
        "size": PREVIEW_SIZE,
        "rest": rest.iter().flat_map(|p| p.to_array()).collect::<Vec<f64>>(),
        "triangles": mesh.triangles.iter().flatten().collect::<Vec<_>>(),
        "dominant_bone": dominant,
        "bones": bones,
        "worst_frame": worst.0,
        "worst_frame_positions": recon.iter().flat_map(|p| p.to_array()).collect::<Vec<f64>>(),
        "error": error,
    })
}
