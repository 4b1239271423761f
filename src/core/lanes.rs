//! Sums over f32 slices in independent partial sums ("lanes"), which the compiler turns into
//! SIMD adds: a sequential f32 sum cannot be reordered, so it runs one add at a time.

/// Partial sums per slice: eight f32 fill one AVX register or two SSE ones.
const LANES: usize = 8;

/// Σ xs, rounded in lanes (not in the order of a sequential sum).
pub fn sum(xs: &[f32]) -> f32 {
    let mut acc = [0f32; LANES];
    let chunks = xs.chunks_exact(LANES);
    let rest: f32 = chunks.remainder().iter().sum();
    for c in chunks {
        for l in 0..LANES {
            acc[l] += c[l];
        }
    }
    acc.iter().sum::<f32>() + rest
}

/// Σ aᵢ bᵢ over the shorter slice's length, rounded in lanes.
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0f32; LANES];
    let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let rest: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..LANES {
            acc[l] += x[l] * y[l];
        }
    }
    acc.iter().sum::<f32>() + rest
}

#[cfg(test)]
mod tests {
    #[test]
    fn lane_sums_match_sequential_sums() {
        for n in [0, 1, 7, 8, 9, 100, 1001] {
            let a: Vec<f32> = (0..n).map(|i| (i as f32 * 0.37).sin()).collect();
            let b: Vec<f32> = (0..n).map(|i| (i as f32 * 0.11).cos()).collect();
            let s: f64 = a.iter().map(|&x| x as f64).sum();
            let d: f64 = a.iter().zip(&b).map(|(&x, &y)| x as f64 * y as f64).sum();
            assert!((super::sum(&a) as f64 - s).abs() < 1e-4, "{n}");
            assert!((super::dot(&a, &b) as f64 - d).abs() < 1e-4, "{n}");
        }
    }
}
