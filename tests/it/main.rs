//! Integration tests (one binary): physics against independent answers,
//! studies, tables, the command line.

mod common;
mod gate;
mod physics;
mod report;
mod shards;
mod study;
mod uncertainty;
