//! The command-line tests: every module drives the `enmbench` binary (and
//! some read its outputs with independent tools). One test binary, so that
//! the suite compiles and links once.

mod common;

mod cli_bad_input;
mod cli_bench;
mod cli_campaign;
mod cli_localize;
mod cli_outputs;
mod cli_rosbag2;
mod cli_score;
mod cli_simulate;
mod cli_soak;
mod cli_train;
mod cli_world_generate;
mod eval_map;
mod fuzz;
mod report;
mod scenarios;
