//! Reading a rig's recording for `pamrc calibrate`: a `pamrc serve` recording (its
//! directory with `manifest.json` and `parts/`, the `parts/` directory, or one exported
//! Parquet file), a CSV file with the same column names, or .npy arrays.
//!
//! Column names (as `pamrc serve` writes them, `crates/pamrc-server/src/recording.rs`):
//! `u_mpa[r]` and `load_n[r]` per rig r, sensor sub-samples `{rig}.{sensor}[k]`, and `t_s`.
//! A CSV may drop the rig (`u_mpa`, `load_n`, `{sensor}[k]`). τ comes from the manifest, else
//! from the steps of `t_s`, else from `--tau-s`.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use arrow_array::{Array, Float64Array, RecordBatch, UInt64Array};
use pamrc_calibrate::Recording;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

/// Numeric columns of a table, by name, in file order.
#[derive(Debug, Default)]
pub struct Columns {
    names: Vec<String>,
    values: BTreeMap<String, Vec<f64>>,
}

impl Columns {
    fn push(&mut self, name: &str, mut values: Vec<f64>) {
        match self.values.get_mut(name) {
            Some(v) => v.append(&mut values),
            None => {
                self.names.push(name.to_string());
                self.values.insert(name.to_string(), values);
            }
        }
    }

    fn get(&self, name: &str) -> Option<&Vec<f64>> {
        self.values.get(name)
    }
}

/// A sensor column name `[RIG.]SENSOR[K]` split into (rig, sensor, k).
fn sensor_column(name: &str) -> Option<(Option<&str>, &str, usize)> {
    let inner = name.strip_suffix(']')?;
    let (base, k) = inner.rsplit_once('[')?;
    let k: usize = k.parse().ok()?;
    match base.rsplit_once('.') {
        Some((rig, sensor)) => Some((Some(rig), sensor, k)),
        None if base == "u_mpa" || base == "load_n" || base == "y_hat" || base == "target" => None,
        None => Some((None, base, k)),
    }
}

/// Where the inputs come from besides the table.
#[derive(Debug, Clone, Default)]
pub struct Hints {
    /// The rig to calibrate (`None`: the first).
    pub rig: Option<String>,
    /// τ from the manifest or the command line, s.
    pub tau_s: Option<f64>,
    /// A constant load for tables without a load column, N.
    pub load_n: Option<f64>,
}

/// The recording of one rig in `cols`.
pub fn recording_from_columns(cols: &Columns, hints: &Hints, source: &str) -> anyhow::Result<Recording> {
    // Rigs in order of their first sensor column; the rig's index r names u_mpa[r].
    let mut rigs: Vec<Option<&str>> = Vec::new();
    for name in &cols.names {
        if let Some((rig, _, _)) = sensor_column(name) {
            if !rigs.contains(&rig) {
                rigs.push(rig);
            }
        }
    }
    if rigs.is_empty() {
        bail!("{source}: no sensor columns (named like `sim-0.pressure[0]` or `pressure[0]`)");
    }
    let r = match &hints.rig {
        Some(want) => rigs.iter().position(|r| *r == Some(want.as_str())).with_context(|| {
            format!(
                "{source} has no rig `{want}`; its rigs: {}",
                rigs.iter()
                    .map(|r| r.unwrap_or("(unnamed)"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })?,
        None => 0,
    };
    let rig = rigs[r];
    let pick = |base: &str| -> Option<&Vec<f64>> {
        cols.get(&format!("{base}[{r}]"))
            .or_else(|| if r == 0 { cols.get(base) } else { None })
    };
    let commands = pick("u_mpa")
        .with_context(|| format!("{source}: no command column `u_mpa[{r}]` (or `u_mpa`)"))?
        .clone();
    let loads = match (pick("load_n"), hints.load_n) {
        (Some(l), _) => l.clone(),
        (None, Some(f)) => vec![f; commands.len()],
        (None, None) => {
            bail!("{source}: no load column `load_n[{r}]` (or `load_n`); give the constant load with --load-n")
        }
    };
    // Sensors of that rig in first-appearance order, and L.
    let mut sensors: Vec<&str> = Vec::new();
    let mut subsamples = 0;
    for name in &cols.names {
        if let Some((rr, s, k)) = sensor_column(name) {
            if rr == rig {
                if !sensors.contains(&s) {
                    sensors.push(s);
                }
                subsamples = subsamples.max(k + 1);
            }
        }
    }
    let prefix = rig.map(|r| format!("{r}.")).unwrap_or_default();
    let t = commands.len();
    let mut samples = vec![f64::NAN; t * subsamples * sensors.len()];
    for (j, s) in sensors.iter().enumerate() {
        for k in 0..subsamples {
            let name = format!("{prefix}{s}[{k}]");
            let col = cols
                .get(&name)
                .with_context(|| format!("{source}: column `{name}` is missing"))?;
            if col.len() != t {
                bail!("{source}: column `{name}` has {} rows, `u_mpa` {t}", col.len());
            }
            for (n, &v) in col.iter().enumerate() {
                samples[(n * subsamples + k) * sensors.len() + j] = v;
            }
        }
    }
    let tau_s = match (hints.tau_s, cols.get("t_s")) {
        (Some(tau), _) => tau,
        (None, Some(t_s)) if t_s.len() >= 2 => {
            let mut d: Vec<f64> = t_s.windows(2).map(|w| w[1] - w[0]).filter(|d| *d > 0.0).collect();
            d.sort_by(f64::total_cmp);
            *d.get(d.len() / 2)
                .with_context(|| format!("{source}: `t_s` never increases"))?
        }
        _ => bail!("{source}: no `t_s` column to take τ from; give it with --tau-s"),
    };
    Ok(Recording::new(
        tau_s,
        subsamples,
        sensors.iter().map(|s| s.to_string()).collect(),
        commands,
        loads,
        samples,
        source,
    )?)
}

fn parquet_files(path: &Path) -> anyhow::Result<Vec<PathBuf>> {
    if path.is_file() {
        return Ok(vec![path.to_path_buf()]);
    }
    let dir = if path.join("parts").is_dir() {
        path.join("parts")
    } else {
        path.to_path_buf()
    };
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .with_context(|| format!("cannot read the recording directory {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "parquet"))
        .collect();
    files.sort();
    if files.is_empty() {
        bail!(
            "{} holds no .parquet files (a pamrc recording has them under parts/)",
            dir.display()
        );
    }
    Ok(files)
}

fn batch_columns(batch: &RecordBatch, cols: &mut Columns) {
    let schema = batch.schema();
    for (i, field) in schema.fields().iter().enumerate() {
        let col = batch.column(i);
        if let Some(a) = col.as_any().downcast_ref::<Float64Array>() {
            cols.push(
                field.name(),
                (0..a.len())
                    .map(|i| if a.is_null(i) { f64::NAN } else { a.value(i) })
                    .collect(),
            );
        } else if let Some(a) = col.as_any().downcast_ref::<UInt64Array>() {
            cols.push(field.name(), (0..a.len()).map(|i| a.value(i) as f64).collect());
        }
    }
}

/// τ of rig `rig` (or the first) from a recording's `manifest.json`, if there is one.
fn manifest_tau(path: &Path, rig: Option<&str>) -> Option<f64> {
    let dir = if path.is_file() { path.parent()? } else { path };
    // The recording's directory, or its parent when given `parts/`.
    let text = std::fs::read_to_string(dir.join("manifest.json"))
        .ok()
        .or_else(|| std::fs::read_to_string(dir.parent()?.join("manifest.json")).ok())?;
    let m: serde_json::Value = serde_json::from_str(&text).ok()?;
    let rigs = m.get("session")?.get("rigs")?.as_array()?;
    let info = match rig {
        Some(id) => rigs.iter().find(|r| r.get("id").and_then(|v| v.as_str()) == Some(id))?,
        None => rigs.first()?,
    };
    info.get("tau_s")?.as_f64()
}

/// A `pamrc serve` recording (directory or Parquet file).
pub fn read_parquet(path: &Path, hints: &Hints) -> anyhow::Result<Recording> {
    let mut cols = Columns::default();
    for f in parquet_files(path)? {
        let file = File::open(&f).with_context(|| format!("cannot open {}", f.display()))?;
        let reader = ParquetRecordBatchReaderBuilder::try_new(file)
            .and_then(|b| b.build())
            .with_context(|| format!("{} is not a readable Parquet file", f.display()))?;
        for batch in reader {
            batch_columns(&batch.with_context(|| format!("reading {}", f.display()))?, &mut cols);
        }
    }
    let hints = Hints {
        tau_s: hints.tau_s.or_else(|| manifest_tau(path, hints.rig.as_deref())),
        ..hints.clone()
    };
    recording_from_columns(&cols, &hints, &path.display().to_string())
}

/// A CSV table with a header row of column names; columns that are not all numbers (e.g.
/// `phase`) are ignored, empty cells are missing values.
pub fn read_csv(path: &Path, hints: &Hints) -> anyhow::Result<Recording> {
    let mut reader = csv::Reader::from_path(path).with_context(|| format!("cannot open {}", path.display()))?;
    let header: Vec<String> = reader
        .headers()
        .with_context(|| format!("{}: no header row", path.display()))?
        .iter()
        .map(|s| s.trim().to_string())
        .collect();
    let mut values: Vec<Vec<f64>> = vec![Vec::new(); header.len()];
    let mut numeric = vec![true; header.len()];
    for (row, record) in reader.records().enumerate() {
        let record = record.with_context(|| format!("{}: row {}", path.display(), row + 2))?;
        for (j, field) in record.iter().enumerate().take(header.len()) {
            let field = field.trim();
            if field.is_empty() {
                values[j].push(f64::NAN);
            } else if let Ok(v) = field.parse::<f64>() {
                values[j].push(v);
            } else {
                numeric[j] = false;
            }
        }
    }
    let mut cols = Columns::default();
    for (j, name) in header.iter().enumerate() {
        if numeric[j] {
            cols.push(name, std::mem::take(&mut values[j]));
        }
    }
    recording_from_columns(&cols, hints, &path.display().to_string())
}

/// .npy arrays: `samples` T × L × M (or T × L·M with `subsamples`), `commands` T, `loads` T
/// (or the constant `hints.load_n`), `sensors` naming the M columns.
pub fn read_npy(
    samples: &Path,
    commands: &Path,
    loads: Option<&Path>,
    sensors: &[String],
    subsamples: Option<usize>,
    hints: &Hints,
) -> anyhow::Result<Recording> {
    let s = super::ipc::read_npy(samples, "--samples")?;
    let u = super::ipc::read_npy(commands, "--commands")?;
    if u.shape.len() != 1 {
        bail!("--commands must be a 1-D array of T commands, got shape {:?}", u.shape);
    }
    let t = u.shape[0];
    let m = sensors.len();
    let (l, data) = match (&s.shape[..], s.fortran) {
        (&[tt, l, mm], fortran) if tt == t && mm == m => {
            let data = if fortran {
                let mut v = vec![0.0; t * l * m];
                for n in 0..t {
                    for k in 0..l {
                        for j in 0..m {
                            v[(n * l + k) * m + j] = s.data[n + t * (k + l * j)];
                        }
                    }
                }
                v
            } else {
                s.data.clone()
            };
            (l, data)
        }
        (&[tt, w], fortran) if tt == t && m > 0 && w % m == 0 => {
            let l = subsamples.unwrap_or(w / m);
            if l * m != w {
                bail!("--samples has {w} columns, not --subsamples {l} × {m} sensors");
            }
            let data = if fortran {
                (0..t * w).map(|i| s.data[(i / w) + t * (i % w)]).collect()
            } else {
                s.data.clone()
            };
            (l, data)
        }
        (shape, _) => bail!(
            "--samples must be T × L × M ({t} × L × {m}) or T × (L·M), got shape {shape:?} (T from --commands, M from --sensors)"
        ),
    };
    let loads = match (loads, hints.load_n) {
        (Some(p), _) => {
            let f = super::ipc::read_npy(p, "--loads")?;
            if f.shape != [t] {
                bail!("--loads must be a 1-D array of {t} loads, got shape {:?}", f.shape);
            }
            f.data
        }
        (None, Some(f)) => vec![f; t],
        (None, None) => bail!("give the loads with --loads F.npy or a constant --load-n"),
    };
    let tau_s = hints.tau_s.context("give τ of the .npy recording with --tau-s")?;
    Ok(Recording::new(
        tau_s,
        l,
        sensors.to_vec(),
        u.data,
        loads,
        data,
        &samples.display().to_string(),
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sensor_column_names() {
        assert_eq!(sensor_column("sim-0.pressure[3]"), Some((Some("sim-0"), "pressure", 3)));
        assert_eq!(sensor_column("rig.a.b.length[0]"), Some((Some("rig.a.b"), "length", 0)));
        assert_eq!(sensor_column("pressure[1]"), Some((None, "pressure", 1)));
        assert_eq!(sensor_column("u_mpa[0]"), None);
        assert_eq!(sensor_column("t_s"), None);
    }
}
