//! `.npy` input of `pamrc ipc`: a float64 array of any order, checked against the bytes that
//! are really there before anything is allocated (a header may claim any shape). Depends on
//! npyz and anyhow only, so the fuzz target `npy_input` builds this very file.

use std::io::Read;

use anyhow::{bail, Context};

/// A float64 array read from .npy: its shape and its values in storage order.
pub struct Npy {
    /// The shape.
    pub shape: Vec<usize>,
    /// Fortran (column-major) order.
    pub fortran: bool,
    /// The values in storage order.
    pub data: Vec<f64>,
}

/// Reads the array of `reader`, which holds `available` bytes in all (header included);
/// `what` names the input in errors (e.g. "--states x.npy").
pub fn read(reader: impl Read, available: u64, what: &str) -> anyhow::Result<Npy> {
    let npy = npyz::NpyFile::new(reader).with_context(|| format!("{what} is not a readable .npy file"))?;
    let dtype = npy.dtype();
    let is_f8 = matches!(&dtype, npyz::DType::Plain(ts) if ts.to_string().ends_with("f8"));
    if !is_f8 {
        bail!(
            "{what} has dtype {}; it must be float64 (numpy: a.astype(np.float64))",
            dtype.descr()
        );
    }
    let shape = npy
        .shape()
        .iter()
        .map(|&s| usize::try_from(s))
        .collect::<Result<Vec<_>, _>>()
        .with_context(|| format!("{what}: shape too large"))?;
    // The header's claim against the bytes there: a forged shape must not allocate.
    let values = shape
        .iter()
        .try_fold(1u64, |n, &s| n.checked_mul(s as u64))
        .filter(|n| n.checked_mul(8).is_some_and(|b| b <= available))
        .with_context(|| {
            format!("{what}: its header declares shape {shape:?}, more values than the file's {available} bytes hold")
        })?;
    let fortran = npy.order() == npyz::Order::Fortran;
    let data = npy.into_vec::<f64>().with_context(|| format!("reading {what}"))?;
    if data.len() as u64 != values {
        bail!("{what}: {} values for shape {shape:?}", data.len());
    }
    Ok(Npy { shape, fortran, data })
}
