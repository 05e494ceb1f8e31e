//! Overlap of axis-aligned 2D boxes.

use super::Rect;

/// Intersection over union of two axis-aligned boxes in continuous pixel
/// coordinates (areas are `(x2 - x1) * (y2 - y1)`, as the KITTI devkit's
/// 2D evaluation computes them). Zero when the union is empty.
pub fn iou_2d(a: &Rect, b: &Rect) -> f64 {
    let iw = (a.x2.min(b.x2) - a.x1.max(b.x1)).max(0.0);
    let ih = (a.y2.min(b.y2) - a.y1.max(b.y1)).max(0.0);
    let inter = iw * ih;
    let union = a.area() + b.area() - inter;
    if union <= 0.0 {
        0.0
    } else {
        inter / union
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_boxes_have_iou_one() {
        let a = Rect::new(10.0, 20.0, 50.0, 80.0);
        assert_eq!(iou_2d(&a, &a), 1.0);
    }

    #[test]
    fn disjoint_boxes_have_iou_zero() {
        assert_eq!(
            iou_2d(
                &Rect::new(0.0, 0.0, 1.0, 1.0),
                &Rect::new(2.0, 2.0, 3.0, 3.0)
            ),
            0.0
        );
    }

    #[test]
    fn half_shifted_square_by_hand() {
        // 10x10 squares overlapping in a 5x10 strip: 50 / (100 + 100 - 50).
        let a = Rect::new(0.0, 0.0, 10.0, 10.0);
        let b = Rect::new(5.0, 0.0, 15.0, 10.0);
        assert!((iou_2d(&a, &b) - 1.0 / 3.0).abs() < 1e-15);
    }

    #[test]
    fn nested_box_is_the_area_ratio() {
        let a = Rect::new(0.0, 0.0, 10.0, 10.0);
        let b = Rect::new(2.0, 2.0, 7.0, 6.0);
        assert!((iou_2d(&a, &b) - 20.0 / 100.0).abs() < 1e-15);
    }
}
