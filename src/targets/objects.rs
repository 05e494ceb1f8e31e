//! `objects.csv` of `kitti-prep targets`: every label line with what the
//! encoder made of it (slot or skip reason, boxes, centres, cells, the
//! regression targets and the paper's geometry). Pure: rows in, CSV bytes
//! out.

use super::encode::ObjectTarget;
use crate::kitti::difficulty::difficulty_name;
use crate::kitti::LabelFile;
use crate::tables::ColumnType;

/// Columns of objects.csv, in order, with their types.
pub const OBJECT_COLUMNS: [(&str, ColumnType); 58] = [
    ("frame_index", ColumnType::Int),
    ("frame", ColumnType::Text),
    ("line", ColumnType::Int),
    ("class", ColumnType::Text),
    ("class_id", ColumnType::Int),
    ("slot", ColumnType::Int),
    ("skip_reason", ColumnType::Text),
    ("difficulty", ColumnType::Text),
    ("truncated", ColumnType::Float),
    ("occluded", ColumnType::Int),
    ("alpha", ColumnType::Float),
    ("x1", ColumnType::Float),
    ("y1", ColumnType::Float),
    ("x2", ColumnType::Float),
    ("y2", ColumnType::Float),
    ("h", ColumnType::Float),
    ("w", ColumnType::Float),
    ("l", ColumnType::Float),
    ("x", ColumnType::Float),
    ("y", ColumnType::Float),
    ("z", ColumnType::Float),
    ("rotation_y", ColumnType::Float),
    ("box_x1", ColumnType::Float),
    ("box_y1", ColumnType::Float),
    ("box_x2", ColumnType::Float),
    ("box_y2", ColumnType::Float),
    ("box_status", ColumnType::Text),
    ("center_2d_u", ColumnType::Float),
    ("center_2d_v", ColumnType::Float),
    ("center_3d_u", ColumnType::Float),
    ("center_3d_v", ColumnType::Float),
    ("cell_col", ColumnType::Int),
    ("cell_row", ColumnType::Int),
    ("index", ColumnType::Int),
    ("radius", ColumnType::Int),
    ("offset_2d_x", ColumnType::Float),
    ("offset_2d_y", ColumnType::Float),
    ("size_2d_w", ColumnType::Float),
    ("size_2d_h", ColumnType::Float),
    ("offset_3d_x", ColumnType::Float),
    ("offset_3d_y", ColumnType::Float),
    ("depth", ColumnType::Float),
    ("size_3d_res_h", ColumnType::Float),
    ("size_3d_res_w", ColumnType::Float),
    ("size_3d_res_l", ColumnType::Float),
    ("heading_bin", ColumnType::Int),
    ("heading_res", ColumnType::Float),
    ("dz_max", ColumnType::Float),
    ("tan_beta", ColumnType::Float),
    ("box_h", ColumnType::Float),
    ("depth_eq1", ColumnType::Float),
    ("depth_v1", ColumnType::Float),
    ("depth_v2", ColumnType::Float),
    ("depth_exact", ColumnType::Float),
    ("geo_case", ColumnType::Text),
    ("image_w", ColumnType::Int),
    ("image_h", ColumnType::Int),
    ("score", ColumnType::Float),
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
    w.write_record(OBJECT_COLUMNS.map(|(name, _)| name))?;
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
