//! fuzzyloc-hw: the device side. Sans-IO protocol codecs (no I/O, no clock: bytes and time are
//! passed in), serial adapters, the simulated world and the device emulators.

/// ros_arduino_bridge text protocol (owner: issue #4).
pub mod arduino;
/// CARMEN log reader (owner: issue #8).
pub mod carmen;
/// Serial device emulators on pseudo-terminals (owner: issue #5).
pub mod emu;
/// The odometry-source trait shared by both encoder bridges (owner: issue #4).
pub mod odometry;
/// iceoryx2 publishers shared by `fuzzyloc-hw`, replay and the emulator (owner: issue #4).
pub mod publish;
/// iRobot rFLEX protocol (owner: issue #4).
pub mod rflex;
/// Serial port I/O, reconnect with backoff (owner: issue #4).
pub mod serial;
/// SICK LMS 2xx telegrams, deframer, session state machine (owner: issue #4).
pub mod sick;
/// The simulated world: robot kinematics, encoders, laser model (owner: issue #5).
pub mod sim;
/// Exit codes of the binaries: usage and configuration errors exit 2 (issue #14).
pub mod usage;
