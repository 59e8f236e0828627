//! `ejecta-kernels`: the hot math of the `ejecta` SPH solver.
//!
//! Pure functions on scalars, slices and SIMD lanes: no allocation, no threads, no I/O,
//! no `unsafe`. Every SIMD function has a scalar twin beside it and a test that compares
//! them lane by lane (see each module's tests). The lane width is set once, in [`simd`].
//!
//! - [`kernel`]: the M4 cubic-spline smoothing kernel and its gradient (Monaghan 1992).
//! - [`eos`]: Tillotson (1962) and ideal-gas equations of state with analytic sound speed.
//! - [`pair`]: continuity, momentum and energy rates of one SPH pair with von
//!   Neumann-Richtmyer artificial viscosity in Monaghan's form.
//! - [`continuity`]: the log-form continuity step.
//! - [`morton`]: Z-order keys, 21 bits per axis in a `u64`.
//! - [`timestep`]: the CFL and acceleration time-step criteria.
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod continuity;
pub mod eos;
pub mod kernel;
pub mod morton;
pub mod pair;
pub mod simd;
pub mod timestep;

#[cfg(test)]
pub(crate) mod testutil;
