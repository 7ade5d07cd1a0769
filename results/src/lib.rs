//! capfarm-results: what a sweep leaves behind.
//!
//! * [`report`], [`stats`], [`plot`], [`cli`]: reports with 95 % intervals,
//!   rliable statistics, thesis-style figures, and the `report` / `plot` /
//!   `compare` commands (`docs/reports.md`).

pub mod cli;
pub mod plot;
pub mod report;
pub mod stats;
