//! The one seeded generator of the crate: SplitMix64 (Steele, Lea and
//! Flood, "Fast splittable pseudorandom number generators", 2014), a 64-bit
//! state advanced by a constant and mixed. Small, fast and well
//! distributed; every seeded draw of kitti-prep (bootstrap resamples,
//! augmentations, the trainer's initialisation and shuffles, test data)
//! comes from it, so a seed gives the same numbers on every machine and
//! thread count.

/// The golden-ratio increment of SplitMix64.
const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64. [`Rng::from_state`] starts from a raw state (the reference
/// code's seeding); [`Rng::new`] first mixes the seed with the increment,
/// so that small seeds (0, 1, 2) do not start from nearby states.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// The generator whose state is `seed` mixed with the increment.
    pub fn new(seed: u64) -> Rng {
        Rng(seed ^ GOLDEN)
    }

    /// The generator with state `state`, as the reference code seeds it
    /// (its first output for 0 is `0xE220A8397B1DCDAF`).
    pub fn from_state(state: u64) -> Rng {
        Rng(state)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(GOLDEN);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)` with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in `[a, b)`.
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.uniform()
    }

    /// Standard normal by Box-Muller (one of the pair; the other is
    /// dropped so every draw costs the same two uniforms).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform(); // (0, 1]: the log is finite
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Uniform in `0..n` (`n > 0`), without bias: the high half of a 128-bit
    /// product, drawing again in the rare case the low half falls in the
    /// part of the range that would favour some values (Lemire, "Fast
    /// random integer generation in an interval", 2019).
    pub fn below(&mut self, n: u64) -> u64 {
        assert!(n > 0, "below(0)");
        let mut m = u128::from(self.next_u64()) * u128::from(n);
        if (m as u64) < n {
            let reject_under = n.wrapping_neg() % n;
            while (m as u64) < reject_under {
                m = u128::from(self.next_u64()) * u128::from(n);
            }
        }
        (m >> 64) as u64
    }

    /// Fisher-Yates shuffle. The index is the draw modulo the range (a bias
    /// of at most `len / 2^64`), as the trainer has always shuffled, so its
    /// seeded runs keep their batches.
    pub fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            let j = (self.next_u64() % (i as u64 + 1)) as usize;
            v.swap(i, j);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_values_and_seeding() {
        // Vigna's reference splitmix64.c from state 0, first three outputs.
        let mut r = Rng::from_state(0);
        assert_eq!(
            [r.next_u64(), r.next_u64(), r.next_u64()],
            [
                0xE220_A839_7B1D_CDAF,
                0x6E78_9E6A_A1B9_65F4,
                0x06C4_5D18_8009_454F
            ]
        );
        // new() is from_state of the seed mixed with the increment.
        assert_eq!(
            Rng::new(7).next_u64(),
            Rng::from_state(7 ^ GOLDEN).next_u64()
        );
        assert_ne!(Rng::new(8).next_u64(), Rng::new(7).next_u64());
    }

    #[test]
    fn uniform_normal_below_and_shuffle_have_their_distributions() {
        let n = 30_000;
        let mut r = Rng::new(1);
        let us: Vec<f64> = (0..n).map(|_| r.uniform()).collect();
        assert!(us.iter().all(|u| (0.0..1.0).contains(u)));
        let mean_u = us.iter().sum::<f64>() / n as f64;
        assert!((mean_u - 0.5).abs() < 0.01, "{mean_u}");
        let xs: Vec<f64> = (0..n).map(|_| r.normal()).collect();
        let m = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n as f64;
        assert!(m.abs() < 0.03 && (var - 1.0).abs() < 0.05, "{m} {var}");
        let mut hist = [0u32; 3];
        for _ in 0..n {
            hist[r.below(3) as usize] += 1;
        }
        assert!(hist.iter().all(|h| (9_500..10_500).contains(h)), "{hist:?}");
        assert!((0..100)
            .map(|_| r.range(2.0, 3.0))
            .all(|v| (2.0..3.0).contains(&v)));
        let mut v: Vec<usize> = (0..10).collect();
        r.shuffle(&mut v);
        assert_ne!(v, (0..10).collect::<Vec<_>>());
        v.sort();
        assert_eq!(v, (0..10).collect::<Vec<_>>());
    }
}
