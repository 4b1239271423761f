#![no_main]
use libfuzzer_sys::fuzz_target;

// LAS/LAZ and E57: damaged scanner files must be errors, never panics or huge allocations.
fuzz_target!(|data: &[u8]| {
    let _ = crease::io::las::parse(data);
    let _ = crease::io::e57::parse(data);
});
