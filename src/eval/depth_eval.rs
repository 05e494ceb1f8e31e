//! The computation of `kitti-prep depth-eval`: which ground-truth objects
//! count, their pairing with detections (or with a table of per-object
//! depths) and the depth benchmark's errors per class in cumulative depth
//! ranges. [`DepthEvalConfig`] holds the choices with their defaults (the
//! command without flags) and their checks; [`crate::eval::depth_report`]
//! renders the result.
//!
//! Pure: the caller reads the label and result files (one [`DepthFrame`]
//! per frame of the split) and gets rows and figures back.

use std::collections::HashMap;
use std::path::Path;

use rayon::prelude::*;

use crate::eval::depth_metrics::{depth_errors, DepthErrors, ZRange};
use crate::eval::object_depths::parse_csv;
use crate::eval::overlap::{image_overlap, Normalise};
use crate::eval::pairing::{centre_pairs, iou_pairs, MIN_PAIR_IOU};
use crate::eval::{Detection, GroundTruth};
use crate::geometry::Camera;
use crate::kitti::difficulty::{difficulty_of_in, monodle_keeps_values, HeightRule};
use crate::kitti::profile::{DifficultyRule, KITTI_DIFFICULTY};
use crate::kitti::ObjectClass;
use crate::problem::{Problem, Severity};

/// How a detection is paired with an object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DepthMatching {
    /// The same-class detection with the highest 2D IoU (at least
    /// [`MIN_PAIR_IOU`]), each detection used once, greedy by IoU.
    #[default]
    Iou2d,
    /// The same-class detection whose projected 3D centre lies within the
    /// object's 2D box, nearest to the object's projected 3D centre, greedy
    /// by distance (needs each frame's camera).
    Centre,
}

impl DepthMatching {
    /// The rule in words, for the report's header.
    pub fn describe(self) -> &'static str {
        match self {
            DepthMatching::Iou2d => "2D IoU >= 0.5",
            DepthMatching::Centre => "projected 3D centre in the 2D box",
        }
    }
}

/// Which ground-truth objects count.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CountedObjects {
    /// Those MonoDLE's loader keeps
    /// ([`crate::kitti::difficulty::monodle_keeps_values`]).
    #[default]
    Monodle,
    /// Those of a devkit difficulty level.
    Devkit,
    /// Every object of the class.
    All,
}

impl CountedObjects {
    /// Whether `g` counts; `levels`: the profile's difficulty levels (for
    /// [`CountedObjects::Devkit`]; MonoDLE's rule is KITTI's).
    pub fn keeps(self, g: &GroundTruth, levels: &DifficultyRule) -> bool {
        match self {
            CountedObjects::Monodle => {
                monodle_keeps_values(g.truncation, g.occlusion, &g.bbox, g.box3d.z)
            }
            CountedObjects::Devkit => difficulty_of_in(
                levels,
                g.truncation,
                g.occlusion,
                &g.bbox,
                HeightRule::Devkit,
            )
            .is_some(),
            CountedObjects::All => true,
        }
    }

    /// The rule in words, for the report's header.
    pub fn describe(self) -> &'static str {
        match self {
            CountedObjects::Monodle => "MonoDLE's (known difficulty by y2 - y1 + 1, 2 <= z <= 65)",
            CountedObjects::Devkit => "the devkit's difficulty levels",
            CountedObjects::All => "all",
        }
    }
}

/// What depth-eval computes: the classes (each once, in report order), the
/// depth ranges of the label z (each once), the pairing rule and the
/// counted objects. `Default` is `kitti-prep depth-eval` without flags.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthEvalConfig {
    pub classes: Vec<ObjectClass>,
    pub ranges: Vec<ZRange>,
    pub matching: DepthMatching,
    pub objects: CountedObjects,
    /// The difficulty levels of `--objects devkit` (the profile's).
    pub levels: DifficultyRule,
}

impl Default for DepthEvalConfig {
    fn default() -> Self {
        DepthEvalConfig {
            classes: crate::kitti::profile::DatasetProfile::kitti().evaluated_classes(),
            ranges: [10.0, 20.0, 30.0, 40.0]
                .map(|hi| ZRange { lo: 0.0, hi })
                .to_vec(),
            matching: DepthMatching::default(),
            objects: CountedObjects::default(),
            levels: KITTI_DIFFICULTY,
        }
    }
}

impl DepthEvalConfig {
    /// The configuration of these choices, checked: classes given twice
    /// are kept once, DontCare is refused, and so are a range given twice
    /// and a range that is not `0 <= lo < hi`. The messages name the
    /// command's flags (`--classes`, `--ranges`).
    pub fn new(
        classes: &[ObjectClass],
        ranges: &[ZRange],
        matching: DepthMatching,
        objects: CountedObjects,
    ) -> anyhow::Result<Self> {
        let mut unique = Vec::new();
        for &c in classes {
            if c == ObjectClass::DONT_CARE {
                anyhow::bail!("--classes: DontCare marks regions, not objects with a depth");
            }
            if !unique.contains(&c) {
                unique.push(c);
            }
        }
        let mut checked: Vec<ZRange> = Vec::new();
        for &r in ranges {
            if !(r.lo >= 0.0 && r.lo < r.hi) {
                anyhow::bail!("--ranges: '{}': need 0 <= lo < hi", r.key());
            }
            if checked.contains(&r) {
                anyhow::bail!("--ranges: {} given twice", r.key());
            }
            checked.push(r);
        }
        Ok(DepthEvalConfig {
            classes: unique,
            ranges: checked,
            matching,
            objects,
            levels: KITTI_DIFFICULTY,
        })
    }

    /// Whether ground-truth object `g` is counted: one of the classes, and
    /// kept by the objects rule.
    pub fn counts(&self, g: &GroundTruth) -> bool {
        self.classes.contains(&g.class) && self.objects.keeps(g, &self.levels)
    }
}

/// One frame as read: its ground truth (with each object's line in the
/// label file) and, when depths come from detections, its detections
/// (with their lines in the result file) and, for
/// [`DepthMatching::Centre`], its camera (`None` where the calibration
/// could not be read: then nothing in the frame is paired).
#[derive(Debug, Clone, Copy)]
pub struct DepthFrame<'a> {
    pub ground_truth: &'a [GroundTruth],
    pub lines: &'a [usize],
    pub detections: &'a [Detection],
    pub detection_lines: &'a [usize],
    pub camera: Option<&'a Camera>,
}

/// One counted object and its prediction.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectRow {
    /// The frame's index in the split.
    pub frame: usize,
    pub class: ObjectClass,
    /// The object's line in its label file.
    pub line: usize,
    pub z_gt: f64,
    /// The paired prediction: its line in the result file (none for a
    /// depth table), how well it fits (the 2D IoU, or the pixel distance
    /// of the projected centres), and its z.
    pub det_line: Option<usize>,
    pub fit: Option<f64>,
    pub z_pred: Option<f64>,
}

/// The counted objects of each frame (`frames[f]` is frame `f` of the
/// split) with the detections paired with them by `config.matching`.
pub fn pair_frames(config: &DepthEvalConfig, frames: &[DepthFrame]) -> Vec<ObjectRow> {
    let per_frame: Vec<Vec<ObjectRow>> = frames
        .par_iter()
        .enumerate()
        .map(|(f, frame)| pair_frame(config, f, frame))
        .collect();
    per_frame.into_iter().flatten().collect()
}

fn pair_frame(config: &DepthEvalConfig, f: usize, frame: &DepthFrame) -> Vec<ObjectRow> {
    let (gt, dets) = (frame.ground_truth, frame.detections);
    let cam = match config.matching {
        DepthMatching::Centre => frame.camera,
        DepthMatching::Iou2d => None,
    };
    let pairs = match (cam, config.matching) {
        (Some(cam), _) => centre_pairs(gt, dets, &config.classes, cam),
        (None, DepthMatching::Centre) => vec![None; gt.len()],
        (None, DepthMatching::Iou2d) => iou_pairs(gt, dets, &config.classes, MIN_PAIR_IOU),
    };
    (0..gt.len())
        .filter(|&i| config.counts(&gt[i]))
        .map(|i| {
            let g = &gt[i];
            let d = pairs[i].map(|d| &dets[d]);
            let fit = d.map(|d| match cam {
                Some(cam) => {
                    let a = cam.project(&g.box3d.centre());
                    let b = cam.project(&d.box3d.centre());
                    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
                }
                None => image_overlap(&d.bbox, &g.bbox, Normalise::Union),
            });
            ObjectRow {
                frame: f,
                class: g.class,
                line: frame.lines[i],
                z_gt: g.box3d.z,
                det_line: pairs[i].map(|d| frame.detection_lines[d]),
                fit,
                z_pred: d.map(|d| d.box3d.z),
            }
        })
        .collect()
}

/// The counted objects with the depths of a per-object depth table (the
/// CSV of [`crate::eval::object_depths`], read from `file` as `bytes`),
/// and the problems of its rows (placed in `file`): a row naming a frame
/// outside the split (`ids`) is left out quietly (a table of the whole val
/// split read for a smaller one); one naming a line that is no object of
/// its class, or whose z_gt is not the label's z, is an error (the table
/// was written from other labels). Objects without a row are unpaired.
pub fn rows_from_depth_table(
    config: &DepthEvalConfig,
    file: &Path,
    bytes: &[u8],
    ids: &[String],
    frames: &[DepthFrame],
) -> (Vec<ObjectRow>, Vec<Problem>) {
    let (table, line_problems) = parse_csv(bytes);
    let mut problems: Vec<Problem> = line_problems
        .into_iter()
        .map(|p| p.in_file(file, None))
        .collect();
    let frame_of: HashMap<&str, usize> = ids
        .iter()
        .enumerate()
        .map(|(f, id)| (id.as_str(), f))
        .collect();
    let mut given: HashMap<(usize, usize), f64> = HashMap::new();
    // Rows of frames outside the split: not evaluated, counted in one
    // warning (a table of another split must not pass unnoticed).
    let mut outside: Option<(usize, usize, String)> = None;
    for (row_line, r) in &table {
        let Some(&f) = frame_of.get(r.frame.as_str()) else {
            let o = outside.get_or_insert((0, *row_line, r.frame.clone()));
            o.0 += 1;
            continue;
        };
        let t = &frames[f];
        let at = t.lines.iter().position(|&l| l == r.line);
        let bad = |msg: String| {
            let mut p = Problem::new(Severity::Error, "depth_table", Some(file), msg);
            p.frame = Some(r.frame.clone());
            p.line = Some(*row_line);
            p.field = Some("line".into());
            p
        };
        match at {
            None => problems.push(bad(format!(
                "frame {} line {}: no object on that line of the labels",
                r.frame, r.line
            ))),
            Some(i) if t.ground_truth[i].class != r.class => problems.push(bad(format!(
                "frame {} line {}: the labels have a {} there, the table a {}",
                r.frame,
                r.line,
                t.ground_truth[i].class.name(),
                r.class.name()
            ))),
            Some(i) if (t.ground_truth[i].box3d.z - r.z_gt).abs() > 1e-6 => {
                problems.push(bad(format!(
                    "frame {} line {}: z_gt {} is not the label's z {}",
                    r.frame, r.line, r.z_gt, t.ground_truth[i].box3d.z
                )))
            }
            Some(_) => {
                given.insert((f, r.line), r.z_pred);
            }
        }
    }
    if let Some((n, line, frame)) = outside {
        let mut p = Problem::new(
            Severity::Warning,
            "frame",
            Some(file),
            format!(
                "{n} rows are of frames not in the split (the first, line {line}, of frame '{frame}'): not evaluated"
            ),
        );
        p.line = Some(line);
        problems.push(p);
    }
    let mut rows = Vec::new();
    for (f, t) in frames.iter().enumerate() {
        for (i, g) in t.ground_truth.iter().enumerate() {
            if !config.counts(g) {
                continue;
            }
            rows.push(ObjectRow {
                frame: f,
                class: g.class,
                line: t.lines[i],
                z_gt: g.box3d.z,
                det_line: None,
                fit: None,
                z_pred: given.get(&(f, t.lines[i])).copied(),
            });
        }
    }
    (rows, problems)
}

/// The figures of one class in one range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeFigures {
    /// Counted objects with their label z in the range.
    pub count: usize,
    /// Those with a predicted depth.
    pub matched: usize,
    /// The errors of the matched ones, `None` without any.
    pub errors: Option<DepthErrors>,
}

/// The figures of the objects `rows` in `range`.
pub fn figures(rows: &[&ObjectRow], range: ZRange) -> RangeFigures {
    let inside: Vec<&&ObjectRow> = rows.iter().filter(|r| range.contains(r.z_gt)).collect();
    let pairs: Vec<(f64, f64)> = inside
        .iter()
        .filter_map(|r| r.z_pred.map(|p| (p, r.z_gt)))
        .collect();
    RangeFigures {
        count: inside.len(),
        matched: pairs.len(),
        errors: depth_errors(&pairs),
    }
}

/// One class's figures: its counted objects, those paired, and one
/// [`RangeFigures`] per range of the configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassDepths {
    pub class: ObjectClass,
    pub objects: usize,
    pub paired: usize,
    pub ranges: Vec<RangeFigures>,
}

/// What depth-eval reports: the rows (a prediction at or behind the
/// camera counted as unpaired), how many predictions that cleared, and the
/// figures per class of the configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthEvaluation {
    pub ranges: Vec<ZRange>,
    pub rows: Vec<ObjectRow>,
    pub non_positive: usize,
    pub classes: Vec<ClassDepths>,
}

/// The figures of `rows` (from [`pair_frames`] or
/// [`rows_from_depth_table`]). A depth at or behind the camera has no
/// logarithm: such a pairing counts as none.
pub fn evaluate_depths(config: &DepthEvalConfig, mut rows: Vec<ObjectRow>) -> DepthEvaluation {
    let mut non_positive = 0;
    for r in &mut rows {
        if r.z_pred.is_some_and(|z| z <= 0.0) {
            r.z_pred = None;
            non_positive += 1;
        }
    }
    let classes = config
        .classes
        .iter()
        .map(|&c| {
            let of_class: Vec<&ObjectRow> = rows.iter().filter(|r| r.class == c).collect();
            ClassDepths {
                class: c,
                objects: of_class.len(),
                paired: of_class.iter().filter(|r| r.z_pred.is_some()).count(),
                ranges: config
                    .ranges
                    .iter()
                    .map(|&r| figures(&of_class, r))
                    .collect(),
            }
        })
        .collect();
    DepthEvaluation {
        ranges: config.ranges.clone(),
        rows,
        non_positive,
        classes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(z_gt: f64, z_pred: Option<f64>) -> ObjectRow {
        ObjectRow {
            frame: 0,
            class: ObjectClass::CAR,
            line: 1,
            z_gt,
            det_line: None,
            fit: None,
            z_pred,
        }
    }

    #[test]
    fn unpaired_objects_count_but_stay_out_of_the_metrics() {
        let rows = [row(5.0, Some(5.5)), row(8.0, None), row(15.0, Some(15.0))];
        let refs: Vec<&ObjectRow> = rows.iter().collect();
        let f = figures(&refs, ZRange { lo: 0.0, hi: 10.0 });
        assert_eq!((f.count, f.matched), (2, 1));
        let e = f.errors.unwrap();
        assert!((e.abs_rel - 10.0).abs() < 1e-12);
        let f = figures(&refs, ZRange { lo: 0.0, hi: 20.0 });
        assert_eq!((f.count, f.matched), (3, 2));
        assert!((f.errors.unwrap().abs_rel - 5.0).abs() < 1e-12);
        let f = figures(&refs, ZRange { lo: 20.0, hi: 30.0 });
        assert_eq!((f.count, f.matched, f.errors), (0, 0, None));
    }

    /// The checks: classes kept once in order, DontCare refused, a range
    /// twice or empty refused; the default is the command's.
    #[test]
    fn the_config_checks_its_choices() {
        const CAR: ObjectClass = ObjectClass::CAR;
        const PEDESTRIAN: ObjectClass = ObjectClass::PEDESTRIAN;
        const DONT_CARE: ObjectClass = ObjectClass::DONT_CARE;
        let r = |lo, hi| ZRange { lo, hi };
        let c = DepthEvalConfig::new(
            &[CAR, PEDESTRIAN, CAR],
            &[r(0.0, 10.0), r(5.0, 20.0)],
            DepthMatching::Centre,
            CountedObjects::All,
        )
        .unwrap();
        assert_eq!(c.classes, vec![CAR, PEDESTRIAN]);
        assert_eq!(c.ranges, vec![r(0.0, 10.0), r(5.0, 20.0)]);
        let err = |classes: &[ObjectClass], ranges: &[ZRange]| {
            DepthEvalConfig::new(
                classes,
                ranges,
                DepthMatching::Iou2d,
                CountedObjects::Monodle,
            )
            .unwrap_err()
            .to_string()
        };
        assert!(err(&[CAR, DONT_CARE], &[]).contains("DontCare marks regions"));
        assert_eq!(
            err(&[CAR], &[r(0.0, 10.0), r(0.0, 10.0)]),
            "--ranges: 0-10 given twice"
        );
        assert!(err(&[CAR], &[r(10.0, 10.0)]).contains("need 0 <= lo < hi"));
        let d = DepthEvalConfig::default();
        assert_eq!(d.classes, vec![CAR, PEDESTRIAN, ObjectClass::CYCLIST]);
        let keys: Vec<String> = d.ranges.iter().map(|r| r.key()).collect();
        assert_eq!(keys, ["0-10", "0-20", "0-30", "0-40"]);
        assert_eq!(
            (d.matching, d.objects),
            (DepthMatching::Iou2d, CountedObjects::Monodle)
        );
    }

    /// A prediction at or behind the camera counts as unpaired, and is
    /// counted.
    #[test]
    fn depths_at_or_behind_the_camera_are_unpaired() {
        let config = DepthEvalConfig {
            classes: vec![ObjectClass::CAR],
            ranges: vec![ZRange { lo: 0.0, hi: 40.0 }],
            ..DepthEvalConfig::default()
        };
        let rows = vec![
            row(5.0, Some(0.0)),
            row(8.0, Some(-1.0)),
            row(9.0, Some(9.9)),
        ];
        let e = evaluate_depths(&config, rows);
        assert_eq!(e.non_positive, 2);
        assert_eq!((e.classes[0].objects, e.classes[0].paired), (3, 1));
        assert_eq!(e.classes[0].ranges[0].matched, 1);
        assert!((e.classes[0].ranges[0].errors.unwrap().abs_rel - 10.0).abs() < 1e-9);
    }
}
