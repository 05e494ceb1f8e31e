//! Rope3D's similarity scores (ACS, AOS, AAS, AGS, their mean "Added",
//! and the bottom-corner distance AGD4) as the dataset's public
//! `eval_tools` compute them (liyingying0113/rope3d-dataset-tools at
//! 888598251e7bcf2cb753871dad9723de0af460d2; `eval` below is
//! `eval_tools/run_eval_distance_v2x_ground_4categories.py`). Written from
//! reading that code, not translated from it; `benches/rope3d_compare.py`
//! runs the unmodified toolkit beside [`evaluate`] on the same files.
//!
//! [`evaluate`] and [`render`] are pure; [`load_frames`] is the one
//! function that reads files (its parsers, [`parse_denorm_as_written`],
//! [`mask_token`] and [`RoiMask`], take bytes).
//!
//! # What the toolkit computes
//!
//! - **Classes** (`convert_FineclsToCoarse.py:114-123`): car, van -> car;
//!   bus, truck -> big_vehicle; cyclist, motorcyclist, tricyclist ->
//!   cyclist; pedestrian, barrow -> pedestrian; other types (trafficcone,
//!   unknown_unmovable, KITTI's Misc and DontCare, ...) are dropped. The
//!   eval lower-cases the type (`eval:219`) and evaluates one coarse class
//!   at a time, car, big_vehicle, cyclist, pedestrian (`eval:640-651`).
//! - **ROI filter**, only where a mask folder is given (`roi_filter.py`),
//!   on ground truth and results alike ([`RoiMask::keeps`]).
//! - **Matching**, per frame and class (`eval:395-452`): ground truth and
//!   results of the class with `h > 1.0` and `z > 0` (`eval:421-429`); the
//!   2D IoU of `calc_iou` (`eval:246-272`: -1 when either box is empty, 0
//!   when they are disjoint); result `i` is paired with ground truth `j`,
//!   the first maximum of row `i`, when that maximum is above the IoU
//!   threshold and `i` is the first maximum of column `j` (`eval:435-442`):
//!   a mutual best, so each object and each result is paired at most once.
//!   Scores are not read and there is no AP (`R_s` is printed as `-`,
//!   `eval:568`).
//! - **Per pair** (`eval:341-393`): a result of class pedestrian takes its
//!   ground truth's rotation_y (`eval:355-356`; the README's step 4,
//!   `convert_Pedestrian_ry2GT_4cls.py`, does the same to the files first
//!   and changes nothing the eval does not redo). Corners: `project_3d`
//!   (`eval:81-131`), the local box `x = ±l/2`, `y` from 0 to `-h`,
//!   `z = ±w/2`, turned by `R_y(ry)`, then by
//!   `R2 = [[1, 0, 0], [0, -b, c], [0, -c, -b]]` of the frame's denorm
//!   `(a, b, c, d)` as written (no normalising, no sign flip), then moved
//!   to the location; the first four corners are the bottom. AGD4:
//!   `compute_min_dist` (`eval:28-49`) **as written**: the L2 norm over the
//!   four corners of each coordinate (`axis=0`), averaged over x, y, z; its
//!   three "rotations" roll the coordinate columns (x, y, z -> y, z, x ->
//!   z, x, y -> x, y, z), not the corners; the minimum is kept. It is
//!   computed again with the result's rotation_y moved by pi (+pi when it
//!   is not negative, else -pi) when `|ry_res - ry_gt| > pi/2`
//!   (`eval:365-373`), the smaller kept; that moved rotation_y is also
//!   the one the orientation score sees (so a pedestrian's AOS is 1).
//!   Then (`eval:384-391`, `compute_similarity` `eval:51-79`):
//!   - ACS = 1 - min(1, |XYZ_gt - XYZ_res| / |XYZ_gt|)
//!   - AOS = (1 + c) / 2 with c = (1 + cos(dry)) / 2 and
//!     dry = min(|dry'|, 2 pi - |dry'|), so AOS lies in [0.5, 1]
//!   - AAS = 1 - min(1, |w l_gt - w l_res| / (w l_gt))
//!   - AGS = 1 - min(1, AGD4 / (dist_gt + 1e-7)), dist_gt = sqrt(X² + Z²)
//!     of the ground truth (`eval:347`)
//!   - Added = (ACS + AOS + AAS + AGS) / 4
//!
//!   `min` is numpy's `minimum`: a NaN (a ground truth with `w l = 0`)
//!   stays NaN.
//! - **Rows** (`eval:504-623`): the `all` row's ACS, AOS, AAS, AGS, Added
//!   and AGD4 mean / Q90 / Q99 are over **every** pair of the class, while
//!   its `total`, `mean-m` and `Q99-m` are over the pairs with
//!   `0 < dist_gt <= 120` (`eval:507-512`, `eval:577-590`). The range rows
//!   (0, 30], (30, 60], (60, 90], (90, 120] take every figure from the
//!   pairs in the range (`eval:536-550`, `eval:596-623`); an empty range
//!   prints no row (`eval:604-605`); a class with no pair prints no table
//!   (`eval:503`). Means are numpy sums divided by the count; Q90 and Q99
//!   are `numpy.percentile`'s default (linear) interpolation.
//!
//! Numbers are kept as numpy reaches them where the order of the
//! arithmetic shows: sums are numpy's pairwise summation ([`np_sum`]), the
//! `all` row's Added is the mean of the four means while a range row's is
//! the sum of the four lists over `4 n`, percentiles interpolate as numpy
//! 1.26's `_lerp`. Left as plain arithmetic: the 3x3 products and norms
//! (numpy hands them to BLAS, which may fuse multiply-adds), and the order
//! of the frames (the toolkit sorts the result folder's names; here the
//! frames come in the order given): a last-bit difference at most.
//!
//! # The ROI filter (`roi_filter.py:35-66`)
//!
//! A frame's mask is found from its calib file: the first line's second
//! space-separated token (`roi_filter.py:37`, in Rope3D's one-line calibs
//! the fx of `P2:`, e.g. `2173.237993`) as a file-name prefix in the mask
//! folder, `<token>*.jpg` (`roi_filter.py:39`). The toolkit takes the
//! first name of `glob`, which is the folder's listing order; here the
//! names are sorted and the first is taken (the shipped masks never share
//! a prefix). No match is an error here; the toolkit stops there with an
//! IndexError. A row is kept when its box centre
//! `(int((x1 + x2) / 2), int((y1 + y2) / 2))` (truncated toward zero)
//! has `x < width`, `200 <= y < height` and the mask pixel there is
//! exactly (255, 255, 255) (`roi_filter.py:59-66`). A negative `x` is read
//! from the right edge, as PIL's `getpixel` reads negative indices (Pillow
//! 13.0.0); where that is still outside the image the toolkit stops with
//! an IndexError and the row is dropped here. Only an 8-bit RGB image can
//! keep a row: PIL's `getpixel` gives a number for a grey image and four
//! numbers for CMYK, never equal to (255, 255, 255).
//!
//! The mask is decoded with the `image` crate (zune-jpeg), not PIL
//! (libjpeg-turbo), and **the two differ**: on the 38 masks the toolkit
//! ships (4:2:0 JPEGs, 1920x1080, 78.8 M pixels) PIL 13.0.0 and this
//! reader differ in 9,609 pixels, by one level at most, and 2,178 pixels
//! (0.003 %) are exactly (255, 255, 255) in one decoding and not in the
//! other, every one of them within 2 px of a mask's boundary
//! (`benches/rope3d_compare.py mask-check`). A row whose box centre falls
//! on such a pixel is kept by one and dropped by the other (a constructed
//! frame shows it; no row of the peer check's frames did). For exact
//! agreement, save the masks as PIL decodes them in a lossless format
//! (PNG bytes; the name may stay `.jpg`: this reader, like PIL, follows
//! the bytes, not the name).
//!
//! # Where this departs from the toolkit, and why
//!
//! - Results are read through the same class mapping as ground truth. The
//!   toolkit coarsens ground truth only (`convert_FineclsToCoarse.py`,
//!   whose comparison is case-sensitive, `:145-146`) and keeps a result
//!   only if its lower-cased type is already a coarse name, so a result
//!   written `van` or `truck` is dropped there and counted here; results
//!   written with coarse names (as the toolkit expects them) are read the
//!   same. The type is lower-cased before the mapping, so KITTI's `Car`,
//!   `Van`, `Truck` count.
//! - Lines are read by the crate's label parser (whitespace-separated
//!   tokens; 15 fields, or 16 with a score; numbers finite): a line it
//!   cannot read is an error naming file, line and field. The toolkit
//!   accepts 17 and more fields and splits the ROI filter's fields on
//!   single spaces. rotation_y is read as written (the toolkit never
//!   wraps it, and its ±pi rule depends on the raw value); boxes stay in
//!   the file's own camera frame (the rope3d profile's levelling onto the
//!   ground plane is not applied).
//! - A frame without a result file is skipped (the toolkit lists the
//!   result folder); a missing ground-truth, denorm or (with masks) calib
//!   file is an error (the toolkit skips a frame without ground truth).
//!   The denorm file must be one line of four numbers (the toolkit takes
//!   the first four tokens of the last line with more than three).
//! - Where a class has pairs but none with `0 < dist_gt <= 120`, the `all`
//!   row's `mean_m` and `q99_m` are `None` (the toolkit stops there:
//!   `numpy.percentile` of an empty list raises).

use std::collections::HashMap;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context as _};
use rayon::prelude::*;
use serde::Serialize;

use crate::kitti::label::{
    parse_finite, parse_labels_as, ExtraField, LabelDialect, LabelRules, ScoreField, UnknownClasses,
};
use crate::kitti::ObjectClass;
use crate::problem::{LineProblem, Severity};

/// The coarse classes in the order the toolkit evaluates them.
pub const CLASSES: [&str; 4] = ["car", "big_vehicle", "cyclist", "pedestrian"];
/// The README's `--iou_thresh` (the script has no default).
pub const DEFAULT_IOU_THRESH: f64 = 0.5;
/// `h_thres`: objects and results must be taller than this (metres).
pub const MIN_HEIGHT: f64 = 1.0;
/// The distance bins (metres, `(lo, hi]` on sqrt(X² + Z²)).
pub const RANGES: [(u32, u32); 4] = [(0, 30), (30, 60), (60, 90), (90, 120)];
/// The `all` row's `total`, `mean-m` and `Q99-m` take `0 < dist <= 120`.
pub const ALL_MAX_DIST: f64 = 120.0;
/// The ROI filter drops box centres above this image row.
pub const ROI_MIN_Y: i64 = 200;

/// One object or result as the metric reads it: the coarse class, the 2D
/// box `x1 y1 x2 y2`, `h w l`, the bottom centre and rotation_y, all as
/// written in the file's camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct RopeObject {
    /// One of [`CLASSES`].
    pub class: String,
    pub bbox: [f64; 4],
    pub hwl: [f64; 3],
    pub location: [f64; 3],
    pub ry: f64,
}

/// One frame: its ground truth, its results and its denorm `(a, b, c, d)`
/// as written.
#[derive(Debug, Clone, PartialEq)]
pub struct RopeFrame {
    pub ground_truth: Vec<RopeObject>,
    pub detections: Vec<RopeObject>,
    pub denorm: [f64; 4],
}

/// The coarse class of a type as written (compared lower-cased); `None`
/// for a type the toolkit drops.
pub fn coarse_class(written: &str) -> Option<&'static str> {
    match written.to_lowercase().as_str() {
        "car" | "van" => Some("car"),
        "big_vehicle" | "bus" | "truck" => Some("big_vehicle"),
        "cyclist" | "motorcyclist" | "tricyclist" => Some("cyclist"),
        "pedestrian" | "barrow" => Some("pedestrian"),
        _ => None,
    }
}

/// The figures of one row of the toolkit's table, at full precision.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScoreRow {
    /// `all`, or the bin as the toolkit prints it (`0-30`).
    pub range: String,
    /// Pairs counted (the `all` row: those with `0 < dist_gt <= 120`).
    pub total: usize,
    pub acs: f64,
    pub aos: f64,
    pub aas: f64,
    pub ags: f64,
    pub added: f64,
    /// AGD4 in metres: mean, 90th and 99th percentile.
    pub agd4_mean: f64,
    pub agd4_q90: f64,
    pub agd4_q99: f64,
    /// The mean and 99th percentile of AGD4 over the row's `total` pairs;
    /// `None` only in the `all` row when no pair is within 120 m.
    pub mean_m: Option<f64>,
    pub q99_m: Option<f64>,
}

/// One coarse class.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassScores {
    pub class: &'static str,
    /// Every pair, whatever its distance.
    pub matched: usize,
    /// `None` when nothing was paired (the toolkit prints no table).
    pub all: Option<ScoreRow>,
    /// The non-empty distance bins, nearest first (the toolkit skips
    /// empty ones).
    pub ranges: Vec<ScoreRow>,
}

/// The toolkit's figures for the four coarse classes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rope3dScores {
    pub iou_thresh: f64,
    /// In [`CLASSES`] order.
    pub classes: Vec<ClassScores>,
}

/// The figures of one matched pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairScores {
    /// sqrt(X² + Z²) of the ground truth: the distance the bins use.
    pub dist_gt: f64,
    pub acs: f64,
    pub aos: f64,
    pub aas: f64,
    pub ags: f64,
    /// Metres.
    pub agd4: f64,
}

/// numpy's `minimum`: a NaN on either side is the result.
fn np_minimum(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else {
        a.min(b)
    }
}

/// Below this many values numpy adds one after another; up to
/// `PAIRWISE_BLOCK` it adds in eight interleaved accumulators; above it
/// splits the array in two (a multiple of 8 first).
const PAIRWISE_UNROLL: usize = 8;
const PAIRWISE_BLOCK: usize = 128;

fn pairwise(v: &[f64]) -> f64 {
    let n = v.len();
    if n < PAIRWISE_UNROLL {
        v.iter().fold(-0.0, |s, &x| s + x)
    } else if n <= PAIRWISE_BLOCK {
        let mut r = [0.0; PAIRWISE_UNROLL];
        r.copy_from_slice(&v[..PAIRWISE_UNROLL]);
        let whole = n - n % PAIRWISE_UNROLL;
        for chunk in v[PAIRWISE_UNROLL..whole].chunks_exact(PAIRWISE_UNROLL) {
            for (acc, x) in r.iter_mut().zip(chunk) {
                *acc += x;
            }
        }
        let mut s = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for x in &v[whole..] {
            s += x;
        }
        s
    } else {
        let mut half = n / 2;
        half -= half % PAIRWISE_UNROLL;
        pairwise(&v[..half]) + pairwise(&v[half..])
    }
}

/// `np.sum` of a float64 array: numpy's identity 0 plus its pairwise sum,
/// so the means round as the toolkit's do.
pub fn np_sum(v: &[f64]) -> f64 {
    0.0 + pairwise(v)
}

/// `np.sum(v) / len(v)`; NaN for an empty list (numpy's mean of nothing).
fn np_mean(v: &[f64]) -> f64 {
    np_sum(v) / v.len() as f64
}

/// `numpy.percentile(v, q)` with its default linear method (numpy
/// 1.26's `_quantile` and `_lerp`); `None` for an empty list (numpy
/// raises). A NaN anywhere makes the result NaN, as in numpy.
pub fn np_percentile(v: &[f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    if v.iter().any(|x| x.is_nan()) {
        return Some(f64::NAN);
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    let index = (n - 1) as f64 * (q / 100.0);
    if index >= (n - 1) as f64 {
        return Some(s[n - 1]);
    }
    let below = index.floor();
    let (a, b) = (s[below as usize], s[below as usize + 1]);
    let t = index - below;
    let diff = b - a;
    // numpy interpolates from the nearer end.
    Some(if t >= 0.5 {
        b - diff * (1.0 - t)
    } else {
        a + diff * t
    })
}

/// `calc_iou` of two `x1 y1 x2 y2` boxes: -1 when either is empty, 0
/// when they do not overlap.
pub fn calc_iou(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let [ax1, ay1, ax2, ay2] = *a;
    let [bx1, by1, bx2, by2] = *b;
    if ax1 >= ax2 || ay1 >= ay2 || bx1 >= bx2 || by1 >= by2 {
        return -1.0;
    }
    if ax2 <= bx1 || bx2 <= ax1 || ay2 <= by1 || by2 <= ay1 {
        return 0.0;
    }
    let area_a = (ax2 - ax1) * (ay2 - ay1);
    let area_b = (bx2 - bx1) * (by2 - by1);
    let inter = (ax2.min(bx2) - ax1.max(bx1)) * (ay2.min(by2) - ay1.max(by1));
    inter / (area_a + area_b - inter)
}

/// The four bottom corners of `project_3d`'s box (rows x, y, z, in its
/// corner order): the local corners `(±l/2, 0, ±w/2)` turned by
/// `R_y(ry)`, then by `R2` of the denorm's `b` and `c`, then moved to
/// `location`.
pub fn bottom_corners(
    location: [f64; 3],
    hwl: [f64; 3],
    ry: f64,
    denorm: [f64; 4],
) -> [[f64; 3]; 4] {
    let [_, w, l] = hwl;
    let (c, s) = (ry.cos(), ry.sin());
    let r = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]];
    let (b, cc) = (denorm[1], denorm[2]);
    let r2 = [[1.0, 0.0, 0.0], [0.0, -b, cc], [0.0, -cc, -b]];
    let local = [
        [l / 2.0, 0.0, w / 2.0],
        [l / 2.0, 0.0, -w / 2.0],
        [-l / 2.0, 0.0, -w / 2.0],
        [-l / 2.0, 0.0, w / 2.0],
    ];
    let apply = |m: &[[f64; 3]; 3], p: [f64; 3]| -> [f64; 3] {
        std::array::from_fn(|row| m[row][0] * p[0] + m[row][1] * p[1] + m[row][2] * p[2])
    };
    local.map(|p| {
        let q = apply(&r2, apply(&r, p));
        std::array::from_fn(|k| q[k] + location[k])
    })
}

/// `compute_min_dist` as written: for each coordinate, the L2 norm over
/// the four corners of `res - gt`; the mean of the three; the same with
/// `res`'s coordinate columns rolled by one and by two (and by three,
/// which is no roll); the smallest.
pub fn min_corner_distance(res: &[[f64; 3]; 4], gt: &[[f64; 3]; 4]) -> f64 {
    let rolled_mean = |roll: usize| {
        let norms: [f64; 3] = std::array::from_fn(|col| {
            res.iter()
                .zip(gt)
                .map(|(r, g)| {
                    let d = r[(col + roll) % 3] - g[col];
                    d * d
                })
                .fold(0.0, |s, x| s + x)
                .sqrt()
        });
        np_mean(&norms)
    };
    [1, 2, 0]
        .into_iter()
        .fold(rolled_mean(0), |d, roll| np_minimum(d, rolled_mean(roll)))
}

/// The figures of result `res` paired with ground truth `gt` in a frame
/// of denorm `denorm` (`calc_relative_error_of_objects_Surver_ground`).
pub fn pair_scores(res: &RopeObject, gt: &RopeObject, denorm: [f64; 4]) -> PairScores {
    let dist_gt = (gt.location[0] * gt.location[0] + gt.location[2] * gt.location[2]).sqrt();
    // Pedestrians carry no rotation_y annotation (README step 4).
    let mut ry = if res.class == "pedestrian" {
        gt.ry
    } else {
        res.ry
    };
    let gt_corners = bottom_corners(gt.location, gt.hwl, gt.ry, denorm);
    let as_given = min_corner_distance(
        &bottom_corners(res.location, res.hwl, ry, denorm),
        &gt_corners,
    );
    if (ry - gt.ry).abs() > PI / 2.0 {
        ry += if ry >= 0.0 { PI } else { -PI };
    }
    let turned = min_corner_distance(
        &bottom_corners(res.location, res.hwl, ry, denorm),
        &gt_corners,
    );
    let agd4 = np_minimum(as_given, turned);
    let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let shift: [f64; 3] = std::array::from_fn(|k| gt.location[k] - res.location[k]);
    let acs = 1.0 - np_minimum(1.0, norm(shift) / norm(gt.location));
    let d = (gt.ry - ry).abs();
    let d_ry = np_minimum(d, 2.0 * PI - d);
    let cos_term = (1.0 + d_ry.cos()) / 2.0;
    let aos = (1.0 + cos_term) / 2.0;
    let area_gt = gt.hwl[1] * gt.hwl[2];
    let aas = 1.0 - np_minimum(1.0, (area_gt - res.hwl[1] * res.hwl[2]).abs() / area_gt);
    let ags = 1.0 - np_minimum(1.0, agd4 / (dist_gt + 1e-7));
    PairScores {
        dist_gt,
        acs,
        aos,
        aas,
        ags,
        agd4,
    }
}

/// The first index of the largest value (Python's `max` then
/// `list.index`), with that value; `None` for no values.
fn first_max(values: impl Iterator<Item = f64>) -> Option<(usize, f64)> {
    let mut best: Option<(usize, f64)> = None;
    for (k, v) in values.enumerate() {
        // Python's max keeps the first of equal values.
        let better = match best {
            None => true,
            Some((_, b)) => v > b,
        };
        if better {
            best = Some((k, v));
        }
    }
    best
}

/// The pairs `(result, ground truth)` of one class in one frame, as
/// indices into `frame.detections` and `frame.ground_truth`, in result
/// order (`calc_relative_error_of_files_Surver_ground`).
pub fn match_frame(frame: &RopeFrame, class: &str, iou_thresh: f64) -> Vec<(usize, usize)> {
    let kept = |objects: &[RopeObject]| -> Vec<usize> {
        (0..objects.len())
            .filter(|&k| {
                let o = &objects[k];
                o.class == class && o.hwl[0] > MIN_HEIGHT && o.location[2] > 0.0
            })
            .collect()
    };
    let res = kept(&frame.detections);
    let gt = kept(&frame.ground_truth);
    if res.is_empty() || gt.is_empty() {
        return Vec::new();
    }
    let iou: Vec<Vec<f64>> = res
        .iter()
        .map(|&r| {
            gt.iter()
                .map(|&g| calc_iou(&frame.detections[r].bbox, &frame.ground_truth[g].bbox))
                .collect()
        })
        .collect();
    let mut pairs = Vec::new();
    for (i, row) in iou.iter().enumerate() {
        let Some((j, best)) = first_max(row.iter().copied()) else {
            continue;
        };
        if best <= iou_thresh {
            continue;
        }
        let best_of_column = first_max(iou.iter().map(|r| r[j])).map(|(k, _)| k);
        if best_of_column == Some(i) {
            pairs.push((res[i], gt[j]));
        }
    }
    pairs
}

/// One row's figures from its pairs; `total`, `mean_m`, `q99_m` from
/// `in_range` (the same pairs, except in the `all` row).
fn row(range: String, pairs: &[PairScores], in_range: &[PairScores], all_row: bool) -> ScoreRow {
    let column = |f: fn(&PairScores) -> f64| pairs.iter().map(f).collect::<Vec<f64>>();
    let (acs, aos, aas, ags, agd4) = (
        column(|p| p.acs),
        column(|p| p.aos),
        column(|p| p.aas),
        column(|p| p.ags),
        column(|p| p.agd4),
    );
    let (m_acs, m_aos, m_aas, m_ags) = (np_mean(&acs), np_mean(&aos), np_mean(&aas), np_mean(&ags));
    let added = if all_row {
        // eval:584: the mean of the four means.
        (m_acs + m_aos + m_aas + m_ags) / 4.0
    } else {
        // eval:614-615: the four lists summed as one, over 4 n.
        let joined: Vec<f64> = [acs, aos, aas, ags].concat();
        np_sum(&joined) / pairs.len() as f64 / 4.0
    };
    let agd4_in_range: Vec<f64> = in_range.iter().map(|p| p.agd4).collect();
    ScoreRow {
        range,
        total: in_range.len(),
        acs: m_acs,
        aos: m_aos,
        aas: m_aas,
        ags: m_ags,
        added,
        agd4_mean: np_mean(&agd4),
        agd4_q90: np_percentile(&agd4, 90.0).unwrap_or(f64::NAN),
        agd4_q99: np_percentile(&agd4, 99.0).unwrap_or(f64::NAN),
        mean_m: (!agd4_in_range.is_empty()).then(|| np_mean(&agd4_in_range)),
        q99_m: np_percentile(&agd4_in_range, 99.0),
    }
}

/// The toolkit's figures for `frames` at 2D IoU above `iou_thresh`.
pub fn evaluate(frames: &[RopeFrame], iou_thresh: f64) -> Rope3dScores {
    let classes = CLASSES
        .iter()
        .map(|&class| {
            let pairs: Vec<PairScores> = frames
                .iter()
                .flat_map(|f| {
                    match_frame(f, class, iou_thresh)
                        .into_iter()
                        .map(|(r, g)| pair_scores(&f.detections[r], &f.ground_truth[g], f.denorm))
                })
                .collect();
            if pairs.is_empty() {
                return ClassScores {
                    class,
                    matched: 0,
                    all: None,
                    ranges: Vec::new(),
                };
            }
            let within: Vec<PairScores> = pairs
                .iter()
                .filter(|p| p.dist_gt > 0.0 && p.dist_gt <= ALL_MAX_DIST)
                .copied()
                .collect();
            let ranges = RANGES
                .iter()
                .filter_map(|&(lo, hi)| {
                    let bin: Vec<PairScores> = pairs
                        .iter()
                        .filter(|p| p.dist_gt > f64::from(lo) && p.dist_gt <= f64::from(hi))
                        .copied()
                        .collect();
                    (!bin.is_empty()).then(|| row(format!("{lo}-{hi}"), &bin, &bin, false))
                })
                .collect();
            ClassScores {
                class,
                matched: pairs.len(),
                all: Some(row("all".into(), &pairs, &within, true)),
                ranges,
            }
        })
        .collect();
    Rope3dScores {
        iou_thresh,
        classes,
    }
}

/// Python's `'{:.3f}'` (Rust writes NaN as `NaN`; Python as `nan`).
fn fixed3(v: f64) -> String {
    if v.is_nan() {
        "nan".into()
    } else {
        format!("{v:.3}")
    }
}

const RULE: &str = "==============================================================";

/// What the toolkit appends to its `--log_file` for each class with pairs
/// (`eval:569-624`), byte for byte: the class line, the table's head, the
/// `all` row and the non-empty range rows, 3 decimals. A missing `mean_m`
/// or `q99_m` (where the toolkit stops) is written `nan`.
pub fn render(s: &Rope3dScores) -> String {
    let mut out = String::new();
    let cells = |r: &ScoreRow| -> String {
        [
            r.acs,
            r.aos,
            r.aas,
            r.ags,
            r.added,
            r.agd4_mean,
            r.agd4_q90,
            r.agd4_q99,
            r.mean_m.unwrap_or(f64::NAN),
            r.q99_m.unwrap_or(f64::NAN),
        ]
        .map(fixed3)
        .join("\t")
    };
    for c in &s.classes {
        let Some(all) = &c.all else { continue };
        out.push_str(&format!(
            "\n-------------------------set type in 4: {}--------------------------------------\n",
            c.class
        ));
        out.push_str(&format!(
            "\n{RULE}\nTable of Relative Error\n{RULE}\n\
             range\ttotal\tR_s\tACS\tAOS\tAAS\tAGS\tAdded\tAGD4-m\tAGD4-90\tAGD-99\tmean-m\tQ99-m\t\n\
             all\t{}\t-\t{}\n    \n",
            all.total,
            cells(all)
        ));
        for r in &c.ranges {
            out.push_str(&format!("{}\t{}\t-\t{}\n", r.range, r.total, cells(r)));
        }
        out.push_str(RULE);
    }
    out
}

/// A denorm file's `a b c d` as written: one line of four numbers.
pub fn parse_denorm_as_written(text: &str) -> Result<[f64; 4], LineProblem> {
    let lines: Vec<(usize, &str)> = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(k, l)| (k + 1, l))
        .collect();
    let [(number, line)] = lines.as_slice() else {
        return Err(LineProblem::error(
            "denorm",
            None,
            None,
            format!(
                "{} non-blank lines, expected one line 'a b c d'",
                lines.len()
            ),
        ));
    };
    let tokens: Vec<&str> = line.split_whitespace().collect();
    if tokens.len() != 4 {
        return Err(LineProblem::error(
            "denorm",
            Some(*number),
            None,
            format!("{} values, expected 4 (a b c d)", tokens.len()),
        ));
    }
    let mut v = [0.0; 4];
    for (k, (t, name)) in tokens.iter().zip(["a", "b", "c", "d"]).enumerate() {
        v[k] = parse_finite(t)
            .map_err(|m| LineProblem::error("number", Some(*number), Some(name), m))?;
    }
    Ok(v)
}

/// The mask-name prefix of a calib file (`roi_filter.py:37`): its first
/// line's second space-separated token.
pub fn mask_token(calib: &str) -> Result<&str, LineProblem> {
    let first = calib.lines().next().unwrap_or("");
    match first.split(' ').nth(1) {
        Some(t) if !t.is_empty() => Ok(t),
        _ => Err(LineProblem::error(
            "calib",
            Some(1),
            None,
            "no second space-separated token on the first line (the mask-name prefix, P2's fx)",
        )),
    }
}

/// A decoded ROI mask: which pixels are exactly (255, 255, 255).
#[derive(Debug, Clone, PartialEq)]
pub struct RoiMask {
    width: u32,
    height: u32,
    white: Vec<bool>,
}

impl RoiMask {
    /// From 8-bit RGB pixels, row-major.
    pub fn from_rgb(width: u32, height: u32, rgb: &[u8]) -> RoiMask {
        RoiMask {
            width,
            height,
            white: rgb.chunks_exact(3).map(|p| p == [255, 255, 255]).collect(),
        }
    }

    /// A mask that keeps no row: an image whose pixels are not RGB
    /// triples (PIL's `getpixel` gives a number for grey, four for CMYK).
    pub fn keeping_nothing(width: u32, height: u32) -> RoiMask {
        RoiMask {
            width,
            height,
            white: vec![false; width as usize * height as usize],
        }
    }

    /// Whether `roi_filter.py` keeps a row of this 2D box.
    pub fn keeps(&self, bbox: &[f64; 4]) -> bool {
        // Python's int() truncates toward zero.
        let cx = ((bbox[0] + bbox[2]) / 2.0).trunc();
        let cy = ((bbox[1] + bbox[3]) / 2.0).trunc();
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        if cx >= w || cy >= h || cy < ROI_MIN_Y as f64 {
            return false;
        }
        // PIL's getpixel reads a negative x from the right edge.
        let x = if cx < 0.0 { cx + w } else { cx };
        if x < 0.0 {
            return false;
        }
        self.white[cy as usize * self.width as usize + x as usize]
    }
}

/// Decodes a mask file with the `image` crate.
pub fn read_mask(path: &Path) -> anyhow::Result<RoiMask> {
    let img = image::ImageReader::open(path)
        .and_then(|r| r.with_guessed_format())
        .map_err(anyhow::Error::from)
        .and_then(|r| r.decode().map_err(anyhow::Error::from))
        .with_context(|| format!("{}: cannot read the ROI mask", path.display()))?;
    let (w, h) = (img.width(), img.height());
    Ok(match img {
        image::DynamicImage::ImageRgb8(rgb) => RoiMask::from_rgb(w, h, rgb.as_raw()),
        _ => RoiMask::keeping_nothing(w, h),
    })
}

/// The file name `roi_filter.py` globs for a prefix (`<prefix>*.jpg`):
/// the first of the sorted matches.
pub fn mask_name_for<'a>(names: &'a [String], prefix: &str) -> Option<&'a str> {
    names
        .iter()
        .filter(|n| n.len() >= prefix.len() + 4 && n.starts_with(prefix) && n.ends_with(".jpg"))
        .min()
        .map(String::as_str)
}

/// Reads label lines as written: every type kept by name (the class is
/// decided by [`coarse_class`]), angles not wrapped, no 2D-only rows, no
/// other reading of the rope3d profile.
struct AsWritten;

const AS_WRITTEN_RULES: LabelRules = LabelRules {
    ignore_case: true,
    unknown_classes: UnknownClasses::Counted,
    extra_field: ExtraField::Score,
    alpha_unknown: None,
    wrap_angles: false,
    truncation_states: true,
    length_before_width: false,
    two_d_only: false,
};

impl LabelDialect for AsWritten {
    fn dialect_name(&self) -> &str {
        "rope3d-eval"
    }
    fn is_kitti_dialect(&self) -> bool {
        false
    }
    fn class_of_written(&self, _name: &str) -> Option<ObjectClass> {
        None
    }
    fn vocabulary(&self) -> Vec<&'static str> {
        CLASSES.to_vec()
    }
    fn dont_care_class(&self) -> Option<ObjectClass> {
        None
    }
    fn label_rules(&self) -> &LabelRules {
        &AS_WRITTEN_RULES
    }
}

/// The objects of a label or result file of a coarse class, those the
/// mask (if any) keeps; the file's first unreadable line is the error.
fn objects_of(
    bytes: Vec<u8>,
    path: &Path,
    id: &str,
    mask: Option<&RoiMask>,
) -> anyhow::Result<Vec<RopeObject>> {
    let file = parse_labels_as(bytes, ScoreField::Optional, &AsWritten);
    let mut errors = file
        .problems
        .iter()
        .filter(|p| p.severity == Severity::Error);
    if let Some(first) = errors.next() {
        let more = errors.count();
        let tail = if more > 0 {
            format!(" ({more} more errors in this file)")
        } else {
            String::new()
        };
        bail!("{}{tail}", first.clone().in_file(path, Some(id)));
    }
    Ok(file
        .objects()
        .filter_map(|(_, l)| {
            let class = coarse_class(&l.class_name)?;
            let bbox = [l.bbox.x1, l.bbox.y1, l.bbox.x2, l.bbox.y2];
            if mask.is_some_and(|m| !m.keeps(&bbox)) {
                return None;
            }
            Some(RopeObject {
                class: class.to_string(),
                bbox,
                hwl: [l.h, l.w, l.l],
                location: [l.x, l.y, l.z],
                ry: l.ry,
            })
        })
        .collect())
}

/// The masks of a folder, each decoded once.
struct MaskFolder {
    dir: PathBuf,
    names: Vec<String>,
    decoded: HashMap<String, RoiMask>,
}

impl MaskFolder {
    fn open(dir: &Path) -> anyhow::Result<MaskFolder> {
        let mut names = Vec::new();
        let entries = std::fs::read_dir(dir)
            .with_context(|| format!("{}: cannot list the ROI mask folder", dir.display()))?;
        for entry in entries {
            let entry = entry.with_context(|| format!("{}: cannot list", dir.display()))?;
            if let Some(name) = entry.file_name().to_str() {
                names.push(name.to_string());
            }
        }
        Ok(MaskFolder {
            dir: dir.to_path_buf(),
            names,
            decoded: HashMap::new(),
        })
    }

    /// The name of the mask of a frame whose calib file is `calib_path`,
    /// decoded into `decoded` when it is the first frame to need it.
    fn name_for_calib(&mut self, calib_path: &Path, id: &str) -> anyhow::Result<String> {
        let text = std::fs::read_to_string(calib_path)
            .with_context(|| format!("{}: cannot read the calib file", calib_path.display()))?;
        let token =
            mask_token(&text).map_err(|p| anyhow!("{}", p.in_file(calib_path, Some(id))))?;
        let Some(name) = mask_name_for(&self.names, token) else {
            bail!(
                "{}: no ROI mask {}*.jpg in {} (the calib's fx '{token}' names it)",
                calib_path.display(),
                token,
                self.dir.display()
            );
        };
        if !self.decoded.contains_key(name) {
            let mask = read_mask(&self.dir.join(name))?;
            self.decoded.insert(name.to_string(), mask);
        }
        Ok(name.to_string())
    }
}

/// Reads the frames `ids` (ground truth from `gt_dir/<id>.txt`, results
/// from `pred_dir/<id>.txt` — a frame without a result file is skipped, as
/// the toolkit iterates the result folder — `denorm_dir/<id>.txt`,
/// `calib_dir/<id>.txt` when a mask folder is given) and applies the ROI
/// filter when `roi_masks` is Some.
pub fn load_frames(
    gt_dir: &Path,
    pred_dir: &Path,
    calib_dir: &Path,
    denorm_dir: &Path,
    ids: &[String],
    roi_masks: Option<&Path>,
) -> anyhow::Result<Vec<RopeFrame>> {
    let result_path = |id: &String| pred_dir.join(format!("{id}.txt"));
    // The masks first, in order: each is decoded once, for all its frames.
    let mut folder = roi_masks.map(MaskFolder::open).transpose()?;
    let mask_names: Vec<Option<String>> = match folder.as_mut() {
        Some(m) => ids
            .iter()
            .map(|id| {
                if !result_path(id).exists() {
                    return Ok(None);
                }
                m.name_for_calib(&calib_dir.join(format!("{id}.txt")), id)
                    .map(Some)
            })
            .collect::<anyhow::Result<_>>()?,
        None => vec![None; ids.len()],
    };
    let folder = folder;
    let frames: Vec<Option<RopeFrame>> = ids
        .par_iter()
        .zip(&mask_names)
        .map(|(id, mask_name)| -> anyhow::Result<Option<RopeFrame>> {
            let pred_path = result_path(id);
            let pred_bytes = match std::fs::read(&pred_path) {
                Ok(b) => b,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
                Err(e) => {
                    return Err(e).with_context(|| format!("{}: cannot read", pred_path.display()))
                }
            };
            let gt_path = gt_dir.join(format!("{id}.txt"));
            let gt_bytes = std::fs::read(&gt_path)
                .with_context(|| format!("{}: cannot read the label file", gt_path.display()))?;
            let denorm_path = denorm_dir.join(format!("{id}.txt"));
            let denorm_text = std::fs::read_to_string(&denorm_path).with_context(|| {
                format!("{}: cannot read the denorm file", denorm_path.display())
            })?;
            let denorm = parse_denorm_as_written(&denorm_text)
                .map_err(|p| anyhow!("{}", p.in_file(&denorm_path, Some(id))))?;
            let mask = match (&folder, mask_name) {
                (Some(f), Some(name)) => Some(&f.decoded[name]),
                _ => None,
            };
            Ok(Some(RopeFrame {
                ground_truth: objects_of(gt_bytes, &gt_path, id, mask)?,
                detections: objects_of(pred_bytes, &pred_path, id, mask)?,
                denorm,
            }))
        })
        .collect::<Vec<_>>()
        .into_iter()
        // The first bad frame in the order given, whatever the threads did.
        .collect::<anyhow::Result<_>>()?;
    Ok(frames.into_iter().flatten().collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A level camera's plane: R2 is the identity.
    const LEVEL: [f64; 4] = [0.0, -1.0, 0.0, 1.65];

    fn car(bbox: [f64; 4]) -> RopeObject {
        RopeObject {
            class: "car".into(),
            bbox,
            hwl: [1.5, 1.6, 3.9],
            location: [2.0, 1.5, 20.0],
            ry: 0.3,
        }
    }

    const BOX: [f64; 4] = [100.0, 100.0, 200.0, 200.0];

    fn frame(gt: Vec<RopeObject>, det: Vec<RopeObject>) -> RopeFrame {
        RopeFrame {
            ground_truth: gt,
            detections: det,
            denorm: LEVEL,
        }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    fn class<'a>(s: &'a Rope3dScores, name: &str) -> &'a ClassScores {
        s.classes.iter().find(|c| c.class == name).unwrap()
    }

    #[test]
    fn a_perfect_pair_scores_one_everywhere() {
        let s = evaluate(&[frame(vec![car(BOX)], vec![car(BOX)])], 0.5);
        let c = class(&s, "car");
        assert_eq!(c.matched, 1);
        let all = c.all.as_ref().unwrap();
        for v in [all.acs, all.aos, all.aas, all.ags, all.added] {
            assert_eq!(v, 1.0);
        }
        assert_eq!((all.agd4_mean, all.agd4_q90, all.agd4_q99), (0.0, 0.0, 0.0));
        assert_eq!(
            (all.total, all.mean_m, all.q99_m),
            (1, Some(0.0), Some(0.0))
        );
        // dist_gt = sqrt(2² + 20²) lies in (0, 30] only.
        assert_eq!(c.ranges.len(), 1);
        assert_eq!(c.ranges[0].range, "0-30");
        for other in ["big_vehicle", "cyclist", "pedestrian"] {
            assert_eq!(class(&s, other).all, None);
        }
    }

    #[test]
    fn a_shift_scores_acs_and_agd4_in_closed_form() {
        let gt = car(BOX);
        let mut det = car(BOX);
        det.location[0] += 0.5;
        let p = pair_scores(&det, &gt, LEVEL);
        let gt_norm = (2.0f64 * 2.0 + 1.5 * 1.5 + 20.0 * 20.0).sqrt();
        assert!(close(p.acs, 1.0 - 0.5 / gt_norm), "{}", p.acs);
        // Every corner moves 0.5 along x: the x column's norm over four
        // corners is sqrt(4 * 0.25) = 1, y and z are 0, the mean 1/3.
        assert!(close(p.agd4, 1.0 / 3.0), "{}", p.agd4);
        let dist = (2.0f64 * 2.0 + 20.0 * 20.0).sqrt();
        assert!(close(p.ags, 1.0 - (1.0 / 3.0) / (dist + 1e-7)));
        assert_eq!((p.aos, p.aas), (1.0, 1.0));
    }

    #[test]
    fn agd4_is_the_norm_over_corners_per_coordinate_as_written() {
        let gt = [[0.0; 3]; 4];
        let mut res = gt;
        res[0][0] = 1.0;
        // axis=0: the x column's norm is 1, the mean over x, y, z 1/3 (a
        // mean of corner distances would be 1/4).
        assert!(close(min_corner_distance(&res, &gt), 1.0 / 3.0));
        // The "rotations" roll coordinates: (1, 2, 3) against (2, 3, 1) is
        // 8/3 as given and 0 once rolled by one column.
        let res = [[1.0, 2.0, 3.0]; 4];
        let gt = [[2.0, 3.0, 1.0]; 4];
        assert_eq!(min_corner_distance(&res, &gt), 0.0);
    }

    #[test]
    fn the_denorm_turns_the_box_as_written() {
        // b = 0, c = 1: R2 maps (x, y, z) to (x, z, -y), so a bottom corner
        // (l/2, 0, w/2) lands at (l/2, w/2, 0) from the location.
        let c = bottom_corners([1.0, 2.0, 3.0], [1.5, 2.0, 4.0], 0.0, [0.0, 0.0, 1.0, 5.0]);
        assert_eq!(c[0], [3.0, 3.0, 3.0]);
        assert_eq!(c[2], [-1.0, 1.0, 3.0]);
    }

    #[test]
    fn a_yaw_error_scores_aos_in_closed_form() {
        let gt = car(BOX);
        let mut det = car(BOX);
        det.ry = gt.ry + 0.5;
        let aos = |d: f64| (1.0 + (1.0 + d.cos()) / 2.0) / 2.0;
        assert!(close(pair_scores(&det, &gt, LEVEL).aos, aos(0.5)));
        // Just under pi/2: no turn.
        det.ry = gt.ry + 1.5;
        assert!(close(pair_scores(&det, &gt, LEVEL).aos, aos(1.5)));
        // 3 rad off: the result is turned by +pi (ry >= 0) and is then
        // pi - 3 off.
        det.ry = gt.ry + 3.0;
        assert!(close(pair_scores(&det, &gt, LEVEL).aos, aos(PI - 3.0)));
        // A negative ry is turned by -pi: -2 against 1 is then pi - 3 off
        // (+pi would score the same: the two turns are 2 pi apart, so the
        // sign of the turn never shows in a figure).
        let mut gt1 = car(BOX);
        gt1.ry = 1.0;
        det.ry = -2.0;
        assert!(close(pair_scores(&det, &gt1, LEVEL).aos, aos(PI - 3.0)));
        // A box turned by exactly pi is the same box once turned back.
        det.ry = gt.ry + PI;
        let p = pair_scores(&det, &gt, LEVEL);
        assert!(p.agd4 < 1e-12 && close(p.aos, 1.0), "{p:?}");
    }

    #[test]
    fn a_size_change_scores_aas_in_closed_form() {
        let gt = car(BOX);
        let mut det = car(BOX);
        det.hwl = [1.5, 2.0, 5.0];
        let area = 1.6 * 3.9;
        assert!(close(
            pair_scores(&det, &gt, LEVEL).aas,
            1.0 - (10.0 - area) / area
        ));
        // More than twice the footprint: capped at 0.
        det.hwl = [1.5, 4.0, 5.0];
        assert_eq!(pair_scores(&det, &gt, LEVEL).aas, 0.0);
        // A footprint of 0 in the ground truth is NaN, as numpy makes it.
        let mut flat = car(BOX);
        flat.hwl = [1.5, 0.0, 3.9];
        det.hwl = flat.hwl;
        assert!(pair_scores(&det, &flat, LEVEL).aas.is_nan());
    }

    #[test]
    fn a_miss_and_an_overlap_at_the_threshold_make_no_pair() {
        let disjoint = frame(vec![car(BOX)], vec![car([300.0, 100.0, 400.0, 200.0])]);
        assert!(match_frame(&disjoint, "car", 0.5).is_empty());
        // IoU exactly 0.5 is not above 0.5.
        let half = frame(vec![car(BOX)], vec![car([100.0, 100.0, 200.0, 150.0])]);
        assert_eq!(calc_iou(&BOX, &[100.0, 100.0, 200.0, 150.0]), 0.5);
        assert!(match_frame(&half, "car", 0.5).is_empty());
        assert_eq!(match_frame(&half, "car", 0.49), vec![(0, 0)]);
        let s = evaluate(&[disjoint], 0.5);
        assert_eq!(class(&s, "car").matched, 0);
        assert_eq!(class(&s, "car").all, None);
    }

    #[test]
    fn a_duplicate_keeps_only_the_mutual_best() {
        let weaker = car([100.0, 100.0, 200.0, 180.0]); // IoU 0.8
        let better = car([100.0, 100.0, 200.0, 190.0]); // IoU 0.9
        let f = frame(vec![car(BOX)], vec![weaker.clone(), better.clone()]);
        assert_eq!(match_frame(&f, "car", 0.5), vec![(1, 0)]);
        // Two equal results: the first one of the column.
        let f = frame(vec![car(BOX)], vec![better.clone(), better]);
        assert_eq!(match_frame(&f, "car", 0.5), vec![(0, 0)]);
    }

    #[test]
    fn degenerate_boxes_overlap_minus_one() {
        assert_eq!(calc_iou(&[200.0, 100.0, 200.0, 200.0], &BOX), -1.0);
        assert_eq!(calc_iou(&BOX, &[100.0, 200.0, 150.0, 100.0]), -1.0);
        // Touching edges do not overlap.
        assert_eq!(calc_iou(&BOX, &[200.0, 100.0, 300.0, 200.0]), 0.0);
        let f = frame(vec![car(BOX)], vec![car([200.0, 100.0, 100.0, 200.0])]);
        assert!(match_frame(&f, "car", 0.5).is_empty());
        // -1 is a number to the toolkit: a threshold below it pairs the box.
        assert_eq!(match_frame(&f, "car", -2.0), vec![(0, 0)]);
    }

    #[test]
    fn a_pedestrian_takes_its_ground_truths_rotation() {
        let mut gt = car(BOX);
        gt.class = "pedestrian".into();
        let mut det = gt.clone();
        det.ry = gt.ry + 2.5;
        let p = pair_scores(&det, &gt, LEVEL);
        assert_eq!((p.aos, p.agd4), (1.0, 0.0));
        // A car keeps its own.
        let (mut gt_car, mut det_car) = (gt.clone(), det.clone());
        gt_car.class = "car".into();
        det_car.class = "car".into();
        assert!(pair_scores(&det_car, &gt_car, LEVEL).aos < 1.0);
        let s = evaluate(&[frame(vec![gt], vec![det])], 0.5);
        assert_eq!(class(&s, "pedestrian").all.as_ref().unwrap().aos, 1.0);
    }

    #[test]
    fn low_boxes_and_boxes_behind_are_left_out() {
        let mut low = car(BOX);
        low.hwl[0] = 1.0;
        assert!(match_frame(&frame(vec![low.clone()], vec![car(BOX)]), "car", 0.5).is_empty());
        assert!(match_frame(&frame(vec![car(BOX)], vec![low]), "car", 0.5).is_empty());
        let mut behind = car(BOX);
        behind.location[2] = 0.0;
        assert!(match_frame(&frame(vec![behind], vec![car(BOX)]), "car", 0.5).is_empty());
        let mut tall = car(BOX);
        tall.hwl[0] = 1.0001;
        assert_eq!(
            match_frame(&frame(vec![tall], vec![car(BOX)]), "car", 0.5).len(),
            1
        );
    }

    #[test]
    fn the_all_row_mixes_every_pair_with_the_120_m_count() {
        let near = car(BOX);
        let mut far = car([500.0, 100.0, 600.0, 200.0]);
        far.location = [0.0, 1.5, 130.0];
        let mut far_det = far.clone();
        far_det.location[2] += 13.0;
        let mut near_det = near.clone();
        near_det.location[0] += 0.5;
        let s = evaluate(
            &[frame(
                vec![near.clone(), far.clone()],
                vec![near_det.clone(), far_det.clone()],
            )],
            0.5,
        );
        let c = class(&s, "car");
        let all = c.all.as_ref().unwrap();
        let (pn, pf) = (
            pair_scores(&near_det, &near, LEVEL),
            pair_scores(&far_det, &far, LEVEL),
        );
        assert_eq!(c.matched, 2);
        assert_eq!(all.total, 1);
        assert!(close(all.acs, (pn.acs + pf.acs) / 2.0));
        assert!(close(all.agd4_mean, (pn.agd4 + pf.agd4) / 2.0));
        assert_eq!(all.mean_m, Some(pn.agd4));
        assert_eq!(c.ranges.len(), 1);
        assert_eq!(c.ranges[0].total, 1);
        // Only beyond 120 m: the all row has no mean-m.
        let s = evaluate(&[frame(vec![far], vec![far_det])], 0.5);
        let all = class(&s, "car").all.clone().unwrap();
        assert_eq!((all.total, all.mean_m, all.q99_m), (0, None, None));
        assert!(class(&s, "car").ranges.is_empty());
    }

    #[test]
    fn numpy_sums_and_percentiles() {
        let big = 2f64.powi(53);
        // Pairwise: the two ones meet before they meet 2^53.
        assert_eq!(np_sum(&[big, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0]), big + 2.0);
        assert_eq!(np_sum(&[1.0, 2.0, 3.0]), 6.0);
        assert_eq!(np_percentile(&[1.0, 2.0, 3.0, 4.0], 90.0), Some(3.7));
        assert_eq!(
            np_percentile(&[1.0, 2.0, 3.0, 4.0], 99.0),
            Some(3.9699999999999998)
        );
        assert_eq!(
            np_percentile(&[4.0, 1.0, 3.0, 2.0, 10.0], 90.0),
            Some(7.6000000000000005)
        );
        assert_eq!(np_percentile(&[5.0], 99.0), Some(5.0));
        assert_eq!(np_percentile(&[], 99.0), None);
        assert!(np_percentile(&[1.0, f64::NAN], 90.0).unwrap().is_nan());
    }

    #[test]
    fn classes_fold_case_and_drop_the_rest() {
        assert_eq!(coarse_class("Van"), Some("car"));
        assert_eq!(coarse_class("truck"), Some("big_vehicle"));
        assert_eq!(coarse_class("big_vehicle"), Some("big_vehicle"));
        assert_eq!(coarse_class("Tricyclist"), Some("cyclist"));
        assert_eq!(coarse_class("barrow"), Some("pedestrian"));
        for dropped in ["trafficcone", "Person_sitting", "DontCare", "Misc", "Tram"] {
            assert_eq!(coarse_class(dropped), None, "{dropped}");
        }
    }

    /// A 10 x 210 mask, black but for a few pixels on row 205 and 199.
    fn small_mask() -> RoiMask {
        let (w, h) = (10u32, 210u32);
        let mut rgb = vec![0u8; (w * h * 3) as usize];
        let mut set = |x: u32, y: u32, v: u8| {
            let i = ((y * w + x) * 3) as usize;
            rgb[i..i + 3].copy_from_slice(&[v, v, v]);
        };
        set(3, 205, 255);
        set(9, 205, 255);
        set(4, 205, 254);
        set(3, 199, 255);
        RoiMask::from_rgb(w, h, &rgb)
    }

    #[test]
    fn the_roi_rule_on_a_small_mask() {
        let m = small_mask();
        let at = |cx: f64, cy: f64| m.keeps(&[cx - 1.0, cy - 1.0, cx + 1.0, cy + 1.0]);
        assert!(at(3.9, 205.7), "truncated to (3, 205), white");
        assert!(!at(4.2, 205.0), "(254, 254, 254) is not white");
        assert!(!at(3.0, 199.9), "a centre above row 200");
        assert!(!at(10.0, 205.0), "x beyond the width");
        assert!(!at(3.0, 210.0), "y beyond the height");
        assert!(at(-1.0, 205.0), "x = -1 is read from the right edge, x = 9");
        assert!(!at(-0.5, 205.0), "-0.5 truncates to 0, black");
        assert!(!at(-11.0, 205.0), "still outside once wrapped");
        assert!(!RoiMask::keeping_nothing(10, 210).keeps(&[2.0, 204.0, 4.0, 206.0]));
    }

    #[test]
    fn the_mask_is_named_by_the_calibs_fx() {
        assert_eq!(
            mask_token("P2: 2173.237993 0.0 960.0 0\n").unwrap(),
            "2173.237993"
        );
        assert!(mask_token("P2:\n").is_err());
        let names: Vec<String> = [
            "2173.237993_camera7_mask.jpg",
            "2173.237993_b_mask.jpg",
            "2173.2_mask.jpg",
            "2173.237993_mask.png",
        ]
        .map(String::from)
        .to_vec();
        assert_eq!(
            mask_name_for(&names, "2173.237993"),
            Some("2173.237993_b_mask.jpg")
        );
        assert_eq!(
            mask_name_for(&names, "2173.2"),
            Some("2173.237993_b_mask.jpg")
        );
        assert_eq!(mask_name_for(&names, "2762.1"), None);
    }

    #[test]
    fn the_denorm_is_read_as_written() {
        assert_eq!(
            parse_denorm_as_written("0.01 0.97 -0.2 7\n").unwrap(),
            [0.01, 0.97, -0.2, 7.0]
        );
        let e = parse_denorm_as_written("0 -1 x 1.65").unwrap_err();
        assert_eq!((e.line, e.field.as_deref()), (Some(1), Some("c")));
        assert!(parse_denorm_as_written("0 -1 0").is_err());
        assert!(parse_denorm_as_written("0 -1 0 1\n0 -1 0 1\n").is_err());
    }

    #[test]
    fn render_writes_the_toolkits_table() {
        let s = evaluate(&[frame(vec![car(BOX)], vec![car(BOX)])], 0.5);
        let ones = "1.000\t1.000\t1.000\t1.000\t1.000\t0.000\t0.000\t0.000\t0.000\t0.000";
        let rule = "=".repeat(62);
        let want = format!(
            "\n{}set type in 4: car{}\n\n{rule}\nTable of Relative Error\n{rule}\n\
             range\ttotal\tR_s\tACS\tAOS\tAAS\tAGS\tAdded\tAGD4-m\tAGD4-90\tAGD-99\tmean-m\tQ99-m\t\n\
             all\t1\t-\t{ones}\n    \n0-30\t1\t-\t{ones}\n{rule}",
            "-".repeat(25),
            "-".repeat(38)
        );
        assert_eq!(render(&s), want);
        assert_eq!(render(&evaluate(&[], 0.5)), "");
    }

    fn write(dir: &Path, sub: &str, id: &str, text: &str) {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
        std::fs::write(dir.join(sub).join(format!("{id}.txt")), text).unwrap();
    }

    #[test]
    fn load_frames_reads_as_written_and_names_what_is_wrong() {
        let t = tempfile::tempdir().unwrap();
        let d = t.path();
        let line = "Van 0 0 4.1 100 100 200 200 1.5 1.6 3.9 2 1.5 20 4.0";
        write(
            d,
            "gt",
            "a",
            &format!("{line}\ntrafficcone 0 0 0 5 229 214 367 0 0 0 0 0 0 0\n"),
        );
        write(d, "pred", "a", &format!("{line} 0.9\n\n"));
        write(d, "denorm", "a", "0.01 0.97 -0.2 7");
        write(d, "gt", "b", line);
        let ids = ["a".to_string(), "b".to_string()];
        let load = |ids: &[String]| {
            load_frames(
                &d.join("gt"),
                &d.join("pred"),
                &d.join("calib"),
                &d.join("denorm"),
                ids,
                None,
            )
        };
        let frames = load(&ids).unwrap();
        // b has no result file: skipped.
        assert_eq!(frames.len(), 1);
        let f = &frames[0];
        assert_eq!(f.denorm, [0.01, 0.97, -0.2, 7.0]);
        assert_eq!(f.ground_truth.len(), 1);
        assert_eq!(f.ground_truth[0].class, "car");
        assert_eq!(f.ground_truth[0].ry, 4.0, "rotation_y is not wrapped");
        assert_eq!(f.detections.len(), 1);

        write(
            d,
            "pred",
            "b",
            "Car 0 0 0 100 100 200 200 1.5 x 3.9 2 1.5 20 0.3 0.9\n",
        );
        write(d, "denorm", "b", "0 -1 0 1.65");
        let e = load(&ids).unwrap_err().to_string();
        assert!(e.contains("pred/b.txt:1") && e.contains("field w"), "{e}");

        std::fs::remove_file(d.join("denorm").join("b.txt")).unwrap();
        let e = format!("{:#}", load(&ids).unwrap_err());
        assert!(e.contains("denorm/b.txt"), "{e}");

        // With masks: a calib whose fx names no mask is an error naming it.
        std::fs::create_dir_all(d.join("masks")).unwrap();
        write(
            d,
            "calib",
            "a",
            "P2: 2173.237993 0 960 0 0 2000 540 0 0 0 1 0\n",
        );
        let e = format!(
            "{:#}",
            load_frames(
                &d.join("gt"),
                &d.join("pred"),
                &d.join("calib"),
                &d.join("denorm"),
                &ids[..1],
                Some(&d.join("masks"))
            )
            .unwrap_err()
        );
        assert!(
            e.contains("calib/a.txt") && e.contains("2173.237993"),
            "{e}"
        );
    }

    /// Decodes every .jpg of ROPE3D_MASK_DIR with the `image` crate and
    /// writes its raw RGB bytes to ROPE3D_MASK_OUT/<name>.rgb, for the
    /// pixel comparison with PIL (`benches/rope3d_compare.py mask-check`).
    #[test]
    #[ignore]
    fn decode_masks() {
        let dir = PathBuf::from(std::env::var("ROPE3D_MASK_DIR").unwrap());
        let out = PathBuf::from(std::env::var("ROPE3D_MASK_OUT").unwrap());
        std::fs::create_dir_all(&out).unwrap();
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "jpg") {
                let img = image::open(&path).unwrap();
                let kind = format!("{:?}", img.color());
                let rgb = img.into_rgb8();
                let name = path.file_name().unwrap().to_string_lossy().to_string();
                std::fs::write(out.join(format!("{name}.rgb")), rgb.as_raw()).unwrap();
                eprintln!("{name} {kind} {}x{}", rgb.width(), rgb.height());
            }
        }
    }
}
