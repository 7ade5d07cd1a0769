//! capfarm-results: what a sweep leaves behind.
//!
//! * [`store`]: the HDF5 results file of one sweep (layout, crash-safe writing
//!   through a journal, resume, the read side). Layout and crash-safety
//!   design: `docs/results.md`.
//! * [`report`], [`stats`], [`plot`], [`cli`]: reports with 95 % intervals,
//!   rliable statistics, thesis-style figures, and the `report` / `plot` /
//!   `compare` commands (`docs/reports.md`).
//!
//! This crate takes plain data (numbers, names) and depends on no other
//! capfarm crate.

pub mod store;

mod error;
pub use error::ReportError;

pub mod cli;
pub mod html;
pub mod info;
pub mod plot;
pub mod report;
pub mod stats;

pub use store::{
    read_header, ChunkLayout, ConfigMeta, Data, DatasetBits, EncodedSeries, EncodedUnit,
    Provenance, ResultsFile, ResultsStore, SourceFile, StoreError, SweepHeader, UnitRecord,
};
