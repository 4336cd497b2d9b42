//! Experiments through a `pamrc serve` server.
//!
//! - The closed-loop bifurcation protocols (A–D, S6) run **server-side**: their phases go to
//!   `Sessions.RunProtocol` (targets generated here exactly as in process and sent as
//!   sequences), the session records, and the analysis reads the recording. The numbers equal
//!   the in-process run's. Their λ, when the λ rule chooses it, is chosen first on the
//!   server's rig stepped from here (the rule's own run, as in process), then sent as the
//!   absolute λ'·N the in-process training uses; the down-sweep is not run through a server
//!   (`Analysis.Bifurcation` reads one sweep per recording).
//! - Every other experiment steps a server-granted rig through `Rigs.StepRig` behind the
//!   [`Rig`] trait ([`ServerRig`]); the experiment's loop runs in this process.

use std::time::Duration;

use arrow_array::{Array, Float64Array, StringArray};
use pamrc_client::{phase, proto as cproto, signal, Client, ClientConfig, SessionOptions};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use tokio_stream::StreamExt;

use pamrc_experiments::bifurcation_closed::{self, ClosedOptions, Protocol, TrainingRecord, WINDOW};
use pamrc_experiments::protocol::ClosedLoopSettings;
use pamrc_experiments::{ClosedLoopRunner, Context, ExperimentError, Outcome, Progress, Staging};
use pamrc_proto::v1;
use pamrc_rig::{Rig, RigError, RigInfo, RigReset, StepCommand, StepSamples};

/// Deadline of one protocol event (the longest phase step gap).
pub const EVENT_TIMEOUT: Duration = Duration::from_secs(60);

fn remote_err(e: impl std::fmt::Display) -> ExperimentError {
    ExperimentError::Invalid(format!("server: {e}"))
}

/// The load schedule of a sweep: (start, stop, step), N. A server ramps by a constant step.
pub fn ramp_of(sweep_n: &[f64]) -> Result<(f64, f64, f64), ExperimentError> {
    let (first, last) = match sweep_n {
        [a, .., b] => (*a, *b),
        _ => return Err(remote_err("a sweep needs at least two loads")),
    };
    let step = sweep_n[1] - sweep_n[0];
    if step == 0.0 || sweep_n.windows(2).any(|w| ((w[1] - w[0]) - step).abs() > 1e-9) {
        return Err(remote_err(format!(
            "a sweep through a server must step by a constant load, got {sweep_n:?}"
        )));
    }
    Ok((first, last, step))
}

/// The phases of closed-loop protocol `p` over the sweep `sweep_n`: per training block a
/// washout at its load and a collect, then train, the forced steps of the last block, and
/// the load sweep.
pub fn closed_protocol(p: Protocol, seed: u64, sweep_n: &[f64]) -> Result<Vec<cproto::Phase>, ExperimentError> {
    let s = ClosedLoopSettings::default();
    let blocks = p.blocks();
    let mut phases = Vec::new();
    let mut last = Vec::new();
    for (i, (sig, load)) in blocks.iter().enumerate() {
        let series = sig
            .generate(s.wash + s.train + s.forced + 1, p.tau_s(), seed)?
            .pressure_mpa;
        let seq = signal::sequence(series.clone());
        phases.push(phase::label(
            phase::at_load(phase::washout(seq.clone(), s.wash as u64), *load),
            &format!("washout-{i}@{load:.0}N"),
        ));
        phases.push(phase::label(
            phase::offset(phase::collect(seq, s.train as u64), s.wash as u64),
            &format!("collect-{i}"),
        ));
        last = series;
    }
    phases.push(phase::label(phase::train(), "train"));
    phases.push(phase::label(
        phase::offset(
            phase::open(signal::sequence(last), s.forced as u64),
            (s.wash + s.train) as u64,
        ),
        "forced",
    ));
    let (start, stop, step) = ramp_of(sweep_n)?;
    let n = (sweep_n.len() * WINDOW) as u64;
    phases.push(phase::label(
        phase::ramp(phase::closed(n), start, stop, step, WINDOW as u64),
        "closed-sweep",
    ));
    Ok(phases)
}

/// Commands u of the `closed` rows of a recording (Parquet bytes).
pub fn closed_commands(parquet: &[u8]) -> Result<Vec<f64>, ExperimentError> {
    let reader = ParquetRecordBatchReaderBuilder::try_new(bytes::Bytes::copy_from_slice(parquet))
        .and_then(|b| b.build())
        .map_err(remote_err)?;
    let mut u = Vec::new();
    for batch in reader {
        let b = batch.map_err(remote_err)?;
        let kind = b
            .column_by_name("phase_kind")
            .and_then(|c| c.as_any().downcast_ref::<StringArray>());
        let cmd = b
            .column_by_name("u_mpa[0]")
            .and_then(|c| c.as_any().downcast_ref::<Float64Array>());
        let (Some(kind), Some(cmd)) = (kind, cmd) else {
            return Err(remote_err("the recording lacks phase_kind or u_mpa[0]"));
        };
        for i in 0..b.num_rows() {
            if kind.value(i) == "closed" && !cmd.is_null(i) {
                u.push(cmd.value(i));
            }
        }
    }
    Ok(u)
}

/// Result of a protocol run server-side.
pub struct RemoteRun {
    /// Closed-loop commands.
    pub u: Vec<f64>,
    /// The recording (Parquet).
    pub parquet: Vec<u8>,
    /// Recording id.
    pub recording_id: String,
}

/// Runs closed-loop protocol `p` on `rig` of the server `client` talks to, seeded like the
/// in-process run of `ctx`, with the sensors and sweep of `opts` and the absolute ridge
/// `lambda`; progress goes to `progress`.
pub async fn run_closed_protocol(
    client: &Client,
    rig: &str,
    p: Protocol,
    ctx: &Context<'_>,
    progress: &dyn Progress,
    opts: &ClosedOptions,
    lambda: f64,
) -> Result<RemoteRun, ExperimentError> {
    let reset = ctx.run_seed(p.name());
    let first_load = p.blocks().first().map_or(100.0, |b| b.1);
    let options = SessionOptions::new(&[rig])
        .record(true)
        .reset(reset, p.tau_s(), first_load)
        .sensors(opts.sensors.sensors())
        .lambda(lambda);
    let phases = closed_protocol(p, ctx.seed, &opts.sweep_n)?;
    let total: u64 = phases.iter().map(|x| x.steps).sum();
    progress.start(p.name(), total);
    let mut events = client.run_protocol(options, phases, false).await.map_err(remote_err)?;
    let mut session = String::new();
    let mut done = 0u64;
    let mut base = 0u64;
    loop {
        let next = tokio::time::timeout(EVENT_TIMEOUT, events.next())
            .await
            .map_err(|_| remote_err("no protocol event within 60 s"))?;
        let Some(event) = next else {
            return Err(remote_err("the protocol stream ended before it finished"));
        };
        match event.map_err(remote_err)?.event {
            Some(cproto::protocol_event::Event::Started(i)) => session = i.session_id,
            Some(cproto::protocol_event::Event::Progress(pr)) => {
                let now = base + pr.done_steps;
                progress.advance(now.saturating_sub(done));
                done = now;
            }
            Some(cproto::protocol_event::Event::PhaseDone(r)) => base += r.steps,
            Some(cproto::protocol_event::Event::Finished(_)) => break,
            // Another principal's booking of the rig ahead: the experiment will be ended.
            Some(cproto::protocol_event::Event::Notice(n)) => tracing::warn!("{n}"),
            _ => {}
        }
    }
    progress.finish();
    let handle = client.session(&session).await.map_err(remote_err)?;
    let recording_id = handle.refresh().await.map_err(remote_err)?.recording_id;
    handle.delete().await.map_err(remote_err)?;
    let parquet = client.export_recording(&recording_id).await.map_err(remote_err)?;
    let u = closed_commands(&parquet)?;
    Ok(RemoteRun {
        u,
        parquet,
        recording_id,
    })
}

/// A `pamrc serve` server to run through: closed-loop protocols run server-side on `rig`.
#[derive(Clone, PartialEq, Eq)]
pub struct ServerTarget {
    /// gRPC address, e.g. `http://127.0.0.1:50051`.
    pub addr: String,
    /// Rig id on the server.
    pub rig: String,
    /// API key (none: `PAMRC_API_KEY`).
    pub api_key: Option<String>,
    /// CA certificate of a TLS server (none: `PAMRC_CA_CERT`).
    pub ca_pem: Option<Vec<u8>>,
}

impl std::fmt::Debug for ServerTarget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ServerTarget")
            .field("addr", &self.addr)
            .field("rig", &self.rig)
            .field("api_key", &self.api_key.as_ref().map(|_| "(set)"))
            .field("tls", &self.ca_pem.is_some())
            .finish()
    }
}

impl ServerTarget {
    /// The client configuration of this target.
    pub fn config(&self) -> ClientConfig {
        let mut c = ClientConfig::new(&self.addr).client_id("pamrc-experiment");
        c.api_key = self.api_key.clone();
        c.ca_pem = self.ca_pem.clone();
        c
    }
}

impl ClosedLoopRunner for ServerTarget {
    fn run_closed(
        &self,
        p: Protocol,
        ctx: &Context<'_>,
        st: &Staging,
        opts: &ClosedOptions,
    ) -> Result<Outcome, ExperimentError> {
        closed_through_server(self.config(), &self.rig, p, ctx, st, opts)
    }
}

/// Runs closed-loop protocol `p` through the server of `config` (address, API key, TLS)
/// with the readout settings and sweep of `opts`, and analyses it into `st`. The λ rule (if
/// λ is not set) runs first, on `ctx`'s rigs: the server's rig stepped from here.
pub fn closed_through_server(
    config: ClientConfig,
    rig: &str,
    p: Protocol,
    ctx: &Context<'_>,
    st: &Staging,
    opts: &ClosedOptions,
) -> Result<Outcome, ExperimentError> {
    opts.check()?;
    let (lambda, choice) = bifurcation_closed::resolve_lambda(ctx, p, opts)?;
    let absolute = bifurcation_closed::absolute_lambda(p, &lambda)?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(remote_err)?;
    let run = rt.block_on(async {
        let client = Client::connect_with(config).await.map_err(remote_err)?;
        run_closed_protocol(&client, rig, p, ctx, ctx.progress, opts, absolute).await
    })?;
    st.write("recording.parquet", &run.parquet)?;
    let s = ClosedLoopSettings::default();
    let training = TrainingRecord {
        lambda: absolute,
        lambda_per_row: lambda.per_row(),
        n_train: (p.blocks().len() * s.train) as u64,
        sensors: opts.sensors,
        lambda_setting: opts.lambda.name(),
        lambda_choice: choice,
    };
    let up_only = ClosedOptions {
        down_sweep: false,
        ..opts.clone()
    };
    let mut outcome = bifurcation_closed::analyse_with(st, p, &run.u, None, &training, &up_only)?;
    if let serde_json::Value::Object(m) = &mut outcome.results {
        m.insert("recording_id".into(), run.recording_id.into());
        m.insert(
            "down_sweep_note".into(),
            "not run through a server: Analysis.Bifurcation reads one sweep per recording".into(),
        );
    }
    Ok(outcome)
}

/// A rig stepped through a server (`Rigs.StepRig`, `Rigs.ResetRig`), held by this client.
pub struct ServerRig {
    rt: tokio::runtime::Runtime,
    client: Client,
    id: String,
    info: RigInfo,
}

impl std::fmt::Debug for ServerRig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ServerRig({})", self.id)
    }
}

fn server_rig_err(rig: &str, e: impl std::fmt::Display) -> RigError {
    RigError::Transport {
        rig: rig.to_string(),
        reason: e.to_string(),
    }
}

fn info_of(info: cproto::RigInfo) -> Result<RigInfo, String> {
    // The two generated crates share one schema: move the message across by its bytes.
    let bytes = prost::Message::encode_to_vec(&info);
    let m: v1::RigInfo = prost::Message::decode(bytes.as_slice()).map_err(|e| e.to_string())?;
    pamrc_rig::RigDescriptor::try_from(m)
        .map(|d| d.info)
        .map_err(|e| e.to_string())
}

impl ServerRig {
    /// Acquires rig `id` on the server of `config` (API key, TLS).
    pub fn connect(config: ClientConfig, id: &str) -> Result<Self, RigError> {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| server_rig_err(id, e))?;
        let (client, info) = rt.block_on(async {
            let client = Client::connect_with(config).await.map_err(|e| server_rig_err(id, e))?;
            client.acquire(id, 600_000).await.map_err(|e| server_rig_err(id, e))?;
            let rigs = client.rigs().await.map_err(|e| server_rig_err(id, e))?;
            let state = rigs
                .into_iter()
                .find(|r| r.info.as_ref().is_some_and(|i| i.id == id))
                .ok_or_else(|| RigError::Lost(id.to_string()))?;
            let info = info_of(state.info.unwrap_or_default()).map_err(|e| server_rig_err(id, e))?;
            Ok::<_, RigError>((client, info))
        })?;
        Ok(Self {
            rt,
            client,
            id: id.to_string(),
            info,
        })
    }
}

impl Rig for ServerRig {
    fn info(&self) -> &RigInfo {
        &self.info
    }

    fn step(&mut self, command: &StepCommand) -> Result<StepSamples, RigError> {
        let s = self
            .rt
            .block_on(self.client.step_rig(&self.id, command.pressure_mpa, command.load_n))
            .map_err(|e| server_rig_err(&self.id, e))?;
        let bytes = prost::Message::encode_to_vec(&s);
        let m: v1::StepSamples = prost::Message::decode(bytes.as_slice()).map_err(|e| server_rig_err(&self.id, e))?;
        pamrc_rig::wire::samples_from_proto(m).map_err(|e| server_rig_err(&self.id, e))
    }

    fn reset(&mut self, reset: &RigReset) -> Result<(), RigError> {
        let info = self
            .rt
            .block_on(self.client.reset_rig(&self.id, reset.seed, reset.tau_s, reset.load_n))
            .map_err(|e| server_rig_err(&self.id, e))?;
        self.info = info_of(info).map_err(|e| server_rig_err(&self.id, e))?;
        Ok(())
    }
}

impl Drop for ServerRig {
    fn drop(&mut self) {
        let _ = self.rt.block_on(self.client.release(&self.id));
    }
}
