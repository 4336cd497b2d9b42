//! A two-rig (multi-PAM) session: the state is both muscles' sensors side by side, one
//! readout with two outputs, each output drives its own muscle in closed loop.
//!
//! ```sh
//! pamrc serve --sim 2 &
//! cargo run --release -p pamrc-client --example two_rigs -- http://127.0.0.1:50051
//! ```

use pamrc_client::{phase, proto, signal, Client, SessionOptions};
use tokio_stream::StreamExt;

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let addr = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "http://127.0.0.1:50051".into());
    let client = Client::connect(&addr, "example-two-rigs").await?;
    let session = client
        .create_session(SessionOptions::new(&["sim-0", "sim-1"]).reset(3, 0.1, 100.0))
        .await?;
    println!(
        "session {}: state of {} variables, {} outputs",
        session.id(),
        session.info.state_dim,
        session.info.outputs
    );

    // Teacher forcing with a different limit cycle per muscle: 1.2 s and 2.4 s.
    let collect = proto::Phase {
        signals: vec![signal::sine(0.2, 0.3, 1.2), signal::sine(0.2, 0.3, 2.4)],
        ..phase::collect(signal::sine(0.2, 0.3, 1.2), 4000)
    };
    session.run(vec![collect], true).await?;
    let fit = session.train().await?;
    println!("train NMSE per output: {:?}, lambda {}", fit.train_nmse, fit.lambda);

    // Closed loop: watch both commands.
    let mut steps = session.steps(false).await?;
    session.run(vec![phase::closed(240)], false).await?;
    let mut n = 0;
    while n < 240 {
        let Some(e) = tokio::time::timeout(std::time::Duration::from_secs(10), steps.next()).await? else {
            break;
        };
        let e = e?;
        if n % 6 == 0 {
            let bar = |u: f64| "#".repeat((u * 80.0) as usize);
            println!("{:4}  {:<42}|{}", e.n, bar(e.u_mpa[0]), bar(e.u_mpa[1]));
        }
        n += 1;
    }
    session.delete().await?;
    Ok(())
}
