//! Structured-mutation fuzzing of every file reader, on the stable toolchain.
//!
//! `enmbench fuzz <target>` feeds mutated copies of a seed corpus to the
//! same reader function the CLI calls for that file format. How it works:
//!
//! - **Inputs** are a pure function of `(seed, execution index)` and the
//!   corpus ([`corpus::Corpus::input`]): execution `i < seeds` runs seed `i`
//!   unchanged, later ones a seed with a stack of 1..8 mutations drawn from a
//!   `Pcg64Mcg` seeded from `(seed, i)` ([`mutate`]). There is no coverage
//!   feedback, so any execution can be regenerated anywhere, which is how the
//!   supervisor saves a crashing input it never saw.
//! - **Isolation**: the supervisor ([`supervisor`]) starts a worker, the same
//!   binary with a hidden `--worker` flag ([`worker`]), that runs a range of
//!   executions and reports its progress every few hundred executions on
//!   stdout. Panics are caught in the worker (`catch_unwind`, with a silent
//!   panic hook) and reported. An abort, a signal or a stack overflow kills the
//!   worker; the supervisor then replays the executions since the last report
//!   one by one in a fresh worker to find the input that kills it.
//! - **Memory cap**: the worker sets `RLIMIT_AS` (address space) on itself, so
//!   an allocation past the cap fails and Rust aborts with "memory allocation
//!   of N bytes failed"; the supervisor reads that line from the worker's
//!   stderr and counts an out-of-memory crash. An address-space limit needs no
//!   global allocator and also catches memory that C code (zstd, lz4)
//!   allocates, at the price of counting virtual rather than resident memory.
//! - **Hangs**: a watchdog thread in the worker reports an execution that runs
//!   longer than the timeout and ends the worker.

pub mod corpus;
pub mod mcap_mut;
pub mod mutate;
pub mod supervisor;
pub mod targets;
pub mod worker;

pub use targets::Target;

/// Default address-space cap of a worker, MiB.
pub const DEFAULT_MEM_MIB: u64 = 2048;
