//! fuzzyloc-hw: the device process. It binds the sans-IO codecs (`fuzzyloc-codecs`) to serial
//! ports and publishes what they decode over iceoryx2; the `fuzzyloc-hw` binary (`run`,
//! `decode`, `replay`, `record`) is built on this library.

/// Blocking drivers: the LMS session and an odometry source bound to a serial link.
pub mod driver;
/// iceoryx2 publishers shared by `fuzzyloc-hw run` and `fuzzyloc-hw replay`.
pub mod publish;
/// Recording live scans, odometry and truth as a CARMEN log (`fuzzyloc-hw record`).
pub mod record;
/// Serial port I/O, reconnect with backoff.
pub mod serial;
