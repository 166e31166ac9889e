//! Integration tests (one binary): physics against independent answers,
//! studies, tables, the command line.

/// `skipped!("…", args)`: see [`common::skipped`].
macro_rules! skipped {
    ($($arg:tt)*) => {
        crate::common::skipped(&format!($($arg)*))
    };
}

mod analysis;
mod common;
mod compare;
mod designs;
mod estimate;
mod folders;
mod gate;
mod hostile;
mod hostile2;
mod operations;
mod own_law;
mod physics;
mod report;
mod requirements;
mod resume;
mod search;
mod shards;
mod simd;
mod study;
mod tune;
mod uncertainty;
