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

// ---- Inside pamrc-server: four layers of modules, one direction ----------------------------
//
// The server crate is one crate of four layers (`base` < `state` < `domain` < `edge`,
// ARCHITECTURE.md): these tests read every `use crate::…` / `crate::…` path and `super::…`
// chain of every file (comments stripped) and fail on a path that points up a layer, on a
// circle between the top-level modules of one layer, and on an `impl` of a tonic service
// trait outside `edge/grpc`.

/// The layers of `pamrc-server`, bottom first: a file may use its own layer and those below.
const SERVER_LAYERS: &[&str] = &["base", "state", "domain", "edge"];

/// One `crate::` path a file uses: its line, and the module path it names.
#[derive(Debug, Clone)]
struct Import {
    line: usize,
    target: Vec<String>,
}

/// The module path of a source file (`domain/sessions/mod.rs` → `domain::sessions`,
/// `domain/rigs.rs` → `domain::rigs`, `lib.rs` → the crate root).
fn module_of(rel: &std::path::Path) -> Vec<String> {
    let mut parts: Vec<String> = rel.iter().map(|p| p.to_string_lossy().into_owned()).collect();
    if let Some(last) = parts.pop() {
        let stem = last.trim_end_matches(".rs").to_string();
        if stem != "mod" && stem != "lib" {
            parts.push(stem);
        }
    }
    parts
}

/// `src` without `//` comments (doc comments included: a doc link is not an import) and
/// without the contents of string literals.
fn code_only(src: &str) -> String {
    let mut out = String::with_capacity(src.len());
    for line in src.lines() {
        let mut in_str = false;
        let mut prev = '\0';
        let mut kept = String::new();
        let chars: Vec<char> = line.chars().collect();
        let mut i = 0;
        while i < chars.len() {
            let c = chars[i];
            if !in_str && c == '/' && chars.get(i + 1) == Some(&'/') {
                break;
            }
            if c == '"' && prev != '\\' {
                in_str = !in_str;
                kept.push(c);
            } else if !in_str {
                kept.push(c);
            }
            prev = c;
            i += 1;
        }
        out.push_str(&kept);
        out.push('\n');
    }
    out
}

/// The paths of a use tree (`a::{b, c::{d, e}}` → `a::b`, `a::c::d`, `a::c::e`), each as
/// its segments; `self` and globs add nothing.
fn expand_tree(tree: &str, prefix: &[String], out: &mut Vec<Vec<String>>) {
    let tree = tree.trim();
    if let Some(open) = tree.find('{') {
        let mut head: Vec<String> = prefix.to_vec();
        head.extend(
            tree[..open]
                .split("::")
                .map(str::trim)
                .filter(|s| !s.is_empty())
                .map(str::to_string),
        );
        let inner = &tree[open + 1..tree.rfind('}').unwrap_or(tree.len())];
        let (mut depth, mut start) = (0usize, 0usize);
        for (i, c) in inner.char_indices() {
            match c {
                '{' => depth += 1,
                '}' => depth = depth.saturating_sub(1),
                ',' if depth == 0 => {
                    expand_tree(&inner[start..i], &head, out);
                    start = i + 1;
                }
                _ => {}
            }
        }
        expand_tree(&inner[start..], &head, out);
        return;
    }
    let first = tree.split_whitespace().next().unwrap_or("");
    let mut path: Vec<String> = prefix.to_vec();
    path.extend(
        first
            .split("::")
            .filter(|s| !s.is_empty() && *s != "self" && *s != "*")
            .map(str::to_string),
    );
    if path.len() > prefix.len() || !prefix.is_empty() {
        out.push(path);
    }
}

/// Every module path `src` (the file of module `me`) names through `crate::` or `super::`,
/// with `crate::{a, b::{c, d}}` trees expanded. (A `super::` inside an inline `mod tests`
/// is read as the file's: close enough, tests sit in the file's own layer.)
fn imports_of(src: &str, me: &[String]) -> Vec<Import> {
    let code = code_only(src);
    let start_re = regex::Regex::new(r"(?-u:\b)(crate|super)((?:::super)*)::").expect("a valid pattern");
    let mut out = Vec::new();
    {
        let line_of = |at: usize| code[..at].matches('\n').count();
        for m in start_re.captures_iter(&code) {
            let n = line_of(m.get(0).map_or(0, |x| x.start()));
            let base: Vec<String> = if &m[1] == "crate" {
                Vec::new()
            } else {
                // `super` of module `me`: its parent; each further `::super` one more up.
                let ups = 1 + m[2].matches("super").count();
                let mut b = me.to_vec();
                for _ in 0..ups {
                    b.pop();
                }
                b
            };
            let rest = &code[m.get(0).map_or(0, |x| x.end())..];
            // The path (or tree) that follows: up to the brace that closes a tree, else to
            // the first character that cannot be in a path.
            let tree: String = if rest.starts_with('{') {
                let mut depth = 0usize;
                let mut end = rest.len();
                for (i, c) in rest.char_indices() {
                    match c {
                        '{' => depth += 1,
                        '}' => {
                            depth -= 1;
                            if depth == 0 {
                                end = i + 1;
                                break;
                            }
                        }
                        _ => {}
                    }
                }
                rest[..end].to_string()
            } else {
                rest.chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_' || *c == ':')
                    .collect()
            };
            let mut paths = Vec::new();
            expand_tree(&tree, &[], &mut paths);
            for p in paths {
                let mut target = base.clone();
                target.extend(p);
                out.push(Import { line: n + 1, target });
            }
        }
    }
    out
}

/// Every `.rs` file of `pamrc-server/src`: its path from `src`, and its text.
fn server_sources() -> Vec<(std::path::PathBuf, String)> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("crates/pamrc-server/src");
    let mut out = Vec::new();
    let mut dirs = vec![root.clone()];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).expect("the server's sources") {
            let p = e.expect("a directory entry").path();
            if p.is_dir() {
                dirs.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                let text = std::fs::read_to_string(&p).expect("a source file");
                out.push((p.strip_prefix(&root).expect("under src").to_path_buf(), text));
            }
        }
    }
    out.sort();
    out
}

/// What breaks the server's layering in `files` (path from `src`, text), each with where
/// and why; empty when it holds.
fn layering_violations(files: &[(std::path::PathBuf, String)]) -> Vec<String> {
    let layer_of = |m: &[String]| m.first().and_then(|l| SERVER_LAYERS.iter().position(|x| x == l));
    let impl_re = regex::Regex::new(r"impl[ \t]+(?:[A-Za-z0-9_:]+::)?[a-z_]+_server::[A-Z][A-Za-z0-9_]*[ \t]+for")
        .expect("a valid pattern");
    let mut out = Vec::new();
    // (layer, module) -> modules of the same layer it uses, with one place each.
    let mut graph: std::collections::BTreeMap<(String, String), std::collections::BTreeMap<String, String>> =
        Default::default();
    for (rel, text) in files {
        let me = module_of(rel);
        let Some(my_layer) = layer_of(&me) else {
            // lib.rs: the composition root, may use every layer.
            continue;
        };
        for imp in imports_of(text, &me) {
            let Some(their_layer) = layer_of(&imp.target) else {
                // `crate::SomeItem`: an item of lib.rs, the composition above every layer.
                if !imp.target.is_empty() {
                    out.push(format!(
                        "{}:{}: `crate::{}` reaches the crate root (lib.rs, the composition above every layer) from layer `{}`",
                        rel.display(),
                        imp.line,
                        imp.target.join("::"),
                        SERVER_LAYERS[my_layer]
                    ));
                }
                continue;
            };
            if their_layer > my_layer {
                out.push(format!(
                    "{}:{}: `crate::{}` is an upward import: layer `{}` may use only {:?}",
                    rel.display(),
                    imp.line,
                    imp.target.join("::"),
                    SERVER_LAYERS[my_layer],
                    &SERVER_LAYERS[..=my_layer]
                ));
            } else if their_layer == my_layer && me.len() >= 2 && imp.target.len() >= 2 && imp.target[1] != me[1] {
                graph
                    .entry((me[0].clone(), me[1].clone()))
                    .or_default()
                    .entry(imp.target[1].clone())
                    .or_insert_with(|| format!("{}:{}", rel.display(), imp.line));
            }
        }
        if !rel.starts_with("edge/grpc") && text.contains("_server::") {
            for (n, line) in code_only(text).lines().enumerate() {
                if impl_re.is_match(line) {
                    out.push(format!(
                        "{}:{}: a tonic service trait is implemented outside edge/grpc: `{}`",
                        rel.display(),
                        n + 1,
                        line.trim()
                    ));
                }
            }
        }
    }
    // A circle between the modules of one layer: depth-first search for a back edge.
    fn visit(
        node: &(String, String),
        graph: &std::collections::BTreeMap<(String, String), std::collections::BTreeMap<String, String>>,
        stack: &mut Vec<(String, String)>,
        done: &mut BTreeSet<(String, String)>,
        out: &mut Vec<String>,
    ) {
        if done.contains(node) {
            return;
        }
        if let Some(i) = stack.iter().position(|n| n == node) {
            let circle: Vec<String> = stack[i..]
                .iter()
                .chain([node])
                .map(|(l, m)| format!("{l}::{m}"))
                .collect();
            let places: Vec<String> = stack[i..]
                .iter()
                .zip(stack[i + 1..].iter().chain([node]))
                .map(|(a, b)| graph[a][&b.1].clone())
                .collect();
            out.push(format!(
                "a circle of imports: {} (at {})",
                circle.join(" -> "),
                places.join(", ")
            ));
            return;
        }
        stack.push(node.clone());
        if let Some(next) = graph.get(node) {
            for m in next.keys() {
                visit(&(node.0.clone(), m.clone()), graph, stack, done, out);
            }
        }
        stack.pop();
        done.insert(node.clone());
    }
    let mut done = BTreeSet::new();
    for node in graph.keys() {
        visit(node, &graph, &mut Vec::new(), &mut done, &mut out);
    }
    out
}

#[test]
fn the_server_s_layers_import_downward_only_and_its_modules_in_one_direction() {
    let files = server_sources();
    assert!(files.len() > 40, "read only {} files of the server", files.len());
    for layer in SERVER_LAYERS {
        assert!(
            files.iter().any(|(p, _)| p.starts_with(layer)),
            "no module of layer `{layer}` under crates/pamrc-server/src/{layer}"
        );
    }
    let v = layering_violations(&files);
    assert!(
        v.is_empty(),
        "the server's layering (ARCHITECTURE.md, \"pamrc-server\") is broken:\n{}",
        v.join("\n")
    );
}

/// The checker itself can fail: an upward import, a circle, a stray service impl and a
/// `super::` chain out of a layer are each found, and a downward import is not.
#[test]
fn the_layering_check_sees_what_it_must() {
    let f = |p: &str, t: &str| (std::path::PathBuf::from(p), t.to_string());
    let files = vec![
        f(
            "base/limits.rs",
            "use crate::edge::grpc::Api; // upward\nuse crate::base::error::ApiError;\n",
        ),
        f(
            "domain/a.rs",
            "use crate::domain::b::X;\nuse crate::{state::jobs, base::{clock, error::ApiError}};\n",
        ),
        f(
            "domain/b.rs",
            "use crate::{\n    base::clock,\n    domain::{a::Y},\n};\n",
        ),
        f("domain/c.rs", "impl pamrc_proto::v1::rigs_server::Rigs for Api {}\n"),
        f("state/store/mod.rs", "use super::super::domain::app::App;\n"),
        f(
            "edge/grpc/rigs.rs",
            "use crate::domain::App; impl rigs_server::Rigs for Api {}\n",
        ),
        f(
            "domain/d.rs",
            "/// [`crate::edge::grpc`] in a doc comment\nlet s = \"crate::edge::x\";\n",
        ),
        f("state/jobs.rs", "let d = crate::SHUTDOWN_DRAIN;\n"),
    ];
    let v = layering_violations(&files);
    let has = |needle: &str| v.iter().any(|x| x.contains(needle));
    assert!(
        has("base/limits.rs:1: `crate::edge::grpc::Api` is an upward import"),
        "{v:#?}"
    );
    assert!(
        has("a circle of imports: domain::a -> domain::b -> domain::a"),
        "{v:#?}"
    );
    assert!(
        has("domain/c.rs:1: a tonic service trait is implemented outside edge/grpc"),
        "{v:#?}"
    );
    assert!(
        has("state/store/mod.rs:1: `crate::domain::app::App` is an upward import"),
        "{v:#?}"
    );
    assert!(
        has("state/jobs.rs:1: `crate::SHUTDOWN_DRAIN` reaches the crate root"),
        "{v:#?}"
    );
    assert!(
        !v.iter().any(|x| x.starts_with("edge/") || x.starts_with("domain/d.rs")),
        "{v:#?}"
    );
    assert_eq!(v.len(), 5, "{v:#?}");
}
