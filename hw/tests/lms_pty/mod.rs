//! The pty side of the device tests: a raw pseudo-terminal pair, the rate the host set read back
//! from the master, and the scripted LMS peer ([`FakeLms`], shared with the codecs' session
//! tests) serving on the master like a real LMS on its UART: it listens only at its current
//! rate and stays silent while the host's rate differs.
#![allow(dead_code)]

use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

#[path = "../../codecs/tests/fake_lms/mod.rs"]
mod fake_lms;

pub use fake_lms::FakeLms;

/// A pseudo-terminal pair in raw mode: (master, slave, slave path). Neither end is inherited by
/// a spawned process, or an "unplug" (closing both ends) could never hang the process up.
pub fn openpty_raw() -> (OwnedFd, OwnedFd, PathBuf) {
    let (mut m, mut s) = (-1, -1);
    // SAFETY: libc calls on fds we own; termios is filled by tcgetattr before use.
    unsafe {
        assert_eq!(
            libc::openpty(
                &mut m,
                &mut s,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null()
            ),
            0,
            "openpty: {}",
            std::io::Error::last_os_error()
        );
        libc::fcntl(m, libc::F_SETFD, libc::FD_CLOEXEC);
        libc::fcntl(s, libc::F_SETFD, libc::FD_CLOEXEC);
        let mut t: libc::termios = std::mem::zeroed();
        assert_eq!(libc::tcgetattr(s, &mut t), 0);
        libc::cfmakeraw(&mut t);
        assert_eq!(libc::tcsetattr(s, libc::TCSANOW, &t), 0);
        let name = std::ffi::CStr::from_ptr(libc::ttyname(s))
            .to_string_lossy()
            .into_owned();
        (
            OwnedFd::from_raw_fd(m),
            OwnedFd::from_raw_fd(s),
            PathBuf::from(name),
        )
    }
}

/// The rate the slave side is set to, read through the master (0 if it cannot be read).
pub fn speed(fd: &OwnedFd) -> u32 {
    // SAFETY: TCGETS2 fills a termios2 we own.
    unsafe {
        let mut t: libc::termios2 = std::mem::zeroed();
        if libc::ioctl(fd.as_raw_fd(), libc::TCGETS2, &mut t) != 0 {
            return 0;
        }
        t.c_ospeed
    }
}

/// Writes all of `b`, or stops early when the other side has closed.
pub fn write_fd(fd: &OwnedFd, b: &[u8]) {
    let mut off = 0;
    while off < b.len() {
        // SAFETY: write from a live slice to an fd we own.
        let n = unsafe { libc::write(fd.as_raw_fd(), b[off..].as_ptr().cast(), b.len() - off) };
        if n <= 0 {
            return;
        }
        off += n as usize;
    }
}

/// Reads what arrives within `timeout_ms` (0 bytes on a timeout or an error).
pub fn read_fd(fd: &OwnedFd, timeout_ms: i32, buf: &mut [u8]) -> usize {
    let mut p = libc::pollfd {
        fd: fd.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: poll/read on an fd we own into a live buffer.
    unsafe {
        if libc::poll(&mut p, 1, timeout_ms) <= 0 || p.revents & libc::POLLIN == 0 {
            return 0;
        }
        libc::read(fd.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len()).max(0) as usize
    }
}

/// A [`FakeLms`] on a pty master, stepped by the test's peer thread.
pub struct PtyLms {
    pub lms: FakeLms,
    /// Time between two scans while streaming.
    pub scan_period: Duration,
    next_scan: Instant,
    buf: [u8; 2048],
}

impl PtyLms {
    pub fn new(lms: FakeLms, scan_period: Duration) -> Self {
        Self {
            lms,
            scan_period,
            next_scan: Instant::now(),
            buf: [0; 2048],
        }
    }

    /// One turn: waits up to 2 ms for the host's bytes and answers them if the host's rate is
    /// the peer's (replies go out at the rate the command came in), then, while streaming, sends
    /// the next scan when it is due and the rates match. Returns the values of the scan sent.
    /// A peer that fell behind (a stalled thread, an unplug) skips the scans it missed instead
    /// of sending them in a burst.
    pub fn step(&mut self, master: &OwnedFd) -> Option<Vec<u16>> {
        let n = read_fd(master, 2, &mut self.buf);
        let host = speed(master);
        if n > 0 && host == self.lms.baud.bits_per_s() {
            for (baud, bytes) in self.lms.receive(&self.buf[..n]) {
                assert_eq!(
                    baud.bits_per_s(),
                    host,
                    "replies go out at the current rate"
                );
                write_fd(master, &bytes);
            }
        }
        let now = Instant::now();
        if !self.lms.streaming || now < self.next_scan {
            return None;
        }
        self.next_scan = (self.next_scan + self.scan_period).max(now);
        if host != self.lms.baud.bits_per_s() {
            return None;
        }
        let mut f = Vec::new();
        let values = self.lms.scan(&mut f);
        write_fd(master, &f);
        Some(values)
    }

    /// Steps until `stop`, recording every scan sent in `sent`; after `stop`, serves until the
    /// host's last command (leave continuous mode) is read, not for a fixed moment, as the tests
    /// assert it arrived. A watchdog bounds that at 10 s.
    pub fn serve(&mut self, master: &OwnedFd, stop: &AtomicBool, sent: &Mutex<Vec<Vec<u16>>>) {
        let mut stopping_since = None;
        loop {
            if stop.load(Ordering::Relaxed) {
                let since = *stopping_since.get_or_insert_with(Instant::now);
                if !self.lms.streaming || since.elapsed() > Duration::from_secs(10) {
                    return;
                }
            }
            if let Some(values) = self.step(master) {
                sent.lock().unwrap().push(values);
            }
        }
    }
}
