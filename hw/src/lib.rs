//! fuzzyloc-hw: the device side. Sans-IO protocol codecs (no I/O, no clock: bytes and time are
//! passed in), serial adapters, the simulated world and the device emulators.

/// ros_arduino_bridge text protocol.
pub mod arduino;
/// CARMEN log reader and writer.
pub mod carmen;
/// Serial device emulators on pseudo-terminals.
pub mod emu;
/// The odometry-source trait shared by both encoder bridges.
pub mod odometry;
/// iceoryx2 publishers shared by `fuzzyloc-hw`, replay and the emulator.
pub mod publish;
/// Recording live scans, odometry and truth as a CARMEN log (`fuzzyloc-hw record`).
pub mod record;
/// iRobot rFLEX protocol.
pub mod rflex;
/// Serial port I/O, reconnect with backoff.
pub mod serial;
/// SICK LMS 2xx telegrams, deframer, session state machine.
pub mod sick;
/// The simulated world: robot kinematics, encoders, laser model.
pub mod sim;
/// Exit codes of the binaries: usage and configuration errors exit 2.
pub mod usage;
