//! The muscle's equations as pure functions of the parameters: the Schulte force (spec Eq. 1),
//! the mechanics (spec Eq. 2-4, paper Eq. 18), the wall thickness (spec Eq. 10-12) and the
//! resistance reading (spec Eq. 14). [`Muscle`] precomputes the constants once.

use super::params::{PamParams, ValveLaw};
use super::tanh::{TanhTable, SCALE as TANH_SCALE};

/// Millimetres per metre: the mechanics integrate x in m, the geometry works in mm.
pub const MM_PER_M: f64 = 1000.0;

/// Runs `f` in a context compiled for hardware fused multiply-add where the CPU has it.
/// The hot loops use `mul_add`, which is correctly rounded either way (libm's `fma`
/// otherwise), so results are the same bits on every machine; only the speed differs.
#[inline(always)]
pub fn with_fma<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "fma")]
        fn run<R>(f: impl FnOnce() -> R) -> R {
            f()
        }
        if std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU supports FMA, checked just above.
            return unsafe { run(f) };
        }
    }
    f()
}

/// Constants of the muscle derived once from checked [`PamParams`].
#[derive(Debug, Clone)]
pub struct Muscle {
    /// A, s⁻².
    pub a_per_s2: f64,
    /// B, s⁻¹.
    pub b_per_s: f64,
    /// C, m s⁻².
    pub c_m_per_s2: f64,
    /// D, kg⁻¹.
    pub d_per_kg: f64,
    /// 1/v_s, s m⁻¹.
    pub inv_creep_s_per_m: f64,
    /// l_n, mm.
    pub rest_length_mm: f64,
    /// l₀, mm.
    pub l0_mm: f64,
    /// η_F π D₀² / (4 sin²θ₀): the Schulte force per MPa before the length factor, N MPa⁻¹.
    pub force_per_mpa_n: f64,
    /// 3 cos²θ₀ / l₀², mm⁻².
    pub length_factor_per_mm2: f64,
    /// r₀, mm.
    pub r0_mm: f64,
    /// d₀ = R(l₀) − r₀, mm.
    pub d0_mm: f64,
    /// V = π(R₀² − r₀²) l₀, mm³.
    pub wall_volume_mm3: f64,
    /// κ_e = slope / d₀, mm⁻¹.
    pub kappa_e_per_mm: f64,
    /// Outer diameter slope and intercept (paper Eq. 12).
    pub outer_slope: f64,
    /// Outer diameter intercept, mm.
    pub outer_intercept_mm: f64,
    /// Valve law.
    pub valve: ValveLaw,
    /// p_ref of the orifice law, MPa.
    pub orifice_reference_mpa: f64,
    /// p_floor of the orifice law, MPa.
    pub orifice_floor_mpa: f64,
    /// tanh of the friction term.
    pub tanh: &'static TanhTable,
}

impl Muscle {
    /// Derives the constants. `params` must have passed [`PamParams::check`].
    pub fn new(params: &PamParams) -> Self {
        let sin2 = params.braid_angle_rad.sin().powi(2);
        let cos2 = params.braid_angle_rad.cos().powi(2);
        let r0_outer = params.outer_radius_mm(params.equilibrium_length_mm);
        let d0 = r0_outer - params.inner_radius_mm;
        Self {
            a_per_s2: params.stiffness_a_per_s2,
            b_per_s: params.damping_b_per_s,
            c_m_per_s2: params.coulomb_c_m_per_s2,
            d_per_kg: params.inverse_mass_d_per_kg,
            inv_creep_s_per_m: 1.0 / params.creep_velocity_m_per_s,
            rest_length_mm: params.rest_length_mm,
            l0_mm: params.equilibrium_length_mm,
            force_per_mpa_n: params.force_efficiency * std::f64::consts::PI * params.inner_diameter_mm.powi(2)
                / (4.0 * sin2),
            length_factor_per_mm2: 3.0 * cos2 / params.equilibrium_length_mm.powi(2),
            r0_mm: params.inner_radius_mm,
            d0_mm: d0,
            wall_volume_mm3: std::f64::consts::PI
                * (r0_outer.powi(2) - params.inner_radius_mm.powi(2))
                * params.equilibrium_length_mm,
            kappa_e_per_mm: params.extension_thickness_slope / d0,
            outer_slope: params.outer_diameter_slope,
            outer_intercept_mm: params.outer_diameter_intercept_mm,
            valve: params.valve,
            orifice_reference_mpa: params.orifice_reference_mpa,
            orifice_floor_mpa: params.orifice_floor_mpa,
            tanh: TanhTable::get(),
        }
    }

    /// Schulte / Chou–Hannaford force, spec Eq. 1 (paper Eq. 17 with its squares restored):
    /// F_pre(l, p) = η_F (π D₀² p / (4 sin²θ₀)) (3 (l/l₀)² cos²θ₀ − 1), in N for p in MPa.
    #[inline]
    pub fn pressure_force_n(&self, length_mm: f64, pressure_mpa: f64) -> f64 {
        self.force_per_mpa_n * pressure_mpa * (self.length_factor_per_mm2 * length_mm * length_mm - 1.0)
    }

    /// Length l = l_n + x in mm for a displacement x in m.
    #[inline]
    pub fn length_mm(&self, x_m: f64) -> f64 {
        self.rest_length_mm + MM_PER_M * x_m
    }

    /// Acceleration of spec Eq. 3 (paper Eq. 18), m s⁻²:
    /// v̇ = −A x − B v − C tanh(v/v_s) + D (F_ex − F_pre(l_n + x, p)).
    #[inline]
    pub fn acceleration_m_per_s2(&self, x_m: f64, v_m_per_s: f64, pressure_mpa: f64, load_n: f64) -> f64 {
        -self.a_per_s2 * x_m - self.b_per_s * v_m_per_s - self.c_m_per_s2 * (v_m_per_s * self.inv_creep_s_per_m).tanh()
            + self.d_per_kg * (load_n - self.pressure_force_n(self.length_mm(x_m), pressure_mpa))
    }

    /// One classical RK4 step of length `h` for (x, v) of spec Eq. 2-3, with p and the load
    /// held (spec 1.8). The hot path of the twin.
    ///
    /// The stages are the textbook ones; only the evaluation order is arranged for speed:
    /// F_pre is expanded as c (q l² − 1), and each stage's friction argument v_k/v_s is
    /// formed as (v + αR_{k−1})/v_s − β tanh_{k−1} (R: the friction-free acceleration), so
    /// the only work between two tanh evaluations is one fused multiply-add.
    #[inline(always)]
    pub fn rk4_substep(&self, x: f64, v: f64, pressure_mpa: f64, load_n: f64, h: f64) -> (f64, f64) {
        let tanh = self.tanh;
        let c = self.force_per_mpa_n * pressure_mpa;
        let (a, b, cc, ln, ivs) = (
            self.a_per_s2,
            self.b_per_s,
            self.c_m_per_s2,
            self.rest_length_mm,
            self.inv_creep_s_per_m,
        );
        let drive = self.d_per_kg * (load_n + c);
        let dq = self.d_per_kg * c * self.length_factor_per_mm2;
        // Friction-free acceleration: −A x − B v + D F_ex − D c (q l² − 1).
        let rest = |x: f64, v: f64| -> f64 {
            let l = MM_PER_M.mul_add(x, ln);
            (-dq * l).mul_add(l, (-b).mul_add(v, (-a).mul_add(x, drive)))
        };
        let hh = 0.5 * h;
        // Friction arguments are passed to the table pre-scaled: w = SCALE · v / v_s.
        let ivs = ivs * TANH_SCALE;
        let ws = v * ivs;
        let beta = hh * cc * ivs;
        // Stage 1.
        let t1 = tanh.tanh_scaled(ws);
        let r1 = rest(x, v);
        let k1v = (-cc).mul_add(t1, r1);
        // Stage 2: v2 = v + h/2 k1v, so w2 = (v + h/2 r1)/v_s − β t1.
        let v2 = hh.mul_add(k1v, v);
        let x2 = hh.mul_add(v, x);
        let t2 = tanh.tanh_scaled((-beta).mul_add(t1, (hh * ivs).mul_add(r1, ws)));
        let r2 = rest(x2, v2);
        let k2v = (-cc).mul_add(t2, r2);
        // Stage 3: v3 = v + h/2 k2v.
        let v3 = hh.mul_add(k2v, v);
        let x3 = hh.mul_add(v2, x);
        let t3 = tanh.tanh_scaled((-beta).mul_add(t2, (hh * ivs).mul_add(r2, ws)));
        let r3 = rest(x3, v3);
        let k3v = (-cc).mul_add(t3, r3);
        // Stage 4: v4 = v + h k3v.
        let v4 = h.mul_add(k3v, v);
        let x4 = h.mul_add(v3, x);
        let t4 = tanh.tanh_scaled((-2.0 * beta).mul_add(t3, (h * ivs).mul_add(r3, ws)));
        let r4 = rest(x4, v4);
        let h6 = h / 6.0;
        // v' = v + h/6 (k1 + 2k2 + 2k3 + r4) − h/6 C t4: the last tanh enters by one FMA.
        let v_rest = h6.mul_add(2.0f64.mul_add(k2v + k3v, k1v + r4), v);
        (
            h6.mul_add(2.0f64.mul_add(v2 + v3, v + v4), x),
            (-h6 * cc).mul_add(t4, v_rest),
        )
    }

    /// Static equilibrium displacement x (m) at v = 0: A x = D (F_ex − F_pre(l_n + x, p)),
    /// a quadratic in l solved in closed form (spec 1.8, initialisation).
    pub fn static_displacement_m(&self, pressure_mpa: f64, load_n: f64) -> f64 {
        // In mm: k (l − l_n) = F − c p (q l² − 1), k = A / (D · 1000) N/mm.
        let k = self.a_per_s2 / (self.d_per_kg * MM_PER_M);
        let cp = self.force_per_mpa_n * pressure_mpa;
        let qa = cp * self.length_factor_per_mm2;
        let rhs = k * self.rest_length_mm + load_n + cp;
        let length_mm = if qa.abs() < 1e-12 {
            rhs / k
        } else {
            (-k + (k * k + 4.0 * qa * rhs).sqrt()) / (2.0 * qa)
        };
        (length_mm - self.rest_length_mm) / MM_PER_M
    }

    /// Outer radius R(l), mm (spec Eq. 10: paper Eq. 12 read as a diameter, halved).
    #[inline]
    pub fn outer_radius_mm(&self, length_mm: f64) -> f64 {
        (self.outer_slope * length_mm + self.outer_intercept_mm) / 2.0
    }

    /// Relaxed wall thickness d(l), mm, spec Eq. 11-12:
    /// l < l₀: d = R(l) − √(R(l)² − V/(π l)) (constant rubber volume, paper Eq. 13);
    /// l ≥ l₀: d = d₀ exp(−κ_e (l − l₀)). Peaks at l₀ with d = d₀.
    #[inline]
    pub fn thickness_mm(&self, length_mm: f64) -> f64 {
        if length_mm < self.l0_mm {
            let r = self.outer_radius_mm(length_mm);
            let inner2 = r * r - self.wall_volume_mm3 / (std::f64::consts::PI * length_mm);
            // Very short muscles would leave no bore; the wall then fills the tube.
            r - inner2.max(0.0).sqrt()
        } else {
            self.d0_mm * (-self.kappa_e_per_mm * (length_mm - self.l0_mm)).exp()
        }
    }

    /// Noise-free resistance reading, spec Eq. 14:
    /// y_R = R_ref [1 + γ (d_f − k_p p − d₀)/d₀ − γ_s (d_s − d₀)/d₀].
    #[inline]
    pub fn resistance_ohm(
        &self,
        params: &PamParams,
        fast_thickness_mm: f64,
        slow_thickness_mm: f64,
        pressure_mpa: f64,
    ) -> f64 {
        let d0 = self.d0_mm;
        params.resistance_ref_ohm
            * (1.0
                + params.resistance_fast_gain
                    * (fast_thickness_mm - params.wall_compression_mm_per_mpa * pressure_mpa - d0)
                    / d0
                - params.resistance_slow_gain * (slow_thickness_mm - d0) / d0)
    }

    /// Rate factor of the orifice law (spec 1.5): √(p_ref/(|u − p| + p_floor)), p_ref = 0.2
    /// and p_floor = 0.005 MPa in the spec; 1 for the other valve laws.
    #[inline]
    pub fn valve_rate_factor(&self, command_mpa: f64, pressure_mpa: f64) -> f64 {
        match self.valve {
            ValveLaw::Linear | ValveLaw::RateLimited => 1.0,
            ValveLaw::Orifice => {
                (self.orifice_reference_mpa / ((command_mpa - pressure_mpa).abs() + self.orifice_floor_mpa)).sqrt()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The spec's values (paper-v1), which the hand-worked numbers below use.
    fn muscle() -> (PamParams, Muscle) {
        let p = crate::pam::sets::paper_v1();
        let m = Muscle::new(&p);
        (p, m)
    }

    #[test]
    fn schulte_force_at_l0_is_g_times_p() {
        // Spec 1.9: G = η_F π D₀² (3 cos²θ₀ − 1)/(4 sin²θ₀) = 257.6 N/MPa.
        let (_, m) = muscle();
        let g = m.pressure_force_n(108.0, 1.0);
        // 0.81·π·81·1.25 / 1 = 257.65
        assert!((g - 0.81 * std::f64::consts::PI * 81.0 * 1.25).abs() < 1e-10, "{g}");
        assert!((g - 257.6).abs() < 0.1);
        // Spec 1.2: 318 N/MPa with η_F = 1.
        assert!((g / 0.81 - 318.09).abs() < 0.01);
        // Linear in p.
        assert!((m.pressure_force_n(100.0, 0.3) - 0.3 * m.pressure_force_n(100.0, 1.0)).abs() < 1e-12);
    }

    #[test]
    fn schulte_force_hand_value_at_100_mm() {
        // F = 0.81 π 81 · 0.3 / (4 · 0.25) · (3 (100/108)² · 0.75 − 1)
        let (_, m) = muscle();
        let expected = 0.81 * std::f64::consts::PI * 81.0 * 0.3 * (3.0 * (100.0f64 / 108.0).powi(2) * 0.75 - 1.0);
        assert!((m.pressure_force_n(100.0, 0.3) - expected).abs() < 1e-12);
    }

    #[test]
    fn implied_constants_of_eq18_match_spec_1_2() {
        let (_, m) = muscle();
        // stiffness A/D = 10.0 N/mm, mass 1/D = 1.575 kg, ζ = 0.50
        assert!((m.a_per_s2 / m.d_per_kg / MM_PER_M - 10.0047).abs() < 1e-3);
        assert!((1.0 / m.d_per_kg - 1.5748).abs() < 1e-3);
        assert!((m.b_per_s / (2.0 * m.a_per_s2.sqrt()) - 0.502).abs() < 1e-3);
    }

    #[test]
    fn static_equilibrium_balances_forces() {
        let (_, m) = muscle();
        for (p, f) in [(0.3, 100.0), (0.1, 250.0), (0.5, 50.0), (0.0, 100.0)] {
            let x = m.static_displacement_m(p, f);
            let acc = m.acceleration_m_per_s2(x, 0.0, p, f);
            assert!(acc.abs() < 1e-8, "p={p} f={f} acc={acc}");
        }
        // Spec 1.2 sanity: ~101 mm at 0.3 MPa, 100 N.
        let l = m.length_mm(m.static_displacement_m(0.3, 100.0));
        assert!((l - 101.0).abs() < 0.5, "{l}");
        // Zero pressure: pure spring, l = l_n + F/k.
        let l0 = m.length_mm(m.static_displacement_m(0.0, 100.0));
        assert!((l0 - (97.0 + 100.0 / 10.00472)).abs() < 1e-3, "{l0}");
    }

    #[test]
    fn rk4_substep_matches_the_generic_acceleration() {
        let (_, m) = muscle();
        let (x, v, p, f, h) = (0.004, 0.03, 0.35, 120.0, 1e-4);
        let acc = |x: f64, v: f64| m.acceleration_m_per_s2(x, v, p, f);
        let k1 = (v, acc(x, v));
        let k2 = (v + h / 2.0 * k1.1, acc(x + h / 2.0 * k1.0, v + h / 2.0 * k1.1));
        let k3 = (v + h / 2.0 * k2.1, acc(x + h / 2.0 * k2.0, v + h / 2.0 * k2.1));
        let k4 = (v + h * k3.1, acc(x + h * k3.0, v + h * k3.1));
        let xe = x + h / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0);
        let ve = v + h / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1);
        let (xn, vn) = m.rk4_substep(x, v, p, f, h);
        assert!(
            (xn - xe).abs() < 1e-15 && (vn - ve).abs() < 2e-12,
            "{xn} {xe} {vn} {ve}"
        );
        // Also in the sticking regime and fast motion.
        for v in [0.0, 1e-4, -2e-3, 0.2] {
            let k1 = (v, m.acceleration_m_per_s2(x, v, p, f));
            let acc = |x: f64, v: f64| m.acceleration_m_per_s2(x, v, p, f);
            let k2 = (v + h / 2.0 * k1.1, acc(x + h / 2.0 * k1.0, v + h / 2.0 * k1.1));
            let k3 = (v + h / 2.0 * k2.1, acc(x + h / 2.0 * k2.0, v + h / 2.0 * k2.1));
            let k4 = (v + h * k3.1, acc(x + h * k3.0, v + h * k3.1));
            let ve = v + h / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1);
            let (_, vn) = m.rk4_substep(x, v, p, f, h);
            // The table tanh is within 1e-9 of libm's: h·C·1e-9 = 1e-12 in v.
            assert!((vn - ve).abs() < 2e-12, "v={v}: {vn} vs {ve}");
        }
    }

    #[test]
    fn thickness_constants_match_spec_eq_10() {
        // Eq. 10 as written: R(108) = (−0.3382·108 + 47.525)/2 = 5.4997 mm. The spec's prose
        // quotes R₀ = 5.4947, d₀ = 0.9947, V = 3373 mm³, d(100) = 0.834, which are consistent
        // with each other but not with Eq. 10 (a 0.005 mm slip); we follow the equation.
        let (_, m) = muscle();
        assert!((m.outer_radius_mm(108.0) - 5.4997).abs() < 1e-12);
        assert!((m.d0_mm - 0.9997).abs() < 1e-12);
        let v = std::f64::consts::PI * (5.4997f64.powi(2) - 4.5f64.powi(2)) * 108.0;
        assert!((m.wall_volume_mm3 - v).abs() < 1e-9, "{}", m.wall_volume_mm3);
        assert!((m.kappa_e_per_mm - 0.1691 / 0.9997).abs() < 1e-12);
        // Spec Eq. 11 at l = 100: R = 6.8525, d = R − √(R² − V/(100π)) = 0.8392 (spec: 0.834).
        let r = 6.8525f64;
        let d100 = r - (r * r - v / (100.0 * std::f64::consts::PI)).sqrt();
        assert!(
            (m.thickness_mm(100.0) - d100).abs() < 1e-12,
            "{}",
            m.thickness_mm(100.0)
        );
        assert!((d100 - 0.834).abs() < 6e-3);
        // Continuity at l0.
        assert!((m.thickness_mm(108.0 - 1e-9) - m.d0_mm).abs() < 1e-6);
        assert!((m.thickness_mm(108.0) - m.d0_mm).abs() < 1e-12);
    }

    #[test]
    fn thickness_peaks_at_l0() {
        let (_, m) = muscle();
        let d0 = m.thickness_mm(108.0);
        let mut l: f64 = 90.0;
        while l < 125.0 {
            if (l - 108.0).abs() > 1e-9 {
                assert!(m.thickness_mm(l) < d0, "d({l}) >= d(l0)");
            }
            l += 0.25;
        }
        // Rising below l0, falling above.
        assert!(m.thickness_mm(104.0) < m.thickness_mm(106.0));
        assert!(m.thickness_mm(112.0) < m.thickness_mm(110.0));
        // Slope ≈ +0.027 mm/mm below l0 (spec Eq. 11).
        let slope = (m.thickness_mm(107.0) - m.thickness_mm(105.0)) / 2.0;
        assert!((slope - 0.027).abs() < 0.004, "{slope}");
    }

    #[test]
    fn resistance_at_rest_is_r_ref_less_compression() {
        let (p, m) = muscle();
        let d0 = m.d0_mm;
        // d_f = d_s = d0, p = 0 -> R_ref exactly.
        assert!((m.resistance_ohm(&p, d0, d0, 0.0) - 172.0).abs() < 1e-12);
        // p = 0.5 MPa compresses by k_p p = 0.1 mm -> 172 (1 − 0.1/d0).
        let r = m.resistance_ohm(&p, d0, d0, 0.5);
        assert!((r - 172.0 * (1.0 - 0.1 / d0)).abs() < 1e-12);
    }

    #[test]
    fn friction_is_smoothed_sign() {
        let (_, m) = muscle();
        // Far above v_s the friction is C; at v = v_s it is C tanh(1).
        let base = m.acceleration_m_per_s2(0.0, 0.0, 0.0, 0.0);
        let fast = m.acceleration_m_per_s2(0.0, 1.0, 0.0, 0.0) - base + m.b_per_s * 1.0;
        assert!((fast + 10.0).abs() < 1e-9, "{fast}");
        let at_vs = m.acceleration_m_per_s2(0.0, 5e-3, 0.0, 0.0) - base + m.b_per_s * 5e-3;
        assert!((at_vs + 10.0 * 1f64.tanh()).abs() < 1e-12);
    }
}
