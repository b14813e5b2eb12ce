//! Scenarios: scripted simulation-in-the-loop localization runs with
//! expectations, and the records they produce.

pub mod record;
