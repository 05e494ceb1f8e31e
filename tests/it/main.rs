//! The integration tests of kitti-prep, as one test binary (linking the
//! library and polars once instead of once per file): each module is what
//! used to be its own `tests/*.rs` crate. Run one module with
//! `cargo test --test it <module>`, e.g. `cargo test --test it docs`.

mod common;

mod augment;
mod bad_inputs;
mod cli;
mod datasets;
mod depth_eval;
mod docs;
mod eval;
mod fix_boxes;
mod format_doc;
mod formats;
mod fuzz;
mod reliability;
mod serve;
mod shared_data;
mod show;
mod stats_cli;
mod stats_paper;
mod submit;
mod targets;
