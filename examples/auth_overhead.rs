//! What authentication and TLS cost per call: `StepRig` latency through four `pamrc serve
//! --sim 1` processes in the same run — plaintext without keys (single-user), plaintext
//! with an API key, TLS without keys, TLS with a key — measured in interleaved blocks so
//! that drift of the machine hits all four alike. Prints p50 / p99 per setup and the
//! ratios to the plaintext single-user server.
//!
//! ```sh
//! cargo build --release && cargo run --release --example auth_overhead -- [--steps 2000] [--rounds 5]
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use pamrc_client::{Client, ClientConfig};

mod common;
use common::{binary, Guard};

/// `pamrc serve --sim 1` on `data` with `extra`; its `host:port`.
fn serve(data: &Path, extra: &[&str]) -> (Guard, String) {
    common::serve(data, &[&["--sim", "1"], extra].concat())
}

fn add_key(data: &Path) -> String {
    let out = Command::new(binary())
        .args([
            "keys",
            "add",
            "bench",
            "--role",
            "operator",
            "--data-dir",
            data.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap().trim().to_string()
}

/// A CA and a server certificate for 127.0.0.1 it signed: (ca, cert, key) PEM.
fn certs() -> (String, String, String) {
    use rcgen::{BasicConstraints, CertificateParams, IsCa, Issuer, KeyPair};
    let ca_key = KeyPair::generate().unwrap();
    let mut ca = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    let ca_pem = ca.self_signed(&ca_key).unwrap().pem();
    let issuer = Issuer::new(ca, ca_key);
    let key = KeyPair::generate().unwrap();
    let cert = CertificateParams::new(vec!["127.0.0.1".to_string()])
        .unwrap()
        .signed_by(&key, &issuer)
        .unwrap();
    (ca_pem, cert.pem(), key.serialize_pem())
}

fn pct(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

async fn block(client: &Client, steps: u64, out: &mut Vec<f64>) {
    for i in 0..steps {
        let s = Instant::now();
        let u = 0.3 + 0.1 * ((i % 12) as f64 / 12.0 * std::f64::consts::TAU).sin();
        client.step_rig("sim-0", u, None).await.unwrap();
        out.push(s.elapsed().as_secs_f64() * 1e6);
    }
}

#[tokio::main]
async fn main() {
    if common::help("usage: cargo build --release && cargo run --release --example auth_overhead -- [--steps 2000] [--rounds 5]\n\nWhat it measures and how: the header of examples/auth_overhead.rs (and benches/README.md).") {
        return;
    }
    let arg = |name: &str, default: u64| {
        std::env::args()
            .skip_while(|a| a != name)
            .nth(1)
            .map_or(default, |s| s.parse().unwrap())
    };
    let (steps, rounds) = (arg("--steps", 2000), arg("--rounds", 5));
    let tmp = tempfile::tempdir().unwrap();
    let dir = |n: &str| {
        let d = tmp.path().join(n);
        std::fs::create_dir_all(&d).unwrap();
        d
    };
    let (ca, cert, key) = certs();
    let (cert_f, key_f) = (tmp.path().join("cert.pem"), tmp.path().join("key.pem"));
    std::fs::write(&cert_f, cert).unwrap();
    std::fs::write(&key_f, key).unwrap();
    let tls: [&str; 4] = [
        "--tls-cert",
        cert_f.to_str().unwrap(),
        "--tls-key",
        key_f.to_str().unwrap(),
    ];
    let (d_plain, d_key, d_tls, d_tls_key) = (dir("plain"), dir("key"), dir("tls"), dir("tls-key"));
    let (key_a, key_b) = (add_key(&d_key), add_key(&d_tls_key));
    let servers = [
        ("plaintext, no key (single-user)", serve(&d_plain, &[]), None, false),
        ("plaintext, API key", serve(&d_key, &[]), Some(key_a), false),
        ("TLS, no key (single-user)", serve(&d_tls, &tls), None, true),
        ("TLS, API key", serve(&d_tls_key, &tls), Some(key_b), true),
    ];
    let mut clients = Vec::new();
    for (label, (_, addr), key, tls) in &servers {
        let mut c = ClientConfig::new(&if *tls {
            format!("https://{addr}")
        } else {
            format!("http://{addr}")
        })
        .without_env()
        .client_id("bench");
        c.api_key = key.clone();
        if *tls {
            c.ca_pem = Some(ca.clone().into_bytes());
        }
        let client = Client::connect_with(c).await.unwrap();
        client.acquire("sim-0", 600_000).await.unwrap();
        let mut warm = Vec::new();
        block(&client, 300, &mut warm).await;
        clients.push((*label, client, Vec::new()));
    }
    for _ in 0..rounds {
        for (_, client, lat) in clients.iter_mut() {
            block(client, steps, lat).await;
        }
    }
    println!(
        "StepRig, {rounds} interleaved rounds of {steps} steps per setup, embedded rig (--sim 1)\n\n| setup | p50 µs | p99 µs | p50 vs single-user plaintext | p99 vs it |\n|---|---|---|---|---|"
    );
    let mut base = None;
    for (label, _, lat) in clients.iter_mut() {
        let (p50, p99) = (pct(lat, 0.5), pct(lat, 0.99));
        let (b50, b99) = *base.get_or_insert((p50, p99));
        println!(
            "| {label} | {p50:.0} | {p99:.0} | {:+.1} % | {:+.1} % |",
            (p50 / b50 - 1.0) * 100.0,
            (p99 / b99 - 1.0) * 100.0
        );
    }
    drop(servers);
}
