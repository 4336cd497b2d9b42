//! `pamrc certs`: the lab's certificate authority and the certificates of its nodes, for
//! zenoh's mutual-TLS links and the router's access control (rcgen; no openssl needed).
//!
//! ```text
//! DIR/ca.crt  DIR/ca.key                 pamrc certs init DIR
//! DIR/{role}/{name}.crt  .key            pamrc certs issue DIR NAME --role rig|server|observer|router
//!                                        pamrc certs acl DIR   (the router's access_control)
//! ```
//!
//! Every certificate's common name is `{role}:{name}` ([`pamrc_rig::acl::Role::common_name`]),
//! which is what the router's access control matches. Keys are ECDSA P-256, written with
//! mode 0600; nothing is ever overwritten.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context as _};
use pamrc_rig::acl::{LabAcl, Role};
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair, KeyUsagePurpose,
};
use time::{Duration, OffsetDateTime};

/// Default validity of the CA, days (ten years: a lab CA outlives its certificates).
pub const DEFAULT_CA_DAYS: u32 = 3650;
/// Default validity of a node's certificate, days (about two years; renew by issuing anew).
pub const DEFAULT_CERT_DAYS: u32 = 825;
/// Longest validity accepted, days (fifty years; beyond that a date is surely a typo).
pub const MAX_DAYS: u32 = 50 * 365;
/// A certificate is valid from this long before it was issued, so that a node whose clock
/// is slightly behind accepts it.
const CLOCK_SKEW: Duration = Duration::hours(1);

/// Arguments of `pamrc certs`.
#[derive(Debug, clap::Args)]
pub struct CertsArgs {
    #[command(subcommand)]
    command: CertsCommand,
}

#[derive(Debug, clap::Subcommand)]
enum CertsCommand {
    /// Create the lab CA in DIR (ca.crt, ca.key). Refuses if DIR already holds one.
    Init(InitArgs),
    /// Issue a certificate for NAME in ROLE, signed by DIR's CA (DIR/ROLE/NAME.crt, .key).
    Issue(IssueArgs),
    /// Print the router's `access_control` block for every rig, server and observer
    /// certificate issued in DIR.
    Acl(AclArgs),
}

#[derive(Debug, clap::Args)]
struct InitArgs {
    /// Directory of the lab's certificates (created if missing).
    dir: PathBuf,
    /// Common name of the CA.
    #[arg(long, default_value = "pamrc lab CA")]
    name: String,
    /// Validity of the CA, days.
    #[arg(long, default_value_t = DEFAULT_CA_DAYS)]
    days: u32,
}

#[derive(Debug, clap::Args)]
struct IssueArgs {
    /// Directory of the lab's certificates (with ca.crt and ca.key from `pamrc certs init`).
    dir: PathBuf,
    /// The node's name: the rig id for a rig; a name of your choice for the others.
    name: String,
    /// What the node is; the router's access control decides by it.
    #[arg(long, value_enum)]
    role: Role,
    /// A DNS name or IP address other nodes use to reach this node when it listens
    /// (repeatable). Required for a router: every name and address clients connect to.
    #[arg(long = "san", value_name = "HOST|IP")]
    sans: Vec<String>,
    /// Validity, days (never beyond the CA's own).
    #[arg(long, default_value_t = DEFAULT_CERT_DAYS)]
    days: u32,
}

#[derive(Debug, clap::Args)]
struct AclArgs {
    /// Directory of the lab's certificates.
    dir: PathBuf,
    /// Key prefix of the rig protocol.
    #[arg(long, default_value = pamrc_rig::topics::DEFAULT_PREFIX)]
    prefix: String,
    /// Write the block into this router configuration (JSON5) in place of its
    /// `access_control`, instead of printing it; the rest of the file is kept as it is.
    #[arg(long, value_name = "FILE")]
    write: Option<PathBuf>,
}

/// Runs `pamrc certs ...`.
pub fn run(args: CertsArgs) -> anyhow::Result<()> {
    match args.command {
        CertsCommand::Init(a) => init(&a),
        CertsCommand::Issue(a) => issue(&a),
        CertsCommand::Acl(a) => acl(&a),
    }
}

fn ca_paths(dir: &Path) -> (PathBuf, PathBuf) {
    (dir.join("ca.crt"), dir.join("ca.key"))
}

/// The paths of `name`'s certificate and key in `role`.
pub fn node_paths(dir: &Path, role: Role, name: &str) -> (PathBuf, PathBuf) {
    let d = dir.join(role.as_str());
    (d.join(format!("{name}.crt")), d.join(format!("{name}.key")))
}

fn check_days(days: u32) -> anyhow::Result<Duration> {
    if days == 0 || days > MAX_DAYS {
        bail!("--days must be between 1 and {MAX_DAYS}, not {days}");
    }
    Ok(Duration::days(i64::from(days)))
}

/// Writes `text` to a new file `path` with `mode`; never replaces an existing file.
fn write_new(path: &Path, text: &str, mode: u32) -> anyhow::Result<()> {
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::mode(&mut options, mode);
    #[cfg(not(unix))]
    let _ = mode;
    let mut file = options
        .open(path)
        .with_context(|| format!("cannot create {}", path.display()))?;
    file.write_all(text.as_bytes())
        .and_then(|()| file.sync_all())
        .with_context(|| format!("cannot write {}", path.display()))
}

fn refuse_existing(paths: &[&Path], what: &str) -> anyhow::Result<()> {
    if let Some(p) = paths.iter().find(|p| p.exists()) {
        bail!(
            "{} already exists: {what} was issued before. Nothing is overwritten; move the old files away to issue anew",
            p.display()
        );
    }
    Ok(())
}

fn init(args: &InitArgs) -> anyhow::Result<()> {
    let validity = check_days(args.days)?;
    if args.name.trim().is_empty() {
        bail!("--name must not be empty");
    }
    std::fs::create_dir_all(&args.dir).with_context(|| format!("cannot create {}", args.dir.display()))?;
    let (crt, key) = ca_paths(&args.dir);
    refuse_existing(&[&crt, &key], "a CA")?;

    let mut params = CertificateParams::new(Vec::<String>::new())?;
    params.distinguished_name.push(DnType::CommonName, args.name.as_str());
    params.distinguished_name.push(DnType::OrganizationName, "pamrc");
    // A CA of leaves only: it signs node certificates, never another CA.
    params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    params.key_usages = vec![
        KeyUsagePurpose::KeyCertSign,
        KeyUsagePurpose::CrlSign,
        KeyUsagePurpose::DigitalSignature,
    ];
    let now = OffsetDateTime::now_utc();
    params.not_before = now - CLOCK_SKEW;
    params.not_after = now + validity;
    let key_pair = KeyPair::generate()?;
    let cert = params.self_signed(&key_pair)?;
    write_new(&key, &key_pair.serialize_pem(), 0o600)?;
    write_new(&crt, &cert.pem(), 0o644)?;
    super::print_stdout(&format!(
        "created the lab CA \"{}\" (valid until {}):\n  {}  (give it to every node: --zenoh-tls-ca)\n  {}  (keep it offline if you can; it signs every certificate)\nnext: pamrc certs issue {} NAME --role rig|server|observer|router",
        args.name,
        params.not_after.date(),
        crt.display(),
        key.display(),
        args.dir.display()
    ))
}

/// The CA of `dir`: its issuer (certificate and key) and its own expiry.
fn load_ca(dir: &Path) -> anyhow::Result<(Issuer<'static, KeyPair>, OffsetDateTime)> {
    let (crt, key) = ca_paths(dir);
    let hint = || format!("create the CA first: pamrc certs init {}", dir.display());
    let crt_pem =
        std::fs::read_to_string(&crt).with_context(|| format!("cannot read {} ({})", crt.display(), hint()))?;
    let key_pem =
        std::fs::read_to_string(&key).with_context(|| format!("cannot read {} ({})", key.display(), hint()))?;
    let key_pair =
        KeyPair::from_pem(&key_pem).with_context(|| format!("{} is not a PEM private key", key.display()))?;
    let not_after = read_certificate(&crt)?.not_after;
    let issuer = Issuer::from_ca_cert_pem(&crt_pem, key_pair)
        .with_context(|| format!("{} is not a CA certificate", crt.display()))?;
    Ok((issuer, not_after))
}

fn issue(args: &IssueArgs) -> anyhow::Result<()> {
    let validity = check_days(args.days)?;
    pamrc_rig::topics::check_name(&args.name)?;
    if args.role == Role::Router && args.sans.is_empty() {
        bail!(
            "a router certificate needs every name and address that nodes connect to: add --san HOST or --san IP (e.g. --san router.lab.example --san 192.0.2.10)"
        );
    }
    let (issuer, ca_not_after) = load_ca(&args.dir)?;
    let (crt, key) = node_paths(&args.dir, args.role, &args.name);
    refuse_existing(&[&crt, &key], &format!("a {} certificate for {}", args.role, args.name))?;

    let mut params = CertificateParams::new(args.sans.clone())
        .with_context(|| format!("--san must be DNS names or IP addresses, got {}", args.sans.join(", ")))?;
    let cn = args.role.common_name(&args.name);
    params.distinguished_name.push(DnType::CommonName, cn.as_str());
    params.distinguished_name.push(DnType::OrganizationName, "pamrc");
    params.is_ca = IsCa::ExplicitNoCa;
    params.use_authority_key_identifier_extension = true;
    params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    // Both ends of a link: nodes connect (client) and may listen (server), routers both.
    params.extended_key_usages = vec![ExtendedKeyUsagePurpose::ClientAuth, ExtendedKeyUsagePurpose::ServerAuth];
    let now = OffsetDateTime::now_utc();
    params.not_before = now - CLOCK_SKEW;
    params.not_after = (now + validity).min(ca_not_after);
    let key_pair = KeyPair::generate()?;
    let cert = params.signed_by(&key_pair, &issuer)?;

    let role_dir = args.dir.join(args.role.as_str());
    std::fs::create_dir_all(&role_dir).with_context(|| format!("cannot create {}", role_dir.display()))?;
    write_new(&key, &key_pair.serialize_pem(), 0o600)?;
    write_new(&crt, &cert.pem(), 0o644)?;
    let (ca, _) = ca_paths(&args.dir);
    let next = match args.role {
        Role::Router => "the router listens with it: pamrc router --zenoh-config deploy/zenoh-lab-secure-router.json5 plus these three flags".to_string(),
        _ => format!(
            "then let the router know it: pamrc certs acl {} (its access_control block)",
            args.dir.display()
        ),
    };
    super::print_stdout(&format!(
        "issued {} certificate {cn} (valid until {}{}):\n  {}\n  {}  (secret: readable by the node's service user only)\nuse: --zenoh-tls-ca {} --zenoh-tls-cert {} --zenoh-tls-key {}\n{next}",
        args.role,
        params.not_after.date(),
        if args.sans.is_empty() {
            String::new()
        } else {
            format!("; names {}", args.sans.join(", "))
        },
        crt.display(),
        key.display(),
        ca.display(),
        crt.display(),
        key.display(),
    ))
}

/// What `pamrc certs` reads back from a certificate.
struct CertFacts {
    common_name: Option<String>,
    not_after: OffsetDateTime,
}

/// The common name and expiry of the (first) certificate in the PEM file `path`.
fn read_certificate(path: &Path) -> anyhow::Result<CertFacts> {
    let text = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let not_pem = || format!("{} is not a PEM certificate", path.display());
    let (_, pem) = x509_parser::pem::parse_x509_pem(&text).map_err(|_| anyhow::anyhow!(not_pem()))?;
    let cert = pem.parse_x509().map_err(|_| anyhow::anyhow!(not_pem()))?;
    let common_name = cert
        .subject()
        .iter_common_name()
        .next()
        .and_then(|cn| cn.as_str().ok())
        .map(str::to_string);
    Ok(CertFacts {
        common_name,
        not_after: cert.validity().not_after.to_datetime(),
    })
}

/// The names of the certificates issued in `dir` for `role`, sorted, each checked against
/// its common name.
fn issued(dir: &Path, role: Role) -> anyhow::Result<Vec<String>> {
    let role_dir = dir.join(role.as_str());
    let entries = match std::fs::read_dir(&role_dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).with_context(|| format!("cannot list {}", role_dir.display())),
    };
    let mut names = Vec::new();
    for entry in entries {
        let path = entry?.path();
        if path.extension().and_then(|e| e.to_str()) != Some("crt") {
            continue;
        }
        let Some(name) = path.file_stem().and_then(|s| s.to_str()) else {
            continue;
        };
        let cn = read_certificate(&path)?
            .common_name
            .ok_or_else(|| anyhow::anyhow!("{} has no common name", path.display()))?;
        if Role::parse_common_name(&cn) != Some((role, name)) {
            bail!(
                "{} has common name {cn}, not {}: it was not issued by `pamrc certs issue` under this name",
                path.display(),
                role.common_name(name)
            );
        }
        names.push(name.to_string());
    }
    names.sort();
    Ok(names)
}

fn acl(args: &AclArgs) -> anyhow::Result<()> {
    if !args.dir.join("ca.crt").exists() {
        bail!(
            "{} holds no lab CA (ca.crt): create it with pamrc certs init {}",
            args.dir.display(),
            args.dir.display()
        );
    }
    let lab = LabAcl {
        prefix: args.prefix.clone(),
        rigs: issued(&args.dir, Role::Rig)?,
        servers: issued(&args.dir, Role::Server)?,
        observers: issued(&args.dir, Role::Observer)?,
    };
    if lab.rigs.is_empty() && lab.servers.is_empty() && lab.observers.is_empty() {
        bail!(
            "no rig, server or observer certificate in {}: issue them first (pamrc certs issue {} NAME --role ...)",
            args.dir.display(),
            args.dir.display()
        );
    }
    let value = lab.access_control()?;
    let block = serde_json::to_string_pretty(&value)?;
    let list = |v: &[String]| if v.is_empty() { "none".to_string() } else { v.join(", ") };
    if let Some(file) = &args.write {
        write_access_control(file, &block, &value)?;
        return super::print_stdout(&format!(
            "wrote the access control of rigs {}; servers {}; observers {} into {}: restart the router (systemctl restart pamrc-router)",
            list(&lab.rigs),
            list(&lab.servers),
            list(&lab.observers),
            file.display()
        ));
    }
    super::print_stdout(&format!(
        "// The lab router's access control for {}: rigs {}; servers {}; observers {}.\n// Put it in place of the `access_control` block of the router's configuration\n// (deploy/zenoh-lab-secure-router.json5) and restart the router.\naccess_control: {block},",
        args.dir.display(),
        list(&lab.rigs),
        list(&lab.servers),
        list(&lab.observers),
    ))
}

/// Replaces the value of the top-level `access_control` of the JSON5 router configuration
/// `file` with `block` (the JSON of `value`), keeping every other byte; checks the result
/// with zenoh's own parser before it replaces the file (atomically, same permissions).
fn write_access_control(file: &Path, block: &str, value: &serde_json::Value) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(file).with_context(|| format!("cannot read {}", file.display()))?;
    zenoh::Config::from_json5(&text)
        .map_err(|e| anyhow::anyhow!("{} is not a zenoh configuration: {e}", file.display()))?;
    let (start, end) = top_level_value(&text, "access_control").ok_or_else(|| {
        anyhow::anyhow!(
            "{} has no top-level `access_control: {{...}}` block to replace: add `access_control: {{}},` to it (deploy/zenoh-lab-secure-router.json5 has one)",
            file.display()
        )
    })?;
    let indented = block.replace('\n', "\n  ");
    let new = format!("{}{indented}{}", &text[..start], &text[end..]);
    let config = zenoh::Config::from_json5(&new)
        .map_err(|e| anyhow::anyhow!("the new {} does not parse (nothing was written): {e}", file.display()))?;
    // Read back through zenoh on both sides alike (it fills in defaults).
    let read_back = |c: &zenoh::Config| -> Option<serde_json::Value> {
        serde_json::from_str(&c.get_json("access_control").ok()?).ok()
    };
    let mut expected = zenoh::Config::default();
    expected
        .insert_json5("access_control", &value.to_string())
        .map_err(|e| anyhow::anyhow!("the generated access control does not parse: {e}"))?;
    if read_back(&config).is_none() || read_back(&config) != read_back(&expected) {
        bail!(
            "the access control read back from the new {} differs from the generated one (nothing was written)",
            file.display()
        );
    }
    let tmp = file.with_extension("json5.tmp");
    std::fs::write(&tmp, &new).with_context(|| format!("cannot write {}", tmp.display()))?;
    if let Ok(meta) = std::fs::metadata(file) {
        let _ = std::fs::set_permissions(&tmp, meta.permissions());
    }
    std::fs::rename(&tmp, file).with_context(|| format!("cannot replace {}", file.display()))?;
    Ok(())
}

/// The byte range of the `{...}` value of top-level key `key` in JSON5 `text` (strings and
/// comments skipped), if there is one.
fn top_level_value(text: &str, key: &str) -> Option<(usize, usize)> {
    let b = text.as_bytes();
    let (mut i, mut depth) = (0usize, 0usize);
    let mut value_start: Option<usize> = None;
    let mut expect_value = false;
    while i < b.len() {
        match b[i] {
            b'/' if b.get(i + 1) == Some(&b'/') => {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
                continue;
            }
            b'/' if b.get(i + 1) == Some(&b'*') => {
                i += 2;
                while i + 1 < b.len() && !(b[i] == b'*' && b[i + 1] == b'/') {
                    i += 1;
                }
                i += 2;
                continue;
            }
            q @ (b'"' | b'\'') => {
                let open = i;
                i += 1;
                while i < b.len() && b[i] != q {
                    if b[i] == b'\\' {
                        i += 1;
                    }
                    i += 1;
                }
                // A quoted key at the top level.
                if depth == 1 && &text[open + 1..i.min(b.len())] == key && after_colon(b, i + 1) {
                    expect_value = true;
                }
            }
            b'{' | b'[' => {
                if expect_value && depth == 1 && b[i] == b'{' {
                    value_start = Some(i);
                }
                expect_value = false;
                depth += 1;
            }
            b'}' | b']' => {
                depth = depth.saturating_sub(1);
                if depth == 1 {
                    if let Some(start) = value_start {
                        return Some((start, i + 1));
                    }
                }
            }
            c if depth == 1 && (c.is_ascii_alphabetic() || c == b'_') => {
                let open = i;
                while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
                    i += 1;
                }
                if &text[open..i] == key && after_colon(b, i) {
                    expect_value = true;
                }
                continue;
            }
            c if !c.is_ascii_whitespace() && c != b':' => expect_value = false,
            _ => {}
        }
        i += 1;
    }
    None
}

/// Whether the next non-blank byte from `i` is a colon.
fn after_colon(b: &[u8], mut i: usize) -> bool {
    while i < b.len() && b[i].is_ascii_whitespace() {
        i += 1;
    }
    b.get(i) == Some(&b':')
}
