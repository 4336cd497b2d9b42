//! A live recording: [`Recorder`] hands rows to a writer thread, which writes them as part
//! files (each a complete Parquet file, written under a temporary name, fsynced, renamed)
//! at least every [`super::FLUSH_INTERVAL`], and keeps [`super::RESERVE_BYTES`] free so the
//! manifest can still say `interrupted` when the disk fills.

use std::fs;
use std::path::PathBuf;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Instant;

use arrow_array::{ArrayRef, BooleanArray, Float64Array, RecordBatch, StringArray, UInt64Array};
use parquet::arrow::ArrowWriter;

use super::catalog::RecordingStore;
use super::format::{Layout, Manifest, ReadoutRow, Row, Status};
use super::{fsync_dir, io, is_disk_full, FLUSH_INTERVAL, MAX_ROWS_PER_PART, QUEUE_ROWS, RESERVE_BYTES, RESERVE_FILE};
use crate::base::clock::unix_now_secs_f64;
use crate::base::error::{ApiError, ApiResult};

impl RecordingStore {
    /// Starts recording `session_id` with `layout`; `settings` go into the manifest.
    pub fn start(&self, session_id: &str, layout: Layout, settings: serde_json::Value) -> ApiResult<Recorder> {
        let id = format!("{session_id}-{}", (unix_now_secs_f64() * 1e3) as u64);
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
        let now = unix_now_secs_f64();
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
            readout_parts: Vec::new(),
            readout_rows: 0,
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
                    readouts: Vec::new(),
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
    Readout(Box<ReadoutRow>),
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
        self.send(Msg::Row(Box::new(row)))
    }

    /// Queues a snapshot of the readout for the weight trajectory (as [`Recorder::record`]).
    pub fn record_readout(&self, row: ReadoutRow) -> ApiResult<()> {
        self.send(Msg::Readout(Box::new(row)))
    }

    fn send(&self, msg: Msg) -> ApiResult<()> {
        let tx = self
            .tx
            .as_ref()
            .ok_or_else(|| ApiError::Internal("the recording is finished".into()))?;
        tx.send(msg).map_err(|_| {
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
    readouts: Vec<ReadoutRow>,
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
                self.manifest.updated_unix_s = unix_now_secs_f64();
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
                Ok(Msg::Readout(r)) => self.readouts.push(*r),
                Err(RecvTimeoutError::Timeout) => self.flush()?,
                Ok(Msg::Finish) | Err(RecvTimeoutError::Disconnected) => {
                    self.flush()?;
                    self.manifest.status = Status::Complete;
                    self.manifest.updated_unix_s = unix_now_secs_f64();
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

    /// The readout snapshots as one batch: `n`, `version`, then `w{k}_{i}` and `b{k}` per
    /// output k (the shape of the first snapshot; a session's readout keeps its shape).
    fn readout_batch(&self) -> ApiResult<RecordBatch> {
        use arrow_schema::{DataType, Field, Schema};
        let rows = &self.readouts;
        let (dim, outputs) = rows.first().map_or((0, 0), |r| (r.dim, r.bias.len()));
        if let Some(r) = rows.iter().find(|r| r.dim != dim || r.bias.len() != outputs) {
            return Err(ApiError::Internal(format!(
                "readout snapshot of version {} is {} x {}, the recording's {outputs} x {dim}",
                r.version,
                r.bias.len(),
                r.dim
            )));
        }
        let mut fields = vec![
            Field::new("n", DataType::UInt64, false),
            Field::new("version", DataType::UInt64, false),
        ];
        let mut cols: Vec<ArrayRef> = vec![
            Arc::new(UInt64Array::from_iter_values(rows.iter().map(|r| r.n))),
            Arc::new(UInt64Array::from_iter_values(rows.iter().map(|r| r.version))),
        ];
        for k in 0..outputs {
            for i in 0..dim {
                fields.push(Field::new(format!("w{k}_{i}"), DataType::Float64, false));
                cols.push(Arc::new(Float64Array::from_iter_values(
                    rows.iter().map(|r| r.weights[k * dim + i]),
                )));
            }
            fields.push(Field::new(format!("b{k}"), DataType::Float64, false));
            cols.push(Arc::new(Float64Array::from_iter_values(rows.iter().map(|r| r.bias[k]))));
        }
        RecordBatch::try_new(Arc::new(Schema::new(fields)), cols)
            .map_err(|e| ApiError::Internal(format!("readout trajectory batch: {e}")))
    }

    /// Writes `batch` as `name` in the parts directory: a temporary file, fsynced, renamed.
    fn write_file(&self, name: &str, batch: &RecordBatch) -> ApiResult<()> {
        let path = self.dir.join(name);
        let mut tmp = tempfile::NamedTempFile::new_in(&self.dir).map_err(|e| io(&path, e))?;
        {
            let mut w = ArrowWriter::try_new(tmp.as_file_mut(), batch.schema(), None).map_err(|e| io(&path, e))?;
            w.write(batch).map_err(|e| io(&path, e))?;
            w.close().map_err(|e| io(&path, e))?;
        }
        tmp.as_file().sync_all().map_err(|e| io(&path, e))?;
        tmp.persist(&path).map_err(|e| io(&path, e))?;
        fsync_dir(&self.dir)
    }

    fn flush(&mut self) -> ApiResult<()> {
        self.last_flush = Instant::now();
        if self.rows.is_empty() && self.readouts.is_empty() {
            return Ok(());
        }
        if !self.rows.is_empty() {
            let batch = self.batch()?;
            let name = format!("part-{:05}.parquet", self.manifest.parts.len());
            self.write_file(&name, &batch)?;
            self.manifest.rows += self.rows.len() as u64;
            self.manifest.parts.push(name);
            self.rows.clear();
        }
        if !self.readouts.is_empty() {
            let batch = self.readout_batch()?;
            let name = format!("readouts-{:05}.parquet", self.manifest.readout_parts.len());
            self.write_file(&name, &batch)?;
            self.manifest.readout_rows += self.readouts.len() as u64;
            self.manifest.readout_parts.push(name);
            self.readouts.clear();
        }
        self.manifest.updated_unix_s = unix_now_secs_f64();
        self.store.write_manifest(&self.manifest)
    }
}
