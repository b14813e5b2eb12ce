//! Monte Carlo localization for 2D LiDAR: a particle filter built from small
//! parts behind traits (motion model, observation model, resampler,
//! particle-count control, estimator) joined by a short update loop
//! ([`Filter::update`]).
//!
//! Frames: particles and estimates are `map`-frame poses; odometry is in
//! `odom`; scans are in `laser`; the mount is `base_link -> laser`. Units are
//! metres and radians throughout.
//!
//! Observation models: [`EnmObservation`] (the ENM-MCL paper's SDF + PSDF
//! end-point model), [`LikelihoodField`] (nav2 AMCL's occupancy-grid model),
//! [`ExactObservation`] (an end-point model on a caller's exact distance
//! function, an upper bound).
//!
//! This crate never imports the simulator: it runs on any robot's logs.

mod bins;
mod enm_model;
mod error;
pub mod estimate;
mod exact;
mod exp;
mod filter;
mod free_space;
pub mod grid;
mod likelihood_field;
pub mod motion;
mod observation;
mod particles;
pub mod resample;
pub mod rng;
mod scan;
mod trig;

pub use enm_model::{DEFAULT_MAX_COST, EnmObservation, OPEN_SPACE_FRACTION, Screening};
pub use error::MclError;
pub use estimate::{Estimate, EstimateConfig, EstimatorKind};
pub use exact::{DistanceFn, ExactObservation};
pub use filter::{
    CountPolicy, Filter, FilterConfig, GlobalSearch, Health, KldConfig, MotionKind, Phase,
    Recovery, SkipReason, Timings, Tracking, UpdateGate, UpdateOutcome, UpdateStats, cholesky_psd,
};
pub use free_space::{
    EnmFreeSpace, FnFreeSpace, FreePredicate, FreeSpace, GridFreeSpace, sample_free_space,
};
pub use grid::{DistanceField, GridMap};
pub use likelihood_field::{LikelihoodField, LikelihoodFieldConfig};
pub use motion::{MotionModel, OdometryMotionModel, PaperMotionModel, apply_motion};
pub use observation::{BeamTerm, ObservationModel, for_each_chunk, see_through_beams};
pub use particles::{MIN_LOG_WEIGHT, ParticleSet, log_sum_exp};
pub use planar::{Pose2, wrap_angle};
pub use resample::{
    DEFAULT_FIT_MARGIN, FlooredDraw, ModeFloor, Resampler, SystematicResampler, fit_test_failures,
    floored_resample, floored_resample_sized, kld_sample_count,
};
pub use rng::McRng;
pub use scan::{BeamEnds, Scan};

/// Re-export so callers can build an [`EnmObservation`] without naming the crate.
pub use enm;
