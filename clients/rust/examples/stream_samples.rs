//! Streams one rig's sensor samples and prints them as they arrive.
//!
//! ```sh
//! pamrc serve --sim 1 &                     # a server with one simulated rig
//! cargo run --release -p pamrc-client --example stream_samples -- http://127.0.0.1:50051 sim-0
//! ```
//! A lockstep rig only steps when someone drives it, so this example also drives it: it
//! runs a short open-loop sine in a session while it watches.

use pamrc_client::{phase, signal, Client, SessionOptions};
use tokio_stream::StreamExt;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let addr = args.next().unwrap_or_else(|| "http://127.0.0.1:50051".into());
    let rig = args.next().unwrap_or_else(|| "sim-0".into());
    let client = Client::connect(&addr, "example-stream").await?;
    for r in client.rigs().await? {
        let info = r.info.unwrap_or_default();
        println!(
            "rig {} online={} tau={} s, L={}, load {:.1} N",
            info.id, r.online, info.tau_s, info.subsamples, r.load_n
        );
    }

    // Watch first, then drive 60 steps of the paper's sine.
    let mut samples = client.stream_samples(&[&rig]).await?;
    let session = client.create_session(SessionOptions::new(&[&rig])).await?;
    session
        .run(vec![phase::washout(signal::sine(0.2, 0.3, 1.2), 60)], false)
        .await?;

    let mut seen = 0;
    while seen < 60 {
        let Some(item) = tokio::time::timeout(std::time::Duration::from_secs(10), samples.next()).await? else {
            break;
        };
        let msg = item?;
        let s = msg.samples.unwrap_or_default();
        let m = s.sensors as usize;
        // Sub-sample 0 of each sensor: pressure MPa, length mm, load N, resistance ohm.
        let first: Vec<String> = s.values.iter().take(m).map(|v| format!("{v:9.3}")).collect();
        println!(
            "{} seq {:4}  u {:.3} MPa  [{}]  skipped {}",
            msg.rig_id,
            s.seq,
            s.applied_pressure_mpa,
            first.join(" "),
            msg.skipped
        );
        seen += 1;
    }
    session.delete().await?;
    Ok(())
}
