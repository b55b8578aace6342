//! Serial port I/O for the device bridges: raw 8N1, any rate the driver supports (500000 on Linux
//! via termios2/BOTHER in the `serialport` crate), exclusive open (TIOCEXCL + flock), read
//! timeouts, and errors that say what to do. Reconnection is driven by the caller with
//! [`Backoff`] (USB-serial adapters vanish and come back under the same or a new path).

use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use serialport::{DataBits, FlowControl, Parity, SerialPort, StopBits, TTYPort};
use thiserror::Error;

/// Why a port could not be opened. Each message tells the operator what to do.
#[derive(Debug, Error)]
pub enum OpenError {
    #[error(
        "{path}: no such device. Is the adapter plugged in? List candidates with \
         `ls -l /dev/serial/by-id/` (USB) or `ls /dev/ttyS* /dev/ttyUSB*`."
    )]
    NotFound { path: PathBuf },
    #[error(
        "{path}: permission denied. Add your user to the group owning the device ({group}): \
         `sudo usermod -aG {group} $USER`, then log out and in again."
    )]
    PermissionDenied { path: PathBuf, group: String },
    #[error(
        "{path}: the port is busy (exclusively opened by {holders}). Stop that program first."
    )]
    Busy { path: PathBuf, holders: String },
    #[error("{path}: cannot set {baud} baud: {detail}")]
    Baud {
        path: PathBuf,
        baud: u32,
        detail: String,
    },
    #[error("{path}: cannot open: {detail}")]
    Other { path: PathBuf, detail: String },
}

/// A failure on an open port.
#[derive(Debug, Error)]
pub enum LinkError {
    #[error("{path}: device disconnected or failed ({detail}); will reconnect")]
    Disconnected { path: PathBuf, detail: String },
    #[error("{path}: cannot switch to {baud} baud: {detail}")]
    Baud {
        path: PathBuf,
        baud: u32,
        detail: String,
    },
}

/// What a device driver needs from a byte link (a real port, a pty, or a test double).
pub trait Link {
    /// Reads what is available, waiting at most `timeout`; `Ok(0)` on timeout.
    fn read_timeout(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, LinkError>;
    fn write_all(&mut self, bytes: &[u8]) -> Result<(), LinkError>;
    fn set_baud(&mut self, baud: u32) -> Result<(), LinkError>;
    /// Discards unread input.
    fn clear_input(&mut self) -> Result<(), LinkError>;
}

/// Options for [`SerialLink::open`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SerialOptions {
    pub baud: u32,
    pub exclusive: bool,
    /// Pause after every written byte (sicktoolbox uses 55 µs at high rates); 0 = none.
    pub inter_byte_delay_us: u32,
}

impl Default for SerialOptions {
    fn default() -> Self {
        Self {
            baud: 9600,
            exclusive: true,
            inter_byte_delay_us: 0,
        }
    }
}

/// An open serial port in raw 8N1 mode.
#[derive(Debug)]
pub struct SerialLink {
    port: TTYPort,
    path: PathBuf,
    opts: SerialOptions,
}

fn group_of(path: &Path) -> String {
    use std::os::unix::fs::MetadataExt;
    let Ok(meta) = std::fs::metadata(path) else {
        return "dialout".into();
    };
    let gid = meta.gid();
    std::fs::read_to_string("/etc/group")
        .ok()
        .and_then(|g| {
            g.lines().find_map(|l| {
                let mut f = l.split(':');
                let name = f.next()?;
                let _ = f.next();
                (f.next()?.parse::<u32>().ok()? == gid).then(|| name.to_string())
            })
        })
        .unwrap_or_else(|| "dialout".into())
}

/// Processes that have `path` open, as "pid 123 (minicom)" strings, by scanning /proc/*/fd.
/// Best effort: other users' processes are invisible without privileges.
pub fn holders_of(path: &Path) -> Vec<String> {
    let Ok(target) = std::fs::canonicalize(path) else {
        return Vec::new();
    };
    let me = std::process::id();
    let mut out = Vec::new();
    let Ok(procs) = std::fs::read_dir("/proc") else {
        return out;
    };
    for p in procs.flatten() {
        let Some(pid) = p.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(fds) = std::fs::read_dir(p.path().join("fd")) else {
            continue;
        };
        if fds
            .flatten()
            .any(|fd| std::fs::read_link(fd.path()).is_ok_and(|l| l == target))
        {
            let comm = std::fs::read_to_string(p.path().join("comm")).unwrap_or_default();
            let who = if pid == me { ", this process" } else { "" };
            out.push(format!("pid {pid} ({}{who})", comm.trim()));
        }
    }
    out
}

/// Maps a `serialport` open error to an [`OpenError`] with advice.
pub fn classify_open_error(path: &Path, e: &serialport::Error) -> OpenError {
    use serialport::ErrorKind as K;
    let path_buf = path.to_path_buf();
    match e.kind() {
        K::Io(io::ErrorKind::NotFound) => OpenError::NotFound { path: path_buf },
        K::Io(io::ErrorKind::PermissionDenied) => OpenError::PermissionDenied {
            path: path_buf,
            group: group_of(path),
        },
        K::NoDevice if !path.exists() => OpenError::NotFound { path: path_buf },
        K::NoDevice => {
            let h = holders_of(path);
            let holders = if h.is_empty() {
                "another process (not visible to this user)".to_string()
            } else {
                h.join(", ")
            };
            OpenError::Busy {
                path: path_buf,
                holders,
            }
        }
        _ => OpenError::Other {
            path: path_buf,
            detail: e.to_string(),
        },
    }
}

impl SerialLink {
    /// Opens `path` raw 8N1 at `opts.baud`, exclusively unless disabled.
    pub fn open(path: &Path, opts: SerialOptions) -> Result<Self, OpenError> {
        let port = serialport::new(path.to_string_lossy(), opts.baud)
            .data_bits(DataBits::Eight)
            .parity(Parity::None)
            .stop_bits(StopBits::One)
            .flow_control(FlowControl::None)
            .timeout(Duration::from_millis(50))
            .open_native()
            .map_err(|e| classify_open_error(path, &e))?;
        let mut link = Self {
            port,
            path: path.to_path_buf(),
            opts: opts.clone(),
        };
        if !opts.exclusive {
            link.port
                .set_exclusive(false)
                .map_err(|e| OpenError::Other {
                    path: path.to_path_buf(),
                    detail: format!("cannot drop exclusive access: {e}"),
                })?;
        }
        Ok(link)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn disconnected(&self, e: impl std::fmt::Display) -> LinkError {
        LinkError::Disconnected {
            path: self.path.clone(),
            detail: e.to_string(),
        }
    }
}

impl Link for SerialLink {
    fn read_timeout(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, LinkError> {
        let t = timeout.max(Duration::from_millis(1));
        if self.port.timeout() != t {
            self.port.set_timeout(t).map_err(|e| self.disconnected(e))?;
        }
        match self.port.read(buf) {
            Ok(0) => Err(self.disconnected("end of file")),
            Ok(n) => Ok(n),
            Err(e)
                if e.kind() == io::ErrorKind::TimedOut || e.kind() == io::ErrorKind::WouldBlock =>
            {
                Ok(0)
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => Ok(0),
            Err(e) => Err(self.disconnected(e)),
        }
    }

    fn write_all(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        if self.opts.inter_byte_delay_us == 0 {
            self.port
                .write_all(bytes)
                .map_err(|e| self.disconnected(e))?;
        } else {
            let d = Duration::from_micros(self.opts.inter_byte_delay_us as u64);
            for b in bytes {
                self.port
                    .write_all(std::slice::from_ref(b))
                    .map_err(|e| self.disconnected(e))?;
                std::thread::sleep(d);
            }
        }
        self.port.flush().map_err(|e| self.disconnected(e))
    }

    fn set_baud(&mut self, baud: u32) -> Result<(), LinkError> {
        self.port.set_baud_rate(baud).map_err(|e| LinkError::Baud {
            path: self.path.clone(),
            baud,
            detail: e.to_string(),
        })?;
        self.opts.baud = baud;
        Ok(())
    }

    fn clear_input(&mut self) -> Result<(), LinkError> {
        self.port
            .clear(serialport::ClearBuffer::Input)
            .map_err(|e| self.disconnected(e))
    }
}

/// Exponential reconnect backoff: `min`, doubling up to `max`; `reset` after a good connection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Backoff {
    pub min: Duration,
    pub max: Duration,
    current: Duration,
    pub attempts: u32,
}

impl Backoff {
    pub fn new(min: Duration, max: Duration) -> Self {
        Self {
            min,
            max,
            current: min,
            attempts: 0,
        }
    }

    /// The pause before the next attempt.
    pub fn next_delay(&mut self) -> Duration {
        let d = self.current;
        self.current = (self.current * 2).min(self.max);
        self.attempts += 1;
        d
    }

    pub fn reset(&mut self) {
        self.current = self.min;
        self.attempts = 0;
    }
}

impl Default for Backoff {
    fn default() -> Self {
        Self::new(Duration::from_millis(100), Duration::from_secs(5))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_to_the_cap_and_resets() {
        let mut b = Backoff::new(Duration::from_millis(100), Duration::from_millis(500));
        let d: Vec<u64> = (0..5).map(|_| b.next_delay().as_millis() as u64).collect();
        assert_eq!(d, vec![100, 200, 400, 500, 500]);
        b.reset();
        assert_eq!(b.next_delay(), Duration::from_millis(100));
    }

    #[test]
    fn missing_device_says_how_to_find_one() {
        let e = SerialLink::open(
            Path::new("/dev/does-not-exist-h3"),
            SerialOptions::default(),
        )
        .unwrap_err();
        assert!(matches!(e, OpenError::NotFound { .. }), "{e:?}");
        assert!(e.to_string().contains("/dev/serial/by-id"));
    }

    #[test]
    fn permission_error_names_the_group() {
        let e = serialport::Error::new(
            serialport::ErrorKind::Io(io::ErrorKind::PermissionDenied),
            "Permission denied",
        );
        let msg = classify_open_error(Path::new("/dev/null"), &e).to_string();
        assert!(
            msg.contains("usermod -aG") && msg.contains("permission denied"),
            "{msg}"
        );
    }
}
