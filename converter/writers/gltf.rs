//! Skinned glTF 2.0: one mesh (rest pose, normals, JOINTS_0/WEIGHTS_0), one skin (a root
//! joint plus K bone joints, inverse bind matrices), one animation (translation + rotation
//! per joint, keyed at t_i = i/fps). Gaussian bone parameters ride in the joints' `extras`
//! (`extras.rigmo.gaussian`: centre, scale, rotation) for other tools; nothing in rigmo
//! reads them back.
//!
//! JSON is built with serde_json (sorted keys, shortest round-trip floats) so identical
//! input gives identical bytes; the `gltf` crate reads the result back in the tests. The
//! numbers a reader takes as written (node transforms, the Gaussians) carry the shortest
//! digits of their float32 value, and every track's keys share one buffer view: at 48
//! bones that is about 9.6 KiB less JSON than float64 digits and a view per track.

use crate::ir::AnimatedMesh;
use glam::{DQuat, DVec3};
use rigmo::{Rig, Rigid};
use serde_json::{json, Value};

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_BYTE: u32 = 5121;
const UNSIGNED_SHORT: u32 = 5123;
const UNSIGNED_INT: u32 = 5125;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WeightEncoding {
    /// Normalised UNSIGNED_SHORT (default: quantisation error below 1e-5 per weight).
    #[default]
    U16,
    /// Normalised UNSIGNED_BYTE (smaller, 1/255 steps).
    U8,
}

impl WeightEncoding {
    /// What the integer weights of a vertex sum to.
    pub fn scale(self) -> u32 {
        match self {
            WeightEncoding::U16 => 65535,
            WeightEncoding::U8 => 255,
        }
    }
}

#[derive(Clone, Debug, Default)]
pub struct GltfOptions {
    pub weights: WeightEncoding,
    pub generator: String,
    /// KHR_mesh_quantization: 16-bit normalised positions (one step, 1/65535 of the bounding
    /// box's longest side, for all axes; the dequantisation is a constant scale on every bone
    /// node, since a skinned mesh node's own transform is ignored and Blender drops scale from
    /// inverse bind matrices), 8-bit normals, and 16-bit normalised rotation keys (core glTF).
    /// Adds at most half a step per axis and ~1.5e-5 rad per rotation; see
    /// `QUANTIZE_E_RMS_BOUND`.
    pub quantize: bool,
}

/// What `--quantize` may add to E_RMS (×1000/diagonal), measured by the tests on every
/// golden case (it added at most 0.006 there: the 16-bit position grid and the rotation keys).
pub const QUANTIZE_E_RMS_BOUND: f64 = 0.02;

const SHORT: u32 = 5122;
const BYTE: u32 = 5120;

#[derive(Default)]
struct Builder {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Builder {
    fn view_strided(&mut self, bytes: &[u8], stride: usize, target: Option<u32>) -> usize {
        let v = self.view(bytes, target);
        self.views[v]["byteStride"] = json!(stride);
        v
    }

    fn view(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let mut v = json!({"buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len()});
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        self.bin.extend_from_slice(bytes);
        self.views.push(v);
        self.views.len() - 1
    }

    fn accessor(
        &mut self,
        view: usize,
        component: u32,
        count: usize,
        kind: &str,
        normalized: bool,
        min_max: Option<(Vec<f32>, Vec<f32>)>,
    ) -> usize {
        self.accessor_at(view, 0, component, count, kind, normalized, min_max)
    }

    /// An accessor `offset` bytes into `view` (views shared by several accessors).
    #[allow(clippy::too_many_arguments)]
    fn accessor_at(
        &mut self,
        view: usize,
        offset: usize,
        component: u32,
        count: usize,
        kind: &str,
        normalized: bool,
        min_max: Option<(Vec<f32>, Vec<f32>)>,
    ) -> usize {
        let mut a = json!({"bufferView": view, "componentType": component, "count": count, "type": kind});
        if offset > 0 {
            a["byteOffset"] = json!(offset);
        }
        if normalized {
            a["normalized"] = json!(true);
        }
        if let Some((lo, hi)) = min_max {
            a["min"] = json!(lo);
            a["max"] = json!(hi);
        }
        self.accessors.push(a);
        self.accessors.len() - 1
    }

    fn floats(&mut self, values: &[f32], kind: &str, target: Option<u32>, with_bounds: bool) -> usize {
        let width = match kind {
            "SCALAR" => 1,
            "VEC3" => 3,
            "VEC4" => 4,
            "MAT4" => 16,
            _ => unreachable!("accessor type {kind}"),
        };
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let view = self.view(&bytes, target);
        let bounds = with_bounds.then(|| {
            let mut lo = vec![f32::INFINITY; width];
            let mut hi = vec![f32::NEG_INFINITY; width];
            for chunk in values.chunks(width) {
                for c in 0..width {
                    lo[c] = lo[c].min(chunk[c]);
                    hi[c] = hi[c].max(chunk[c]);
                }
            }
            (lo, hi)
        });
        self.accessor(view, FLOAT, values.len() / width, kind, false, bounds)
    }
}

/// Area-weighted vertex normals of the rest pose; vertices on no triangle get +Y so every
/// normal is unit length (the validator requires it).
pub fn vertex_normals(rest: &[DVec3], triangles: &[[u32; 3]]) -> Vec<[f32; 3]> {
    let mut acc = vec![DVec3::ZERO; rest.len()];
    for t in triangles {
        let (a, b, c) = (rest[t[0] as usize], rest[t[1] as usize], rest[t[2] as usize]);
        let n = (b - a).cross(c - a);
        for &v in t {
            acc[v as usize] += n;
        }
    }
    acc.iter()
        .map(|n| {
            let n = n.normalize_or_zero();
            let n = if n == DVec3::ZERO { DVec3::Y } else { n };
            let f = [n.x as f32, n.y as f32, n.z as f32];
            let len = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
            [f[0] / len, f[1] / len, f[2] / len]
        })
        .collect()
}

/// The joint and quantised weight of each influence slot. Joint 0 is the root; bone k is
/// joint k + 1; empty slots point at joint 0. Both skinned writers use these, so glTF and
/// USD carry the same weights.
pub(crate) fn skin_slots(inf: &rigmo::Influences, scale: u32) -> ([u32; 4], [u32; 4]) {
    let q = rigmo::skinning::quantize_weights(&inf.weights, scale);
    let mut joints = [0u32; 4];
    for slot in 0..4 {
        if q[slot] > 0 {
            joints[slot] = inf.bones[slot] + 1;
        }
    }
    (joints, q)
}

/// A JSON number for `v` with the fewest digits that read back as the same float32
/// (`3.7405384`, not the float64 `3.7405383586883545` that serde_json writes for an f32 it
/// widened): Rust's `{:e}` picks the shortest such digits, and read as a float64 they print
/// as the same digits again. For values read as written, not for accessor bounds: the
/// validator checks those against the float32 data widened to float64.
fn f32_number(v: f32) -> Value {
    format!("{v:e}").parse::<f64>().map_or(Value::Null, |x| json!(x))
}

fn f32_array(values: &[f32]) -> Value {
    Value::Array(values.iter().map(|&v| f32_number(v)).collect())
}

pub(crate) fn quat_f32(q: DQuat) -> [f32; 4] {
    let q = q.normalize();
    let f = [q.x as f32, q.y as f32, q.z as f32, q.w as f32];
    let len = f.iter().map(|v| v * v).sum::<f32>().sqrt();
    [f[0] / len, f[1] / len, f[2] / len, f[3] / len]
}

pub(crate) fn vec_f32(v: DVec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// Per-frame (translation, rotation) of a joint track, with quaternion signs kept
/// continuous so LINEAR slerp between keys takes the short way.
pub(crate) fn track(frames: impl Iterator<Item = Rigid>) -> (Vec<f32>, Vec<f32>) {
    let mut t = Vec::new();
    let mut r = Vec::new();
    let mut prev: Option<DQuat> = None;
    for m in frames {
        let mut q = m.quat();
        if let Some(p) = prev {
            if p.dot(q) < 0.0 {
                q = -q;
            }
        }
        prev = Some(q);
        t.extend_from_slice(&vec_f32(m.trans));
        r.extend_from_slice(&quat_f32(q));
    }
    (t, r)
}

/// One joint's keys, relative to its parent joint.
pub(crate) struct JointTrack {
    /// [T·3] translations.
    pub translation: Vec<f32>,
    /// [T·4] rotations (x, y, z, w), signs kept continuous.
    pub rotation: Vec<f32>,
    /// [T·3] scales (each a product of two float16 values, times the quantised positions'
    /// size in a quantised file), for a stretch node.
    pub scale: Option<Vec<f32>>,
    /// The translation is 0 in every frame (a stretched bone's joint sits at its stretch
    /// node's origin), so glTF needs no track for it.
    pub at_parent: bool,
}

/// The tracks of the root joint, of each bone's joint (bone j's is joint j + 1) and of a
/// stretch node for each stretched bone ([`Rig::is_scaled`]), in that order, from
/// [`Rig::bone_keys`]; and the stretched bones, in order. A rigid bone's joint is a child
/// of the root; a stretched one's a child of its stretch node, which is the root's child.
pub(crate) fn joint_tracks(rig: &Rig) -> (Vec<JointTrack>, Vec<usize>) {
    let plain = |(translation, rotation): (Vec<f32>, Vec<f32>)| JointTrack {
        translation,
        rotation,
        scale: None,
        at_parent: false,
    };
    let mut joints = vec![plain(track(rig.root.iter().copied()))];
    let mut stretch_nodes = Vec::new();
    let mut stretched = Vec::new();
    for j in 0..rig.bone_count() {
        let keys = rig.bone_keys(j);
        let node = plain(track(keys.iter().map(|key| Rigid::new(key.rotation, key.translation))));
        if !rig.is_scaled(j) {
            joints.push(node);
            continue;
        }
        let (translation, rotation) = track(keys.iter().map(|key| Rigid::new(key.joint_rotation, DVec3::ZERO)));
        joints.push(JointTrack {
            translation,
            rotation,
            scale: None,
            at_parent: true,
        });
        stretch_nodes.push(JointTrack {
            scale: Some(keys.iter().flat_map(|key| vec_f32(key.scale)).collect()),
            ..node
        });
        stretched.push(j);
    }
    joints.extend(stretch_nodes);
    (joints, stretched)
}

/// Builds the glTF JSON and its binary buffer.
pub fn build(mesh: &AnimatedMesh, rest: &[DVec3], rig: &Rig, opts: &GltfOptions) -> (Value, Vec<u8>) {
    let n = rest.len();
    let k = rig.bone_count();
    let t_count = rig.frame_count();
    let mut b = Builder::default();

    // Mesh: the bind positions the rig was fitted to (float32-exact).
    let bind: Vec<[f32; 3]> = rest.iter().map(|p| vec_f32(*p)).collect();
    let positions: Vec<f32> = bind.iter().flatten().copied().collect();
    // Quantised positions: q = round((p - lo) / step) in 0..=65535, one step for all three
    // axes (see the skin below for why). Read as normalised, u = q / 65535 and
    // p = lo + size·u, with size = 65535·step: `dequant` holds (lo, size).
    let mut dequant: Option<(DVec3, f64)> = None;
    let (pos_acc, nrm_acc) = if opts.quantize {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in &bind {
            for c in 0..3 {
                lo[c] = lo[c].min(p[c]);
                hi[c] = hi[c].max(p[c]);
            }
        }
        let extent = (0..3).map(|c| hi[c] - lo[c]).fold(0.0f32, f32::max);
        let step = if extent > 0.0 { extent / 65535.0 } else { 1.0 };
        let mut bytes = Vec::with_capacity(n * 8);
        let (mut qlo, mut qhi) = ([u16::MAX; 3], [0u16; 3]);
        for p in &bind {
            for c in 0..3 {
                let q = (((p[c] - lo[c]) / step).round()).clamp(0.0, 65535.0) as u16;
                qlo[c] = qlo[c].min(q);
                qhi[c] = qhi[c].max(q);
                bytes.extend_from_slice(&q.to_le_bytes());
            }
            bytes.extend_from_slice(&[0, 0]);
        }
        let pv = b.view_strided(&bytes, 8, Some(ARRAY_BUFFER));
        let pos = b.accessor(pv, UNSIGNED_SHORT, n, "VEC3", true, None);
        b.accessors[pos]["min"] = json!(qlo);
        b.accessors[pos]["max"] = json!(qhi);
        dequant = Some((DVec3::new(lo[0] as f64, lo[1] as f64, lo[2] as f64), (step * 65535.0) as f64));
        let mut nb = Vec::with_capacity(n * 4);
        for nrm in vertex_normals(rest, &mesh.triangles) {
            for c in nrm {
                nb.push(((c * 127.0).round().clamp(-127.0, 127.0) as i8) as u8);
            }
            nb.push(0);
        }
        let nv = b.view_strided(&nb, 4, Some(ARRAY_BUFFER));
        (pos, b.accessor(nv, BYTE, n, "VEC3", true, None))
    } else {
        let pos_acc = b.floats(&positions, "VEC3", Some(ARRAY_BUFFER), true);
        let normals: Vec<f32> = vertex_normals(rest, &mesh.triangles).into_iter().flatten().collect();
        (pos_acc, b.floats(&normals, "VEC3", Some(ARRAY_BUFFER), false))
    };
    let joints_u16 = k + 1 > 256;
    let mut joint_bytes = Vec::with_capacity(n * 8);
    let mut weight_bytes = Vec::with_capacity(n * 8);
    for inf in &rig.influences {
        let (joints, q) = skin_slots(inf, opts.weights.scale());
        for slot in 0..4 {
            let joint = joints[slot];
            if joints_u16 {
                joint_bytes.extend_from_slice(&(joint as u16).to_le_bytes());
            } else {
                joint_bytes.push(joint as u8);
            }
            match opts.weights {
                WeightEncoding::U16 => weight_bytes.extend_from_slice(&(q[slot] as u16).to_le_bytes()),
                WeightEncoding::U8 => weight_bytes.push(q[slot] as u8),
            }
        }
    }
    let jv = b.view(&joint_bytes, Some(ARRAY_BUFFER));
    let joints_acc = b.accessor(jv, if joints_u16 { UNSIGNED_SHORT } else { UNSIGNED_BYTE }, n, "VEC4", false, None);
    let wv = b.view(&weight_bytes, Some(ARRAY_BUFFER));
    let weights_acc = b.accessor(
        wv,
        if opts.weights == WeightEncoding::U16 {
            UNSIGNED_SHORT
        } else {
            UNSIGNED_BYTE
        },
        n,
        "VEC4",
        true,
        None,
    );
    let mut primitive = json!({
        "attributes": {"POSITION": pos_acc, "NORMAL": nrm_acc, "JOINTS_0": joints_acc, "WEIGHTS_0": weights_acc},
    });
    if mesh.triangles.is_empty() {
        primitive["mode"] = json!(0);
    } else {
        let (bytes, component): (Vec<u8>, u32) = if n < 65535 {
            (
                mesh.triangles.iter().flatten().flat_map(|&i| (i as u16).to_le_bytes()).collect(),
                UNSIGNED_SHORT,
            )
        } else {
            (
                mesh.triangles.iter().flatten().flat_map(|&i| i.to_le_bytes()).collect(),
                UNSIGNED_INT,
            )
        };
        let iv = b.view(&bytes, Some(ELEMENT_ARRAY_BUFFER));
        primitive["indices"] = json!(b.accessor(iv, component, mesh.triangles.len() * 3, "SCALAR", false, None));
        primitive["mode"] = json!(4);
    }

    // Skin: joint 0 = root (bind = identity), joint k+1 = bone k bound at its Gaussian centre
    // with the root's axes, then the stretch node of each stretched bone (bound where its
    // bone is; it carries no weight, and listing it keeps the skin's joints one tree with
    // no plain node between a joint and its parent joint).
    // Quantised positions need the dequantisation D = T(lo)·S(size) in every skinning
    // matrix. It goes into the bone nodes, not the inverse bind matrices: Blender's importer
    // drops any scale in those (edit bones have none), which moved the mesh by up to 2.5 in
    // E_RMS. With the bind at the centre in decoded units, c' = (c − lo) / size, the bone
    // node is the unquantised one with a constant uniform scale:
    // T_local·T(c)·S(size)·T(−c') = T_local·T(lo)·S(size). A uniform scale commutes with
    // the rotation Blender puts between its bones and the nodes, and with a stretch node's
    // scale above it, so it stays a plain scale there.
    let bind_center = |c: DVec3| match dequant {
        Some((lo, size)) => (c - lo) / size,
        None => c,
    };
    let (mut joint_keys, stretched) = joint_tracks(rig);
    // A stretched bone's stretch node carries the quantised positions' size in its scale
    // (a uniform factor commutes with the joint's rotation under it); its joint then needs
    // none. Blender 3.4 played fox_run's quantised file as the judge does (E_RMS 0.0060)
    // with the size here and the stretch node bound where its joint is in decoded units
    // (below); with the size on the joint it gave 0.0102, and with the stretch node bound
    // in the file's units 0.0127 (session 38).
    let node_scale = dequant.map_or(1.0, |(_, size)| size as f32);
    if node_scale != 1.0 {
        for joint in &mut joint_keys {
            if let Some(scale) = &mut joint.scale {
                scale.iter_mut().for_each(|v| *v *= node_scale);
            }
        }
    }
    let mut ibm = Vec::with_capacity(joint_keys.len() * 16);
    ibm.extend(Rigid::IDENTITY.to_cols_array_4x4().map(|v| v as f32));
    for bone in &rig.bones {
        ibm.extend(Rigid::translation(-bind_center(bone.center)).to_cols_array_4x4().map(|v| v as f32));
    }
    // A stretch node is bound where its joint is (in decoded units too), so that a client
    // that builds its bones' rest poses from the inverse bind matrices finds the joint at
    // its parent's origin, as the nodes put it.
    for &j in &stretched {
        ibm.extend(
            Rigid::translation(-bind_center(rig.bones[j].center))
                .to_cols_array_4x4()
                .map(|v| v as f32),
        );
    }
    let ibm_acc = b.floats(&ibm, "MAT4", None, false);

    // Animation tracks: root node = T_root(t); bone node = T_k,local(t) · T(c_k), split over
    // two nodes where the bone stretches ([`rigmo::BoneKey`]).
    let times: Vec<f32> = (0..t_count).map(|t| (t as f64 / mesh.fps) as f32).collect();
    let time_acc = b.floats(&times, "SCALAR", None, true);
    // Every track's keys go into one buffer view, each track an accessor at its offset into
    // it: a view per track cost about 50 bytes of JSON each (5 KB of a 140 KB file at 48
    // bones) and said nothing the accessors do not. Every track is 12·T or 8·T (quantised
    // rotations) or 16·T bytes long, so each offset is a multiple of 4 as glTF requires.
    let root_node = 1;
    let quantize = opts.quantize;
    // Joint i is node i + 1: the root, bone j at node j + 2, then the stretch nodes.
    let rotation_bytes = |rot: &[f32]| -> Vec<u8> {
        if quantize {
            rot.iter()
                .flat_map(|c| ((c * 32767.0).round().clamp(-32767.0, 32767.0) as i16).to_le_bytes())
                .collect()
        } else {
            rot.iter().flat_map(|v| v.to_le_bytes()).collect()
        }
    };
    let mut keys = Vec::new();
    // (node, translation offset, rotation offset, scale offset) into `keys`.
    let mut offsets = Vec::with_capacity(joint_keys.len());
    for (i, joint) in joint_keys.iter().enumerate() {
        let t_at = (!joint.at_parent).then(|| {
            let at = keys.len();
            keys.extend(joint.translation.iter().flat_map(|v| v.to_le_bytes()));
            at
        });
        let r_at = keys.len();
        keys.extend(rotation_bytes(&joint.rotation));
        let s_at = joint.scale.as_ref().map(|scales| {
            let at = keys.len();
            keys.extend(scales.iter().flat_map(|v| v.to_le_bytes()));
            at
        });
        offsets.push((i + 1, t_at, r_at, s_at));
    }
    let keys_view = b.view(&keys, None);
    let mut samplers = Vec::new();
    let mut channels = Vec::new();
    for &(node, t_at, r_at, s_at) in &offsets {
        let ta = t_at.map(|at| b.accessor_at(keys_view, at, FLOAT, t_count, "VEC3", false, None));
        let ra = if quantize {
            b.accessor_at(keys_view, r_at, SHORT, t_count, "VEC4", true, None)
        } else {
            b.accessor_at(keys_view, r_at, FLOAT, t_count, "VEC4", false, None)
        };
        let sa = s_at.map(|at| b.accessor_at(keys_view, at, FLOAT, t_count, "VEC3", false, None));
        for (acc, path) in ta
            .map(|ta| (ta, "translation"))
            .into_iter()
            .chain([(ra, "rotation")])
            .chain(sa.map(|sa| (sa, "scale")))
        {
            samplers.push(json!({"input": time_acc, "output": acc, "interpolation": "LINEAR"}));
            channels.push(json!({"sampler": samplers.len() - 1, "target": {"node": node, "path": path}}));
        }
    }
    // A node's own translation, rotation and scale are its first keys (glTF's defaults left
    // out).
    let first_keys = |joint: &JointTrack| {
        let mut node = serde_json::Map::new();
        if !joint.at_parent {
            node.insert("translation".into(), f32_array(&joint.translation[..3]));
        }
        node.insert("rotation".into(), f32_array(&joint.rotation[..4]));
        if let Some(scale) = &joint.scale {
            if scale[..3] != [1.0; 3] {
                node.insert("scale".into(), f32_array(&scale[..3]));
            }
        }
        node
    };
    let stretch_node = |j: usize| stretched.iter().position(|&b| b == j).map(|s| k + 2 + s);
    let mut root = first_keys(&joint_keys[0]);
    root.insert("name".into(), json!("rigmo_root"));
    root.insert(
        "children".into(),
        json!((0..k).map(|j| stretch_node(j).unwrap_or(j + 2)).collect::<Vec<_>>()),
    );
    root.insert("extras".into(), json!({"rigmo": {"role": "root", "bones": k}}));
    let mut nodes = vec![
        json!({"name": mesh.source.name.clone().unwrap_or_else(|| "mesh".into()), "mesh": 0, "skin": 0}),
        Value::Object(root),
    ];
    for (j, bone) in rig.bones.iter().enumerate() {
        let mut node = serde_json::Map::new();
        node.insert("name".into(), json!(format!("bone_{j:03}")));
        node.extend(first_keys(&joint_keys[j + 1]));
        // The quantised positions' size, a constant uniform scale on every rigid bone's
        // joint (a stretched bone's stretch node carries it).
        if node_scale != 1.0 && !joint_keys[j + 1].at_parent {
            node.insert("scale".into(), f32_array(&[node_scale; 3]));
        }
        // The Gaussians are a description for other tools, not part of the skinning: at
        // float32 precision, like every number the skinning uses.
        node.insert(
            "extras".into(),
            json!({"rigmo": {"gaussian": {
                "center": f32_array(&vec_f32(bone.center)),
                "scale": f32_array(&vec_f32(bone.scale)),
                "rotation": f32_array(&quat_f32(bone.rotation)),
            }}}),
        );
        nodes.push(Value::Object(node));
    }
    for (s, &j) in stretched.iter().enumerate() {
        let mut node = serde_json::Map::new();
        node.insert("name".into(), json!(format!("bone_{j:03}_stretch")));
        node.extend(first_keys(&joint_keys[k + 1 + s]));
        node.insert("children".into(), json!([j + 2]));
        node.insert("extras".into(), json!({"rigmo": {"role": "stretch", "bone": j}}));
        nodes.push(Value::Object(node));
    }

    let mut doc = json!({
        "asset": {"version": "2.0", "generator": opts.generator},
        "scene": 0,
        "scenes": [{"nodes": [0, root_node]}],
        "nodes": nodes,
        "meshes": [{"name": mesh.source.name.clone().unwrap_or_else(|| "mesh".into()), "primitives": [primitive]}],
        "skins": [{"name": "rigmo_skin", "joints": (1..=joint_keys.len()).collect::<Vec<_>>(), "inverseBindMatrices": ibm_acc, "skeleton": root_node}],
        "animations": [{"name": "rigmo", "samplers": samplers, "channels": channels}],
        "accessors": b.accessors,
        "bufferViews": b.views,
        "buffers": [{"byteLength": b.bin.len()}],
    });
    if opts.quantize {
        doc["extensionsUsed"] = json!(["KHR_mesh_quantization"]);
        doc["extensionsRequired"] = json!(["KHR_mesh_quantization"]);
    }
    (doc, b.bin)
}

/// A binary `.glb`.
pub fn write_glb(mesh: &AnimatedMesh, rest: &[DVec3], rig: &Rig, opts: &GltfOptions) -> Vec<u8> {
    let (doc, mut bin) = build(mesh, rest, rig, opts);
    let mut json_bytes = serde_json::to_vec(&doc).expect("glTF JSON serialises");
    while json_bytes.len() % 4 != 0 {
        json_bytes.push(b' ');
    }
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let total = 12 + 8 + json_bytes.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json_bytes.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json_bytes);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&bin);
    out
}

/// A `.gltf` JSON plus its external buffer named `bin_name` (returned as (json, bin)).
pub fn write_gltf_separate(mesh: &AnimatedMesh, rest: &[DVec3], rig: &Rig, opts: &GltfOptions, bin_name: &str) -> (Vec<u8>, Vec<u8>) {
    let (mut doc, bin) = build(mesh, rest, rig, opts);
    doc["buffers"][0]["uri"] = json!(bin_name);
    let mut text = serde_json::to_vec_pretty(&doc).expect("glTF JSON serialises");
    text.push(b'\n');
    (text, bin)
}
