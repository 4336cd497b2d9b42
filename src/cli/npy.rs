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

/// Longest .npy header read, bytes (numpy writes one of a few hundred).
const MAX_HEADER_BYTES: usize = 1 << 20;

/// The values a shape declares, if they fit in `available` bytes of float64.
fn values_within(shape: &[u64], available: u64) -> Option<u64> {
    shape
        .iter()
        .try_fold(1u64, |n, &s| n.checked_mul(s))
        .filter(|n| n.checked_mul(8).is_some_and(|b| b <= available))
}

/// The magic, version, length and header of a .npy file, read whole (the header's length
/// bounded by [`MAX_HEADER_BYTES`]); and where the header's text starts.
fn read_header(reader: &mut impl Read, what: &str) -> anyhow::Result<(Vec<u8>, usize)> {
    let unreadable = || format!("{what} is not a readable .npy file");
    let mut head = vec![0u8; 10];
    reader.read_exact(&mut head).with_context(unreadable)?;
    if &head[..6] != b"\x93NUMPY" {
        bail!("{}: it does not start with the .npy magic (\\x93NUMPY)", unreadable());
    }
    let len = match head[6] {
        1 => usize::from(u16::from_le_bytes([head[8], head[9]])),
        2 | 3 => {
            let mut more = [0u8; 2];
            reader.read_exact(&mut more).with_context(unreadable)?;
            head.extend_from_slice(&more);
            u32::from_le_bytes([head[8], head[9], more[0], more[1]]) as usize
        }
        v => bail!("{what}: .npy format version {v} is not supported (1, 2 or 3)"),
    };
    if len > MAX_HEADER_BYTES {
        bail!("{what}: its header declares {len} bytes, more than the {MAX_HEADER_BYTES} a .npy header may have here");
    }
    let text = head.len();
    head.resize(text + len, 0);
    reader.read_exact(&mut head[text..]).with_context(unreadable)?;
    Ok((head, text))
}

/// The shape a header's dict declares (`'shape': (a, b, )`), when it reads as one.
fn declared_shape(header: &str) -> Option<Vec<u64>> {
    let rest = &header[header.find("'shape'")?..];
    let open = rest.find('(')?;
    let close = open + rest[open..].find(')')?;
    rest[open + 1..close]
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().ok())
        .collect()
}

/// Reads the array of `reader`, which holds `available` bytes in all (header included);
/// `what` names the input in errors (e.g. "--states x.npy").
pub fn read(mut reader: impl Read, available: u64, what: &str) -> anyhow::Result<Npy> {
    // The header's shape is checked before npyz parses it: npyz multiplies the dimensions
    // unchecked (a panic where overflow checks are on: the fuzz target `npy_input` found
    // `(1099511627776, 1073741824)`; a wrapped count elsewhere).
    let (header, text) = read_header(&mut reader, what)?;
    if let Some(shape) = declared_shape(&String::from_utf8_lossy(&header[text..])) {
        if values_within(&shape, available).is_none() {
            bail!("{what}: its header declares shape {shape:?}, more values than the file's {available} bytes hold");
        }
    }
    let npy = npyz::NpyFile::new(std::io::Cursor::new(header).chain(reader))
        .with_context(|| format!("{what} is not a readable .npy file"))?;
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
    let dims: Vec<u64> = shape.iter().map(|&s| s as u64).collect();
    let values = values_within(&dims, available).with_context(|| {
        format!("{what}: its header declares shape {shape:?}, more values than the file's {available} bytes hold")
    })?;
    let fortran = npy.order() == npyz::Order::Fortran;
    let data = npy.into_vec::<f64>().with_context(|| format!("reading {what}"))?;
    if data.len() as u64 != values {
        bail!("{what}: {} values for shape {shape:?}", data.len());
    }
    Ok(Npy { shape, fortran, data })
}

#[cfg(test)]
mod tests {
    use super::*;
    use npyz::WriterBuilder;

    /// The fuzz target's input (fuzz/regressions/npy_input/): a shape whose product
    /// overflows u64 is refused with the shape, before npyz multiplies it.
    #[test]
    fn a_shape_whose_count_overflows_is_refused_by_its_header() {
        let bytes = include_bytes!("../../fuzz/regressions/npy_input/shape-overflows-u64.npy");
        let e = read(&bytes[..], bytes.len() as u64, "x.npy").err().expect("refused");
        assert!(
            e.to_string().contains("declares shape [1099511627776, 1073741824]"),
            "{e}"
        );
    }

    #[test]
    fn a_float64_array_reads_and_a_truncated_or_foreign_file_says_what_it_is() {
        let mut bytes = Vec::new();
        {
            let mut w = npyz::WriteOptions::<f64>::new()
                .default_dtype()
                .shape(&[2, 3])
                .writer(&mut bytes)
                .begin_nd()
                .unwrap();
            w.extend([1.0f64, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap();
            w.finish().unwrap();
        }
        let a = read(&bytes[..], bytes.len() as u64, "x.npy").unwrap();
        assert_eq!((a.shape.as_slice(), a.data.len(), a.fortran), (&[2, 3][..], 6, false));
        // A file cut short: the values it lacks are named as a failed read of it.
        let e = read(&bytes[..bytes.len() - 8], bytes.len() as u64 - 8, "x.npy")
            .err()
            .unwrap();
        assert!(format!("{e:#}").starts_with("reading x.npy"), "{e:#}");
        let e = read(&b"PK\x03\x04 not numpy at all"[..], 25, "x.npy").err().unwrap();
        assert!(e.to_string().contains("not a readable .npy file"), "{e}");
    }
}
