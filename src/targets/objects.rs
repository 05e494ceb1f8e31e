//! `objects.csv` of `kitti-prep targets`: every label line with what the
//! encoder made of it (slot or skip reason, boxes, centres, cells, the
//! regression targets and the paper's geometry). Pure: rows in, CSV bytes
//! out.

use super::encode::ObjectTarget;
use crate::kitti::difficulty::difficulty_name;
use crate::kitti::LabelFile;

/// Columns of objects.csv, in order.
pub const OBJECT_COLUMNS: [&str; 58] = [
    "frame_index",
    "frame",
    "line",
    "class",
    "class_id",
    "slot",
    "skip_reason",
    "difficulty",
    "truncated",
    "occluded",
    "alpha",
    "x1",
    "y1",
    "x2",
    "y2",
    "h",
    "w",
    "l",
    "x",
    "y",
    "z",
    "rotation_y",
    "box_x1",
    "box_y1",
    "box_x2",
    "box_y2",
    "box_status",
    "center_2d_u",
    "center_2d_v",
    "center_3d_u",
    "center_3d_v",
    "cell_col",
    "cell_row",
    "index",
    "radius",
    "offset_2d_x",
    "offset_2d_y",
    "size_2d_w",
    "size_2d_h",
    "offset_3d_x",
    "offset_3d_y",
    "depth",
    "size_3d_res_h",
    "size_3d_res_w",
    "size_3d_res_l",
    "heading_bin",
    "heading_res",
    "dz_max",
    "tan_beta",
    "box_h",
    "depth_eq1",
    "depth_v1",
    "depth_v2",
    "depth_exact",
    "geo_case",
    "image_w",
    "image_h",
    "score",
];

/// One frame of the object table: its id, labels, image size and encoded
/// objects (one per label line, as [`encode_frame`](super::encode::encode_frame)
/// returns them).
pub struct FrameObjects<'a> {
    pub id: &'a str,
    pub labels: &'a LabelFile,
    pub size: (u32, u32),
    pub targets: &'a [ObjectTarget],
}

/// `objects.csv`: one row per label line of every frame, frame index
/// first, with the [`OBJECT_COLUMNS`].
pub fn objects_csv(frames: &[FrameObjects]) -> Result<Vec<u8>, csv::Error> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(OBJECT_COLUMNS)?;
    let f6 = |v: f64| {
        if v.is_finite() {
            format!("{v:.6}")
        } else {
            String::new()
        }
    };
    for (fi, frame) in frames.iter().enumerate() {
        let size = frame.size;
        for (t, (_, l)) in frame.targets.iter().zip(frame.labels.objects()) {
            let g = &t.geometry;
            let rec: Vec<String> = vec![
                fi.to_string(),
                frame.id.to_string(),
                t.line.to_string(),
                l.class_name.clone(),
                t.class_id
                    .map(|c| c.to_string())
                    .unwrap_or_else(|| "-1".into()),
                t.slot.map(|s| s.to_string()).unwrap_or_else(|| "-1".into()),
                t.skip.map(|s| s.as_str().to_string()).unwrap_or_default(),
                difficulty_name(t.difficulty).into(),
                l.truncated.to_string(),
                l.occluded.to_string(),
                l.alpha.to_string(),
                l.bbox.x1.to_string(),
                l.bbox.y1.to_string(),
                l.bbox.x2.to_string(),
                l.bbox.y2.to_string(),
                l.h.to_string(),
                l.w.to_string(),
                l.l.to_string(),
                l.x.to_string(),
                l.y.to_string(),
                l.z.to_string(),
                l.ry.to_string(),
                f6(t.box_2d.x1),
                f6(t.box_2d.y1),
                f6(t.box_2d.x2),
                f6(t.box_2d.y2),
                t.box_status.into(),
                f6(t.center_2d.0),
                f6(t.center_2d.1),
                f6(t.center_3d.0),
                f6(t.center_3d.1),
                t.cell.0.to_string(),
                t.cell.1.to_string(),
                t.index.to_string(),
                t.radius.to_string(),
                f6(t.offset_2d.0),
                f6(t.offset_2d.1),
                f6(t.size_2d.0),
                f6(t.size_2d.1),
                f6(t.offset_3d.0),
                f6(t.offset_3d.1),
                f6(t.depth),
                f6(t.size_3d_residual[0]),
                f6(t.size_3d_residual[1]),
                f6(t.size_3d_residual[2]),
                t.heading_bin.to_string(),
                f6(t.heading_res),
                f6(g.dz_max),
                f6(g.tan_beta),
                f6(g.box_h),
                f6(g.depth_eq1),
                f6(g.depth_v1),
                f6(g.depth_v2),
                f6(g.depth_exact),
                g.case.as_str().into(),
                size.0.to_string(),
                size.1.to_string(),
                l.score.map(|s| s.to_string()).unwrap_or_default(),
            ];
            w.write_record(&rec)?;
        }
    }
    w.into_inner().map_err(|e| e.into_error().into())
}
