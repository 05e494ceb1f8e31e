//! Training targets for CenterNet / MonoDLE-style monocular 3D detectors,
//! with the seed paper's changes and geometric quantities.
//!
//! `encode` is pure (label + camera in, targets out), `augment` applies an
//! augmented sample to a frame (labels, calibration, image), `image` builds
//! the normalised network input from a PNG by the sample's transform,
//! `image_cache` is the memory-mapped file of decoded images
//! (`kitti-prep cache-images`), `arrays` declares every output array once and fills a frame's slabs,
//! `objects` writes the object table, `settings` holds the options of a
//! run and checks them, `build` is a whole `targets` run, `manifest` is the typed
//! `manifest.json`, and `npy` writes arrays as `.npy` files through memory
//! maps.

pub mod arrays;
pub mod augment;
pub mod build;
pub mod encode;
pub mod image;
pub mod image_cache;
pub mod manifest;
pub mod npy;
pub mod objects;
pub mod settings;
