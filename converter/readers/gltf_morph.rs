//! glTF 2.0 morph-target animation (`.gltf`/`.glb`, through the `gltf` crate): the first
//! animation that drives morph weights is sampled at the sequence fps over its clip, the
//! targets are added to the base positions of all primitives of that mesh (concatenated in
//! primitive order), and the node's world transform (animated where channels drive it) is
//! applied.

use crate::ir::{AnimatedMesh, SourceInfo};
use crate::ConvertError;
use glam::{Mat4, Quat, Vec3};
use gltf::animation::{Interpolation, Property};
use std::path::Path;

pub(crate) struct Sampler {
    times: Vec<f32>,
    values: Vec<f32>,
    width: usize,
    interpolation: Interpolation,
}

impl Sampler {
    /// Value at time `t`, clamped outside the keys. Rotations are slerped by the caller's
    /// `is_rotation` flag (LINEAR) and normalised.
    fn eval(&self, t: f32, is_rotation: bool) -> Vec<f32> {
        let w = self.width;
        let n = self.times.len();
        let cubic = self.interpolation == Interpolation::CubicSpline;
        let value = |k: usize| -> &[f32] {
            if cubic {
                &self.values[(3 * k + 1) * w..(3 * k + 2) * w]
            } else {
                &self.values[k * w..(k + 1) * w]
            }
        };
        if n == 1 || t <= self.times[0] {
            return value(0).to_vec();
        }
        if t >= self.times[n - 1] {
            return value(n - 1).to_vec();
        }
        let k = self.times.partition_point(|&x| x <= t).saturating_sub(1).min(n - 2);
        let (t0, t1) = (self.times[k], self.times[k + 1]);
        let dt = t1 - t0;
        let u = if dt > 0.0 { (t - t0) / dt } else { 0.0 };
        let mut out = match self.interpolation {
            Interpolation::Step => value(k).to_vec(),
            Interpolation::Linear => {
                if is_rotation && w == 4 {
                    let a = Quat::from_slice(value(k));
                    let b = Quat::from_slice(value(k + 1));
                    a.slerp(b, u).to_array().to_vec()
                } else {
                    value(k).iter().zip(value(k + 1)).map(|(a, b)| a + (b - a) * u).collect()
                }
            }
            Interpolation::CubicSpline => {
                let (u2, u3) = (u * u, u * u * u);
                let h00 = 2.0 * u3 - 3.0 * u2 + 1.0;
                let h10 = u3 - 2.0 * u2 + u;
                let h01 = -2.0 * u3 + 3.0 * u2;
                let h11 = u3 - u2;
                let p0 = value(k);
                let p1 = value(k + 1);
                let out_tangent = &self.values[(3 * k + 2) * w..(3 * k + 3) * w];
                let in_tangent = &self.values[(3 * (k + 1)) * w..(3 * (k + 1) + 1) * w];
                (0..w)
                    .map(|c| h00 * p0[c] + h10 * dt * out_tangent[c] + h01 * p1[c] + h11 * dt * in_tangent[c])
                    .collect()
            }
        };
        if is_rotation && w == 4 {
            let len = out.iter().map(|v| v * v).sum::<f32>().sqrt();
            if len > 0.0 {
                out.iter_mut().for_each(|v| *v /= len);
            }
        }
        out
    }
}

/// Appends a primitive's triangles (lists, strips with alternating winding, fans), its
/// indices offset by `offset`; points and lines add none.
pub(crate) fn append_triangles(mode: gltf::mesh::Mode, idx: &[u32], offset: u32, triangles: &mut Vec<[u32; 3]>) {
    match mode {
        gltf::mesh::Mode::Triangles => triangles.extend(idx.chunks_exact(3).map(|t| [t[0] + offset, t[1] + offset, t[2] + offset])),
        gltf::mesh::Mode::TriangleStrip => triangles.extend(idx.windows(3).enumerate().map(|(j, t)| {
            if j % 2 == 0 {
                [t[0] + offset, t[1] + offset, t[2] + offset]
            } else {
                [t[1] + offset, t[0] + offset, t[2] + offset]
            }
        })),
        gltf::mesh::Mode::TriangleFan => {
            triangles.extend((1..idx.len().saturating_sub(1)).map(|j| [idx[0] + offset, idx[j] + offset, idx[j + 1] + offset]))
        }
        _ => {}
    }
}

/// The glTF file and the external buffers it names (for `--deps`).
pub(crate) fn source_files(doc: &gltf::Document, path: &Path, base_dir: Option<&Path>) -> Vec<std::path::PathBuf> {
    let mut files = vec![path.to_path_buf()];
    for b in doc.buffers() {
        if let gltf::buffer::Source::Uri(uri) = b.source() {
            if !uri.starts_with("data:") {
                files.push(base_dir.unwrap_or(Path::new(".")).join(uri));
            }
        }
    }
    files
}

/// Animation `i` of the file, or an error naming how many there are.
pub(crate) fn nth_animation<'a>(
    doc: &'a gltf::Document,
    i: usize,
    bad: &dyn Fn(String) -> ConvertError,
) -> Result<gltf::Animation<'a>, ConvertError> {
    doc.animations()
        .nth(i)
        .ok_or_else(|| bad(format!("--animation {i}: the file has {} animations", doc.animations().len())))
}

/// Animation channels as (target node, property, sampler).
pub(crate) type Channels = Vec<(usize, Property, Sampler)>;

/// Every channel of `anim` as (node, property, sampler), and the clip's start and end.
pub(crate) fn read_samplers<'a>(
    anim: &gltf::Animation<'a>,
    get: &(dyn Fn(gltf::Buffer<'a>) -> Option<&'a [u8]> + 'a),
    bad: &dyn Fn(String) -> ConvertError,
) -> Result<(Channels, f32, f32), ConvertError> {
    let mut samplers: Vec<(usize, Property, Sampler)> = Vec::new();
    let (mut start, mut end) = (f32::INFINITY, f32::NEG_INFINITY);
    for ch in anim.channels() {
        let reader = ch.reader(get);
        let times: Vec<f32> = reader
            .read_inputs()
            .ok_or_else(|| bad("animation sampler without input times".into()))?
            .collect();
        let values: Vec<f32> = match reader
            .read_outputs()
            .ok_or_else(|| bad("animation sampler without outputs".into()))?
        {
            gltf::animation::util::ReadOutputs::Translations(it) => it.flatten().collect(),
            gltf::animation::util::ReadOutputs::Scales(it) => it.flatten().collect(),
            gltf::animation::util::ReadOutputs::Rotations(r) => r.into_f32().flatten().collect(),
            gltf::animation::util::ReadOutputs::MorphTargetWeights(w) => w.into_f32().collect(),
        };
        if times.is_empty() || times.windows(2).any(|w| !(w[1] > w[0])) || !times.iter().all(|t| t.is_finite()) {
            return Err(bad(format!(
                "animation channel on node {} has empty or non-increasing key times",
                ch.target().node().index()
            )));
        }
        let keys = times.len()
            * if ch.sampler().interpolation() == Interpolation::CubicSpline {
                3
            } else {
                1
            };
        if values.is_empty() || !values.len().is_multiple_of(keys) {
            return Err(bad(format!(
                "animation channel on node {} has {} output values for {} keys",
                ch.target().node().index(),
                values.len(),
                times.len()
            )));
        }
        start = start.min(times[0]);
        end = end.max(times[times.len() - 1]);
        let width = values.len() / keys;
        samplers.push((
            ch.target().node().index(),
            ch.target().property(),
            Sampler {
                times,
                values,
                width,
                interpolation: ch.sampler().interpolation(),
            },
        ));
    }
    Ok((samplers, start, end))
}

/// A node's local matrix at time `t`: its animated TRS where channels drive it, else its
/// own matrix or TRS.
pub(crate) fn local_matrix(nd: &gltf::Node, samplers: &[(usize, Property, Sampler)], t: f32) -> Mat4 {
    let ni = nd.index();
    let (mut tr, mut rot, mut sc) = nd.transform().decomposed();
    let animated = samplers.iter().any(|(tg, p, _)| *tg == ni && *p != Property::MorphTargetWeights);
    if !animated {
        if let gltf::scene::Transform::Matrix { matrix: m } = nd.transform() {
            return Mat4::from_cols_array_2d(&m);
        }
    }
    for (target, prop, s) in samplers {
        if *target != ni {
            continue;
        }
        match prop {
            Property::Translation => tr.copy_from_slice(&s.eval(t, false)[..3]),
            Property::Rotation => rot.copy_from_slice(&s.eval(t, true)[..4]),
            Property::Scale => sc.copy_from_slice(&s.eval(t, false)[..3]),
            Property::MorphTargetWeights => {}
        }
    }
    Mat4::from_scale_rotation_translation(Vec3::from(sc), Quat::from_array(rot), Vec3::from(tr))
}

/// Every index one glTF object gives into another array is inside it (the gltf crate's
/// validation assumes so for some of them and would panic). Works on `.gltf` JSON and on
/// the JSON chunk of a `.glb`; anything unparsable is left to the gltf crate to report.
fn check_references(bytes: &[u8]) -> Result<(), String> {
    use serde_json::Value;
    let json: &[u8] = if bytes.starts_with(b"glTF") && bytes.len() >= 20 {
        let len = u32::from_le_bytes([bytes[12], bytes[13], bytes[14], bytes[15]]) as usize;
        match bytes.get(20..20usize.saturating_add(len)) {
            Some(j) => j,
            None => return Ok(()),
        }
    } else {
        bytes
    };
    // The gltf crate skips unknown fields without checking their UTF-8, so read lossily
    // here: the references must be checked whenever the crate would accept the file.
    let Ok(doc) = serde_json::from_str::<Value>(&String::from_utf8_lossy(json)) else {
        return Ok(());
    };
    let count = |key: &str| doc.get(key).and_then(Value::as_array).map_or(0, |a| a.len());
    let check = |v: Option<&Value>, array: &str, what: &str| -> Result<(), String> {
        match v {
            None => Ok(()),
            Some(v) => match v.as_u64() {
                Some(i) if (i as usize) < count(array) => Ok(()),
                _ => Err(format!("{what} = {v} is not an index into {array} ({} entries)", count(array))),
            },
        }
    };
    // Borrowed views: an absent or mistyped field reads as empty (the crate reports those).
    fn arr<'a>(v: &'a Value, key: &str) -> &'a [Value] {
        v.get(key).and_then(Value::as_array).map_or(&[], |a| a.as_slice())
    }
    fn values(v: &Value) -> Vec<&Value> {
        v.as_object().map_or_else(Vec::new, |o| o.values().collect())
    }
    let items = |key: &str| arr(&doc, key);
    // Enumerations the crate's validation unwraps once parsed.
    let one_of = |v: Option<&Value>, allowed: &[&str], what: &str| -> Result<(), String> {
        match v {
            Some(v) if !v.as_str().is_some_and(|s| allowed.contains(&s)) => Err(format!("{what} = {v} is not one of {allowed:?}")),
            _ => Ok(()),
        }
    };
    for a in items("accessors") {
        check(a.get("bufferView"), "bufferViews", "accessor.bufferView")?;
        one_of(
            a.get("type"),
            &["SCALAR", "VEC2", "VEC3", "VEC4", "MAT2", "MAT3", "MAT4"],
            "accessor.type",
        )?;
        if let Some(c) = a.get("componentType") {
            if !c.as_u64().is_some_and(|c| [5120, 5121, 5122, 5123, 5125, 5126].contains(&c)) {
                return Err(format!("accessor.componentType = {c} is not a glTF component type"));
            }
        }
    }
    // Relative buffer URIs are percent-decoded by the crate, which panics when the result
    // is not UTF-8.
    for b in items("buffers") {
        if let Some(uri) = b.get("uri").and_then(Value::as_str).filter(|u| !u.contains(':')) {
            let raw = uri.as_bytes();
            let mut decoded = Vec::with_capacity(raw.len());
            let mut i = 0;
            while i < raw.len() {
                let hex = |c: u8| (c as char).to_digit(16);
                match (raw[i], raw.get(i + 1).and_then(|c| hex(*c)), raw.get(i + 2).and_then(|c| hex(*c))) {
                    (b'%', Some(h), Some(l)) => {
                        decoded.push((h * 16 + l) as u8);
                        i += 3;
                    }
                    (c, _, _) => {
                        decoded.push(c);
                        i += 1;
                    }
                }
            }
            if String::from_utf8(decoded).is_err() {
                return Err(format!("buffer uri {uri:?} does not percent-decode to UTF-8"));
            }
        }
    }
    for v in items("bufferViews") {
        check(v.get("buffer"), "buffers", "bufferView.buffer")?;
    }
    for m in items("meshes") {
        for p in arr(m, "primitives") {
            for a in p.get("attributes").map(values).unwrap_or_default() {
                check(Some(a), "accessors", "primitive attribute")?;
            }
            check(p.get("indices"), "accessors", "primitive.indices")?;
            if let Some(m) = p.get("mode") {
                if m.as_u64().is_none_or(|m| m > 6) {
                    return Err(format!("primitive.mode = {m} is not a glTF primitive mode"));
                }
            }
            for t in arr(p, "targets") {
                for a in values(t) {
                    check(Some(a), "accessors", "morph target attribute")?;
                }
            }
        }
    }
    for n in items("nodes") {
        check(n.get("mesh"), "meshes", "node.mesh")?;
        check(n.get("skin"), "skins", "node.skin")?;
        for c in arr(n, "children") {
            check(Some(c), "nodes", "node.children")?;
        }
    }
    for s in items("skins") {
        check(s.get("inverseBindMatrices"), "accessors", "skin.inverseBindMatrices")?;
        for j in arr(s, "joints") {
            check(Some(j), "nodes", "skin.joints")?;
        }
    }
    for s in items("scenes") {
        for n in arr(s, "nodes") {
            check(Some(n), "nodes", "scene.nodes")?;
        }
    }
    for a in items("animations") {
        let samplers = arr(a, "samplers");
        for s in samplers {
            check(s.get("input"), "accessors", "sampler.input")?;
            check(s.get("output"), "accessors", "sampler.output")?;
            one_of(s.get("interpolation"), &["LINEAR", "STEP", "CUBICSPLINE"], "sampler.interpolation")?;
        }
        for c in arr(a, "channels") {
            if let Some(i) = c.get("sampler") {
                if i.as_u64().is_none_or(|i| i as usize >= samplers.len()) {
                    return Err(format!("channel.sampler = {i} is not one of {} samplers", samplers.len()));
                }
            }
            check(c.get("target").and_then(|t| t.get("node")), "nodes", "channel.target.node")?;
            let target_path = c.get("target").and_then(|t| t.get("path"));
            one_of(target_path, &["translation", "rotation", "scale", "weights"], "channel.target.path")?;
            // Output component types the crate's animation reader handles for each path.
            let output_type = c
                .get("sampler")
                .and_then(Value::as_u64)
                .and_then(|i| samplers.get(i as usize))
                .and_then(|s| s.get("output"))
                .and_then(Value::as_u64)
                .and_then(|i| doc["accessors"].get(i as usize))
                .and_then(|a| a.get("componentType"))
                .and_then(Value::as_u64);
            let allowed: &[u64] = match target_path.and_then(Value::as_str) {
                Some("translation") | Some("scale") => &[5126],
                Some("rotation") | Some("weights") => &[5120, 5121, 5122, 5123, 5126],
                _ => &[5120, 5121, 5122, 5123, 5125, 5126],
            };
            if let Some(t) = output_type {
                if !allowed.contains(&t) {
                    return Err(format!(
                        "a {} channel's output has component type {t}",
                        target_path.unwrap_or(&Value::Null)
                    ));
                }
            }
        }
    }
    check(doc.get("scene"), "scenes", "scene")?;
    Ok(())
}

/// `animation`: the clip to sample (index into the file's animations); default: the first
/// one that drives morph weights.
pub fn read_gltf_morph(path: &Path, fps: Option<f64>, animation: Option<usize>) -> Result<AnimatedMesh, ConvertError> {
    let bytes = std::fs::read(path).map_err(|e| ConvertError::io(path, e))?;
    parse_gltf_morph(&bytes, path, Some(path.parent().unwrap_or(Path::new("."))), fps, animation)
}

/// As [`read_gltf_morph`] on bytes already read; external buffers resolve against
/// `base_dir` (with `None`, only embedded and GLB buffers load; the fuzzer uses that).
pub fn parse_gltf_morph(
    bytes: &[u8],
    path: &Path,
    base_dir: Option<&Path>,
    fps: Option<f64>,
    animation: Option<usize>,
) -> Result<AnimatedMesh, ConvertError> {
    let bad = |m: String| ConvertError::invalid(path, m);
    // glTF JSON must not start with a byte-order mark, but the spec lets readers ignore
    // one, and some text editors add it on save; a GLB starts with its magic instead.
    let bytes = super::without_utf8_bom(bytes);
    check_references(bytes).map_err(|m| bad(format!("not a valid glTF file: {m}")))?;
    // The gltf crate's validation indexes some arrays unchecked; `check_references` rules
    // out what is known, and a panic on anything else still becomes an error.
    let parsed = std::panic::catch_unwind(|| gltf::Gltf::from_slice(bytes))
        .map_err(|_| bad("not a valid glTF file (the glTF parser failed on it)".into()))?;
    let gltf = parsed.map_err(|e| match e {
        gltf::Error::Io(io) => ConvertError::io(path, io),
        other => bad(format!("not a readable glTF file: {other}")),
    })?;
    let buffers =
        gltf::import_buffers(&gltf.document, base_dir, gltf.blob.clone()).map_err(|e| bad(format!("cannot load buffers: {e}")))?;
    let doc = &gltf.document;
    let get = |b: gltf::Buffer| buffers.get(b.index()).map(|d| &d.0[..]);

    // The first animation with a morph-weights channel, and the node it drives.
    let weights_target = |a: &gltf::Animation| {
        a.channels()
            .find(|c| c.target().property() == Property::MorphTargetWeights)
            .map(|c| c.target().node().index())
    };
    // No morph-weight animation but a skinned mesh: bake the skin instead.
    let chosen_drives_weights = match animation {
        Some(i) => doc.animations().nth(i).map(|a| weights_target(&a).is_some()),
        None => Some(doc.animations().any(|a| weights_target(&a).is_some())),
    };
    if chosen_drives_weights == Some(false) {
        if let Some(skinned) = doc.nodes().find(|n| n.skin().is_some() && n.mesh().is_some()) {
            return super::gltf_skin::bake_skin(doc, &buffers, &skinned, path, base_dir, fps, animation);
        }
    }
    let (anim, node_index) = match animation {
        Some(i) => {
            let a = nth_animation(doc, i, &bad)?;
            let node = weights_target(&a).ok_or_else(|| bad(format!("animation {i} does not drive morph target weights")))?;
            (a, node)
        }
        None => doc
            .animations()
            .find_map(|a| weights_target(&a).map(|n| (a.clone(), n)))
            .ok_or_else(|| bad("no animation drives morph target weights and no node has a skinned mesh (rigmo reads morph-target or skinned animation from glTF)".into()))?,
    };
    let node = doc
        .nodes()
        .nth(node_index)
        .ok_or_else(|| bad("animation targets a missing node".into()))?;
    let mesh = node
        .mesh()
        .ok_or_else(|| bad(format!("node {node_index} has morph weights animated but no mesh")))?;

    let (samplers, start, end) = read_samplers(&anim, &get, &bad)?;
    let fps = fps.unwrap_or(super::DEFAULT_FPS);
    let frame_count = (((end - start) as f64) * fps + 1e-6).floor() as usize + 1;
    if frame_count > 1_000_000 {
        return Err(bad(format!("clip of {:.1} s at {fps} fps is too long", end - start)));
    }

    // Base positions, targets and triangles of every primitive.
    let mut base: Vec<[f32; 3]> = Vec::new();
    let mut targets: Vec<Vec<[f32; 3]>> = Vec::new();
    let mut triangles = Vec::new();
    let target_count = mesh.primitives().map(|p| p.morph_targets().len()).max().unwrap_or(0);
    targets.resize(target_count, Vec::new());
    for prim in mesh.primitives() {
        let reader = prim.reader(get);
        let offset = base.len() as u32;
        let pos: Vec<[f32; 3]> = reader
            .read_positions()
            .ok_or_else(|| {
                bad(format!(
                    "mesh '{}' primitive {} has no POSITION",
                    mesh.name().unwrap_or(""),
                    prim.index()
                ))
            })?
            .collect();
        let n = pos.len();
        let idx: Vec<u32> = match reader.read_indices() {
            Some(i) => i.into_u32().collect(),
            None => (0..n as u32).collect(),
        };
        if let Some(&b) = idx.iter().find(|&&i| i as usize >= n) {
            return Err(bad(format!(
                "primitive {} index {b} is out of range (it has {n} vertices)",
                prim.index()
            )));
        }
        append_triangles(prim.mode(), &idx, offset, &mut triangles);
        let mut prim_targets = reader.read_morph_targets();
        for (j, tgt) in targets.iter_mut().enumerate() {
            let d: Vec<[f32; 3]> = match prim_targets.next() {
                Some((Some(p), _, _)) => p.collect(),
                _ => vec![[0.0; 3]; n],
            };
            if d.len() != n {
                return Err(bad(format!(
                    "primitive {} morph target {j} has {} positions, expected {n}",
                    prim.index(),
                    d.len()
                )));
            }
            tgt.extend(d);
        }
        base.extend(pos);
    }
    let n = base.len();
    let default_weights: Vec<f32> = node
        .weights()
        .or(mesh.weights())
        .map(|w| w.to_vec())
        .unwrap_or_else(|| vec![0.0; target_count]);

    // Parent chain, root first, for the world transform.
    let mut parent = vec![None; doc.nodes().len()];
    for p in doc.nodes() {
        for c in p.children() {
            parent[c.index()] = Some(p.index());
        }
    }
    let mut chain = vec![node_index];
    while let Some(p) = parent[*chain.last().unwrap()] {
        chain.push(p);
    }
    chain.reverse();

    let mut frames = Vec::with_capacity(n * frame_count);
    for f in 0..frame_count {
        let t = (start as f64 + f as f64 / fps) as f32;
        let mut weights = default_weights.clone();
        let mut world = Mat4::IDENTITY;
        for &ni in &chain {
            world *= local_matrix(&doc.nodes().nth(ni).unwrap(), &samplers, t);
        }
        for (target, prop, s) in &samplers {
            if *target == node_index && *prop == Property::MorphTargetWeights {
                for (w, x) in weights.iter_mut().zip(s.eval(t, false)) {
                    *w = x;
                }
            }
        }
        for i in 0..n {
            let mut p = Vec3::from(base[i]);
            for (j, tgt) in targets.iter().enumerate() {
                let w = weights.get(j).copied().unwrap_or(0.0);
                if w != 0.0 {
                    p += w * Vec3::from(tgt[i]);
                }
            }
            frames.push(world.transform_point3(p).to_array());
        }
    }
    Ok(gltf_sequence(doc, path, base_dir, &mesh, &node, frames, n, triangles, fps))
}

/// The sequence a glTF reader returns: positions [T, N] of `mesh` on `node`, Y up.
#[allow(clippy::too_many_arguments)]
pub(crate) fn gltf_sequence(
    doc: &gltf::Document,
    path: &Path,
    base_dir: Option<&Path>,
    mesh: &gltf::Mesh,
    node: &gltf::Node,
    frames: Vec<[f32; 3]>,
    vertices: usize,
    triangles: Vec<[u32; 3]>,
    fps: f64,
) -> AnimatedMesh {
    AnimatedMesh {
        vertices,
        frames,
        triangles,
        fps,
        source: SourceInfo {
            path: path.to_path_buf(),
            format: "gltf".into(),
            name: mesh.name().map(String::from).or(node.name().map(String::from)),
            up_axis: Some("Y".into()),
            files: source_files(doc, path, base_dir),
            warnings: Vec::new(),
        },
    }
}

#[cfg(test)]
mod reject_tests {
    use super::*;

    fn parse(json: &str) -> Result<AnimatedMesh, ConvertError> {
        parse_gltf_morph(json.as_bytes(), Path::new("t.gltf"), None, Some(10.0), None)
    }

    #[test]
    fn a_byte_order_mark_before_the_json_is_ignored() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/golden/morphcube");
        let json = std::fs::read(dir.join("AnimatedMorphCube.gltf")).unwrap();
        let plain = parse_gltf_morph(&json, Path::new("c.gltf"), Some(&dir), Some(10.0), None).unwrap();
        let marked = [&b"\xef\xbb\xbf"[..], &json].concat();
        let read = parse_gltf_morph(&marked, Path::new("c.gltf"), Some(&dir), Some(10.0), None).unwrap();
        assert_eq!(
            (read.vertices, &read.frames, &read.triangles),
            (plain.vertices, &plain.frames, &plain.triangles)
        );
        assert!(plain.vertices > 0 && plain.frames.len() > plain.vertices);
    }

    /// Each of these made the gltf crate panic (found by `cargo fuzz run gltf`); they must
    /// be refused with an error that says what is wrong.
    #[test]
    fn files_the_gltf_crate_would_panic_on_are_refused() {
        let cases = [
            (
                r#"{"asset":{"version":"2.0"},"meshes":[{"primitives":[{"attributes":{"POSITION":0}}]}]}"#,
                "accessors",
            ),
            (
                r#"{"asset":{"version":"2.0"},"nodes":[{}],"accessors":[{"componentType":5126,"count":1,"type":"SCALAR"}],
                   "animations":[{"samplers":[{"input":0,"output":0}],"channels":[{"sampler":0,"target":{"node":0,"path":"wigehts"}}]}]}"#,
                "channel.target.path",
            ),
            (
                r#"{"asset":{"version":"2.0"},"nodes":[{}],"accessors":[{"componentType":5126,"count":1,"type":"SCALAR"},{"componentType":5125,"count":1,"type":"SCALAR"}],
                   "animations":[{"samplers":[{"input":0,"output":1}],"channels":[{"sampler":0,"target":{"node":0,"path":"weights"}}]}]}"#,
                "component type 5125",
            ),
            (
                r#"{"asset":{"version":"2.0"},"buffers":[{"byteLength":4,"uri":"a%ff.bin"}]}"#,
                "percent-decode",
            ),
            (
                r#"{"asset":{"version":"2.0"},"accessors":[{"componentType":7,"count":1,"type":"SCALAR"}]}"#,
                "componentType",
            ),
        ];
        for (json, why) in cases {
            match parse(json) {
                Err(ConvertError::Invalid { message, .. }) => assert!(message.contains(why), "{message}"),
                other => panic!("expected an error about {why}, got {:?}", other.map(|m| m.vertices)),
            }
        }
    }
}
