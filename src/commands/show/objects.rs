//! The objects of one frame as `show` draws them: the ground truth with
//! its targets and projected boxes, the second label set (or the
//! detections with their verdicts), the DontCare regions and the summary
//! line, cut to [`MAX_DRAWN_OBJECTS`] per set.

use std::collections::HashMap;

use super::options::{FrameInput, FrameSummary, MAX_DRAWN_OBJECTS};
use super::palette::*;
use crate::draw::raster::Colour;
use crate::eval::matches::Status;
use crate::geometry::projection::{ClipMode, DEFAULT_NEAR_PLANE};
use crate::geometry::{Camera, Rect};
use crate::kitti::repair::fix_box;
use crate::kitti::Label;
use crate::targets::encode::{ObjectTarget, SkipReason};

/// One ground-truth object as drawn.
pub(super) struct GtObject<'a> {
    pub(super) line: usize,
    pub(super) label: &'a Label,
    pub(super) target: &'a ObjectTarget,
    /// The projected 2D box (fix-boxes' rounding), `None` when kept as
    /// annotated.
    pub(super) projected: Option<Rect>,
    /// With `--pred`: no detection took it (a false negative).
    pub(super) missed: bool,
}

impl GtObject<'_> {
    pub(super) fn skipped(&self) -> Option<SkipReason> {
        self.target.skip
    }
    pub(super) fn has_box(&self) -> bool {
        self.label.box3d().has_volume()
    }
}

/// One object of the second label set as drawn.
pub(super) struct SecondObject<'a> {
    pub(super) label: &'a Label,
    /// Its colour: [`SECOND`], or with `--pred` its verdict's.
    pub(super) colour: Colour,
    /// With `--pred`: the devkit's verdict (`None`: a class it does not
    /// evaluate).
    pub(super) status: Option<Status>,
    /// The first ground-truth object (its index in the frame's ground
    /// truth, not its line) with the same class and 3D box (a repaired
    /// folder from fix-boxes changes only 2D boxes): then only the 2D box
    /// is drawn, the rest would hide the ground truth's.
    pub(super) same_as: Option<usize>,
}

/// Whether two labels describe the same object in 3D.
pub(super) fn same_3d(a: &Label, b: &Label) -> bool {
    let close = |x: f64, y: f64| (x - y).abs() < 1e-6;
    a.class_name == b.class_name
        && close(a.h, b.h)
        && close(a.w, b.w)
        && close(a.l, b.l)
        && close(a.x, b.x)
        && close(a.y, b.y)
        && close(a.z, b.z)
        && close(a.ry, b.ry)
}

/// The ground-truth labels by class and 3D box quantised to buckets of
/// 1/1024 (shifted off the two-decimal grid of label files), to find the
/// first one [`same_3d`] as a label among the few in neighbouring buckets
/// instead of scanning them all.
pub(super) struct Same3dIndex<'a> {
    labels: Vec<&'a Label>,
    buckets: HashMap<(&'a str, [i64; 7]), Vec<usize>>,
}

fn box_values(l: &Label) -> [f64; 7] {
    [l.h, l.w, l.l, l.x, l.y, l.z, l.ry]
}

/// The bucket of a value: values closer than 1e-6 share it or are in
/// adjacent ones.
fn bucket(v: f64) -> i64 {
    (v * 1024.0 + 0.3718).floor() as i64
}

impl<'a> Same3dIndex<'a> {
    pub(super) fn new(labels: impl IntoIterator<Item = &'a Label>) -> Self {
        let labels: Vec<&Label> = labels.into_iter().collect();
        let mut buckets: HashMap<(&str, [i64; 7]), Vec<usize>> = HashMap::new();
        for (k, l) in labels.iter().enumerate() {
            let key = box_values(l).map(bucket);
            buckets
                .entry((l.class_name.as_str(), key))
                .or_default()
                .push(k);
        }
        Same3dIndex { labels, buckets }
    }

    /// The index of the first label [`same_3d`] as `l`, as
    /// `labels.iter().position(|g| same_3d(g, l))` finds it.
    pub(super) fn find(&self, l: &Label) -> Option<usize> {
        // Each value's possible buckets: one, or two near a bucket edge
        // (the margin covers the rounding of the scaling).
        let ranges = box_values(l).map(|v| (bucket(v - 2e-6), bucket(v + 2e-6)));
        let mut key = ranges.map(|r| r.0);
        let mut first: Option<usize> = None;
        loop {
            if let Some(ks) = self.buckets.get(&(l.class_name.as_str(), key)) {
                if let Some(&k) = ks.iter().find(|&&k| same_3d(self.labels[k], l)) {
                    first = Some(first.map_or(k, |f| f.min(k)));
                }
            }
            // The next key of the product of the ranges, odometer-wise.
            let mut d = 0;
            while d < 7 && key[d] >= ranges[d].1 {
                key[d] = ranges[d].0;
                d += 1;
            }
            if d == 7 {
                return first;
            }
            key[d] += 1;
        }
    }
}

/// The colour of a detection's verdict: true positives green, false
/// positives red, the rest (ignored, below the lowest threshold, a class
/// the devkit does not evaluate) grey.
pub(super) fn verdict_colour(s: Option<Status>) -> Colour {
    match s {
        Some(Status::Tp) => TRUE_POSITIVE,
        Some(Status::Fp) => FALSE_POSITIVE,
        _ => NOT_COUNTED,
    }
}

/// What is drawn of a frame, and its summary.
pub(super) struct FrameObjects<'a> {
    pub(super) gt: Vec<GtObject<'a>>,
    pub(super) second: Vec<SecondObject<'a>>,
    pub(super) dontcare: Vec<Rect>,
    pub(super) summary: FrameSummary,
}

/// The frame's objects (`objects`, with their `targets` in the same
/// order) as drawn, the first [`MAX_DRAWN_OBJECTS`] of each set, and the
/// summary counting them all.
pub(super) fn frame_objects<'a>(
    input: &'a FrameInput,
    objects: &[(usize, &'a Label)],
    targets: &'a [ObjectTarget],
    cam: &Camera,
) -> FrameObjects<'a> {
    let size = input.image.dimensions();
    let mut gt = Vec::new();
    let mut dontcare = Vec::new();
    let mut summary = FrameSummary::default();
    for ((line, label), target) in objects.iter().zip(targets) {
        if label.is_dontcare() {
            dontcare.push(label.bbox);
            continue;
        }
        summary.objects += 1;
        match target.skip {
            None => summary.kept += 1,
            Some(r) => *summary.skipped.entry(r.as_str()).or_default() += 1,
        }
        if gt.len() == MAX_DRAWN_OBJECTS {
            continue;
        }
        let projected = fix_box(label, cam, size, ClipMode::Hull, DEFAULT_NEAR_PLANE).rect;
        gt.push(GtObject {
            line: *line,
            label,
            target,
            projected,
            missed: input
                .verdict
                .as_ref()
                .is_some_and(|v| v.missed.contains(line)),
        });
    }
    summary.dontcare = dontcare.len();
    dontcare.truncate(MAX_DRAWN_OBJECTS);
    let same = Same3dIndex::new(gt.iter().map(|o| o.label));
    let second_total = input
        .second
        .as_ref()
        .map_or(0, |f| f.objects().filter(|(_, l)| !l.is_dontcare()).count());
    let second: Vec<SecondObject> = input
        .second
        .as_ref()
        .map(|f| {
            f.objects()
                .filter(|(_, l)| !l.is_dontcare())
                .take(MAX_DRAWN_OBJECTS)
                .map(|(line, label)| {
                    let status = input
                        .verdict
                        .as_ref()
                        .and_then(|v| v.detections.get(&line).copied());
                    SecondObject {
                        label,
                        colour: match (&input.verdict, status) {
                            (None, _) => SECOND,
                            (Some(_), s) => verdict_colour(s),
                        },
                        status,
                        same_as: same.find(label),
                    }
                })
                .collect()
        })
        .unwrap_or_default();
    summary.second = input.second.as_ref().map(|_| second_total);
    let cut = |drawn: usize, total: usize| drawn < total;
    if cut(gt.len(), summary.objects)
        || cut(second.len(), second_total)
        || cut(dontcare.len(), summary.dontcare)
    {
        summary.drawn = Some((gt.len(), summary.second.map(|_| second.len())));
    }
    summary.verdict = input
        .verdict
        .as_ref()
        .map(|v| (v.count(Status::Tp), v.count(Status::Fp), v.missed.len()));

    FrameObjects {
        gt,
        second,
        dontcare,
        summary,
    }
}
