//! Which `tracing` filter the daemon logs with. `RUST_LOG` works as for every other binary of
//! the workspace; `FUZZYLOC_LOG`, the daemon's older variable, stays as an alias and wins when
//! both are set (it is the more specific one: a unit that sets it means this daemon).

/// Default filter when neither variable is set.
pub const DEFAULT_FILTER: &str = "info";

/// The filter directives and the variable they came from: `FUZZYLOC_LOG`, else `RUST_LOG`,
/// else [`DEFAULT_FILTER`]. An empty variable counts as unset.
pub fn filter_spec(fuzzyloc_log: Option<&str>, rust_log: Option<&str>) -> (String, &'static str) {
    let set = |v: Option<&str>| v.map(str::trim).filter(|s| !s.is_empty()).map(String::from);
    if let Some(v) = set(fuzzyloc_log) {
        (v, "FUZZYLOC_LOG")
    } else if let Some(v) = set(rust_log) {
        (v, "RUST_LOG")
    } else {
        (DEFAULT_FILTER.to_string(), "default")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rust_log_works_and_fuzzyloc_log_wins_when_both_are_set() {
        assert_eq!(
            filter_spec(None, Some("debug")),
            ("debug".into(), "RUST_LOG")
        );
        assert_eq!(
            filter_spec(Some("warn"), Some("debug")),
            ("warn".into(), "FUZZYLOC_LOG")
        );
        assert_eq!(
            filter_spec(Some(" "), Some("trace")),
            ("trace".into(), "RUST_LOG")
        );
        assert_eq!(filter_spec(None, None), ("info".into(), "default"));
    }
}
