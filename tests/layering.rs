//! The crate graph is the architecture (ARCHITECTURE.md): these tests read each crate's
//! normal-dependency closure with `cargo tree` (features resolved for that crate alone, as a
//! user who depends on it alone gets them) and fail when a layer gains a dependency it must
//! not have.

use std::collections::BTreeSet;
use std::process::Command;

/// Networking, async-runtime, gRPC and columnar crates: none may reach the science.
const NETWORK_AND_COLUMNAR: &[&str] = &[
    "zenoh", "tonic", "tokio", "hyper", "h2", "tower", "mio", "socket2", "quinn", "rustls", "arrow", "parquet", "prost",
];

/// What `cargo tree --offline --locked --prefix none ARGS` prints.
fn cargo_tree(args: &[&str]) -> String {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args(["tree", "--offline", "--locked", "--prefix", "none"])
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cargo runs");
    assert!(
        out.status.success(),
        "cargo tree {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("cargo tree prints UTF-8")
}

/// Names of every package in the normal-dependency closure of `package`.
fn closure(package: &str, extra: &[&str]) -> BTreeSet<String> {
    let mut args = vec!["-e", "normal", "--format", "{p}", "-p", package];
    args.extend_from_slice(extra);
    let text = cargo_tree(&args);
    let names: BTreeSet<String> = text
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .map(str::to_string)
        .collect();
    assert!(
        names.contains(package),
        "cargo tree output lacks {package} itself: {text}"
    );
    names
}

/// The closure's members whose names start with one of `banned` (so `tokio` catches
/// `tokio-util`, `arrow` catches `arrow-array`).
fn offenders(names: &BTreeSet<String>, banned: &[&str]) -> Vec<String> {
    names
        .iter()
        .filter(|n| {
            banned
                .iter()
                .any(|b| n.as_str() == *b || n.starts_with(&format!("{b}-")) || n.starts_with(&format!("{b}_")))
        })
        .cloned()
        .collect()
}

#[test]
fn pamrc_core_has_no_networking_async_grpc_or_columnar_dependency() {
    let names = closure("pamrc-core", &[]);
    assert_eq!(offenders(&names, NETWORK_AND_COLUMNAR), Vec::<String>::new());
}

#[test]
fn pamrc_experiments_has_no_networking_dependency() {
    let names = closure("pamrc-experiments", &[]);
    assert_eq!(offenders(&names, NETWORK_AND_COLUMNAR), Vec::<String>::new());
    assert!(names.contains("pamrc-core"));
}

#[test]
fn pamrc_calibrate_has_no_networking_or_columnar_dependency() {
    let names = closure("pamrc-calibrate", &[]);
    assert_eq!(offenders(&names, NETWORK_AND_COLUMNAR), Vec::<String>::new());
    assert!(names.contains("pamrc-core") && names.contains("argmin"));
}

#[test]
fn pamrc_rig_speaks_zenoh_without_grpc() {
    let names = closure("pamrc-rig", &[]);
    assert!(names.contains("zenoh"), "the rig protocol runs on zenoh");
    let banned = [
        "tonic",
        "hyper",
        "h2",
        "tower",
        "arrow",
        "parquet",
        "pamrc-server",
        "pamrc-client",
    ];
    assert_eq!(offenders(&names, &banned), Vec::<String>::new());
}

#[test]
fn pamrc_proto_without_grpc_is_messages_only() {
    let names = closure("pamrc-proto", &["--no-default-features"]);
    assert!(names.contains("prost"));
    assert_eq!(
        offenders(&names, &["tonic", "hyper", "tokio", "zenoh"]),
        Vec::<String>::new()
    );
}

#[test]
fn pamrc_client_depends_on_the_protos_not_on_the_server() {
    let names = closure("pamrc-client", &[]);
    assert!(names.contains("pamrc-proto") && names.contains("tonic"));
    let banned = [
        "pamrc-server",
        "pamrc-rig",
        "pamrc-core",
        "pamrc-experiments",
        "zenoh",
        "arrow",
        "parquet",
    ];
    assert_eq!(offenders(&names, &banned), Vec::<String>::new());
}

/// The check itself can fail: the server's closure does hold what the science must not.
#[test]
fn the_check_sees_networking_where_it_is() {
    let names = closure("pamrc-server", &[]);
    let found = offenders(&names, NETWORK_AND_COLUMNAR);
    for expected in ["zenoh", "tonic", "tokio", "parquet"] {
        assert!(found.iter().any(|n| n == expected), "{expected} not found in {found:?}");
    }
}

/// `package version` → the feature sets it is built with, from `cargo tree ARGS -f '{p}|{f}'`.
fn features(args: &[&str]) -> std::collections::BTreeMap<String, BTreeSet<String>> {
    let mut all = vec!["--format", "{p}|{f}"];
    all.extend_from_slice(args);
    let mut map = std::collections::BTreeMap::<String, BTreeSet<String>>::new();
    for line in cargo_tree(&all).lines() {
        let Some((pkg, feats)) = line.split_once('|') else {
            continue;
        };
        // `name vX.Y.Z (path)` for workspace members; the name and version identify it.
        let id: String = pkg.split_whitespace().take(2).collect::<Vec<_>>().join(" ");
        let feats = feats.trim_end_matches(" (*)").to_string();
        map.entry(id).or_default().insert(feats);
    }
    map
}

/// The newcomer's path is `cargo run --release -- demo`, then `bash tests/run-all.sh`: every
/// dependency the release build of the binary compiled must be resolved with the same features
/// in the workspace test build (with dev-dependencies), or cargo compiles it, and everything
/// above it (zenoh), a second time. Dev-only packages may be added; none may differ.
#[test]
fn the_test_build_reuses_the_release_builds_dependencies() {
    let build = features(&["-p", "pamrc", "-e", "normal"]);
    let test = features(&["--workspace", "-e", "normal,dev"]);
    let differing: Vec<String> = build
        .iter()
        .filter(|(id, f)| test.get(*id).is_some_and(|t| t != *f))
        .map(|(id, f)| format!("{id}: release {f:?}, tests {:?}", test[id]))
        .collect();
    assert!(
        differing.is_empty(),
        "align these features in the root Cargo.toml (see the regex entries there):\n{}",
        differing.join("\n")
    );
    assert!(build.len() > 100, "cargo tree listed only {} packages", build.len());
}
