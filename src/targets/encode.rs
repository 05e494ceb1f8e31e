//! Pure target encoders: CenterNet's Gaussian heatmap, the per-object
//! regression targets and the dense geometry maps, for a frame as it is or
//! as an augmented sample ([`encode_sample`]); the image transform itself
//! is [`ImageTransform`].

use crate::geometry::angles::heading_bin;
use crate::geometry::augment::mirror_angle;
pub use crate::geometry::augment::{Augment, DepthConvention, ImageTransform, SampleSpec};
use crate::geometry::depth::{box_geometry, GeometricCase};
use crate::geometry::projection::{project_box, Camera, ClipMode, DEFAULT_NEAR_PLANE};
use crate::geometry::Rect;
use crate::kitti::checks::object_errors;
use crate::kitti::difficulty::{difficulty_in, Difficulty, HeightRule, MONODLE_DEPTH_RANGE};
pub use crate::kitti::repair::BoxSource;
use crate::kitti::{Calib, Label, ObjectClass};

/// CornerNet's `gaussian_radius` for a box of `w x h` cells and the
/// minimum IoU `min_overlap`, as every CenterNet descendant kept it
/// (including its historical quirks: the three roots are not the tight
/// bounds, and the smallest, usually the third, wins).
pub fn gaussian_radius(w: f64, h: f64, min_overlap: f64) -> f64 {
    let (a1, b1, c1) = (
        1.0,
        h + w,
        w * h * (1.0 - min_overlap) / (1.0 + min_overlap),
    );
    let r1 = (b1 + (b1 * b1 - 4.0 * a1 * c1).sqrt()) / 2.0;
    let (a2, b2, c2) = (4.0, 2.0 * (h + w), (1.0 - min_overlap) * w * h);
    let r2 = (b2 + (b2 * b2 - 4.0 * a2 * c2).sqrt()) / 2.0;
    let (a3, b3, c3) = (
        4.0 * min_overlap,
        -2.0 * min_overlap * (h + w),
        (min_overlap - 1.0) * w * h,
    );
    let r3 = (b3 + (b3 * b3 - 4.0 * a3 * c3).sqrt()) / 2.0;
    r1.min(r2).min(r3)
}

/// The integer radius targets use: `max(0, int(gaussian_radius(w, h, 0.7)))`.
pub fn heatmap_radius(w: f64, h: f64) -> usize {
    let r = gaussian_radius(w, h, 0.7);
    if r.is_finite() && r > 0.0 {
        r as usize
    } else {
        0
    }
}

/// Draws a Gaussian of the given radius (diameter `2r+1`, sigma
/// `diameter/6`, values below machine epsilon dropped) centred on cell
/// `(cx, cy)` into a `width x height` channel, merging with max.
pub fn draw_gaussian(
    channel: &mut [f32],
    width: usize,
    height: usize,
    cx: usize,
    cy: usize,
    radius: usize,
) {
    let r = radius as i64;
    let sigma = (2 * r + 1) as f64 / 6.0;
    let (cx, cy) = (cx as i64, cy as i64);
    for dy in -r.min(cy)..=r.min(height as i64 - 1 - cy) {
        for dx in -r.min(cx)..=r.min(width as i64 - 1 - cx) {
            let g = (-((dx * dx + dy * dy) as f64) / (2.0 * sigma * sigma)).exp();
            if g < f64::EPSILON {
                continue;
            }
            let idx = (cy + dy) as usize * width + (cx + dx) as usize;
            channel[idx] = channel[idx].max(g as f32);
        }
    }
}

/// How targets project a frame's boxes: the true pinhole projection of
/// `P2` (`projection: "homogeneous"` in the manifest). `targets`, `show`,
/// the trainer and the Python package all encode with it.
pub const TARGET_PROJECTION: crate::geometry::projection::Divisor =
    crate::geometry::projection::Divisor::Homogeneous;

/// Class mean sizes `(h, w, l)` in metres.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum MeanSizes {
    /// MonoDLE's table (its Car length 3.526 m is a typo of GUPNet's 3.883).
    Monodle,
    /// GUPNet's table.
    Gupnet,
    /// Zeros: the size residual is the size (MonoDLE with `meanshape:
    /// False`, its shipped config, zeroes its table).
    None,
}

crate::value_names!(MeanSizes {
    "monodle" => MeanSizes::Monodle, help = "MonoDLE's table (`meanshape: True`; its Car length 3.526 m)";
    "gupnet" => MeanSizes::Gupnet, help = "GUPNet's table (Car length 3.883 m)";
    "none" => MeanSizes::None, help = "No mean: the residual is the size itself, as MonoDLE's shipped config (`meanshape: False`) trains";
});

impl MeanSizes {
    /// The mean size `[h, w, l]` of `class`: the KITTI profile's table
    /// (MonoDLE's), GUPNet's (the same but Car's length), or zeros. A class
    /// outside the vocabulary gets the profile's Misc size.
    pub fn of(&self, class: ObjectClass) -> [f64; 3] {
        self.of_in(crate::kitti::profile::DatasetProfile::kitti(), class)
    }

    /// [`MeanSizes::of`] from `profile`'s table: `monodle` is the
    /// profile's own means (KITTI's are MonoDLE's), `gupnet` changes only
    /// KITTI's Car length.
    pub fn of_in(
        &self,
        profile: &crate::kitti::profile::DatasetProfile,
        class: ObjectClass,
    ) -> [f64; 3] {
        let table = |c: ObjectClass| profile.mean_size(c);
        match (class, self) {
            (_, MeanSizes::None) => [0.0; 3],
            // GUPNet's Car length; MonoDLE's 3.526 m is a typo of it.
            (ObjectClass::CAR, MeanSizes::Gupnet) if profile.is_kitti() => {
                [1.52563191462, 1.62856739989, 3.88311640418]
            }
            (c, _) => table(c)
                .or_else(|| table(ObjectClass::MISC))
                .unwrap_or([0.0; 3]),
        }
    }
}

/// Where an object's heatmap peak goes. The manifest names them `ThreeD`
/// and `TwoD` (the names of `--center 3d|2d`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum CenterMode {
    /// The projected 3D centre (the paper, MonoDLE's `use_3d_center`).
    #[serde(rename = "ThreeD")]
    Projected3d,
    /// The centre of the 2D box.
    #[serde(rename = "TwoD")]
    Box2d,
}

crate::value_names!(CenterMode {
    "3d" => CenterMode::Projected3d;
    "2d" => CenterMode::Box2d;
});

/// Everything that decides the targets.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetConfig {
    /// Network input size.
    pub input: (u32, u32),
    pub stride: u32,
    /// Heatmap channels in order: channel `i` is `classes[i]`.
    pub classes: Vec<ObjectClass>,
    /// Classes drawn on another channel's heatmap only (`--merge-classes`).
    pub merged: Vec<(ObjectClass, usize)>,
    pub center: CenterMode,
    pub boxes: BoxSource,
    pub max_objects: usize,
    pub depth_range: (f64, f64),
    pub mean_sizes: MeanSizes,
    /// Skip objects of unknown difficulty (MonoDLE does, with its +1 height).
    pub skip_unknown_difficulty: bool,
    pub clip: ClipMode,
    pub near: f64,
    pub cell_rounding: CellRounding,
    /// The dataset's conventions (mean sizes, difficulty levels).
    pub profile: &'static crate::kitti::profile::DatasetProfile,
}

/// How a heatmap centre in output cells becomes its cell (the offset
/// targets are the centre minus the cell either way).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CellRounding {
    /// `floor`: a centre left of (or above) the map is outside it and the
    /// object is skipped as `center_outside`.
    #[default]
    Floor,
    /// Toward zero, as MonoDLE's `astype(np.int32)`: a centre in `(-1, 0)`
    /// lands on cell 0 with a negative offset, and the object is kept.
    Truncate,
}

crate::value_names!(CellRounding {
    "floor" => CellRounding::Floor;
    "truncate" => CellRounding::Truncate;
});

impl CellRounding {
    pub fn cell(self, x: f64) -> i64 {
        match self {
            CellRounding::Floor => x.floor() as i64,
            CellRounding::Truncate => x.trunc() as i64,
        }
    }

    /// The name the CLI and the manifest use.
    pub fn name(self) -> &'static str {
        match self {
            CellRounding::Floor => "floor",
            CellRounding::Truncate => "truncate",
        }
    }

    pub fn from_name(name: &str) -> Option<CellRounding> {
        [CellRounding::Floor, CellRounding::Truncate]
            .into_iter()
            .find(|r| r.name() == name)
    }
}

/// `kitti-prep targets` without flags: MonoDLE's input size, stride,
/// classes, depth range and mean sizes, with the paper's projected 3D
/// centres and projected 2D boxes.
impl Default for TargetConfig {
    fn default() -> Self {
        TargetConfig {
            input: (1280, 384),
            stride: 4,
            classes: vec![
                ObjectClass::PEDESTRIAN,
                ObjectClass::CAR,
                ObjectClass::CYCLIST,
            ],
            merged: vec![],
            center: CenterMode::Projected3d,
            boxes: BoxSource::Projected,
            max_objects: 50,
            depth_range: MONODLE_DEPTH_RANGE,
            mean_sizes: MeanSizes::Monodle,
            skip_unknown_difficulty: true,
            clip: ClipMode::Hull,
            near: DEFAULT_NEAR_PLANE,
            cell_rounding: CellRounding::Floor,
            profile: crate::kitti::profile::DatasetProfile::kitti(),
        }
    }
}

/// `--merge-classes`: Van and Truck (those of the profile's vocabulary)
/// drawn on the Car channel of `classes`; `None` without Car among them.
pub fn merged_onto_car(
    profile: &crate::kitti::profile::DatasetProfile,
    classes: &[ObjectClass],
) -> Option<Vec<(ObjectClass, usize)>> {
    let car = classes.iter().position(|c| *c == ObjectClass::CAR)?;
    Some(
        [ObjectClass::VAN, ObjectClass::TRUCK]
            .into_iter()
            .filter(|c| profile.class(*c).is_some())
            .map(|c| (c, car))
            .collect(),
    )
}

impl TargetConfig {
    /// The default configuration under `profile`: its heatmap classes,
    /// mean sizes and difficulty levels.
    pub fn of_profile(profile: &'static crate::kitti::profile::DatasetProfile) -> TargetConfig {
        TargetConfig {
            classes: profile.heatmap_classes.clone(),
            profile,
            ..TargetConfig::default()
        }
    }

    pub fn output_size(&self) -> (usize, usize) {
        (
            (self.input.0 / self.stride) as usize,
            (self.input.1 / self.stride) as usize,
        )
    }
}

/// Why an object has no regression slot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum SkipReason {
    DontCare,
    /// An error of `validate` (a value out of range, a box inside out, an
    /// object wholly behind the camera): the label cannot be trusted.
    InvalidLabel,
    /// A row with a 2D box only (its profile allows them): nothing to
    /// regress in 3D.
    TwoDOnly,
    /// Not one of `--classes` (nor merged).
    Class,
    /// Drawn on a merged heatmap channel, no regression targets.
    MergedHeatmapOnly,
    UnknownDifficulty,
    DepthRange,
    /// The projected box leaves nothing inside the image.
    NoBox,
    /// The heatmap centre falls outside the output map.
    CenterOutside,
    /// Drawn on its heatmap, no regression targets: at most the profile's
    /// `min_lidar_points` (DEVIANT's Waymo rule).
    FewLidarPoints,
    MaxObjects,
}

impl SkipReason {
    pub fn as_str(&self) -> &'static str {
        match self {
            SkipReason::DontCare => "dontcare",
            SkipReason::InvalidLabel => "invalid_label",
            SkipReason::TwoDOnly => "2d_only",
            SkipReason::Class => "class",
            SkipReason::MergedHeatmapOnly => "merged_heatmap_only",
            SkipReason::UnknownDifficulty => "unknown_difficulty",
            SkipReason::DepthRange => "depth_range",
            SkipReason::NoBox => "no_box",
            SkipReason::CenterOutside => "center_outside",
            SkipReason::FewLidarPoints => "few_lidar_points",
            SkipReason::MaxObjects => "max_objects",
        }
    }
}

/// The paper's geometric quantities of one object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    pub dz_max: f64,
    pub tan_beta: f64,
    /// Height in image pixels of the 2D box used as ground truth.
    pub box_h: f64,
    /// Depths of the bottom centre in the label frame (NaN where undefined);
    /// `depth_exact` picks its case from the box alone, as a network would.
    pub depth_eq1: f64,
    pub depth_v1: f64,
    pub depth_v2: f64,
    pub depth_exact: f64,
    /// The true case, from the label's `y` and `H` in P2's frame.
    pub case: GeometricCase,
}

/// Every target of one object, and whether (and where) it got a slot.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectTarget {
    pub line: usize,
    pub class_id: Option<usize>,
    pub slot: Option<usize>,
    pub skip: Option<SkipReason>,
    /// `None`: too small, occluded or truncated even for hard.
    pub difficulty: Option<Difficulty>,
    /// The 2D ground-truth box in image pixels (projected or annotated).
    pub box_2d: Rect,
    pub box_status: &'static str,
    pub center_2d: (f64, f64),
    pub center_3d: (f64, f64),
    /// Heatmap cell `(col, row)` and `row * W_out + col`.
    pub cell: (i64, i64),
    pub index: i64,
    pub radius: usize,
    /// In output cells.
    pub offset_2d: (f64, f64),
    pub size_2d: (f64, f64),
    pub offset_3d: (f64, f64),
    /// The depth target: the label's z, times the crop scale under the
    /// `monodle` convention.
    pub depth: f64,
    /// Whether the 3D terms are trained on this object: false on crops
    /// under the `monodle` convention (MonoDLE's `mask_3d`).
    pub mask_3d: bool,
    /// alpha and rotation_y of the sample (`pi - a` when it is flipped).
    pub alpha: f64,
    pub rotation_y: f64,
    pub size_3d: [f64; 3],
    pub size_3d_residual: [f64; 3],
    pub heading_bin: usize,
    pub heading_res: f64,
    pub geometry: Geometry,
}

/// The paper's geometry for a label ([`box_geometry`]) with the height
/// `box_h` of the 2D ground-truth box; NaN where a formula is undefined.
pub fn object_geometry(label: &Label, cam: &Camera, calib: &Calib, box_h: f64) -> Geometry {
    let g = box_geometry(
        &label.box3d(),
        cam,
        calib.p2_offset().unwrap_or([0.0; 3]),
        box_h,
    );
    let or_nan = |z: Option<f64>| z.unwrap_or(f64::NAN);
    Geometry {
        dz_max: g.dz_max,
        tan_beta: g.tan_beta,
        box_h,
        depth_eq1: or_nan(g.depths.full),
        depth_v1: or_nan(g.depths.v1),
        depth_v2: or_nan(g.depths.v2),
        depth_exact: or_nan(g.depths.exact.map(|e| e.0)),
        case: g.case,
    }
}

/// Encodes every label line of a frame. Objects with a slot come first in
/// label order; `slot` numbers them `0..`.
pub fn encode_frame(
    labels: &[(usize, &Label)],
    cam: &Camera,
    calib: &Calib,
    image: (u32, u32),
    cfg: &TargetConfig,
) -> Vec<ObjectTarget> {
    encode_sample(
        labels,
        cam,
        calib,
        image,
        cfg,
        &SampleSpec::plain(cfg.input),
    )
}

/// Encodes every label line of a frame as the sample `sample` takes of
/// it. Which objects are used is decided on the frame (class, difficulty,
/// depth range, box: the label's own values), where they land on the
/// sample: the box, the centres and the cells go through the sample's
/// [`ImageTransform`] (the mirror and the crop), alpha becomes `pi -
/// alpha` on a flip, and the depth convention sets the depth target and
/// `mask_3d`. Boxes and centres in the result stay in frame pixels; the
/// geometry (`dz_max`, `tan_beta`, the depths) is that of the frame, which
/// the `geometric` convention leaves invariant. An object whose centre
/// leaves the sample is skipped as `center_outside`: a sample can be empty.
pub fn encode_sample(
    labels: &[(usize, &Label)],
    cam: &Camera,
    calib: &Calib,
    image: (u32, u32),
    cfg: &TargetConfig,
    sample: &SampleSpec,
) -> Vec<ObjectTarget> {
    let (out_w, out_h) = cfg.output_size();
    let augment = &sample.augment;
    let transform = sample.transform(image);
    let stride = cfg.stride as f64;
    let to_cells = |u: f64, v: f64| {
        let (x, y) = transform.apply(u, v);
        (x / stride, y / stride)
    };
    let (depth_factor, mask_3d) = (sample.depth_factor(), sample.mask_3d());
    let mut next_slot = 0;
    let mut out = Vec::with_capacity(labels.len());
    for &(line, label) in labels {
        let class_id = label
            .class
            .and_then(|c| cfg.classes.iter().position(|k| *k == c));
        let merged = label
            .class
            .and_then(|c| cfg.merged.iter().find(|m| m.0 == c).map(|m| m.1));
        let diff = difficulty_in(&cfg.profile.difficulty, label, HeightRule::PlusOne);
        let projected = if label.box3d().has_volume() {
            let pb = project_box(&label.box3d(), cam, image.0, image.1, cfg.clip, cfg.near);
            pb.rect.map(|r| (r, pb.status.as_str()))
        } else {
            None
        };
        let (box_2d, box_status) = match cfg.boxes {
            BoxSource::Annotated => (Some(label.bbox), "annotated"),
            BoxSource::Projected => match projected {
                Some((r, s)) => (Some(r), s),
                None => (None, "no_box"),
            },
        };
        let b = box_2d.unwrap_or(label.bbox);
        let center_2d = ((b.x1 + b.x2) / 2.0, (b.y1 + b.y2) / 2.0);
        let center_3d = if label.z > 0.0 {
            cam.project(&label.box3d().centre())
        } else {
            [f64::NAN, f64::NAN]
        };
        let center_3d = (center_3d[0], center_3d[1]);
        let heat_center = match cfg.center {
            CenterMode::Projected3d => center_3d,
            CenterMode::Box2d => center_2d,
        };
        let (hx, hy) = to_cells(heat_center.0, heat_center.1);
        let cell = (cfg.cell_rounding.cell(hx), cfg.cell_rounding.cell(hy));
        let (c2x, c2y) = to_cells(center_2d.0, center_2d.1);
        let (c3x, c3y) = to_cells(center_3d.0, center_3d.1);
        let sample_box = transform.apply_rect(&b);
        let size_2d = (
            sample_box.x2 / stride - sample_box.x1 / stride,
            sample_box.y2 / stride - sample_box.y1 / stride,
        );
        let mean = label
            .class
            .map(|c| cfg.mean_sizes.of_in(cfg.profile, c))
            .unwrap_or([0.0; 3]);
        let size_3d = [label.h, label.w, label.l];
        let (alpha, rotation_y) = if augment.flip {
            (mirror_angle(label.alpha), mirror_angle(label.ry))
        } else {
            (label.alpha, label.ry)
        };
        let (heading_bin, heading_res) = heading_bin(alpha);
        let geometry = object_geometry(label, cam, calib, b.height());
        let inside =
            cell.0 >= 0 && cell.1 >= 0 && (cell.0 as usize) < out_w && (cell.1 as usize) < out_h;
        let skip = if label.is_dontcare() {
            Some(SkipReason::DontCare)
        } else if label.two_d_only {
            Some(SkipReason::TwoDOnly)
        } else if !object_errors(label, line, image).is_empty() {
            Some(SkipReason::InvalidLabel)
        } else if class_id.is_none() && merged.is_none() {
            Some(SkipReason::Class)
        } else if cfg.skip_unknown_difficulty && diff.is_none() {
            Some(SkipReason::UnknownDifficulty)
        } else if label.z < cfg.depth_range.0 || label.z > cfg.depth_range.1 {
            Some(SkipReason::DepthRange)
        } else if box_2d.is_none() {
            Some(SkipReason::NoBox)
        } else if !inside || !hx.is_finite() || !hy.is_finite() {
            Some(SkipReason::CenterOutside)
        } else if class_id.is_none() {
            Some(SkipReason::MergedHeatmapOnly)
        } else if let (Some(rule), Some(points)) =
            (cfg.profile.min_lidar_points.as_ref(), label.lidar_points)
        {
            if rule.too_few(label.class, points) {
                Some(SkipReason::FewLidarPoints)
            } else if next_slot >= cfg.max_objects {
                Some(SkipReason::MaxObjects)
            } else {
                None
            }
        } else if next_slot >= cfg.max_objects {
            Some(SkipReason::MaxObjects)
        } else {
            None
        };
        let slot = skip.is_none().then(|| {
            next_slot += 1;
            next_slot - 1
        });
        out.push(ObjectTarget {
            line,
            class_id,
            slot,
            skip,
            difficulty: diff,
            box_2d: b,
            box_status,
            center_2d,
            center_3d,
            cell,
            // Saturating: a centre projected absurdly far (a label with
            // x = 1e20) saturates its cell, and is skipped as
            // center_outside; its index must not overflow on the way.
            index: cell.1.saturating_mul(out_w as i64).saturating_add(cell.0),
            radius: heatmap_radius(size_2d.0, size_2d.1),
            offset_2d: (c2x - cell.0 as f64, c2y - cell.1 as f64),
            size_2d,
            offset_3d: (c3x - cell.0 as f64, c3y - cell.1 as f64),
            // z * 1 is z: the plain frame's depths are unchanged bit for bit.
            depth: label.z * depth_factor,
            mask_3d,
            alpha,
            rotation_y,
            size_3d,
            size_3d_residual: [
                size_3d[0] - mean[0],
                size_3d[1] - mean[1],
                size_3d[2] - mean[2],
            ],
            heading_bin,
            heading_res,
            geometry,
        });
    }
    out
}

/// The heatmap channel an encoded object is drawn on, if any.
pub fn heatmap_channel(
    t: &ObjectTarget,
    class: Option<ObjectClass>,
    cfg: &TargetConfig,
) -> Option<usize> {
    match t.skip {
        None | Some(SkipReason::FewLidarPoints) => t.class_id,
        Some(SkipReason::MergedHeatmapOnly) => {
            class.and_then(|c| cfg.merged.iter().find(|m| m.0 == c).map(|m| m.1))
        }
        _ => None,
    }
}

/// The class heatmaps of one frame, channel-major `[C, H_out, W_out]`:
/// the Gaussian of every object that is drawn ([`heatmap_channel`]),
/// merged by max. `targets` writes it and `show` draws it.
pub fn heatmaps(
    targets: &[ObjectTarget],
    objects: &[(usize, &Label)],
    cfg: &TargetConfig,
) -> Vec<f32> {
    let (w, h) = cfg.output_size();
    let n = w * h;
    let mut heat = vec![0f32; cfg.classes.len() * n];
    for (t, (_, label)) in targets.iter().zip(objects) {
        if let Some(ch) = heatmap_channel(t, label.class, cfg) {
            draw_gaussian(
                &mut heat[ch * n..(ch + 1) * n],
                w,
                h,
                t.cell.0 as usize,
                t.cell.1 as usize,
                t.radius,
            );
        }
    }
    heat
}

/// Dense per-cell geometry of one frame at output resolution.
#[derive(Debug, Clone, PartialEq)]
pub struct DenseMaps {
    pub depth: Vec<f32>,
    pub dz_max: Vec<f32>,
    /// Channel-major `[3, H, W]`: x, y, z of the back-projected cell centre.
    pub xyz: Vec<f32>,
    /// Slot + 1 of the object owning the cell, 0 where none.
    pub object: Vec<i16>,
    pub mask: Vec<u8>,
}

/// For every cell whose centre lies inside an object's 2D box (objects
/// with a slot), the object's Eq. 1 depth and `dz_max`, and the 3D point at
/// that depth through the cell centre. The nearest object (smallest label
/// z) wins where boxes overlap. Cells are those of the sample `transform`
/// makes; with `mirror_3d` (a flip under the `geometric` convention) the
/// points are in the mirrored world, `x -> -x`.
pub fn dense_maps(
    targets: &[ObjectTarget],
    cam: &Camera,
    transform: &ImageTransform,
    mirror_3d: bool,
    cfg: &TargetConfig,
) -> DenseMaps {
    let (w, h) = cfg.output_size();
    let n = w * h;
    let mut maps = DenseMaps {
        depth: vec![0.0; n],
        dz_max: vec![0.0; n],
        xyz: vec![0.0; 3 * n],
        object: vec![0; n],
        mask: vec![0; n],
    };
    let mut owner_z = vec![f64::INFINITY; n];
    let stride = cfg.stride as f64;
    for t in targets {
        let (Some(slot), depth) = (t.slot, t.geometry.depth_eq1) else {
            continue;
        };
        if !depth.is_finite() {
            continue;
        }
        let sample_box = transform.apply_rect(&t.box_2d);
        let (x1, y1, x2, y2) = (sample_box.x1, sample_box.y1, sample_box.x2, sample_box.y2);
        // Cells whose centre (c + 0.5) * stride lies in [x1, x2].
        let first = |a: f64| ((a / stride - 0.5).ceil().max(0.0)) as usize;
        let last = |b: f64, limit: usize| ((b / stride - 0.5).floor()).min(limit as f64 - 1.0);
        let (c0, r0) = (first(x1), first(y1));
        let (c1, r1) = (last(x2, w), last(y2, h));
        if c1 < 0.0 || r1 < 0.0 {
            continue;
        }
        for r in r0..=r1 as usize {
            for c in c0..=c1 as usize {
                let i = r * w + c;
                if t.depth >= owner_z[i] {
                    continue;
                }
                owner_z[i] = t.depth;
                let (u, v) = transform.invert((c as f64 + 0.5) * stride, (r as f64 + 0.5) * stride);
                let mut p = cam.back_project(u, v, depth);
                if mirror_3d {
                    p.x = -p.x;
                }
                maps.depth[i] = depth as f32;
                maps.dz_max[i] = t.geometry.dz_max as f32;
                maps.xyz[i] = p.x as f32;
                maps.xyz[n + i] = p.y as f32;
                maps.xyz[2 * n + i] = p.z as f32;
                maps.object[i] = slot as i16 + 1;
                maps.mask[i] = 1;
            }
        }
    }
    maps
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::angles::heading_from_bin;
    use crate::geometry::projection::Divisor;
    use crate::kitti::calib::parse_calib;
    use crate::kitti::label::{parse_labels, ScoreField};

    #[test]
    fn gaussian_radius_vectors_from_the_conventions_doc() {
        for (w, h, r) in [
            (10.0, 5.0, 1),
            (20.0, 10.0, 3),
            (40.0, 20.0, 7),
            (3.0, 3.0, 0),
        ] {
            assert_eq!(heatmap_radius(w, h), r, "({w}, {h})");
        }
    }

    #[test]
    fn gaussian_peaks_at_one_and_is_clipped_at_the_border() {
        let (w, h) = (8, 6);
        let mut ch = vec![0.0f32; w * h];
        draw_gaussian(&mut ch, w, h, 0, 5, 2);
        assert_eq!(ch[5 * w], 1.0);
        // sigma = 5/6: one cell away exp(-1 / (2 sigma^2)) = exp(-0.72).
        assert!((ch[5 * w + 1] - (-0.72f64).exp() as f32).abs() < 1e-6);
        assert!((ch[4 * w] - (-0.72f64).exp() as f32).abs() < 1e-6);
        // Nothing beyond the radius.
        assert_eq!(ch[5 * w + 3], 0.0);
        // Merging keeps the max.
        draw_gaussian(&mut ch, w, h, 1, 5, 0);
        assert_eq!(ch[5 * w + 1], 1.0);
        assert_eq!(ch[5 * w], 1.0);
    }

    /// The configuration of `kitti-prep targets` without flags (MonoDLE's
    /// input, stride, classes, depth range and mean sizes).
    fn config() -> TargetConfig {
        TargetConfig::default()
    }

    /// A single car on a pure pinhole calib (no P2 translation), so every
    /// target can be computed by hand.
    const CALIB: &str = "P2: 700 0 600 0 0 700 180 0 0 0 1 0\n";
    const CAR: &str = "Car 0.00 0 0.00 500 150 700 250 1.50 1.60 4.00 0.00 1.75 20.00 0.00\n";

    #[test]
    fn truncated_cells_keep_centres_just_left_of_the_map() {
        // x = -17.2 m puts the 3D centre at u = 600 - 700 * 17.2 / 20 = -2 px,
        // half a cell left of the map: floor skips it, MonoDLE's truncation
        // keeps it on cell 0 with offset -0.5.
        let (calib, _) = parse_calib(CALIB.as_bytes());
        let calib = calib.unwrap();
        let cam = calib.camera(Divisor::Homogeneous).unwrap();
        let car = "Car 0.00 0 0.00 0 150 88 250 1.50 1.60 4.00 -17.20 1.75 20.00 0.00\n";
        let f = parse_labels(car.as_bytes().to_vec(), ScoreField::Optional);
        let labels: Vec<_> = f.objects().collect();
        let floor = &encode_frame(&labels, &cam, &calib, (1280, 384), &config())[0];
        assert!(
            (floor.center_3d.0 + 2.0).abs() < 1e-9,
            "{:?}",
            floor.center_3d
        );
        assert_eq!(
            (floor.slot, floor.skip),
            (None, Some(SkipReason::CenterOutside))
        );
        let truncate = TargetConfig {
            cell_rounding: CellRounding::Truncate,
            ..config()
        };
        let kept = &encode_frame(&labels, &cam, &calib, (1280, 384), &truncate)[0];
        assert_eq!((kept.slot, kept.skip, kept.cell.0), (Some(0), None, 0));
        assert!(
            (kept.offset_3d.0 + 0.5).abs() < 1e-9,
            "{:?}",
            kept.offset_3d
        );
        // Inside the map the two rules agree.
        assert_eq!(
            CellRounding::Truncate.cell(3.7),
            CellRounding::Floor.cell(3.7)
        );
        assert_eq!(
            CellRounding::from_name("truncate"),
            Some(CellRounding::Truncate)
        );
    }

    #[test]
    fn a_single_car_by_hand() {
        let (calib, _) = parse_calib(CALIB.as_bytes());
        let calib = calib.unwrap();
        let cam = calib.camera(Divisor::Homogeneous).unwrap();
        let f = parse_labels(CAR.as_bytes().to_vec(), ScoreField::Optional);
        let labels: Vec<_> = f.objects().collect();
        let cfg = config();
        // Image 1280x384: the affine is the identity and cells are px / 4.
        let t = &encode_frame(&labels, &cam, &calib, (1280, 384), &cfg)[0];
        assert_eq!((t.slot, t.skip, t.class_id), (Some(0), None, Some(1)));
        // 3D centre (0, 1.0, 20) projects to (600, 180 + 700 * 1/20 = 215).
        assert_eq!(t.center_3d, (600.0, 215.0));
        assert_eq!(t.cell, (150, 53));
        assert_eq!(t.index, 53 * 320 + 150);
        assert!((t.offset_3d.0 - 0.0).abs() < 1e-12 && (t.offset_3d.1 - 0.75).abs() < 1e-12);
        // ry = 0: the box spans x = +-2 m; its near face (z = 19.2) gives the
        // extremes u = 600 -+ 700 * 2 / 19.2, v_bottom = 180 + 700 * 1.75 / 19.2,
        // and the far top edge v_top = 180 + 700 * 0.25 / 20.8.
        let (u1, u2) = (600.0 - 1400.0 / 19.2, 600.0 + 1400.0 / 19.2);
        let (v1, v2) = (180.0 + 175.0 / 20.8, 180.0 + 1225.0 / 19.2);
        let b = t.box_2d;
        assert!((b.x1 - u1).abs() < 1e-9 && (b.x2 - u2).abs() < 1e-9);
        assert!((b.y1 - v1).abs() < 1e-9 && (b.y2 - v2).abs() < 1e-9);
        assert!((t.size_2d.0 - (u2 - u1) / 4.0).abs() < 1e-9);
        assert!((t.offset_2d.0 - ((u1 + u2) / 8.0 - 150.0)).abs() < 1e-9);
        assert_eq!(t.radius, heatmap_radius((u2 - u1) / 4.0, (v2 - v1) / 4.0));
        // r3 of CornerNet's formula for 36.46 x 13.85 cells is 5.58.
        assert_eq!(t.radius, 5);
        assert_eq!((t.heading_bin, t.heading_res), (0, 0.0));
        assert!((t.size_3d_residual[2] - (4.0 - 3.52588311640418)).abs() < 1e-12);
        let gupnet = TargetConfig {
            mean_sizes: MeanSizes::Gupnet,
            ..config()
        };
        let none = TargetConfig {
            mean_sizes: MeanSizes::None,
            ..config()
        };
        let residual = |cfg: &TargetConfig| {
            encode_frame(&labels, &cam, &calib, (1280, 384), cfg)[0].size_3d_residual
        };
        assert!((residual(&gupnet)[2] - (4.0 - 3.88311640418)).abs() < 1e-12);
        assert_eq!(residual(&none), t.size_3d);
        // dz_max = (l |sin 0| + w |cos 0|) / 2 = 0.8.
        let g = t.geometry;
        assert!((g.dz_max - 0.8).abs() < 1e-12);
        assert!((g.tan_beta - 1.75 / 20.0).abs() < 1e-12);
        // The car's top (y - H = 0.25) is below the camera: Eq. 1 and the
        // exact variant recover z = 20; v1 and v2 do not.
        assert_eq!(g.case, GeometricCase::TopBelowCamera);
        assert!((g.depth_eq1 - 20.0).abs() < 1e-9, "{}", g.depth_eq1);
        assert!((g.depth_exact - 20.0).abs() < 1e-9);
        let h = v2 - v1;
        assert!((g.depth_v2 - 700.0 * 1.5 / h).abs() < 1e-9);
        assert!((g.depth_v1 - 700.0 / h * (2.0 * 0.0875 * 0.8 + 1.5)).abs() < 1e-9);
        assert!((g.depth_v2 - 20.0).abs() > 0.3);
    }

    #[test]
    fn decoding_the_targets_recovers_the_label_box() {
        // Real frame 000000 calib and a real car of the shared data.
        let calib_text = include_str!("../../fixtures/kitti/training/calib/000000.txt");
        let (calib, _) = parse_calib(calib_text.as_bytes());
        let calib = calib.unwrap();
        let cam = calib.camera(Divisor::Homogeneous).unwrap();
        let text = "Car 0.00 0 -1.67 657.39 190.13 700.07 223.39 1.41 1.58 4.36 3.18 2.27 34.38 -1.58\n\
                    Car 0.00 0 1.55 614.24 181.78 727.31 284.77 1.57 1.73 4.15 1.00 1.75 13.22 1.62\n";
        let f = parse_labels(text.as_bytes().to_vec(), ScoreField::Optional);
        let labels: Vec<_> = f.objects().collect();
        let cfg = config();
        let image = (1224, 370);
        let affine = ImageTransform::resize(image, cfg.input);
        for (t, (_, label)) in encode_frame(&labels, &cam, &calib, image, &cfg)
            .iter()
            .zip(&labels)
        {
            // centre cell + offset -> input px -> image px -> 3D at the depth.
            let (cu, cv) = affine.invert(
                (t.cell.0 as f64 + t.offset_3d.0) * 4.0,
                (t.cell.1 as f64 + t.offset_3d.1) * 4.0,
            );
            let centre = cam.back_project(cu, cv, t.depth);
            let mean = cfg.mean_sizes.of(ObjectClass::CAR);
            let size: Vec<f64> = (0..3).map(|k| t.size_3d_residual[k] + mean[k]).collect();
            let alpha = heading_from_bin(t.heading_bin, t.heading_res);
            let ry = crate::geometry::angles::ry_from_alpha(alpha, centre.x, centre.z);
            let bottom_y = centre.y + size[0] / 2.0;
            assert!(
                (centre.x - label.x).abs() < 1e-6,
                "x {} vs {}",
                centre.x,
                label.x
            );
            assert!((bottom_y - label.y).abs() < 1e-6);
            assert!((centre.z - label.z).abs() < 1e-12);
            for (got, want) in size.iter().zip([label.h, label.w, label.l]) {
                assert!((got - want).abs() < 1e-12);
            }
            // alpha in the label is rounded to 2 decimals; ry follows from it.
            assert!(
                crate::geometry::angles::angle_diff(ry, label.ry) < 0.02,
                "ry {ry} vs {}",
                label.ry
            );
        }
    }

    #[test]
    fn skip_reasons_in_order() {
        let (calib, _) = parse_calib(CALIB.as_bytes());
        let calib = calib.unwrap();
        let cam = calib.camera(Divisor::Homogeneous).unwrap();
        let text = "Van 0 0 0 500 150 700 250 1.5 1.6 4 0 1.75 20 0\n\
                    Car 0 3 0 500 150 700 250 1.5 1.6 4 0 1.75 20 0\n\
                    Car 0 0 0 500 150 700 250 1.5 1.6 4 0 1.75 70 0\n\
                    Car 0 0 0 500 150 700 250 1.5 1.6 4 60 1.75 20 0\n\
                    DontCare -1 -1 -10 1 1 20 20 -1 -1 -1 -1000 -1000 -1000 -10\n";
        let f = parse_labels(text.as_bytes().to_vec(), ScoreField::Optional);
        let labels: Vec<_> = f.objects().collect();
        let got: Vec<_> = encode_frame(&labels, &cam, &calib, (1280, 384), &config())
            .iter()
            .map(|t| t.skip)
            .collect();
        assert_eq!(
            got,
            vec![
                Some(SkipReason::Class),
                Some(SkipReason::UnknownDifficulty),
                Some(SkipReason::DepthRange),
                Some(SkipReason::NoBox),
                Some(SkipReason::DontCare)
            ]
        );
        let mut cfg = config();
        cfg.merged = vec![(ObjectClass::VAN, 1)];
        cfg.max_objects = 0;
        let got: Vec<_> = encode_frame(&labels[..1], &cam, &calib, (1280, 384), &cfg)
            .iter()
            .map(|t| t.skip)
            .collect();
        assert_eq!(got, vec![Some(SkipReason::MergedHeatmapOnly)]);
    }

    #[test]
    fn dense_maps_cover_the_box_and_back_project_to_the_depth() {
        let (calib, _) = parse_calib(CALIB.as_bytes());
        let calib = calib.unwrap();
        let cam = calib.camera(Divisor::Homogeneous).unwrap();
        let f = parse_labels(CAR.as_bytes().to_vec(), ScoreField::Optional);
        let labels: Vec<_> = f.objects().collect();
        let cfg = config();
        let targets = encode_frame(&labels, &cam, &calib, (1280, 384), &cfg);
        let maps = dense_maps(
            &targets,
            &cam,
            &ImageTransform::resize((1280, 384), cfg.input),
            false,
            &cfg,
        );
        let (w, h) = cfg.output_size();
        let b = targets[0].box_2d;
        let covered = maps.mask.iter().filter(|m| **m == 1).count();
        // Cells whose centre (c + 0.5) * 4 lies in the box.
        let count = |a: f64, z: f64| {
            (0..320)
                .filter(|c| ((*c as f64 + 0.5) * 4.0 >= a) && ((*c as f64 + 0.5) * 4.0 <= z))
                .count()
        };
        assert_eq!(covered, count(b.x1, b.x2) * count(b.y1, b.y2));
        let i = targets[0].cell.1 as usize * w + targets[0].cell.0 as usize;
        assert_eq!(maps.object[i], 1);
        assert!((maps.depth[i] - 20.0).abs() < 1e-4);
        assert!((maps.xyz[2 * w * h + i] - 20.0).abs() < 1e-4);
        // The cell centre (602, 214) back-projects to x = 2/700 * 20.
        assert!((maps.xyz[i] - (2.0 * 20.0 / 700.0) as f32).abs() < 1e-5);
        assert_eq!(maps.mask[0], 0);
        assert_eq!(maps.object[0], 0);
    }
}
