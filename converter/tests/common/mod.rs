//! Helpers shared by the integration tests: an independent glTF skinning evaluator (reads
//! only the written file, through the `gltf` crate) and the E_RMS definition.
#![allow(dead_code)]

use glam::{Mat4, Quat, Vec3};
use std::path::{Path, PathBuf};

pub fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/golden")
}

/// Skinned positions [T][N] of a rigmo-style glb: every joint animated with LINEAR keys at
/// the frame times, sampled at key k for frame k.
pub fn evaluate_glb(bytes: &[u8]) -> anyhow::Result<Vec<Vec<[f64; 3]>>> {
    // The gltf crate refuses files that require KHR_mesh_quantization, so its own validation
    // is skipped here (the Khronos validator checks real outputs in tools/check-shared.sh).
    let g = gltf::Gltf::from_slice_without_validation(bytes)?;
    let buffers = gltf::import_buffers(&g.document, None, g.blob.clone())?;
    let doc = g.document;
    let get = |b: gltf::Buffer| buffers.get(b.index()).map(|d| &d.0[..]);
    let node = doc
        .nodes()
        .find(|n| n.skin().is_some() && n.mesh().is_some())
        .ok_or_else(|| anyhow::anyhow!("no skinned mesh node"))?;
    let skin = node.skin().unwrap();
    let mesh = node.mesh().unwrap();
    let mut positions = Vec::new();
    let mut joints = Vec::new();
    let mut weights = Vec::new();
    for prim in mesh.primitives() {
        let r = prim.reader(get);
        positions.extend(read_positions_any(&prim, &buffers)?);
        joints.extend(r.read_joints(0).unwrap().into_u16());
        weights.extend(r.read_weights(0).unwrap().into_f32());
    }
    let ibm: Vec<Mat4> = skin
        .reader(get)
        .read_inverse_bind_matrices()
        .unwrap()
        .map(|m| Mat4::from_cols_array_2d(&m))
        .collect();
    let anim = doc.animations().next().ok_or_else(|| anyhow::anyhow!("no animation"))?;
    let node_count = doc.nodes().len();
    // Per node: its translation, rotation and scale keys, where the clip animates them.
    type Track = (Option<Vec<[f32; 3]>>, Option<Vec<[f32; 4]>>, Option<Vec<[f32; 3]>>);
    let mut tracks: Vec<Track> = vec![(None, None, None); node_count];
    let mut frames = 0;
    for ch in anim.channels() {
        let r = ch.reader(get);
        frames = r.read_inputs().unwrap().count();
        let idx = ch.target().node().index();
        match r.read_outputs().unwrap() {
            gltf::animation::util::ReadOutputs::Translations(t) => tracks[idx].0 = Some(t.collect()),
            gltf::animation::util::ReadOutputs::Rotations(q) => tracks[idx].1 = Some(q.into_f32().collect()),
            gltf::animation::util::ReadOutputs::Scales(s) => tracks[idx].2 = Some(s.collect()),
            _ => anyhow::bail!("unexpected channel"),
        }
    }
    let mut parent = vec![None; node_count];
    for n in doc.nodes() {
        for c in n.children() {
            parent[c.index()] = Some(n.index());
        }
    }
    let mut out = Vec::with_capacity(frames);
    for f in 0..frames {
        let local = |i: usize| -> Mat4 {
            let n = doc.nodes().nth(i).unwrap();
            let (t, r, s) = n.transform().decomposed();
            let t = tracks[i].0.as_ref().map_or(t, |v| v[f]);
            let r = tracks[i].1.as_ref().map_or(r, |v| v[f]);
            let s = tracks[i].2.as_ref().map_or(s, |v| v[f]);
            Mat4::from_scale_rotation_translation(Vec3::from(s), Quat::from_array(r), Vec3::from(t))
        };
        let world = |mut i: usize| -> Mat4 {
            let mut m = local(i);
            while let Some(p) = parent[i] {
                m = local(p) * m;
                i = p;
            }
            m
        };
        let joint_mats: Vec<Mat4> = skin.joints().enumerate().map(|(j, n)| world(n.index()) * ibm[j]).collect();
        let frame: Vec<[f64; 3]> = positions
            .iter()
            .zip(&joints)
            .zip(&weights)
            .map(|((p, j), w)| {
                let mut acc = Vec3::ZERO;
                for s in 0..4 {
                    acc += w[s] * joint_mats[j[s] as usize].transform_point3(Vec3::from(*p));
                }
                [acc.x as f64, acc.y as f64, acc.z as f64]
            })
            .collect();
        out.push(frame);
    }
    Ok(out)
}

/// The largest point distance between two [T, N] caches, as a fraction of the first
/// frame's bounding-box diagonal of `truth` (its first `n` points).
pub fn max_relative_difference(truth: &[[f32; 3]], other: &[[f32; 3]], n: usize) -> f64 {
    assert_eq!(truth.len(), other.len(), "cache sizes differ");
    let worst = truth
        .iter()
        .zip(other)
        .map(|(a, b)| (0..3).map(|c| (a[c] as f64 - b[c] as f64).powi(2)).sum::<f64>().sqrt())
        .fold(0.0, f64::max);
    let rest: Vec<glam::DVec3> = truth[..n].iter().map(rigmo_converter::driver::to_dvec).collect();
    let (lo, hi) = rigmo::metrics::bbox(&rest);
    worst / (hi - lo).length()
}

/// The `rigmo` binary under test.
pub fn rigmo() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_rigmo"))
}

/// A temporary folder that is removed when it goes out of scope, except while the test
/// panics (a failed assertion or unwrap): then it is kept, for a look at what the test wrote.
pub struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// A fresh, empty temporary folder named after the test binary's process and `name`.
pub fn tmp(prefix: &str, name: &str) -> Scratch {
    let d = std::env::temp_dir().join(format!("rigmo-{prefix}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    Scratch(d)
}

/// POSITION as stored: float, or the integer types KHR_mesh_quantization allows (read as
/// plain numbers; the dequantisation lives in the bone nodes' scale), honouring
/// byteStride.
pub fn read_positions_any(prim: &gltf::Primitive, buffers: &[gltf::buffer::Data]) -> anyhow::Result<Vec<[f32; 3]>> {
    use gltf::accessor::DataType;
    let acc = prim.get(&gltf::Semantic::Positions).ok_or_else(|| anyhow::anyhow!("no POSITION"))?;
    let view = acc.view().ok_or_else(|| anyhow::anyhow!("sparse-only POSITION"))?;
    let data = &buffers[view.buffer().index()].0;
    let size = acc.data_type().size();
    let stride = view.stride().unwrap_or(3 * size);
    let base = view.offset() + acc.offset();
    let normalized = acc.normalized();
    let read = |o: usize| -> f32 {
        let b = &data[o..o + size];
        match acc.data_type() {
            DataType::F32 => f32::from_le_bytes(b.try_into().unwrap()),
            DataType::U16 => {
                let v = u16::from_le_bytes(b.try_into().unwrap()) as f32;
                if normalized {
                    v / 65535.0
                } else {
                    v
                }
            }
            DataType::I16 => {
                let v = i16::from_le_bytes(b.try_into().unwrap()) as f32;
                if normalized {
                    (v / 32767.0).max(-1.0)
                } else {
                    v
                }
            }
            DataType::U8 => {
                let v = b[0] as f32;
                if normalized {
                    v / 255.0
                } else {
                    v
                }
            }
            DataType::I8 => {
                let v = b[0] as i8 as f32;
                if normalized {
                    (v / 127.0).max(-1.0)
                } else {
                    v
                }
            }
            DataType::U32 => u32::from_le_bytes(b.try_into().unwrap()) as f32,
        }
    };
    Ok((0..acc.count())
        .map(|i| {
            let o = base + i * stride;
            [read(o), read(o + size), read(o + 2 * size)]
        })
        .collect())
}

/// E_RMS = 1000·sqrt(Σ|v−v̂|²/(3NT))/D, D = first-frame bbox diagonal of the truth.
pub fn e_rms(truth: &[[f32; 3]], n: usize, recon: &[Vec<[f64; 3]>]) -> f64 {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in &truth[..n] {
        for c in 0..3 {
            lo[c] = lo[c].min(p[c] as f64);
            hi[c] = hi[c].max(p[c] as f64);
        }
    }
    let d = ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2) + (hi[2] - lo[2]).powi(2)).sqrt();
    let mut sum = 0.0;
    for (t, frame) in recon.iter().enumerate() {
        for (i, r) in frame.iter().enumerate() {
            let v = truth[t * n + i];
            sum += (0..3).map(|c| (v[c] as f64 - r[c]).powi(2)).sum::<f64>();
        }
    }
    1000.0 * (sum / (3.0 * (n * recon.len()) as f64)).sqrt() / d
}
