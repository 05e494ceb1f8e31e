//! The colours, line widths and sizes of `show`'s drawings, each named in
//! the legend.

use image::Rgb;

use crate::draw::raster::Colour;

// The palette: bright, saturated colours that stay apart on KITTI's grey
// streets and on the blank canvas, each named in the legend.
pub const ANNOTATED: Colour = Rgb([255, 215, 0]);
pub const PROJECTED: Colour = Rgb([0, 200, 255]);
pub const WIREFRAME: Colour = Rgb([60, 255, 60]);
pub const FRONT: Colour = Rgb([255, 60, 60]);
pub const CENTER: Colour = Rgb([255, 255, 255]);
pub const SECOND: Colour = Rgb([255, 0, 255]);
// `--pred`: the devkit's verdict on each detection, and the missed objects.
pub const TRUE_POSITIVE: Colour = Rgb([40, 230, 120]);
pub const FALSE_POSITIVE: Colour = Rgb([255, 40, 40]);
pub const NOT_COUNTED: Colour = Rgb([160, 160, 170]);
pub const MISSED: Colour = Rgb([255, 130, 0]);
pub const SKIP_TEXT: Colour = Rgb([255, 150, 40]);
pub const OUTLINE: Colour = Rgb([0, 0, 0]);
pub const TEXT: Colour = Rgb([235, 235, 235]);
pub const DIM_TEXT: Colour = Rgb([165, 165, 175]);
pub const PANEL: Colour = Rgb([28, 28, 32]);
pub const BEV_BACKGROUND: Colour = Rgb([16, 16, 20]);
pub const GRID: Colour = Rgb([58, 58, 68]);
pub const DONTCARE_HATCH: Colour = Rgb([210, 210, 210]);
/// The plain canvas of a frame without its image.
pub const CANVAS: Colour = Rgb([60, 60, 66]);

// Line widths in pixels. The projected box is wider than the annotated one
// and drawn below it; the second set's 2D boxes are thinner and drawn on
// top (1 px where equal to the projected box), its wireframes below the
// ground truth's, so coinciding lines show as one colour inside another.
pub const ANNOTATED_WIDTH: f64 = 2.0;
pub const PROJECTED_WIDTH: f64 = 3.0;
pub const WIREFRAME_WIDTH: f64 = 2.0;
pub const SECOND_WIDTH: f64 = 1.5;
/// The outline around a missed object's annotated box: its width and how
/// far outside the box it runs, so both stay visible.
pub const MISSED_WIDTH: f64 = 2.0;
pub const MISSED_GAP: f64 = 3.0;
/// Dash and gap of skipped objects, pixels.
pub const DASH: (f64, f64) = (8.0, 5.0);
/// Radius of the centre dot; its black outline adds 1.5 px.
pub const CENTER_RADIUS: f64 = 4.0;
/// Side of the bird's-eye-view panel, pixels.
pub const BEV_SIZE: u32 = 560;

/// Object labels' font size and padding, pixels.
pub const LABEL_FONT: f32 = 14.0;
pub const LABEL_PAD: f64 = 2.0;
