//! The paper's experiment A (Fig. 7A) through the API: train a 1.2 s limit cycle at 100 N,
//! close the loop server-side, raise the load 100 → 250 N by 5 N every 2000 steps, and print
//! the dominant period of each load window from the recording.
//!
//! ```sh
//! pamrc serve --sim 1 &
//! cargo run --release -p pamrc-client --example experiment_a -- http://127.0.0.1:50051
//! ```

use pamrc_client::{phase, proto, signal, Client, SessionOptions};
use tokio_stream::StreamExt;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let addr = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "http://127.0.0.1:50051".into());
    let client = Client::connect(&addr, "example-a").await?;
    let sine = signal::sine(0.2, 0.3, 1.2);
    let phases = vec![
        phase::at_load(phase::washout(sine.clone(), 1000), 100.0),
        phase::offset(phase::collect(sine.clone(), 4000), 1000),
        phase::train(),
        phase::offset(phase::open(sine, 1000), 5000),
        phase::ramp(phase::closed(31 * 2000), 100.0, 250.0, 5.0, 2000),
    ];
    let options = SessionOptions::new(&["sim-0"])
        .record(true)
        .reset(7, 0.1, 100.0)
        .lambda(1e-4);
    let mut events = client.run_protocol(options, phases, false).await?;
    let mut session = String::new();
    while let Some(e) = events.next().await {
        match e?.event {
            Some(proto::protocol_event::Event::Started(i)) => session = i.session_id,
            Some(proto::protocol_event::Event::PhaseDone(r)) => {
                let nmse = r
                    .train
                    .map(|t| format!(" train NMSE {:.4}", t.train_nmse[0]))
                    .unwrap_or_default();
                println!("phase {:<8} {:>6} steps{nmse}", r.label, r.steps);
            }
            Some(proto::protocol_event::Event::Finished(_)) => break,
            _ => {}
        }
    }
    let s = client.session(&session).await?;
    let recording = s.refresh().await?.recording_id;
    s.delete().await?;
    let diagram = client
        .bifurcation(proto::BifurcationRequest {
            recording_id: recording,
            kind: proto::BifurcationKind::Extrema as i32,
            discard_steps: 1000,
            ..Default::default()
        })
        .await?;
    for l in diagram.loads.iter().filter(|l| l.values.len() > 2) {
        println!(
            "{:5.0} N  {:<11} period {:.2} s  {} extrema",
            l.load_n,
            l.regime,
            l.dominant_period_s.unwrap_or(f64::NAN),
            l.values.len()
        );
    }
    Ok(())
}
