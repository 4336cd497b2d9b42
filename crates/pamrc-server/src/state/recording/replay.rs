//! Reading a recording back as step events (`Sessions.StreamSteps` from a given step): part
//! by part, so a replay holds one part in memory, and a part read once is never read again
//! (parts are immutable once they appear).

use std::fs;

use arrow_array::{Array, BooleanArray, Float64Array, RecordBatch, StringArray, UInt64Array};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

use super::{io, Manifest, RecordingStore, Status};
use crate::base::error::{ApiError, ApiResult};
use pamrc_proto::v1;

/// What a replay has read so far of one recording.
#[derive(Debug, Clone, Default)]
pub struct ReplayCursor {
    /// Parts read completely.
    pub parts_read: usize,
}

/// One batch of replayed steps.
#[derive(Debug, Clone, Default)]
pub struct Replayed {
    /// Steps with `n >= from`, in order.
    pub events: Vec<v1::StepEvent>,
    /// The recording is finished (complete or interrupted): no part will follow.
    pub finished: bool,
}

fn phase_kind(name: &str) -> v1::PhaseKind {
    match name {
        "washout" => v1::PhaseKind::Washout,
        "collect" => v1::PhaseKind::Collect,
        "train" => v1::PhaseKind::Train,
        "open" => v1::PhaseKind::Open,
        "closed" => v1::PhaseKind::Closed,
        _ => v1::PhaseKind::Unspecified,
    }
}

/// Column indices of what a step event needs.
struct Columns {
    u: Vec<usize>,
    load: Vec<usize>,
    y_hat: Vec<usize>,
    target: Vec<usize>,
    state: Vec<usize>,
}

impl Columns {
    fn of(m: &Manifest, include_state: bool) -> ApiResult<Self> {
        let at = |name: &str| {
            m.columns
                .iter()
                .position(|c| c == name)
                .ok_or_else(|| ApiError::Internal(format!("recording {} has no column `{name}`", m.recording_id)))
        };
        let rigs = m.layout.rigs.len();
        let k = m.layout.outputs;
        let mut state = Vec::new();
        if include_state {
            // x_n as the engine builds it: per rig, per sub-sample, that rig's sensors.
            for name in m.state_columns() {
                state.push(at(&name)?);
            }
        }
        Ok(Self {
            u: (0..rigs)
                .map(|r| at(&format!("u_mpa[{r}]")))
                .collect::<ApiResult<_>>()?,
            load: (0..rigs)
                .map(|r| at(&format!("load_n[{r}]")))
                .collect::<ApiResult<_>>()?,
            y_hat: (0..k).map(|i| at(&format!("y_hat[{i}]"))).collect::<ApiResult<_>>()?,
            target: (0..k).map(|i| at(&format!("target[{i}]"))).collect::<ApiResult<_>>()?,
            state,
        })
    }
}

fn typed<'a, T: 'static>(b: &'a RecordBatch, i: usize, what: &str) -> ApiResult<&'a T> {
    b.column(i)
        .as_any()
        .downcast_ref::<T>()
        .ok_or_else(|| ApiError::Internal(format!("recording column {i} is not {what}")))
}

/// The values of `cols` at `row`, or nothing when every one is null (no readout, no target).
fn optional_values(floats: &[&Float64Array], row: usize) -> Vec<f64> {
    if floats.iter().all(|c| c.is_null(row)) {
        return Vec::new();
    }
    floats
        .iter()
        .map(|c| if c.is_null(row) { f64::NAN } else { c.value(row) })
        .collect()
}

fn events_of(b: &RecordBatch, cols: &Columns, from: u64, out: &mut Vec<v1::StepEvent>) -> ApiResult<()> {
    let n = typed::<UInt64Array>(b, 0, "u64")?;
    let phase = typed::<StringArray>(b, 2, "text")?;
    let kind = typed::<StringArray>(b, 3, "text")?;
    let closed = typed::<BooleanArray>(b, 4, "boolean")?;
    let floats = |idx: &[usize]| -> ApiResult<Vec<&Float64Array>> {
        idx.iter().map(|&i| typed::<Float64Array>(b, i, "float64")).collect()
    };
    let (u, load, y_hat, target, state) = (
        floats(&cols.u)?,
        floats(&cols.load)?,
        floats(&cols.y_hat)?,
        floats(&cols.target)?,
        floats(&cols.state)?,
    );
    for row in 0..b.num_rows() {
        if n.value(row) < from {
            continue;
        }
        let value = |c: &&Float64Array| if c.is_null(row) { f64::NAN } else { c.value(row) };
        out.push(v1::StepEvent {
            n: n.value(row),
            phase: phase.value(row).to_string(),
            phase_kind: phase_kind(kind.value(row)) as i32,
            closed: closed.value(row),
            u_mpa: u.iter().map(value).collect(),
            y_hat: optional_values(&y_hat, row),
            target: optional_values(&target, row),
            load_n: load.iter().map(value).collect(),
            state: state.iter().map(value).collect(),
            samples: Vec::new(),
            skipped: 0,
            server_time_unix_ns: 0,
            decimated: 0,
            replayed: true,
            // The recording keeps no readout versions.
            readout_version: 0,
            weight_change_norm: None,
            notice: String::new(),
        });
    }
    Ok(())
}

impl RecordingStore {
    /// The steps `n >= from` of the parts of recording `id` not read yet by `cursor`
    /// (blocking: reads files), with their states when `include_state`.
    pub fn replay(&self, id: &str, from: u64, include_state: bool, cursor: &mut ReplayCursor) -> ApiResult<Replayed> {
        let m = self.manifest(id)?;
        // The status before the listing: a recording finished before we list its parts has
        // them all on disk.
        let finished = m.status != Status::Recording;
        let cols = Columns::of(&m, include_state)?;
        let dir = self.parts_dir(id)?;
        let parts = self.parts_on_disk(id)?;
        let mut events = Vec::new();
        for p in parts.iter().skip(cursor.parts_read) {
            let path = dir.join(p);
            let f = fs::File::open(&path).map_err(|e| io(&path, e))?;
            let reader = ParquetRecordBatchReaderBuilder::try_new(f)
                .and_then(|b| b.build())
                .map_err(|e| io(&path, e))?;
            for b in reader {
                events_of(&b.map_err(|e| io(&path, e))?, &cols, from, &mut events)?;
            }
            cursor.parts_read += 1;
        }
        Ok(Replayed { events, finished })
    }
}
