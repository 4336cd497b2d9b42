//! Atomic experiment outputs: everything an experiment writes goes into a staging directory
//! next to the destination and is moved into place only when the experiment succeeded, so
//! an error never leaves a half-written `results.json` or figure behind.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::ExperimentError;

/// A staging directory for one experiment's files.
#[derive(Debug)]
pub struct Staging {
    dir: tempfile::TempDir,
    dest: PathBuf,
}

fn io_err(path: &Path, e: std::io::Error) -> ExperimentError {
    ExperimentError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

impl Staging {
    /// Stages files for `dest` (created if missing) in a hidden directory beside it.
    pub fn new(dest: &Path) -> Result<Self, ExperimentError> {
        fs::create_dir_all(dest).map_err(|e| io_err(dest, e))?;
        let dir = tempfile::Builder::new()
            .prefix(".staging-")
            .tempdir_in(dest)
            .map_err(|e| io_err(dest, e))?;
        Ok(Self {
            dir,
            dest: dest.to_path_buf(),
        })
    }

    /// Path of `name` inside the staging directory (for renderers that write files).
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// Final destination directory.
    pub fn destination(&self) -> &Path {
        &self.dest
    }

    /// Writes `bytes` as `name`.
    pub fn write(&self, name: &str, bytes: &[u8]) -> Result<(), ExperimentError> {
        let path = self.path(name);
        let mut f = fs::File::create(&path).map_err(|e| io_err(&path, e))?;
        f.write_all(bytes)
            .and_then(|()| f.sync_all())
            .map_err(|e| io_err(&path, e))
    }

    /// Writes `value` as pretty JSON to `name`.
    pub fn write_json<T: Serialize>(&self, name: &str, value: &T) -> Result<(), ExperimentError> {
        let text = serde_json::to_string_pretty(value)
            .map_err(|e| ExperimentError::Invalid(format!("cannot serialise {name}: {e}")))?;
        self.write(name, text.as_bytes())
    }

    /// Moves every staged file into the destination (each by an atomic rename) and removes
    /// the staging directory. `results.json` moves last, so its presence means the rest is there.
    pub fn commit(self) -> Result<Vec<PathBuf>, ExperimentError> {
        let mut names: Vec<PathBuf> = fs::read_dir(self.dir.path())
            .map_err(|e| io_err(self.dir.path(), e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .collect();
        names.sort_by_key(|p| p.file_name().is_some_and(|n| n == "results.json"));
        let mut moved = Vec::with_capacity(names.len());
        for src in names {
            let Some(name) = src.file_name() else { continue };
            let dst = self.dest.join(name);
            if src.is_dir() && dst.exists() {
                fs::remove_dir_all(&dst).map_err(|e| io_err(&dst, e))?;
            }
            fs::rename(&src, &dst).map_err(|e| io_err(&dst, e))?;
            moved.push(dst);
        }
        Ok(moved)
    }
}

/// One measured quantity beside the paper's value, for `summary.md`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    /// What is compared.
    pub quantity: String,
    /// Measured here.
    pub measured: String,
    /// The paper's value (or "—").
    pub paper: String,
    /// Acceptance target or remark.
    pub note: String,
}

impl Comparison {
    /// A row.
    pub fn new(quantity: &str, measured: impl Into<String>, paper: &str, note: &str) -> Self {
        Self {
            quantity: quantity.into(),
            measured: measured.into(),
            paper: paper.into(),
            note: note.into(),
        }
    }
}

/// Renders comparison rows as a markdown table under `title`.
pub fn summary_markdown(title: &str, rows: &[Comparison]) -> String {
    let mut s = format!("## {title}\n\n| quantity | measured | paper | note |\n|---|---|---|---|\n");
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} |\n",
            r.quantity, r.measured, r.paper, r.note
        ));
    }
    s.push('\n');
    s
}

/// Formats a float with `digits` decimals, or "n/a" for non-finite / missing.
pub fn fmt(value: Option<f64>, digits: usize) -> String {
    match value {
        Some(v) if v.is_finite() => format!("{v:.digits$}"),
        _ => "n/a".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_lands_until_commit_and_results_last() {
        let root = tempfile::tempdir().unwrap();
        let dest = root.path().join("exp");
        let st = Staging::new(&dest).unwrap();
        st.write("a.png", b"png").unwrap();
        st.write_json("results.json", &serde_json::json!({"x": 1})).unwrap();
        assert!(!dest.join("results.json").exists());
        let moved = st.commit().unwrap();
        assert_eq!(moved.last().unwrap().file_name().unwrap(), "results.json");
        assert!(dest.join("a.png").exists());
        // No staging directory is left.
        assert_eq!(fs::read_dir(&dest).unwrap().count(), 2);
    }

    #[test]
    fn dropped_staging_leaves_nothing() {
        let root = tempfile::tempdir().unwrap();
        let dest = root.path().join("exp");
        {
            let st = Staging::new(&dest).unwrap();
            st.write("results.json", b"{}").unwrap();
        }
        assert_eq!(fs::read_dir(&dest).unwrap().count(), 0);
    }
}
