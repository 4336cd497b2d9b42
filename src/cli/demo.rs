//! `pamrc demo`: the main job on the embedded default. Starts a server with simulated rigs in
//! this process, and through the gRPC API (the Rust client) runs the paper's experiment A
//! server-side: a 1.2 s sine trained at 100 N, closed loop, load 100 → 250 N by 5 N every
//! 2000 steps. Writes the closed-loop bifurcation diagram, `results.json`, `summary.md` and
//! the recording (Parquet) into the output directory.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context};
use arrow_array::{Array, Float64Array, StringArray};
use indicatif::{ProgressBar, ProgressStyle};
use pamrc_client::{phase, proto, signal, Client, SessionOptions};
use pamrc_core::pam::PamParams;
use pamrc_experiments::bifurcation_closed::{self, Protocol, WINDOW};
use pamrc_experiments::protocol::ClosedLoopSettings;
use pamrc_experiments::{output, Context as ExpContext, NoProgress, Staging, TwinSource};
use pamrc_server::{Server, ServerConfig};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use tokio_stream::StreamExt;
use tokio_util::sync::CancellationToken;

/// Arguments of `pamrc demo`.
#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// Output directory.
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
    /// Master seed (the same as `pamrc experiment bifurcation-closed-a --seed`).
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Address of the web dashboard (a free port instead if this one is taken; port 0: any
    /// free port). Watch the session page while the load sweep runs.
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:8080")]
    http: std::net::SocketAddr,
    /// Keep serving (gRPC and the dashboard, with the session) after the experiment, until
    /// Ctrl-C, so you can look around.
    #[arg(long)]
    keep: bool,
}

/// The dashboard's listener: `addr`, or any free port on its host if `addr` is taken.
async fn dashboard_listener(addr: std::net::SocketAddr) -> anyhow::Result<tokio::net::TcpListener> {
    match tokio::net::TcpListener::bind(addr).await {
        Ok(l) => Ok(l),
        Err(e) if e.kind() == std::io::ErrorKind::AddrInUse => {
            let any = std::net::SocketAddr::new(addr.ip(), 0);
            eprintln!("pamrc demo: {addr} is taken; the dashboard takes a free port instead");
            tokio::net::TcpListener::bind(any)
                .await
                .with_context(|| format!("cannot listen on {any} for the dashboard"))
        }
        Err(e) => Err(e).with_context(|| format!("cannot listen on {addr} for the dashboard (--http)")),
    }
}

/// The phases of experiment A, with the target series generated here exactly as the
/// in-process experiment does, so the server reproduces its numbers.
pub fn protocol_a(seed: u64) -> anyhow::Result<Vec<proto::Phase>> {
    let s = ClosedLoopSettings::default();
    let p = Protocol::A;
    let (sig, load) = p
        .blocks()
        .into_iter()
        .next()
        .context("protocol A has a training block")?;
    let series = sig
        .generate(s.wash + s.train + s.forced + 1, p.tau_s(), seed)?
        .pressure_mpa;
    let sweep = bifurcation_closed::sweep();
    let seq = || signal::sequence(series.clone());
    Ok(vec![
        phase::label(
            phase::at_load(phase::washout(seq(), s.wash as u64), load),
            "washout@100N",
        ),
        phase::label(
            phase::offset(phase::collect(seq(), s.train as u64), s.wash as u64),
            "collect",
        ),
        phase::label(phase::train(), "train"),
        phase::label(
            phase::offset(phase::open(seq(), s.forced as u64), (s.wash + s.train) as u64),
            "forced",
        ),
        phase::label(
            phase::ramp(
                phase::closed((sweep.len() * WINDOW) as u64),
                100.0,
                250.0,
                5.0,
                WINDOW as u64,
            ),
            "closed-sweep",
        ),
    ])
}

/// The closed-loop commands u of a recording's `closed` rows.
fn closed_commands(parquet: &[u8]) -> anyhow::Result<Vec<f64>> {
    let reader = ParquetRecordBatchReaderBuilder::try_new(bytes::Bytes::copy_from_slice(parquet))?.build()?;
    let mut u = Vec::new();
    for batch in reader {
        let b = batch?;
        let kind = b
            .column_by_name("phase_kind")
            .and_then(|c| c.as_any().downcast_ref::<StringArray>())
            .context("phase_kind column")?;
        let cmd = b
            .column_by_name("u_mpa[0]")
            .and_then(|c| c.as_any().downcast_ref::<Float64Array>())
            .context("u_mpa[0] column")?;
        for i in 0..b.num_rows() {
            if kind.value(i) == "closed" && !cmd.is_null(i) {
                u.push(cmd.value(i));
            }
        }
    }
    Ok(u)
}

/// Waits until recording `id` holds `rows` rows on disk (at most 30 s).
async fn wait_for_rows(client: &Client, id: &str, rows: u64) -> anyhow::Result<()> {
    let deadline = Instant::now() + std::time::Duration::from_secs(30);
    loop {
        let have = client.recording(id).await?.rows;
        if have >= rows {
            return Ok(());
        }
        if Instant::now() > deadline {
            bail!("recording {id} holds {have} of {rows} rows after 30 s");
        }
        tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    }
}

/// Runs the demo.
pub fn run(args: DemoArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let rt = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    rt.block_on(async move {
        std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
        let data = args.out.join("data");
        let config = ServerConfig { data_dir: data, sim_rigs: 2, ..ServerConfig::default() };
        let http = dashboard_listener(args.http).await?;
        let web = http.local_addr()?;
        let server = Server::start(config).await?;
        server.check_http_listener(web)?;
        let server = server.with_http(http);
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
        let addr = listener.local_addr()?;
        let shutdown = CancellationToken::new();
        let serving = tokio::spawn(server.serve(listener, shutdown.clone()));
        eprintln!("pamrc demo: embedded server on {addr} with rigs sim-0, sim-1");
        eprintln!("pamrc demo: dashboard on http://{web}/ (the session page shows the bifurcation diagram as the sweep runs)");

        let client = Client::connect(&format!("http://{addr}"), "demo").await?;
        // The rig reset seed of the in-process experiment's run, so the numbers match it.
        let source = TwinSource::new(PamParams::default())?;
        let ctx = ExpContext { seed: args.seed, rigs: &source, progress: &NoProgress, server: None };
        let reset_seed = ctx.run_seed(Protocol::A.name());
        let options = SessionOptions::new(&["sim-0"]).record(true).reset(reset_seed, Protocol::A.tau_s(), 100.0).lambda(1e-4);
        let phases = protocol_a(args.seed)?;
        let total: u64 = phases.iter().map(|p| p.steps).sum();
        let bar = ProgressBar::new(total);
        bar.set_style(
            ProgressStyle::with_template("{prefix:>14} [{bar:40}] {pos}/{len} steps {per_sec} eta {eta}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        let mut events = client.run_protocol(options, phases, false).await?;
        let mut session_id = String::new();
        let mut base = 0u64;
        let mut train_nmse = None;
        while let Some(event) = events.next().await {
            match event?.event {
                Some(proto::protocol_event::Event::Started(info)) => session_id = info.session_id,
                Some(proto::protocol_event::Event::Progress(p)) => {
                    bar.set_prefix(p.label.clone());
                    bar.set_position(base + p.done_steps);
                }
                Some(proto::protocol_event::Event::PhaseDone(r)) => {
                    base += r.steps;
                    if let Some(t) = r.train {
                        train_nmse = t.train_nmse.first().copied();
                    }
                }
                Some(proto::protocol_event::Event::Finished(_)) => break,
                // A booking of the demo's rig ahead (a shared server): say so above the bar.
                Some(proto::protocol_event::Event::Notice(n)) => bar.println(format!("notice: {n}")),
                Some(proto::protocol_event::Event::Step(_)) | None => {}
            }
        }
        bar.finish_and_clear();
        if session_id.is_empty() {
            bail!("the server did not report the session");
        }
        let session = client.session(&session_id).await?;
        let info = session.refresh().await?;
        let recording = info.recording_id.clone();
        if args.keep {
            // The session stays for the dashboard; its recording has every row on disk
            // within a second (the recorder's flush interval).
            wait_for_rows(&client, &recording, info.steps).await?;
        } else {
            session.delete().await?;
        }
        let parquet = client.export_recording(&recording).await?;
        let u = closed_commands(&parquet)?;

        let st = Staging::new(&args.out)?;
        st.write("recording.parquet", &parquet)?;
        let mut outcome = bifurcation_closed::analyse(&st, Protocol::A, &u, 1e-4, 4000)?;
        if let serde_json::Value::Object(m) = &mut outcome.results {
            m.insert("experiment".into(), "bifurcation-closed-a".into());
            m.insert("seed".into(), args.seed.into());
            m.insert("rig".into(), format!("server:{addr}/sim-0").into());
            m.insert("recording_id".into(), recording.clone().into());
        }
        let summary = output::summary_markdown("pamrc demo: experiment A through the gRPC API (Fig. 7A)", &outcome.summary);
        st.write("summary.md", summary.as_bytes())?;
        st.write_json("results.json", &outcome.results)?;
        st.commit()?;
        if args.keep {
            eprintln!(
                "pamrc demo: done; still serving the dashboard on http://{web}/ and gRPC on {addr} (session {session_id}) until Ctrl-C"
            );
            super::serve::cancel_on_signals(shutdown.clone());
        } else {
            shutdown.cancel();
        }
        serving.await.context("server task")??;

        let periods = outcome.results["dominant_period_s"].as_array().cloned().unwrap_or_default();
        let at = |i: usize| periods.get(i).and_then(serde_json::Value::as_f64);
        super::print_stdout(&format!(
            "pamrc demo: experiment A through the server in {:.1} s\n  training NMSE {}\n  closed-loop period at 100 / 150 / 200 N: {} / {} / {} s\n  switch by the paper's reading of Fig. 7A (the first abrupt change): {} N (paper: 200 N); first load whose attractor differs at all: {} N\n  wrote {}/bifurcation.png, results.json, summary.md, recording.parquet ({} rows of recording {recording})",
            started.elapsed().as_secs_f64(),
            output::fmt(train_nmse, 4),
            output::fmt(at(0), 2),
            output::fmt(at(10), 2),
            output::fmt(at(20), 2),
            output::fmt(outcome.results["paper_switch_load_n"].as_f64(), 0),
            output::fmt(outcome.results["switch_load_n"].as_f64(), 0),
            args.out.display(),
            u.len() + 6000,
        ))?;
        anyhow::Ok(())
    })
}
