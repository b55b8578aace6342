//! Blocking LMS driver: a [`Session`] bound to a [`Link`] and a monotonic clock. It executes the
//! session's actions (writes, host baud changes, input flushes) and hands scans and events to
//! the caller. Used by the `fuzzyloc-hw` process and by the pty tests.

use std::time::Duration;

use fuzzyloc_codecs::sick::session::{Action, LmsScan, Session, SessionEvent};

use crate::serial::{Link, LinkError};

/// A session driving a link.
#[derive(Debug)]
pub struct LmsDriver<L: Link> {
    session: Session,
    link: L,
    buf: Vec<u8>,
    clock: fn() -> u64,
    started: bool,
}

impl<L: Link> LmsDriver<L> {
    /// `clock` returns monotonic nanoseconds (normally `fuzzyloc_shm::now_ns`).
    pub fn new(session: Session, link: L, clock: fn() -> u64) -> Self {
        Self {
            session,
            link,
            buf: vec![0u8; 4096],
            clock,
            started: false,
        }
    }

    pub fn session(&self) -> &Session {
        &self.session
    }

    pub fn session_mut(&mut self) -> &mut Session {
        &mut self.session
    }

    pub fn link_mut(&mut self) -> &mut L {
        &mut self.link
    }

    pub fn into_parts(self) -> (Session, L) {
        (self.session, self.link)
    }

    fn execute(
        &mut self,
        on_scan: &mut dyn FnMut(LmsScan) -> Option<LmsScan>,
        on_event: &mut dyn FnMut(&SessionEvent),
    ) -> Result<(), LinkError> {
        while let Some(a) = self.session.poll_action() {
            match a {
                Action::Write(b) => self.link.write_all(&b)?,
                Action::SetBaud(b) => self.link.set_baud(b)?,
                Action::FlushInput => self.link.clear_input()?,
                Action::Scan(s) => {
                    if let Some(back) = on_scan(s) {
                        self.session.recycle(back);
                    }
                }
                Action::Event(e) => on_event(&e),
            }
        }
        Ok(())
    }

    /// One cycle: start if needed, wait for bytes at most until the session's next deadline (or
    /// `max_wait`), feed them, run timers, execute actions. `on_scan` may return the scan to
    /// recycle its buffers.
    pub fn poll(
        &mut self,
        max_wait: Duration,
        on_scan: &mut dyn FnMut(LmsScan) -> Option<LmsScan>,
        on_event: &mut dyn FnMut(&SessionEvent),
    ) -> Result<(), LinkError> {
        if !self.started {
            self.started = true;
            self.session.start((self.clock)());
            self.execute(on_scan, on_event)?;
        }
        let now = (self.clock)();
        let wait = match self.session.next_deadline_ns() {
            Some(d) if d <= now => Duration::ZERO,
            Some(d) => Duration::from_nanos(d - now).min(max_wait),
            None => max_wait,
        };
        // Always read before running timers, even when a deadline has passed: if this process
        // was descheduled, the bytes waiting in the OS buffer must not be declared missing
        // (inter-byte timeout) or late (silence) before they are looked at.
        let n = {
            let wait = wait.max(Duration::from_millis(1));
            let mut buf = std::mem::take(&mut self.buf);
            let r = self.link.read_timeout(&mut buf, wait);
            let t = (self.clock)();
            if let Ok(n) = r {
                if n > 0 {
                    self.session.handle_bytes(t, &buf[..n]);
                }
            }
            self.buf = buf;
            r?
        };
        if n == 0 {
            self.session.tick((self.clock)());
        }
        self.execute(on_scan, on_event)
    }

    /// Restart initialisation (after a reconnect).
    pub fn restart(&mut self) {
        self.started = false;
    }

    /// Leave continuous mode (best effort) before closing.
    pub fn stop(&mut self) -> Result<(), LinkError> {
        self.session.stop((self.clock)());
        while let Some(a) = self.session.poll_action() {
            if let Action::Write(b) = a {
                self.link.write_all(&b)?;
            }
        }
        Ok(())
    }
}
