//! Inference: a trained model's Gaussian bones for a whole sequence, in the sequence's own
//! coordinates, and the full-resolution skinning weights they give (the same Gaussian
//! weights, top-4 and renormalisation code the solver uses).

use super::data::{batch, prepare_window, Normalization, Surface};
use super::train::new_model;
use super::{Config, RigMoVae};
use crate::gaussian::{gaussian_weights, GaussianBone};
use crate::skinning::{resize_influences, Influences};
use crate::RigError;
use candle_core::{Device, Tensor};
use glam::{DQuat, DVec3};
use std::path::Path;

fn candle_err(e: candle_core::Error) -> RigError {
    RigError::InvalidOption {
        name: "model",
        reason: e.to_string(),
    }
}

/// Loads weights written by `Trainer::save_ema` for `cfg`. A file that does not match the
/// configuration (missing tensors, other shapes) is an error, never a silent fallback.
pub fn load(path: &Path, cfg: &Config) -> Result<RigMoVae, RigError> {
    let bytes = std::fs::read(path).map_err(|e| RigError::InvalidOption {
        name: "model",
        reason: format!("{}: {e}", path.display()),
    })?;
    load_from_bytes(&bytes, cfg).map_err(|e| RigError::InvalidOption {
        name: "model",
        reason: format!("{}: {e}", path.display()),
    })
}

/// As [`load`], from the bytes of a safetensors file (weights compiled into a binary).
pub fn load_from_bytes(bytes: &[u8], cfg: &Config) -> Result<RigMoVae, RigError> {
    let dev = Device::Cpu;
    let (model, varmap) = new_model(cfg, 0, &dev).map_err(candle_err)?;
    let tensors = candle_core::safetensors::load_buffer(bytes, &dev).map_err(candle_err)?;
    let vars = varmap.data().lock().expect("no other holder of the fresh model's variables");
    let mut names: Vec<&String> = vars.keys().collect();
    names.sort();
    for name in names {
        let tensor = tensors.get(name).ok_or_else(|| RigError::InvalidOption {
            name: "model",
            reason: format!("no tensor '{name}' (weights for another configuration?)"),
        })?;
        vars[name].set(tensor).map_err(|e| RigError::InvalidOption {
            name: "model",
            reason: format!("tensor '{name}': {e} (weights for another configuration?)"),
        })?;
    }
    drop(vars);
    Ok(model)
}

/// The first `cfg.frames` frames of [T, N, 3] (ping-pong padded when the sequence is
/// shorter, as the authors' data loader does).
fn window_frames(frames: &[[f32; 3]], n: usize, want: usize) -> Vec<[f32; 3]> {
    let t = frames.len() / n;
    let mut out = Vec::with_capacity(want * n);
    let mut idx: Vec<usize> = (0..t).collect();
    if t > 1 {
        idx.extend((1..t - 1).rev());
    }
    for f in 0..want {
        let src = if t == 1 { 0 } else { idx[f % idx.len()] };
        out.extend_from_slice(&frames[src * n..(src + 1) * n]);
    }
    out
}

/// Gaussian bones for the sequence [T, N, 3] (first frame = rest) with its `triangles`
/// (empty for a point cloud), in the sequence's coordinates.
pub fn predict_bones(model: &RigMoVae, frames: &[[f32; 3]], n: usize, triangles: &[[u32; 3]]) -> Result<Vec<GaussianBone>, RigError> {
    let cfg = &model.cfg;
    let window = window_frames(frames, n, cfg.frames);
    let (w, norm, _) = prepare_window(&window, n, Surface::Mesh(triangles), cfg);
    let b = batch(std::slice::from_ref(&w), cfg.neighbors, &Device::Cpu).map_err(candle_err)?;
    let out = model.forward(&b, None, true).map_err(candle_err)?;
    bones_to_world(&out.centers, &out.scales, &out.quats, &norm).map_err(candle_err)
}

/// Gaussian bones [1, K, 3], [1, K, 3], [1, K, 4] (w first) in normalised window
/// coordinates → bones in the sequence's own units.
pub fn bones_to_world(centers: &Tensor, scales: &Tensor, quats: &Tensor, norm: &Normalization) -> candle_core::Result<Vec<GaussianBone>> {
    let c: Vec<f32> = centers.flatten_all()?.to_vec1()?;
    let s: Vec<f32> = scales.flatten_all()?.to_vec1()?;
    let q: Vec<f32> = quats.flatten_all()?.to_vec1()?;
    let inv = 1.0 / norm.scale;
    Ok((0..c.len() / 3)
        .map(|k| GaussianBone {
            center: DVec3::new(c[3 * k] as f64, c[3 * k + 1] as f64, c[3 * k + 2] as f64) * inv + DVec3::from(norm.centre),
            scale: DVec3::new(s[3 * k] as f64, s[3 * k + 1] as f64, s[3 * k + 2] as f64) * inv,
            rotation: DQuat::from_xyzw(q[4 * k + 1] as f64, q[4 * k + 2] as f64, q[4 * k + 3] as f64, q[4 * k] as f64).normalize(),
        })
        .collect())
}

/// Full-resolution top-`max_influences` weights from predicted bones: the Gaussian weights
/// as the VAE's skinning layer computes them.
pub fn influences_from_bones(rest: &[DVec3], bones: &[GaussianBone], max_influences: usize) -> Vec<Influences> {
    let dense = gaussian_weights(rest, bones);
    resize_influences(&dense, bones.len(), max_influences)
}

/// As [`influences_from_bones`], with the paper's geodesic refinement on a mesh (§3.1.3):
/// a bone whose anchor is farther than τ along the surface loses its weight, so a hand's
/// bone does not pull a thigh it rests on. Without triangles, the plain Gaussian weights.
pub fn influences_on_surface(rest: &[DVec3], triangles: &[[u32; 3]], bones: &[GaussianBone], max_influences: usize) -> Vec<Influences> {
    if triangles.is_empty() {
        return influences_from_bones(rest, bones, max_influences);
    }
    let (lo, hi) = crate::metrics::bbox(rest);
    let diagonal = (hi - lo).length();
    let graph = crate::geodesic::SurfaceGraph::new(rest, triangles, crate::geodesic::WELD_TOLERANCE_FRACTION * diagonal);
    crate::geodesic::rig_weights(
        &graph,
        rest,
        bones,
        crate::geodesic::DEFAULT_TAU_FRACTION * diagonal,
        max_influences,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::train::{new_model, TrainConfig, Trainer};

    #[test]
    fn saved_weights_load_back_and_predict_bones_in_world_units() {
        let cfg = Config::tiny();
        let dev = Device::Cpu;
        let mut rng = crate::network::data::Rng::new(9);
        let seq = crate::network::data::generate_sequence(&mut rng, 80, 6);
        // World units far from the unit cube: bones must come back in them.
        let world: Vec<[f32; 3]> = seq.iter().map(|p| [p[0] * 50.0 + 100.0, p[1] * 50.0, p[2] * 50.0 - 20.0]).collect();
        let tr = Trainer::new(&cfg, TrainConfig::default(), &dev).unwrap();
        let path = std::env::temp_dir().join(format!("rigmo-net-{}.safetensors", std::process::id()));
        tr.save_ema(&path).unwrap();
        let model = load(&path, &cfg).unwrap();
        let bones = predict_bones(&model, &world, 80, &[]).unwrap();
        assert_eq!(bones.len(), cfg.bones);
        let (lo, hi) = crate::metrics::bbox(
            &world[..80]
                .iter()
                .map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
                .collect::<Vec<_>>(),
        );
        for b in &bones {
            assert!(
                b.center.cmpge(lo - 1.0).all() && b.center.cmple(hi + 1.0).all(),
                "{:?} outside {lo}..{hi}",
                b.center
            );
            assert!(b.scale.min_element() > 0.0);
        }
        // A file for another configuration is refused.
        assert!(load(&path, &Config::cpu()).is_err());
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn weights_on_a_surface_do_not_cross_gaps() {
        // Two parallel unit squares 0.1 apart, unconnected, and one wide bone on each.
        let mut rest = Vec::new();
        for z in [0.0, 0.1] {
            rest.extend([
                DVec3::new(0.0, 0.0, z),
                DVec3::new(1.0, 0.0, z),
                DVec3::new(1.0, 1.0, z),
                DVec3::new(0.0, 1.0, z),
            ]);
        }
        let tris = [[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]];
        let bone = |z: f64| GaussianBone {
            center: DVec3::new(0.5, 0.5, z),
            scale: DVec3::splat(2.0),
            rotation: DQuat::IDENTITY,
        };
        let bones = [bone(0.0), bone(0.1)];
        let weight_on = |inf: &Influences, k: u32| inf.iter().filter(|(j, _)| *j == k).map(|(_, w)| w).sum::<f64>();
        let plain = influences_from_bones(&rest, &bones, 4);
        assert!(
            plain.iter().all(|inf| weight_on(inf, 0) > 0.3 && weight_on(inf, 1) > 0.3),
            "{plain:?}"
        );
        let surface = influences_on_surface(&rest, &tris, &bones, 4);
        for (i, inf) in surface.iter().enumerate() {
            let own = if i < 4 { 0 } else { 1 };
            assert!((weight_on(inf, own) - 1.0).abs() < 1e-9, "vertex {i}: {inf:?}");
        }
        assert_eq!(influences_on_surface(&rest, &[], &bones, 4), plain);
    }

    #[test]
    fn a_mesh_under_the_encoder_size_is_subdivided_to_a_full_set_of_bones() {
        let cfg = Config::tiny();
        let (model, _) = new_model(&cfg, 0, &Device::Cpu).unwrap();
        // One triangle bending over three frames: fewer vertices than bones.
        let frames: Vec<[f32; 3]> = (0..3)
            .flat_map(|t| [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.1 * t as f32]])
            .collect();
        assert!(cfg.bones > 3);
        let with_mesh = predict_bones(&model, &frames, 3, &[[0, 1, 2]]).unwrap();
        assert_eq!(with_mesh.len(), cfg.bones);
        // Subdivided points stay on the triangle, and so do the bone centres (FPS anchors
        // plus offsets) roughly: inside its bounding box grown by its size.
        for b in &with_mesh {
            assert!(
                b.center.cmpge(DVec3::splat(-1.0)).all() && b.center.cmple(DVec3::splat(2.0)).all(),
                "{:?}",
                b.center
            );
        }
        // As a point cloud there is nothing to subdivide: one bone per point.
        let cloud = predict_bones(&model, &frames, 3, &[]).unwrap();
        assert_eq!(cloud.len(), 3);
    }
}
