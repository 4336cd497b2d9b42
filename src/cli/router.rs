//! `pamrc router`: a zenoh router (zenoh's own router mode, in this process) that links rig
//! agents and controllers on several hosts, or two sites router to router.

use super::logging::LogArgs;
use super::net::ZenohArgs;
use super::rig::Shutdown;
use pamrc_rig::ZenohMode;

/// Arguments of `pamrc router`.
#[derive(Debug, clap::Args)]
pub struct RouterArgs {
    #[command(flatten)]
    zenoh: ZenohArgs,
    #[command(flatten)]
    pub log: LogArgs,
}

/// Runs the router until interrupted.
pub fn run(args: RouterArgs) -> anyhow::Result<()> {
    let shutdown = Shutdown::install()?;
    let session = args.zenoh.open_as(ZenohMode::Router)?;
    eprintln!("pamrc router: running as zenoh router {}", session.zid());
    shutdown.wait(None);
    if let Err(e) = zenoh::Wait::wait(session.close()) {
        tracing::debug!("closing the router session: {e}");
    }
    Ok(())
}
