//! ROS 2 names: the [`TopicName`] newtype validates a topic name and resolves it against a node
//! namespace and the `-r from:=to` remappings, the way rcl does for plain (non-`~`) names.

use std::fmt;

use crate::error::NodeError;

/// A validated, fully qualified topic name such as `/robot1/observation`.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct TopicName(String);

fn check_token(name: &str, tok: &str) -> Result<(), NodeError> {
    let bad = |reason| NodeError::InvalidName {
        name: name.to_string(),
        reason,
    };
    if tok.is_empty() {
        return Err(bad("empty token (repeated or trailing '/')"));
    }
    if !tok.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
        return Err(bad("only [A-Za-z0-9_] and '/' are allowed"));
    }
    if tok.starts_with(|c: char| c.is_ascii_digit()) {
        return Err(bad("a token must not start with a digit"));
    }
    if tok.contains("__") {
        return Err(bad("'__' is reserved"));
    }
    Ok(())
}

/// Validates a namespace (`/` or `/a/b`); returns it without a trailing slash.
pub fn validate_namespace(ns: &str) -> Result<String, NodeError> {
    if ns.is_empty() || ns == "/" {
        return Ok("/".to_string());
    }
    let abs = if ns.starts_with('/') {
        ns.to_string()
    } else {
        format!("/{ns}")
    };
    for tok in abs[1..].split('/') {
        check_token(ns, tok)?;
    }
    Ok(abs)
}

/// Validates a node base name (one token).
pub fn validate_node_name(name: &str) -> Result<(), NodeError> {
    if name.contains('/') {
        return Err(NodeError::InvalidName {
            name: name.to_string(),
            reason: "a node name has no '/'",
        });
    }
    check_token(name, name)
}

impl TopicName {
    /// Resolves `name` (relative or absolute) in namespace `ns` (already validated).
    pub fn resolve(name: &str, ns: &str) -> Result<Self, NodeError> {
        if name.starts_with('~') || name.contains('{') {
            return Err(NodeError::InvalidName {
                name: name.to_string(),
                reason: "'~' and substitutions are not supported",
            });
        }
        let full = if let Some(rest) = name.strip_prefix('/') {
            format!("/{rest}")
        } else if ns == "/" {
            format!("/{name}")
        } else {
            format!("{ns}/{name}")
        };
        if full.len() < 2 {
            return Err(NodeError::InvalidName {
                name: name.to_string(),
                reason: "empty name",
            });
        }
        for tok in full[1..].split('/') {
            check_token(name, tok)?;
        }
        Ok(Self(full))
    }

    /// Resolves `name` and applies the first matching remapping (`from` is resolved too, so
    /// `-r observation:=/sim/obs` and `-r /ns/observation:=/sim/obs` both match).
    pub fn resolve_remapped(
        name: &str,
        ns: &str,
        remaps: &[(String, String)],
    ) -> Result<Self, NodeError> {
        let own = Self::resolve(name, ns)?;
        for (from, to) in remaps {
            if from.starts_with("__") {
                continue;
            }
            if Self::resolve(from, ns)? == own {
                return Self::resolve(to, ns);
            }
        }
        Ok(own)
    }

    /// The fully qualified name.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The name as ros2-client wants it.
    pub fn to_ros(&self) -> Result<ros2_client::Name, NodeError> {
        ros2_client::Name::parse(&self.0).map_err(|_| NodeError::InvalidName {
            name: self.0.clone(),
            reason: "rejected by ros2-client",
        })
    }
}

impl fmt::Display for TopicName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resolves_relative_and_absolute() {
        let t = TopicName::resolve("observation", "/robot1").expect("ok");
        assert_eq!(t.as_str(), "/robot1/observation");
        assert_eq!(
            TopicName::resolve("/sim/obs", "/robot1")
                .expect("ok")
                .as_str(),
            "/sim/obs"
        );
        assert_eq!(TopicName::resolve("a/b", "/").expect("ok").as_str(), "/a/b");
    }

    #[test]
    fn rejects_bad_names() {
        for bad in [
            "", "/", "1abc", "a//b", "a/", "a b", "a__b", "~/x", "{node}",
        ] {
            assert!(TopicName::resolve(bad, "/").is_err(), "{bad:?}");
        }
        assert!(validate_namespace("/ok/ns").is_ok());
        assert!(validate_namespace("/bad ns").is_err());
        assert!(validate_node_name("rz_agent").is_ok());
        assert!(validate_node_name("a/b").is_err());
    }

    #[test]
    fn remapping_matches_relative_or_absolute_from() {
        let r = vec![("observation".to_string(), "/sim/obs".to_string())];
        let t = TopicName::resolve_remapped("observation", "/r", &r).expect("ok");
        assert_eq!(t.as_str(), "/sim/obs");
        let r = vec![("/r/action".to_string(), "cmd".to_string())];
        let t = TopicName::resolve_remapped("action", "/r", &r).expect("ok");
        assert_eq!(t.as_str(), "/r/cmd");
        let t = TopicName::resolve_remapped("other", "/r", &r).expect("ok");
        assert_eq!(t.as_str(), "/r/other");
    }
}
