#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = crease::io::ply::parse(data);
    let _ = crease::io::bin::parse(data, crease::io::BinLayout::Xyzi);
});
