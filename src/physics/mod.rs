//! The physics that is not the SPH solver itself: materials and their equations of
//! state, shocked states on the Hugoniot, and the analytic reference solutions of the
//! verification cases (docs/physics.md).

pub mod analytic;
pub mod hugoniot;
pub mod materials;
