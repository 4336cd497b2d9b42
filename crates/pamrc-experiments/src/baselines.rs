//! Baselines of the open-loop tasks (spec 5): the ESN of paper Eq. 14-15 with the A_cp grid
//! search, and the split of a run into washout / training / evaluation blocks shared with
//! the PRC readouts.
//!
//! Everything streams: an ESN's states are never stored, only the Gram matrices of the fit,
//! validation and evaluation blocks ([`pamrc_core::reservoir::ridge`]), so a 600-node ESN over
//! 50,000 steps needs O(N²) memory per coupling.

use rayon::prelude::*;
use serde::Serialize;

use super::ExperimentError;
use pamrc_core::pam::noise;
use pamrc_core::reservoir::esn::Esn;
use pamrc_core::reservoir::ridge::{Gram, Lambda, Readout, RidgeData};

/// Washout / training / evaluation block lengths of a run (in that order).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Split {
    /// N_wash.
    pub wash: usize,
    /// N_train (its last 10% choose λ).
    pub train: usize,
    /// N_eval.
    pub eval: usize,
}

impl Split {
    /// Steps in all.
    pub fn total(&self) -> usize {
        self.wash + self.train + self.eval
    }

    /// Which block step `n` is in, and its index there.
    pub fn block(&self, n: usize) -> Block {
        if n < self.wash {
            Block::Wash
        } else if n < self.wash + self.train {
            Block::Train(n - self.wash)
        } else if n < self.total() {
            Block::Eval(n - self.wash - self.train)
        } else {
            Block::After
        }
    }
}

/// Position of a step in a [`Split`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Block {
    /// Washout.
    Wash,
    /// Training row i.
    Train(usize),
    /// Evaluation row i.
    Eval(usize),
    /// Past the split.
    After,
}

/// A readout trained on the training block (λ by validation) and scored on the evaluation
/// block, from streamed rows; optionally also on training prefixes of several sizes.
pub struct StreamedFit {
    split: Split,
    full: RidgeData,
    eval: Gram,
    prefixes: Vec<(usize, RidgeData)>,
}

/// What a [`StreamedFit`] measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FitScores {
    /// NMSE on the validation block (last 10% of training) at the chosen λ.
    pub validation_nmse: f64,
    /// NMSE on the evaluation block.
    pub eval_nmse: f64,
    /// λ chosen.
    pub lambda: f64,
    /// Evaluation NMSE per training prefix size, in the order given.
    pub eval_nmse_by_train_size: Vec<f64>,
    /// The readout trained on the whole training block.
    #[serde(skip)]
    pub readout: Readout,
}

impl StreamedFit {
    /// Rows of `dim` features; `train_sizes` ≤ `split.train` get their own prefix fits.
    pub fn new(dim: usize, split: Split, train_sizes: &[usize]) -> Self {
        Self {
            split,
            full: RidgeData::new(dim, 1),
            eval: Gram::new(dim, 1),
            prefixes: train_sizes.iter().map(|&n| (n, RidgeData::new(dim, 1))).collect(),
        }
    }

    /// Adds the row of step `n` with target `y`.
    pub fn push(&mut self, n: usize, x: &[f64], y: f64) {
        match self.split.block(n) {
            Block::Train(i) => {
                self.full.push_split(i, self.split.train, x, &[y]);
                for (size, data) in &mut self.prefixes {
                    if i < *size {
                        data.push_split(i, *size, x, &[y]);
                    }
                }
            }
            Block::Eval(_) => self.eval.push(x, &[y]),
            Block::Wash | Block::After => {}
        }
    }

    /// Trains (λ by validation over the spec's grid) and scores.
    pub fn finish(mut self) -> Result<FitScores, ExperimentError> {
        let trained = self.full.train(&Lambda::grid())?;
        let eval_nmse = self.eval.nmse(&trained.readout)?[0];
        let mut by_size = Vec::with_capacity(self.prefixes.len());
        for (_, data) in &mut self.prefixes {
            let t = data.train(&Lambda::grid())?;
            by_size.push(self.eval.nmse(&t.readout)?[0]);
        }
        Ok(FitScores {
            validation_nmse: trained.validation_nmse.unwrap_or(f64::NAN),
            eval_nmse,
            lambda: trained.readout.lambda,
            eval_nmse_by_train_size: by_size,
            readout: trained.readout,
        })
    }
}

/// A readout on columns `cols` of stored states (`states` row-major, `dim_all` per step):
/// the scores of [`StreamedFit`] and the full readout's predictions on the evaluation block.
pub fn fit_stored(
    states: &[f64],
    dim_all: usize,
    cols: &[usize],
    targets: &[f64],
    split: Split,
    train_sizes: &[usize],
) -> Result<(FitScores, Vec<f64>), ExperimentError> {
    let mut fit = StreamedFit::new(cols.len(), split, train_sizes);
    let mut x = vec![0.0; cols.len()];
    let row = |n: usize, x: &mut [f64]| {
        let r = &states[n * dim_all..(n + 1) * dim_all];
        for (dst, &c) in x.iter_mut().zip(cols) {
            *dst = r[c];
        }
    };
    for (n, &y) in targets.iter().enumerate().take(split.total()) {
        row(n, &mut x);
        fit.push(n, &x, y);
    }
    let scores = fit.finish()?;
    let pred = (split.wash + split.train..split.total())
        .map(|n| {
            row(n, &mut x);
            scores.readout.predict(&x)
        })
        .collect();
    Ok((scores, pred))
}

/// Scores of an N-node ESN (weights from `seed`) for every coupling A_cp in `couplings`,
/// run as one batch; the readout of each coupling sees x_t after input u_t.
pub fn esn_scores(
    inputs: &[f64],
    targets: &[f64],
    split: Split,
    nodes: usize,
    seed: u64,
    couplings: &[f64],
    train_sizes: &[usize],
) -> Result<Vec<FitScores>, ExperimentError> {
    let esn = Esn::new(nodes, seed)?;
    let mut fits: Vec<StreamedFit> = couplings
        .iter()
        .map(|_| StreamedFit::new(nodes, split, train_sizes))
        .collect();
    let mut row = vec![0.0; nodes];
    esn.run_batch(&inputs[..split.total()], couplings, |t, states| {
        for (g, fit) in fits.iter_mut().enumerate() {
            for (dst, src) in row.iter_mut().zip(states.col(g).iter()) {
                *dst = *src;
            }
            fit.push(t, &row, targets[t]);
        }
    });
    fits.into_iter().map(StreamedFit::finish).collect()
}

/// How the coupling A_cp is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Selection {
    /// The whole grid on the full split, every seed; the coupling with the best mean
    /// validation NMSE.
    Full,
    /// The whole grid on a shorter split with the first seed, then the chosen coupling on
    /// the full split for every seed (large reservoirs).
    Short(Split),
}

/// An ESN evaluated on a task.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EsnEvaluation {
    /// N.
    pub nodes: usize,
    /// Chosen A_cp.
    pub coupling: f64,
    /// How it was chosen.
    pub selection: Selection,
    /// Mean validation NMSE per grid coupling (of the selection runs).
    pub validation_nmse_by_coupling: Vec<f64>,
    /// Weight seeds averaged over.
    pub seeds: usize,
    /// Evaluation NMSE per seed at the chosen coupling.
    pub eval_nmse_per_seed: Vec<f64>,
    /// Their mean.
    pub eval_nmse: f64,
    /// Mean evaluation NMSE per training prefix size.
    pub eval_nmse_by_train_size: Vec<f64>,
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Evaluates an N-node ESN averaged over `seeds` weight draws (spec 5: A_in = 1, A_cp on the
/// grid 0…1.2).
#[allow(clippy::too_many_arguments)]
pub fn evaluate_esn(
    inputs: &[f64],
    targets: &[f64],
    split: Split,
    nodes: usize,
    master_seed: u64,
    seeds: usize,
    selection: Selection,
    couplings: &[f64],
    train_sizes: &[usize],
) -> Result<EsnEvaluation, ExperimentError> {
    let started = std::time::Instant::now();
    let seed_of = |i: usize| noise::stream_seed(master_seed, &format!("esn/{nodes}/{i}"));
    let seeds = seeds.max(1);
    let (best, val_by_coupling, per_seed, by_size) = match selection {
        Selection::Full => {
            let runs: Vec<Vec<FitScores>> = (0..seeds)
                .into_par_iter()
                .map(|i| esn_scores(inputs, targets, split, nodes, seed_of(i), couplings, train_sizes))
                .collect::<Result<_, _>>()?;
            let val: Vec<f64> = (0..couplings.len())
                .map(|g| mean(&runs.iter().map(|r| r[g].validation_nmse).collect::<Vec<_>>()))
                .collect();
            let best = argmin(&val);
            let per_seed: Vec<f64> = runs.iter().map(|r| r[best].eval_nmse).collect();
            let by_size = (0..train_sizes.len())
                .map(|j| {
                    mean(
                        &runs
                            .iter()
                            .map(|r| r[best].eval_nmse_by_train_size[j])
                            .collect::<Vec<_>>(),
                    )
                })
                .collect();
            (best, val, per_seed, by_size)
        }
        Selection::Short(short) => {
            let sel = esn_scores(inputs, targets, short, nodes, seed_of(0), couplings, &[])?;
            let val: Vec<f64> = sel.iter().map(|s| s.validation_nmse).collect();
            let best = argmin(&val);
            let runs: Vec<FitScores> = (0..seeds)
                .into_par_iter()
                .map(|i| {
                    esn_scores(
                        inputs,
                        targets,
                        split,
                        nodes,
                        seed_of(i),
                        &couplings[best..=best],
                        train_sizes,
                    )
                    .map(|mut v| v.remove(0))
                })
                .collect::<Result<_, _>>()?;
            let per_seed: Vec<f64> = runs.iter().map(|r| r.eval_nmse).collect();
            let by_size = (0..train_sizes.len())
                .map(|j| mean(&runs.iter().map(|r| r.eval_nmse_by_train_size[j]).collect::<Vec<_>>()))
                .collect();
            (best, val, per_seed, by_size)
        }
    };
    tracing::debug!(
        nodes,
        seeds,
        elapsed_s = started.elapsed().as_secs_f64(),
        "ESN evaluated"
    );
    Ok(EsnEvaluation {
        nodes,
        coupling: couplings[best],
        selection,
        validation_nmse_by_coupling: val_by_coupling,
        seeds,
        eval_nmse: mean(&per_seed),
        eval_nmse_per_seed: per_seed,
        eval_nmse_by_train_size: by_size,
    })
}

fn argmin(v: &[f64]) -> usize {
    v.iter()
        .enumerate()
        .filter(|(_, x)| x.is_finite())
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map_or(0, |(i, _)| i)
}

#[cfg(test)]
mod tests {
    use super::*;
    use pamrc_core::reservoir::esn::coupling_grid;
    use rand::Rng;

    #[test]
    fn split_blocks() {
        let s = Split {
            wash: 2,
            train: 3,
            eval: 2,
        };
        let b: Vec<Block> = (0..8).map(|n| s.block(n)).collect();
        assert_eq!(
            b,
            vec![
                Block::Wash,
                Block::Wash,
                Block::Train(0),
                Block::Train(1),
                Block::Train(2),
                Block::Eval(0),
                Block::Eval(1),
                Block::After
            ]
        );
    }

    #[test]
    fn esn_learns_a_delayed_input() {
        // y_t = u_{t−1}: a linear memory task any ESN with coupling > 0 does well.
        let mut rng = noise::stream(1, "test/esn-task");
        let u: Vec<f64> = (0..3000).map(|_| rng.random_range(0.0..0.5)).collect();
        let y: Vec<f64> = (0..3000).map(|t| if t > 0 { u[t - 1] } else { 0.0 }).collect();
        let split = Split {
            wash: 100,
            train: 2000,
            eval: 900,
        };
        let e = evaluate_esn(&u, &y, split, 20, 3, 2, Selection::Full, &coupling_grid(), &[200, 2000]).unwrap();
        assert!(e.eval_nmse < 0.05, "{e:?}");
        assert!(e.coupling > 0.0, "memory needs coupling: {e:?}");
        assert_eq!(e.eval_nmse_by_train_size.len(), 2);
        assert!(e.eval_nmse_by_train_size[1] <= e.eval_nmse_by_train_size[0] + 1e-6);
    }
}
