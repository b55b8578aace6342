//! fuzzyloc-core: the algorithm of Herrero-Pérez & Martínez-Barberá (2007), "Indoor Fuzzy
//! Self-Localization using Fuzzy Segments", and nothing else.
//!
//! **Architecture invariant**: no I/O, no clock, no threads of its own, no IPC, no serialization
//! framework in its public types. Time arrives as data (`Scan::stamp_ns`), files arrive as text.
//!
//! Pipeline (paper Fig. 5 and Section III), one call per scan in [`localizer::Localizer`]:
//! scan → breakpoints + IEPF → orthogonal fit → fuzzy segments → local perceptual state
//! (moved by odometry, matched, fused, cleaned, wall-filtered) → predict (translate, rotate, blur)
//! → observe (per segment, union over candidate walls) → update (product, outer envelope,
//! normalise) → estimate (CoG, heading, box, reliability, hypotheses).

pub mod covariance;
pub mod fuzzy;
pub mod geometry;
pub mod grid;
pub mod localizer;
pub mod lps;
pub mod map;
pub mod odometry;
pub mod pool;
pub mod registration;
pub mod scan;
pub mod segment;

pub use geometry::{Point2, Pose2, Vector2};
pub use localizer::{Estimate, Hypothesis, Localizer, LocalizerConfig};
pub use map::{Bounds, Clutter, Map, MapLoadError, Wall};
pub use odometry::{Displacement, WheelDisplacement};
pub use scan::{LaserMount, Scan};
pub use segment::FuzzySegment;
