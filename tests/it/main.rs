//! Integration tests (one binary): physics against independent answers,
//! studies, tables, the command line.

mod analysis;
mod common;
mod folders;
mod gate;
mod physics;
mod report;
mod resume;
mod shards;
mod study;
