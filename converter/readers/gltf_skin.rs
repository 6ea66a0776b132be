//! Skinned glTF 2.0 (`.gltf`/`.glb` with a skin and a joint animation, as rigmo itself
//! writes): the animation is sampled at the sequence fps over its clip and every vertex
//! is skinned on the CPU as the glTF spec defines it, Σ_j w_j · world(joint_j) ·
//! inverseBind_j · p (the skinned node's own transform is ignored). The result is the
//! same plain vertex cache every other reader gives, so a skinned file can be re-rigged,
//! cached, or used as `generate`'s input.

use super::gltf_morph::{append_triangles, gltf_sequence, local_matrix, nth_animation, read_samplers};
use crate::ir::AnimatedMesh;
use crate::ConvertError;
use glam::{Mat4, Vec3};
use std::path::Path;

pub(crate) fn bake_skin(
    doc: &gltf::Document,
    buffers: &[gltf::buffer::Data],
    node: &gltf::Node,
    path: &Path,
    base_dir: Option<&Path>,
    fps: Option<f64>,
    animation: Option<usize>,
) -> Result<AnimatedMesh, ConvertError> {
    let bad = |m: String| ConvertError::invalid(path, m);
    let get = |b: gltf::Buffer| buffers.get(b.index()).map(|d| &d.0[..]);
    let anim = match animation {
        Some(i) => nth_animation(doc, i, &bad)?,
        None => doc
            .animations()
            .next()
            .ok_or_else(|| bad(format!("node {} is skinned but the file has no animation", node.index())))?,
    };
    let (samplers, start, end) = read_samplers(&anim, &get, &bad)?;
    let fps = fps.unwrap_or(super::DEFAULT_FPS);
    let frame_count = (((end - start) as f64) * fps + 1e-6).floor() as usize + 1;
    if frame_count > 1_000_000 {
        return Err(bad(format!("clip of {:.1} s at {fps} fps is too long", end - start)));
    }
    let skin = node.skin().expect("caller picked a skinned node");
    let mesh = node.mesh().expect("caller picked a node with a mesh");
    let joints: Vec<usize> = skin.joints().map(|j| j.index()).collect();
    let inverse_bind: Vec<Mat4> = match skin.reader(get).read_inverse_bind_matrices() {
        Some(it) => it.map(|m| Mat4::from_cols_array_2d(&m)).collect(),
        None => vec![Mat4::IDENTITY; joints.len()],
    };
    if inverse_bind.len() != joints.len() {
        return Err(bad(format!(
            "skin {} has {} inverse bind matrices for {} joints",
            skin.index(),
            inverse_bind.len(),
            joints.len()
        )));
    }

    // Rest positions, triangles and up to 8 influences (JOINTS_0/1, WEIGHTS_0/1).
    let mut rest: Vec<Vec3> = Vec::new();
    let mut influences: Vec<Vec<(u16, f32)>> = Vec::new();
    let mut triangles = Vec::new();
    for prim in mesh.primitives() {
        let what = |m: &str| bad(format!("mesh '{}' primitive {}: {m}", mesh.name().unwrap_or(""), prim.index()));
        if let Some(acc) = prim.get(&gltf::Semantic::Positions) {
            if acc.data_type() != gltf::accessor::DataType::F32 {
                return Err(what(
                    "quantized POSITION (KHR_mesh_quantization) is not read; export float positions (rigmo convert without --quantize)",
                ));
            }
        }
        let reader = prim.reader(get);
        let pos: Vec<[f32; 3]> = reader.read_positions().ok_or_else(|| what("no POSITION"))?.collect();
        let n = pos.len();
        let offset = rest.len() as u32;
        let idx: Vec<u32> = match reader.read_indices() {
            Some(i) => i.into_u32().collect(),
            None => (0..n as u32).collect(),
        };
        if let Some(&b) = idx.iter().find(|&&i| i as usize >= n) {
            return Err(what(&format!("index {b} is out of range (it has {n} vertices)")));
        }
        append_triangles(prim.mode(), &idx, offset, &mut triangles);
        let mut inf: Vec<Vec<(u16, f32)>> = vec![Vec::new(); n];
        for set in 0..2 {
            let (Some(j), Some(w)) = (reader.read_joints(set), reader.read_weights(set)) else {
                if set == 0 {
                    return Err(what("skinned but has no JOINTS_0/WEIGHTS_0"));
                }
                break;
            };
            let j: Vec<[u16; 4]> = j.into_u16().collect();
            let w: Vec<[f32; 4]> = w.into_f32().collect();
            if j.len() != n || w.len() != n {
                return Err(what(&format!(
                    "JOINTS_{set}/WEIGHTS_{set} have {}/{} entries for {n} vertices",
                    j.len(),
                    w.len()
                )));
            }
            for i in 0..n {
                for c in 0..4 {
                    if w[i][c] != 0.0 {
                        if j[i][c] as usize >= joints.len() {
                            return Err(what(&format!("vertex {i} uses joint {} of a {}-joint skin", j[i][c], joints.len())));
                        }
                        inf[i].push((j[i][c], w[i][c]));
                    }
                }
            }
        }
        rest.extend(pos.iter().map(|p| Vec3::from(*p)));
        influences.extend(inf);
    }
    // Weights are meant to sum to one; normalise so a file that rounds them still skins.
    for inf in &mut influences {
        let total: f32 = inf.iter().map(|(_, w)| w).sum();
        if total > 0.0 {
            inf.iter_mut().for_each(|(_, w)| *w /= total);
        }
    }
    let n = rest.len();

    // Parents, so every node's world matrix can be composed root first.
    let mut parent = vec![None; doc.nodes().len()];
    for p in doc.nodes() {
        for c in p.children() {
            parent[c.index()] = Some(p.index());
        }
    }
    let nodes: Vec<gltf::Node> = doc.nodes().collect();
    let mut frames = Vec::with_capacity(n * frame_count);
    for f in 0..frame_count {
        let t = (start as f64 + f as f64 / fps) as f32;
        let mut world: Vec<Option<Mat4>> = vec![None; nodes.len()];
        let joint_matrices: Vec<Mat4> = joints
            .iter()
            .zip(&inverse_bind)
            .map(|(&j, ibm)| world_matrix(j, &nodes, &parent, &samplers, t, &mut world) * *ibm)
            .collect();
        for (p, inf) in rest.iter().zip(&influences) {
            let mut out = Vec3::ZERO;
            if inf.is_empty() {
                out = *p;
            }
            for &(j, w) in inf {
                out += w * joint_matrices[j as usize].transform_point3(*p);
            }
            frames.push(out.to_array());
        }
    }
    Ok(gltf_sequence(doc, path, base_dir, &mesh, node, frames, n, triangles, fps))
}

/// World matrix of node `i` at time `t`, memoised in `world`. The parent chain is walked
/// iteratively, and a cycle (invalid glTF) ends the walk instead of recursing forever.
fn world_matrix(
    i: usize,
    nodes: &[gltf::Node],
    parent: &[Option<usize>],
    samplers: &[(usize, gltf::animation::Property, super::gltf_morph::Sampler)],
    t: f32,
    world: &mut [Option<Mat4>],
) -> Mat4 {
    let mut chain = vec![i];
    while let Some(p) = parent[*chain.last().unwrap()] {
        if world[p].is_some() || chain.contains(&p) || chain.len() > nodes.len() {
            if world[p].is_some() {
                chain.push(p);
            }
            break;
        }
        chain.push(p);
    }
    let mut m = Mat4::IDENTITY;
    for &ni in chain.iter().rev() {
        m = match world[ni] {
            Some(w) => w,
            None => {
                let w = m * local_matrix(&nodes[ni], samplers, t);
                world[ni] = Some(w);
                w
            }
        };
    }
    m
}

#[cfg(test)]
mod tests {
    use super::super::gltf_morph::parse_gltf_morph;

    /// A hand-built file: joint 0 at the origin, joint 1 at (1, 0, 0) as its child turning
    /// 90° about z over one second (LINEAR), three vertices: one on each joint and one
    /// half-and-half.
    fn skinned_gltf(dir: &std::path::Path) -> Vec<u8> {
        let mut bin: Vec<u8> = Vec::new();
        let f32s = |bin: &mut Vec<u8>, v: &[f32]| v.iter().for_each(|x| bin.extend(x.to_le_bytes()));
        f32s(&mut bin, &[0.0, 1.0, 0.0, 2.0, 0.0, 0.0, 1.5, 0.0, 0.0]); // positions, 36 bytes
        for j in [[0u16, 0, 0, 0], [1, 0, 0, 0], [0, 1, 0, 0]] {
            j.iter().for_each(|x| bin.extend(x.to_le_bytes())); // joints, 24 bytes at 36
        }
        f32s(&mut bin, &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.5, 0.5, 0.0, 0.0]); // weights, 48 at 60
        let id = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        f32s(&mut bin, &id);
        f32s(&mut bin, &[0.0, 0.0, 0.0, 1.0]);
        f32s(&mut bin, &id);
        f32s(&mut bin, &[-1.0, 0.0, 0.0, 1.0]); // inverse binds, 128 at 108
        f32s(&mut bin, &[0.0, 1.0]); // times, 8 at 236
        let h = std::f32::consts::FRAC_1_SQRT_2;
        f32s(&mut bin, &[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, h, h]); // rotations, 32 at 244
        std::fs::write(dir.join("skin.bin"), &bin).unwrap();
        let json = serde_json::json!({
            "asset": {"version": "2.0"},
            "scene": 0,
            "scenes": [{"nodes": [0, 2]}],
            "nodes": [
                {"children": [1]},
                {"translation": [1.0, 0.0, 0.0]},
                {"mesh": 0, "skin": 0, "translation": [50.0, 0.0, 0.0]}
            ],
            "skins": [{"joints": [0, 1], "inverseBindMatrices": 3}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "JOINTS_0": 1, "WEIGHTS_0": 2}}]}],
            "animations": [{"channels": [{"sampler": 0, "target": {"node": 1, "path": "rotation"}}],
                            "samplers": [{"input": 4, "output": 5, "interpolation": "LINEAR"}]}],
            "buffers": [{"uri": "skin.bin", "byteLength": bin.len()}],
            "bufferViews": [
                {"buffer": 0, "byteOffset": 0, "byteLength": 36},
                {"buffer": 0, "byteOffset": 36, "byteLength": 24},
                {"buffer": 0, "byteOffset": 60, "byteLength": 48},
                {"buffer": 0, "byteOffset": 108, "byteLength": 128},
                {"buffer": 0, "byteOffset": 236, "byteLength": 8},
                {"buffer": 0, "byteOffset": 244, "byteLength": 32}
            ],
            "accessors": [
                {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0.0, 0.0, 0.0], "max": [2.0, 1.0, 0.0]},
                {"bufferView": 1, "componentType": 5123, "count": 3, "type": "VEC4"},
                {"bufferView": 2, "componentType": 5126, "count": 3, "type": "VEC4"},
                {"bufferView": 3, "componentType": 5126, "count": 2, "type": "MAT4"},
                {"bufferView": 4, "componentType": 5126, "count": 2, "type": "SCALAR", "min": [0.0], "max": [1.0]},
                {"bufferView": 5, "componentType": 5126, "count": 2, "type": "VEC4"}
            ]
        });
        serde_json::to_vec(&json).unwrap()
    }

    #[test]
    fn skinning_follows_the_gltf_definition() {
        let dir = std::env::temp_dir().join(format!("rigmo-skin-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bytes = skinned_gltf(&dir);
        let m = parse_gltf_morph(&bytes, &dir.join("skin.gltf"), Some(&dir), Some(2.0), None).unwrap();
        assert_eq!((m.vertices, m.frame_count()), (3, 3));
        let (c, s) = (std::f32::consts::FRAC_PI_4.cos(), std::f32::consts::FRAC_PI_4.sin());
        // The skinned node's own translation (50, 0, 0) is ignored, as the spec says.
        let want = [
            // t = 0: the bind pose.
            [[0.0, 1.0, 0.0], [2.0, 0.0, 0.0], [1.5, 0.0, 0.0]],
            // t = 0.5: joint 1 at 45°; the last vertex blends the rest and the turned point.
            [
                [0.0, 1.0, 0.0],
                [1.0 + c, s, 0.0],
                [(1.5 + 1.0 + 0.5 * c) / 2.0, 0.5 * s / 2.0, 0.0],
            ],
            // t = 1: 90°.
            [[0.0, 1.0, 0.0], [1.0, 1.0, 0.0], [(1.5 + 1.0) / 2.0, 0.25, 0.0]],
        ];
        for (f, frame) in want.iter().enumerate() {
            for (i, p) in frame.iter().enumerate() {
                let got = m.frames[f * 3 + i];
                for k in 0..3 {
                    assert!((got[k] - p[k]).abs() < 1e-5, "frame {f} vertex {i}: {got:?} vs {p:?}");
                }
            }
        }
        // A joint index past the skin is refused with the vertex named.
        let text = String::from_utf8(bytes)
            .unwrap()
            .replace("\"inverseBindMatrices\":3,\"joints\":[0,1]", "\"joints\":[0]");
        let e = parse_gltf_morph(text.as_bytes(), &dir.join("skin.gltf"), Some(&dir), Some(2.0), None).unwrap_err();
        assert!(e.to_string().contains("joint 1 of a 1-joint skin"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
