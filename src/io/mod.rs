//! What a run writes and how it is read back: snapshots (`.ejs`) and the particle
//! history (`.ejh`), both read through a memory map, their inspection, and the VTK
//! export. The layouts are in docs/snapshot-format.md.

pub mod export;
pub mod full_domain;
pub mod history;
pub mod inspect;
pub mod snapshot;
