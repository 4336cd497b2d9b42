//! Every zenoh configuration under `deploy/` parses with zenoh's own `Config`; the lab
//! profile is TLS-only with mutual TLS, and its access control is exactly the block
//! `pamrc_rig::acl` generates for its nodes (the one `pamrc certs acl` prints).

use pamrc_rig::acl::LabAcl;
use serde_json::Value;

fn deploy(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("deploy")
        .join(name)
}

#[test]
fn deploy_zenoh_configs_parse_with_zenoh() {
    let dir = deploy("");
    let mut parsed = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        if name.starts_with("zenoh-") && name.ends_with(".json5") {
            let config = pamrc_rig::session::config_from_file(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
            let mode = config.get_json("mode").unwrap();
            assert!(mode.contains("router"), "{name}: mode {mode}");
            assert_eq!(
                config.get_json("scouting/multicast/enabled").unwrap(),
                "false",
                "{name}"
            );
            parsed.push(name);
        }
    }
    parsed.sort();
    assert_eq!(
        parsed,
        [
            "zenoh-lab-router.json5",
            "zenoh-lab-secure-router.json5",
            "zenoh-two-sites.json5"
        ]
    );
}

/// `v` with every array of objects sorted by `id`, so that order does not matter.
fn by_id(v: &Value) -> Value {
    match v {
        Value::Array(a) => {
            let mut items: Vec<Value> = a.iter().map(by_id).collect();
            if items.iter().all(|i| i.get("id").is_some()) {
                items.sort_by_key(|i| i["id"].to_string());
            }
            Value::Array(items)
        }
        Value::Object(o) => Value::Object(o.iter().map(|(k, v)| (k.clone(), by_id(v))).collect()),
        other => other.clone(),
    }
}

#[test]
fn the_lab_profile_is_mutual_tls_with_the_generated_access_control() {
    let config = pamrc_rig::session::config_from_file(&deploy("zenoh-lab-secure-router.json5")).unwrap();
    let listen: Value = serde_json::from_str(&config.get_json("listen/endpoints").unwrap()).unwrap();
    let endpoints: Vec<&str> = listen.as_array().unwrap().iter().map(|e| e.as_str().unwrap()).collect();
    assert!(
        !endpoints.is_empty() && endpoints.iter().all(|e| e.starts_with("tls/")),
        "{endpoints:?}"
    );
    assert_eq!(config.get_json("transport/link/tls/enable_mtls").unwrap(), "true");
    assert!(config
        .get_json("transport/link/tls/root_ca_certificate")
        .unwrap()
        .contains("pki/ca.crt"));
    // Reading the block back through zenoh fills in its defaults on both sides alike.
    let shipped: Value = serde_json::from_str(&config.get_json("access_control").unwrap()).unwrap();
    let lab = LabAcl {
        prefix: "pamrc".into(),
        rigs: vec!["rig-a".into(), "rig-b".into()],
        servers: vec!["lab-server".into()],
        observers: vec!["dashboard".into()],
    };
    let mut generated = zenoh::Config::default();
    generated
        .insert_json5("access_control", &lab.access_control().unwrap().to_string())
        .unwrap();
    let generated: Value = serde_json::from_str(&generated.get_json("access_control").unwrap()).unwrap();
    assert_eq!(
        by_id(&shipped),
        by_id(&generated),
        "deploy/zenoh-lab-secure-router.json5's access_control is not what pamrc certs acl generates"
    );
}
