#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(cache) = rigmo_converter::readers::mdd::parse_mdd(data, std::path::Path::new("fuzz.mdd")) {
        assert_eq!(rigmo_converter::readers::mdd::write_mdd(&cache), data);
    }
});
