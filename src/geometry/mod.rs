//! Pure, I/O-free geometry: 3D boxes, projection with near-plane clipping,
//! 2D clipping, angles, IoU and the paper's geometric depth formulas.
//!
//! Every function here takes plain numbers and returns plain numbers, so the
//! unit tests beside each one can check it against closed forms.

pub mod angles;
pub mod augment;
pub mod binning;
pub mod box3d;
pub mod clip2d;
pub mod depth;
pub mod ground;
pub mod iou;
pub mod projection;
pub mod wireframe;

pub use box3d::{box_corners, dz_max, Box3d};
pub use clip2d::Rect;
pub use projection::{project_box, Camera, ClipMode, ProjectedBox, ProjectionStatus};
