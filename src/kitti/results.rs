//! The rules of a detector result file (the label format with a 16th
//! field, the score) as the KITTI benchmark's devkit reads it: one rule set
//! for every command that reads result files.
//!
//! [`check_result_file`] parses with [`parse_labels`] (field count,
//! numbers, NaN/inf, class names) and adds what the devkit would drop or
//! misread (an empty or inverted 2D box, a non-positive 3D size) as errors,
//! and what makes a submission weaker than it looks (boxes too small to be
//! evaluated or outside the image, AOS switched off, angles out of range,
//! too many detections, class names in the wrong case) as warnings. Boxes
//! too small or outside the image are counted, not reported: they are
//! frequent, and the folder check sums them over the folder.
//!
//! Class names are read as the devkit reads them: it compares with
//! `strcasecmp`, so `car` is a Car ([`devkit_class`]; a warning here, since
//! the name is still not KITTI's spelling), and any other unknown name is
//! an error (the devkit would silently skip the line).

use super::checks::{outside_image, BOUND_SLACK};
use super::label::{parse_labels, Label, LabelFile, ObjectClass, ScoreField};
use crate::kitti::profile::DatasetProfile;
use crate::limits::num;
use crate::problem::LineProblem;

/// The class the devkit reads a type name as: a KITTI class name in any
/// case (it compares with `strcasecmp`), `None` for anything else.
pub fn devkit_class(name: &str) -> Option<ObjectClass> {
    DatasetProfile::kitti().class_named_ignoring_case(name)
}

/// The lines of `file` whose type the devkit reads as a class in another
/// case (`car`), with that class, and the file's problems without the
/// parser's `class` errors on those lines. `eval` and
/// [`check_result_file`] both read class names through it.
pub fn fold_class_case(file: &LabelFile) -> (Vec<(usize, ObjectClass)>, Vec<LineProblem>) {
    let folded: Vec<(usize, ObjectClass)> = file
        .objects()
        .filter(|(_, l)| l.class.is_none())
        .filter_map(|(n, l)| devkit_class(&l.class_name).map(|c| (n, c)))
        .collect();
    let problems = file
        .problems
        .iter()
        .filter(|p| !(p.check == "class" && folded.iter().any(|(n, _)| Some(*n) == p.line)))
        .cloned()
        .collect();
    (folded, problems)
}

/// How many lines of a file have a property, and the first of them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LineCount {
    pub lines: usize,
    pub first: Option<usize>,
}

impl LineCount {
    fn add(&mut self, line: usize) {
        self.lines += 1;
        self.first.get_or_insert(line);
    }
}

/// The devkit's smallest evaluated 2D height (hard difficulty), in pixels:
/// a detection below it is never matched. The KITTI profile's difficulty
/// rule.
pub fn min_height_px() -> f64 {
    DatasetProfile::kitti().difficulty.smallest_height()
}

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
    /// Whether each of the KITTI profile's evaluated classes has a detection here.
    pub detected: Vec<bool>,
    /// The smallest and largest score, `None` without detections.
    pub score_range: Option<(f64, f64)>,
    /// Lines with alpha = -10 (of any class: the devkit switches AOS off
    /// for any such line, DontCare included).
    pub alpha_off: usize,
    /// Lines of a class the benchmark does not evaluate (DontCare, Van,
    /// ...): read and ignored, as the devkit ignores them, so none of this
    /// module's line rules applies to them (a DontCare line's sizes of -1
    /// are no error); callers note them once per folder.
    pub not_evaluated: LineCount,
    /// Lines whose 2D box is under [`min_height_px`] high. Not in
    /// `problems`: small boxes are common (half the files of a real
    /// detector have one), so callers report them once per folder.
    pub small_boxes: LineCount,
    /// Lines whose 2D box reaches outside the image (when its size is
    /// known; [`outside_image`]), reported by callers as `small_boxes` are.
    pub outside_image: LineCount,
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
    lines: LineCount,
}

impl Tally {
    fn new(check: &'static str, field: &'static str, what: &'static str) -> Self {
        Tally {
            check,
            field,
            what,
            lines: LineCount::default(),
        }
    }

    fn add(&mut self, line: usize) {
        self.lines.add(line);
    }

    fn report(self, out: &mut Vec<LineProblem>) {
        let Some(first) = self.lines.first else {
            return;
        };
        let lines = if self.lines.lines == 1 {
            "1 line".to_string()
        } else {
            format!("{} lines (the first shown)", self.lines.lines)
        };
        out.push(LineProblem::warning(
            self.check,
            Some(first),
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
            format!("x1 {} >= x2 {}: an empty 2D box", num(b.x1), num(b.x2)),
        ));
    }
    if b.y1 >= b.y2 {
        out.push(LineProblem::error(
            "box_order",
            Some(line),
            Some("y2"),
            format!("y1 {} >= y2 {}: an empty 2D box", num(b.y1), num(b.y2)),
        ));
    }
    for (name, v) in [("h", label.h), ("w", label.w), ("l", label.l)] {
        if v <= 0.0 {
            out.push(LineProblem::error(
                "size",
                Some(line),
                Some(name),
                format!("3D size {name} = {} is not positive", num(v)),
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

/// Parses and checks one result file; `image` is the frame's image size
/// where it is known. Never fails; see the module doc for the rules.
pub fn check_result_file(bytes: Vec<u8>, image: Option<(u32, u32)>) -> ResultCheck {
    let crlf = bytes.windows(2).any(|w| w == b"\r\n");
    let file = parse_labels(bytes, ScoreField::Required);
    // The parser's class errors on names the devkit reads as a class in
    // another case become one `class_case` warning below.
    let (case_folded, mut problems) = fold_class_case(&file);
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
    let mut small_boxes = LineCount::default();
    let mut outside = LineCount::default();
    let mut class_case = Tally::new(
        "class_case",
        "type",
        "class name not in KITTI's spelling; the devkit compares ignoring case and reads it, \
         other readers may not",
    );
    let mut alpha_off = Tally::new(
        "alpha_off",
        "alpha",
        "alpha = -10 turns AOS off for the whole submission",
    );
    let mut alpha_range = Tally::new("angle_range", "alpha", "alpha outside [-pi, pi]");
    let mut ry_range = Tally::new("angle_range", "rotation_y", "rotation_y outside [-pi, pi]");
    let mut not_evaluated = LineCount::default();
    let mut detections = 0;
    let evaluated = DatasetProfile::kitti().evaluated_classes();
    let min_height = min_height_px();
    let mut detected = vec![false; evaluated.len()];
    let mut score_range: Option<(f64, f64)> = None;
    let pi = std::f64::consts::PI;
    for (line, label) in file.objects() {
        detections += 1;
        if label.alpha == ALPHA_OFF {
            alpha_off.add(line);
        }
        let class = label.class.or_else(|| {
            let folded = case_folded.iter().find(|(n, _)| *n == line);
            folded.map(|&(_, c)| {
                class_case.add(line);
                c
            })
        });
        if let Some(s) = label.score {
            score_range = Some(match score_range {
                None => (s, s),
                Some((lo, hi)) => (lo.min(s), hi.max(s)),
            });
        }
        match class.and_then(|c| evaluated.iter().position(|&k| k == c)) {
            Some(i) => detected[i] = true,
            // A KITTI class the benchmark does not evaluate: read and
            // ignored. (A name that is no class is the parser's error.)
            None if class.is_some() => {
                not_evaluated.add(line);
                continue;
            }
            None => {}
        }
        line_errors(line, label, &mut extra);
        let b = &label.bbox;
        if b.y1 < b.y2 && b.y2 - b.y1 < min_height {
            small_boxes.add(line);
        }
        // Detectors clipping to [0, W] (the image's edge, not the last
        // pixel index) are fine: only a pixel beyond counts.
        let beyond = |size| outside_image(b, size).any(|(.., over)| over > BOUND_SLACK);
        if image.is_some_and(beyond) {
            outside.add(line);
        }
        if label.alpha != ALPHA_OFF && !(-pi..=pi).contains(&label.alpha) {
            alpha_range.add(line);
        }
        if !(-pi..=pi).contains(&label.ry) {
            ry_range.add(line);
        }
    }
    let alpha_off_count = alpha_off.lines.lines;
    for t in [alpha_off, alpha_range, ry_range, class_case] {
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
        not_evaluated,
        small_boxes,
        outside_image: outside,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::problem::Severity;

    const GOOD: &str = "Car -1 -1 0.5 100.0 120.0 200.0 180.0 1.5 1.6 3.9 1.0 1.7 20.0 0.4 0.93\n";

    fn errors(text: &str) -> Vec<(&'static str, Option<String>)> {
        check_result_file(text.as_bytes().to_vec(), None)
            .problems
            .into_iter()
            .filter(|p| p.severity == Severity::Error)
            .map(|p| (p.check, p.field))
            .collect()
    }

    #[test]
    fn a_good_line_has_no_problem() {
        let c = check_result_file(GOOD.as_bytes().to_vec(), None);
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
        let unknown = GOOD.replace("Car", "Automobile");
        assert_eq!(errors(&unknown), vec![("class", Some("type".into()))]);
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
        let c = check_result_file(text.into_bytes(), None);
        let checks: Vec<_> = c.problems.iter().map(|p| (p.check, p.line)).collect();
        assert_eq!(checks, vec![("alpha_off", Some(3))], "{:?}", c.problems);
        assert!(!c.has_errors());
        assert_eq!(c.alpha_off, 1);
        assert_eq!(
            c.small_boxes,
            LineCount {
                lines: 2,
                first: Some(1)
            }
        );
    }

    #[test]
    fn a_class_in_another_case_is_read_as_the_devkit_reads_it_with_a_warning() {
        let text = format!("{}{GOOD}", GOOD.replace("Car", "car"));
        let c = check_result_file(text.into_bytes(), None);
        let checks: Vec<_> = c
            .problems
            .iter()
            .map(|p| (p.severity, p.check, p.line))
            .collect();
        assert_eq!(checks, vec![(Severity::Warning, "class_case", Some(1))]);
        assert_eq!(c.detected, [true, false, false]);
        assert_eq!(
            devkit_class("PERSON_SITTING"),
            Some(ObjectClass::PERSON_SITTING)
        );
        assert_eq!(devkit_class("Automobile"), None);
    }

    #[test]
    fn boxes_outside_a_known_image_are_counted() {
        // GOOD's box is 100..200 x 120..180; a 190-px wide image ends at
        // pixel 189, a 200-px one at 199, and a box may reach a pixel
        // beyond (a detector clipping to the edge W).
        let wide = GOOD.replace("100.0 120.0", "-1.5 120.0");
        let text = format!("{GOOD}{wide}");
        let count = |image| check_result_file(text.clone().into_bytes(), image).outside_image;
        assert_eq!(count(None), LineCount::default());
        assert_eq!(
            count(Some((1242, 375))),
            LineCount {
                lines: 1,
                first: Some(2)
            }
        );
        assert_eq!(count(Some((190, 375))).lines, 2);
        assert_eq!(count(Some((200, 375))).lines, 1);
        assert_eq!(count(Some((199, 375))).lines, 2);
        assert_eq!(count(Some((1242, 180))).lines, 1);
        assert_eq!(count(Some((1242, 179))).lines, 2);
    }
}
