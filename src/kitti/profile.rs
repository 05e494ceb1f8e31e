//! A dataset's conventions in one value: [`DatasetProfile`].
//!
//! Everything that differs between datasets written in the KITTI format
//! lives here and nowhere else: the folder layout and file extensions, the
//! frame-id rule, the class vocabulary (an open set of [`ObjectClass`]
//! names) with each class's mean size and colour, which classes are
//! evaluated and at which IoU thresholds, the difficulty rule and the
//! calibration form. Commands, the trainer and the Python package take
//! these from a profile; [`DatasetProfile::kitti`] is KITTI's and the
//! default. Other datasets exported in the KITTI format are built in as
//! profile files (`src/kitti/profiles/*.toml`, the same format a user
//! writes: [`DatasetProfile::resolve`], docs/datasets.md), each a set of
//! changes to KITTI's.
//!
//! Sources of KITTI's values: the devkit's `evaluate_object.cpp` (classes,
//! IoU thresholds 0.7 / 0.5 / 0.5, the neighbour classes Van and
//! Person_sitting, the difficulty limits `MIN_HEIGHT`, `MAX_OCCLUSION`,
//! `MAX_TRUNCATION`), its `readme.txt` (folders and the label format) and
//! MonoDLE's `lib/datasets/kitti/kitti_dataset.py` (the mean sizes);
//! docs/conventions.md cites them.

use std::sync::LazyLock;

use crate::kitti::label::ObjectClass;

/// Where a dataset keeps its files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Layout {
    /// The split folder a root may hold (`training`).
    pub training_dir: String,
    /// The folder of split files (`ImageSets`), beside or above the data.
    pub imagesets_dir: String,
    pub label_dir: String,
    pub calib_dir: String,
    pub image_dir: String,
    /// Extension of label and calibration files (`txt`).
    pub text_ext: String,
    /// Extension of images (`png`).
    pub image_ext: String,
}

/// What a frame id may be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameIdRule {
    /// Any plain file stem ([`crate::kitti::dataset::check_frame_id`]):
    /// KITTI's are six digits, but other exports use other stems.
    FileStem,
}

/// How a dataset's calibration files are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CalibrationForm {
    /// KITTI object calibs: `P0`..`P3` (3x4), `R0_rect` (3x3),
    /// `Tr_velo_to_cam` and `Tr_imu_to_velo` (3x4); the camera is P2.
    /// Only P2 is required; a key outside these is an error.
    KittiObject,
    /// The camera's `P2` is all the files need hold (Rope3D writes only
    /// it); keys outside KITTI's are kept and ignored, not errors.
    P2Only,
}

/// One class of the vocabulary and what goes with it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClassConvention {
    pub class: ObjectClass,
    /// The KITTI class `normalize` writes it as (itself for KITTI's).
    pub kitti: ObjectClass,
    /// Mean size `[h, w, l]` in metres, the base of the size residuals.
    pub mean_size: [f64; 3],
    /// Colour (RGB) where a drawing tells classes apart.
    pub colour: [u8; 3],
}

/// A class the benchmark evaluates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvaluatedClass {
    pub class: ObjectClass,
    /// Ground truth of this class is ignored rather than missed (the
    /// devkit's Van for Car, Person_sitting for Pedestrian).
    pub neighbour: Option<ObjectClass>,
    /// The official IoU threshold, then the loose one papers also report.
    pub ious: [f64; 2],
}

/// The difficulty levels: per level (easy, moderate, hard) the smallest 2D
/// height in pixels, the largest occlusion state and the largest
/// truncation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DifficultyRule {
    pub levels: [(f64, i32, f64); 3],
}

impl DifficultyRule {
    /// The smallest 2D height any level evaluates: a box lower than this
    /// is never evaluated (the result-file checks' `small_box`).
    pub fn smallest_height(&self) -> f64 {
        self.levels
            .iter()
            .map(|l| l.0)
            .fold(f64::INFINITY, f64::min)
    }
}

/// A class name as a dataset's files write it and the vocabulary's class
/// it is read as (nuScenes' `car` is read as `Car`).
#[derive(Debug, Clone, PartialEq)]
pub struct WrittenName {
    pub written: String,
    pub class: ObjectClass,
}

pub use crate::kitti::label::{ExtraField, LabelRules, UnknownClasses, KITTI_LABEL_RULES};

/// The fewest lidar points an object needs for regression targets.
#[derive(Debug, Clone, PartialEq)]
pub struct LidarPointsRule {
    pub default: f64,
    pub by_class: Vec<(ObjectClass, f64)>,
}

impl LidarPointsRule {
    /// Whether an object of `class` with `points` lidar points is too
    /// sparse for regression (`points <= min`, DEVIANT's test).
    pub fn too_few(&self, class: Option<ObjectClass>, points: f64) -> bool {
        let min = class
            .and_then(|c| self.by_class.iter().find(|(k, _)| *k == c))
            .map_or(self.default, |(_, m)| *m);
        points <= min
    }
}

/// A dataset's conventions.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetProfile {
    pub name: String,
    /// The file the profile was read from (`--dataset FILE`), absolute;
    /// `None` for a built-in one.
    pub source: Option<std::path::PathBuf>,
    /// One line on where the profile comes from (its converter).
    pub description: String,
    pub layout: Layout,
    pub frame_ids: FrameIdRule,
    /// The class vocabulary, in order.
    pub classes: Vec<ClassConvention>,
    /// Names the files write for the vocabulary's classes, beyond the
    /// classes' own names.
    pub written_names: Vec<WrittenName>,
    pub labels: LabelRules,
    /// The class that marks regions to ignore, not objects (KITTI's
    /// DontCare).
    pub dont_care: Option<ObjectClass>,
    /// The evaluated classes, in report order.
    pub evaluated: Vec<EvaluatedClass>,
    /// The heatmap channels `targets` encodes by default, in channel
    /// order (KITTI: MonoDLE's Pedestrian, Car, Cyclist).
    pub heatmap_classes: Vec<ObjectClass>,
    pub difficulty: DifficultyRule,
    pub calibration: CalibrationForm,
    /// The size of a frame whose image cannot be read and that no size
    /// table or `--image-size` names.
    pub default_image_size: (u32, u32),
    /// Objects with at most this many lidar points (the 16th field of a
    /// `lidar-points` profile) get heatmap targets only, no regression
    /// slot, as DEVIANT's Waymo loader trains them: per class, then the
    /// default. `None`: no such rule.
    pub min_lidar_points: Option<LidarPointsRule>,
    /// The folder (beside `label_2/`) of per-frame ground planes, one
    /// `a b c d` line each (`denorm/`, roadside cameras): boxes stand on
    /// that plane, not on the camera's x-z plane.
    pub ground_dir: Option<String>,
    /// The benchmarks' metrics `eval` computes by default (`--metric`
    /// names: `kitti`, `nuscenes`).
    pub metrics: Vec<String>,
    /// The distance ranges (metres, `(lo, hi]` in depth z, as `--depth-ranges`) the benchmark reports
    /// besides the overall figures: `eval`'s default `--depth-ranges`.
    pub distance_ranges: Vec<(f64, f64)>,
}

/// The size used for a frame with no image, no table row and no
/// `--image-size` under KITTI's profile: the most common KITTI size
/// (recording day 2011_09_26).
pub const DEFAULT_IMAGE_SIZE: (u32, u32) = (1242, 375);

/// KITTI's difficulty limits, from the devkit's `MIN_HEIGHT = {40, 25,
/// 25}`, `MAX_OCCLUSION = {0, 1, 2}`, `MAX_TRUNCATION = {0.15, 0.3, 0.5}`.
pub const KITTI_DIFFICULTY: DifficultyRule = DifficultyRule {
    levels: [(40.0, 0, 0.15), (25.0, 1, 0.3), (25.0, 2, 0.5)],
};

/// The KITTI profile's evaluated classes as a `--classes` value: the
/// flags' default (clap needs a string; a test checks it is the profile's
/// list).
pub const KITTI_EVALUATED_NAMES: &str = "Car,Pedestrian,Cyclist";

static KITTI: LazyLock<DatasetProfile> = LazyLock::new(|| {
    let c = |class: ObjectClass, mean_size: [f64; 3], colour: [u8; 3]| ClassConvention {
        class,
        kitti: class,
        mean_size,
        colour,
    };
    // MonoDLE's mean sizes (its Car length 3.526 m is a typo of GUPNet's
    // 3.883 m: `targets --mean-size gupnet` has the latter). Misc and
    // DontCare share MonoDLE's last row.
    let misc = [1.92320313, 1.54298177, 3.64300781];
    DatasetProfile {
        name: "kitti".into(),
        source: None,
        description: "the KITTI 3D object benchmark (the devkit's readme and evaluate_object.cpp)"
            .into(),
        layout: Layout {
            training_dir: "training".into(),
            imagesets_dir: "ImageSets".into(),
            label_dir: "label_2".into(),
            calib_dir: "calib".into(),
            image_dir: "image_2".into(),
            text_ext: "txt".into(),
            image_ext: "png".into(),
        },
        frame_ids: FrameIdRule::FileStem,
        classes: vec![
            c(
                ObjectClass::CAR,
                [1.52563191462, 1.62856739989, 3.52588311640418],
                [0x1f, 0x77, 0xb4],
            ),
            c(
                ObjectClass::VAN,
                [2.20532825, 1.9007158, 5.06763659],
                [0x17, 0xbe, 0xcf],
            ),
            c(
                ObjectClass::TRUCK,
                [3.2520595, 2.58549199, 10.13586957],
                [0x8c, 0x56, 0x4b],
            ),
            c(
                ObjectClass::PEDESTRIAN,
                [1.76255119, 0.66068622, 0.84422524],
                [0xd6, 0x27, 0x28],
            ),
            c(
                ObjectClass::PERSON_SITTING,
                [1.27450867, 0.5983815, 0.80057803],
                [0xe3, 0x77, 0xc2],
            ),
            c(
                ObjectClass::CYCLIST,
                [1.73698127, 0.59706367, 1.76282397],
                [0x2c, 0xa0, 0x2c],
            ),
            c(
                ObjectClass::TRAM,
                [3.53079012, 2.53246914, 16.17150617],
                [0x94, 0x67, 0xbd],
            ),
            c(ObjectClass::MISC, misc, [0x7f, 0x7f, 0x7f]),
            c(ObjectClass::DONT_CARE, misc, [0xbc, 0xbd, 0x22]),
        ],
        written_names: Vec::new(),
        labels: KITTI_LABEL_RULES,
        dont_care: Some(ObjectClass::DONT_CARE),
        evaluated: vec![
            EvaluatedClass {
                class: ObjectClass::CAR,
                neighbour: Some(ObjectClass::VAN),
                ious: [0.7, 0.5],
            },
            EvaluatedClass {
                class: ObjectClass::PEDESTRIAN,
                neighbour: Some(ObjectClass::PERSON_SITTING),
                ious: [0.5, 0.25],
            },
            EvaluatedClass {
                class: ObjectClass::CYCLIST,
                neighbour: None,
                ious: [0.5, 0.25],
            },
        ],
        heatmap_classes: vec![
            ObjectClass::PEDESTRIAN,
            ObjectClass::CAR,
            ObjectClass::CYCLIST,
        ],
        difficulty: KITTI_DIFFICULTY,
        calibration: CalibrationForm::KittiObject,
        default_image_size: DEFAULT_IMAGE_SIZE,
        min_lidar_points: None,
        ground_dir: None,
        metrics: vec!["kitti".into()],
        distance_ranges: Vec::new(),
    }
});

impl DatasetProfile {
    /// The KITTI 3D object benchmark's conventions (the default).
    pub fn kitti() -> &'static DatasetProfile {
        &KITTI
    }

    /// The evaluated classes, in report order.
    pub fn evaluated_classes(&self) -> Vec<ObjectClass> {
        self.evaluated.iter().map(|e| e.class).collect()
    }

    /// Whether `class` is one the benchmark evaluates.
    pub fn evaluates(&self, class: ObjectClass) -> bool {
        self.evaluated.iter().any(|e| e.class == class)
    }

    /// The class's conventions, `None` outside the vocabulary.
    pub fn class(&self, class: ObjectClass) -> Option<&ClassConvention> {
        self.classes.iter().find(|c| c.class == class)
    }

    /// The class a label line's type is read as under the profile's rules:
    /// a vocabulary name or a written name, ignoring case where the
    /// profile says so.
    pub fn class_of_written(&self, name: &str) -> Option<ObjectClass> {
        let same = |a: &str| {
            if self.labels.ignore_case {
                a.eq_ignore_ascii_case(name)
            } else {
                a == name
            }
        };
        self.classes
            .iter()
            .map(|c| c.class)
            .find(|c| same(c.name()))
            .or_else(|| {
                self.written_names
                    .iter()
                    .find(|w| same(&w.written))
                    .map(|w| w.class)
            })
    }

    /// `Err` naming the first of `classes` outside the vocabulary, and the
    /// vocabulary: the one check of every `--classes` value.
    pub fn check_classes(&self, classes: &[ObjectClass]) -> Result<(), String> {
        match classes.iter().find(|c| self.class(**c).is_none()) {
            Some(c) => Err(format!(
                "--classes: '{c}' is not a class of profile {} ({})",
                self.name,
                self.class_names().join(", ")
            )),
            None => Ok(()),
        }
    }

    /// The vocabulary's names, for messages.
    pub fn class_names(&self) -> Vec<&'static str> {
        self.classes.iter().map(|c| c.class.name()).collect()
    }

    /// The vocabulary's class of a name as written, case-sensitive.
    pub fn class_named(&self, name: &str) -> Option<ObjectClass> {
        self.classes
            .iter()
            .map(|c| c.class)
            .find(|c| c.name() == name)
    }

    /// The vocabulary's class of a name in any case, as the KITTI devkit
    /// reads names (`strcasecmp`).
    pub fn class_named_ignoring_case(&self, name: &str) -> Option<ObjectClass> {
        self.classes
            .iter()
            .map(|c| c.class)
            .find(|c| c.name().eq_ignore_ascii_case(name))
            .or_else(|| {
                self.written_names
                    .iter()
                    .find(|w| w.written.eq_ignore_ascii_case(name))
                    .map(|w| w.class)
            })
    }

    /// The classes that are objects (the vocabulary without the
    /// don't-care class), in order: the values of `--classes`.
    pub fn object_classes(&self) -> Vec<ObjectClass> {
        self.classes
            .iter()
            .map(|c| c.class)
            .filter(|c| Some(*c) != self.dont_care)
            .collect()
    }

    /// The evaluated class's conventions.
    pub fn evaluated_class(&self, class: ObjectClass) -> Option<&EvaluatedClass> {
        self.evaluated.iter().find(|e| e.class == class)
    }

    /// Whether this is KITTI's own profile (outputs whose form only KITTI
    /// defines, such as `submit`'s archive, need it).
    pub fn is_kitti(&self) -> bool {
        self.name == "kitti" && self.source.is_none()
    }

    /// How a run's record names the profile, so it can be read again: a
    /// built-in name, the file's path, `None` for KITTI's (records of
    /// KITTI runs stay as they were).
    pub fn spec(&self) -> Option<String> {
        match &self.source {
            Some(path) => Some(path.display().to_string()),
            None if self.is_kitti() => None,
            None => Some(self.name.clone()),
        }
    }

    /// Mean size `[h, w, l]` of a class; `None` outside the vocabulary.
    pub fn mean_size(&self, class: ObjectClass) -> Option<[f64; 3]> {
        self.class(class).map(|c| c.mean_size)
    }
}

impl crate::kitti::label::LabelDialect for DatasetProfile {
    fn dialect_name(&self) -> &str {
        &self.name
    }
    fn is_kitti_dialect(&self) -> bool {
        self.is_kitti()
    }
    fn class_of_written(&self, name: &str) -> Option<ObjectClass> {
        DatasetProfile::class_of_written(self, name)
    }
    fn vocabulary(&self) -> Vec<&'static str> {
        self.class_names()
    }
    fn dont_care_class(&self) -> Option<ObjectClass> {
        self.dont_care
    }
    fn label_rules(&self) -> &LabelRules {
        &self.labels
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kitti_vocabulary_is_the_nine_classes_in_the_devkits_order() {
        let p = DatasetProfile::kitti();
        let names: Vec<&str> = p.classes.iter().map(|c| c.class.name()).collect();
        assert_eq!(
            names,
            [
                "Car",
                "Van",
                "Truck",
                "Pedestrian",
                "Person_sitting",
                "Cyclist",
                "Tram",
                "Misc",
                "DontCare"
            ]
        );
        assert_eq!(
            p.classes.iter().map(|c| c.class).collect::<Vec<_>>(),
            ObjectClass::KITTI.to_vec()
        );
        assert_eq!(
            p.evaluated_classes(),
            [
                ObjectClass::CAR,
                ObjectClass::PEDESTRIAN,
                ObjectClass::CYCLIST
            ]
        );
        assert_eq!(p.evaluated[0].ious, [0.7, 0.5]);
        assert!(!p.evaluates(ObjectClass::VAN));
        assert_eq!(p.difficulty.smallest_height(), 25.0);
        assert_eq!(p.class_named_ignoring_case("car"), Some(ObjectClass::CAR));
        assert_eq!(p.class_named("car"), None);
    }

    #[test]
    fn the_vocabulary_is_open() {
        let bus = ObjectClass::intern("Bus").unwrap();
        assert_eq!(bus.name(), "Bus");
        assert_eq!(ObjectClass::intern("Bus").unwrap(), bus);
        assert_eq!(ObjectClass::from_name("Bus"), Some(bus));
        assert!(bus > ObjectClass::DONT_CARE);
        assert_eq!(ObjectClass::intern("Car").unwrap(), ObjectClass::CAR);
        assert!(ObjectClass::intern("two words").is_err());
        assert!(ObjectClass::intern("").is_err());
        assert!(DatasetProfile::kitti().class(bus).is_none());
    }
}
