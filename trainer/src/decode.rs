//! Decoding the network's maps of one frame into KITTI detections: 3x3
//! max-pool peaks of the heatmap, the top K above a score threshold, then
//! the 2D box, the 3D centre back-projected at the predicted depth, the 3D
//! size and rotation_y from alpha. Plain numbers in, plain numbers out.

use kitti_prep::geometry::angles::{heading_from_bin, ry_from_alpha, wrap_angle};
use kitti_prep::geometry::Camera;

use crate::image::Affine;
use crate::model::HEADING_BINS;

/// One frame's output maps, channel-major `[K, H, W]` each, heatmap as
/// probabilities (after the sigmoid).
pub struct FrameMaps<'a> {
    pub width: usize,
    pub height: usize,
    pub heatmap: &'a [f32],
    pub offset_2d: &'a [f32],
    pub size_2d: &'a [f32],
    pub offset_3d: &'a [f32],
    pub size_3d: &'a [f32],
    pub heading: &'a [f32],
    pub depth: &'a [f32],
}

#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    pub class: usize,
    pub score: f64,
    /// 2D box in image pixels, clipped to the image.
    pub x1: f64,
    pub y1: f64,
    pub x2: f64,
    pub y2: f64,
    /// 3D size h, w, l and bottom centre x, y, z (metres), rotation_y, alpha.
    pub h: f64,
    pub w: f64,
    pub l: f64,
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub ry: f64,
    pub alpha: f64,
}

/// Cells that are the maximum of their 3x3 neighbourhood (CenterNet's
/// max-pool NMS), as `(score, class, row, col)`, best first, at most `k`,
/// scores at least `threshold`.
pub fn peaks(
    heat: &[f32],
    classes: usize,
    h: usize,
    w: usize,
    k: usize,
    threshold: f64,
) -> Vec<(f64, usize, usize, usize)> {
    let mut out = Vec::new();
    for c in 0..classes {
        let ch = &heat[c * h * w..(c + 1) * h * w];
        for r in 0..h {
            for col in 0..w {
                let v = ch[r * w + col];
                if (v as f64) < threshold {
                    continue;
                }
                let mut is_max = true;
                'n: for dr in -1i64..=1 {
                    for dc in -1i64..=1 {
                        let (rr, cc) = (r as i64 + dr, col as i64 + dc);
                        if rr < 0 || cc < 0 || rr >= h as i64 || cc >= w as i64 {
                            continue;
                        }
                        if ch[rr as usize * w + cc as usize] > v {
                            is_max = false;
                            break 'n;
                        }
                    }
                }
                if is_max {
                    out.push((v as f64, c, r, col));
                }
            }
        }
    }
    out.sort_by(|a, b| b.0.total_cmp(&a.0));
    out.truncate(k);
    out
}

/// Decodes the detections of one frame.
#[allow(clippy::too_many_arguments)]
pub fn decode(
    maps: &FrameMaps,
    classes: usize,
    mean_sizes: &[[f32; 3]],
    stride: f64,
    affine: &Affine,
    cam: &Camera,
    image: (u32, u32),
    k: usize,
    threshold: f64,
) -> Vec<Detection> {
    let (h, w) = (maps.height, maps.width);
    let plane = h * w;
    let at = |a: &[f32], ch: usize, i: usize| a[ch * plane + i] as f64;
    peaks(maps.heatmap, classes, h, w, k, threshold)
        .into_iter()
        .map(|(score, class, r, c)| {
            let i = r * w + c;
            // 2D box: centre and size in output cells -> input -> image.
            let cx = (c as f64 + at(maps.offset_2d, 0, i)) * stride;
            let cy = (r as f64 + at(maps.offset_2d, 1, i)) * stride;
            let (bw, bh) = (
                at(maps.size_2d, 0, i) * stride,
                at(maps.size_2d, 1, i) * stride,
            );
            let (x1, y1) = affine.invert(cx - bw / 2.0, cy - bh / 2.0);
            let (x2, y2) = affine.invert(cx + bw / 2.0, cy + bh / 2.0);
            let (iw, ih) = (image.0 as f64 - 1.0, image.1 as f64 - 1.0);
            // Projected 3D centre, back-projected at the predicted depth.
            let (u, v) = affine.invert(
                (c as f64 + at(maps.offset_3d, 0, i)) * stride,
                (r as f64 + at(maps.offset_3d, 1, i)) * stride,
            );
            let z = at(maps.depth, 0, i);
            let centre = cam.back_project(u, v, z);
            let m = mean_sizes[class];
            let size = [0, 1, 2].map(|k| (at(maps.size_3d, k, i) + m[k] as f64).max(0.05));
            let bin = (0..HEADING_BINS)
                .max_by(|a, b| at(maps.heading, *a, i).total_cmp(&at(maps.heading, *b, i)))
                .unwrap();
            let alpha = heading_from_bin(bin, at(maps.heading, HEADING_BINS + bin, i));
            let ry = ry_from_alpha(alpha, centre.x, centre.z);
            Detection {
                class,
                score,
                x1: x1.clamp(0.0, iw),
                y1: y1.clamp(0.0, ih),
                x2: x2.clamp(0.0, iw),
                y2: y2.clamp(0.0, ih),
                h: size[0],
                w: size[1],
                l: size[2],
                x: centre.x,
                // KITTI's y is the bottom centre, the 3D centre is H/2 above.
                y: centre.y + size[0] / 2.0,
                z,
                ry,
                alpha: wrap_angle(alpha),
            }
        })
        .collect()
}

/// One KITTI result line (16 fields, the score last).
pub fn result_line(d: &Detection, class_name: &str) -> String {
    format!(
        "{class_name} 0.00 0 {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.4}",
        d.alpha, d.x1, d.y1, d.x2, d.y2, d.h, d.w, d.l, d.x, d.y, d.z, d.ry, d.score
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use kitti_prep::geometry::projection::Divisor;
    use kitti_prep::kitti::label::{parse_labels, ScoreField};

    #[test]
    fn peaks_keep_local_maxima_best_first() {
        // 1 class, 3x4: a plateau-free peak at (1, 1) with a weaker
        // neighbour, and a separate peak at (0, 3).
        let heat = [0.1, 0.2, 0.1, 0.7, 0.3, 0.9, 0.5, 0.1, 0.1, 0.2, 0.1, 0.0];
        let p = peaks(&heat, 1, 3, 4, 50, 0.2);
        let cells: Vec<(usize, usize)> = p.iter().map(|x| (x.2, x.3)).collect();
        assert_eq!(cells, vec![(1, 1), (0, 3)]);
        assert_eq!(peaks(&heat, 1, 3, 4, 1, 0.2).len(), 1);
        assert!(peaks(&heat, 1, 3, 4, 50, 0.95).is_empty());
    }

    #[test]
    fn decoding_maps_built_from_a_label_recovers_the_label() {
        // A car on a pure pinhole camera, encoded into one cell of the maps
        // by hand (the targets' conventions), decoded back.
        let p = [
            700.0, 0.0, 600.0, 0.0, 0.0, 700.0, 180.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        ];
        let cam = Camera::from_row_major(&p, Divisor::Homogeneous);
        let image = (1200u32, 360u32);
        let affine = Affine::for_sizes(image, (320, 96));
        let (w, h, stride) = (80usize, 24usize, 4.0);
        let label =
            "Car 0.00 0 -0.40 500.00 150.00 700.00 250.00 1.50 1.60 4.00 3.00 1.75 20.00 -0.25\n";
        let f = parse_labels(label.as_bytes().to_vec(), ScoreField::Optional);
        let l = f.objects().next().unwrap().1.clone();
        let centre = cam.project(&nalgebra::Vector3::new(l.x, l.y - l.h / 2.0, l.z));
        let (cx3, cy3) = affine.apply(centre[0], centre[1]);
        let (col, row) = (
            (cx3 / stride).floor() as usize,
            (cy3 / stride).floor() as usize,
        );
        let i = row * w + col;
        let plane = w * h;
        let mut heat = vec![0f32; 3 * plane];
        heat[plane + i] = 0.8;
        let mut off3 = vec![0f32; 2 * plane];
        off3[i] = (cx3 / stride - col as f64) as f32;
        off3[plane + i] = (cy3 / stride - row as f64) as f32;
        let (bx1, by1) = affine.apply(l.bbox.x1, l.bbox.y1);
        let (bx2, by2) = affine.apply(l.bbox.x2, l.bbox.y2);
        let mut off2 = vec![0f32; 2 * plane];
        off2[i] = (((bx1 + bx2) / 2.0) / stride - col as f64) as f32;
        off2[plane + i] = (((by1 + by2) / 2.0) / stride - row as f64) as f32;
        let mut size2 = vec![0f32; 2 * plane];
        size2[i] = ((bx2 - bx1) / stride) as f32;
        size2[plane + i] = ((by2 - by1) / stride) as f32;
        let mean = [
            [1.76f32, 0.66, 0.84],
            [1.52, 1.62, 3.52],
            [1.73, 0.59, 1.76],
        ];
        let mut size3 = vec![0f32; 3 * plane];
        for k in 0..3 {
            size3[k * plane + i] = [l.h, l.w, l.l][k] as f32 - mean[1][k];
        }
        let (bin, res) = kitti_prep::geometry::angles::heading_bin(l.alpha);
        let mut heading = vec![0f32; 24 * plane];
        heading[bin * plane + i] = 5.0;
        heading[(12 + bin) * plane + i] = res as f32;
        let mut depth = vec![0f32; plane];
        depth[i] = l.z as f32;
        let maps = FrameMaps {
            width: w,
            height: h,
            heatmap: &heat,
            offset_2d: &off2,
            size_2d: &size2,
            offset_3d: &off3,
            size_3d: &size3,
            heading: &heading,
            depth: &depth,
        };
        let dets = decode(&maps, 3, &mean, stride, &affine, &cam, image, 50, 0.2);
        assert_eq!(dets.len(), 1);
        let d = &dets[0];
        assert_eq!(d.class, 1);
        assert!((d.score - 0.8).abs() < 1e-6);
        let close = |a: f64, b: f64, tol: f64| (a - b).abs() < tol;
        assert!(
            close(d.x1, 500.0, 1e-3) && close(d.y2, 250.0, 1e-3),
            "{d:?}"
        );
        assert!(
            close(d.x, 3.0, 1e-4) && close(d.y, 1.75, 1e-4) && close(d.z, 20.0, 1e-4),
            "{d:?}"
        );
        assert!(close(d.l, 4.0, 1e-5) && close(d.h, 1.5, 1e-5));
        assert!(close(d.alpha, -0.40, 1e-6));
        // ry = alpha + atan2(x, z).
        assert!(close(d.ry, -0.40 + (3.0f64).atan2(20.0), 1e-5));
        let line = result_line(d, "Car");
        assert_eq!(line.split_whitespace().count(), 16);
        assert!(line.starts_with(
            "Car 0.00 0 -0.40 500.00 150.00 700.00 250.00 1.50 1.60 4.00 3.00 1.75 20.00"
        ));
    }
}
