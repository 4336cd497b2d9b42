//! `--config FILE` for a subcommand: a TOML file whose keys are the subcommand's long flags
//! (`sim-seed = 3` for `--sim-seed 3`), flags given on the command line override the
//! file's. The keys come from the subcommand's clap definition itself, so a flag added to
//! the subcommand is a key at once, with the same parsing and checks.
//!
//! Values: strings, numbers and booleans as the flag takes them; an array for a repeatable
//! flag (`zenoh-connect = ["tls/a:7447", "tls/b:7447"]`); a switch (`--gossip`) is
//! `gossip = true`. A list on the command line replaces the file's list. Relative paths are
//! relative to the working directory, as on the command line.

use std::ffi::OsString;
use std::path::Path;

use anyhow::{bail, Context as _};
use clap::parser::ValueSource;
use clap::{ArgAction, ArgMatches, Args, Command, FromArgMatches};

/// The key that names the file itself: not allowed inside it.
const CONFIG_KEY: &str = "config";

/// `T` (a subcommand's arguments) from the command line `given` over the keys of `file`.
pub fn merge<T: Args + FromArgMatches>(name: &'static str, given: &ArgMatches, file: &Path) -> anyhow::Result<T> {
    let command = T::augment_args(Command::new(name).no_binary_name(true));
    let text = std::fs::read_to_string(file).with_context(|| format!("cannot read {}", file.display()))?;
    let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
        anyhow::anyhow!("{} is not valid TOML{}", file.display(), toml_error_line(&text, &e))
    })?;
    let argv = argv(&command, given, &table, file)?;
    let matches = command.try_get_matches_from(argv).map_err(|e| {
        let text = e.to_string();
        let first = text.lines().next().unwrap_or_default();
        anyhow::anyhow!("{}: {}", file.display(), first.trim_start_matches("error: "))
    })?;
    T::from_arg_matches(&matches).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))
}

/// The keys of `command`: its long flags, sorted.
pub fn keys(command: &Command) -> Vec<String> {
    let mut keys: Vec<String> = command
        .get_arguments()
        .filter_map(|a| a.get_long())
        .filter(|l| *l != CONFIG_KEY && *l != "help" && *l != "version")
        .map(str::to_string)
        .collect();
    keys.sort();
    keys
}

fn scalar(key: &str, value: &toml::Value, file: &Path) -> anyhow::Result<String> {
    Ok(match value {
        toml::Value::String(s) => s.clone(),
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(f) => f.to_string(),
        toml::Value::Boolean(b) => b.to_string(),
        toml::Value::Datetime(d) => d.to_string(),
        toml::Value::Array(_) | toml::Value::Table(_) => bail!(
            "{}: key `{key}` takes a single value (a string, number or boolean), not {}",
            file.display(),
            value.type_str()
        ),
    })
}

/// The tokens that give `arg` the `values` (one per occurrence).
fn tokens(arg: &clap::Arg, long: &str, values: &[String], out: &mut Vec<OsString>) {
    match arg.get_action() {
        ArgAction::SetTrue | ArgAction::SetFalse => {
            let on = matches!(arg.get_action(), ArgAction::SetTrue);
            if values.iter().any(|v| v == if on { "true" } else { "false" }) {
                out.push(format!("--{long}").into());
            }
        }
        ArgAction::Count => {
            let n: usize = values.first().and_then(|v| v.parse().ok()).unwrap_or(0);
            out.extend(std::iter::repeat_n(OsString::from(format!("--{long}")), n));
        }
        _ => out.extend(values.iter().map(|v| OsString::from(format!("--{long}={v}")))),
    }
}

/// Command-line tokens for `command`: the file's keys the command line left out, then
/// every flag the command line gave, so that the command line wins.
fn argv(command: &Command, given: &ArgMatches, table: &toml::Table, file: &Path) -> anyhow::Result<Vec<OsString>> {
    let from_cli = |id: &str| {
        given.try_contains_id(id).unwrap_or(false) && given.value_source(id) == Some(ValueSource::CommandLine)
    };
    let mut out = Vec::new();
    for (key, value) in table {
        if key == CONFIG_KEY {
            bail!(
                "{}: key `config` names a configuration file; it cannot be set inside one",
                file.display()
            );
        }
        let Some(arg) = command.get_arguments().find(|a| a.get_long() == Some(key.as_str())) else {
            let hint = command
                .get_arguments()
                .filter_map(|a| a.get_long())
                .find(|l| *l == key.replace('_', "-"))
                .map(|l| format!(" (did you mean `{l}`?)"))
                .unwrap_or_default();
            bail!(
                "{}: unknown key `{key}`{hint}; the keys are the long flags of this command: {}",
                file.display(),
                keys(command).join(", ")
            );
        };
        if from_cli(arg.get_id().as_str()) {
            continue;
        }
        let repeatable = matches!(arg.get_action(), ArgAction::Append);
        let values = match value {
            toml::Value::Array(items) if repeatable => items
                .iter()
                .map(|v| scalar(key, v, file))
                .collect::<anyhow::Result<Vec<_>>>()?,
            toml::Value::Array(_) => bail!(
                "{}: key `{key}` takes one value, not an array (only repeatable flags take arrays)",
                file.display()
            ),
            v => vec![scalar(key, v, file)?],
        };
        tokens(arg, key, &values, &mut out);
    }
    for arg in command.get_arguments() {
        let id = arg.get_id().as_str();
        if !from_cli(id) {
            continue;
        }
        let Some(long) = arg.get_long() else {
            // A positional argument: given as is.
            out.extend(given.get_raw(id).into_iter().flatten().map(OsString::from));
            continue;
        };
        let values: Vec<String> = match arg.get_action() {
            ArgAction::SetTrue => vec![given.get_flag(id).to_string()],
            ArgAction::SetFalse => vec![(!given.get_flag(id)).to_string()],
            ArgAction::Count => vec![given.get_count(id).to_string()],
            _ => given
                .get_raw(id)
                .into_iter()
                .flatten()
                .map(|v| v.to_string_lossy().into_owned())
                .collect(),
        };
        tokens(arg, long, &values, &mut out);
    }
    Ok(out)
}

/// A TOML parse error on one line (`toml`'s own rendering spans several, with a caret
/// under the source): where it is, line and column counted from 1, and what is wrong.
fn toml_error_line(text: &str, e: &toml::de::Error) -> String {
    let message = e.message().split_whitespace().collect::<Vec<_>>().join(" ");
    match e.span() {
        Some(span) => {
            let before = text.get(..span.start).unwrap_or(text);
            let line = before.matches('\n').count() + 1;
            let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
            format!(" at line {line}, column {column}: {message}")
        }
        None => format!(": {message}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    #[derive(Debug, clap::Parser)]
    struct Demo {
        #[arg(long, default_value_t = 1)]
        count: u32,
        #[arg(long, default_value = "a")]
        name: String,
        #[arg(long)]
        item: Vec<String>,
        #[arg(long)]
        on: bool,
        #[arg(long)]
        config: Option<PathBuf>,
    }

    fn run(cli: &[&str], toml_text: &str) -> anyhow::Result<Demo> {
        let dir = tempfile::tempdir()?;
        let file = dir.path().join("c.toml");
        std::fs::write(&file, toml_text)?;
        let command = Demo::augment_args(Command::new("demo").no_binary_name(true));
        let given = command.try_get_matches_from(cli)?;
        merge::<Demo>("demo", &given, &file)
    }

    #[test]
    fn the_file_sets_and_flags_override() {
        let d = run(&[], "count = 5\nname = \"file\"\nitem = [\"x\", \"y\"]\non = true").unwrap();
        assert_eq!((d.count, d.name.as_str(), d.item.len(), d.on), (5, "file", 2, true));
        let d = run(&["--count", "9", "--item", "z"], "count = 5\nitem = [\"x\", \"y\"]").unwrap();
        assert_eq!(d.count, 9, "the flag wins");
        assert_eq!(
            d.item,
            vec!["z".to_string()],
            "a list on the command line replaces the file's"
        );
        let d = run(&["--on"], "").unwrap();
        assert!(d.on);
        assert_eq!(d.name, "a", "defaults stay");
    }

    #[test]
    fn bad_keys_and_values_are_named() {
        let e = run(&[], "colour = 1").unwrap_err().to_string();
        assert!(
            e.contains("unknown key `colour`") && e.contains("count, item, name, on"),
            "{e}"
        );
        let e = run(&[], "count = \"many\"").unwrap_err().to_string();
        assert!(e.contains("many") && e.contains("--count"), "{e}");
        let e = run(&[], "name = [\"a\", \"b\"]").unwrap_err().to_string();
        assert!(e.contains("`name` takes one value"), "{e}");
        let e = run(&[], "config = \"x.toml\"").unwrap_err().to_string();
        assert!(e.contains("cannot be set inside"), "{e}");
        let e = run(&[], "count = ").unwrap_err().to_string();
        assert!(e.contains("not valid TOML"), "{e}");
        let e = run(&[], "item = [[1]]").unwrap_err().to_string();
        assert!(e.contains("single value"), "{e}");
    }
}
