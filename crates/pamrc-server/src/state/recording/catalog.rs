//! The recordings of a data directory: open (marking unfinished ones interrupted), list,
//! describe, read and scan in batches of the needed columns, export (merged into one
//! Parquet file), delete, retention.

use std::fs;
use std::path::{Path, PathBuf};
use std::time::Duration;

use arrow_array::RecordBatch;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::{ArrowWriter, ProjectionMask};

use super::format::{Manifest, Status};
use super::{dir_bytes, io, owner_of, READ_BATCH_ROWS};
use crate::base::clock::unix_now_secs_f64;
use crate::base::error::{ApiError, ApiResult};
use crate::base::files;
use pamrc_core::cancel::Cancel;
use pamrc_proto::v1;

/// Sends `file` in chunks of `chunk` bytes to `send` (false: the receiver left), from the
/// start; a read error is sent as the last item.
pub fn stream_file(
    file: tempfile::NamedTempFile,
    chunk: usize,
    mut send: impl FnMut(ApiResult<v1::RecordingChunk>) -> bool,
) {
    use std::io::Read;
    let total = file.as_file().metadata().map_or(0, |m| m.len());
    let mut f = match file.reopen() {
        Ok(f) => f,
        Err(e) => {
            send(Err(io(file.path(), e)));
            return;
        }
    };
    let mut offset = 0u64;
    let mut buf = vec![0u8; chunk];
    loop {
        let n = match f.read(&mut buf) {
            Ok(0) => return,
            Ok(n) => n,
            Err(e) => {
                send(Err(io(file.path(), e)));
                return;
            }
        };
        let msg = v1::RecordingChunk {
            data: buf[..n].to_vec(),
            offset,
            total,
        };
        offset += n as u64;
        if !send(Ok(msg)) {
            return;
        }
    }
}

/// The recordings of a data directory.
#[derive(Debug, Clone)]
pub struct RecordingStore {
    pub(super) dir: PathBuf,
}

impl RecordingStore {
    /// Opens `data_dir/recordings`, marking recordings a previous run left unfinished as
    /// interrupted.
    pub fn open(data_dir: &Path) -> ApiResult<Self> {
        let dir = data_dir.join("recordings");
        fs::create_dir_all(&dir).map_err(|e| io(&dir, e))?;
        let store = Self { dir };
        for id in store.ids()? {
            if let Ok(mut m) = store.manifest(&id) {
                if m.status == Status::Recording {
                    // Count the rows actually on disk: the manifest may lag the last part.
                    m.parts = store.parts_on_disk(&id)?;
                    m.rows = store.count_rows(&id, &m.parts).unwrap_or(m.rows);
                    m.status = Status::Interrupted;
                    m.reason =
                        "the server stopped without finishing it (killed or crashed); its flushed rows are kept".into();
                    m.updated_unix_s = unix_now_secs_f64();
                    store.write_manifest(&m)?;
                    tracing::warn!(recording = %id, rows = m.rows, "recording was interrupted; its flushed rows are kept");
                }
            }
        }
        Ok(store)
    }

    pub(super) fn ids(&self) -> ApiResult<Vec<String>> {
        let mut ids: Vec<String> = fs::read_dir(&self.dir)
            .map_err(|e| io(&self.dir, e))?
            .filter_map(|e| e.ok())
            .filter(|e| e.path().join("manifest.json").exists())
            .filter_map(|e| e.file_name().into_string().ok())
            .collect();
        ids.sort();
        Ok(ids)
    }

    pub(super) fn path(&self, id: &str) -> ApiResult<PathBuf> {
        if id.is_empty() || !id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_') {
            return Err(ApiError::InvalidArgument(format!("`{id}` is not a recording id")));
        }
        Ok(self.dir.join(id))
    }

    pub(super) fn manifest(&self, id: &str) -> ApiResult<Manifest> {
        let p = self.path(id)?.join("manifest.json");
        let text = fs::read_to_string(&p).map_err(|_| not_found(id))?;
        serde_json::from_str(&text).map_err(|e| io(&p, e))
    }

    pub(super) fn write_manifest(&self, m: &Manifest) -> ApiResult<()> {
        let p = self.path(&m.recording_id)?.join("manifest.json");
        let text = serde_json::to_vec_pretty(m).map_err(|e| io(&p, e))?;
        files::write_atomic(&p, &text)
    }

    pub(super) fn parts_dir(&self, id: &str) -> ApiResult<PathBuf> {
        Ok(self.path(id)?.join("parts"))
    }

    pub(super) fn parts_on_disk(&self, id: &str) -> ApiResult<Vec<String>> {
        let dir = self.parts_dir(id)?;
        let mut parts: Vec<String> = fs::read_dir(&dir)
            .map_err(|e| io(&dir, e))?
            .filter_map(|e| e.ok().and_then(|e| e.file_name().into_string().ok()))
            .filter(|n| n.starts_with("part-") && n.ends_with(".parquet"))
            .collect();
        parts.sort();
        Ok(parts)
    }

    pub(super) fn count_rows(&self, id: &str, parts: &[String]) -> ApiResult<u64> {
        let dir = self.parts_dir(id)?;
        let mut n = 0;
        for p in parts {
            let f = fs::File::open(dir.join(p)).map_err(|e| io(&dir.join(p), e))?;
            let b = ParquetRecordBatchReaderBuilder::try_new(f).map_err(|e| io(&dir.join(p), e))?;
            n += b.metadata().file_metadata().num_rows() as u64;
        }
        Ok(n)
    }

    pub(super) fn info(&self, m: &Manifest) -> ApiResult<v1::RecordingInfo> {
        let status = match m.status {
            Status::Recording => v1::RecordingStatus::Recording,
            Status::Complete => v1::RecordingStatus::Complete,
            Status::Interrupted => v1::RecordingStatus::Interrupted,
        };
        Ok(v1::RecordingInfo {
            recording_id: m.recording_id.clone(),
            session_id: m.session_id.clone(),
            status: status as i32,
            rows: m.rows,
            columns: m.columns.clone(),
            manifest_json: serde_json::to_string(m).map_err(|e| ApiError::Internal(e.to_string()))?,
            // Responses never show server paths.
            path: String::new(),
            owner: owner_of(m),
            visibility: v1::Visibility::Private as i32,
            reason: m.reason.clone(),
            bytes: dir_bytes(&self.path(&m.recording_id)?),
        })
    }

    /// Every recording.
    pub fn list(&self) -> ApiResult<Vec<v1::RecordingInfo>> {
        self.ids()?
            .iter()
            .filter_map(|id| self.manifest(id).ok())
            .map(|m| self.info(&m))
            .collect()
    }

    /// One recording.
    pub fn describe(&self, id: &str) -> ApiResult<v1::RecordingInfo> {
        let m = self.manifest(id)?;
        self.info(&m)
    }

    /// The manifest and every flushed row of recording `id`.
    pub fn read(&self, id: &str) -> ApiResult<(Manifest, Vec<RecordBatch>)> {
        let m = self.manifest(id)?;
        let dir = self.parts_dir(id)?;
        let mut batches = Vec::new();
        for p in self.parts_on_disk(id)? {
            let path = dir.join(&p);
            let f = fs::File::open(&path).map_err(|e| io(&path, e))?;
            let reader = ParquetRecordBatchReaderBuilder::try_new(f)
                .and_then(|b| b.build())
                .map_err(|e| io(&path, e))?;
            for b in reader {
                batches.push(b.map_err(|e| io(&path, e))?);
            }
        }
        Ok((m, batches))
    }

    /// Recording `id` as one Parquet file.
    pub fn export(&self, id: &str) -> ApiResult<Vec<u8>> {
        let (m, batches) = self.read(id)?;
        let schema = m.layout.schema();
        let mut out = Vec::new();
        let mut w = ArrowWriter::try_new(&mut out, schema, None).map_err(|e| ApiError::Internal(e.to_string()))?;
        for b in &batches {
            w.write(b).map_err(|e| ApiError::Internal(e.to_string()))?;
        }
        w.close().map_err(|e| ApiError::Internal(e.to_string()))?;
        Ok(out)
    }

    /// Reads the flushed rows of recording `id` in order, `READ_BATCH_ROWS` at a time and
    /// only the `columns` named (all if empty), calling `f` with each batch (its columns in
    /// the order of `columns`, or of the schema when all); stops early when `cancel` is set.
    /// Memory: one batch.
    pub fn scan(
        &self,
        id: &str,
        columns: &[String],
        cancel: &Cancel,
        mut f: impl FnMut(&RecordBatch) -> ApiResult<()>,
    ) -> ApiResult<Manifest> {
        let m = self.manifest(id)?;
        let dir = self.parts_dir(id)?;
        for p in self.parts_on_disk(id)? {
            let path = dir.join(&p);
            let file = fs::File::open(&path).map_err(|e| io(&path, e))?;
            let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| io(&path, e))?;
            // Parquet projects in file order; `order` puts the batches' columns back in the
            // order asked for (`closed, load_n[0], u_mpa[0]` is not the file's order).
            let mut order: Option<Vec<usize>> = None;
            let builder = if columns.is_empty() {
                builder
            } else {
                let indices: Vec<usize> = columns
                    .iter()
                    .map(|c| {
                        m.columns.iter().position(|x| x == c).ok_or_else(|| {
                            ApiError::InvalidArgument(format!(
                                "recording {id} has no column `{}`",
                                crate::base::limits::clip(c)
                            ))
                        })
                    })
                    .collect::<ApiResult<_>>()?;
                let mut sorted = indices.clone();
                sorted.sort_unstable();
                sorted.dedup();
                let asked: Vec<usize> = indices.iter().map(|i| sorted.partition_point(|x| x < i)).collect();
                if asked.iter().enumerate().any(|(k, &j)| k != j) || asked.len() != sorted.len() {
                    order = Some(asked);
                }
                let mask = ProjectionMask::roots(builder.parquet_schema(), sorted);
                builder.with_projection(mask)
            };
            let reader = builder
                .with_batch_size(READ_BATCH_ROWS)
                .build()
                .map_err(|e| io(&path, e))?;
            for b in reader {
                if cancel.is_cancelled() {
                    return Err(ApiError::Cancelled(format!("reading recording {id} was cancelled")));
                }
                let b = b.map_err(|e| io(&path, e))?;
                match &order {
                    Some(o) => f(&b.project(o).map_err(|e| io(&path, e))?)?,
                    None => f(&b)?,
                }
            }
        }
        Ok(m)
    }

    /// The manifest of recording `id`.
    pub fn manifest_of(&self, id: &str) -> ApiResult<Manifest> {
        self.manifest(id)
    }

    /// Recording `id` as one Parquet file in a temporary file of the data directory,
    /// written batch by batch (memory independent of the recording's length); deleted when
    /// the returned file is dropped.
    pub fn export_to_file(&self, id: &str, cancel: &Cancel) -> ApiResult<tempfile::NamedTempFile> {
        let m = self.manifest(id)?;
        let mut tmp = tempfile::NamedTempFile::new_in(&self.dir).map_err(|e| io(&self.dir, e))?;
        {
            let mut w =
                ArrowWriter::try_new(tmp.as_file_mut(), m.layout.schema(), None).map_err(|e| io(Path::new(id), e))?;
            self.scan(id, &[], cancel, |b| w.write(b).map_err(|e| io(Path::new(id), e)))?;
            w.close().map_err(|e| io(Path::new(id), e))?;
        }
        Ok(tmp)
    }

    /// Deletes recording `id` for `client` (its owner, or anyone if `admin`); the caller
    /// checks that no session still writes it.
    pub fn delete(&self, id: &str, client: &str, admin: bool) -> ApiResult<()> {
        let m = self.manifest(id)?;
        let owner = owner_of(&m);
        if !admin && owner != client {
            return Err(ApiError::PermissionDenied(format!(
                "recording {id} belongs to `{owner}`, not `{}`; only its owner or an admin may delete it",
                crate::base::limits::clip(client)
            )));
        }
        self.remove(id)
    }

    pub(super) fn remove(&self, id: &str) -> ApiResult<()> {
        let dir = self.path(id)?;
        // The manifest goes first: a half-removed recording is no longer listed.
        let manifest = dir.join("manifest.json");
        fs::remove_file(&manifest).map_err(|e| io(&manifest, e))?;
        fs::remove_dir_all(&dir).map_err(|e| io(&dir, e))?;
        tracing::info!(recording = id, "recording deleted");
        Ok(())
    }

    /// Retention: deletes the oldest finished recordings (complete or interrupted, not
    /// `live`) older than `max_age`, then until the recordings take at most `max_bytes`.
    /// Returns the ids deleted.
    pub fn enforce_retention(
        &self,
        max_age: Option<Duration>,
        max_bytes: Option<u64>,
        live: &dyn Fn(&str) -> bool,
    ) -> ApiResult<Vec<String>> {
        let now = unix_now_secs_f64();
        let mut all: Vec<(f64, String, u64, bool)> = Vec::new();
        for id in self.ids()? {
            let Ok(m) = self.manifest(&id) else { continue };
            let deletable = m.status != Status::Recording && !live(&id);
            all.push((m.updated_unix_s, id.clone(), dir_bytes(&self.path(&id)?), deletable));
        }
        all.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut total: u64 = all.iter().map(|r| r.2).sum();
        let mut deleted = Vec::new();
        for (updated, id, bytes, deletable) in &all {
            if !deletable {
                continue;
            }
            let too_old = max_age.is_some_and(|a| now - updated > a.as_secs_f64());
            let too_big = max_bytes.is_some_and(|b| total > b);
            if too_old || too_big {
                match self.remove(id) {
                    Ok(()) => {
                        total = total.saturating_sub(*bytes);
                        deleted.push(id.clone());
                    }
                    Err(e) => tracing::warn!(recording = %id, "retention could not delete it: {e}"),
                }
            }
        }
        Ok(deleted)
    }
}

/// The answer for a recording that does not exist, and the same for one the caller may not
/// see (`domain::access`): the two cannot be told apart.
pub fn not_found(id: &str) -> ApiError {
    ApiError::NotFound(format!("no recording `{id}`; Recordings.ListRecordings lists them"))
}
