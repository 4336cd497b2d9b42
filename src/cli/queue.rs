//! `pamrc queue`: the experiment queue of a `pamrc serve` server: submit a protocol file,
//! list, watch, cancel (and, for admins, move, pause, resume).

use std::path::PathBuf;
use std::time::Duration;

use super::net::rfc3339_ms;
use anyhow::Context;
use pamrc_client::proto;
use tokio_stream::StreamExt;

/// Arguments of `pamrc queue`.
#[derive(Debug, clap::Args)]
pub struct QueueArgs {
    #[command(subcommand)]
    command: QueueCommand,
    #[command(flatten)]
    server: super::net::ServerArgs,
}

#[derive(Debug, clap::Subcommand)]
enum QueueCommand {
    /// Queue a protocol file (JSON, examples/protocols/) on rigs; prints the item id.
    Submit {
        /// The protocol file.
        file: PathBuf,
        /// A rig of the item (repeat for several, in state order; default: the file's).
        #[arg(long = "rig", value_name = "RIG")]
        rigs: Vec<String>,
        /// Label of the item (default: the file's).
        #[arg(long, default_value = "")]
        label: String,
        /// Wait until the item has finished, and print its results.
        #[arg(long)]
        wait: bool,
    },
    /// Queued and running items, then the newest finished ones.
    List {
        /// Most finished items shown.
        #[arg(long, default_value_t = 20)]
        limit: u32,
        /// Print the server's answer as JSON lines (one item per line).
        #[arg(long)]
        json: bool,
    },
    /// One item with its results.
    Get {
        /// Item id (q12).
        id: String,
    },
    /// Follow the queue: every transition and the running items' progress (Ctrl-C ends).
    Watch {
        /// Also replay the stored transitions after this seq.
        #[arg(long, default_value_t = 0)]
        after_seq: u64,
    },
    /// Cancel an item (yours; an admin any, also the running one).
    Cancel {
        /// Item id (q12).
        id: String,
        /// Why (an admin cancelling another's item).
        #[arg(long, default_value = "")]
        reason: String,
    },
    /// Move a queued item to another place (0 = the front). admin.
    Move {
        /// Item id.
        id: String,
        /// New place among the queued items.
        position: u32,
    },
    /// Stop starting items on a rig. admin.
    Pause {
        /// The rig.
        rig: String,
        /// Why.
        #[arg(long, default_value = "")]
        reason: String,
    },
    /// Start items on a paused rig again. admin.
    Resume {
        /// The rig.
        rig: String,
    },
}

fn state_name(s: i32) -> &'static str {
    match proto::QueueItemState::try_from(s) {
        Ok(proto::QueueItemState::Queued) => "queued",
        Ok(proto::QueueItemState::Running) => "running",
        Ok(proto::QueueItemState::Done) => "done",
        Ok(proto::QueueItemState::Failed) => "failed",
        Ok(proto::QueueItemState::Cancelled) => "cancelled",
        Ok(proto::QueueItemState::Interrupted) => "interrupted",
        _ => "-",
    }
}

fn line(i: &proto::QueueItem) -> String {
    let mut s = format!(
        "{:<6} {:<11} {:<12} {:<14} {:<20} {:>7}/{:<7} {}",
        i.item_id,
        state_name(i.state),
        i.owner,
        i.rig_ids.join(","),
        rfc3339_ms(i.submitted_unix_ms),
        i.done_steps,
        i.total_steps,
        i.label
    );
    if i.position > 0 {
        s.push_str(&format!("  (position {})", i.position));
    }
    if !i.recording_id.is_empty() {
        s.push_str(&format!("  recording {}", i.recording_id));
    }
    if !i.error.is_empty() {
        s.push_str(&format!("  — {}", i.error));
    }
    s
}

fn results(i: &proto::QueueItem) -> String {
    let mut out = Vec::new();
    for r in &i.results {
        let mut s = format!("  phase {} {:<14} steps {}", r.index, r.label, r.steps);
        if let Some(t) = &r.train {
            s.push_str(&format!("  train NMSE {:?}  λ {:e}", t.train_nmse, t.lambda));
        }
        if let Some(n) = r.nmse {
            s.push_str(&format!("  NMSE {n:.6}"));
        }
        out.push(s);
    }
    out.join("\n")
}

/// Runs `pamrc queue`.
pub fn run(args: QueueArgs) -> anyhow::Result<()> {
    // A malformed file is refused before any connection.
    let protocol = match &args.command {
        QueueCommand::Submit { file, .. } => Some(pamrc_client::protocol::from_file(file)?),
        _ => None,
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    rt.block_on(async move {
        let client = args.server.connect("pamrc-queue").await?;
        let queue = client.queue();
        match &args.command {
            QueueCommand::Submit { rigs, label, wait, .. } => {
                let rigs: Vec<&str> = rigs.iter().map(String::as_str).collect();
                let item = queue.submit(protocol.unwrap_or_default(), &rigs, label).await?;
                super::print_stdout(&format!(
                    "{} queued on {} at position {}",
                    item.id(),
                    item.item.rig_ids.join(","),
                    item.position
                ))?;
                if *wait {
                    let done = item.wait(Duration::from_secs(365 * 24 * 3600)).await?;
                    super::print_stdout(&line(&done))?;
                    super::print_stdout(&results(&done))?;
                    if done.state != proto::QueueItemState::Done as i32 {
                        anyhow::bail!("{} ended {}: {}", done.item_id, state_name(done.state), done.error);
                    }
                }
            }
            QueueCommand::List { limit, json } => {
                let r = queue
                    .list(proto::ListQueueRequest {
                        limit: *limit,
                        ..Default::default()
                    })
                    .await?;
                for i in &r.items {
                    if *json {
                        super::print_stdout(&serde_json::to_string(&item_json(i))?)?;
                    } else {
                        super::print_stdout(&line(i))?;
                    }
                }
                if !*json {
                    for rig in &r.rigs {
                        let mut s = format!("rig {}: {} queued", rig.rig_id, rig.queued);
                        if !rig.running_item_id.is_empty() {
                            s.push_str(&format!(", running {}", rig.running_item_id));
                        }
                        if rig.paused {
                            s.push_str(&format!(", PAUSED by {}", rig.paused_by));
                        } else if !rig.blocked_by.is_empty() {
                            s.push_str(&format!(", waiting: {}", rig.blocked_by));
                        }
                        super::print_stdout(&s)?;
                    }
                }
            }
            QueueCommand::Get { id } => {
                let i = queue.get(id).await?;
                super::print_stdout(&line(&i))?;
                super::print_stdout(&results(&i))?;
            }
            QueueCommand::Watch { after_seq } => {
                let mut events = queue.watch(*after_seq).await?;
                while let Some(e) = events.next().await {
                    match e?.event {
                        Some(proto::queue_event::Event::Snapshot(s)) => {
                            super::print_stdout(&format!("queue at seq {}: {} items", s.seq, s.items.len()))?;
                            for i in &s.items {
                                super::print_stdout(&line(i))?;
                            }
                        }
                        Some(proto::queue_event::Event::Transition(t)) => super::print_stdout(&format!(
                            "#{} {} {} -> {}{}",
                            t.seq,
                            t.item_id,
                            state_name(t.from),
                            state_name(t.to),
                            if t.reason.is_empty() {
                                String::new()
                            } else {
                                format!(" ({})", t.reason)
                            }
                        ))?,
                        Some(proto::queue_event::Event::Progress(p)) => {
                            super::print_stdout(&format!("{} {}/{} steps", p.item_id, p.done_steps, p.total_steps))?;
                        }
                        Some(proto::queue_event::Event::Rig(r)) => super::print_stdout(&format!(
                            "rig {} {}",
                            r.rig_id,
                            if r.paused { "paused" } else { "resumed" }
                        ))?,
                        Some(proto::queue_event::Event::Reordered(s)) => super::print_stdout(&format!(
                            "reordered: {}",
                            s.items.iter().map(|i| i.item_id.as_str()).collect::<Vec<_>>().join(" ")
                        ))?,
                        None => {}
                    }
                }
            }
            QueueCommand::Cancel { id, reason } => {
                let i = queue.cancel(id, reason).await?;
                super::print_stdout(&format!(
                    "{} {}",
                    i.item_id,
                    if i.state == proto::QueueItemState::Running as i32 {
                        "is being cancelled (its session stops)"
                    } else {
                        "cancelled"
                    }
                ))?;
            }
            QueueCommand::Move { id, position } => {
                let i = queue.move_item(id, *position).await?;
                super::print_stdout(&format!("{} now at position {}", i.item_id, i.position))?;
            }
            QueueCommand::Pause { rig, reason } => {
                queue.pause(rig, reason).await?;
                super::print_stdout(&format!("rig {rig} paused"))?;
            }
            QueueCommand::Resume { rig } => {
                queue.resume(rig).await?;
                super::print_stdout(&format!("rig {rig} resumed"))?;
            }
        }
        anyhow::Ok(())
    })
}

fn item_json(i: &proto::QueueItem) -> serde_json::Value {
    serde_json::json!({
        "item_id": i.item_id,
        "state": state_name(i.state),
        "owner": i.owner,
        "rig_ids": i.rig_ids,
        "label": i.label,
        "position": i.position,
        "submitted_unix_ms": i.submitted_unix_ms,
        "started_unix_ms": i.started_unix_ms,
        "finished_unix_ms": i.finished_unix_ms,
        "session_id": i.session_id,
        "recording_id": i.recording_id,
        "error": i.error,
        "total_steps": i.total_steps,
        "done_steps": i.done_steps,
    })
}
