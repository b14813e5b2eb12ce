//! The reader and writer tests of `logio`: CDR, MCAP (ours and damaged
//! files), rosbag2, the other formats, and interop with independent
//! readers. One test binary, so that the suite compiles and links once.

mod common;

mod cdr;
mod cdr_bounds;
mod damaged_mcap;
mod formats;
mod interop;
mod mcap;
mod rosbag2;
