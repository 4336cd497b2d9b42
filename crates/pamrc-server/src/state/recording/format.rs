//! The rows of a recording, their columns and Parquet schema, and the manifest beside them.

use std::sync::Arc;

use arrow_schema::{DataType, Field, Schema, SchemaRef};
use serde::{Deserialize, Serialize};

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

    pub(super) fn schema(&self) -> SchemaRef {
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
    /// The readout's weight trajectory (issue 26), beside the parts: `readouts-NNNNN.parquet`
    /// files, in order, one row per snapshot the session kept (columns `n`, `version`,
    /// `w{k}_{i}` for output k and state value i, `b{k}`); none without a readout.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub readout_parts: Vec<String>,
    /// Snapshots in them.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub readout_rows: u64,
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

/// One snapshot of the readout for the recording's weight trajectory: after `n` steps it was
/// `version`, with K × D `weights` (output major) and K `bias`.
#[derive(Debug, Clone, PartialEq)]
pub struct ReadoutRow {
    /// Steps of the session so far.
    pub n: u64,
    /// The readout's version.
    pub version: u64,
    /// D, state values per output.
    pub dim: usize,
    /// K × D weights, output major.
    pub weights: Vec<f64>,
    /// K intercepts.
    pub bias: Vec<f64>,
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
