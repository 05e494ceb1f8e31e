//! Training targets for CenterNet / MonoDLE-style monocular 3D detectors,
//! with the seed paper's changes and geometric quantities.
//!
//! `encode` is pure (label + camera in, targets out); `npy` writes arrays
//! as `.npy` files through memory maps.

pub mod encode;
pub mod manifest;
pub mod npy;
