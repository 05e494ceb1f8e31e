//! KITTI label files (`label_2/NNNNNN.txt`) and result files (the same
//! with a 16th score field).
//!
//! The parser keeps the original bytes and the byte span of every token so
//! a rewrite can change the four box fields and leave everything else
//! (other tokens, spacing, line endings, DontCare lines) byte-identical.

use crate::geometry::{Box3d, Rect};
use crate::problem::LineProblem;

/// An object class: one name of a dataset's class vocabulary. The
/// vocabulary is an open set: KITTI's nine classes are the constants below,
/// and a dataset profile ([`crate::kitti::profile::DatasetProfile`]) may name
/// others ([`ObjectClass::intern`]). A class is cheap to copy and compare:
/// its name is interned once, and classes order by their rank (KITTI's in
/// the devkit's order, then others in the order they were first named).
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ObjectClass {
    rank: u32,
    name: &'static str,
}

/// At most this many classes beyond KITTI's can be named in one process:
/// class names come from profiles, never from label lines, so this only
/// bounds a runaway caller.
pub const MAX_EXTRA_CLASSES: usize = 4096;

static EXTRA_CLASSES: std::sync::Mutex<Vec<&'static str>> = std::sync::Mutex::new(Vec::new());

impl ObjectClass {
    pub const CAR: ObjectClass = ObjectClass::kitti(0, "Car");
    pub const VAN: ObjectClass = ObjectClass::kitti(1, "Van");
    pub const TRUCK: ObjectClass = ObjectClass::kitti(2, "Truck");
    pub const PEDESTRIAN: ObjectClass = ObjectClass::kitti(3, "Pedestrian");
    pub const PERSON_SITTING: ObjectClass = ObjectClass::kitti(4, "Person_sitting");
    pub const CYCLIST: ObjectClass = ObjectClass::kitti(5, "Cyclist");
    pub const TRAM: ObjectClass = ObjectClass::kitti(6, "Tram");
    pub const MISC: ObjectClass = ObjectClass::kitti(7, "Misc");
    pub const DONT_CARE: ObjectClass = ObjectClass::kitti(8, "DontCare");

    const fn kitti(rank: u32, name: &'static str) -> ObjectClass {
        ObjectClass { rank, name }
    }

    /// KITTI's vocabulary, in the devkit's order.
    pub const KITTI: [ObjectClass; 9] = [
        ObjectClass::CAR,
        ObjectClass::VAN,
        ObjectClass::TRUCK,
        ObjectClass::PEDESTRIAN,
        ObjectClass::PERSON_SITTING,
        ObjectClass::CYCLIST,
        ObjectClass::TRAM,
        ObjectClass::MISC,
        ObjectClass::DONT_CARE,
    ];

    /// The name as label files write it.
    pub fn name(&self) -> &'static str {
        self.name
    }

    /// The class's place in the order of classes (KITTI's 0..=8).
    pub fn rank(&self) -> u32 {
        self.rank
    }

    /// A KITTI class or one named before by [`ObjectClass::intern`], by its
    /// exact, case-sensitive spelling.
    pub fn from_name(name: &str) -> Option<ObjectClass> {
        ObjectClass::kitti_named(name).or_else(|| {
            let extra = EXTRA_CLASSES.lock().unwrap_or_else(|e| e.into_inner());
            ObjectClass::extra_named(&extra, name)
        })
    }

    fn kitti_named(name: &str) -> Option<ObjectClass> {
        ObjectClass::KITTI.iter().find(|c| c.name == name).copied()
    }

    /// The class of `name` among the names added beyond KITTI's.
    fn extra_named(extra: &[&'static str], name: &str) -> Option<ObjectClass> {
        let i = extra.iter().position(|&n| n == name)?;
        Some(ObjectClass::kitti(
            (ObjectClass::KITTI.len() + i) as u32,
            extra[i],
        ))
    }

    /// The class named `name`, added to the vocabulary if it is new (a
    /// profile's own classes). `Err` past [`MAX_EXTRA_CLASSES`] or for a
    /// name that is empty or holds white space (a label file could not
    /// write it).
    pub fn intern(name: &str) -> Result<ObjectClass, String> {
        if name.is_empty() || name.chars().any(char::is_whitespace) {
            return Err(format!(
                "'{}' is not a class name: empty or with white space",
                name.escape_debug()
            ));
        }
        if let Some(c) = ObjectClass::kitti_named(name) {
            return Ok(c);
        }
        // One lock for the look-up and the insertion, so two threads
        // naming the same new class get one rank.
        let mut extra = EXTRA_CLASSES.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(c) = ObjectClass::extra_named(&extra, name) {
            return Ok(c);
        }
        if extra.len() >= MAX_EXTRA_CLASSES {
            return Err(format!(
                "more than {MAX_EXTRA_CLASSES} class names beyond KITTI's"
            ));
        }
        extra.push(Box::leak(name.to_string().into_boxed_str()));
        Ok(ObjectClass::extra_named(&extra, name).expect("just added"))
    }

    /// The eight classes of objects (every class but DontCare, which marks
    /// regions, not objects).
    pub const OBJECTS: [ObjectClass; 8] = [
        ObjectClass::CAR,
        ObjectClass::VAN,
        ObjectClass::TRUCK,
        ObjectClass::PEDESTRIAN,
        ObjectClass::PERSON_SITTING,
        ObjectClass::CYCLIST,
        ObjectClass::TRAM,
        ObjectClass::MISC,
    ];
}

impl std::fmt::Debug for ObjectClass {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name)
    }
}

impl std::fmt::Display for ObjectClass {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name)
    }
}

/// The parser of every `--classes` value: a KITTI class in any case
/// (`car`, `Person_sitting`), or any other class name as written, which a
/// profile's vocabulary may hold (the command checks it against the
/// profile). DontCare is not a value.
pub fn parse_class_option(name: &str) -> Result<ObjectClass, String> {
    if let Some(c) = ObjectClass::OBJECTS
        .iter()
        .find(|c| c.name().eq_ignore_ascii_case(name))
    {
        return Ok(*c);
    }
    if name.eq_ignore_ascii_case(ObjectClass::DONT_CARE.name()) {
        return Err("DontCare marks regions, not a class of objects".into());
    }
    ObjectClass::from_name(name)
        .map(Ok)
        .unwrap_or_else(|| ObjectClass::intern(name))
}

/// What a 16th field of a ground-truth line holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExtraField {
    /// A score (KITTI tolerates one; the nuScenes export writes one).
    Score,
    /// The number of lidar points inside the box (DEVIANT's Waymo
    /// converter), kept as [`crate::kitti::Label::lidar_points`].
    LidarPoints,
}

/// What a label line whose class is outside the vocabulary is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UnknownClasses {
    /// An error of that line (KITTI: the devkit's nine names are all).
    Error,
    /// An object no command uses, counted by name and reported once
    /// (`validate`, `normalize`), never an error: exports carry classes
    /// the detector is not trained on.
    Counted,
}

/// How a dataset writes its label lines where it departs from KITTI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabelRules {
    /// Class names are matched ignoring ASCII case.
    pub ignore_case: bool,
    pub unknown_classes: UnknownClasses,
    pub extra_field: ExtraField,
    /// The alpha a dataset writes for "not annotated" (the exports' -10):
    /// read as `rotation_y - atan2(x, z)` instead, and counted.
    pub alpha_unknown: Option<f64>,
    /// rotation_y and alpha beyond `[-pi, pi]` are wrapped into it (and
    /// counted), not errors (Rope3D writes them in `[-pi/2, 3pi/2)`).
    pub wrap_angles: bool,
    /// `truncated` is an integer state 0, 1 or 2, as occlusion is
    /// (Rope3D), not KITTI's fraction in `[0, 1]`.
    pub truncation_states: bool,
    /// Fields 9 and 10 hold length then width (DAIR-V2X's
    /// label_json2kitti.py writes `h l w`), not KITTI's `w l`.
    pub length_before_width: bool,
    /// A line with no 3D box (dimensions all zero or negative) is a 2D-only
    /// object: kept for what needs only the 2D box, left out of the rest,
    /// not an error.
    pub two_d_only: bool,
}

/// KITTI's label rules: every departure is an error.
pub const KITTI_LABEL_RULES: LabelRules = LabelRules {
    ignore_case: false,
    unknown_classes: UnknownClasses::Error,
    extra_field: ExtraField::Score,
    alpha_unknown: None,
    wrap_angles: false,
    truncation_states: false,
    length_before_width: false,
    two_d_only: false,
};

/// What the label reader takes of a dataset's conventions
/// ([`crate::kitti::profile::DatasetProfile`] is one; [`KittiDialect`] is
/// KITTI's, for callers without a profile).
pub trait LabelDialect {
    fn dialect_name(&self) -> &str;
    /// KITTI's own (its messages and rules are the devkit's).
    fn is_kitti_dialect(&self) -> bool;
    /// The class a line's type is read as.
    fn class_of_written(&self, name: &str) -> Option<ObjectClass>;
    /// The class names, for messages.
    fn vocabulary(&self) -> Vec<&'static str>;
    /// The class of regions, not objects (KITTI's DontCare).
    fn dont_care_class(&self) -> Option<ObjectClass>;
    fn label_rules(&self) -> &LabelRules;
}

/// KITTI's label dialect: its nine names as written, its rules.
#[derive(Debug, Clone, Copy)]
pub struct KittiDialect;

impl LabelDialect for KittiDialect {
    fn dialect_name(&self) -> &str {
        "kitti"
    }
    fn is_kitti_dialect(&self) -> bool {
        true
    }
    fn class_of_written(&self, name: &str) -> Option<ObjectClass> {
        ObjectClass::KITTI
            .iter()
            .find(|c| c.name() == name)
            .copied()
    }
    fn vocabulary(&self) -> Vec<&'static str> {
        ObjectClass::KITTI.iter().map(|c| c.name()).collect()
    }
    fn dont_care_class(&self) -> Option<ObjectClass> {
        Some(ObjectClass::DONT_CARE)
    }
    fn label_rules(&self) -> &LabelRules {
        &KITTI_LABEL_RULES
    }
}

/// Field names in file order, as the devkit's readme names them.
pub const FIELD_NAMES: [&str; 16] = [
    "type",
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
    "score",
];

/// Index of the first of the four 2D box tokens (`x1 y1 x2 y2`).
pub const BOX_FIELD: usize = 4;

/// One object line.
#[derive(Debug, Clone, PartialEq)]
pub struct Label {
    /// The type as written; `class` is `None` when it is not a KITTI class.
    pub class_name: String,
    pub class: Option<ObjectClass>,
    pub truncated: f64,
    pub occluded: i32,
    pub alpha: f64,
    pub bbox: Rect,
    pub h: f64,
    pub w: f64,
    pub l: f64,
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub ry: f64,
    pub score: Option<f64>,
    /// Lidar points inside the box, where the profile's 16th field holds
    /// them (DEVIANT's Waymo export) rather than a score.
    pub lidar_points: Option<f64>,
    /// A row with a 2D box only (its profile allows them): no 3D box to
    /// project, encode or evaluate in 3D.
    pub two_d_only: bool,
    /// `truncated` is an integer state 0..=2 (its profile says so), not a
    /// fraction.
    pub truncation_state: bool,
}

impl Label {
    pub fn is_dontcare(&self) -> bool {
        self.class == Some(ObjectClass::DONT_CARE)
    }

    pub fn box3d(&self) -> Box3d {
        Box3d {
            h: self.h,
            w: self.w,
            l: self.l,
            x: self.x,
            y: self.y,
            z: self.z,
            ry: self.ry,
        }
    }
}

/// A line of a label file.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelLine {
    /// 1-based line number.
    pub number: usize,
    /// Byte range of the line in the file, without its terminator.
    pub start: usize,
    pub end: usize,
    pub content: LineContent,
}

// One value per line, read once: boxing the label would cost an
// allocation per object for no saving (a blank line is rare).
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum LineContent {
    /// Empty or whitespace only.
    Blank,
    /// A parsed object; `spans` are the byte ranges of its tokens.
    Object {
        label: Label,
        spans: Vec<(usize, usize)>,
    },
    /// A line that could not be parsed; its problems are in `LabelFile::problems`.
    Invalid,
}

/// A parsed label file with its original bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelFile {
    pub bytes: Vec<u8>,
    pub lines: Vec<LabelLine>,
    pub problems: Vec<LineProblem>,
    /// What the profile's rules read differently from the bytes.
    pub notes: ReadNotes,
}

/// What a profile's label rules changed while reading a file: each is
/// counted so the commands can say it once.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReadNotes {
    /// Lines whose alpha was the profile's "not annotated" mark, read as
    /// `rotation_y - atan2(x, z)`.
    pub alpha_recomputed: usize,
    /// Lines whose rotation_y or alpha was wrapped into `[-pi, pi]`.
    pub ry_wrapped: usize,
    /// Lines read as 2D-only objects.
    pub two_d_only: usize,
    /// Lines of classes outside the vocabulary, by name as written (the
    /// profile counts them instead of calling them errors).
    pub unknown_classes: std::collections::BTreeMap<String, usize>,
}

impl ReadNotes {
    /// Adds another file's counts.
    pub fn add(&mut self, other: &ReadNotes) {
        self.alpha_recomputed += other.alpha_recomputed;
        self.ry_wrapped += other.ry_wrapped;
        self.two_d_only += other.two_d_only;
        for (name, n) in &other.unknown_classes {
            *self.unknown_classes.entry(name.clone()).or_default() += n;
        }
    }

    pub fn is_empty(&self) -> bool {
        *self == ReadNotes::default()
    }

    /// What the profile's label rules read differently from the files, said
    /// once for the root (the profile's name says why).
    pub fn describe(&self, dialect: &dyn LabelDialect) -> Vec<String> {
        let n = self;
        let mut out = Vec::new();
        let p = dialect.dialect_name();
        if n.alpha_recomputed > 0 {
            out.push(format!(
                "profile {p}: alpha {} (not annotated) read as rotation_y - atan2(x, z) on {} lines",
                crate::limits::num(dialect.label_rules().alpha_unknown.unwrap_or(f64::NAN)),
                n.alpha_recomputed
            ));
        }
        if n.ry_wrapped > 0 {
            out.push(format!(
                "profile {p}: rotation_y or alpha beyond [-pi, pi] wrapped into it on {} lines",
                n.ry_wrapped
            ));
        }
        if n.two_d_only > 0 {
            out.push(format!(
                "profile {p}: {} rows with a 2D box only (no 3D box): kept for 2D, left out of 3D",
                n.two_d_only
            ));
        }
        if !n.unknown_classes.is_empty() {
            let names: Vec<String> = n
                .unknown_classes
                .iter()
                .map(|(name, count)| format!("{name} {count}"))
                .collect();
            out.push(format!(
                "profile {p}: classes outside its vocabulary, read and not used: {}",
                names.join(", ")
            ));
        }
        out
    }
}

impl LabelFile {
    /// The objects in file order, with their line numbers.
    pub fn objects(&self) -> impl Iterator<Item = (usize, &Label)> {
        self.lines.iter().filter_map(|l| match &l.content {
            LineContent::Object { label, .. } => Some((l.number, label)),
            _ => None,
        })
    }

    pub fn has_errors(&self) -> bool {
        self.problems
            .iter()
            .any(|p| p.severity == crate::problem::Severity::Error)
    }
}

/// The UTF-8 byte-order mark, an error at the start of label and calib
/// files alike.
pub const UTF8_BOM: &[u8] = b"\xef\xbb\xbf";

fn is_ws(b: u8) -> bool {
    matches!(b, b' ' | b'\t' | b'\x0b' | b'\x0c' | b'\r')
}

/// Byte spans of the whitespace-separated tokens of `line[start..end]`.
fn token_spans(bytes: &[u8], start: usize, end: usize) -> Vec<(usize, usize)> {
    let mut spans = Vec::with_capacity(16);
    let mut i = start;
    while i < end {
        while i < end && is_ws(bytes[i]) {
            i += 1;
        }
        let s = i;
        while i < end && !is_ws(bytes[i]) {
            i += 1;
        }
        if i > s {
            spans.push((s, i));
        }
    }
    spans
}

/// Parses a finite number; `nan` and `inf` are rejected since no KITTI field
/// may hold them.
pub fn parse_finite(token: &str) -> Result<f64, String> {
    match token.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format!("'{token}' is not a finite number")),
        Err(_) => Err(format!("'{token}' is not a number")),
    }
}

fn looks_like_int(s: &str) -> bool {
    let s = s.strip_prefix('-').unwrap_or(s);
    !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit())
}

/// Options for [`parse_labels`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScoreField {
    /// Ground truth: 15 fields, a 16th score tolerated.
    Optional,
    /// Detector results: the 16th field is required.
    Required,
}

/// Parses a label or result file as KITTI writes them
/// ([`parse_labels_as`] with KITTI's profile).
pub fn parse_labels(bytes: Vec<u8>, score: ScoreField) -> LabelFile {
    parse_labels_as(bytes, score, &KittiDialect)
}

/// Parses a label or result file under a profile's label rules (class
/// names, the 16th field, the alpha mark, rotation_y wrapping, 2D-only
/// rows). Never fails: lines that cannot be read become
/// [`LineContent::Invalid`] with a problem naming line and field.
pub fn parse_labels_as(bytes: Vec<u8>, score: ScoreField, profile: &dyn LabelDialect) -> LabelFile {
    let mut lines = Vec::new();
    let mut notes = ReadNotes::default();
    let mut problems = Vec::new();
    if bytes.contains(&0) {
        // PowerShell's `>` writes UTF-16 with a byte-order mark: text to the
        // user, NUL bytes to every KITTI reader.
        let (check, msg) = if bytes.starts_with(b"\xff\xfe") || bytes.starts_with(b"\xfe\xff") {
            (
                "encoding",
                "file is UTF-16 text (it starts with a UTF-16 byte-order mark); \
                 KITTI readers need ASCII/UTF-8: re-save it as UTF-8",
            )
        } else {
            (
                "binary_file",
                "file holds NUL bytes: this is not a text label file",
            )
        };
        problems.push(LineProblem::error(check, None, None, msg));
        return LabelFile {
            bytes,
            lines,
            problems,
            notes,
        };
    }
    if bytes.starts_with(UTF8_BOM) {
        // Windows editors add it; Python loaders then read the first type
        // as "\u{feff}Car" and drop the object as an unknown class.
        problems.push(LineProblem::error(
            "encoding",
            Some(1),
            None,
            "file starts with a UTF-8 byte-order mark (bytes EF BB BF), which KITTI loaders \
             read as part of the first type name; save the file without it",
        ));
    }
    let mut start = 0;
    let mut number = 0;
    while start < bytes.len() {
        number += 1;
        let nl = bytes[start..]
            .iter()
            .position(|&b| b == b'\n')
            .map(|p| start + p);
        let mut end = nl.unwrap_or(bytes.len());
        let next = nl.map(|p| p + 1).unwrap_or(bytes.len());
        if end > start && bytes[end - 1] == b'\r' {
            end -= 1;
        }
        let content = parse_line(
            &bytes,
            (start, end),
            number,
            score,
            profile,
            &mut problems,
            &mut notes,
        );
        lines.push(LabelLine {
            number,
            start,
            end,
            content,
        });
        start = next;
    }
    LabelFile {
        bytes,
        lines,
        problems,
        notes,
    }
}

fn parse_line(
    bytes: &[u8],
    (start, end): (usize, usize),
    number: usize,
    score: ScoreField,
    profile: &dyn LabelDialect,
    problems: &mut Vec<LineProblem>,
    notes: &mut ReadNotes,
) -> LineContent {
    let line = Some(number);
    let text = match std::str::from_utf8(&bytes[start..end]) {
        Ok(t) => t,
        Err(e) => {
            problems.push(LineProblem::error(
                "encoding",
                line,
                None,
                format!(
                    "line is not UTF-8 text (invalid byte at column {})",
                    e.valid_up_to() + 1
                ),
            ));
            return LineContent::Invalid;
        }
    };
    let spans = token_spans(bytes, start, end);
    if spans.is_empty() {
        return LineContent::Blank;
    }
    let tok = |i: usize| &text[spans[i].0 - start..spans[i].1 - start];
    let n = spans.len();
    let wanted = match score {
        ScoreField::Optional => "15 (or 16 with a score)",
        ScoreField::Required => "16 (15 label fields and a score)",
    };
    let count_ok = match score {
        ScoreField::Optional => n == 15 || n == 16,
        ScoreField::Required => n == 16,
    };
    if !count_ok {
        let hint = if n == 17
            && looks_like_int(tok(0))
            && looks_like_int(tok(1))
            && ObjectClass::from_name(tok(2)).is_some()
        {
            ": this looks like a KITTI *tracking* label (frame, track_id, type, ...); \
             kitti-prep reads object-detection labels (type, truncated, occluded, ...)"
                .to_string()
        } else if n == 15 && score == ScoreField::Required {
            ": result files need a 16th field, the detection score".to_string()
        } else {
            String::new()
        };
        problems.push(LineProblem::error(
            "field_count",
            line,
            None,
            format!("{n} fields, expected {wanted}{hint}"),
        ));
        return LineContent::Invalid;
    }
    let class_name = tok(0).to_string();
    // The profile's vocabulary, not every name interned in the process
    // (another profile's Bus is no KITTI class).
    let class = profile.class_of_written(&class_name);
    if class.is_none() {
        match profile.label_rules().unknown_classes {
            UnknownClasses::Error if profile.is_kitti_dialect() => {
                problems.push(LineProblem::error(
                    "class",
                    line,
                    Some("type"),
                    format!(
                        "unknown class '{class_name}' (KITTI classes: {})",
                        ObjectClass::KITTI
                            .iter()
                            .map(|c| c.name())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ))
            }
            UnknownClasses::Error => problems.push(LineProblem::error(
                "class",
                line,
                Some("type"),
                format!(
                    "unknown class '{class_name}' (classes of profile {}: {})",
                    profile.dialect_name(),
                    profile.vocabulary().join(", ")
                ),
            )),
            UnknownClasses::Counted => {
                *notes.unknown_classes.entry(class_name.clone()).or_default() += 1
            }
        }
    }
    let mut values = [0.0f64; 16];
    let mut ok = true;
    for i in 1..n {
        match parse_finite(tok(i)) {
            Ok(v) => values[i] = v,
            Err(msg) => {
                problems.push(LineProblem::error(
                    "number",
                    line,
                    Some(FIELD_NAMES[i]),
                    msg,
                ));
                ok = false;
            }
        }
    }
    if !ok {
        return LineContent::Invalid;
    }
    let occluded = values[2];
    if occluded.fract() != 0.0 {
        problems.push(LineProblem::error(
            "number",
            line,
            Some("occluded"),
            format!("'{}' is not an integer occlusion state", tok(2)),
        ));
        return LineContent::Invalid;
    }
    let lidar_field = score == ScoreField::Optional
        && profile.label_rules().extra_field == ExtraField::LidarPoints;
    let mut label = Label {
        class_name,
        class,
        truncated: values[1],
        occluded: occluded as i32,
        alpha: values[3],
        bbox: Rect::new(values[4], values[5], values[6], values[7]),
        h: values[8],
        w: values[9],
        l: values[10],
        x: values[11],
        y: values[12],
        z: values[13],
        ry: values[14],
        score: (n == 16 && !lidar_field).then_some(values[15]),
        lidar_points: (n == 16 && lidar_field).then_some(values[15]),
        two_d_only: false,
        truncation_state: false,
    };
    apply_label_rules(
        &mut label,
        profile.label_rules(),
        profile.dont_care_class(),
        notes,
    );
    LineContent::Object { label, spans }
}

/// A profile's reading of a parsed line: the 2D-only rows, the wrapped
/// rotation_y and the recomputed alpha. KITTI's rules change nothing.
fn apply_label_rules(
    label: &mut Label,
    rules: &LabelRules,
    dont_care: Option<ObjectClass>,
    notes: &mut ReadNotes,
) {
    if dont_care.is_some() && label.class == dont_care {
        return;
    }
    label.truncation_state = rules.truncation_states;
    if rules.length_before_width {
        std::mem::swap(&mut label.w, &mut label.l);
    }
    if rules.two_d_only && label.h <= 0.0 && label.w <= 0.0 && label.l <= 0.0 {
        label.two_d_only = true;
        notes.two_d_only += 1;
        return;
    }
    if rules.wrap_angles {
        let pi = std::f64::consts::PI;
        let mut wrapped = false;
        for a in [&mut label.ry, &mut label.alpha] {
            // The alpha mark of "not annotated" is no angle to wrap.
            if a.abs() > pi && rules.alpha_unknown != Some(*a) {
                *a = crate::geometry::angles::wrap_angle(*a);
                wrapped = true;
            }
        }
        notes.ry_wrapped += usize::from(wrapped);
    }
    if rules.alpha_unknown == Some(label.alpha) {
        label.alpha = crate::geometry::angles::alpha_from_ry(label.ry, label.x, label.z);
        notes.alpha_recomputed += 1;
    }
}

/// Formats a box coordinate with two decimals, as KITTI writes them; never
/// writes `-0.00`.
pub fn format_coord(v: f64) -> String {
    let s = format!("{v:.2}");
    if s == "-0.00" {
        "0.00".into()
    } else {
        s
    }
}

/// The file's bytes with the 2D boxes of some object lines replaced; `boxes`
/// maps a line number to its new box. All other bytes are copied unchanged.
pub fn rewrite_boxes(file: &LabelFile, boxes: &[(usize, Rect)]) -> Vec<u8> {
    let mut out = Vec::with_capacity(file.bytes.len() + 16);
    let mut copied = 0;
    for (number, rect) in boxes {
        let Some(LabelLine {
            content: LineContent::Object { spans, .. },
            ..
        }) = file.lines.get(number - 1)
        else {
            continue;
        };
        let coords = [rect.x1, rect.y1, rect.x2, rect.y2];
        for (k, coord) in coords.iter().enumerate() {
            let (s, e) = spans[BOX_FIELD + k];
            out.extend_from_slice(&file.bytes[copied..s]);
            out.extend_from_slice(format_coord(*coord).as_bytes());
            copied = e;
        }
    }
    out.extend_from_slice(&file.bytes[copied..]);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const FRAME_000000: &str =
        "Pedestrian 0.00 0 -0.20 712.40 143.00 810.73 307.92 1.89 0.48 1.20 1.84 1.47 8.41 0.01\n";

    #[test]
    fn parses_a_real_line() {
        let f = parse_labels(FRAME_000000.as_bytes().to_vec(), ScoreField::Optional);
        assert!(f.problems.is_empty());
        let (n, l) = f.objects().next().unwrap();
        assert_eq!(n, 1);
        assert_eq!(l.class, Some(ObjectClass::PEDESTRIAN));
        assert_eq!(l.bbox, Rect::new(712.40, 143.00, 810.73, 307.92));
        assert_eq!(
            (l.h, l.w, l.l, l.x, l.y, l.z, l.ry),
            (1.89, 0.48, 1.20, 1.84, 1.47, 8.41, 0.01)
        );
        assert_eq!(l.score, None);
    }

    #[test]
    fn tolerates_whitespace_crlf_blank_lines_and_no_final_newline() {
        let text = "\r\n  Car  0.00\t0 1.85 387.63 181.54 423.81 203.12 1.67 1.87 3.69 -16.53 2.39 58.49 1.57  \r\n\n\
                    DontCare -1 -1 -10 503.89 169.71 590.61 190.13 -1 -1 -1 -1000 -1000 -1000 -10\r\n\
                    Van 0 1 0.1 1 2 3 4 1 1 1 0 1 10 0.2";
        let f = parse_labels(text.as_bytes().to_vec(), ScoreField::Optional);
        assert!(f.problems.is_empty(), "{:?}", f.problems);
        let objs: Vec<_> = f.objects().map(|(n, l)| (n, l.class.unwrap())).collect();
        assert_eq!(
            objs,
            vec![
                (2, ObjectClass::CAR),
                (4, ObjectClass::DONT_CARE),
                (5, ObjectClass::VAN)
            ]
        );
        assert_eq!(f.objects().last().unwrap().1.ry, 0.2);
    }

    #[test]
    fn reports_field_count_numbers_and_classes_with_line_and_field() {
        let text = "Car 0 0 0 1 2 3 4 1 1 1 0 1 10\nCar 0 0 0 1 2 abc 4 1 1 1 0 1 10 0\nCar 0 0 0 1 2 3 4 nan 1 1 0 1 10 0\nBus 0 0 0 1 2 3 4 1 1 1 0 1 10 0\n";
        let f = parse_labels(text.as_bytes().to_vec(), ScoreField::Optional);
        let got: Vec<_> = f
            .problems
            .iter()
            .map(|p| (p.check, p.line, p.field.clone()))
            .collect();
        assert_eq!(
            got,
            vec![
                ("field_count", Some(1), None),
                ("number", Some(2), Some("x2".to_string())),
                ("number", Some(3), Some("h".to_string())),
                ("class", Some(4), Some("type".to_string())),
            ]
        );
        assert!(f.problems[2].message.contains("not a finite number"));
        // The unknown class is reported but the line is still read.
        assert_eq!(f.objects().count(), 1);
    }

    #[test]
    fn recognises_tracking_labels() {
        let text =
            "0 2 Car 0 0 -1.79 296.74 161.75 455.23 292.25 2.00 1.82 4.43 -4.55 1.65 13.41 -2.12\n";
        let f = parse_labels(text.as_bytes().to_vec(), ScoreField::Optional);
        assert!(f.problems[0].message.contains("tracking"));
    }

    #[test]
    fn result_files_need_a_score() {
        let f = parse_labels(FRAME_000000.as_bytes().to_vec(), ScoreField::Required);
        assert!(f.problems[0].message.contains("score"));
        let with = FRAME_000000.replace('\n', " 0.93 \n");
        let f = parse_labels(with.into_bytes(), ScoreField::Required);
        assert_eq!(f.objects().next().unwrap().1.score, Some(0.93));
    }

    #[test]
    fn non_utf8_and_binary_are_errors() {
        let f = parse_labels(
            b"Car 0 0 0 1 2 3 4 1 1 1 0 1 10 0\nCar \xff\xfe 0\n".to_vec(),
            ScoreField::Optional,
        );
        assert_eq!(f.problems.len(), 1);
        assert_eq!(
            (f.problems[0].check, f.problems[0].line),
            ("encoding", Some(2))
        );
        let f = parse_labels(b"\x89PNG\r\n\x1a\n\0\0\0".to_vec(), ScoreField::Optional);
        assert_eq!(f.problems[0].check, "binary_file");
        let f = parse_labels(b"\xff\xfeC\0a\0r\0".to_vec(), ScoreField::Optional);
        assert!(f.problems[0].message.contains("UTF-16"));
    }

    #[test]
    fn a_byte_order_mark_is_named() {
        let f = parse_labels(
            format!("\u{feff}{FRAME_000000}").into_bytes(),
            ScoreField::Optional,
        );
        assert_eq!(
            (f.problems[0].check, f.problems[0].line),
            ("encoding", Some(1))
        );
        assert!(f.problems[0].message.contains("byte-order mark"));
    }

    #[test]
    fn rewrite_changes_only_the_box_tokens() {
        let text = "Car  0.00 0 1.85 387.63 181.54 423.81 203.12 1.67 1.87 3.69 -16.53 2.39 58.49 1.57\r\nDontCare -1 -1 -10 503.89 169.71 590.61 190.13 -1 -1 -1 -1000 -1000 -1000 -10";
        let f = parse_labels(text.as_bytes().to_vec(), ScoreField::Optional);
        let out = rewrite_boxes(&f, &[(1, Rect::new(1.0, 2.346, 1000.0, -0.001))]);
        let expected = "Car  0.00 0 1.85 1.00 2.35 1000.00 0.00 1.67 1.87 3.69 -16.53 2.39 58.49 1.57\r\nDontCare -1 -1 -10 503.89 169.71 590.61 190.13 -1 -1 -1 -1000 -1000 -1000 -10";
        assert_eq!(String::from_utf8(out).unwrap(), expected);
    }
}
