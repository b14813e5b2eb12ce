//! The ENM's tests: queries against the reference, gradients against
//! finite differences, training, de-skew and model files. One test binary,
//! so that the suite compiles and links once.

mod common;

mod baked;
mod deskew;
mod gradcheck;
mod io;
mod query;
mod train;
