//! One module per subcommand of `peerrl`, as cargo's `src/bin/cargo/commands/`: each holds the
//! command's flags (a clap `Args` struct or `Subcommand` enum) and its `run`, which calls the
//! library and prints what comes back. What several commands share lives in [`common`].

pub mod analyze;
pub mod bench;
pub mod datasets;
pub mod eval;
pub mod export;
pub mod finetune;
pub mod inspect;
pub mod online;
pub mod plot;
pub mod report;
pub mod sweep;
pub mod train;

mod common;
