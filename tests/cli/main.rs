//! Whole-command tests: each runs the real `dustcake` binary.

mod analyze;
mod common;
mod conductivity;
mod decay;
mod dem;
mod predict;
mod store;
mod tui;
