//! A fast tanh for the friction term of spec Eq. 4, which sits on the twin's critical path:
//! four sequential evaluations per RK4 substep, 10⁴ substeps per simulated second. libm's
//! tanh costs ~50 ns of latency here, more than the whole substep budget.
//!
//! Method: a table of cubic Taylor polynomials of tanh around the nodes k/64,
//! k = −1248..=1248, evaluated at w = 64x as p(w − k) with Estrin's scheme. The nearest node
//! is found with the 1.5·2⁵² rounding trick, so the path from argument to result is one add,
//! one subtract, one more subtract and two fused multiply-adds deep. Absolute error < 1e-9
//! (checked against libm in the tests); in the friction term C·tanh that is < 1e-8 m s⁻²,
//! eight orders below the load-noise acceleration D·σ_ξ = 1.3 m s⁻².
//!
//! `mul_add` is correctly rounded with or without hardware FMA, so the result is the same
//! bits on every machine; only the speed differs.

use std::sync::OnceLock;

/// Nodes per unit of the argument; callers pass w = SCALE · x.
pub const SCALE: f64 = 64.0;
/// Beyond |x| = 19.5, tanh(x) rounds to ±1 in f64 (1 − tanh(19.1) ≈ 5e-17).
const SATURATION: f64 = 19.5;
/// Nodes on each side of zero.
const HALF: i32 = (SATURATION * SCALE) as i32;
/// 1.5·2⁵²: adding it rounds a double of magnitude < 2⁵¹ to an integer, readable in the
/// low bits.
const ROUNDER: f64 = 6_755_399_441_055_744.0;

/// Cubic Taylor coefficients of tanh around every node, scaled for the variable w − k.
pub struct TanhTable {
    coeffs: Box<[[f64; 4]]>,
}

impl std::fmt::Debug for TanhTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "TanhTable({} nodes)", self.coeffs.len())
    }
}

/// Taylor coefficients f⁽ⁿ⁾(c)/n! of tanh at c, n = 0..=3, from T = tanh(c):
/// f' = 1 − T², f'' = −2T(1 − T²), f''' = (1 − T²)(6T² − 2).
fn taylor_at(c: f64) -> [f64; 4] {
    let t = c.tanh();
    let s = 1.0 - t * t;
    [t, s, -t * s, s * (6.0 * t * t - 2.0) / 6.0]
}

impl TanhTable {
    fn build() -> Self {
        let coeffs = (-HALF..=HALF)
            .map(|k| {
                let c = taylor_at(f64::from(k) / SCALE);
                // Polynomial in (w − k) = SCALE·(x − c): divide the j-th coefficient by SCALEʲ.
                [
                    c[0],
                    c[1] / SCALE,
                    c[2] / (SCALE * SCALE),
                    c[3] / (SCALE * SCALE * SCALE),
                ]
            })
            .collect();
        Self { coeffs }
    }

    /// The process-wide table (2,497 nodes, 80 KB; a run touches only the few near its
    /// velocities).
    pub fn get() -> &'static TanhTable {
        static TABLE: OnceLock<TanhTable> = OnceLock::new();
        TABLE.get_or_init(TanhTable::build)
    }

    /// tanh(w / SCALE), absolute error < 1e-9.
    #[inline(always)]
    pub fn tanh_scaled(&self, w: f64) -> f64 {
        if w.is_nan() || w.abs() >= SATURATION * SCALE - 0.5 {
            return if w.is_nan() { w } else { 1.0f64.copysign(w) };
        }
        let t = w + ROUNDER;
        let k = t - ROUNDER;
        let frac = w - k;
        // Low 32 bits of t hold round(w) as a two's-complement integer.
        let idx = (t.to_bits() as u32 as i32 + HALF) as usize;
        let c = &self.coeffs[idx];
        let f2 = frac * frac;
        let q0 = c[1].mul_add(frac, c[0]);
        let q1 = c[3].mul_add(frac, c[2]);
        q1.mul_add(f2, q0)
    }

    /// tanh(x), absolute error < 1e-9.
    #[inline(always)]
    pub fn tanh(&self, x: f64) -> f64 {
        self.tanh_scaled(x * SCALE)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_libm_to_1e_9() {
        let t = TanhTable::get();
        let mut worst = 0.0f64;
        let mut x = -25.0;
        while x <= 25.0 {
            worst = worst.max((t.tanh(x) - x.tanh()).abs());
            x += 1.0 / 8192.0 + 1e-9;
        }
        assert!(worst < 1e-9, "worst abs error {worst:e}");
        for x in [
            0.0,
            -0.0,
            1e-300,
            -1e-300,
            19.0,
            19.49,
            19.5,
            1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ] {
            assert!((t.tanh(x) - x.tanh()).abs() < 1e-9, "{x}");
        }
        assert!(t.tanh(f64::NAN).is_nan());
    }

    #[test]
    fn is_odd_and_monotone_to_rounding() {
        let t = TanhTable::get();
        let mut prev = -1.0;
        let mut x = -20.0;
        while x < 20.0 {
            let y = t.tanh(x);
            assert!((y + t.tanh(-x)).abs() < 1e-15, "{x}");
            assert!(y >= prev - 2e-9, "{x}");
            prev = y;
            x += 0.0007;
        }
    }
}
