//! `pamrc book`: bookings of a `pamrc serve` server: book a rig or a pool for a window,
//! list them, cancel one, and (admins) approve or reject a pending one.

use std::time::{SystemTime, UNIX_EPOCH};

use super::net::rfc3339_ms;
use anyhow::Context;
use pamrc_client::proto;

/// Arguments of `pamrc book`.
#[derive(Debug, clap::Args)]
pub struct BookArgs {
    #[command(subcommand)]
    command: BookCommand,
    #[command(flatten)]
    server: super::net::ServerArgs,
}

#[derive(Debug, clap::Subcommand)]
enum BookCommand {
    /// Book a rig or a pool (pool:NAME, every rig of it) for a window; prints the booking.
    Add {
        /// A rig id or pool:NAME.
        target: String,
        /// Start: an RFC 3339 UTC time (2026-12-29T14:00:00Z) or +DURATION from now (+10m).
        #[arg(long, value_name = "TIME")]
        from: String,
        /// End: a time as --from, or give --for.
        #[arg(long, value_name = "TIME", conflicts_with = "duration")]
        to: Option<String>,
        /// Length of the window (2h, 90m).
        #[arg(long = "for", value_name = "DURATION")]
        duration: Option<String>,
        /// A note (e.g. the class).
        #[arg(long, default_value = "")]
        note: String,
    },
    /// Bookings from a week ago to the server's horizon, and its rules.
    List {
        /// Also cancelled and rejected ones.
        #[arg(long)]
        all: bool,
        /// Only this rig's.
        #[arg(long, value_name = "RIG", default_value = "")]
        rig: String,
    },
    /// Cancel a booking (yours; an admin any, with --reason).
    Cancel {
        /// Booking id (b3).
        id: String,
        /// Why.
        #[arg(long, default_value = "")]
        reason: String,
    },
    /// Approve a pending booking. admin.
    Approve {
        /// Booking id (b3).
        id: String,
    },
    /// Reject a pending booking, saying why. admin.
    Reject {
        /// Booking id (b3).
        id: String,
        /// Why (the booker reads it).
        #[arg(long)]
        reason: String,
    },
}

fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

/// `+10m` (from now) or an RFC 3339 time, as Unix ms.
fn parse_time(flag: &str, s: &str) -> anyhow::Result<i64> {
    if let Some(rel) = s.strip_prefix('+') {
        let d = humantime::parse_duration(rel)
            .with_context(|| format!("{flag} {s}: not a duration after '+' (like +10m, +2h)"))?;
        return Ok(now_ms() + d.as_millis() as i64);
    }
    let t = humantime::parse_rfc3339_weak(s).with_context(|| {
        format!("{flag} {s}: not an RFC 3339 UTC time (like 2026-12-29T14:00:00Z) nor +DURATION (like +10m)")
    })?;
    Ok(t.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_millis() as i64))
}

fn state_name(s: i32) -> &'static str {
    match proto::BookingState::try_from(s) {
        Ok(proto::BookingState::Pending) => "pending",
        Ok(proto::BookingState::Approved) => "approved",
        Ok(proto::BookingState::Cancelled) => "cancelled",
        Ok(proto::BookingState::Rejected) => "rejected",
        _ => "-",
    }
}

fn line(b: &proto::Booking) -> String {
    format!(
        "{:<5} {:<9} {:<12} {:<16} {} .. {}  rigs {}{}",
        b.booking_id,
        state_name(b.state),
        b.principal,
        b.target,
        rfc3339_ms(b.start_unix_ms),
        rfc3339_ms(b.end_unix_ms),
        b.rig_ids.join(","),
        if b.note.is_empty() {
            String::new()
        } else {
            format!("  \"{}\"", b.note)
        }
    )
}

/// Runs `pamrc book`.
pub fn run(args: BookArgs) -> anyhow::Result<()> {
    // Times are read before any connection: a typo costs no round trip.
    let window = match &args.command {
        BookCommand::Add { from, to, duration, .. } => {
            let start = parse_time("--from", from)?;
            let end = match (to, duration) {
                (Some(to), _) => parse_time("--to", to)?,
                (None, Some(d)) => {
                    let d = humantime::parse_duration(d)
                        .with_context(|| format!("--for {d}: not a duration (like 2h, 90m)"))?;
                    start + d.as_millis() as i64
                }
                (None, None) => anyhow::bail!("give the end of the window: --to TIME or --for DURATION"),
            };
            Some((start, end))
        }
        _ => None,
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    rt.block_on(async move {
        let client = args.server.connect("pamrc-book").await?;
        let bookings = client.bookings();
        let out = match &args.command {
            BookCommand::Add { target, note, .. } => {
                let (start, end) = window.unwrap_or_default();
                line(&bookings.add(target, start, end, note).await?)
            }
            BookCommand::List { all, rig } => {
                let r = bookings
                    .list(proto::ListBookingsRequest {
                        include_closed: *all,
                        rig_id: rig.clone(),
                        ..Default::default()
                    })
                    .await?;
                let mut out = String::new();
                if let Some(rules) = &r.rules {
                    out.push_str(&format!(
                        "rules: {} h per principal per week, {} days ahead, approval {}, warning {} s before\n",
                        rules.max_hours_per_week, rules.horizon_days, rules.approval, rules.warn_before_s
                    ));
                }
                if r.bookings.is_empty() {
                    out.push_str("no bookings");
                }
                out.push_str(&r.bookings.iter().map(line).collect::<Vec<_>>().join("\n"));
                out
            }
            BookCommand::Cancel { id, reason } => line(&bookings.cancel(id, reason).await?),
            BookCommand::Approve { id } => line(&bookings.decide(id, true, "").await?),
            BookCommand::Reject { id, reason } => line(&bookings.decide(id, false, reason).await?),
        };
        super::print_stdout(&out)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_are_rfc3339_or_relative_and_say_what_they_look_like_otherwise() {
        assert_eq!(parse_time("--from", "2026-12-25T14:00:00Z").unwrap(), 1_798_207_200_000);
        let rel = parse_time("--from", "+10m").unwrap() - now_ms();
        assert!((599_000..=600_000).contains(&rel), "{rel}");
        let e = parse_time("--from", "tomorrow").unwrap_err();
        assert!(format!("{e:#}").contains("like 2026-12-29T14:00:00Z"), "{e:#}");
    }
}
