//! USD output: the same rig written as .glb and as .usda/.usdc/.usdz must deform the mesh
//! identically. The USD files are read back by usd-core (in a separate Python process that
//! only dumps raw attribute values, plus UsdSkel's own skinning for comparison) and skinned
//! here by the test's own evaluator.
#![cfg(feature = "usd")]

mod common;

use common::{evaluate_glb, golden_dir};
use glam::{DMat4, DQuat, DVec3};
use rigmo_converter::readers::{read_input, ReadOptions};
use rigmo_converter::writers::gltf::{write_glb, GltfOptions};
use rigmo_converter::writers::usd::{build, write_usd, UsdOptions};
use rigmo_converter::{convert, ConvertOptions};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::process::Command;

const DUMP_PY: &str = r#"
import json, sys
from pxr import Usd, UsdSkel, UsdGeom
stage = Usd.Stage.Open(sys.argv[1])
root = stage.GetDefaultPrim()
skel = UsdSkel.Skeleton(root.GetChild("Skeleton"))
anim = UsdSkel.Animation(skel.GetPrim().GetChild("Animation"))
mesh = UsdGeom.Mesh(root.GetChild("Mesh"))
binding = UsdSkel.BindingAPI(mesh.GetPrim())
out = {
    "up_axis": UsdGeom.GetStageUpAxis(stage),
    "meters_per_unit": UsdGeom.GetStageMetersPerUnit(stage),
    "fps": stage.GetTimeCodesPerSecond(),
    "start": stage.GetStartTimeCode(), "end": stage.GetEndTimeCode(),
    "joints": list(skel.GetJointsAttr().Get()),
    "bind": [[m[r][c] for r in range(4) for c in range(4)] for m in skel.GetBindTransformsAttr().Get()],
    "points": [list(p) for p in mesh.GetPointsAttr().Get()],
    "indices": list(binding.GetJointIndicesPrimvar().Get()),
    "weights": list(binding.GetJointWeightsPrimvar().Get()),
    "element_size": binding.GetJointIndicesPrimvar().GetElementSize(),
    "translations": [], "rotations": [], "scales": [], "usdskel": [],
}
cache = UsdSkel.Cache()
skel_root = UsdSkel.Root(root)
cache.Populate(skel_root, Usd.TraverseInstanceProxies())
query = cache.GetSkelQuery(skel)
skinning = cache.GetSkinningQuery(mesh.GetPrim())
for t in range(int(out["start"]), int(out["end"]) + 1):
    out["translations"].append([list(v) for v in anim.GetTranslationsAttr().Get(t)])
    out["rotations"].append([[q.GetImaginary()[0], q.GetImaginary()[1], q.GetImaginary()[2], q.GetReal()] for q in anim.GetRotationsAttr().Get(t)])
    out["scales"].append([list(v) for v in anim.GetScalesAttr().Get(t)])
    xforms = query.ComputeSkinningTransforms(t)
    pts = mesh.GetPointsAttr().Get(t)
    skinning.ComputeSkinnedPoints(xforms, pts, t)
    out["usdskel"].append([list(p) for p in pts])
json.dump(out, sys.stdout)
"#;

#[derive(Deserialize)]
struct Dump {
    up_axis: String,
    meters_per_unit: f64,
    fps: f64,
    start: f64,
    end: f64,
    joints: Vec<String>,
    bind: Vec<[f64; 16]>,
    points: Vec<[f64; 3]>,
    indices: Vec<usize>,
    weights: Vec<f64>,
    element_size: usize,
    translations: Vec<Vec<[f64; 3]>>,
    rotations: Vec<Vec<[f64; 4]>>,
    scales: Vec<Vec<[f64; 3]>>,
    usdskel: Vec<Vec<[f64; 3]>>,
}

/// The Python whose usd-core rigmo itself uses: an active virtual environment, else the
/// interpreter the converter was built against.
fn python() -> PathBuf {
    match std::env::var_os("VIRTUAL_ENV") {
        Some(v) => Path::new(&v).join("bin/python"),
        None => PathBuf::from(env!("RIGMO_BUILD_PYTHON")),
    }
}

fn dump(path: &Path) -> anyhow::Result<Dump> {
    let out = Command::new(python()).arg("-c").arg(DUMP_PY).arg(path).output()?;
    anyhow::ensure!(
        out.status.success(),
        "reading {} with usd-core failed (is usd-core installed? `python3 -m pip install usd-core`):\n{}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    Ok(serde_json::from_slice(&out.stdout)?)
}

/// Linear blend skinning from the raw USD values: world joint matrices from the joint-path
/// hierarchy, times the inverse bind matrices, blended with the jointWeights.
fn skin_from_usd(d: &Dump) -> Vec<Vec<[f64; 3]>> {
    let parent: Vec<Option<usize>> = d
        .joints
        .iter()
        .map(|j| j.rfind('/').and_then(|cut| d.joints.iter().position(|p| p == &j[..cut])))
        .collect();
    // USD matrices are row-vector (p·M); glam's from_cols_array on the same 16 numbers is the
    // column-vector form.
    let inv_bind: Vec<DMat4> = d.bind.iter().map(|m| DMat4::from_cols_array(m).inverse()).collect();
    (0..d.translations.len())
        .map(|t| {
            let local: Vec<DMat4> = (0..d.joints.len())
                .map(|j| {
                    let q = d.rotations[t][j];
                    DMat4::from_scale_rotation_translation(
                        DVec3::from(d.scales[t][j]),
                        DQuat::from_xyzw(q[0], q[1], q[2], q[3]).normalize(),
                        DVec3::from(d.translations[t][j]),
                    )
                })
                .collect();
            let mut world = local.clone();
            for j in 0..d.joints.len() {
                if let Some(p) = parent[j] {
                    assert!(p < j, "USD joints must list parents first");
                    world[j] = world[p] * local[j];
                }
            }
            let skinning: Vec<DMat4> = world.iter().zip(&inv_bind).map(|(w, b)| *w * *b).collect();
            d.points
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    let mut acc = DVec3::ZERO;
                    for s in 0..d.element_size {
                        let w = d.weights[i * d.element_size + s];
                        acc += w * skinning[d.indices[i * d.element_size + s]].transform_point3(DVec3::from(*p));
                    }
                    acc.to_array()
                })
                .collect()
        })
        .collect()
}

fn max_difference(a: &[Vec<[f64; 3]>], b: &[Vec<[f64; 3]>]) -> f64 {
    assert_eq!(a.len(), b.len(), "frame counts differ");
    a.iter()
        .zip(b)
        .flat_map(|(fa, fb)| {
            assert_eq!(fa.len(), fb.len(), "vertex counts differ");
            fa.iter().zip(fb).map(|(p, q)| (DVec3::from(*p) - DVec3::from(*q)).length())
        })
        .fold(0.0, f64::max)
}

#[test]
fn usd_and_gltf_reproduce_the_same_rig() -> anyhow::Result<()> {
    let dir = golden_dir().join("fox_walk");
    let mesh = read_input(
        &dir.join("anim.pc2"),
        &ReadOptions {
            fps: Some(30.0),
            ..Default::default()
        },
    )?;
    let opts = ConvertOptions {
        solver: rigmo::SolverConfig {
            bones: 12,
            iterations: rigmo::Iterations::Fixed(4),
            restarts: 1,
            ..Default::default()
        },
        ..Default::default()
    };
    let c = convert(&mesh, &opts, &mut |_| {})?;
    // Some bones carry a scale track, so the comparison below covers USD's half3 scales.
    assert!(c.rig.scaled_bones() > 0, "every bone stayed rigid");
    let glb = evaluate_glb(&write_glb(&mesh, &c.rest, &c.rig, &GltfOptions::default()))?;
    let rig_frames: Vec<Vec<[f64; 3]>> = (0..mesh.frame_count())
        .map(|t| c.rig.deform(&c.rest, t).iter().map(|p| p.to_array()).collect())
        .collect();
    let (lo, hi) = rigmo::metrics::bbox(&c.rest);
    let diag = (hi - lo).length();

    let tmp = common::tmp("usd", "fox");
    let scene = build(&mesh, &c.rest, &c.rig, &UsdOptions::default());
    for name in ["fox.usda", "fox.usdc", "fox.usdz"] {
        let path = tmp.join(name);
        let size = write_usd(&path, &scene)?;
        assert_eq!(size, std::fs::metadata(&path)?.len());
        let d = dump(&path)?;
        assert_eq!(d.up_axis, "Y");
        assert_eq!(d.meters_per_unit, 1.0);
        assert_eq!(d.fps, 30.0);
        assert_eq!((d.start, d.end), (0.0, (mesh.frame_count() - 1) as f64));
        // The root, a joint per bone, and a stretch and a fine joint above each stretched one.
        assert_eq!(d.joints.len(), c.rig.bone_count() + 1 + 2 * c.rig.scaled_bones());
        assert_eq!(d.element_size, 4);
        let ours = skin_from_usd(&d);
        // f32 storage of points and tracks bounds the agreement, not the formulas.
        let tol = 2e-6 * diag;
        let vs_glb = max_difference(&ours, &glb);
        assert!(vs_glb < tol, "{name}: own USD skinning vs glTF differ by {vs_glb} (diag {diag})");
        // Against the in-memory rig, the files' 16-bit weights (steps of 1/65535) add up to
        // about 1.5e-5 of a displacement.
        let vs_rig = max_difference(&ours, &rig_frames);
        assert!(vs_rig < 2e-5 * diag, "{name}: own USD skinning vs the rig differ by {vs_rig}");
        let vs_usdskel = max_difference(&d.usdskel, &glb);
        assert!(vs_usdskel < tol, "{name}: UsdSkel's skinning vs glTF differ by {vs_usdskel}");
    }
    // Identical input gives identical bytes, in every USD flavour (same file name: a .usdz
    // names its inner layer after it).
    let again = tmp.join("again");
    std::fs::create_dir_all(&again)?;
    for name in ["fox.usda", "fox.usdc", "fox.usdz"] {
        write_usd(&again.join(name), &scene)?;
        let same = std::fs::read(tmp.join(name))? == std::fs::read(again.join(name))?;
        assert!(same, "{name} is not deterministic");
    }
    // Nothing but the outputs is left behind (no temp files or folders).
    let mut left: Vec<String> = std::fs::read_dir(&tmp)?
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    left.sort();
    assert_eq!(left, ["again", "fox.usda", "fox.usdc", "fox.usdz"]);
    Ok(())
}
