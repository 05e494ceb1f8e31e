//! Profile files: a dataset's conventions written as a set of changes to a
//! base profile (KITTI's unless `base` says otherwise), in TOML or JSON.
//! The built-in profiles other than KITTI are such files
//! (`src/kitti/profiles/`), so the format a user writes is the format the
//! tool ships. Every key is checked: an unknown key or a bad value is an
//! error naming it.

use std::path::Path;
use std::sync::LazyLock;

use serde::Deserialize;

use crate::kitti::label::ObjectClass;
use crate::kitti::profile::{
    CalibrationForm, ClassConvention, DatasetProfile, DifficultyRule, EvaluatedClass, ExtraField,
    LidarPointsRule, UnknownClasses, WrittenName,
};

/// The built-in profiles' files, by name, in the order `--help` lists them.
const BUILT_IN_FILES: [(&str, &str); 5] = [
    ("nuscenes", include_str!("profiles/nuscenes.toml")),
    ("waymo", include_str!("profiles/waymo.toml")),
    ("kitti360", include_str!("profiles/kitti360.toml")),
    ("rope3d", include_str!("profiles/rope3d.toml")),
    ("dair-v2x", include_str!("profiles/dair-v2x.toml")),
];

/// The names `--dataset` knows without a file.
pub const BUILT_IN_NAMES: [&str; 6] = [
    "kitti", "nuscenes", "waymo", "kitti360", "rope3d", "dair-v2x",
];

/// The largest profile file read: a vocabulary of a few hundred classes
/// is a few tens of kilobytes.
pub const MAX_PROFILE_BYTES: u64 = 1 << 20;

static BUILT_IN: LazyLock<Vec<DatasetProfile>> = LazyLock::new(|| {
    BUILT_IN_FILES
        .iter()
        .map(|(name, text)| {
            let p = parse_profile(text, Format::Toml)
                .unwrap_or_else(|e| panic!("built-in profile {name}: {e}"));
            assert_eq!(&p.name, name, "built-in profile file names itself");
            p
        })
        .collect()
});

/// The names `metrics` takes: eval's `MetricKind` names (kitti sits below
/// eval, so it lists them; a test in eval::config keeps the two equal).
pub const METRIC_NAMES: [&str; 4] = ["kitti", "nuscenes", "waymo-let", "rope3d"];

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Toml,
    Json,
}

impl DatasetProfile {
    /// A built-in profile by name.
    pub fn built_in(name: &str) -> Option<&'static DatasetProfile> {
        if name == "kitti" {
            return Some(DatasetProfile::kitti());
        }
        BUILT_IN.iter().find(|p| p.name == name)
    }

    /// Every built-in profile, KITTI's first.
    pub fn built_ins() -> Vec<&'static DatasetProfile> {
        BUILT_IN_NAMES
            .iter()
            .filter_map(|n| DatasetProfile::built_in(n))
            .collect()
    }

    /// `--dataset NAME|FILE`: a built-in profile's name, or a profile file
    /// (`.toml` or `.json`). A file's profile lives as long as the
    /// process (a command reads one; the Python package one per
    /// `Dataset`).
    pub fn resolve(spec: &str) -> anyhow::Result<&'static DatasetProfile> {
        if let Some(p) = DatasetProfile::built_in(spec) {
            return Ok(p);
        }
        let path = Path::new(spec);
        let looks_like_file = spec.contains(['/', '\\', '.']);
        if !looks_like_file && !path.exists() {
            anyhow::bail!(
                "--dataset {spec}: no such profile (built in: {}; or a profile file, .toml or .json)",
                BUILT_IN_NAMES.join(", ")
            );
        }
        let mut profile = read_profile_file(path)?;
        profile.source = Some(std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf()));
        Ok(Box::leak(Box::new(profile)))
    }
}

/// Reads a profile file; the format follows the extension (`.json` is
/// JSON, anything else TOML).
pub fn read_profile_file(path: &Path) -> anyhow::Result<DatasetProfile> {
    let shown = path.display();
    let meta = std::fs::metadata(path)
        .map_err(|e| anyhow::anyhow!("{shown}: cannot read the profile file: {e}"))?;
    if !meta.is_file() {
        anyhow::bail!("{shown}: the profile is not a file");
    }
    if meta.len() > MAX_PROFILE_BYTES {
        anyhow::bail!(
            "{shown}: profile file of {} bytes, more than the {MAX_PROFILE_BYTES} read",
            meta.len()
        );
    }
    let bytes = std::fs::read(path)
        .map_err(|e| anyhow::anyhow!("{shown}: cannot read the profile file: {e}"))?;
    let text = String::from_utf8(bytes)
        .map_err(|_| anyhow::anyhow!("{shown}: the profile file is not UTF-8 text"))?;
    let format = match path.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("json") => Format::Json,
        _ => Format::Toml,
    };
    parse_profile(&text, format).map_err(|e| anyhow::anyhow!("{shown}: {e}"))
}

/// A profile from a file's text; `Err` names the key at fault.
pub fn parse_profile(text: &str, format: Format) -> Result<DatasetProfile, String> {
    let file: ProfileFile = match format {
        Format::Toml => toml::from_str(text).map_err(|e| {
            // toml's message names the key and quotes the line.
            e.to_string().trim_end().to_string()
        })?,
        Format::Json => serde_json::from_str(text).map_err(|e| e.to_string())?,
    };
    file.into_profile()
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ProfileFile {
    name: String,
    description: Option<String>,
    /// The profile changed: a built-in name (not a file).
    base: Option<String>,
    layout: Option<LayoutFile>,
    labels: Option<LabelRulesFile>,
    /// Replaces the base's vocabulary when given.
    classes: Option<Vec<ClassFile>>,
    dont_care: Option<String>,
    evaluated: Option<Vec<EvaluatedFile>>,
    heatmap_classes: Option<Vec<String>>,
    difficulty: Option<DifficultyFile>,
    calibration: Option<CalibrationName>,
    image_size: Option<[u32; 2]>,
    /// The folder of per-frame ground planes (`denorm`), for roadside
    /// cameras.
    ground_dir: Option<String>,
    min_lidar_points: Option<LidarPointsFile>,
    metrics: Option<Vec<String>>,
    distance_ranges: Option<Vec<[f64; 2]>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LidarPointsFile {
    default: f64,
    #[serde(default)]
    by_class: std::collections::BTreeMap<String, f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LayoutFile {
    training_dir: Option<String>,
    imagesets_dir: Option<String>,
    label_dir: Option<String>,
    calib_dir: Option<String>,
    image_dir: Option<String>,
    text_ext: Option<String>,
    image_ext: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LabelRulesFile {
    ignore_case: Option<bool>,
    unknown_classes: Option<UnknownName>,
    extra_field: Option<ExtraName>,
    alpha_unknown: Option<f64>,
    wrap_angles: Option<bool>,
    truncation_states: Option<bool>,
    length_before_width: Option<bool>,
    two_d_only: Option<bool>,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "kebab-case")]
enum UnknownName {
    Error,
    Counted,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "kebab-case")]
enum ExtraName {
    Score,
    LidarPoints,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "kebab-case")]
enum CalibrationName {
    KittiObject,
    P2Only,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ClassFile {
    name: String,
    /// Other names the files write for it.
    #[serde(default)]
    written: Vec<String>,
    /// Default: the mean size of its KITTI class.
    mean_size: Option<[f64; 3]>,
    /// `#rrggbb`.
    colour: String,
    /// The KITTI class `normalize` writes (default: the name itself when
    /// it is one of KITTI's, else Misc).
    kitti: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct EvaluatedFile {
    class: String,
    iou: [f64; 2],
    neighbour: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct DifficultyFile {
    /// Per level (easy, moderate, hard): smallest 2D height in pixels,
    /// largest occlusion state, largest truncation.
    min_height: [f64; 3],
    max_occlusion: [i32; 3],
    max_truncation: [f64; 3],
}

fn colour(key: &str, text: &str) -> Result<[u8; 3], String> {
    let hex = text.strip_prefix('#').unwrap_or("");
    let bad = || format!("{key}: '{text}' is not a colour written #rrggbb");
    if hex.len() != 6 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(bad());
    }
    let byte = |i: usize| u8::from_str_radix(&hex[i..i + 2], 16).map_err(|_| bad());
    Ok([byte(0)?, byte(2)?, byte(4)?])
}

fn non_empty(key: &str, v: String) -> Result<String, String> {
    if v.is_empty() || v.contains(['/', '\\']) || v == "." || v == ".." {
        return Err(format!(
            "{key}: '{v}' is not a folder or extension name (empty, '.', '..' or with a slash)"
        ));
    }
    Ok(v)
}

impl ProfileFile {
    fn into_profile(self) -> Result<DatasetProfile, String> {
        if self.name.is_empty() || self.name.chars().any(char::is_whitespace) {
            return Err(format!(
                "name: '{}' is not a profile name (empty or with white space)",
                self.name
            ));
        }
        let base_name = self.base.as_deref().unwrap_or("kitti");
        let base = match base_name {
            "kitti" => DatasetProfile::kitti().clone(),
            other => BUILT_IN_FILES
                .iter()
                .find(|(n, _)| *n == other)
                .map(|(_, text)| parse_profile(text, Format::Toml))
                .transpose()?
                .ok_or_else(|| {
                    format!(
                        "base: '{other}' is not a built-in profile ({})",
                        BUILT_IN_NAMES.join(", ")
                    )
                })?,
        };
        let mut p = base;
        p.name = self.name;
        p.source = None;
        if let Some(d) = self.description {
            p.description = d;
        }
        if let Some(l) = self.layout {
            let set = |slot: &mut String, key: &str, v: Option<String>| -> Result<(), String> {
                if let Some(v) = v {
                    *slot = non_empty(key, v)?;
                }
                Ok(())
            };
            set(
                &mut p.layout.training_dir,
                "layout.training_dir",
                l.training_dir,
            )?;
            set(
                &mut p.layout.imagesets_dir,
                "layout.imagesets_dir",
                l.imagesets_dir,
            )?;
            set(&mut p.layout.label_dir, "layout.label_dir", l.label_dir)?;
            set(&mut p.layout.calib_dir, "layout.calib_dir", l.calib_dir)?;
            set(&mut p.layout.image_dir, "layout.image_dir", l.image_dir)?;
            set(&mut p.layout.text_ext, "layout.text_ext", l.text_ext)?;
            set(&mut p.layout.image_ext, "layout.image_ext", l.image_ext)?;
            let ext = p.layout.image_ext.to_ascii_lowercase();
            if !matches!(ext.as_str(), "png" | "jpg" | "jpeg") {
                return Err(format!(
                    "layout.image_ext: '{}' is not an image kind kitti-prep reads (png, jpg, jpeg)",
                    p.layout.image_ext
                ));
            }
        }
        if let Some(r) = self.labels {
            let rules = &mut p.labels;
            if let Some(v) = r.ignore_case {
                rules.ignore_case = v;
            }
            if let Some(v) = r.unknown_classes {
                rules.unknown_classes = match v {
                    UnknownName::Error => UnknownClasses::Error,
                    UnknownName::Counted => UnknownClasses::Counted,
                };
            }
            if let Some(v) = r.extra_field {
                rules.extra_field = match v {
                    ExtraName::Score => ExtraField::Score,
                    ExtraName::LidarPoints => ExtraField::LidarPoints,
                };
            }
            if let Some(v) = r.alpha_unknown {
                if !v.is_finite() || v.abs() <= std::f64::consts::PI + 0.01 {
                    return Err(format!(
                        "labels.alpha_unknown: {v} is a real angle; the mark of a missing alpha lies outside [-pi, pi] (the exports write -10)"
                    ));
                }
                rules.alpha_unknown = Some(v);
            }
            if let Some(v) = r.wrap_angles {
                rules.wrap_angles = v;
            }
            if let Some(v) = r.truncation_states {
                rules.truncation_states = v;
            }
            if let Some(v) = r.length_before_width {
                rules.length_before_width = v;
            }
            if let Some(v) = r.two_d_only {
                rules.two_d_only = v;
            }
        }
        if let Some(classes) = self.classes {
            if classes.is_empty() {
                return Err("classes: the vocabulary is empty".into());
            }
            let mut vocabulary = Vec::with_capacity(classes.len());
            let mut written = Vec::new();
            for (i, c) in classes.into_iter().enumerate() {
                let key = format!("classes[{i}]");
                let class = ObjectClass::intern(&c.name).map_err(|e| format!("{key}.name: {e}"))?;
                if vocabulary
                    .iter()
                    .any(|v: &ClassConvention| v.class == class)
                {
                    return Err(format!("{key}.name: '{}' is named twice", c.name));
                }
                let kitti = match c.kitti.as_deref() {
                    Some(k) => ObjectClass::KITTI
                        .iter()
                        .find(|kc| kc.name() == k)
                        .copied()
                        .ok_or_else(|| format!("{key}.kitti: '{k}' is not a KITTI class"))?,
                    None if class.rank() < ObjectClass::KITTI.len() as u32 => class,
                    None => ObjectClass::MISC,
                };
                let mean_size = match c.mean_size {
                    Some(m) if m.iter().any(|v| !v.is_finite() || *v <= 0.0) => {
                        return Err(format!(
                            "{key}.mean_size: {m:?} is not three positive sizes [h, w, l] in metres"
                        ))
                    }
                    Some(m) => m,
                    None => DatasetProfile::kitti()
                        .mean_size(kitti)
                        .expect("every KITTI class has a mean size"),
                };
                vocabulary.push(ClassConvention {
                    class,
                    kitti,
                    mean_size,
                    colour: colour(&format!("{key}.colour"), &c.colour)?,
                });
                for w in c.written {
                    if w.is_empty() || w.chars().any(char::is_whitespace) {
                        return Err(format!(
                            "{key}.written: '{w}' is not a class name a label file can hold"
                        ));
                    }
                    written.push(WrittenName { written: w, class });
                }
            }
            p.classes = vocabulary;
            p.written_names = written;
            // The base's don't-care class and evaluated classes must come
            // from the new vocabulary.
            if p.dont_care.is_some_and(|d| p.class(d).is_none()) {
                p.dont_care = None;
            }
            p.evaluated
                .retain(|e| p.classes.iter().any(|c| c.class == e.class));
        }
        let in_vocabulary = |key: &str, name: &str, p: &DatasetProfile| {
            p.class_named(name).ok_or_else(|| {
                format!(
                    "{key}: '{name}' is not a class of the profile ({})",
                    p.class_names().join(", ")
                )
            })
        };
        if let Some(d) = self.dont_care {
            p.dont_care = if d.is_empty() {
                None
            } else {
                Some(in_vocabulary("dont_care", &d, &p)?)
            };
        }
        if let Some(evaluated) = self.evaluated {
            let mut out = Vec::with_capacity(evaluated.len());
            for (i, e) in evaluated.into_iter().enumerate() {
                let key = format!("evaluated[{i}]");
                let class = in_vocabulary(&format!("{key}.class"), &e.class, &p)?;
                if e.iou.iter().any(|v| !(*v > 0.0 && *v <= 1.0)) {
                    return Err(format!("{key}.iou: {:?} is not two IoUs in (0, 1]", e.iou));
                }
                let neighbour = e
                    .neighbour
                    .map(|n| in_vocabulary(&format!("{key}.neighbour"), &n, &p))
                    .transpose()?;
                out.push(EvaluatedClass {
                    class,
                    neighbour,
                    ious: e.iou,
                });
            }
            p.evaluated = out;
        }
        if p.evaluated.is_empty() {
            return Err("evaluated: the profile evaluates no class".into());
        }
        match self.heatmap_classes {
            Some(names) => {
                p.heatmap_classes = names
                    .iter()
                    .enumerate()
                    .map(|(i, n)| in_vocabulary(&format!("heatmap_classes[{i}]"), n, &p))
                    .collect::<Result<_, _>>()?;
                if p.heatmap_classes.is_empty() {
                    return Err("heatmap_classes: no class given".into());
                }
            }
            None => {
                let vocabulary: Vec<ObjectClass> = p.classes.iter().map(|c| c.class).collect();
                p.heatmap_classes.retain(|c| vocabulary.contains(c));
                if p.heatmap_classes.is_empty() {
                    p.heatmap_classes = p.evaluated_classes();
                }
            }
        }
        if let Some(d) = self.difficulty {
            let mut levels = [(0.0, 0, 0.0); 3];
            for (i, level) in levels.iter_mut().enumerate() {
                let (h, o, t) = (d.min_height[i], d.max_occlusion[i], d.max_truncation[i]);
                if !(h.is_finite() && h >= 0.0 && (0..=3).contains(&o) && (0.0..=2.0).contains(&t))
                {
                    return Err(format!(
                        "difficulty: level {i} ({h}, {o}, {t}) needs a height >= 0, an occlusion 0..=3 and a truncation in [0, 2] (a fraction, or a state 0..=2)"
                    ));
                }
                *level = (h, o, t);
            }
            p.difficulty = DifficultyRule { levels };
        }
        if let Some(c) = self.calibration {
            p.calibration = match c {
                CalibrationName::KittiObject => CalibrationForm::KittiObject,
                CalibrationName::P2Only => CalibrationForm::P2Only,
            };
        }
        if let Some([w, h]) = self.image_size {
            let max = crate::limits::MAX_RESOLUTION;
            if w == 0 || h == 0 || u64::from(w) > max || u64::from(h) > max {
                return Err(format!(
                    "image_size: [{w}, {h}] is not a size of 1..={max} pixels a side"
                ));
            }
            p.default_image_size = (w, h);
        }
        if let Some(m) = self.min_lidar_points {
            let check = |key: &str, v: f64| {
                if v.is_finite() && v >= 0.0 {
                    Ok(v)
                } else {
                    Err(format!("{key}: {v} is not a count of points"))
                }
            };
            let mut by_class = Vec::new();
            for (name, v) in m.by_class {
                let key = format!("min_lidar_points.by_class.{name}");
                let class = in_vocabulary(&key, &name, &p)?;
                by_class.push((class, check(&key, v)?));
            }
            p.min_lidar_points = Some(LidarPointsRule {
                default: check("min_lidar_points.default", m.default)?,
                by_class,
            });
        }
        if let Some(metrics) = self.metrics {
            if metrics.is_empty() {
                return Err("metrics: no metric given".into());
            }
            if let Some(m) = metrics.iter().find(|m| !METRIC_NAMES.contains(&m.as_str())) {
                return Err(format!(
                    "metrics: '{m}' is not a metric of eval ({})",
                    METRIC_NAMES.join(", ")
                ));
            }
            p.metrics = metrics;
        }
        if let Some(g) = self.ground_dir {
            p.ground_dir = if g.is_empty() {
                None
            } else {
                Some(non_empty("ground_dir", g)?)
            };
        }
        if let Some(ranges) = self.distance_ranges {
            p.distance_ranges = ranges
                .into_iter()
                .map(|[lo, hi]| {
                    if lo.is_finite() && hi > lo && lo >= 0.0 {
                        Ok((lo, hi))
                    } else {
                        Err(format!(
                            "distance_ranges: [{lo}, {hi}] is not a range 0 <= lo < hi"
                        ))
                    }
                })
                .collect::<Result<_, _>>()?;
        }
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_built_in_profile_reads_and_names_itself() {
        let names: Vec<&str> = DatasetProfile::built_ins()
            .iter()
            .map(|p| p.name.as_str())
            .collect();
        assert_eq!(names, BUILT_IN_NAMES);
        for p in DatasetProfile::built_ins() {
            assert!(!p.evaluated.is_empty(), "{}", p.name);
            for e in &p.evaluated {
                assert!(p.class(e.class).is_some(), "{}: {}", p.name, e.class);
            }
        }
    }

    #[test]
    fn an_unknown_key_is_an_error_naming_it() {
        let e = parse_profile("name = \"x\"\n[labels]\nalpha_unkown = -10\n", Format::Toml)
            .unwrap_err();
        assert!(e.contains("alpha_unkown"), "{e}");
        let e = parse_profile(r#"{"name": "x", "layuot": {}}"#, Format::Json).unwrap_err();
        assert!(e.contains("layuot"), "{e}");
    }

    #[test]
    fn a_bad_value_is_an_error_naming_its_key() {
        let cases = [
            ("name = \"x\"\nimage_size = [0, 720]\n", "image_size"),
            ("name = \"x\"\n[layout]\nimage_ext = \"bmp\"\n", "layout.image_ext"),
            ("name = \"x\"\n[labels]\nalpha_unknown = 1.0\n", "labels.alpha_unknown"),
            (
                "name = \"x\"\n[[classes]]\nname = \"Bus\"\nmean_size = [3, 2.5, -1]\ncolour = \"#102030\"\n",
                "classes[0].mean_size",
            ),
            (
                "name = \"x\"\n[[classes]]\nname = \"Bus\"\nmean_size = [3, 2.5, 11]\ncolour = \"red\"\n",
                "classes[0].colour",
            ),
            (
                "name = \"x\"\n[[evaluated]]\nclass = \"Bus\"\niou = [0.7, 0.5]\n",
                "evaluated[0].class",
            ),
            ("name = \"x\"\nbase = \"coco\"\n", "base"),
            ("name = \"x\"\n[labels]\nextra_field = \"points\"\n", "extra_field"),
        ];
        for (text, key) in cases {
            let e = parse_profile(text, Format::Toml).unwrap_err();
            assert!(e.contains(key), "{text}: {e}");
        }
    }

    #[test]
    fn a_file_changes_only_what_it_names() {
        let p = parse_profile(
            "name = \"cam\"\nimage_size = [1280, 720]\n[layout]\nimage_ext = \"jpg\"\n",
            Format::Toml,
        )
        .unwrap();
        let k = DatasetProfile::kitti();
        assert_eq!(p.default_image_size, (1280, 720));
        assert_eq!(p.layout.image_ext, "jpg");
        assert_eq!(p.layout.label_dir, k.layout.label_dir);
        assert_eq!(p.classes, k.classes);
        assert_eq!(p.evaluated, k.evaluated);
        assert_eq!(p.labels, k.labels);
    }

    #[test]
    fn own_classes_replace_the_vocabulary_and_map_onto_kitti() {
        let p = parse_profile(
            r##"
name = "depot"
[[classes]]
name = "Forklift"
written = ["forklift"]
mean_size = [2.1, 1.2, 2.5]
colour = "#ff8800"
[[classes]]
name = "Pedestrian"
mean_size = [1.7, 0.6, 0.8]
colour = "#d62728"
[[evaluated]]
class = "Forklift"
iou = [0.5, 0.25]
"##,
            Format::Toml,
        )
        .unwrap();
        let forklift = ObjectClass::from_name("Forklift").unwrap();
        assert_eq!(p.class_of_written("forklift"), Some(forklift));
        assert_eq!(p.class_of_written("Car"), None);
        assert_eq!(p.class(forklift).unwrap().kitti, ObjectClass::MISC);
        assert_eq!(
            p.class(ObjectClass::PEDESTRIAN).unwrap().kitti,
            ObjectClass::PEDESTRIAN
        );
        assert_eq!(p.dont_care, None);
        assert_eq!(p.evaluated_classes(), [forklift]);
    }

    #[test]
    fn resolve_names_the_built_ins_when_a_name_is_unknown() {
        let e = DatasetProfile::resolve("nuscene").unwrap_err().to_string();
        assert!(e.contains("nuscenes") && e.contains("dair-v2x"), "{e}");
        assert!(DatasetProfile::resolve("kitti").unwrap().is_kitti());
    }
}
