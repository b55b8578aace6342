//! Pseudo-terminals with stable symlinks (like socat's `link=`), and the host side's termios
//! speed read back from the master (the master sees the speed the host set on the slave, which
//! is how the emulator notices a baud mismatch).

use std::fs;
use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::path::{Path, PathBuf};

/// Why a pty or its link could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PtyError {
    #[error("openpty failed: {0}")]
    Open(io::Error),
    #[error("cannot configure pty {what}: {error}")]
    Configure {
        what: &'static str,
        error: io::Error,
    },
    #[error("cannot create symlink {link} → {target}: {error}")]
    Link {
        link: PathBuf,
        target: PathBuf,
        error: io::Error,
    },
    #[error("{link} exists and is not a symlink; refusing to replace it")]
    NotALink { link: PathBuf },
}

/// One pty pair. The emulator talks on the master; it keeps the slave open so the host can
/// close and reopen the device path without the master seeing EIO.
#[derive(Debug)]
pub struct Pty {
    master: OwnedFd,
    /// Always open, except for a moment in [`Pty::host_attached`].
    slave: Option<OwnedFd>,
    slave_path: PathBuf,
}

fn cvt(r: libc::c_int) -> io::Result<libc::c_int> {
    if r < 0 {
        Err(io::Error::last_os_error())
    } else {
        Ok(r)
    }
}

impl Pty {
    /// Opens a pty pair, puts the slave in raw mode at `initial_baud` (so nothing written
    /// before the host opens it is cooked) and makes the master non-blocking.
    pub fn open(initial_baud: u32) -> Result<Pty, PtyError> {
        let (mut m, mut s): (RawFd, RawFd) = (-1, -1);
        let mut name = [0 as libc::c_char; 128];
        // SAFETY: openpty writes two fds and a NUL-terminated name into the buffers given.
        cvt(unsafe {
            libc::openpty(
                &mut m,
                &mut s,
                name.as_mut_ptr(),
                std::ptr::null(),
                std::ptr::null(),
            )
        })
        .map_err(PtyError::Open)?;
        // SAFETY: openpty succeeded, so both fds are open and owned by nobody else.
        let (master, slave) = unsafe { (OwnedFd::from_raw_fd(m), OwnedFd::from_raw_fd(s)) };
        // SAFETY: `name` is NUL-terminated by openpty.
        let slave_path = PathBuf::from(
            unsafe { std::ffi::CStr::from_ptr(name.as_ptr()) }
                .to_string_lossy()
                .into_owned(),
        );
        let cfg = |what, r: io::Result<libc::c_int>| {
            r.map(|_| ())
                .map_err(|error| PtyError::Configure { what, error })
        };
        // SAFETY: termios is plain data; tcgetattr fills it for a valid fd.
        let mut t: libc::termios = unsafe { std::mem::zeroed() };
        cfg(
            "tcgetattr",
            cvt(unsafe { libc::tcgetattr(slave.as_raw_fd(), &mut t) }),
        )?;
        // SAFETY: t was initialised by tcgetattr.
        unsafe {
            libc::cfmakeraw(&mut t);
            libc::cfsetispeed(&mut t, speed_constant(initial_baud));
            libc::cfsetospeed(&mut t, speed_constant(initial_baud));
        }
        cfg(
            "tcsetattr",
            cvt(unsafe { libc::tcsetattr(slave.as_raw_fd(), libc::TCSANOW, &t) }),
        )?;
        // SAFETY: fcntl on a valid fd.
        let flags =
            cvt(unsafe { libc::fcntl(master.as_raw_fd(), libc::F_GETFL) }).map_err(|error| {
                PtyError::Configure {
                    what: "F_GETFL",
                    error,
                }
            })?;
        cfg(
            "O_NONBLOCK",
            cvt(unsafe {
                libc::fcntl(master.as_raw_fd(), libc::F_SETFL, flags | libc::O_NONBLOCK)
            }),
        )?;
        Ok(Pty {
            master,
            slave: Some(slave),
            slave_path,
        })
    }

    /// The slave device (`/dev/pts/N`) the host opens (through the symlink).
    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    pub fn master_fd(&self) -> RawFd {
        self.master.as_raw_fd()
    }

    /// Non-blocking read of what the host wrote. `Ok(0)` when nothing is pending.
    pub fn read(&self, buf: &mut [u8]) -> io::Result<usize> {
        // SAFETY: buf is valid for buf.len() bytes.
        let n = unsafe { libc::read(self.master.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len()) };
        if n < 0 {
            let e = io::Error::last_os_error();
            return if e.kind() == io::ErrorKind::WouldBlock {
                Ok(0)
            } else {
                Err(e)
            };
        }
        Ok(n as usize)
    }

    /// Non-blocking write towards the host. Bytes the tty cannot take (nobody reads, the buffer
    /// is full) are lost, like bytes on a real line nobody listens to; returns how many went in.
    pub fn write(&self, bytes: &[u8]) -> io::Result<usize> {
        let mut done = 0;
        while done < bytes.len() {
            // SAFETY: the slice is valid for its length.
            let n = unsafe {
                libc::write(
                    self.master.as_raw_fd(),
                    bytes[done..].as_ptr().cast(),
                    bytes.len() - done,
                )
            };
            if n < 0 {
                let e = io::Error::last_os_error();
                if e.kind() == io::ErrorKind::WouldBlock {
                    return Ok(done);
                }
                if e.kind() == io::ErrorKind::Interrupted {
                    continue;
                }
                return Err(e);
            }
            done += n as usize;
        }
        Ok(done)
    }

    /// Whether bytes written towards the host are still waiting for it to read them. `poll` on
    /// the slave first hands the line discipline what the kernel still holds for it (a plain
    /// `FIONREAD` right after a write often reports 0 for bytes that are on their way).
    pub fn host_has_unread(&self) -> io::Result<bool> {
        let Some(slave) = &self.slave else {
            return Ok(false);
        };
        let mut fd = libc::pollfd {
            fd: slave.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd, no timeout.
        cvt(unsafe { libc::poll(&mut fd, 1, 0) })?;
        Ok(fd.revents & libc::POLLIN != 0)
    }

    /// Whether a host has the device open. The master reports a hang-up only once no slave fd
    /// is open, so the emulator's own is closed for the check and opened again after it; a host
    /// that closes the device at that moment sees nothing of it, but for the emulator it is as
    /// if the host had gone a moment earlier (use it at the end of a run).
    ///
    /// A host that holds the line exclusively (TIOCEXCL, as serial libraries open it) refuses
    /// any further open to a process without CAP_SYS_ADMIN: that refusal is the answer, and
    /// the emulator's own fd is never given up for it.
    pub fn host_attached(&mut self) -> io::Result<bool> {
        match self.open_slave() {
            Err(e) if e.raw_os_error() == Some(libc::EBUSY) => return Ok(true),
            Err(e) => return Err(e),
            Ok(probe) => drop(probe),
        }
        self.slave = None;
        let mut fd = libc::pollfd {
            fd: self.master.as_raw_fd(),
            events: 0,
            revents: 0,
        };
        // SAFETY: one valid pollfd, no timeout (POLLHUP is reported whatever `events` asks).
        let polled = cvt(unsafe { libc::poll(&mut fd, 1, 0) });
        let reopened = self.open_slave();
        match reopened {
            Ok(slave) => self.slave = Some(slave),
            // A host opened it exclusively in between: it is attached (the emulator goes on
            // without its own fd, as `host_has_unread` then says nothing is unread).
            Err(e) if e.raw_os_error() == Some(libc::EBUSY) => return Ok(true),
            Err(e) => return Err(e),
        }
        polled?;
        Ok(fd.revents & libc::POLLHUP == 0)
    }

    /// A new fd on the slave side (no controlling terminal, non-blocking).
    fn open_slave(&self) -> io::Result<OwnedFd> {
        use std::os::unix::fs::OpenOptionsExt;
        let slave = fs::OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(libc::O_NOCTTY | libc::O_NONBLOCK)
            .open(&self.slave_path)?;
        Ok(slave.into())
    }

    /// The output speed the host side has set on the line (termios2 `c_ospeed`, or the
    /// classic `Bxxx` constant), in bits per second.
    pub fn host_baud(&self) -> Option<u32> {
        // SAFETY: termios2 is plain data and TCGETS2 fills it for a tty fd.
        let mut t2: libc::termios2 = unsafe { std::mem::zeroed() };
        let r = unsafe { libc::ioctl(self.master.as_raw_fd(), libc::TCGETS2 as _, &mut t2) };
        if r < 0 {
            return None;
        }
        if t2.c_cflag & libc::CBAUD == libc::BOTHER {
            return Some(t2.c_ospeed);
        }
        baud_of_constant(t2.c_cflag & libc::CBAUD)
    }
}

fn speed_constant(baud: u32) -> libc::speed_t {
    match baud {
        9600 => libc::B9600,
        19200 => libc::B19200,
        38400 => libc::B38400,
        57600 => libc::B57600,
        115200 => libc::B115200,
        500000 => libc::B500000,
        _ => libc::B9600,
    }
}

fn baud_of_constant(c: libc::tcflag_t) -> Option<u32> {
    Some(match c {
        libc::B9600 => 9600,
        libc::B19200 => 19200,
        libc::B38400 => 38400,
        libc::B57600 => 57600,
        libc::B115200 => 115200,
        libc::B230400 => 230400,
        libc::B500000 => 500000,
        libc::B0 => 0,
        _ => return None,
    })
}

/// A symlink at a stable path pointing at the current pty; removed on drop.
#[derive(Debug)]
pub struct Link {
    path: PathBuf,
}

impl Link {
    /// Points `path` at `target`, atomically replacing an older symlink (never a regular file).
    /// Creates the parent directory if needed.
    pub fn create(path: &Path, target: &Path) -> Result<Link, PtyError> {
        let err = |error| PtyError::Link {
            link: path.into(),
            target: target.into(),
            error,
        };
        if let Ok(m) = fs::symlink_metadata(path) {
            if !m.file_type().is_symlink() {
                return Err(PtyError::NotALink { link: path.into() });
            }
        }
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            fs::create_dir_all(dir).map_err(err)?;
        }
        let tmp = path.with_file_name(format!(
            ".{}.{}.tmp",
            path.file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default(),
            std::process::id()
        ));
        let _ = fs::remove_file(&tmp);
        std::os::unix::fs::symlink(target, &tmp).map_err(err)?;
        fs::rename(&tmp, path).map_err(err)?;
        Ok(Link { path: path.into() })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        let _ = fs::remove_file(&self.path);
    }
}

/// A pty published at a stable path: the unit that an unplug removes and a replug recreates.
#[derive(Debug)]
pub struct PtyDevice {
    pub pty: Pty,
    pub link: Link,
}

impl PtyDevice {
    pub fn open(path: &Path, initial_baud: u32) -> Result<PtyDevice, PtyError> {
        let pty = Pty::open(initial_baud)?;
        let link = Link::create(path, pty.slave_path())?;
        Ok(PtyDevice { pty, link })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Read, Write};

    #[test]
    fn bytes_cross_the_pty_unchanged_and_the_host_speed_is_visible() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("dev/lms0");
        let mut dev = PtyDevice::open(&path, 9600).unwrap();
        assert_eq!(fs::read_link(&path).unwrap(), dev.pty.slave_path());
        assert_eq!(dev.pty.host_baud(), Some(9600));
        let mut host = serialport::new(path.to_string_lossy(), 500_000)
            .timeout(std::time::Duration::from_millis(500))
            .open_native()
            .unwrap();
        assert_eq!(dev.pty.host_baud(), Some(500_000));
        let bin = [0x02u8, 0x00, 0x0A, 0x0D, 0x11, 0x13, 0x80, 0xFF];
        assert_eq!(dev.pty.write(&bin).unwrap(), bin.len());
        assert!(dev.pty.host_has_unread().unwrap(), "written, not read yet");
        let mut got = [0u8; 8];
        host.read_exact(&mut got).unwrap();
        assert_eq!(got, bin);
        assert!(
            !dev.pty.host_has_unread().unwrap(),
            "the host read every byte"
        );
        host.write_all(&bin).unwrap();
        // Until the bytes arrive; the time limit is a watchdog for a hang only.
        let (mut buf, mut n) = ([0u8; 64], 0);
        let watchdog = std::time::Instant::now() + std::time::Duration::from_secs(30);
        while n < 8 && std::time::Instant::now() < watchdog {
            n += dev.pty.read(&mut buf[n..]).unwrap();
        }
        assert_eq!(buf[..n], bin);
        // The host is there; once it has gone, the master sees it (and the emulator's own
        // slave fd is open again after each check: what it writes is still taken).
        assert!(dev.pty.host_attached().unwrap());
        drop(host);
        assert!(!dev.pty.host_attached().unwrap());
        assert_eq!(dev.pty.write(&bin).unwrap(), bin.len());
        assert!(dev.pty.host_has_unread().unwrap());
        drop(dev);
        assert!(
            fs::symlink_metadata(&path).is_err(),
            "link removed with the device"
        );
    }

    #[test]
    fn refuses_to_replace_a_regular_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("lms0");
        fs::write(&path, b"x").unwrap();
        assert!(matches!(
            PtyDevice::open(&path, 9600),
            Err(PtyError::NotALink { .. })
        ));
    }
}
