//! Integration tests of the `settle` binary, run as a user would run it.

// `settle simulate`: outputs, progress, bad scene files, numerical outcomes.
mod cli;

// The code's shape, as ARCHITECTURE.md states it: module and function sizes, no import
// circle.
mod structure;
