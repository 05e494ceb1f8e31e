//! Pure drawing helpers on RGB images (no I/O): rasterising thick, dashed
//! and clipped line segments, rectangles, convex polygons and discs,
//! translucent fills and colour blending ([`raster`]); text with the
//! embedded DejaVu font and label placement ([`text`]), the same placement
//! through spatial indexes for frames with many labels ([`place`]); the
//! bird's-eye-view mapping from metres to panel pixels ([`bev`]).
//!
//! Pixel `(i, j)` is the unit square centred on `(i, j)`: the convention of
//! KITTI's 0-based pixel coordinates, so a box corner at `(x, y)` lands on
//! pixel `(round(x), round(y))`.

pub mod bev;
pub mod place;
pub mod raster;
pub mod text;

pub use raster::{Colour, Stroke};
