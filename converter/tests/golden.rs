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
}

fn run_case(name: &str) -> anyhow::Result<()> {
    let dir = golden_dir().join(name);
    let exp: Expected = serde_json::from_slice(&std::fs::read(dir.join("expected.json"))?)?;
    let mesh = read_input(
        &dir.join(&exp.input),
        &ReadOptions {
            mesh: None,
            animation: None,
            fps: Some(exp.fps),
        },
    )?;
    assert_eq!(mesh.vertices, exp.vertices, "{name}: N");
    assert_eq!(mesh.frame_count(), exp.frames, "{name}: T");
    if let Some(truth) = &exp.truth {
        // The reader must reproduce the independently baked positions.
        let t = read_input(
            &dir.join(truth),
            &ReadOptions {
                mesh: None,
                animation: None,
                fps: Some(exp.fps),
            },
        )?;
        assert_eq!(t.frames.len(), mesh.frames.len(), "{name}: truth size");
        let worst = t
            .frames
            .iter()
            .zip(&mesh.frames)
            .map(|(a, b)| (0..3).map(|c| (a[c] - b[c]).abs()).fold(0f32, f32::max))
            .fold(0f32, f32::max);
        assert!(worst < 1e-4, "{name}: reader differs from truth by {worst}");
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
    assert_eq!(names, ["flag_md2", "fox_walk", "morphcube", "riggedsimple"]);
}
