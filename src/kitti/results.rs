//! The rules of a detector result file (the label format with a 16th
//! field, the score) as the KITTI benchmark's devkit reads it: one rule set
//! for every command that reads result files.
//!
//! [`check_result_file`] parses with [`parse_labels`] (field count,
//! numbers, NaN/inf, class spelling) and adds what the devkit would drop or
//! misread (an empty or inverted 2D box, a non-positive 3D size) as errors,
//! and what makes a submission weaker than it looks (boxes too small to be
//! evaluated, AOS switched off, angles out of range, too many detections)
//! as warnings. Boxes too small to be evaluated are counted, not reported:
//! they are frequent, and `submit` sums them over the folder.

use super::label::{parse_labels, Label, LabelFile, ObjectClass, ScoreField};
use crate::problem::LineProblem;

/// The classes the benchmark evaluates.
pub const BENCHMARK_CLASSES: [ObjectClass; 3] = [
    ObjectClass::Car,
    ObjectClass::Pedestrian,
    ObjectClass::Cyclist,
];

/// The devkit's smallest evaluated 2D height (hard difficulty), in pixels:
/// a detection below it is never matched.
pub const MIN_HEIGHT_PX: f64 = 25.0;

/// More detections than this in one frame are a warning.
pub const MAX_DETECTIONS: usize = 100;

/// The alpha the devkit reads as "no orientation": one such line turns AOS
/// off for the whole submission.
pub const ALPHA_OFF: f64 = -10.0;

/// A checked result file.
#[derive(Debug, Clone)]
pub struct ResultCheck {
    pub file: LabelFile,
    /// Every problem, the parser's first, then this module's, by line.
    pub problems: Vec<LineProblem>,
    /// Object lines read.
    pub detections: usize,
    /// Whether each of [`BENCHMARK_CLASSES`] has a detection here.
    pub detected: [bool; 3],
    /// The smallest and largest score, `None` without detections.
    pub score_range: Option<(f64, f64)>,
    /// Lines with alpha = -10.
    pub alpha_off: usize,
    /// Lines whose 2D box is under [`MIN_HEIGHT_PX`] high, and the first of
    /// them. Not in `problems`: small boxes are common (half the files of a
    /// real detector have one), so callers report them once per folder.
    pub small_boxes: usize,
    pub first_small_box: Option<usize>,
}

impl ResultCheck {
    pub fn has_errors(&self) -> bool {
        self.problems
            .iter()
            .any(|p| p.severity == crate::problem::Severity::Error)
    }
}

/// Counts lines of one warning kind in a file and reports them once, with
/// the first line, instead of once per line.
struct Tally {
    check: &'static str,
    field: &'static str,
    what: &'static str,
    count: usize,
    first: usize,
}

impl Tally {
    fn new(check: &'static str, field: &'static str, what: &'static str) -> Self {
        Tally {
            check,
            field,
            what,
            count: 0,
            first: 0,
        }
    }

    fn add(&mut self, line: usize) {
        if self.count == 0 {
            self.first = line;
        }
        self.count += 1;
    }

    fn report(self, out: &mut Vec<LineProblem>) {
        if self.count == 0 {
            return;
        }
        let lines = if self.count == 1 {
            "1 line".to_string()
        } else {
            format!("{} lines (the first shown)", self.count)
        };
        out.push(LineProblem::warning(
            self.check,
            Some(self.first),
            Some(self.field),
            format!("{}: {lines}", self.what),
        ));
    }
}

/// The errors a result line has beyond what [`parse_labels`] reports: an
/// empty or inverted 2D box (`box_order`, x1 >= x2 or y1 >= y2) and a
/// non-positive 3D size (`size`). `submit` (through [`check_result_file`])
/// and `eval` both apply them, so a line one rejects the other rejects too.
pub fn line_errors(line: usize, label: &Label, out: &mut Vec<LineProblem>) {
    let b = &label.bbox;
    if b.x1 >= b.x2 {
        out.push(LineProblem::error(
            "box_order",
            Some(line),
            Some("x2"),
            format!("x1 {} >= x2 {}: an empty 2D box", b.x1, b.x2),
        ));
    }
    if b.y1 >= b.y2 {
        out.push(LineProblem::error(
            "box_order",
            Some(line),
            Some("y2"),
            format!("y1 {} >= y2 {}: an empty 2D box", b.y1, b.y2),
        ));
    }
    for (name, v) in [("h", label.h), ("w", label.w), ("l", label.l)] {
        if v <= 0.0 {
            out.push(LineProblem::error(
                "size",
                Some(line),
                Some(name),
                format!("3D size {name} = {v} is not positive"),
            ));
        }
    }
}

/// [`line_errors`] for every object line of a parsed file, by line.
pub fn result_line_errors(file: &LabelFile) -> Vec<LineProblem> {
    let mut out = Vec::new();
    for (line, label) in file.objects() {
        line_errors(line, label, &mut out);
    }
    out
}

/// Parses and checks one result file. Never fails; see the module doc for
/// the rules.
pub fn check_result_file(bytes: Vec<u8>) -> ResultCheck {
    let crlf = bytes.windows(2).any(|w| w == b"\r\n");
    let file = parse_labels(bytes, ScoreField::Required);
    let mut problems = file.problems.clone();
    if crlf {
        problems.push(LineProblem::warning(
            "line_ending",
            None,
            None,
            "file has Windows (CRLF) line endings; the devkit's fscanf reads them, \
             other readers keep the \\r in the score",
        ));
    }
    let mut extra = Vec::new();
    let mut small_boxes = 0;
    let mut first_small_box = None;
    let mut alpha_off = Tally::new(
        "alpha_off",
        "alpha",
        "alpha = -10 turns AOS off for the whole submission",
    );
    let mut alpha_range = Tally::new("angle_range", "alpha", "alpha outside [-pi, pi]");
    let mut ry_range = Tally::new("angle_range", "rotation_y", "rotation_y outside [-pi, pi]");
    let mut not_evaluated = Tally::new(
        "class_not_evaluated",
        "type",
        "class not evaluated by the benchmark (only Car, Pedestrian, Cyclist are)",
    );
    let mut detections = 0;
    let mut detected = [false; 3];
    let mut score_range: Option<(f64, f64)> = None;
    let pi = std::f64::consts::PI;
    for (line, label) in file.objects() {
        detections += 1;
        line_errors(line, label, &mut extra);
        let b = &label.bbox;
        if b.y1 < b.y2 && b.y2 - b.y1 < MIN_HEIGHT_PX {
            small_boxes += 1;
            first_small_box.get_or_insert(line);
        }
        if label.alpha == ALPHA_OFF {
            alpha_off.add(line);
        } else if !(-pi..=pi).contains(&label.alpha) {
            alpha_range.add(line);
        }
        if !(-pi..=pi).contains(&label.ry) {
            ry_range.add(line);
        }
        if let Some(c) = label.class {
            match BENCHMARK_CLASSES.iter().position(|&k| k == c) {
                Some(i) => detected[i] = true,
                None => not_evaluated.add(line),
            }
        }
        if let Some(s) = label.score {
            score_range = Some(match score_range {
                None => (s, s),
                Some((lo, hi)) => (lo.min(s), hi.max(s)),
            });
        }
    }
    let alpha_off_count = alpha_off.count;
    for t in [alpha_off, alpha_range, ry_range, not_evaluated] {
        t.report(&mut extra);
    }
    if detections > MAX_DETECTIONS {
        extra.push(LineProblem::warning(
            "too_many",
            None,
            None,
            format!(
                "{detections} detections in one frame (more than {MAX_DETECTIONS}); \
                 keep the highest-scoring ones"
            ),
        ));
    }
    extra.sort_by_key(|p| p.line.unwrap_or(usize::MAX));
    problems.extend(extra);
    ResultCheck {
        file,
        problems,
        detections,
        detected,
        score_range,
        alpha_off: alpha_off_count,
        small_boxes,
        first_small_box,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::problem::Severity;

    const GOOD: &str = "Car -1 -1 0.5 100.0 120.0 200.0 180.0 1.5 1.6 3.9 1.0 1.7 20.0 0.4 0.93\n";

    fn errors(text: &str) -> Vec<(&'static str, Option<String>)> {
        check_result_file(text.as_bytes().to_vec())
            .problems
            .into_iter()
            .filter(|p| p.severity == Severity::Error)
            .map(|p| (p.check, p.field))
            .collect()
    }

    #[test]
    fn a_good_line_has_no_problem() {
        let c = check_result_file(GOOD.as_bytes().to_vec());
        assert!(c.problems.is_empty(), "{:?}", c.problems);
        assert_eq!(c.detections, 1);
        assert_eq!(c.detected, [true, false, false]);
        assert_eq!(c.score_range, Some((0.93, 0.93)));
    }

    #[test]
    fn devkit_breaking_lines_are_errors_naming_the_field() {
        let fifteen = "Car -1 -1 0.5 100 120 200 180 1.5 1.6 3.9 1 1.7 20 0.4\n";
        assert_eq!(errors(fifteen), vec![("field_count", None)]);
        let nan = GOOD.replace("0.93", "nan");
        assert_eq!(errors(&nan), vec![("number", Some("score".into()))]);
        let lower = GOOD.replace("Car", "car");
        assert_eq!(errors(&lower), vec![("class", Some("type".into()))]);
        let inverted = GOOD.replace("100.0 120.0 200.0", "200.0 120.0 100.0");
        assert_eq!(errors(&inverted), vec![("box_order", Some("x2".into()))]);
        let flat = GOOD.replace("1.5 1.6 3.9", "0 1.6 -3.9");
        assert_eq!(
            errors(&flat),
            vec![("size", Some("h".into())), ("size", Some("l".into()))]
        );
    }

    #[test]
    fn warnings_are_counted_once_per_file_and_small_boxes_left_to_the_caller() {
        let small = GOOD.replace("180.0", "130.0");
        let text = format!("{small}{small}{}", GOOD.replace("0.5 100.0", "-10 100.0"));
        let c = check_result_file(text.into_bytes());
        let checks: Vec<_> = c.problems.iter().map(|p| (p.check, p.line)).collect();
        assert_eq!(checks, vec![("alpha_off", Some(3))], "{:?}", c.problems);
        assert!(!c.has_errors());
        assert_eq!(c.alpha_off, 1);
        assert_eq!((c.small_boxes, c.first_small_box), (2, Some(1)));
    }
}
