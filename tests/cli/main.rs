//! Whole-command tests: each runs the real `dustcake` binary.

mod common;
mod decay;
mod predict;
mod tui;
