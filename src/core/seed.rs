//! Per-point seeded random streams, so results do not depend on thread scheduling.

use rand_pcg::Pcg64Mcg;

/// A generator for point `index` under the run seed `seed`; the same pair gives the same stream.
pub fn point_rng(seed: u64, index: u64) -> Pcg64Mcg {
    Pcg64Mcg::new(splitmix(seed ^ splitmix(index.wrapping_add(0x9E37_79B9_7F4A_7C15))) as u128 | 1)
}

/// A generator for a whole run under `seed`.
pub fn run_rng(seed: u64) -> Pcg64Mcg {
    point_rng(seed, u64::MAX)
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
