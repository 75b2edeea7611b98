//! Seeding: every random stream is derived from (seed, rollout, purpose), so
//! results never depend on threads or on the order of work.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What a random stream is used for.
#[derive(Clone, Copy, Debug)]
#[repr(u64)]
pub enum Stream {
    /// The initial state.
    InitialState = 1,
    /// The sampling schedule.
    Sampling = 2,
    /// Measurement noise.
    MeasurementNoise = 3,
    /// Randomised references and other per-rollout draws.
    Scenario = 4,
    /// Disturbance torques added to the applied input.
    TorqueNoise = 5,
    /// Measurements taken for training pairs.
    PairNoise = 6,
    /// A plant's input delay drawn per episode (the vector env's randomised delays).
    Delay = 7,
}

fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The generator for `(seed, index, stream)`.
pub fn stream_rng(seed: u64, index: u64, stream: Stream) -> ChaCha8Rng {
    let key = splitmix64(splitmix64(seed) ^ splitmix64(index.wrapping_add(0x5151))) ^ splitmix64(stream as u64);
    let mut rng = ChaCha8Rng::seed_from_u64(key);
    rng.set_stream(stream as u64);
    rng
}

/// A standard normal draw (Box–Muller).
#[inline]
pub fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A uniform draw in [lo, hi).
#[inline]
pub fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    if hi > lo {
        rng.random_range(lo..hi)
    } else {
        lo
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_has_unit_moments() {
        let mut rng = stream_rng(1, 2, Stream::MeasurementNoise);
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|_| normal(&mut rng)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.01, "{var}");
    }

    #[test]
    fn streams_differ_and_repeat() {
        let a: f64 = stream_rng(0, 0, Stream::Sampling).random();
        let b: f64 = stream_rng(0, 1, Stream::Sampling).random();
        let c: f64 = stream_rng(0, 0, Stream::MeasurementNoise).random();
        let a2: f64 = stream_rng(0, 0, Stream::Sampling).random();
        assert_eq!(a, a2);
        assert!(a != b && a != c);
    }
}
