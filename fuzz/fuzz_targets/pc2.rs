#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(cache) = rigmo_converter::readers::pc2::parse_pc2(data, std::path::Path::new("fuzz.pc2")) {
        // Whatever parses must write back to the same bytes.
        assert_eq!(rigmo_converter::readers::pc2::write_pc2(&cache), data);
    }
});
