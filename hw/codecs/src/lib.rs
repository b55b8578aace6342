//! fuzzyloc-codecs: the sans-IO device protocols. Bytes and time are passed in, frames, samples
//! and the bytes to write come out; nothing here opens a port, reads a clock or blocks.
//! The device process (`fuzzyloc-hw`) binds them to serial ports, the emulators
//! (`fuzzyloc-emu`) answer with them, so the two cannot drift apart.

/// ros_arduino_bridge text protocol.
pub mod arduino;
/// The odometry-source trait shared by both encoder bridges, and dead reckoning.
pub mod odometry;
/// iRobot rFLEX protocol.
pub mod rflex;
/// SICK LMS 2xx telegrams, deframer, session state machine.
pub mod sick;
