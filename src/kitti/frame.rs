//! Reading one frame (label, calib, image size) with every problem located,
//! shared by the subcommands, the trainer and the Python package. One frame's failure never stops the others.

use crate::geometry::ground::{parse_denorm, GroundPlane};
use crate::kitti::calib::parse_calib_as;
use crate::kitti::checks::object_errors;
use crate::kitti::label::{parse_labels_as, ScoreField};
use crate::kitti::{Calib, Dataset, ImageSizeSource, ImageSizes, LabelFile, Split};
use crate::problem::{Problem, Severity};

#[derive(Debug)]
pub struct LoadedFrame {
    pub id: String,
    pub labels: Option<LabelFile>,
    pub calib: Option<Calib>,
    pub size: Option<((u32, u32), ImageSizeSource)>,
    pub problems: Vec<Problem>,
}

/// The parts of a frame that was read without errors.
#[derive(Debug, Clone, Copy)]
pub struct FrameParts<'a> {
    pub labels: &'a LabelFile,
    pub calib: &'a Calib,
    pub size: (u32, u32),
    pub size_source: ImageSizeSource,
}

impl FrameParts<'_> {
    /// The errors of the objects that no command may use (DontCare lines
    /// aside), placed in the label file: the same rule as `validate`'s
    /// errors ([`object_errors`]).
    pub fn invalid_objects(&self, ds: &Dataset, id: &str) -> Vec<Problem> {
        let path = ds.label_path(id);
        self.labels
            .objects()
            .filter(|(_, l)| !l.is_dontcare())
            .flat_map(|(line, l)| object_errors(l, line, self.size))
            .map(|p| p.in_file(&path, Some(id)))
            .collect()
    }
}

impl LoadedFrame {
    pub fn has_errors(&self) -> bool {
        self.problems.iter().any(|p| p.severity == Severity::Error)
    }

    /// The error-level problems of the frame.
    pub fn errors(&self) -> Vec<Problem> {
        self.problems
            .iter()
            .filter(|p| p.severity == Severity::Error)
            .cloned()
            .collect()
    }

    /// Labels, calib and image size, or the errors that keep a command from
    /// using the frame: one place decides what a usable frame is.
    pub fn parts(&self) -> Result<FrameParts<'_>, Vec<Problem>> {
        match (&self.labels, &self.calib, self.size, self.has_errors()) {
            (Some(labels), Some(calib), Some((size, size_source)), false) => Ok(FrameParts {
                labels,
                calib,
                size,
                size_source,
            }),
            _ => Err(self.errors()),
        }
    }
}

/// Everything a command reads of a dataset: its three folders, the split
/// file and the size table (`size_table`, `--image-sizes`), for
/// [`refuse_overlap`](crate::io::refuse_overlap).
pub fn dataset_inputs(
    ds: &Dataset,
    split: &Split,
    size_table: Option<&std::path::Path>,
) -> Vec<std::path::PathBuf> {
    let mut inputs = vec![
        ds.label_dir.clone(),
        ds.calib_dir.clone(),
        ds.image_dir.clone(),
    ];
    inputs.extend(split.file.clone());
    inputs.extend(size_table.map(std::path::Path::to_path_buf));
    inputs
}

/// Reads and parses the label, calib and image size of frame `id`; under a
/// profile with ground planes, in the frame's levelled camera frame
/// ([`level_frame`]).
pub fn load_frame(ds: &Dataset, id: &str, sizes: &ImageSizes) -> LoadedFrame {
    load_frame_as(ds, id, sizes, Levelling::Levelled)
}

/// Whether [`load_frame_as`] takes a roadside frame into its levelled
/// camera frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Levelling {
    /// What every command reads (the boxes stand on the plane).
    Levelled,
    /// The files' own camera frame (`normalize` writes it back as read).
    AsWritten,
}

/// [`load_frame`], levelled or as written.
pub fn load_frame_as(
    ds: &Dataset,
    id: &str,
    sizes: &ImageSizes,
    levelling: Levelling,
) -> LoadedFrame {
    let mut problems = Vec::new();
    let label_path = ds.label_path(id);
    let labels = match crate::io::read_small(&label_path) {
        Ok(bytes) => {
            let f = parse_labels_as(bytes, ScoreField::Optional, ds.profile);
            problems.extend(
                f.problems
                    .iter()
                    .cloned()
                    .map(|p| p.in_file(&label_path, Some(id))),
            );
            Some(f)
        }
        Err(e) => {
            problems.push(located(
                Severity::Error,
                "missing_file",
                &label_path,
                id,
                io_message("label file", &e),
            ));
            None
        }
    };
    let calib_path = ds.calib_path(id);
    let calib = match crate::io::read_small(&calib_path) {
        Ok(bytes) => {
            let (c, ps) = parse_calib_as(&bytes, ds.profile.calibration);
            problems.extend(ps.into_iter().map(|p| p.in_file(&calib_path, Some(id))));
            c
        }
        Err(e) => {
            problems.push(located(
                Severity::Error,
                "missing_file",
                &calib_path,
                id,
                io_message("calib file", &e),
            ));
            None
        }
    };
    // Roadside profiles: the frame taken into its ground plane's levelled
    // camera frame, where every box stands level (geometry::ground).
    let mut labels = labels;
    let mut calib = calib;
    if let Some(path) = ds.ground_path(id) {
        match read_ground(&path) {
            Ok(plane) => {
                if let (Some(l), Some(c), Levelling::Levelled) =
                    (labels.as_mut(), calib.as_mut(), levelling)
                {
                    level_frame(l, c, &plane);
                }
            }
            Err(msg) => problems.push(located(Severity::Error, "ground_plane", &path, id, msg)),
        }
    }
    let size = match sizes.size_of(ds, id) {
        Ok(s) => Some(s),
        Err(msg) => {
            let mut p = Problem::new(Severity::Error, "image", Some(&ds.image_path(id)), msg);
            p.frame = Some(id.to_string());
            problems.push(p);
            None
        }
    };
    LoadedFrame {
        id: id.to_string(),
        labels,
        calib,
        size,
        problems,
    }
}

fn io_message(what: &str, e: &std::io::Error) -> String {
    if e.kind() == std::io::ErrorKind::NotFound {
        format!("{what} does not exist")
    } else {
        format!("cannot read {what}: {e}")
    }
}

fn located(
    severity: Severity,
    check: &'static str,
    path: &std::path::Path,
    id: &str,
    msg: String,
) -> Problem {
    let mut p = Problem::new(severity, check, Some(path), msg);
    p.frame = Some(id.to_string());
    p
}

/// A frame's ground plane (`denorm`), or what is wrong with it.
pub fn read_ground(path: &std::path::Path) -> Result<GroundPlane, String> {
    let bytes = crate::io::read_small(path).map_err(|e| io_message("ground-plane file", &e))?;
    let text =
        String::from_utf8(bytes).map_err(|_| "ground-plane file is not UTF-8 text".to_string())?;
    parse_denorm(&text)
}

/// Takes a frame into the levelled camera frame of `plane`: each object's
/// bottom centre and yaw ([`GroundPlane::level_box`]) and every camera
/// matrix ([`GroundPlane::level_projection`]), so that the corners of the
/// KITTI boxes project where the boxes standing on the plane do. The 2D
/// boxes, alpha and the other matrices are image or sensor facts and stay.
/// A level plane changes nothing.
pub fn level_frame(labels: &mut LabelFile, calib: &mut Calib, plane: &GroundPlane) {
    if plane.is_level() {
        return;
    }
    for line in &mut labels.lines {
        if let crate::kitti::label::LineContent::Object { label, .. } = &mut line.content {
            if label.two_d_only || label.is_dontcare() {
                continue;
            }
            let b = plane.level_box(&label.box3d());
            (label.x, label.y, label.z, label.ry) = (b.x, b.y, b.z, b.ry);
        }
    }
    for p in calib.p.iter_mut().flatten() {
        *p = plane.level_projection(p);
    }
}
