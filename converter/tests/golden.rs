//! Golden cases in tests/golden/: read → solve → write .glb → read the file back with the
//! gltf crate → skin it with the test's own evaluator → check N, T, bones and E_RMS.

mod common;

use common::{e_rms, evaluate_glb, golden_dir};
use rigmo_converter::readers::{read_input, ReadOptions};
use rigmo_converter::writers::gltf::{write_glb, GltfOptions};
use rigmo_converter::{convert, ConvertOptions};
use serde::Deserialize;

#[derive(Deserialize)]
struct Expected {
    input: String,
    fps: f64,
    bones: usize,
    vertices: usize,
    frames: usize,
    max_e_rms: f64,
    min_bones_used: usize,
    /// A cache holding the true positions when the input is not itself one.
    truth: Option<String>,
    /// How far the reader may be from `truth`, as a fraction of the first frame's bounding
    /// box diagonal.
    #[serde(default = "default_truth_tolerance")]
    truth_tolerance: f64,
}

fn default_truth_tolerance() -> f64 {
    1e-6
}

fn run_case(name: &str) -> anyhow::Result<()> {
    let dir = golden_dir().join(name);
    let exp: Expected = serde_json::from_slice(&std::fs::read(dir.join("expected.json"))?)?;
    let mesh = read_input(
        &dir.join(&exp.input),
        &ReadOptions {
            fps: Some(exp.fps),
            ..Default::default()
        },
    )?;
    assert_eq!(mesh.vertices, exp.vertices, "{name}: N");
    assert_eq!(mesh.frame_count(), exp.frames, "{name}: T");
    if let Some(truth) = &exp.truth {
        // The reader must reproduce the independently baked positions.
        let t = read_input(
            &dir.join(truth),
            &ReadOptions {
                fps: Some(exp.fps),
                ..Default::default()
            },
        )?;
        assert_eq!(t.frames.len(), mesh.frames.len(), "{name}: truth size");
        let worst = common::max_relative_difference(&t.frames, &mesh.frames, t.vertices);
        assert!(
            worst <= exp.truth_tolerance,
            "{name}: reader differs from truth by {worst:.3e} of the diagonal"
        );
        // Same faces, same winding (each triangle up to rotation of its corners).
        let canon = |tris: &[[u32; 3]]| {
            let mut v: Vec<[u32; 3]> = tris
                .iter()
                .map(|t| {
                    let r = (0..3).min_by_key(|&k| t[k]).unwrap();
                    [t[r], t[(r + 1) % 3], t[(r + 2) % 3]]
                })
                .collect();
            v.sort();
            v
        };
        if !t.triangles.is_empty() {
            assert!(
                canon(&t.triangles) == canon(&mesh.triangles),
                "{name}: triangles differ from the truth's mesh"
            );
        }
    }
    let opts = ConvertOptions {
        solver: rigmo::SolverConfig {
            bones: exp.bones,
            ..Default::default()
        },
        ..Default::default()
    };
    let c = convert(&mesh, &opts, &mut |_| {})?;
    assert!(
        c.solve.bones_used >= exp.min_bones_used,
        "{name}: {} bones used",
        c.solve.bones_used
    );
    assert!(c.solve.bones_used <= exp.bones);
    let glb = write_glb(&mesh, &c.rest, &c.rig, &GltfOptions::default());
    let frames = evaluate_glb(&glb)?;
    assert_eq!(frames.len(), exp.frames);
    let e = e_rms(&mesh.frames, mesh.vertices, &frames);
    assert!(e <= exp.max_e_rms, "{name}: E_RMS of the written glb {e} > {}", exp.max_e_rms);
    // --quantize keeps the error within its stated bound.
    let q = write_glb(
        &mesh,
        &c.rest,
        &c.rig,
        &GltfOptions {
            quantize: true,
            ..Default::default()
        },
    );
    assert!(q.len() < glb.len(), "{name}: quantised file is not smaller");
    // Blender's importer drops any scale in an inverse bind matrix (its edit bones have
    // none), so the dequantisation must not be there: every one is a translation (every
    // joint is bound with the root's axes).
    let g = gltf::Gltf::from_slice_without_validation(&q)?;
    let buffers = gltf::import_buffers(&g.document, None, g.blob.clone())?;
    let skin = g.document.skins().next().expect("a skin");
    let ibms: Vec<[[f32; 4]; 4]> = skin
        .reader(|b| buffers.get(b.index()).map(|d| &d.0[..]))
        .read_inverse_bind_matrices()
        .expect("inverse bind matrices")
        .collect();
    for (j, m) in ibms.iter().enumerate() {
        for (col, m_col) in m.iter().take(3).enumerate() {
            for (row, v) in m_col.iter().take(3).enumerate() {
                let want = if row == col { 1.0 } else { 0.0 };
                assert!(
                    (*v as f64 - want).abs() < 1e-6,
                    "{name}: joint {j}'s inverse bind matrix has [{col}][{row}] = {v}, not {want}"
                );
            }
        }
    }
    let eq = e_rms(&mesh.frames, mesh.vertices, &evaluate_glb(&q)?);
    assert!(
        (eq - e).abs() <= rigmo_converter::writers::gltf::QUANTIZE_E_RMS_BOUND,
        "{name}: quantised E_RMS {eq} vs {e}"
    );
    println!("{name}: E_RMS {e:.5}, quantised {eq:.5}, bytes {} -> {}", glb.len(), q.len());
    // The file and the in-memory rig agree to float precision.
    assert!(
        (e - c.metrics.e_rms).abs() < 0.01 + 0.01 * e,
        "{name}: file {e} vs rig {}",
        c.metrics.e_rms
    );
    Ok(())
}

#[test]
fn golden_riggedsimple() -> anyhow::Result<()> {
    run_case("riggedsimple")
}

#[test]
fn golden_flag_md2() -> anyhow::Result<()> {
    run_case("flag_md2")
}

#[test]
fn golden_fox_walk() -> anyhow::Result<()> {
    run_case("fox_walk")
}

#[test]
fn golden_riggedsimple_abc() -> anyhow::Result<()> {
    run_case("riggedsimple_abc")
}

#[test]
fn golden_morphcube() -> anyhow::Result<()> {
    run_case("morphcube")
}

#[test]
fn every_golden_folder_has_a_test() {
    let mut names: Vec<String> = std::fs::read_dir(golden_dir())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["flag_md2", "fox_walk", "morphcube", "riggedsimple", "riggedsimple_abc"]);
}

/// The shipped network's feed-forward rig (`--init network-weights --iterations 0`) gives
/// some bones ill-conditioned motions that cancel through tiny weights; rounding the weights
/// to the file's integers used to break the cancellation (an independent evaluator scored
/// the file 0.13 where the rig in memory had 0.0000). The file must carry the rig as
/// reported, in both weight encodings.
#[test]
fn the_network_rig_is_what_its_file_carries() -> anyhow::Result<()> {
    use rigmo_converter::writers::gltf::WeightEncoding;
    let models = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
    let cfg: rigmo::network::Config = serde_json::from_slice(&std::fs::read(models.join("rigmo-cpu.json"))?)?;
    let model = rigmo::network::infer::load(&models.join("rigmo-cpu.safetensors"), &cfg)?;
    let dir = golden_dir().join("morphcube");
    let mesh = read_input(
        &dir.join("anim.pc2"),
        &ReadOptions {
            fps: Some(24.0),
            ..Default::default()
        },
    )?;
    for weights in [WeightEncoding::U16, WeightEncoding::U8] {
        let opts = ConvertOptions {
            solver: rigmo::SolverConfig {
                iterations: rigmo::Iterations::Fixed(0),
                ..Default::default()
            },
            weights,
            ..Default::default()
        };
        let c = rigmo_converter::convert_with(&mesh, &opts, Some((&model, rigmo_converter::NetworkStart::Weights)), &mut |_| {})?;
        let glb = write_glb(
            &mesh,
            &c.rest,
            &c.rig,
            &GltfOptions {
                weights,
                ..Default::default()
            },
        );
        let e = e_rms(&mesh.frames, mesh.vertices, &evaluate_glb(&glb)?);
        println!("{weights:?}: file {e:.6}, rig {:.6}", c.metrics.e_rms);
        assert!(
            (e - c.metrics.e_rms).abs() < 1e-3 + 1e-3 * e,
            "{weights:?}: file {e} vs rig {}",
            c.metrics.e_rms
        );
    }
    Ok(())
}

/// The flag_md2 golden case as read at its 10 fps.
fn flag_md2() -> anyhow::Result<rigmo_converter::AnimatedMesh> {
    let path = golden_dir().join("flag_md2").join("anim.pc2");
    Ok(read_input(
        &path,
        &ReadOptions {
            fps: Some(10.0),
            ..Default::default()
        },
    )?)
}

/// `mesh` converted with `solver` and the other options at their defaults.
fn convert_with_solver(
    mesh: &rigmo_converter::AnimatedMesh,
    solver: rigmo::SolverConfig,
) -> Result<rigmo_converter::Converted, rigmo_converter::ConvertError> {
    convert(
        mesh,
        &ConvertOptions {
            solver,
            ..Default::default()
        },
        &mut |_| {},
    )
}

/// The default solver with 16 bones, which the 106-vertex flag solves in about a second.
fn sixteen_bones() -> rigmo::SolverConfig {
    rigmo::SolverConfig {
        bones: 16,
        ..Default::default()
    }
}

#[test]
fn the_file_stores_the_bind_pose_the_rig_was_fitted_to() -> anyhow::Result<()> {
    let mesh = flag_md2()?;
    let run = |rest_iterations: rigmo::Iterations| {
        let solver = rigmo::SolverConfig {
            rest_iterations,
            ..sixteen_bones()
        };
        convert_with_solver(&mesh, solver)
    };
    let positions = |glb: &[u8]| -> anyhow::Result<Vec<[f32; 3]>> {
        let g = gltf::Gltf::from_slice_without_validation(glb)?;
        let buffers = gltf::import_buffers(&g.document, None, g.blob.clone())?;
        let prim = g
            .document
            .meshes()
            .next()
            .expect("a mesh")
            .primitives()
            .next()
            .expect("a primitive");
        common::read_positions_any(&prim, &buffers)
    };
    let as_f32 = |rest: &[glam::DVec3]| -> Vec<[f32; 3]> { rest.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect() };
    // With no bind-pose rounds the file's mesh is the input's first frame, bit for bit.
    let kept = run(rigmo::Iterations::Fixed(0))?;
    assert_eq!((kept.solve.rest_iterations, kept.solve.rest_moved), (0, 0.0));
    let glb = write_glb(&mesh, &kept.rest, &kept.rig, &GltfOptions::default());
    assert_eq!(positions(&glb)?, mesh.rest());
    // With them, it is the bind pose the rig was fitted to, and the file plays back at the
    // error convert measured, which is below the first frame's (the default rounds).
    let moved = run(rigmo::Iterations::Auto)?;
    assert!(moved.solve.rest_iterations > 0 && moved.solve.rest_moved > 0.0, "{:?}", moved.solve);
    let glb = write_glb(&mesh, &moved.rest, &moved.rig, &GltfOptions::default());
    let stored = positions(&glb)?;
    assert_eq!(stored, as_f32(&moved.rest));
    assert_ne!(stored, mesh.rest());
    let e = e_rms(&mesh.frames, mesh.vertices, &evaluate_glb(&glb)?);
    println!(
        "E_RMS {:.5} with the first frame, {:.5} refined (file {e:.5})",
        kept.metrics.e_rms, moved.metrics.e_rms
    );
    assert!(
        (e - moved.metrics.e_rms).abs() < 1e-4 + 1e-3 * e,
        "file {e} vs rig {}",
        moved.metrics.e_rms
    );
    assert!(
        moved.metrics.e_rms < kept.metrics.e_rms,
        "{} against {}",
        moved.metrics.e_rms,
        kept.metrics.e_rms
    );
    Ok(())
}

#[test]
fn more_tries_keep_the_rig_of_the_best_seed() -> anyhow::Result<()> {
    let mesh = flag_md2()?;
    let run = |seed: u64, tries: usize| {
        let solver = rigmo::SolverConfig {
            seed,
            tries,
            ..sixteen_bones()
        };
        convert_with_solver(&mesh, solver)
    };
    let singles = [run(5, 1)?, run(6, 1)?, run(7, 1)?];
    let best = run(5, 3)?;
    // The kept rig is the single solve with the lowest error (the first of equal ones),
    // to the bit, and the report names its seed.
    let lowest = singles
        .iter()
        .enumerate()
        .min_by(|(a, x), (b, y)| x.solve.scale_e_rms.total_cmp(&y.solve.scale_e_rms).then(a.cmp(b)))
        .map(|(i, _)| i)
        .expect("three solves");
    // The seeds end at different rigs here, so the choice is a real one.
    assert!(singles.iter().any(|s| s.solve.scale_e_rms != singles[0].solve.scale_e_rms));
    assert_eq!(best.solve.seed, 5 + lowest as u64);
    assert_eq!(best.solve.scale_e_rms, singles[lowest].solve.scale_e_rms);
    assert_eq!(best.metrics.e_rms, singles[lowest].metrics.e_rms);
    assert!(singles.iter().all(|s| best.metrics.e_rms <= s.metrics.e_rms + 1e-12));
    assert_eq!(singles[1].solve.seed, 6);
    // No try at all is refused, not run.
    let refused = run(5, 0).err().expect("tries = 0 is refused").to_string();
    assert!(refused.contains("tries"), "{refused}");
    Ok(())
}

/// The number literals of a JSON text that are not integers (those with a `.` or an
/// exponent), outside strings.
fn fraction_literals(text: &str) -> Vec<&str> {
    let bytes = text.as_bytes();
    let (mut out, mut i) = (Vec::new(), 0);
    while i < bytes.len() {
        match bytes[i] {
            b'"' => {
                i += 1;
                while bytes[i] != b'"' {
                    i += if bytes[i] == b'\\' { 2 } else { 1 };
                }
                i += 1;
            }
            b'-' | b'0'..=b'9' => {
                let from = i;
                while i < bytes.len() && b"0123456789.eE+-".contains(&bytes[i]) {
                    i += 1;
                }
                let literal = &text[from..i];
                if literal.contains(['.', 'e', 'E']) {
                    out.push(literal);
                }
            }
            _ => i += 1,
        }
    }
    out
}

#[test]
fn the_tracks_share_one_view_and_nodes_carry_float32_digits() -> anyhow::Result<()> {
    let mesh = flag_md2()?;
    let solver = rigmo::SolverConfig {
        iterations: rigmo::Iterations::Fixed(20),
        ..sixteen_bones()
    };
    let done = convert_with_solver(&mesh, solver)?;
    for quantize in [false, true] {
        let glb = write_glb(
            &mesh,
            &done.rest,
            &done.rig,
            &GltfOptions {
                quantize,
                ..Default::default()
            },
        );
        let json_len = u32::from_le_bytes(glb[12..16].try_into()?) as usize;
        let text = std::str::from_utf8(&glb[20..20 + json_len])?;
        let doc: serde_json::Value = serde_json::from_str(text)?;
        // Every sampler's keys lie in one buffer view, at their own offsets.
        let accessor = |i: &serde_json::Value| &doc["accessors"][i.as_u64().unwrap() as usize];
        let samplers = doc["animations"][0]["samplers"].as_array().unwrap();
        // A translation and a rotation track per rigid bone and the root; a stretched bone
        // has a rotation track on its joint (which sits at its stretch node's origin) and a
        // translation, rotation and scale track on its stretch node, the root's child and
        // the joint's parent, whose scale keys are the bone's stretches (products of two
        // float16 values), its own scale the first key. The stretch nodes follow the bones.
        let scaled = done.rig.scaled_bones();
        let k = done.rig.bone_count();
        assert!(scaled > 0, "the flag's bones all stayed rigid");
        assert_eq!(samplers.len(), 2 * (k + 1) + 2 * scaled);
        assert_eq!(doc["nodes"].as_array().unwrap().len(), k + 2 + scaled);
        let mut scale_tracks = 0;
        for ch in doc["animations"][0]["channels"].as_array().unwrap() {
            if ch["target"]["path"] != "scale" {
                continue;
            }
            scale_tracks += 1;
            let node = ch["target"]["node"].as_u64().unwrap() as usize;
            assert!(node >= k + 2, "node {node} is a bone's joint, not a stretch node");
            let j = doc["nodes"][node]["extras"]["rigmo"]["bone"].as_u64().unwrap() as usize;
            assert!(done.rig.is_scaled(j), "bone {j} has a scale track but no stretch");
            assert_eq!(doc["nodes"][node]["children"], serde_json::json!([j + 2]));
            assert!(
                doc["nodes"][j + 2].get("translation").is_none(),
                "bone {j}'s joint is off its stretch node"
            );
            let out = accessor(&samplers[ch["sampler"].as_u64().unwrap() as usize]["output"]);
            assert_eq!(
                (out["type"].as_str(), out["count"].as_u64()),
                (Some("VEC3"), Some(done.rig.frame_count() as u64))
            );
            let s = done.rig.bone_scale(0, j);
            for axis in 0..3 {
                assert_eq!(s[axis], rigmo::math::round_to_f16_pair(s[axis]));
                // A node whose first key is 1 leaves its scale out, glTF's default (a
                // quantised file's stretch nodes carry the positions' size as well).
                if !quantize {
                    let own = doc["nodes"][node]["scale"][axis].as_f64().unwrap_or(1.0);
                    assert_eq!(own as f32, s[axis] as f32, "bone {j}");
                }
            }
        }
        assert_eq!(scale_tracks, scaled);
        let views: std::collections::BTreeSet<u64> = samplers
            .iter()
            .map(|s| accessor(&s["output"])["bufferView"].as_u64().unwrap())
            .collect();
        assert_eq!(views.len(), 1, "{views:?}");
        let offsets: std::collections::BTreeSet<u64> = samplers
            .iter()
            .map(|s| accessor(&s["output"])["byteOffset"].as_u64().unwrap_or(0))
            .collect();
        assert_eq!(offsets.len(), samplers.len());
        assert!(offsets.iter().all(|o| o % 4 == 0), "{offsets:?}");
        // The nodes' numbers (transforms, scale, Gaussians) are float32 values written with
        // their own shortest digits (at most 9 significant ones; a float32 widened to
        // float64 prints with up to 17), which read back as the same float32.
        let nodes = &text[text.find("\"nodes\":").unwrap()..text.find(",\"scene\":").unwrap()];
        let literals = fraction_literals(nodes);
        assert!(literals.len() > 10 * done.rig.bone_count(), "{}", literals.len());
        for literal in literals {
            let mantissa = literal.trim_start_matches('-').split(['e', 'E']).next().unwrap();
            let digits = mantissa.replace('.', "");
            let significant = digits.trim_start_matches('0').trim_end_matches('0').len();
            assert!(significant <= 9, "{literal} has {significant} significant digits");
        }
        for (j, bone) in done.rig.bones.iter().enumerate() {
            let center = &doc["nodes"][j + 2]["extras"]["rigmo"]["gaussian"]["center"];
            let read: Vec<f32> = (0..3).map(|c| center[c].as_f64().unwrap() as f32).collect();
            assert_eq!(read, [bone.center.x as f32, bone.center.y as f32, bone.center.z as f32], "bone {j}");
        }
        // And the file still plays back at the error convert measured.
        let e = e_rms(&mesh.frames, mesh.vertices, &evaluate_glb(&glb)?);
        let bound = if quantize {
            rigmo_converter::writers::gltf::QUANTIZE_E_RMS_BOUND
        } else {
            1e-4 + 1e-3 * e
        };
        assert!(
            (e - done.metrics.e_rms).abs() <= bound,
            "quantize {quantize}: file {e} vs rig {}",
            done.metrics.e_rms
        );
    }
    Ok(())
}
