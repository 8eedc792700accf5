//! `orchestrator keys SCENARIO --out DIR`: the credentials of a secure deployment
//! (`--secure DIR`): a mission certificate authority and, signed by it, one certificate and
//! key per agent (common name `agent-<id>`), one for the orchestrator (`orchestrator`, also
//! its embedded router's server certificate, valid for the hosts given), one for standalone
//! routers (`router`, valid for the same hosts) and one for a read-only observer
//! (`observer`). Keys are written with permissions 0600; the authority's own key is
//! not kept (new credentials come from a new run of this command).

use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

use rcgen::{BasicConstraints, CertificateParams, DnType, IsCa, Issuer, KeyPair, KeyUsagePurpose};

#[derive(clap::Args)]
pub struct Args {
    /// Scenario file (TOML): whose agents get certificates.
    pub scenario: PathBuf,
    /// Host names or addresses the routers listen on (their certificates' names), besides
    /// localhost and 127.0.0.1, e.g. --host 192.168.1.10 for a LAN; repeat for several.
    #[arg(long)]
    pub host: Vec<String>,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
}

fn write(path: &Path, text: &str, mode: u32) -> Result<(), String> {
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(mode)
        .open(path)
        .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    f.write_all(text.as_bytes())
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// Writes `name`.pem and `name`.key, signed by `ca`, valid for `hosts`.
fn leaf(
    dir: &Path,
    name: &str,
    hosts: Vec<String>,
    ca: &Issuer<'_, KeyPair>,
) -> Result<(), String> {
    let err = |e: rcgen::Error| format!("certificate of {name}: {e}");
    let mut params = CertificateParams::new(hosts).map_err(err)?;
    params.distinguished_name.push(DnType::CommonName, name);
    params.use_authority_key_identifier_extension = true;
    params.key_usages.push(KeyUsagePurpose::DigitalSignature);
    let key = KeyPair::generate().map_err(err)?;
    let cert = params.signed_by(&key, ca).map_err(err)?;
    write(&dir.join(format!("{name}.pem")), &cert.pem(), 0o644)?;
    write(
        &dir.join(format!("{name}.key")),
        &key.serialize_pem(),
        0o600,
    )
}

pub fn run(a: Args) -> Result<(), String> {
    let s = agent::mission::Scenario::load(&a.scenario).map_err(|e| e.to_string())?;
    std::fs::create_dir_all(&a.out)
        .map_err(|e| format!("cannot create {}: {e}", a.out.display()))?;
    let err = |e: rcgen::Error| format!("the mission's authority: {e}");
    let mut params = CertificateParams::new(Vec::<String>::new()).map_err(err)?;
    params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    params
        .distinguished_name
        .push(DnType::CommonName, format!("swarm-decide {}", s.name));
    params.key_usages.push(KeyUsagePurpose::KeyCertSign);
    params.key_usages.push(KeyUsagePurpose::DigitalSignature);
    let ca_key = KeyPair::generate().map_err(err)?;
    let ca_cert = params.self_signed(&ca_key).map_err(err)?;
    write(&a.out.join("ca.pem"), &ca_cert.pem(), 0o644)?;
    let ca = Issuer::new(params, ca_key);
    let mut hosts = vec!["localhost".to_string(), "127.0.0.1".to_string()];
    hosts.extend(a.host.iter().cloned());
    leaf(&a.out, agent_net::ORCHESTRATOR_CERT, hosts.clone(), &ca)?;
    leaf(&a.out, agent_net::ROUTER_CERT, hosts, &ca)?;
    leaf(&a.out, agent_net::OBSERVER_CERT, Vec::new(), &ca)?;
    for ag in &s.agents {
        leaf(&a.out, &agent_net::cert_name(ag.id), Vec::new(), &ca)?;
    }
    println!(
        "wrote the credentials of {} agents, the orchestrator, routers and an observer to {} (mission {:016x})",
        s.agents.len(),
        a.out.display(),
        s.mission_id()
    );
    Ok(())
}
