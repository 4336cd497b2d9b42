//! Recordings: every step of a session as a row of Apache Parquet, plus a JSON manifest, in
//! the data directory (`DATA/recordings/{id}/`).
//!
//! Crash safety: rows are written as part files `parts/part-NNNNN.parquet`, each a complete
//! Parquet file (written to a temporary name, fsynced, renamed, directory fsynced) at least
//! every [`FLUSH_INTERVAL`]; a crash loses at most the rows of the unflushed interval, never
//! a finished part. The manifest says `recording`, `complete` or `interrupted` with the
//! reason (the data directory filled up: the writer keeps [`RESERVE_BYTES`] free for that
//! manifest; or a server found a `recording` manifest at start). Readers take the `parts/` directory
//! (`pandas.read_parquet(".../parts")`, pyarrow and polars read it as one dataset);
//! [`RecordingStore::export`] merges the parts into one file.
//!
//! One row per step: `n`, `t_s`, `phase`, `phase_kind`, `closed`, then per rig
//! `u_mpa[r]`, `load_n[r]`, per output `y_hat[k]`, `target[k]` (null when absent), then
//! every sensor sub-sample of every rig, `{rig}.{sensor}[k]`.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use arrow_array::{ArrayRef, BooleanArray, Float64Array, RecordBatch, StringArray, UInt64Array};
use arrow_schema::{DataType, Field, Schema, SchemaRef};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::{ArrowWriter, ProjectionMask};
use serde::{Deserialize, Serialize};

use super::error::{ApiError, ApiResult};
use pamrc_core::cancel::Cancel;
use pamrc_proto::v1;

mod replay;
pub use replay::{ReplayCursor, Replayed};

/// Rows are flushed to a new part at least this often.
pub const FLUSH_INTERVAL: Duration = Duration::from_secs(1);
/// A part is also flushed when it holds this many rows.
pub const MAX_ROWS_PER_PART: usize = 100_000;
/// Rows in flight between a session and its recorder; a full queue blocks the session (rows
/// are never dropped).
pub const QUEUE_ROWS: usize = 8192;
/// Bytes kept free for the manifest of each live recording (a file `reserve` beside it,
/// removed before the manifest is rewritten after a write failed): when the disk fills,
/// the manifest can still say `interrupted` and why.
pub const RESERVE_BYTES: usize = 64 << 10;
/// Rows per batch when a recording is read for analysis or export (memory per batch, not
/// per recording).
pub const READ_BATCH_ROWS: usize = 8192;
/// The reserve file of a recording.
const RESERVE_FILE: &str = "reserve";

/// Layout of a recording's rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Layout {
    /// Rig ids, in session order.
    pub rigs: Vec<String>,
    /// Sensor names of each rig's samples (all channels, in column order).
    pub sensors: Vec<Vec<String>>,
    /// L of each rig.
    pub subsamples: Vec<usize>,
    /// Readout outputs K.
    pub outputs: usize,
}

impl Layout {
    /// Column names of the Parquet schema.
    pub fn columns(&self) -> Vec<String> {
        let mut c: Vec<String> = ["n", "t_s", "phase", "phase_kind", "closed"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        for r in 0..self.rigs.len() {
            c.push(format!("u_mpa[{r}]"));
            c.push(format!("load_n[{r}]"));
        }
        for k in 0..self.outputs {
            c.push(format!("y_hat[{k}]"));
            c.push(format!("target[{k}]"));
        }
        for (r, rig) in self.rigs.iter().enumerate() {
            for k in 0..self.subsamples[r] {
                for s in &self.sensors[r] {
                    c.push(format!("{rig}.{s}[{k}]"));
                }
            }
        }
        c
    }

    fn schema(&self) -> SchemaRef {
        let fields: Vec<Field> = self
            .columns()
            .into_iter()
            .enumerate()
            .map(|(i, name)| match i {
                0 => Field::new(name, DataType::UInt64, false),
                2 | 3 => Field::new(name, DataType::Utf8, false),
                4 => Field::new(name, DataType::Boolean, false),
                _ => Field::new(name, DataType::Float64, true),
            })
            .collect();
        Arc::new(Schema::new(fields))
    }
}

/// One recorded step.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// Session step n.
    pub n: u64,
    /// Time of the step start, s (n·τ of rig 0).
    pub t_s: f64,
    /// Phase label.
    pub phase: Arc<str>,
    /// Phase kind (snake case).
    pub phase_kind: &'static str,
    /// Closed loop.
    pub closed: bool,
    /// Command per rig, MPa.
    pub u_mpa: Vec<f64>,
    /// Load per rig, N.
    pub load_n: Vec<f64>,
    /// Outputs (None without a readout).
    pub y_hat: Vec<Option<f64>>,
    /// Targets (None when the phase has none).
    pub target: Vec<Option<f64>>,
    /// Samples per rig, L x M sub-sample major.
    pub samples: Vec<Vec<f64>>,
}

/// Status of a recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// Being written.
    Recording,
    /// Finished cleanly.
    Complete,
    /// The server stopped without finishing it.
    Interrupted,
}

/// The manifest next to the parts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Recording id.
    pub recording_id: String,
    /// Session id.
    pub session_id: String,
    /// Status.
    pub status: Status,
    /// Rows flushed.
    pub rows: u64,
    /// Part files, in order.
    pub parts: Vec<String>,
    /// Unix time of creation, s.
    pub created_unix_s: f64,
    /// Unix time of the last update, s.
    pub updated_unix_s: f64,
    /// Row layout.
    pub layout: Layout,
    /// Parquet columns.
    pub columns: Vec<String>,
    /// The session's settings (sensors, clamp, ridge, τ, ...).
    pub session: serde_json::Value,
    /// The principal that recorded it (empty in recordings made before keys existed).
    #[serde(default)]
    pub owner: String,
    /// Why the recording is `interrupted` (empty otherwise, and for manifests written
    /// before this field existed).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub reason: String,
}

impl Manifest {
    /// The sensors of each rig's part of the state x_n, in rig order, as the session used
    /// them: the session's `sensors`, or a rig's own from `rig_settings` (sessions with
    /// per-rig settings; older recordings have none).
    pub fn state_sensors(&self) -> Vec<Vec<String>> {
        let strings = |v: Option<&serde_json::Value>| -> Option<Vec<String>> {
            v.and_then(|v| serde_json::from_value(v.clone()).ok())
        };
        let session = strings(self.session.get("sensors")).unwrap_or_default();
        let per_rig: Vec<Option<Vec<String>>> = self
            .session
            .get("rig_settings")
            .and_then(|v| v.as_array())
            .map(|a| a.iter().map(|r| strings(r.get("sensors"))).collect())
            .unwrap_or_default();
        (0..self.layout.rigs.len())
            .map(|r| per_rig.get(r).cloned().flatten().unwrap_or_else(|| session.clone()))
            .collect()
    }

    /// The columns of x_n, in the engine's order: per rig, per sub-sample, its sensors.
    pub fn state_columns(&self) -> Vec<String> {
        let mut cols = Vec::new();
        for (r, (rig, sensors)) in self.layout.rigs.iter().zip(self.state_sensors()).enumerate() {
            for k in 0..self.layout.subsamples.get(r).copied().unwrap_or(0) {
                for s in &sensors {
                    cols.push(format!("{rig}.{s}[{k}]"));
                }
            }
        }
        cols
    }
}

/// Whether an error is the disk being full (ENOSPC, or a quota).
fn is_disk_full(message: &str) -> bool {
    message.contains("No space left on device")
        || message.contains("os error 28")
        || message.contains("Disk quota exceeded")
}

/// Bytes of the files under `dir` (not following links).
fn dir_bytes(dir: &Path) -> u64 {
    let Ok(entries) = fs::read_dir(dir) else { return 0 };
    entries
        .filter_map(|e| e.ok())
        .map(|e| match e.metadata() {
            Ok(m) if m.is_dir() => dir_bytes(&e.path()),
            Ok(m) => m.len(),
            Err(_) => 0,
        })
        .sum()
}

fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

fn io(path: &Path, e: impl std::fmt::Display) -> ApiError {
    ApiError::Internal(format!("recording file {}: {e}", shown(path)))
}

/// `path` as a client may see it: from the `recordings` directory on, never the server's
/// absolute path.
fn shown(path: &Path) -> String {
    let parts: Vec<_> = path.components().collect();
    let from = parts
        .iter()
        .rposition(|c| c.as_os_str() == "recordings")
        .unwrap_or(parts.len().saturating_sub(1));
    parts[from..]
        .iter()
        .map(|c| c.as_os_str().to_string_lossy())
        .collect::<Vec<_>>()
        .join("/")
}

fn fsync_dir(dir: &Path) -> ApiResult<()> {
    fs::File::open(dir).and_then(|f| f.sync_all()).map_err(|e| io(dir, e))
}

/// The client that recorded `m` (its session's owner).
fn owner_of(m: &Manifest) -> String {
    if !m.owner.is_empty() {
        return m.owner.clone();
    }
    m.session
        .get("owner")
        .and_then(serde_json::Value::as_str)
        .unwrap_or_default()
        .to_string()
}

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

/// Writes `bytes` to `path` atomically and durably.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> ApiResult<()> {
    let dir = path.parent().ok_or_else(|| io(path, "no parent directory"))?;
    let mut tmp = tempfile::NamedTempFile::new_in(dir).map_err(|e| io(path, e))?;
    tmp.write_all(bytes)
        .and_then(|()| tmp.as_file().sync_all())
        .map_err(|e| io(path, e))?;
    tmp.persist(path).map_err(|e| io(path, e))?;
    fsync_dir(dir)
}

/// The recordings of a data directory.
#[derive(Debug, Clone)]
pub struct RecordingStore {
    dir: PathBuf,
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
                    m.updated_unix_s = unix_now();
                    store.write_manifest(&m)?;
                    tracing::warn!(recording = %id, rows = m.rows, "recording was interrupted; its flushed rows are kept");
                }
            }
        }
        Ok(store)
    }

    fn ids(&self) -> ApiResult<Vec<String>> {
        let mut ids: Vec<String> = fs::read_dir(&self.dir)
            .map_err(|e| io(&self.dir, e))?
            .filter_map(|e| e.ok())
            .filter(|e| e.path().join("manifest.json").exists())
            .filter_map(|e| e.file_name().into_string().ok())
            .collect();
        ids.sort();
        Ok(ids)
    }

    fn path(&self, id: &str) -> ApiResult<PathBuf> {
        if id.is_empty() || !id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_') {
            return Err(ApiError::InvalidArgument(format!("`{id}` is not a recording id")));
        }
        Ok(self.dir.join(id))
    }

    fn manifest(&self, id: &str) -> ApiResult<Manifest> {
        let p = self.path(id)?.join("manifest.json");
        let text = fs::read_to_string(&p)
            .map_err(|_| ApiError::NotFound(format!("no recording `{id}`; Recordings.ListRecordings lists them")))?;
        serde_json::from_str(&text).map_err(|e| io(&p, e))
    }

    fn write_manifest(&self, m: &Manifest) -> ApiResult<()> {
        let p = self.path(&m.recording_id)?.join("manifest.json");
        let text = serde_json::to_vec_pretty(m).map_err(|e| io(&p, e))?;
        write_atomic(&p, &text)
    }

    fn parts_dir(&self, id: &str) -> ApiResult<PathBuf> {
        Ok(self.path(id)?.join("parts"))
    }

    fn parts_on_disk(&self, id: &str) -> ApiResult<Vec<String>> {
        let dir = self.parts_dir(id)?;
        let mut parts: Vec<String> = fs::read_dir(&dir)
            .map_err(|e| io(&dir, e))?
            .filter_map(|e| e.ok().and_then(|e| e.file_name().into_string().ok()))
            .filter(|n| n.starts_with("part-") && n.ends_with(".parquet"))
            .collect();
        parts.sort();
        Ok(parts)
    }

    fn count_rows(&self, id: &str, parts: &[String]) -> ApiResult<u64> {
        let dir = self.parts_dir(id)?;
        let mut n = 0;
        for p in parts {
            let f = fs::File::open(dir.join(p)).map_err(|e| io(&dir.join(p), e))?;
            let b = ParquetRecordBatchReaderBuilder::try_new(f).map_err(|e| io(&dir.join(p), e))?;
            n += b.metadata().file_metadata().num_rows() as u64;
        }
        Ok(n)
    }

    fn info(&self, m: &Manifest) -> ApiResult<v1::RecordingInfo> {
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
                                super::limits::clip(c)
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
                super::limits::clip(client)
            )));
        }
        self.remove(id)
    }

    fn remove(&self, id: &str) -> ApiResult<()> {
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
        let now = unix_now();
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

    /// Starts recording `session_id` with `layout`; `settings` go into the manifest.
    pub fn start(&self, session_id: &str, layout: Layout, settings: serde_json::Value) -> ApiResult<Recorder> {
        let id = format!("{session_id}-{}", (unix_now() * 1e3) as u64);
        let dir = self.parts_dir(&id)?;
        fs::create_dir_all(&dir).map_err(|e| io(&dir, e))?;
        let reserve = self.path(&id)?.join(RESERVE_FILE);
        if let Err(e) = fs::write(&reserve, vec![0u8; RESERVE_BYTES]) {
            let _ = fs::remove_dir_all(self.path(&id)?);
            let m = format!("cannot start recording {id}: {e}");
            return Err(if is_disk_full(&m) {
                ApiError::ResourceExhausted(format!(
                    "{m}: the data directory is full; free space or lower the retention limits"
                ))
            } else {
                ApiError::Internal(m)
            });
        }
        let now = unix_now();
        let manifest = Manifest {
            recording_id: id.clone(),
            session_id: session_id.to_string(),
            status: Status::Recording,
            rows: 0,
            parts: Vec::new(),
            created_unix_s: now,
            updated_unix_s: now,
            columns: layout.columns(),
            layout,
            owner: settings
                .get("owner")
                .and_then(|o| o.as_str())
                .unwrap_or_default()
                .to_string(),
            session: settings,
            reason: String::new(),
        };
        self.write_manifest(&manifest)?;
        let (tx, rx) = mpsc::sync_channel(QUEUE_ROWS);
        let failure = Arc::new(std::sync::Mutex::new(None));
        let store = self.clone();
        let f = failure.clone();
        let thread = std::thread::Builder::new()
            .name(format!("pamrc-rec-{session_id}"))
            .spawn(move || {
                Writer {
                    store,
                    dir,
                    manifest,
                    rows: Vec::new(),
                    last_flush: Instant::now(),
                    reserve,
                    failure: f,
                }
                .run(rx)
            })
            .map_err(|e| ApiError::Internal(format!("cannot start the recorder: {e}")))?;
        Ok(Recorder {
            id,
            tx: Some(tx),
            thread: Some(thread),
            failure,
        })
    }
}

enum Msg {
    Row(Box<Row>),
    Finish,
}

/// A running recording; rows go to its writer thread.
#[derive(Debug)]
pub struct Recorder {
    id: String,
    tx: Option<SyncSender<Msg>>,
    thread: Option<JoinHandle<ApiResult<()>>>,
    /// Why the writer stopped, once it has.
    failure: Arc<std::sync::Mutex<Option<ApiError>>>,
}

impl Recorder {
    /// The recording id.
    pub fn id(&self) -> &str {
        &self.id
    }

    /// Queues a row (blocks while the writer is [`QUEUE_ROWS`] behind; never drops).
    pub fn record(&self, row: Row) -> ApiResult<()> {
        let tx = self
            .tx
            .as_ref()
            .ok_or_else(|| ApiError::Internal("the recording is finished".into()))?;
        tx.send(Msg::Row(Box::new(row))).map_err(|_| {
            self.failure
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .clone()
                .unwrap_or_else(|| ApiError::Internal(format!("the recorder of {} stopped", self.id)))
        })
    }

    /// Flushes everything and marks the recording complete.
    pub fn finish(mut self) -> ApiResult<()> {
        self.stop()
    }

    fn stop(&mut self) -> ApiResult<()> {
        if let Some(tx) = self.tx.take() {
            let _ = tx.send(Msg::Finish);
        }
        let outcome = match self.thread.take() {
            Some(t) => t
                .join()
                .map_err(|_| ApiError::Internal("the recorder thread panicked".into()))?,
            None => Ok(()),
        };
        // A write failure was reported when it happened (the session failed with it, the
        // manifest says why): finishing afterwards is not a second error.
        let reported = self
            .failure
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .is_some();
        if reported {
            Ok(())
        } else {
            outcome
        }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if let Err(e) = self.stop() {
            tracing::error!(recording = %self.id, "finishing the recording failed: {e}");
        }
    }
}

struct Writer {
    store: RecordingStore,
    dir: PathBuf,
    manifest: Manifest,
    rows: Vec<Row>,
    last_flush: Instant,
    reserve: PathBuf,
    failure: Arc<std::sync::Mutex<Option<ApiError>>>,
}

impl Writer {
    /// Writes until finished; a write that fails (the disk is full) ends the recording
    /// `interrupted` with the reason, every part flushed before it intact.
    fn run(mut self, rx: Receiver<Msg>) -> ApiResult<()> {
        match self.write(&rx) {
            Ok(()) => {
                let _ = fs::remove_file(&self.reserve);
                Ok(())
            }
            Err(e) => {
                let reason = e.to_string();
                let full = is_disk_full(&reason);
                let why = if full {
                    format!(
                        "the data directory is full ({reason}); the recording stopped after {} rows in {} parts, which stay readable",
                        self.manifest.rows,
                        self.manifest.parts.len()
                    )
                } else {
                    format!(
                        "writing the recording failed ({reason}); it stopped after {} rows in {} parts, which stay readable",
                        self.manifest.rows,
                        self.manifest.parts.len()
                    )
                };
                tracing::error!(recording = %self.manifest.recording_id, "{why}");
                // The reserve makes room for the manifest that says so.
                let _ = fs::remove_file(&self.reserve);
                self.manifest.status = Status::Interrupted;
                self.manifest.reason = why.clone();
                self.manifest.updated_unix_s = unix_now();
                if let Err(m) = self.store.write_manifest(&self.manifest) {
                    tracing::error!(recording = %self.manifest.recording_id, "the manifest could not say so either: {m}");
                }
                let err = if full {
                    ApiError::ResourceExhausted(format!("recording {}: {why}", self.manifest.recording_id))
                } else {
                    ApiError::Internal(format!("recording {}: {why}", self.manifest.recording_id))
                };
                *self.failure.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = Some(err.clone());
                // Only now: a session blocked on a full queue then hears why.
                drop(rx);
                Err(err)
            }
        }
    }

    fn write(&mut self, rx: &Receiver<Msg>) -> ApiResult<()> {
        loop {
            let wait = FLUSH_INTERVAL.saturating_sub(self.last_flush.elapsed());
            match rx.recv_timeout(wait) {
                Ok(Msg::Row(r)) => {
                    self.rows.push(*r);
                    if self.rows.len() >= MAX_ROWS_PER_PART || self.last_flush.elapsed() >= FLUSH_INTERVAL {
                        self.flush()?;
                    }
                }
                Err(RecvTimeoutError::Timeout) => self.flush()?,
                Ok(Msg::Finish) | Err(RecvTimeoutError::Disconnected) => {
                    self.flush()?;
                    self.manifest.status = Status::Complete;
                    self.manifest.updated_unix_s = unix_now();
                    return self.store.write_manifest(&self.manifest);
                }
            }
        }
    }

    fn batch(&self) -> ApiResult<RecordBatch> {
        let l = &self.manifest.layout;
        let rows = &self.rows;
        let mut cols: Vec<ArrayRef> = vec![
            Arc::new(UInt64Array::from_iter_values(rows.iter().map(|r| r.n))),
            Arc::new(Float64Array::from_iter_values(rows.iter().map(|r| r.t_s))),
            Arc::new(StringArray::from_iter_values(rows.iter().map(|r| r.phase.as_ref()))),
            Arc::new(StringArray::from_iter_values(rows.iter().map(|r| r.phase_kind))),
            Arc::new(BooleanArray::from(rows.iter().map(|r| r.closed).collect::<Vec<_>>())),
        ];
        let f64_col = |f: &dyn Fn(&Row) -> Option<f64>| -> ArrayRef {
            Arc::new(Float64Array::from(rows.iter().map(f).collect::<Vec<_>>()))
        };
        for r in 0..l.rigs.len() {
            cols.push(f64_col(&|row| row.u_mpa.get(r).copied()));
            cols.push(f64_col(&|row| row.load_n.get(r).copied()));
        }
        for k in 0..l.outputs {
            cols.push(f64_col(&|row| row.y_hat.get(k).copied().flatten()));
            cols.push(f64_col(&|row| row.target.get(k).copied().flatten()));
        }
        for r in 0..l.rigs.len() {
            for idx in 0..l.subsamples[r] * l.sensors[r].len() {
                cols.push(f64_col(&|row| row.samples.get(r).and_then(|s| s.get(idx)).copied()));
            }
        }
        RecordBatch::try_new(l.schema(), cols).map_err(|e| ApiError::Internal(format!("recording batch: {e}")))
    }

    fn flush(&mut self) -> ApiResult<()> {
        self.last_flush = Instant::now();
        if self.rows.is_empty() {
            return Ok(());
        }
        let batch = self.batch()?;
        let name = format!("part-{:05}.parquet", self.manifest.parts.len());
        let path = self.dir.join(&name);
        let mut tmp = tempfile::NamedTempFile::new_in(&self.dir).map_err(|e| io(&path, e))?;
        {
            let mut w = ArrowWriter::try_new(tmp.as_file_mut(), batch.schema(), None).map_err(|e| io(&path, e))?;
            w.write(&batch).map_err(|e| io(&path, e))?;
            w.close().map_err(|e| io(&path, e))?;
        }
        tmp.as_file().sync_all().map_err(|e| io(&path, e))?;
        tmp.persist(&path).map_err(|e| io(&path, e))?;
        fsync_dir(&self.dir)?;
        self.manifest.rows += self.rows.len() as u64;
        self.manifest.parts.push(name);
        self.manifest.updated_unix_s = unix_now();
        self.rows.clear();
        self.store.write_manifest(&self.manifest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout() -> Layout {
        Layout {
            rigs: vec!["sim-0".into()],
            sensors: vec![vec!["pressure".into(), "length".into()]],
            subsamples: vec![2],
            outputs: 1,
        }
    }

    fn row(n: u64) -> Row {
        Row {
            n,
            t_s: n as f64 * 0.1,
            phase: Arc::from("collect"),
            phase_kind: "collect",
            closed: false,
            u_mpa: vec![0.3],
            load_n: vec![100.0],
            y_hat: vec![None],
            target: vec![Some(0.31)],
            samples: vec![vec![0.3, 100.0, 0.31, 100.1]],
        }
    }

    #[test]
    fn rows_round_trip_and_unfinished_recordings_are_marked_interrupted() {
        let dir = tempfile::tempdir().unwrap();
        let store = RecordingStore::open(dir.path()).unwrap();
        let rec = store.start("s1", layout(), serde_json::json!({})).unwrap();
        let id = rec.id().to_string();
        for n in 0..10 {
            rec.record(row(n)).unwrap();
        }
        rec.finish().unwrap();
        let info = store.describe(&id).unwrap();
        assert_eq!(info.rows, 10);
        assert_eq!(info.status, v1::RecordingStatus::Complete as i32);
        assert_eq!(info.columns.len(), 5 + 2 + 2 + 4);
        let (_, batches) = store.read(&id).unwrap();
        assert_eq!(batches.iter().map(|b| b.num_rows()).sum::<usize>(), 10);
        let bytes = store.export(&id).unwrap();
        assert_eq!(&bytes[..4], b"PAR1");

        // A manifest left `recording` (a crash) becomes `interrupted` at the next open.
        let mut m = store.manifest(&id).unwrap();
        m.status = Status::Recording;
        store.write_manifest(&m).unwrap();
        let store = RecordingStore::open(dir.path()).unwrap();
        let info = store.describe(&id).unwrap();
        assert_eq!(info.status, v1::RecordingStatus::Interrupted as i32);
        assert_eq!(info.rows, 10);
        assert!(store.describe("nope").is_err());
        assert!(store.describe("../etc").is_err());
        assert!(info.path.is_empty(), "no server path in a response");
        assert_eq!(
            shown(Path::new("/srv/data/recordings/s1-2/parts/p")),
            "recordings/s1-2/parts/p"
        );
    }

    #[test]
    fn a_scan_gives_the_columns_in_the_order_asked() {
        use arrow_array::Array;
        let dir = tempfile::tempdir().unwrap();
        let store = RecordingStore::open(dir.path()).unwrap();
        let rec = store.start("s1", layout(), serde_json::json!({})).unwrap();
        let id = rec.id().to_string();
        for n in 0..3 {
            rec.record(row(n)).unwrap();
        }
        rec.finish().unwrap();
        // Not the file's order (u_mpa[0] comes before load_n[0] there), and one twice.
        let asked: Vec<String> = ["closed", "load_n[0]", "u_mpa[0]", "load_n[0]"]
            .map(String::from)
            .into();
        let mut seen = 0;
        store
            .scan(&id, &asked, &Cancel::default(), |b| {
                assert_eq!(b.num_columns(), 4);
                assert!(b.column(0).as_any().downcast_ref::<BooleanArray>().is_some());
                let f = |k: usize| b.column(k).as_any().downcast_ref::<Float64Array>().unwrap().value(0);
                assert_eq!((f(1), f(2), f(3)), (100.0, 0.3, 100.0));
                seen += b.num_rows();
                Ok(())
            })
            .unwrap();
        assert_eq!(seen, 3);
    }
}
