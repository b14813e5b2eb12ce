//! The filter's tests: motion, weights, resampling, tempering, update
//! gates, global search, kidnap recovery, health, clusters, the ENM and
//! likelihood-field models, and determinism across thread counts. One test
//! binary, so that the suite compiles and links once.

mod common;

mod clusters;
mod determinism;
mod enm_model;
mod global;
mod health;
mod kidnap;
mod likelihood_field;
mod motion;
mod parts;
mod resampling;
mod tempering;
mod update_gate;
mod weights;
