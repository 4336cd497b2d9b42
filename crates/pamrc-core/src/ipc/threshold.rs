//! Finite-sample thresholds (spec 3, "Finite-sample bias removal").
//!
//! For a target independent of the states, T·C\[z\] ~ χ²_r, so every capacity carries a bias
//! of about r/T. Two ways to remove it:
//!
//! - **Surrogates** (Kubota, Takahashi, Nakajima 2021; spec Eq. 27): for every degree
//!   pattern, the capacity of its representative basis computed with N_s randomly permuted
//!   copies of ζ; θ_pattern = factor·max_surrogates C, and a capacity of that pattern is kept
//!   only if C > θ_pattern.
//! - **χ²** (Dambre et al. 2012; spec Eq. 26): θ = κ·F⁻¹_{χ²_r}(p)/T for every basis.

use rand::seq::SliceRandom;
use rayon::prelude::*;
use statrs::distribution::{ChiSquared, ContinuousCDF};

use super::basis::{PolynomialFamily, PolynomialTable};
use super::capacity::{fill_product, Projector, TileSource, Workspace, BLOCK_COLS};
use crate::pam::noise;

/// The name of surrogate `index`'s random stream (permutation of ζ).
pub fn surrogate_stream_name(index: usize) -> String {
    format!("ipc/surrogate/{index}")
}

/// θ = κ·F⁻¹_{χ²_r}(p)/T (spec Eq. 26); 0 for rank 0 (every capacity is then 0).
pub fn chi_squared_threshold(rank: usize, samples: usize, p: f64, kappa: f64) -> f64 {
    if rank == 0 || samples == 0 {
        return 0.0;
    }
    match ChiSquared::new(rank as f64) {
        Ok(chi2) => kappa * chi2.inverse_cdf(p) / samples as f64,
        // Cannot fail for rank ≥ 1; if it did, an infinite θ keeps nothing (fails closed).
        Err(_) => f64::INFINITY,
    }
}

/// The largest surrogate capacity of each representative basis (spec Eq. 27, before the
/// factor).
///
/// Surrogate s permutes the input series after washout, `zeta` (so it has the same
/// marginal distribution and no relation to the states), with its own stream
/// [`surrogate_stream_name`]`(s)` under `seed`; the same N_s permutations serve every
/// pattern, as in the reference implementation (ipc-module). Each representative basis has
/// delays 0..m−1 for its m factors, all within the permuted series for `origin` ≥ m − 1;
/// as the permutation is uniform, the distribution of the surrogate capacity does not
/// depend on which distinct delays are used.
///
/// The surrogates' targets are batched like the bases': [`BLOCK_COLS`]/patterns surrogates
/// per task, all their patterns in one block, the polynomial values of each permuted series
/// evaluated per row tile only (nothing of size T is written per surrogate but the
/// permuted copy itself).
#[allow(clippy::too_many_arguments)]
pub fn surrogate_maxima(
    projector: &Projector,
    family: PolynomialFamily,
    zeta: &[f64],
    max_degree: u32,
    representatives: &[&[(u32, u32)]],
    origin: usize,
    surrogates: usize,
    seed: u64,
) -> Vec<f64> {
    let patterns = representatives.len();
    if patterns == 0 || surrogates == 0 {
        return vec![0.0; patterns];
    }
    let lag = representatives
        .iter()
        .flat_map(|f| f.iter().map(|&(_, k)| k as usize))
        .max()
        .unwrap_or(0);
    debug_assert!(lag <= origin);
    // Surrogates per task: enough targets to fill one block, at least one.
    let group = (BLOCK_COLS / patterns).max(1);
    let groups: Vec<std::ops::Range<usize>> = (0..surrogates)
        .step_by(group)
        .map(|s| s..(s + group).min(surrogates))
        .collect();
    groups
        .into_par_iter()
        .map_init(
            || (Workspace::new(projector.rank()), Vec::new(), Vec::new()),
            |(ws, out, series), range| {
                // A cancelled computation skips the rest of the groups at once: shuffling a
                // group's series costs as much as projecting it.
                if projector.is_cancelled() {
                    return vec![0.0; patterns];
                }
                series.resize_with(range.len(), Vec::new);
                for (buf, s) in series.iter_mut().zip(range) {
                    buf.clear();
                    buf.extend_from_slice(zeta);
                    buf.shuffle(&mut noise::stream(seed, &surrogate_stream_name(s)));
                }
                let mut source = Surrogates {
                    family,
                    series: &series[..],
                    tiles: (0..series.len())
                        .map(|_| PolynomialTable::new(family, &[], max_degree))
                        .collect(),
                    representatives,
                    origin,
                    lag,
                };
                out.clear();
                projector.project(&mut source, ws, out);
                let mut max = vec![0.0f64; patterns];
                for chunk in out.chunks(patterns) {
                    for (m, &c) in max.iter_mut().zip(chunk) {
                        *m = m.max(c);
                    }
                }
                max
            },
        )
        .reduce(
            || vec![0.0; patterns],
            |a, b| a.iter().zip(&b).map(|(x, y)| x.max(*y)).collect(),
        )
}

/// The representative targets of a few permuted series: target c is pattern
/// c % patterns of series c / patterns.
struct Surrogates<'a> {
    family: PolynomialFamily,
    series: &'a [Vec<f64>],
    /// Per series, P̃ over the current row tile and the `lag` samples before it.
    tiles: Vec<PolynomialTable>,
    representatives: &'a [&'a [(u32, u32)]],
    origin: usize,
    lag: usize,
}

impl TileSource for Surrogates<'_> {
    fn targets(&self) -> usize {
        self.series.len() * self.representatives.len()
    }

    fn prepare(&mut self, t0: usize, len: usize) {
        let start = self.origin + t0 - self.lag;
        for (tile, series) in self.tiles.iter_mut().zip(self.series) {
            tile.rebuild(self.family, &series[start..start + self.lag + len]);
        }
    }

    #[inline]
    fn fill(&self, c: usize, _t0: usize, col: &mut [f64]) -> (f64, f64) {
        let p = self.representatives.len();
        let tile = &self.tiles[c / p];
        let len = col.len();
        fill_product(
            col,
            self.representatives[c % p]
                .iter()
                .map(|&(d, k)| &tile.degree(d)[self.lag - k as usize..self.lag - k as usize + len]),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chi_squared_threshold_matches_spec_reference_values() {
        // Spec 3 (a): T = 49 000, κ = 2, p = 0.999 → θ = 4.4e-4 at r = 1, 1.85e-3 at r = 20.
        let t1 = chi_squared_threshold(1, 49_000, 0.999, 2.0);
        let t20 = chi_squared_threshold(20, 49_000, 0.999, 2.0);
        assert!((t1 - 4.4e-4).abs() < 0.05e-4, "{t1}");
        assert!((t20 - 1.85e-3).abs() < 0.01e-3, "{t20}");
        // χ²₁ quantile 0.999 = 10.8276 (tables): θ·T/κ.
        assert!((t1 * 49_000.0 / 2.0 - 10.8276).abs() < 1e-3);
        assert_eq!(chi_squared_threshold(0, 100, 0.999, 2.0), 0.0);
    }

    #[test]
    fn surrogate_streams_are_named_per_index() {
        assert_eq!(surrogate_stream_name(7), "ipc/surrogate/7");
    }
}
