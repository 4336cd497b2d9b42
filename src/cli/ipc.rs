//! `pamrc ipc`: the information processing capacity of recorded states (a T x N float64
//! `.npy`) driven by a recorded input (a (T,) or (T x 1) float64 `.npy`). Writes
//! `DIR/results.json` atomically and prints a short summary.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use faer::MatRef;
use pamrc_core::ipc::{self, InputDistribution, IpcParams, ThresholdRule};

use super::npy::Npy;

/// Arguments of `pamrc ipc`.
#[derive(Debug, clap::Args)]
pub struct IpcArgs {
    /// States: a (T x N) float64 .npy file, rows = time (C or Fortran order).
    #[arg(long, value_name = "X.npy")]
    states: PathBuf,
    /// Input: a (T,) or (T x 1) float64 .npy file.
    #[arg(long, value_name = "U.npy")]
    input: PathBuf,
    /// Leading samples discarded (states and input); the next K samples (K the largest
    /// maximum delay) are dropped too, so that every target uses the same rows.
    #[arg(long, default_value_t = 0)]
    washout: usize,
    /// Largest total degree of the bases.
    #[arg(long, default_value_t = ipc::DEFAULT_MAX_DEGREE)]
    max_degree: u32,
    /// Largest delay per degree, DEGREE:DELAY,... (0 = current input only).
    #[arg(long, default_value = "1:30,2:15,3:10,4:6,5:5", value_parser = parse_delays)]
    max_delay: DelayMap,
    /// Permutations of the input per degree pattern (with --threshold surrogate).
    #[arg(long, default_value_t = ipc::DEFAULT_SURROGATES)]
    surrogates: usize,
    /// Finite-sample threshold: Kubota's surrogates (factor 1.2), Dambre's chi2
    /// (p = 0.999, kappa = 2), or none.
    #[arg(long, value_enum, default_value_t = Threshold::Surrogate)]
    threshold: Threshold,
    /// Law of the input: uniform (Legendre) or gaussian (Hermite).
    #[arg(long, value_enum, default_value_t = Distribution::Uniform)]
    distribution: Distribution,
    /// Range of a uniform input, LOW:HIGH (default -1:1).
    #[arg(long, value_name = "LOW:HIGH", value_parser = parse_range, allow_hyphen_values = true)]
    input_range: Option<Range>,
    /// Mean of a gaussian input (default: estimated from the input after washout).
    #[arg(long, allow_hyphen_values = true)]
    input_mean: Option<f64>,
    /// Standard deviation of a gaussian input (default: estimated from the input after washout).
    #[arg(long)]
    input_std: Option<f64>,
    /// Scale every state variable to unit variance before the SVD.
    #[arg(long)]
    standardize: bool,
    /// Skip the check that the input is an i.i.d. sample of the declared law (the
    /// capacities of any other input are not meaningful).
    #[arg(long)]
    no_input_check: bool,
    /// Master seed of the surrogates.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output directory (created if missing); receives results.json.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
}

/// The finite-sample threshold on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Threshold {
    Surrogate,
    Chi2,
    None,
}

/// The input law on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Distribution {
    Uniform,
    Gaussian,
}

/// Maximum delay per degree, parsed from `1:30,2:15`.
#[derive(Debug, Clone, PartialEq)]
struct DelayMap(BTreeMap<u32, u32>);

/// A LOW:HIGH range.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Range {
    low: f64,
    high: f64,
}

fn parse_delays(s: &str) -> Result<DelayMap, String> {
    pamrc_core::ipc::parse_max_delays(s).map(DelayMap)
}

fn parse_range(s: &str) -> Result<Range, String> {
    let (a, b) = s
        .split_once(':')
        .ok_or_else(|| format!("'{s}' is not LOW:HIGH (e.g. 0.1:0.5)"))?;
    let low: f64 = a.trim().parse().map_err(|_| format!("'{a}' is not a number"))?;
    let high: f64 = b.trim().parse().map_err(|_| format!("'{b}' is not a number"))?;
    Ok(Range { low, high })
}

pub(super) fn read_npy(path: &Path, flag: &str) -> anyhow::Result<Npy> {
    let file = File::open(path).with_context(|| format!("cannot open {flag} {}", path.display()))?;
    let available = file
        .metadata()
        .with_context(|| format!("cannot read {flag} {}", path.display()))?
        .len();
    super::npy::read(BufReader::new(file), available, &format!("{flag} {}", path.display()))
}

/// The states as a T x N view of the file's data (either order).
fn states_view(npy: &Npy) -> anyhow::Result<MatRef<'_, f64>> {
    match npy.shape[..] {
        [t, n] if npy.fortran => Ok(MatRef::from_column_major_slice(&npy.data, t, n)),
        [t, n] => Ok(MatRef::from_row_major_slice(&npy.data, t, n)),
        [t] => Ok(MatRef::from_column_major_slice(&npy.data, t, 1)),
        ref s => bail!("--states must be a 2-D (T x N) array, got shape {s:?}"),
    }
}

/// The input samples of a (T,) or (T x 1) array.
fn input_samples(npy: &Npy) -> anyhow::Result<&[f64]> {
    match npy.shape[..] {
        [_] | [_, 1] => Ok(&npy.data),
        ref s => bail!("--input must have shape (T,) or (T, 1), got {s:?}"),
    }
}

impl IpcArgs {
    fn params(&self, input: &[f64]) -> anyhow::Result<IpcParams> {
        let distribution = match self.distribution {
            Distribution::Uniform => {
                if self.input_mean.is_some() || self.input_std.is_some() {
                    bail!("--input-mean/--input-std apply to --distribution gaussian; for a uniform input give --input-range LOW:HIGH");
                }
                let r = self.input_range.unwrap_or(Range { low: -1.0, high: 1.0 });
                InputDistribution::Uniform {
                    low: r.low,
                    high: r.high,
                }
            }
            Distribution::Gaussian => {
                if self.input_range.is_some() {
                    bail!("--input-range applies to --distribution uniform; for a gaussian input give --input-mean and --input-std");
                }
                let used = input.get(self.washout..).unwrap_or(&[]);
                let (mean_est, std_est) = pamrc_core::reservoir::metrics::mean_std(used);
                let mean = self.input_mean.unwrap_or(mean_est);
                let std = match self.input_std {
                    Some(s) => s,
                    None => {
                        // The estimate about the given or estimated mean.
                        let n = used.len().max(1) as f64;
                        if self.input_mean.is_some() {
                            (used.iter().map(|u| (u - mean).powi(2)).sum::<f64>() / n).sqrt()
                        } else {
                            std_est
                        }
                    }
                };
                InputDistribution::Gaussian { mean, std }
            }
        };
        let threshold = match self.threshold {
            Threshold::Surrogate => ThresholdRule::Surrogate {
                surrogates: self.surrogates,
                factor: ipc::DEFAULT_SURROGATE_FACTOR,
            },
            Threshold::Chi2 => ThresholdRule::chi_squared(),
            Threshold::None => ThresholdRule::None,
        };
        Ok(IpcParams {
            max_degree: self.max_degree,
            max_delays: self.max_delay.0.clone(),
            threshold,
            distribution,
            washout: self.washout,
            standardize: self.standardize,
            seed: self.seed,
            check_input: !self.no_input_check,
        })
    }
}

/// Runs the computation and writes the results.
pub fn run(args: IpcArgs) -> anyhow::Result<()> {
    let states_npy = read_npy(&args.states, "--states")?;
    let input_npy = read_npy(&args.input, "--input")?;
    let states = states_view(&states_npy)?;
    let input = input_samples(&input_npy)?;
    let params = args.params(input)?;
    let report = ipc::compute(states, input, &params)?;

    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create --out {}", args.out.display()))?;
    let path = args.out.join("results.json");
    let mut tmp = tempfile::NamedTempFile::new_in(&args.out)
        .with_context(|| format!("cannot write in --out {}", args.out.display()))?;
    {
        let mut w = BufWriter::new(tmp.as_file_mut());
        serde_json::to_writer_pretty(&mut w, &report)?;
        w.write_all(b"\n")?;
        w.flush()?;
    }
    tmp.persist(&path)
        .with_context(|| format!("cannot write {}", path.display()))?;

    let method = match params.threshold {
        ThresholdRule::Surrogate { .. } => "surrogate",
        ThresholdRule::ChiSquared { .. } => "chi2",
        ThresholdRule::None => "none",
    };
    let mut text = format!(
        "IPC total {:.4} of rank {} ({} bases, threshold {method}, {:.2} s)",
        report.total, report.rank, report.n_bases, report.elapsed_s
    );
    for (d, c) in &report.by_degree {
        text.push_str(&format!("\n  degree {d}: {c:.4}"));
    }
    text.push_str(&format!("\nwrote {}", path.display()));
    super::print_stdout(&text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_delay_maps_and_ranges() {
        let m = parse_delays("1:30,2:15, 3:10").unwrap();
        assert_eq!(m.0, [(1, 30), (2, 15), (3, 10)].into_iter().collect());
        assert!(parse_delays("1-30").unwrap_err().contains("DEGREE:DELAY"));
        assert!(parse_delays("1:3,1:4").unwrap_err().contains("twice"));
        assert!(parse_delays("").is_err());
        assert_eq!(parse_range("-1:1").unwrap(), Range { low: -1.0, high: 1.0 });
        assert!(parse_range("0.1").is_err());
    }
}
