//! Predicates for `#[serde(skip_serializing_if = ...)]`: options that are off by default stay
//! out of config files and metrics lines, so files written before an option existed read and
//! compare as they did.

/// Whether `x` is its type's default (0, false): the field is left out when serialising.
pub(crate) fn is_default<T: Default + PartialEq>(x: &T) -> bool {
    *x == T::default()
}
