//! [`OdometryDriver`]: an odometry source of the codecs bound to a serial [`Link`] and a
//! monotonic clock.

use fuzzyloc_codecs::odometry::{OdometryEvent, OdometrySample, OdometrySource};

use crate::serial::{Link, LinkError};

/// A source bound to a [`Link`] and a monotonic clock (blocking, like
/// [`super::LmsDriver`]).
#[derive(Debug)]
pub struct OdometryDriver<S: OdometrySource, L: Link> {
    source: S,
    link: L,
    buf: Vec<u8>,
    clock: fn() -> u64,
    started: bool,
}

impl<S: OdometrySource, L: Link> OdometryDriver<S, L> {
    pub fn new(source: S, link: L, clock: fn() -> u64) -> Self {
        Self {
            source,
            link,
            buf: vec![0u8; 1024],
            clock,
            started: false,
        }
    }

    pub fn source(&self) -> &S {
        &self.source
    }

    pub fn into_parts(self) -> (S, L) {
        (self.source, self.link)
    }

    fn flush(
        &mut self,
        on_sample: &mut dyn FnMut(OdometrySample),
        on_event: &mut dyn FnMut(&OdometryEvent),
    ) -> Result<(), LinkError> {
        while let Some(b) = self.source.poll_write() {
            self.link.write_all(&b)?;
        }
        while let Some(s) = self.source.poll_sample() {
            on_sample(s);
        }
        while let Some(e) = self.source.poll_event() {
            on_event(&e);
        }
        Ok(())
    }

    /// One cycle: wait for bytes at most until the next deadline or `max_wait`.
    pub fn poll(
        &mut self,
        max_wait: std::time::Duration,
        on_sample: &mut dyn FnMut(OdometrySample),
        on_event: &mut dyn FnMut(&OdometryEvent),
    ) -> Result<(), LinkError> {
        if !self.started {
            self.started = true;
            let now = (self.clock)();
            self.source.start(now);
            self.source.tick(now);
            self.flush(on_sample, on_event)?;
        }
        let now = (self.clock)();
        let wait = match self.source.next_deadline_ns() {
            Some(d) if d <= now => std::time::Duration::ZERO,
            Some(d) => std::time::Duration::from_nanos(d - now).min(max_wait),
            None => max_wait,
        };
        // Read before running timers even when a deadline passed (see LmsDriver::poll).
        {
            let wait = wait.max(std::time::Duration::from_millis(1));
            let mut buf = std::mem::take(&mut self.buf);
            let r = self.link.read_timeout(&mut buf, wait);
            let t = (self.clock)();
            if let Ok(n) = r {
                if n > 0 {
                    self.source.handle_bytes(t, &buf[..n]);
                }
            }
            self.buf = buf;
            r?;
        }
        self.source.tick((self.clock)());
        self.flush(on_sample, on_event)
    }

    /// Restart the protocol (after a reconnect).
    pub fn restart(&mut self) {
        self.started = false;
    }

    /// Sends the source's shutdown bytes (best effort).
    pub fn stop(&mut self) -> Result<(), LinkError> {
        let b = self.source.shutdown_bytes();
        if !b.is_empty() {
            self.link.write_all(&b)?;
        }
        Ok(())
    }
}
