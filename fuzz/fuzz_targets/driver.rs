#![no_main]
//! The whole pipeline on a fuzzed OBJ (rest) + PC2 (frames): reader → convert → glb.
use libfuzzer_sys::fuzz_target;
use rigmo_converter::readers::{obj::parse_obj, pc2::parse_pc2};
use rigmo_converter::{convert, AnimatedMesh, ConvertOptions, SourceInfo};

fuzz_target!(|data: &[u8]| {
    let split = data.iter().position(|&b| b == 0xff).unwrap_or(data.len());
    let (obj, rest) = data.split_at(split);
    let Ok(mesh) = parse_obj(obj, std::path::Path::new("f.obj")) else { return };
    let Ok(cache) = parse_pc2(rest.get(1..).unwrap_or(&[]), std::path::Path::new("f.pc2")) else { return };
    if cache.points != mesh.positions.len() || cache.frames.len() > 1 << 16 {
        return;
    }
    let anim = AnimatedMesh { frames: cache.frames, triangles: mesh.triangles, vertices: cache.points, fps: 30.0, source: SourceInfo::default() };
    let mut opts = ConvertOptions::default();
    opts.solver.bones = 4;
    opts.solver.iterations = rigmo::Iterations::Fixed(3);
    // Meshes over 128 vertices go through the coarse search too (16 vertices per bone).
    opts.solver.coarse_vertices = 1;
    if let Ok(c) = convert(&anim, &opts, &mut |_| {}) {
        let _ = rigmo_converter::writers::gltf::write_glb(&anim, &c.rest, &c.rig, &Default::default());
    }
});
