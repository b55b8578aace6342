//! The exit-code contract of the workspace's binaries: 0 ok, 1 runtime failure, 2 usage or
//! configuration error. A systemd unit with `RestartPreventExitStatus=2`
//! then stops instead of looping on a configuration that cannot work.
//!
//! A binary marks an error as a usage error by wrapping it in [`UsageError`] (usually through
//! [`UsageResultExt::usage`]); its `main` asks [`exit_code`] which code to return.

use std::fmt;

/// An error in the command line or the configuration: retrying cannot help (exit code 2).
/// Holds the whole message (the cause chain flattened once, so it never repeats itself).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

impl UsageError {
    pub fn new(msg: impl fmt::Display) -> Self {
        Self(msg.to_string())
    }
}

/// `.usage()` on a result: its error becomes a [`UsageError`].
pub trait UsageResultExt<T> {
    fn usage(self) -> anyhow::Result<T>;
}

impl<T, E: Into<anyhow::Error>> UsageResultExt<T> for Result<T, E> {
    fn usage(self) -> anyhow::Result<T> {
        self.map_err(|e| anyhow::Error::new(UsageError(format!("{:#}", e.into()))))
    }
}

/// The process exit code for an error: 2 when a [`UsageError`] or a refused iceoryx2 directory
/// ([`fuzzyloc_shm::services::ServiceError::IpcDir`], the environment's configuration) is
/// anywhere in it, else 1.
pub fn exit_code(e: &anyhow::Error) -> u8 {
    use fuzzyloc_shm::services::ServiceError;
    let config = |c: &(dyn std::error::Error + 'static)| {
        c.is::<UsageError>()
            || matches!(
                c.downcast_ref(),
                Some(ServiceError::IpcDir { .. } | ServiceError::IpcPrefix { .. })
            )
    };
    if e.chain().any(config) {
        2
    } else {
        1
    }
}

/// A number for a message: plain when it reads well, else 4 significant digits in exponent
/// form, so a refusal of `1e300` never prints 300 digits.
pub fn num(v: f64) -> String {
    fuzzyloc_shm::short_number(v)
}

/// Bails out of the current function with a usage error (`format!` arguments).
#[macro_export]
macro_rules! usage_bail {
    ($($arg:tt)*) => {
        return Err(::anyhow::Error::new($crate::UsageError(format!($($arg)*))))
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;

    #[test]
    fn usage_errors_exit_2_through_context_and_others_exit_1() {
        let e: anyhow::Result<()> = Err(anyhow::anyhow!("bad key")).usage();
        let e = e.context("loading robot.toml").unwrap_err();
        assert_eq!(exit_code(&e), 2);
        assert_eq!(format!("{e:#}"), "loading robot.toml: bad key");
        assert_eq!(exit_code(&anyhow::anyhow!("port vanished")), 1);
    }

    #[test]
    fn numbers_in_messages_are_short() {
        assert_eq!(num(0.42), "0.42");
        assert_eq!(num(f64::NAN), "NaN");
        assert_eq!(num(1e300), "1.000e300");
        assert_eq!(num(-1e-300), "-1.000e-300");
        assert_eq!(num(0.0), "0");
    }
}
