//! Experiments: many runs planned and run at once ([`sweep`]), tables and curves over finished
//! runs ([`report`]) beside the paper's own scores ([`paper`]), where long runs stand
//! ([`progress`]), and the speed of the code itself ([`bench`](mod@bench)).
//!
//! Built on [`crate::run`], whose training loop every run goes through, and on
//! [`crate::plots`] for a sweep's curves; nothing here is called by the layers below.
//! [`crate::analyses`] reads the sweeps made here.

pub mod bench;
pub mod paper;
pub mod progress;
pub mod report;
pub mod sweep;
