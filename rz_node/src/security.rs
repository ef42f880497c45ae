//! DDS Security the ROS 2 way (SROS2 conventions): `ROS_SECURITY_ENABLE=true` turns it on,
//! `ROS_SECURITY_KEYSTORE` names the keystore, the enclave comes from
//! `ROS_SECURITY_ENCLAVE_OVERRIDE`, else `--ros-args --enclave /name`, else `/`, and its
//! credentials are the six files of `<keystore>/enclaves/<name>/` ([`ENCLAVE_FILES`], made by
//! `launch_scripts/make_keystore.sh`). `ROS_SECURITY_STRATEGY=Enforce` refuses to start without
//! them; `Permissive` (the default, as in rcl) warns and runs without security when they are
//! missing.
//!
//! The participant is secured by RustDDS's built-in plugins (authentication PKI-DH, access
//! control Permissions, cryptography AES-GCM-GMAC), compiled in only with the cargo feature
//! `secure`. A build without it refuses to start whenever security is asked for, whatever the
//! strategy: it never runs unprotected silently.

use std::path::PathBuf;

use ros2_client::ContextOptions;

use crate::error::NodeError;

/// The files an enclave folder holds (the names rcl and ros2-client look for).
pub const ENCLAVE_FILES: [&str; 6] = [
    "identity_ca.cert.pem",
    "cert.pem",
    "key.pem",
    "permissions_ca.cert.pem",
    "governance.p7s",
    "permissions.p7s",
];

/// Whether this build can secure a participant (cargo feature `secure`).
pub const BUILT_WITH_SECURITY: bool = cfg!(feature = "secure");

/// `ROS_SECURITY_STRATEGY`: what happens when security is on but credentials are missing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Strategy {
    /// Refuse to start.
    Enforce,
    /// Warn and run without security (rcl's default).
    Permissive,
}

/// What the environment and the command line ask for.
#[derive(Clone, Debug, PartialEq)]
pub struct SecurityOptions {
    /// `ROS_SECURITY_ENABLE=true`.
    pub enable: bool,
    /// `ROS_SECURITY_STRATEGY`.
    pub strategy: Strategy,
    /// `ROS_SECURITY_KEYSTORE`.
    pub keystore: Option<PathBuf>,
    /// The enclave name (absolute, `/` at the root).
    pub enclave: String,
}

impl SecurityOptions {
    /// Security off.
    pub fn disabled() -> Self {
        Self {
            enable: false,
            strategy: Strategy::Permissive,
            keystore: None,
            enclave: "/".into(),
        }
    }

    /// [`Self::from_vars`] over this process's environment.
    pub fn from_env(enclave_arg: Option<&str>) -> Result<Self, NodeError> {
        Self::from_vars(|k| std::env::var(k).ok(), enclave_arg)
    }

    /// Reads `ROS_SECURITY_ENABLE` (`true`, or `false` / empty / unset), `ROS_SECURITY_STRATEGY`
    /// (`Enforce`, or `Permissive` / empty / unset), `ROS_SECURITY_KEYSTORE` and
    /// `ROS_SECURITY_ENCLAVE_OVERRIDE` through `var`; `enclave_arg` is `--enclave`'s value.
    /// Any other value is an error rather than a silent "off".
    pub fn from_vars(
        var: impl Fn(&str) -> Option<String>,
        enclave_arg: Option<&str>,
    ) -> Result<Self, NodeError> {
        let get = |k: &str| {
            var(k)
                .map(|v| v.trim().to_string())
                .filter(|v| !v.is_empty())
        };
        let enable = match get("ROS_SECURITY_ENABLE").as_deref() {
            None | Some("false") => false,
            Some("true") => true,
            Some(other) => {
                return Err(NodeError::Security(format!(
                    "ROS_SECURITY_ENABLE={other:?}: expected true or false"
                )));
            }
        };
        let strategy = match get("ROS_SECURITY_STRATEGY").as_deref() {
            None | Some("Permissive") => Strategy::Permissive,
            Some("Enforce") => Strategy::Enforce,
            Some(other) => {
                return Err(NodeError::Security(format!(
                    "ROS_SECURITY_STRATEGY={other:?}: expected Enforce or Permissive"
                )));
            }
        };
        let enclave = get("ROS_SECURITY_ENCLAVE_OVERRIDE")
            .or_else(|| enclave_arg.map(str::to_string))
            .unwrap_or_else(|| "/".into());
        validate_enclave(&enclave)?;
        Ok(Self {
            enable,
            strategy,
            keystore: get("ROS_SECURITY_KEYSTORE").map(PathBuf::from),
            enclave,
        })
    }

    /// `<keystore>/enclaves/<enclave>`, when a keystore is set.
    pub fn enclave_dir(&self) -> Option<PathBuf> {
        let mut d = self.keystore.as_ref()?.join("enclaves");
        for part in self.enclave.split('/').filter(|p| !p.is_empty()) {
            d.push(part);
        }
        Some(d)
    }

    /// The enclave folder to secure the participant with, or `None` to run without security
    /// (security off, or missing credentials under `Permissive`, with a warning). Errors: a
    /// build without the `secure` feature asked for security, or missing credentials under
    /// `Enforce`.
    pub fn credentials(&self) -> Result<Option<PathBuf>, NodeError> {
        if !self.enable {
            return Ok(None);
        }
        if !BUILT_WITH_SECURITY {
            return Err(NodeError::Security(
                "ROS_SECURITY_ENABLE=true, but this binary was built without DDS Security \
                 (build it with `cargo build -p rz_node --features secure`, or unset \
                 ROS_SECURITY_ENABLE to run unprotected)"
                    .into(),
            ));
        }
        let missing = match self.enclave_dir() {
            None => "ROS_SECURITY_KEYSTORE is not set".to_string(),
            Some(d) => {
                let absent: Vec<&str> = ENCLAVE_FILES
                    .iter()
                    .copied()
                    .filter(|f| !d.join(f).is_file())
                    .collect();
                if absent.is_empty() {
                    return Ok(Some(d));
                }
                format!("enclave {} lacks {}", d.display(), absent.join(", "))
            }
        };
        match self.strategy {
            Strategy::Enforce => Err(NodeError::Security(format!(
                "{missing} (ROS_SECURITY_STRATEGY=Enforce: refusing to start)"
            ))),
            Strategy::Permissive => {
                eprintln!(
                    "[WARN] DDS Security: {missing}; ROS_SECURITY_STRATEGY is Permissive, so this \
                     node runs WITHOUT security (set ROS_SECURITY_STRATEGY=Enforce to refuse)"
                );
                Ok(None)
            }
        }
    }
}

/// An enclave name: `/`, or `/a/b` with components of letters, digits and `_`.
pub fn validate_enclave(name: &str) -> Result<(), NodeError> {
    let ok = name == "/"
        || (name.starts_with('/')
            && name[1..].split('/').all(|p| {
                !p.is_empty() && p.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
            }));
    if ok {
        Ok(())
    } else {
        Err(NodeError::Security(format!(
            "enclave {name:?}: expected /name or /a/b (letters, digits, _)"
        )))
    }
}

/// Context options for `domain_id`, secured with `credentials` (an enclave folder from
/// [`SecurityOptions::credentials`]) when given.
pub fn context_options(
    domain_id: u16,
    credentials: Option<&std::path::Path>,
) -> Result<ContextOptions, NodeError> {
    let opts = ContextOptions::new().domain_id(domain_id);
    match credentials {
        None => Ok(opts),
        #[cfg(feature = "secure")]
        // The keys make_keystore.sh writes are not encrypted (RustDDS cannot read encrypted ones).
        Some(dir) => Ok(opts.enable_security(dir, String::new())),
        #[cfg(not(feature = "secure"))]
        Some(dir) => Err(NodeError::Security(format!(
            "cannot use {}: built without the `secure` feature",
            dir.display()
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn opts(vars: &[(&str, &str)], enclave: Option<&str>) -> Result<SecurityOptions, NodeError> {
        let m: HashMap<String, String> = vars
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        SecurityOptions::from_vars(|k| m.get(k).cloned(), enclave)
    }

    #[test]
    fn reads_the_ros_conventions() {
        let o = opts(&[], None).expect("defaults");
        assert_eq!(o, SecurityOptions::disabled());
        assert_eq!(o.credentials().expect("off"), None);
        let o = opts(
            &[
                ("ROS_SECURITY_ENABLE", "true"),
                ("ROS_SECURITY_STRATEGY", "Enforce"),
                ("ROS_SECURITY_KEYSTORE", "/ks"),
            ],
            Some("/drill/agent"),
        )
        .expect("secure");
        assert!(o.enable && o.strategy == Strategy::Enforce);
        assert_eq!(
            o.enclave_dir(),
            Some(PathBuf::from("/ks/enclaves/drill/agent"))
        );
        let o = opts(
            &[("ROS_SECURITY_ENCLAVE_OVERRIDE", "/bench")],
            Some("/drill/agent"),
        )
        .expect("override");
        assert_eq!(o.enclave, "/bench");
    }

    #[test]
    fn odd_values_are_errors_not_off() {
        for (k, v) in [
            ("ROS_SECURITY_ENABLE", "TRUE"),
            ("ROS_SECURITY_ENABLE", "1"),
            ("ROS_SECURITY_STRATEGY", "enforce"),
        ] {
            let e = opts(&[(k, v)], None).expect_err(v);
            assert!(matches!(e, NodeError::Security(_)), "{e}");
        }
        for bad in ["drill", "/a//b", "/a/../b", "/a b", ""] {
            assert!(validate_enclave(bad).is_err(), "{bad:?}");
        }
        assert!(validate_enclave("/").is_ok());
    }

    #[test]
    fn enclave_comes_from_ros_args() {
        let argv: Vec<String> = ["--ros-args", "--enclave", "/drill/agent", "-r", "__ns:=/x"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let (_, ros) = crate::params::split_ros_args(&argv).expect("parses");
        assert_eq!(ros.enclave.as_deref(), Some("/drill/agent"));
        assert_eq!(ros.namespace.as_deref(), Some("/x"));
    }

    #[test]
    fn missing_credentials() {
        let dir = std::env::temp_dir().join(format!("rz_sec_test_{}", std::process::id()));
        let base = [
            ("ROS_SECURITY_ENABLE", "true"),
            ("ROS_SECURITY_KEYSTORE", dir.to_str().expect("utf-8")),
        ];
        let enforce = opts(
            &[base[0], base[1], ("ROS_SECURITY_STRATEGY", "Enforce")],
            None,
        )
        .expect("enforce");
        let e = enforce.credentials().expect_err("no files");
        assert!(e.to_string().contains("DDS Security"), "{e}");
        let permissive = opts(&base, Some("/a")).expect("permissive");
        if BUILT_WITH_SECURITY {
            assert!(e.to_string().contains("Enforce"), "{e}");
            assert_eq!(permissive.credentials().expect("permissive"), None);
        } else {
            assert!(e.to_string().contains("--features secure"), "{e}");
            let e = permissive
                .credentials()
                .expect_err("never silently insecure");
            assert!(e.to_string().contains("--features secure"), "{e}");
        }
    }
}
