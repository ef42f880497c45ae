//! Which environment a run uses: a native one ([`EnvKind`]) or any registered gymnasium id
//! with its `gym.make` keyword arguments. Pure data; [`super::EnvFactory`] makes the
//! environments.
//!
//! In a config file a native environment is its name (`"env": "cartpole"`, as configs always
//! had) and a gymnasium one a table:
//! `"env": {"gym": "Hopper-v5", "kwargs": "{\"ctrl_cost_weight\": 1e-3}", "modules": []}`.
//! On the command line both are one string: `cartpole`, `gym:Hopper-v5`, or
//! `gym:rz_voltvar:rz/IEEE34-v0` (gymnasium's `module:id` form: the module is imported first).

use std::fmt;

use serde::de::{self, MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::EnvKind;
use crate::error::CoreError;

/// A gymnasium environment: registered id, `gym.make` kwargs and modules to import first.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GymEnv {
    /// The registered id (`Hopper-v5`, `highway-fast-v0`, `rz/IEEE34-v0`).
    pub gym: String,
    /// Keyword arguments of `gym.make`: the text of a JSON object (default `{}`). The core
    /// keeps it as text; the host that makes the environment parses it.
    #[serde(default = "empty_object")]
    pub kwargs: String,
    /// Python modules imported before `gym.make` (they register ids; default none).
    #[serde(default)]
    pub modules: Vec<String>,
}

fn empty_object() -> String {
    "{}".into()
}

/// The environment of a run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum EnvSpec {
    /// In-process, gymnasium-exact.
    Native(EnvKind),
    /// Hosted by a gymnasium worker (see the `rz_gym` crate).
    Gym(GymEnv),
}

impl From<EnvKind> for EnvSpec {
    fn from(k: EnvKind) -> Self {
        Self::Native(k)
    }
}

impl EnvSpec {
    /// Parses a CLI name: a native name (`cartpole`, `Pendulum-v1`), `gym:ID` or
    /// `gym:MODULE:ID`. `kwargs` (JSON object text) applies to a gymnasium id only.
    pub fn parse(name: &str, kwargs: Option<&str>) -> Result<Self, CoreError> {
        let Some(rest) = name.strip_prefix("gym:") else {
            if kwargs.is_some() {
                return Err(CoreError::InvalidConfig {
                    field: "env_kwargs",
                    value: name.to_string(),
                    reason: "keyword arguments apply to gymnasium environments (gym:ID) only",
                });
            }
            return EnvKind::parse(name).map(Self::Native);
        };
        let (modules, id) = match rest.split_once(':') {
            Some((m, id)) => (vec![m.to_string()], id),
            None => (Vec::new(), rest),
        };
        let spec = GymEnv {
            gym: id.to_string(),
            kwargs: kwargs.unwrap_or("{}").to_string(),
            modules,
        };
        spec.validate()?;
        Ok(Self::Gym(spec))
    }

    /// The name used in results and file names: `cartpole`, or `gym:Hopper-v5`.
    pub fn name(&self) -> String {
        match self {
            Self::Native(k) => k.name().to_string(),
            Self::Gym(g) => format!("gym:{}", g.gym),
        }
    }

    /// The gymnasium id (native ones reproduce `CartPole-v1` and `Pendulum-v1`).
    pub fn gym_id(&self) -> &str {
        match self {
            Self::Native(k) => k.gym_id(),
            Self::Gym(g) => &g.gym,
        }
    }

    /// The native kind, when native.
    pub fn native(&self) -> Option<EnvKind> {
        match self {
            Self::Native(k) => Some(*k),
            Self::Gym(_) => None,
        }
    }

    /// Whether a gymnasium worker hosts it.
    pub fn is_gym(&self) -> bool {
        matches!(self, Self::Gym(_))
    }
}

impl GymEnv {
    /// Rejects an empty id and kwargs that are not a JSON object's text.
    pub fn validate(&self) -> Result<(), CoreError> {
        let id = self.gym.trim();
        if id.is_empty() || id.chars().any(char::is_whitespace) {
            return Err(CoreError::UnknownEnv(format!("gym:{}", self.gym)));
        }
        let k = self.kwargs.trim();
        if !(k.starts_with('{') && k.ends_with('}')) {
            return Err(CoreError::InvalidConfig {
                field: "env.kwargs",
                value: self.kwargs.clone(),
                reason: "must be the text of a JSON object, e.g. {\"render_mode\": null}",
            });
        }
        if self.modules.iter().any(|m| m.trim().is_empty()) {
            return Err(CoreError::InvalidConfig {
                field: "env.modules",
                value: format!("{:?}", self.modules),
                reason: "module names must not be empty",
            });
        }
        Ok(())
    }
}

impl Serialize for EnvSpec {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Native(k) => k.serialize(s),
            Self::Gym(g) => g.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for EnvSpec {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(SpecVisitor)
    }
}

struct SpecVisitor;

impl<'de> Visitor<'de> for SpecVisitor {
    type Value = EnvSpec;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a native environment name (\"cartpole\", \"pendulum\") or a table {\"gym\": ID, \"kwargs\": JSON text, \"modules\": [...]}")
    }

    fn visit_str<E: de::Error>(self, v: &str) -> Result<EnvSpec, E> {
        EnvSpec::parse(v, None).map_err(E::custom)
    }

    fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<EnvSpec, A::Error> {
        let g = GymEnv::deserialize(de::value::MapAccessDeserializer::new(map))?;
        g.validate().map_err(de::Error::custom)?;
        Ok(EnvSpec::Gym(g))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn native_names_keep_their_config_form() {
        let s = EnvSpec::parse("CartPole-v1", None).expect("parses");
        assert_eq!(s, EnvSpec::Native(EnvKind::Cartpole));
        assert_eq!(serde_json::to_string(&s).expect("ser"), "\"cartpole\"");
        let back: EnvSpec = serde_json::from_str("\"pendulum\"").expect("de");
        assert_eq!(back, EnvSpec::Native(EnvKind::Pendulum));
    }

    #[test]
    fn gym_ids_parse_with_module_and_kwargs_and_round_trip() {
        let s = EnvSpec::parse("gym:rz_voltvar:rz/IEEE34-v0", Some("{\"a\": 1}")).expect("ok");
        let EnvSpec::Gym(g) = &s else {
            panic!("not gym: {s:?}")
        };
        assert_eq!(
            (g.gym.as_str(), g.modules.as_slice()),
            ("rz/IEEE34-v0", &["rz_voltvar".to_string()][..])
        );
        assert_eq!(s.name(), "gym:rz/IEEE34-v0");
        let text = serde_json::to_string(&s).expect("ser");
        assert_eq!(serde_json::from_str::<EnvSpec>(&text).expect("de"), s);
    }

    #[test]
    fn bad_specs_are_refused_with_the_reason() {
        assert!(EnvSpec::parse("gym:", None).is_err());
        assert!(EnvSpec::parse("gym:Hopper-v5", Some("[1]")).is_err());
        assert!(EnvSpec::parse("cartpole", Some("{}")).is_err());
        let unknown =
            serde_json::from_str::<EnvSpec>("{\"gym\": \"Hopper-v5\", \"kwarg\": \"{}\"}")
                .expect_err("unknown key");
        assert!(unknown.to_string().contains("kwarg"), "{unknown}");
        let name = serde_json::from_str::<EnvSpec>("\"hopper\"").expect_err("unknown env");
        assert!(name.to_string().contains("hopper"), "{name}");
    }
}
