//! The blocking drivers of the device process: a sans-IO state machine of the codecs bound to a
//! serial [`crate::serial::Link`] and a monotonic clock. They execute the state machine's actions
//! (writes, host baud changes, input flushes) and hand samples and events to the caller.

mod lms;
mod odometry;

pub use lms::LmsDriver;
pub use odometry::OdometryDriver;
