//! One record per object: the label, its projected box and everything the
//! tables group by, then the object table as a polars DataFrame.

use polars::prelude::*;

use super::{BoxSource, StatsOptions};
use crate::geometry::binning::{bin_start, box_height_px, centimetres};
use crate::geometry::depth::{box_geometry, FormulaDepths, GeometricCase};
use crate::geometry::projection::{project_box, ProjectionStatus};
use crate::geometry::{dz_max, Rect};
use crate::kitti::checks::object_errors;
use crate::kitti::difficulty::{
    difficulty_in, difficulty_name, monodle_keeps, truncation_level, Difficulty, HeightRule,
    TRUNCATION_LEVELS,
};
use crate::kitti::{Calib, LabelFile, ObjectClass};

/// What is known about one object line after projecting its 3D box.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectRecord {
    pub frame: String,
    pub line: usize,
    pub class: String,
    pub truncated: f64,
    pub occluded: i32,
    /// `None`: too small, occluded or truncated even for hard.
    pub difficulty: Option<Difficulty>,
    /// Kept by MonoDLE's training loader (see `kitti::difficulty`).
    pub monodle_kept: bool,
    pub annotated: Rect,
    /// The 3D height `H` as written in the label, in metres.
    pub big_h: f64,
    pub w: f64,
    pub l: f64,
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub ry: f64,
    pub image: (u32, u32),
    /// `None` for a box with a non-positive dimension (never projected).
    pub status: Option<ProjectionStatus>,
    pub near_clipped: bool,
    /// The fitted 2D box of the projected 3D box, `None` when not visible.
    pub projected: Option<Rect>,
    pub dz: f64,
    /// `tan(beta)` from the projected bottom centre; `None` when the bottom
    /// centre is behind the near plane or the box is not visible.
    pub tan_beta: Option<f64>,
    /// The geometric case of the labelled box, in P2's frame.
    pub case: Option<GeometricCase>,
    /// Eq. 1-3 and the exact variant, as label-frame depths.
    pub depths: Option<FormulaDepths>,
}

impl ObjectRecord {
    /// Whether the projected box is the full, uncut projection.
    pub fn unclipped(&self) -> bool {
        self.status == Some(ProjectionStatus::Inside) && !self.near_clipped
    }
}

/// The records of every usable object line of one frame (DontCare and
/// objects with an error of `validate` excluded).
pub fn frame_records(
    frame: &str,
    labels: &LabelFile,
    calib: &Calib,
    image: (u32, u32),
    opts: &StatsOptions,
) -> Vec<ObjectRecord> {
    let Some(cam) = calib.camera(opts.divisor) else {
        return Vec::new();
    };
    // P2 = K [I | t]: points relative to the colour camera are X + t.
    let t = calib.p2_offset().unwrap_or([0.0; 3]);
    let mut out = Vec::new();
    // Objects validate calls errors are left out (the command reports them).
    let usable = |line: usize, l: &crate::kitti::Label| {
        !l.is_dontcare() && object_errors(l, line, image).is_empty()
    };
    for (line, label) in labels.objects().filter(|(n, l)| usable(*n, l)) {
        let b = label.box3d();
        let valid = b.has_volume();
        let pb = valid.then(|| project_box(&b, &cam, image.0, image.1, opts.clip, opts.near));
        let projected = pb.as_ref().and_then(|p| p.rect);
        let bottom_visible = b.z + t[2] > opts.near;
        let geometry = projected
            .filter(|_| bottom_visible)
            .map(|r| box_geometry(&b, &cam, t, r.height()));
        let dz = dz_max(b.l, b.w, b.ry);
        let bbox = label.bbox;
        out.push(ObjectRecord {
            frame: frame.to_string(),
            line,
            class: label.class_name.clone(),
            truncated: label.truncated,
            occluded: label.occluded,
            difficulty: difficulty_in(&opts.levels, label, HeightRule::Devkit),
            monodle_kept: monodle_keeps(label),
            annotated: bbox,
            big_h: b.h,
            w: b.w,
            l: b.l,
            x: b.x,
            y: b.y,
            z: b.z,
            ry: b.ry,
            image,
            status: pb.as_ref().map(|p| p.status),
            near_clipped: pb.as_ref().is_some_and(|p| p.near_clipped),
            projected,
            dz,
            tan_beta: geometry.map(|g| g.tan_beta),
            case: valid.then(|| GeometricCase::of_label(&b, t)),
            depths: geometry.map(|g| g.depths),
        });
    }
    out
}

/// Sort key of a class name: KITTI's class order, unknown names after.
pub fn class_rank(name: &str) -> u32 {
    ObjectClass::from_name(name).map_or(ObjectClass::KITTI.len() as u32, |c| c.rank())
}

/// The depth-bin label `a-b` of a bin start.
pub fn bin_label(start: f64, width: f64) -> String {
    format!("{}-{}", fmt_num(start), fmt_num(start + width))
}

fn fmt_num(v: f64) -> String {
    if v.fract() == 0.0 {
        format!("{v:.0}")
    } else {
        format!("{v}")
    }
}

/// Builds the object table. Columns (one row per record):
///
/// - identity: `frame, line, class, class_rank, selected`
/// - label: `truncated, occluded, difficulty, monodle_kept, x1, y1, x2, y2,
///   H_m, H_cm, w, l, x, y, z, ry, image_w, image_h`
/// - bins: `depth_bin` (start of the `opts.depth_bin_m` bin), `coarse_bin`
///   (start of the `opts.coarse_bin_m` bin), `coarse_label`,
///   `truncation_level`, `truncation_label`
/// - projection: `status, near_clipped, unclipped, px1, py1, px2, py2,
///   h_annotated, h_projected, iou, shift_x1, shift_y1, shift_x2, shift_y2`
///   (projected minus annotated edge) and `abs_shift_*`
/// - table 3: `h_px`, the integer 2D height by `opts.spread_height`
/// - table 5: `dz, tan_beta, case, exact_case, z_eq1, z_eq3, z_eq2,
///   z_exact` and the absolute errors `err_eq1, err_eq3, err_eq2,
///   err_exact` against `z`
///
/// `selected` marks the classes in `classes` (all when empty).
pub fn object_table(
    records: &[ObjectRecord],
    classes: &[String],
    opts: &StatsOptions,
) -> PolarsResult<DataFrame> {
    let n = records.len();
    let f = |g: &dyn Fn(&ObjectRecord) -> f64| -> Vec<f64> { records.iter().map(g).collect() };
    let of = |g: &dyn Fn(&ObjectRecord) -> Option<f64>| -> Vec<Option<f64>> {
        records.iter().map(g).collect()
    };
    let s =
        |g: &dyn Fn(&ObjectRecord) -> String| -> Vec<String> { records.iter().map(g).collect() };
    let proj =
        |k: usize| of(&move |r: &ObjectRecord| r.projected.map(|p| [p.x1, p.y1, p.x2, p.y2][k]));
    let shift =
        |k: usize| of(&move |r: &ObjectRecord| r.projected.map(|p| r.annotated.edge_shifts(&p)[k]));
    let abs_shift = |k: usize| {
        of(&move |r: &ObjectRecord| r.projected.map(|p| r.annotated.edge_shifts(&p)[k].abs()))
    };
    let depth = |k: usize| {
        of(&move |r: &ObjectRecord| {
            r.depths
                .and_then(|d| [d.full, d.v1, d.v2, d.exact.map(|e| e.0)][k])
        })
    };
    let err = |k: usize| {
        of(&move |r: &ObjectRecord| {
            r.depths
                .and_then(|d| [d.full, d.v1, d.v2, d.exact.map(|e| e.0)][k])
                .map(|e| (e - r.z).abs())
        })
    };
    let h_px: Vec<Option<i64>> = records
        .iter()
        .map(|r| {
            let b = match opts.spread_height.source {
                BoxSource::Annotated => Some(r.annotated),
                BoxSource::Projected => r.projected,
            }?;
            Some(box_height_px(
                b.y1,
                b.y2,
                opts.spread_height.rounding,
                opts.spread_height.count_rows,
            ))
        })
        .collect();
    let columns = vec![
        Column::new("frame".into(), s(&|r| r.frame.clone())),
        Column::new(
            "line".into(),
            records.iter().map(|r| r.line as u32).collect::<Vec<_>>(),
        ),
        Column::new("class".into(), s(&|r| r.class.clone())),
        Column::new(
            "class_rank".into(),
            records
                .iter()
                .map(|r| class_rank(&r.class))
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "selected".into(),
            records
                .iter()
                .map(|r| classes.is_empty() || classes.contains(&r.class))
                .collect::<Vec<_>>(),
        ),
        Column::new("truncated".into(), f(&|r| r.truncated)),
        Column::new(
            "occluded".into(),
            records.iter().map(|r| r.occluded).collect::<Vec<_>>(),
        ),
        Column::new(
            "difficulty".into(),
            s(&|r| difficulty_name(r.difficulty).to_string()),
        ),
        Column::new(
            "monodle_kept".into(),
            records.iter().map(|r| r.monodle_kept).collect::<Vec<_>>(),
        ),
        Column::new("x1".into(), f(&|r| r.annotated.x1)),
        Column::new("y1".into(), f(&|r| r.annotated.y1)),
        Column::new("x2".into(), f(&|r| r.annotated.x2)),
        Column::new("y2".into(), f(&|r| r.annotated.y2)),
        Column::new("H_m".into(), f(&|r| r.big_h)),
        Column::new(
            "H_cm".into(),
            records
                .iter()
                .map(|r| centimetres(r.big_h))
                .collect::<Vec<_>>(),
        ),
        Column::new("w".into(), f(&|r| r.w)),
        Column::new("l".into(), f(&|r| r.l)),
        Column::new("x".into(), f(&|r| r.x)),
        Column::new("y".into(), f(&|r| r.y)),
        Column::new("z".into(), f(&|r| r.z)),
        Column::new("ry".into(), f(&|r| r.ry)),
        Column::new(
            "image_w".into(),
            records.iter().map(|r| r.image.0).collect::<Vec<_>>(),
        ),
        Column::new(
            "image_h".into(),
            records.iter().map(|r| r.image.1).collect::<Vec<_>>(),
        ),
        Column::new("depth_bin".into(), f(&|r| bin_start(r.z, opts.depth_bin_m))),
        Column::new(
            "coarse_bin".into(),
            f(&|r| bin_start(r.z, opts.coarse_bin_m)),
        ),
        Column::new(
            "coarse_label".into(),
            s(&|r| bin_label(bin_start(r.z, opts.coarse_bin_m), opts.coarse_bin_m)),
        ),
        Column::new(
            "truncation_level".into(),
            records
                .iter()
                .map(|r| truncation_level(r.truncated) as u32)
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "truncation_label".into(),
            s(&|r| {
                TRUNCATION_LEVELS[truncation_level(r.truncated)]
                    .1
                    .to_string()
            }),
        ),
        Column::new(
            "status".into(),
            s(&|r| {
                r.status
                    .map(|s| s.as_str())
                    .unwrap_or("invalid_box")
                    .to_string()
            }),
        ),
        Column::new(
            "near_clipped".into(),
            records.iter().map(|r| r.near_clipped).collect::<Vec<_>>(),
        ),
        Column::new(
            "unclipped".into(),
            records.iter().map(|r| r.unclipped()).collect::<Vec<_>>(),
        ),
        Column::new("px1".into(), proj(0)),
        Column::new("py1".into(), proj(1)),
        Column::new("px2".into(), proj(2)),
        Column::new("py2".into(), proj(3)),
        Column::new("h_annotated".into(), f(&|r| r.annotated.height())),
        Column::new(
            "h_projected".into(),
            of(&|r| r.projected.map(|p| p.height())),
        ),
        Column::new(
            "iou".into(),
            of(&|r| {
                r.projected
                    .map(|p| crate::geometry::iou::iou_2d(&r.annotated, &p))
            }),
        ),
        Column::new("shift_x1".into(), shift(0)),
        Column::new("shift_y1".into(), shift(1)),
        Column::new("shift_x2".into(), shift(2)),
        Column::new("shift_y2".into(), shift(3)),
        Column::new("abs_shift_x1".into(), abs_shift(0)),
        Column::new("abs_shift_y1".into(), abs_shift(1)),
        Column::new("abs_shift_x2".into(), abs_shift(2)),
        Column::new("abs_shift_y2".into(), abs_shift(3)),
        Column::new("h_px".into(), h_px),
        Column::new("dz".into(), f(&|r| r.dz)),
        Column::new("tan_beta".into(), of(&|r| r.tan_beta)),
        Column::new(
            "case".into(),
            records
                .iter()
                .map(|r| r.case.map(|c| c.as_str()))
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "exact_case".into(),
            records
                .iter()
                .map(|r| r.depths.and_then(|d| d.exact).map(|e| e.1.as_str()))
                .collect::<Vec<_>>(),
        ),
        Column::new("z_eq1".into(), depth(0)),
        Column::new("z_eq3".into(), depth(1)),
        Column::new("z_eq2".into(), depth(2)),
        Column::new("z_exact".into(), depth(3)),
        Column::new("err_eq1".into(), err(0)),
        Column::new("err_eq3".into(), err(1)),
        Column::new("err_eq2".into(), err(2)),
        Column::new("err_exact".into(), err(3)),
    ];
    DataFrame::new(n, columns)
}

/// One row per loaded frame, for the dataset summary.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRecord {
    pub frame: String,
    /// Object lines other than DontCare.
    pub objects: usize,
    pub dontcare: usize,
    pub image: (u32, u32),
    pub size_source: &'static str,
}

/// The frame table: `frame, objects, dontcare, image_w, image_h,
/// size_source`.
pub fn frame_table(frames: &[FrameRecord]) -> PolarsResult<DataFrame> {
    DataFrame::new(
        frames.len(),
        vec![
            Column::new(
                "frame".into(),
                frames.iter().map(|f| f.frame.clone()).collect::<Vec<_>>(),
            ),
            Column::new(
                "objects".into(),
                frames.iter().map(|f| f.objects as u32).collect::<Vec<_>>(),
            ),
            Column::new(
                "dontcare".into(),
                frames.iter().map(|f| f.dontcare as u32).collect::<Vec<_>>(),
            ),
            Column::new(
                "image_w".into(),
                frames.iter().map(|f| f.image.0).collect::<Vec<_>>(),
            ),
            Column::new(
                "image_h".into(),
                frames.iter().map(|f| f.image.1).collect::<Vec<_>>(),
            ),
            Column::new(
                "size_source".into(),
                frames.iter().map(|f| f.size_source).collect::<Vec<_>>(),
            ),
        ],
    )
}
