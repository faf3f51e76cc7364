//! Small deterministic generators for the randomised GPU tests, so a failing case reproduces
//! by its seed and index. Two generators, so each test keeps drawing the cases its seeds always
//! drew; both share the derived draws of [`Draw`].

use glam::DVec3;

/// Draws built on a uniform `next` in [0, 1).
pub trait Draw {
    /// Uniform in [0, 1).
    fn next(&mut self) -> f64;

    /// Uniform in [a, b).
    fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.next()
    }

    /// Uniform in the box from `lo` to `hi`.
    fn point(&mut self, lo: DVec3, hi: DVec3) -> DVec3 {
        DVec3::new(
            self.range(lo.x, hi.x),
            self.range(lo.y, hi.y),
            self.range(lo.z, hi.z),
        )
    }

    /// Each channel uniform in [0, 1).
    fn colour(&mut self) -> DVec3 {
        DVec3::new(self.next(), self.next(), self.next())
    }

    /// A unit vector, uniform on the sphere (rejection from the ball, away from its centre so
    /// the normalisation is exact enough).
    fn unit(&mut self) -> DVec3 {
        loop {
            let v = DVec3::new(
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
            );
            let len = v.length();
            if len > 0.1 && len <= 1.0 {
                return v / len;
            }
        }
    }
}

/// xorshift64* (a seed must not be 0).
pub struct XorShift(pub u64);

impl Draw for XorShift {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// SplitMix64.
pub struct SplitMix(pub u64);

impl Draw for SplitMix {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}
