//! The one error of a configuration reader.

/// Why a configuration was refused. Every variant names the file (`path`) and, except when the
/// file as a whole is bad, the key as a dotted path (`grid.beams.min_turn_deg`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{path}: cannot read: {reason}")]
    Read { path: String, reason: String },
    /// The text is not TOML.
    #[error("{path}: not valid TOML: {reason}")]
    Syntax { path: String, reason: String },
    /// A key no reader asked for; `hint` is ` (did you mean `…`?)` when a known key is close.
    #[error("{path}: unknown key `{key}`{hint}")]
    UnknownKey {
        path: String,
        key: String,
        hint: String,
    },
    /// A value of the wrong TOML type (`found` shows the type and the value).
    #[error("{path}: key `{key}` must be {expected}, found {found}")]
    WrongType {
        path: String,
        key: String,
        expected: &'static str,
        found: String,
    },
    /// A required key is absent.
    #[error("{path}: missing required key `{key}`")]
    Missing { path: String, key: String },
    /// A value of the right type outside what the key accepts.
    #[error("{path}: key `{key}`: {reason}")]
    Invalid {
        path: String,
        key: String,
        reason: String,
    },
    /// The `map` key names no map that can be loaded ([`fuzzyloc_core::map::resolve`]).
    #[error("{path}: key `map`: {error}")]
    Map {
        path: String,
        error: fuzzyloc_core::map::MapResolveError,
    },
    /// A key of an earlier version, refused with what replaced it.
    #[error("{path}: key `{key}` was removed: {replacement}")]
    Removed {
        path: String,
        key: String,
        replacement: &'static str,
    },
    /// A key in the core's radians, refused: the human interface is in degrees.
    #[error("{path}: key `{key}` was renamed to `{new_key}` ({unit})")]
    Renamed {
        path: String,
        key: String,
        new_key: String,
        unit: String,
    },
}
