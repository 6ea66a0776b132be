#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // Any input must give a mesh or an error, never a panic or a hang.
    if let Ok(mesh) = rigmo_converter::readers::alembic::parse_alembic(data, std::path::Path::new("fuzz.abc"), None, None) {
        assert_eq!(mesh.frames.len(), mesh.vertices * mesh.frame_count());
    }
});
