//! Orthonormal polynomials of the input and the product bases built from them (spec 3,
//! Eq. 23-24, "Enumeration").
//!
//! A basis is a multiset {(d_i, k_i)} of (degree, delay) factors with distinct delays; its
//! target is z_n = Π_i P̃_{d_i}(ζ_{n−k_i}) (Eq. 24), of total degree d = Σ d_i. The degrees of
//! its factors, sorted non-increasing, are its *pattern* (an integer partition of d).

use serde::{Deserialize, Serialize};

/// The orthonormal polynomial family matched to the input distribution.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PolynomialFamily {
    /// Normalised Legendre polynomials, orthonormal under U[−1, 1] (spec Eq. 23):
    /// P̃_d = √(2d+1)·P_d with (d+1)P_{d+1} = (2d+1)ζP_d − dP_{d−1}, P₀ = 1, P₁ = ζ.
    Legendre,
    /// Normalised probabilists' Hermite polynomials, orthonormal under N(0, 1):
    /// h_d = He_d/√(d!) with He_{d+1} = ζHe_d − d·He_{d−1}, i.e.
    /// h_{d+1} = (ζh_d − √d·h_{d−1})/√(d+1), h₀ = 1, h₁ = ζ.
    Hermite,
}

impl PolynomialFamily {
    /// P̃₁(ζ) = c₁·ζ: c₁ = √3 (Legendre), 1 (Hermite).
    fn first(self) -> f64 {
        match self {
            PolynomialFamily::Legendre => 3f64.sqrt(),
            PolynomialFamily::Hermite => 1.0,
        }
    }

    /// (α_d, β_d) of the normalised three-term recurrence P̃_{d+1} = α_d·ζ·P̃_d − β_d·P̃_{d−1},
    /// d ≥ 1, from the recurrences above:
    /// Legendre α_d = √((2d+1)(2d+3))/(d+1), β_d = d·√(2d+3)/((d+1)·√(2d−1));
    /// Hermite α_d = 1/√(d+1), β_d = √(d/(d+1)).
    fn recurrence(self, d: u32) -> (f64, f64) {
        let d = f64::from(d);
        match self {
            PolynomialFamily::Legendre => (
                ((2.0 * d + 1.0) * (2.0 * d + 3.0)).sqrt() / (d + 1.0),
                d * (2.0 * d + 3.0).sqrt() / ((d + 1.0) * (2.0 * d - 1.0).sqrt()),
            ),
            PolynomialFamily::Hermite => (1.0 / (d + 1.0).sqrt(), (d / (d + 1.0)).sqrt()),
        }
    }

    /// Writes P̃_0(x), …, P̃_{max_degree}(x) into `out` (length max_degree + 1) by the
    /// normalised three-term recurrence of the family.
    pub fn eval_all(self, x: f64, out: &mut [f64]) {
        if let Some(p0) = out.first_mut() {
            *p0 = 1.0;
        }
        if let Some(p1) = out.get_mut(1) {
            *p1 = self.first() * x;
        }
        for d in 2..out.len() {
            let (alpha, beta) = self.recurrence(d as u32 - 1);
            out[d] = alpha * x * out[d - 1] - beta * out[d - 2];
        }
    }

    /// P̃_degree(x).
    pub fn eval(self, degree: u32, x: f64) -> f64 {
        let mut out = vec![0.0; degree as usize + 1];
        self.eval_all(x, &mut out);
        out[degree as usize]
    }
}

/// P̃_d(ζ_n) for d = 1..=max_degree over a series ζ, stored degree by degree so that the
/// factor (d, k) over rows n = s..s+T is the contiguous slice starting at s − k.
#[derive(Debug, Clone)]
pub struct PolynomialTable {
    max_degree: u32,
    len: usize,
    /// values[(d − 1)·len + n] = P̃_d(ζ_n).
    values: Vec<f64>,
}

impl PolynomialTable {
    /// Evaluates the family on every value of `zeta` for degrees 1..=max_degree.
    pub fn new(family: PolynomialFamily, zeta: &[f64], max_degree: u32) -> Self {
        let mut t = Self {
            max_degree,
            len: 0,
            values: Vec::new(),
        };
        t.rebuild(family, zeta);
        t
    }

    /// Re-evaluates the table in place for a new series (reusing its buffer), degree by
    /// degree over the whole series: the recurrence of [`PolynomialFamily::eval_all`] in the
    /// same operation order, so both give the same bits.
    pub fn rebuild(&mut self, family: PolynomialFamily, zeta: &[f64]) {
        let len = zeta.len();
        let degrees = self.max_degree as usize;
        self.len = len;
        // Same size as last time (row tiles): no reallocation, no zeroing.
        self.values.resize(degrees * len, 0.0);
        let mut rows = self.values.chunks_exact_mut(len.max(1));
        let (Some(p1), true) = (rows.next(), len > 0) else {
            return;
        };
        let c1 = family.first();
        for (v, &x) in p1.iter_mut().zip(zeta) {
            *v = c1 * x;
        }
        let Some(p2) = rows.next() else {
            return;
        };
        let (alpha, beta) = family.recurrence(1);
        for ((v, &x), &p) in p2.iter_mut().zip(zeta).zip(p1.iter()) {
            // P̃₀ = 1.
            *v = alpha * x * p - beta * 1.0;
        }
        let (mut prev2, mut prev) = (p1, p2);
        for (d, next) in (3..=degrees).zip(rows) {
            let (alpha, beta) = family.recurrence(d as u32 - 1);
            for (((v, &x), &p), &q) in next.iter_mut().zip(zeta).zip(prev.iter()).zip(prev2.iter()) {
                *v = alpha * x * p - beta * q;
            }
            prev2 = prev;
            prev = next;
        }
    }

    /// Length of the series.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True for an empty series.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Highest degree held.
    pub fn max_degree(&self) -> u32 {
        self.max_degree
    }

    /// P̃_degree(ζ_n) for every n. Panics if degree is 0 or above `max_degree`.
    #[inline]
    pub fn degree(&self, degree: u32) -> &[f64] {
        assert!(
            (1..=self.max_degree).contains(&degree),
            "degree {degree} not in table 1..={}",
            self.max_degree
        );
        let d = degree as usize - 1;
        &self.values[d * self.len..(d + 1) * self.len]
    }
}

/// One product basis {(d_i, k_i)} (spec Eq. 24) in canonical order: factors sorted by
/// degree, highest first, and by delay, lowest first, among factors of equal degree.
/// Serialises as `[[degree, delay], ...]`.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Basis(Vec<(u32, u32)>);

impl Basis {
    /// The basis of these (degree, delay) factors, put into canonical order. `None` if a
    /// degree is 0, a delay repeats, or there are no factors.
    pub fn new(factors: &[(u32, u32)]) -> Option<Self> {
        if factors.is_empty() || factors.iter().any(|&(d, _)| d == 0) {
            return None;
        }
        let mut delays: Vec<u32> = factors.iter().map(|&(_, k)| k).collect();
        delays.sort_unstable();
        if delays.windows(2).any(|w| w[0] == w[1]) {
            return None;
        }
        let mut f = factors.to_vec();
        f.sort_unstable_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
        Some(Self(f))
    }

    /// The (degree, delay) factors in canonical order.
    pub fn factors(&self) -> &[(u32, u32)] {
        &self.0
    }

    /// Total degree d = Σ d_i.
    pub fn degree(&self) -> u32 {
        self.0.iter().map(|&(d, _)| d).sum()
    }

    /// The largest delay of any factor.
    pub fn max_delay(&self) -> u32 {
        self.0.iter().map(|&(_, k)| k).max().unwrap_or(0)
    }

    /// Degrees of the factors, non-increasing: the pattern (partition) of the basis.
    pub fn pattern(&self) -> Vec<u32> {
        self.0.iter().map(|&(d, _)| d).collect()
    }
}

/// The integer partitions of `degree` into at most `max_parts` parts, each non-increasing,
/// in reverse lexicographic order (e.g. 3: `[3]`, `[2, 1]`, `[1, 1, 1]`).
pub fn partitions(degree: u32, max_parts: usize) -> Vec<Vec<u32>> {
    fn rec(rest: u32, largest: u32, max_parts: usize, cur: &mut Vec<u32>, out: &mut Vec<Vec<u32>>) {
        if rest == 0 {
            out.push(cur.clone());
            return;
        }
        if cur.len() == max_parts {
            return;
        }
        for part in (1..=largest.min(rest)).rev() {
            cur.push(part);
            rec(rest - part, part, max_parts, cur, out);
            cur.pop();
        }
    }
    let mut out = Vec::new();
    if degree > 0 {
        rec(degree, degree, max_parts, &mut Vec::new(), &mut out);
    }
    out
}

/// Number of bases of a pattern with delays 0..=max_delay (spec 3):
/// (k_max+1)! / ((k_max+1−m)! · Π_j mult_j!) for m parts with multiplicities mult_j.
pub fn count_for_pattern(pattern: &[u32], max_delay: u32) -> u128 {
    let slots = u128::from(max_delay) + 1;
    let m = pattern.len() as u128;
    if m > slots {
        return 0;
    }
    // Multinomial: choose delays group by group, C(slots, mult_1)·C(slots − mult_1, mult_2)…
    let mut count: u128 = 1;
    let mut left = slots;
    for mult in multiplicities(pattern) {
        count = count.saturating_mul(binomial(left, mult as u128));
        left -= mult as u128;
    }
    count
}

/// Sizes of the runs of equal degrees in a non-increasing pattern.
fn multiplicities(pattern: &[u32]) -> Vec<usize> {
    let mut out: Vec<usize> = Vec::new();
    for (i, d) in pattern.iter().enumerate() {
        if i > 0 && pattern[i - 1] == *d {
            if let Some(last) = out.last_mut() {
                *last += 1;
            }
        } else {
            out.push(1);
        }
    }
    out
}

fn binomial(n: u128, k: u128) -> u128 {
    if k > n {
        return 0;
    }
    let k = k.min(n - k);
    let mut acc: u128 = 1;
    for i in 0..k {
        // Exact at every step: acc·(n−i)/(i+1) is C(n, i+1).
        acc = acc.saturating_mul(n - i) / (i + 1);
    }
    acc
}

/// Every basis of `pattern` (non-increasing degrees) with distinct delays in 0..=max_delay,
/// one canonical ordering per multiset: delays increase within each run of equal degrees.
/// Order: lexicographic in the delays of the runs, run by run.
pub fn bases_for_pattern(pattern: &[u32], max_delay: u32) -> Vec<Basis> {
    let runs = multiplicities(pattern);
    let mut run_degrees = Vec::with_capacity(runs.len());
    let mut i = 0;
    for &len in &runs {
        run_degrees.push(pattern[i]);
        i += len;
    }
    let mut out = Vec::new();
    let mut used = vec![false; max_delay as usize + 1];
    let mut cur: Vec<(u32, u32)> = Vec::with_capacity(pattern.len());
    assign(&runs, &run_degrees, 0, 0, &mut used, &mut cur, &mut out);
    out
}

/// Recursively gives the run `run` its remaining delays (increasing, from `from` for the
/// current run), then moves to the next run.
fn assign(
    runs: &[usize],
    run_degrees: &[u32],
    run: usize,
    from: usize,
    used: &mut [bool],
    cur: &mut Vec<(u32, u32)>,
    out: &mut Vec<Basis>,
) {
    if run == runs.len() {
        out.push(Basis(cur.clone()));
        return;
    }
    let placed_in_run = cur.len() - runs[..run].iter().sum::<usize>();
    if placed_in_run == runs[run] {
        assign(runs, run_degrees, run + 1, 0, used, cur, out);
        return;
    }
    for k in from..used.len() {
        if used[k] {
            continue;
        }
        used[k] = true;
        cur.push((run_degrees[run], k as u32));
        assign(runs, run_degrees, run, k + 1, used, cur, out);
        cur.pop();
        used[k] = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, SymmetricEigen};
    use proptest::prelude::*;

    fn count_degree(d: u32, k: u32) -> usize {
        partitions(d, k as usize + 1)
            .iter()
            .map(|p| bases_for_pattern(p, k).len())
            .sum()
    }

    #[test]
    fn enumeration_counts_match_spec_for_kmax_10() {
        // Spec 3 "Enumeration": 11, 66 and 286 bases for d = 1, 2, 3 at k_max = 10.
        assert_eq!(count_degree(1, 10), 11);
        assert_eq!(count_degree(2, 10), 66);
        assert_eq!(count_degree(3, 10), 286);
    }

    #[test]
    fn enumeration_counts_for_default_delays() {
        // By hand from the formula: d=4, k=6 (7 slots): [4] 7, [3,1] 42, [2,2] 21,
        // [2,1,1] 7·C(6,2) = 105, [1,1,1,1] 35 → 210. d=5, k=5 (6 slots): 6+30+30+60+60+60+6 = 252.
        assert_eq!(count_degree(4, 6), 210);
        assert_eq!(count_degree(5, 5), 252);
        assert_eq!(count_degree(1, 30), 31);
        assert_eq!(count_degree(2, 15), 136);
    }

    #[test]
    fn partitions_of_small_degrees() {
        assert_eq!(partitions(3, 3), vec![vec![3], vec![2, 1], vec![1, 1, 1]]);
        assert_eq!(partitions(4, 2), vec![vec![4], vec![3, 1], vec![2, 2]]);
        assert_eq!(partitions(5, 10).len(), 7);
        assert!(partitions(0, 3).is_empty());
    }

    #[test]
    fn bases_of_pattern_2_1_1_by_hand() {
        let b = bases_for_pattern(&[2, 1, 1], 2);
        let got: Vec<Vec<(u32, u32)>> = b.iter().map(|b| b.factors().to_vec()).collect();
        assert_eq!(
            got,
            vec![
                vec![(2, 0), (1, 1), (1, 2)],
                vec![(2, 1), (1, 0), (1, 2)],
                vec![(2, 2), (1, 0), (1, 1)],
            ]
        );
    }

    #[test]
    fn basis_new_canonicalises_and_rejects() {
        let b = Basis::new(&[(1, 3), (2, 5), (1, 0)]).unwrap();
        assert_eq!(b.factors(), &[(2, 5), (1, 0), (1, 3)]);
        assert_eq!(b.degree(), 4);
        assert_eq!(b.max_delay(), 5);
        assert_eq!(b.pattern(), vec![2, 1, 1]);
        assert!(Basis::new(&[(1, 0), (2, 0)]).is_none());
        assert!(Basis::new(&[(0, 1)]).is_none());
        assert!(Basis::new(&[]).is_none());
        assert_eq!(serde_json::to_string(&b).unwrap(), "[[2,5],[1,0],[1,3]]");
    }

    #[test]
    fn legendre_and_hermite_hand_values() {
        // P̃₂(x) = √5(3x²−1)/2, P̃₃(x) = √7(5x³−3x)/2; h₂ = (x²−1)/√2, h₃ = (x³−3x)/√6.
        let x = 0.3;
        let l = PolynomialFamily::Legendre;
        let h = PolynomialFamily::Hermite;
        assert!((l.eval(1, x) - 3f64.sqrt() * x).abs() < 1e-15);
        assert!((l.eval(2, x) - 5f64.sqrt() * (3.0 * x * x - 1.0) / 2.0).abs() < 1e-15);
        assert!((l.eval(3, x) - 7f64.sqrt() * (5.0 * x.powi(3) - 3.0 * x) / 2.0).abs() < 1e-15);
        assert!((h.eval(2, x) - (x * x - 1.0) / 2f64.sqrt()).abs() < 1e-15);
        assert!((h.eval(3, x) - (x.powi(3) - 3.0 * x) / 6f64.sqrt()).abs() < 1e-15);
        assert_eq!(l.eval(0, x), 1.0);
    }

    /// Gauss quadrature nodes and weights (Golub–Welsch) for a Jacobi matrix with zero
    /// diagonal and off-diagonal `beta(k)`, k = 1..n−1; weights sum to 1.
    fn golub_welsch(n: usize, beta: impl Fn(usize) -> f64) -> (Vec<f64>, Vec<f64>) {
        let mut j = DMatrix::<f64>::zeros(n, n);
        for k in 1..n {
            j[(k - 1, k)] = beta(k);
            j[(k, k - 1)] = beta(k);
        }
        let eig = SymmetricEigen::new(j);
        let w = (0..n).map(|i| eig.eigenvectors[(0, i)].powi(2)).collect();
        (eig.eigenvalues.iter().copied().collect(), w)
    }

    fn gram(family: PolynomialFamily, nodes: &[f64], weights: &[f64], dmax: usize) -> DMatrix<f64> {
        let mut g = DMatrix::<f64>::zeros(dmax + 1, dmax + 1);
        let mut buf = vec![0.0; dmax + 1];
        for (&x, &w) in nodes.iter().zip(weights) {
            family.eval_all(x, &mut buf);
            for a in 0..=dmax {
                for b in 0..=dmax {
                    g[(a, b)] += w * buf[a] * buf[b];
                }
            }
        }
        g
    }

    #[test]
    fn legendre_orthonormal_under_uniform_by_quadrature() {
        // 30-point Gauss–Legendre is exact up to degree 59 ≥ 2·8; weights normalised to the
        // U[−1,1] density. Legendre Jacobi matrix: β_k = k/√(4k²−1).
        let (x, w) = golub_welsch(30, |k| {
            let k = k as f64;
            k / (4.0 * k * k - 1.0).sqrt()
        });
        let g = gram(PolynomialFamily::Legendre, &x, &w, 8);
        let err = (g - DMatrix::<f64>::identity(9, 9)).abs().max();
        assert!(err < 1e-12, "max |E[P̃_a P̃_b] − δ_ab| = {err}");
    }

    #[test]
    fn hermite_orthonormal_under_gaussian_by_quadrature() {
        // Probabilists' Gauss–Hermite: β_k = √k; 30 points exact to degree 59.
        let (x, w) = golub_welsch(30, |k| (k as f64).sqrt());
        let g = gram(PolynomialFamily::Hermite, &x, &w, 8);
        let err = (g - DMatrix::<f64>::identity(9, 9)).abs().max();
        assert!(err < 1e-10, "max |E[h_a h_b] − δ_ab| = {err}");
    }

    #[test]
    fn legendre_orthonormal_monte_carlo() {
        use rand::Rng;
        let mut rng = crate::pam::noise::stream(3, "ipc/test/mc");
        let n = 200_000;
        let zeta: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..=1.0)).collect();
        let t = PolynomialTable::new(PolynomialFamily::Legendre, &zeta, 4);
        for a in 1..=4 {
            for b in 1..=4 {
                let m: f64 = t.degree(a).iter().zip(t.degree(b)).map(|(x, y)| x * y).sum::<f64>() / n as f64;
                let want = if a == b { 1.0 } else { 0.0 };
                // Standard error of the mean of P̃_a P̃_b is below 3/√n ≈ 0.007.
                assert!((m - want).abs() < 0.03, "E[P̃{a} P̃{b}] = {m}");
            }
        }
    }

    #[test]
    fn table_matches_pointwise_eval() {
        let zeta = [-1.0, -0.2, 0.0, 0.7, 1.0];
        let t = PolynomialTable::new(PolynomialFamily::Hermite, &zeta, 3);
        assert_eq!(t.len(), 5);
        for d in 1..=3 {
            for (n, &z) in zeta.iter().enumerate() {
                assert_eq!(t.degree(d)[n], PolynomialFamily::Hermite.eval(d, z));
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn enumeration_matches_formula_and_is_canonical(d in 1u32..=6, k in 0u32..=7) {
            for p in partitions(d, k as usize + 1) {
                let bases = bases_for_pattern(&p, k);
                prop_assert_eq!(bases.len() as u128, count_for_pattern(&p, k));
                let mut seen = std::collections::HashSet::new();
                for b in &bases {
                    prop_assert_eq!(b.degree(), d);
                    prop_assert!(b.max_delay() <= k);
                    prop_assert_eq!(&b.pattern(), &p);
                    // canonical: rebuilding from the factors gives the same basis
                    let canonical = Basis::new(b.factors());
                    prop_assert_eq!(canonical.as_ref(), Some(b));
                    prop_assert!(seen.insert(b.clone()));
                }
            }
            // Too many parts for the delays: no basis.
            prop_assert_eq!(count_for_pattern(&vec![1; k as usize + 2], k), 0);
        }
    }
}
