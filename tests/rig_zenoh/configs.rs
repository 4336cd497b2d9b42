//! Every zenoh configuration under `deploy/` parses with zenoh's own `Config`.

#[test]
fn deploy_zenoh_configs_parse_with_zenoh() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy");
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
    assert_eq!(parsed, ["zenoh-lab-router.json5", "zenoh-two-sites.json5"]);
}
