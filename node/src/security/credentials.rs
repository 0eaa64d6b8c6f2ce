//! A run's certificate authority and the certificates it issues, as files (rcgen makes them; nothing
//! outside this process is needed).
//!
//! ```text
//! credentials/            (0700)
//!   ca.pem                the run's CA certificate
//!   ca.key                its private key (0600): whoever holds it can mint identities
//!   learner/              one folder per identity (0700): what `--credentials DIR` names
//!     ca.pem cert.pem key.pem (0600)
//!   actor.actor-0/ ...
//! ```
//!
//! The CA certificate is re-derived from its key and fixed name when signing, so the key file alone
//! lets a later command (`wsc credentials issue`) add identities to a running run.

use std::fs::{self, DirBuilder, OpenOptions};
use std::io::Write;
use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt};
use std::path::{Path, PathBuf};

use rcgen::{
    BasicConstraints, CertificateParams, DistinguishedName, DnType, ExtendedKeyUsagePurpose, IsCa,
    KeyPair, KeyUsagePurpose,
};

use super::{Identity, SecurityError};

const CA_CERT: &str = "ca.pem";
const CA_KEY: &str = "ca.key";
const CERT: &str = "cert.pem";
const KEY: &str = "key.pem";

/// How long issued certificates are valid. A run's CA is made for the run; a year outlives any run
/// here without leaving a stolen key valid for good.
const VALIDITY_DAYS: i64 = 365;

/// The files of one identity: what a process's `--credentials DIR` points at.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IdentityFiles {
    pub dir: PathBuf,
}

impl IdentityFiles {
    /// The folder `dir`, checked to hold the three files.
    pub fn open(dir: &Path) -> Result<Self, SecurityError> {
        let files = Self {
            dir: dir.to_path_buf(),
        };
        for path in [files.ca(), files.cert(), files.key()] {
            if !path.is_file() {
                return Err(SecurityError::Missing {
                    path,
                    hint:
                        "make a run's credentials with `wsc credentials init` (deploy/compose does)",
                });
            }
        }
        Ok(files)
    }

    /// The CA every peer's certificate must be signed by.
    pub fn ca(&self) -> PathBuf {
        self.dir.join(CA_CERT)
    }

    pub fn cert(&self) -> PathBuf {
        self.dir.join(CERT)
    }

    pub fn key(&self) -> PathBuf {
        self.dir.join(KEY)
    }

    /// The identity the certificate names (the folder's name).
    pub fn identity(&self) -> Result<Identity, SecurityError> {
        let name = self
            .dir
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default();
        Identity::parse(name)
    }

    /// The credentials folder above this identity's (where the run's other identities are).
    pub fn root(&self) -> Option<&Path> {
        self.dir.parent()
    }
}

/// A run's credentials folder.
#[derive(Debug)]
pub struct Credentials {
    root: PathBuf,
    run: String,
    ca_key: Option<KeyPair>,
}

impl Credentials {
    /// A new CA for run `run` in `root` (made, or empty). Refuses a folder that already holds a CA.
    pub fn create(root: &Path, run: &str) -> Result<Self, SecurityError> {
        if root.join(CA_CERT).exists() {
            return Err(SecurityError::Exists {
                path: root.join(CA_CERT),
            });
        }
        private_dir(root)?;
        let ca_key = KeyPair::generate().map_err(SecurityError::rcgen("a CA key"))?;
        let ca = ca_params(run)?
            .self_signed(&ca_key)
            .map_err(SecurityError::rcgen("the CA certificate"))?;
        write_private(&root.join(CA_KEY), ca_key.serialize_pem().as_bytes())?;
        write_private(&root.join(CA_CERT), ca.pem().as_bytes())?;
        fs::write(root.join("run"), run).map_err(SecurityError::io(root.join("run")))?;
        Ok(Self {
            root: root.to_path_buf(),
            run: run.to_string(),
            ca_key: Some(ca_key),
        })
    }

    /// An existing credentials folder; `ca.key` is read when present (without it nothing can be
    /// issued, which is what a machine given only a bundle has).
    pub fn open(root: &Path) -> Result<Self, SecurityError> {
        let run_file = root.join("run");
        let run = fs::read_to_string(&run_file).map_err(|_| SecurityError::Missing {
            path: run_file.clone(),
            hint: "make a run's credentials with `wsc credentials init` (deploy/compose does)",
        })?;
        let key_path = root.join(CA_KEY);
        let ca_key = match fs::read_to_string(&key_path) {
            Ok(pem) => Some(KeyPair::from_pem(&pem).map_err(SecurityError::rcgen("ca.key"))?),
            Err(_) => None,
        };
        Ok(Self {
            root: root.to_path_buf(),
            run: run.trim().to_string(),
            ca_key,
        })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The run these credentials belong to.
    pub fn run(&self) -> &str {
        &self.run
    }

    /// Issues `identity` a key and certificate signed by the CA, in `root/<name>/`. A router's
    /// certificate names `hosts` (names and IP addresses clients connect to; `localhost` and
    /// 127.0.0.1 always). Refuses an identity that exists, and an edge prefix that would overlap
    /// another's actors.
    pub fn issue(
        &self,
        identity: &Identity,
        hosts: &[String],
    ) -> Result<IdentityFiles, SecurityError> {
        let ca_key = self.ca_key.as_ref().ok_or_else(|| SecurityError::Missing {
            path: self.root.join(CA_KEY),
            hint: "only the machine holding the run's CA key can issue identities",
        })?;
        let dir = self.root.join(identity.name());
        if dir.exists() {
            return Err(SecurityError::Exists { path: dir });
        }
        if let Identity::Edge(prefix) = identity {
            for other in self.identities()? {
                if let Identity::Edge(theirs) = &other {
                    let overlap = prefix.starts_with(&format!("{theirs}-"))
                        || theirs.starts_with(&format!("{prefix}-"));
                    if overlap {
                        return Err(SecurityError::BadIdentity {
                            name: identity.name(),
                            reason: format!(
                                "its actor ids (actor-{prefix}-*) would overlap those of {other}"
                            ),
                        });
                    }
                }
            }
        }
        let ca = ca_params(&self.run)?
            .self_signed(ca_key)
            .map_err(SecurityError::rcgen("the CA certificate"))?;
        let mut names = vec![identity.name()];
        if identity.is_router() {
            names.extend(["localhost".to_string(), "127.0.0.1".to_string()]);
            names.extend(hosts.iter().cloned());
        }
        names.dedup();
        let mut params =
            CertificateParams::new(names.clone()).map_err(|e| SecurityError::BadIdentity {
                name: identity.name(),
                reason: format!("host names {names:?}: {e}"),
            })?;
        params.distinguished_name = DistinguishedName::new();
        params
            .distinguished_name
            .push(DnType::CommonName, identity.name());
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        // Every identity is a TLS client; routers are servers too.
        params.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ClientAuth,
            ExtendedKeyUsagePurpose::ServerAuth,
        ];
        set_validity(&mut params);
        let key = KeyPair::generate().map_err(SecurityError::rcgen("a key"))?;
        let cert = params
            .signed_by(&key, &ca, ca_key)
            .map_err(SecurityError::rcgen("a certificate"))?;
        // Written under a temporary name and renamed, so an interrupted issue leaves no half identity.
        let partial = self.root.join(format!(".{}.partial", identity.name()));
        let _ = fs::remove_dir_all(&partial);
        private_dir(&partial)?;
        write_private(&partial.join(CA_CERT), ca.pem().as_bytes())?;
        write_private(&partial.join(CERT), cert.pem().as_bytes())?;
        write_private(&partial.join(KEY), key.serialize_pem().as_bytes())?;
        fs::rename(&partial, &dir).map_err(SecurityError::io(dir.clone()))?;
        Ok(IdentityFiles { dir })
    }

    /// Every identity issued in this folder, sorted.
    pub fn identities(&self) -> Result<Vec<Identity>, SecurityError> {
        let entries = fs::read_dir(&self.root).map_err(SecurityError::io(self.root.clone()))?;
        let mut found = Vec::new();
        for entry in entries.flatten() {
            let name = entry.file_name();
            let Some(name) = name.to_str() else { continue };
            if name.starts_with('.') || !entry.path().join(CERT).is_file() {
                continue;
            }
            found.push(Identity::parse(name)?);
        }
        found.sort();
        Ok(found)
    }

    /// Copies the identities in `identities` (not the CA key) into `out`, a new folder: what another
    /// machine needs to join the run.
    pub fn bundle(&self, identities: &[Identity], out: &Path) -> Result<(), SecurityError> {
        if out.exists() {
            return Err(SecurityError::Exists {
                path: out.to_path_buf(),
            });
        }
        private_dir(out)?;
        fs::copy(self.root.join("run"), out.join("run"))
            .map_err(SecurityError::io(out.join("run")))?;
        for identity in identities {
            let from = self.root.join(identity.name());
            let to = out.join(identity.name());
            private_dir(&to)?;
            for file in [CA_CERT, CERT, KEY] {
                let bytes =
                    fs::read(from.join(file)).map_err(SecurityError::io(from.join(file)))?;
                write_private(&to.join(file), &bytes)?;
            }
        }
        Ok(())
    }
}

fn ca_params(run: &str) -> Result<CertificateParams, SecurityError> {
    let mut params = CertificateParams::default();
    params.distinguished_name = DistinguishedName::new();
    params
        .distinguished_name
        .push(DnType::CommonName, format!("wsc run {run} CA"));
    // The CA signs leaf certificates only, never another CA.
    params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    set_validity(&mut params);
    Ok(params)
}

fn set_validity(params: &mut CertificateParams) {
    let now = time::OffsetDateTime::now_utc();
    // A day of slack for clocks of other machines that run a little behind.
    params.not_before = now - time::Duration::days(1);
    params.not_after = now + time::Duration::days(VALIDITY_DAYS);
}

fn private_dir(path: &Path) -> Result<(), SecurityError> {
    DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(path)
        .map_err(SecurityError::io(path.to_path_buf()))?;
    // An existing folder keeps its mode under create(); set it.
    use std::os::unix::fs::PermissionsExt;
    fs::set_permissions(path, fs::Permissions::from_mode(0o700))
        .map_err(SecurityError::io(path.to_path_buf()))
}

fn write_private(path: &Path, bytes: &[u8]) -> Result<(), SecurityError> {
    let mut file = OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .map_err(SecurityError::io(path.to_path_buf()))?;
    file.write_all(bytes)
        .and_then(|()| file.sync_all())
        .map_err(SecurityError::io(path.to_path_buf()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn issued_identities_are_listed_private_and_never_issued_twice() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("credentials");
        let credentials = Credentials::create(&root, "run-1").unwrap();
        assert!(Credentials::create(&root, "run-1").is_err());
        let learner = credentials.issue(&Identity::Learner, &[]).unwrap();
        credentials
            .issue(&Identity::Router, &["main-host".into(), "10.0.0.2".into()])
            .unwrap();
        credentials
            .issue(&Identity::Actor("actor-0".into()), &[])
            .unwrap();
        assert!(matches!(
            credentials.issue(&Identity::Learner, &[]),
            Err(SecurityError::Exists { .. })
        ));
        let reopened = Credentials::open(&root).unwrap();
        assert_eq!(reopened.run(), "run-1");
        assert_eq!(
            reopened.identities().unwrap(),
            vec![
                Identity::Router,
                Identity::Learner,
                Identity::Actor("actor-0".into())
            ]
        );
        for path in [root.clone(), learner.dir.clone()] {
            assert_eq!(
                fs::metadata(&path).unwrap().permissions().mode() & 0o777,
                0o700
            );
        }
        for path in [root.join(CA_KEY), learner.key()] {
            assert_eq!(
                fs::metadata(&path).unwrap().permissions().mode() & 0o777,
                0o600
            );
        }
        assert_eq!(
            IdentityFiles::open(&learner.dir)
                .unwrap()
                .identity()
                .unwrap(),
            Identity::Learner
        );
    }

    #[test]
    fn a_bundle_holds_its_identities_but_not_the_ca_key() {
        let dir = tempfile::tempdir().unwrap();
        let credentials = Credentials::create(&dir.path().join("c"), "r").unwrap();
        let edge = Identity::Edge("gpu1".into());
        credentials.issue(&edge, &[]).unwrap();
        assert!(credentials
            .issue(&Identity::Edge("gpu1-b".into()), &[])
            .is_err());
        let out = dir.path().join("bundle");
        credentials
            .bundle(std::slice::from_ref(&edge), &out)
            .unwrap();
        let bundled = Credentials::open(&out).unwrap();
        assert_eq!(bundled.identities().unwrap(), vec![edge]);
        assert!(!out.join(CA_KEY).exists());
        assert!(matches!(
            bundled.issue(&Identity::Monitor, &[]),
            Err(SecurityError::Missing { .. })
        ));
    }
}
