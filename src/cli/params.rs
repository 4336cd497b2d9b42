//! `pamrc params`: prints the twin's parameters as JSON (the default set, a named set, or a
//! file's values laid over a set), a template for `--params`; `--list` shows the named sets.

use pamrc_core::pam::{sets, PamParams};

/// Arguments of `pamrc params`.
#[derive(Debug, clap::Args)]
pub struct ParamsArgs {
    /// A named set (`paper-v1`, `paper-v2`) or a parameters file to check and show.
    #[arg(long)]
    params: Option<String>,
    /// List the named parameter sets with their content hashes.
    #[arg(long, conflicts_with = "params")]
    list: bool,
}

/// Prints the parameters.
pub fn run(args: ParamsArgs) -> anyhow::Result<()> {
    if args.list {
        let mut lines = Vec::new();
        for s in sets::SETS {
            let hash = sets::content_hash(&(s.params)());
            let default = if s.name == sets::DEFAULT_SET { " (default)" } else { "" };
            lines.push(format!("{}{default}\tsha256 {hash}\n\t{}", s.name, s.description));
        }
        return super::print_stdout(&lines.join("\n"));
    }
    let params = match &args.params {
        Some(spec) => PamParams::load(spec)?,
        None => PamParams::default(),
    };
    super::print_stdout(&serde_json::to_string_pretty(&params)?)
}
