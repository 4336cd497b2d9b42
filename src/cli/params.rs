//! `pamrc params`: prints the twin's parameters as JSON (the defaults, or a file's values
//! merged over them), a template for `--params`.

use std::path::PathBuf;

use pamrc_core::pam::PamParams;

/// Arguments of `pamrc params`.
#[derive(Debug, clap::Args)]
pub struct ParamsArgs {
    /// A parameters file to check and show merged over the defaults.
    #[arg(long)]
    params: Option<PathBuf>,
}

/// Prints the parameters.
pub fn run(args: ParamsArgs) -> anyhow::Result<()> {
    let params = match &args.params {
        Some(path) => PamParams::from_json_file(path)?,
        None => PamParams::default(),
    };
    super::print_stdout(&serde_json::to_string_pretty(&params)?)
}
