//! The integration tests of kitti-train, as one test binary (as in the
//! root package): run one module with `cargo test -p kitti-train --test it
//! <module>`.

mod docs;
mod errors;
mod formats;
mod outputs;
mod overfit;
mod readme;
