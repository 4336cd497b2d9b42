//! Named, versioned parameter sets of the twin and the content hash that identifies a set
//! in `results.json`.
//!
//! - `paper-v1`: the spec's Appendix with the orifice valve law, the defaults the twin shipped
//!   with first. Kept bit for bit: a run with `--params paper-v1` reproduces that version's
//!   results.
//! - `paper-v2` (the default): paper-v1 calibrated to the paper's open-loop figures (Table 1,
//!   Fig. 2D): lower sensor noise, a faster valve, less radial wall compression, l_n one mm
//!   shorter, and a slow drift of the resistance reading; [`paper_v2`] gives each value and
//!   the evidence for it. The closed-loop figures are reported, not fitted.
//!
//! A set is identified by the SHA-256 of its canonical JSON (`serde_json` of [`PamParams`],
//! fields in declaration order, floats printed shortest-round-trip), so a file that spells
//! out a set's values is recognised as that set.

use serde::Serialize;
use sha2::{Digest, Sha256};

use super::params::{PamParams, ValveLaw};

/// Name of the default set.
pub const DEFAULT_SET: &str = "paper-v2";

/// A named parameter set.
#[derive(Debug, Clone, Copy)]
pub struct NamedSet {
    /// Name, e.g. `paper-v2`.
    pub name: &'static str,
    /// One line on what it is.
    pub description: &'static str,
    /// Its parameters.
    pub params: fn() -> PamParams,
}

/// Every named set, oldest first.
pub const SETS: [NamedSet; 2] = [
    NamedSet {
        name: "paper-v1",
        description: "spec Appendix defaults with the orifice valve law (the first calibration)",
        params: paper_v1,
    },
    NamedSet {
        name: "paper-v2",
        description: "paper-v1 calibrated to Table 1 and Fig. 2D: lower sensor noise, faster valve, less wall compression, a slow resistance drift (default)",
        params: paper_v2,
    },
];

/// The named set `name`, if there is one.
pub fn named(name: &str) -> Option<PamParams> {
    SETS.iter().find(|s| s.name == name).map(|s| (s.params)())
}

/// Names of the sets, for messages.
pub fn names() -> Vec<&'static str> {
    SETS.iter().map(|s| s.name).collect()
}

/// `paper-v1`: the spec's Appendix, with the orifice valve law (spec 1.5) and the slow
/// resistance drift off. These are the defaults the twin shipped with before `paper-v2`;
/// do not change them (the `paper-v1` reproduction depends on every bit).
pub fn paper_v1() -> PamParams {
    PamParams {
        stiffness_a_per_s2: 6353.0,
        damping_b_per_s: 80.05,
        coulomb_c_m_per_s2: 10.0,
        inverse_mass_d_per_kg: 0.635,
        creep_velocity_m_per_s: 5e-3,
        rest_length_mm: 97.0,
        equilibrium_length_mm: 108.0,
        braid_angle_rad: std::f64::consts::FRAC_PI_6,
        inner_diameter_mm: 9.0,
        force_efficiency: 0.81,
        valve: ValveLaw::Orifice,
        fill_tau_s: 0.03,
        exhaust_tau_s: 0.12,
        orifice_reference_mpa: 0.2,
        orifice_floor_mpa: 0.005,
        // Not used by the orifice law; the values paper-v2 starts its fit from.
        fill_rate_limit_mpa_per_s: 4.0,
        exhaust_rate_limit_mpa_per_s: 4.0,
        load_fluctuation_sigma_n: 2.0,
        load_fluctuation_tau_s: 0.5,
        pressure_noise_mpa: 0.003,
        length_delay_s: 0.01,
        length_offset_mm: -2.0,
        length_noise_mm: 0.02,
        load_cell_pressure_gain_n_per_mpa: 1.25,
        load_cell_reference_pressure_mpa: 0.3,
        load_cell_noise_n: 1.0,
        outer_diameter_slope: -0.3382,
        outer_diameter_intercept_mm: 47.525,
        inner_radius_mm: 4.5,
        extension_thickness_slope: 0.1691,
        resistance_ref_ohm: 172.0,
        resistance_fast_gain: 1.0,
        resistance_slow_gain: 0.3,
        wall_compression_mm_per_mpa: 0.2,
        thickness_fast_tau_s: 0.01,
        thickness_slow_tau_s: 0.3,
        resistance_noise_ohm: 0.2,
        resistance_drift_sigma_ohm: 0.0,
        resistance_drift_tau_s: 10.0,
        dt_s: 1e-4,
        tau_s: 0.1,
        subsamples: 5,
        pressure_min_mpa: 0.0,
        pressure_max_mpa: 0.6,
        load_min_n: 0.0,
        load_max_n: 400.0,
        initial_pressure_mpa: 0.3,
        initial_load_n: 100.0,
        settle_s: 2.0,
        noise: true,
    }
}

/// `paper-v2`, the default: `paper-v1` calibrated to the paper's *open-loop* figures (Table 1,
/// Fig. 2D; issue 17), never to a closed-loop number. What each change is and the evidence
/// for it (seed 7 unless said; `pamrc experiment ipc-table` / `bifurcation-open`):
///
/// - The all-sensor IPC of paper-v1 (7.07 with the drift below) is limited by the sensors'
///   noise, not by the dynamics: with every noise source off it is 12.1, and P₂(u_n) 0.65
///   (paper 0.555). Each sensor's noise costs 0.6–0.9 of it. The spec's levels were
///   assumptions [A]; these are a pressure transducer of 0.5 kPa and a laser of 5 µm rms:
///   `pressure_noise_mpa` 0.003 → 0.0005, `length_noise_mm` 0.02 → 0.005,
///   `resistance_noise_ohm` 0.2 → 0.1.
/// - The load fluctuation σ_ξ 2 → 1 N: with 2 N the length's IPC is 0.953 (paper 0.975);
///   with ξ off, 0.976.
/// - A faster valve, τ₊ 0.03 → 0.02 s, τ₋ 0.12 → 0.08 s: slower valves low-pass the
///   command and cost capacity (τ± × 5/3: all-sensor IPC 6.7), faster ones add it (8.9
///   with the noise levels above, P₁(u_{n−2}) 0.56 → 0.65).
/// - Radial wall compression k_p 0.2 → 0.02 mm/MPa: the resistance's own IPC was 0.98–0.995
///   (paper 0.943), most of it a fast linear copy of the pressure (P₁(u_n) 0.73, paper 0.51);
///   with k_p = 0 the resistance minima of Fig. 2D no longer split (105/115 N).
/// - l_n 97 → 96 mm: the faster valve widens the reached pressures and moved Fig. 2D's
///   centre to 150/210–215 N; F_s = k(l₀ − l_n) +10 N puts it back (spec 1.9), 160/225 N.
/// - The slow drift of the resistance reading, σ_D = 0.3 Ω over τ_D = 10 s [A] (a slow
///   baseline wander of conductive rubber).
///
/// Tried and not taken: a larger slow resistance gain γ_s (0.6–1.0 raises the all-sensor IPC
/// from 8.74 to 9.00–9.11 at 1 kPa / 10 µm of noise, but makes the resistance a high-pass of
/// the wall thickness, so length emulation from it falls behind the ESN: NMSE 0.034–0.044 vs
/// 0.033), and the rate-limited valve law
/// ([`ValveLaw::RateLimited`]: the logistic embedding's return-map NRMSE 0.207 > 0.15).
pub fn paper_v2() -> PamParams {
    PamParams {
        pressure_noise_mpa: 0.0005,
        length_noise_mm: 0.005,
        resistance_noise_ohm: 0.1,
        load_fluctuation_sigma_n: 1.0,
        fill_tau_s: 0.02,
        exhaust_tau_s: 0.08,
        wall_compression_mm_per_mpa: 0.02,
        rest_length_mm: 96.0,
        resistance_drift_sigma_ohm: 0.3,
        ..paper_v1()
    }
}

/// What identifies a parameter set in `results.json`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct SetInfo {
    /// The named set these parameters are, or `custom`.
    pub name: String,
    /// SHA-256 of the canonical JSON, hex.
    pub sha256: String,
}

/// SHA-256 (hex) of the canonical JSON of `params`.
pub fn content_hash(params: &PamParams) -> String {
    // Serialising a struct of plain fields cannot fail; an empty string would only make the
    // hash unmatched, never wrong.
    let text = serde_json::to_string(params).unwrap_or_default();
    let digest = Sha256::digest(text.as_bytes());
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// The set `params` is (by content hash), or `custom`.
pub fn identify(params: &PamParams) -> SetInfo {
    let sha256 = content_hash(params);
    let name = SETS
        .iter()
        .find(|s| content_hash(&(s.params)()) == sha256)
        .map_or_else(|| "custom".to_string(), |s| s.name.to_string());
    SetInfo { name, sha256 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_set_is_valid_and_recognised_by_its_hash() {
        for s in SETS {
            let p = (s.params)();
            p.check().unwrap_or_else(|e| panic!("{}: {e}", s.name));
            assert_eq!(identify(&p).name, s.name);
            assert_eq!(named(s.name), Some(p));
        }
        assert_eq!(identify(&PamParams::default()).name, DEFAULT_SET);
        let custom = PamParams {
            tau_s: 0.2,
            ..PamParams::default()
        };
        assert_eq!(identify(&custom).name, "custom");
        assert_eq!(content_hash(&custom).len(), 64);
    }

    #[test]
    fn paper_v1_is_the_spec_appendix_with_the_orifice_valve() {
        // The values of the twin's first defaults (spec Appendix; orifice valve, spec 1.5).
        let p = paper_v1();
        assert_eq!(p.valve, ValveLaw::Orifice);
        assert_eq!((p.fill_tau_s, p.exhaust_tau_s), (0.03, 0.12));
        assert_eq!((p.rest_length_mm, p.force_efficiency), (97.0, 0.81));
        assert_eq!(p.resistance_noise_ohm, 0.2);
        assert_eq!(p.resistance_drift_sigma_ohm, 0.0);
        assert_eq!((p.orifice_reference_mpa, p.orifice_floor_mpa), (0.2, 0.005));
    }
}
