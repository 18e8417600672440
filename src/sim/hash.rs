//! Counter-based random numbers for the renderer: a pure function of
//! (seed, frame, pixel), so frames are identical for a seed whatever the
//! thread count, and pixels can be drawn in parallel.

/// SplitMix64 finalizer: a well-mixed 64-bit hash of `x`.
#[inline]
pub fn mix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// A uniform number in [0, 1) from a hash.
#[inline]
pub fn unit(h: u64) -> f64 {
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// An approximately standard-normal number from one hash: the sum of four
/// 16-bit uniforms (Irwin–Hall), rescaled to unit variance. Tails stop at
/// ±3.46σ, which sensor noise never needs to exceed.
#[inline]
pub fn normal(h: u64) -> f32 {
    let a = (h & 0xFFFF) + ((h >> 16) & 0xFFFF) + ((h >> 32) & 0xFFFF) + (h >> 48);
    // Mean 4·32767.5, variance 4·(65536² − 1)/12.
    ((a as f32) - 131_070.0) * (1.0 / 37_837.23)
}

/// Smooth value noise in 2D (for textures and haze), in [0, 1).
pub fn value_noise(seed: u64, x: f64, y: f64) -> f64 {
    let (xi, yi) = (x.floor(), y.floor());
    let (fx, fy) = (x - xi, y - yi);
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let corner = |dx: i64, dy: i64| {
        let k = (xi as i64 + dx) as u64 ^ ((yi as i64 + dy) as u64).rotate_left(32);
        unit(mix64(seed ^ mix64(k)))
    };
    let top = corner(0, 0) * (1.0 - sx) + corner(1, 0) * sx;
    let bottom = corner(0, 1) * (1.0 - sx) + corner(1, 1) * sx;
    top * (1.0 - sy) + bottom * sy
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_has_zero_mean_and_unit_variance() {
        let n = 200_000u64;
        let (mut s, mut s2) = (0.0f64, 0.0f64);
        for i in 0..n {
            let v = f64::from(normal(mix64(i)));
            s += v;
            s2 += v * v;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.01, "{var}");
    }
}
