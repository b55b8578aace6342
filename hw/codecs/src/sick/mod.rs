//! SICK LMS 2xx over RS-232/RS-422: telegram codec ([`protocol`]), streaming deframer
//! ([`deframer`], re-exported by `protocol`) and the sans-IO session state machine
//! ([`session`]). The blocking driver that binds a session to a serial port is
//! `fuzzyloc_hw::driver::LmsDriver`.

pub mod deframer;
pub mod protocol;
pub mod session;
