//! dustcake: the structure, conductivity and field deterioration of the dust
//! cake on an electrostatic precipitator's collection plates, after the
//! reduced models, discrete element method and nodal analysis of the thesis
//! in `shared/seed/thesis.md`.
//!
//! The physics rooms ([`model`], and later `deposit`, `dem`, `analysis`,
//! `network`, `calibrate`) are pure: SI inside, no I/O, typed errors. The
//! shells ([`cli`], and later `tui`) parse and print at the edges through
//! [`units`] and never get imported by the physics rooms.

pub mod analysis;
pub mod calibrate;
pub mod cli;
pub mod dem;
pub mod deposit;
pub mod model;
pub mod network;
pub mod plot;
pub mod store;
pub mod tui;
pub mod units;
