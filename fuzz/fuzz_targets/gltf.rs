#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // Any bytes give a mesh or an error, never a panic; a mesh is internally consistent.
    if let Ok(mesh) = rigmo_converter::readers::gltf_morph::parse_gltf_morph(data, std::path::Path::new("fuzz.glb"), None, Some(10.0), None) {
        assert_eq!(mesh.frames.len(), mesh.vertices * mesh.frame_count());
    }
});
