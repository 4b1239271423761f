#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = crease::io::xyz::parse(data);
    let _ = crease::io::off::parse(data);
});
