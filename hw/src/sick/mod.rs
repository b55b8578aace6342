//! SICK LMS 2xx over RS-232/RS-422: telegram codec ([`protocol`]), streaming deframer
//! ([`deframer`], re-exported by `protocol`), the sans-IO session state machine ([`session`]) and
//! the blocking driver that binds a session to a serial port ([`driver`]).

pub mod deframer;
pub mod driver;
pub mod protocol;
pub mod session;
