//! `ejecta`: a SIMD-optimized 3D SPH solver for hypervelocity impacts and the analysis
//! of their ejecta, after Okamoto et al. (2020), JGR Planets 125, e2019JE006246.
//!
//! The data flow: a [`config`] names bodies and [`physics`] materials; [`setup`]
//! places them on lattices as [`particles`]; the [`solver`] orders them ([`order`]),
//! finds neighbours ([`neighbours`]), evaluates the pair rates (the hot math is in the
//! `ejecta-kernels` crate) and integrates ([`integrate`]); [`run`] drives a run and
//! writes snapshots and histories ([`io`]); [`analysis`] turns them into the paper's
//! measurements, [`validate`] runs the verification cases and [`bench`] times steps.
//! The command line (`src/main.rs`, `src/cli/`) is a thin layer over this library.
#![deny(missing_docs)]

pub mod analysis;
pub mod bench;
pub mod config;
pub mod footprint;
pub mod integrate;
pub mod io;
pub mod neighbours;
pub mod order;
pub mod particles;
pub mod physics;
pub mod run;
pub mod setup;
pub mod solver;
pub mod validate;
