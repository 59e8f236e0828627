//! `ejecta`: a SIMD-optimized 3D SPH solver for hypervelocity impacts and the analysis
//! of their ejecta, after Okamoto et al. (2020), JGR Planets 125, e2019JE006246.
//!
//! The flow of the crate: [`materials`] and [`hugoniot`] (calculators) feed the solver
//! stages; the hot math lives in the `ejecta-kernels` crate. The [`cli`] module is a
//! thin layer over the library.
#![deny(missing_docs)]

pub mod analysis;
pub mod analytic;
pub mod bench;
pub mod cli;
pub mod config;
pub mod export;
pub mod history;
pub mod hugoniot;
pub mod inspect;
pub mod integrate;
pub mod materials;
pub mod neighbours;
pub mod order;
pub mod particles;
pub mod resolution;
pub mod run;
pub mod setup;
pub mod snapshot;
pub mod solver;
pub mod validate;
