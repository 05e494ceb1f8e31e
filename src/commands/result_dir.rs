//! A folder of detector result files checked as the KITTI benchmark reads
//! it: the file set, every line through `crate::kitti::results`, and the
//! folder-wide warnings. Shared by `submit` and `validate --results`, so
//! both report the same problems for the same folder.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use rayon::prelude::*;

use crate::io::read_small;
use crate::kitti::png::read_png_size;
use crate::kitti::profile::DatasetProfile;
use crate::kitti::results::{check_result_file, min_height_px, ResultCheck};
use crate::kitti::{ImageSizeSource, ImageSizes};
use crate::problem::{Problem, Severity};

/// The files a result folder must hold.
#[derive(Debug, Clone)]
pub enum Expected {
    /// Exactly one `ID.txt` per id: the missing ones are errors.
    Ids(BTreeSet<String>),
    /// Whatever `NNNNNN.txt` files are there (six digits): nothing can be
    /// missing, other names are still extra.
    Present,
}

impl Expected {
    fn admits(&self, id: &str) -> bool {
        match self {
            Expected::Ids(ids) => ids.contains(id),
            Expected::Present => id.len() == 6 && id.bytes().all(|b| b.is_ascii_digit()),
        }
    }
}

/// The image size of each frame where it is known: from `IMAGES/ID.png`'s
/// header, else a row of `--image-sizes`, else `--image-size`. Never the
/// default KITTI size: a box is only called outside an image whose size
/// was given.
#[derive(Debug, Clone, Default)]
pub struct KnownSizes {
    pub images: Option<PathBuf>,
    pub sizes: ImageSizes,
}

impl KnownSizes {
    /// The size of frame `id`, `Ok(None)` where it is unknown; a PNG that
    /// exists but cannot be read is an error.
    pub fn size_of(&self, id: &str) -> Result<Option<(u32, u32)>, String> {
        if let Some(dir) = &self.images {
            let png = dir.join(format!("{id}.png"));
            if png.is_file() {
                return read_png_size(&png).map(Some);
            }
        }
        Ok(match self.sizes.fallback(id) {
            (size, ImageSizeSource::Table | ImageSizeSource::Flag) => Some(size),
            _ => None,
        })
    }
}

/// One result file, read and checked.
#[derive(Debug)]
pub struct CheckedFile {
    pub id: String,
    pub path: PathBuf,
    pub check: ResultCheck,
}

/// A checked result folder.
#[derive(Debug)]
pub struct ResultFolder {
    /// The expected files present, sorted by id.
    pub files: Vec<CheckedFile>,
    /// Every problem: the file set's, each file's, then the folder's.
    pub problems: Vec<Problem>,
    pub detections: usize,
    /// What was read and ignored as the devkit ignores it (lines of
    /// classes the benchmark does not evaluate): neither an error nor a
    /// warning, printed as `note:` lines.
    pub notes: Vec<String>,
}

impl ResultFolder {
    pub fn errors(&self) -> usize {
        self.problems
            .iter()
            .filter(|p| p.severity == Severity::Error)
            .count()
    }

    pub fn warnings(&self) -> usize {
        self.problems.len() - self.errors()
    }
}

/// At most this many names are listed in one file-set problem.
const NAMES_SHOWN: usize = 20;

/// One error naming `names` (the first [`NAMES_SHOWN`], then a count).
fn named_files(dir: &Path, check: &'static str, what: &str, names: &[String]) -> Option<Problem> {
    if names.is_empty() {
        return None;
    }
    let mut list = names
        .iter()
        .take(NAMES_SHOWN)
        .cloned()
        .collect::<Vec<_>>()
        .join(", ");
    if names.len() > NAMES_SHOWN {
        list.push_str(&format!(", and {} more", names.len() - NAMES_SHOWN));
    }
    Some(Problem::new(
        Severity::Error,
        check,
        Some(dir),
        format!("{} {what}: {list}", names.len()),
    ))
}

/// A frame id and its result file.
type IdPath = (String, PathBuf);

/// Lists `dir` against `expected`: the `(id, path)` of the expected files
/// present, sorted, and errors naming the missing and extra files and the
/// subfolders.
fn list_results(dir: &Path, expected: &Expected) -> anyhow::Result<(Vec<IdPath>, Vec<Problem>)> {
    let mut present = Vec::new();
    let mut extra = Vec::new();
    let mut subfolders = Vec::new();
    let entries =
        std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))?;
    for entry in entries {
        let entry = entry.with_context(|| format!("cannot read {}", dir.display()))?;
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        let meta =
            std::fs::metadata(&path).with_context(|| format!("cannot read {}", path.display()))?;
        if meta.is_dir() {
            subfolders.push(name);
            continue;
        }
        match name.strip_suffix(".txt") {
            Some(id) if expected.admits(id) => present.push((id.to_string(), path)),
            _ => extra.push(name),
        }
    }
    present.sort();
    extra.sort();
    subfolders.sort();
    let missing: Vec<String> = match expected {
        Expected::Ids(ids) => {
            let have: BTreeSet<&str> = present.iter().map(|(id, _)| id.as_str()).collect();
            ids.iter()
                .filter(|id| !have.contains(id.as_str()))
                .map(|id| format!("{id}.txt"))
                .collect()
        }
        Expected::Present => Vec::new(),
    };
    let problems = [
        named_files(dir, "missing_file", "expected files missing", &missing),
        named_files(
            dir,
            "extra_file",
            "files that are not an expected NNNNNN.txt",
            &extra,
        ),
        named_files(
            dir,
            "subfolder",
            "subfolders (the server wants the files at the zip's root)",
            &subfolders,
        ),
    ]
    .into_iter()
    .flatten()
    .collect();
    Ok((present, problems))
}

/// `N thing` or `N things`.
fn plural(n: usize, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}

/// Lines of one kind summed over the folder, for a folder-level warning.
#[derive(Default)]
struct FolderCount {
    lines: usize,
    files: usize,
    first: Option<String>,
}

impl FolderCount {
    fn add(&mut self, id: &str, count: crate::kitti::results::LineCount) {
        if let Some(line) = count.first {
            self.lines += count.lines;
            self.files += 1;
            self.first.get_or_insert_with(|| format!("{id}.txt:{line}"));
        }
    }

    /// `what in N lines of M files (first F:L): why`, `None` when empty.
    fn message(&self, what: &str, why: &str) -> Option<String> {
        let first = self.first.as_ref()?;
        Some(format!(
            "{what} in {} of {} (first {first}): {why}",
            plural(self.lines, "line", "lines"),
            plural(self.files, "file", "files"),
        ))
    }
}

/// Checks the result folder `dir`: the file set against `expected`, each
/// file's lines (files read and checked in parallel), and the folder-wide
/// warnings (small boxes, boxes outside the image, AOS off, a class never
/// detected, all scores equal). Fails only when the folder or a file
/// cannot be read.
pub fn check_result_dir(
    dir: &Path,
    expected: &Expected,
    sizes: &KnownSizes,
) -> anyhow::Result<ResultFolder> {
    let (present, mut problems) = list_results(dir, expected)?;
    let checked: Vec<(CheckedFile, Option<Problem>)> = present
        .into_par_iter()
        .map(|(id, path)| {
            let bytes =
                read_small(&path).with_context(|| format!("cannot read {}", path.display()))?;
            let (image, size_problem) = match sizes.size_of(&id) {
                Ok(size) => (size, None),
                Err(why) => {
                    let png = sizes
                        .images
                        .as_deref()
                        .unwrap_or(dir)
                        .join(format!("{id}.png"));
                    let p = Problem::new(Severity::Error, "image_size", Some(&png), why);
                    (None, Some(p))
                }
            };
            let check = check_result_file(bytes, image);
            Ok((CheckedFile { id, path, check }, size_problem))
        })
        .collect::<anyhow::Result<_>>()?;

    let mut files = Vec::with_capacity(checked.len());
    let mut detections = 0;
    let mut detected = vec![false; DatasetProfile::kitti().evaluated.len()];
    let mut score_range: Option<(f64, f64)> = None;
    let mut alpha_off_files = Vec::new();
    let mut small = FolderCount::default();
    let mut outside = FolderCount::default();
    let mut ignored = FolderCount::default();
    for (file, size_problem) in checked {
        let check = &file.check;
        detections += check.detections;
        for (d, c) in detected.iter_mut().zip(&check.detected) {
            *d |= c;
        }
        if let Some((lo, hi)) = check.score_range {
            score_range = Some(match score_range {
                None => (lo, hi),
                Some((a, b)) => (a.min(lo), b.max(hi)),
            });
        }
        if check.alpha_off > 0 {
            alpha_off_files.push(format!("{}.txt", file.id));
        }
        small.add(&file.id, check.small_boxes);
        outside.add(&file.id, check.outside_image);
        ignored.add(&file.id, check.not_evaluated);
        problems.extend(size_problem);
        problems.extend(
            check
                .problems
                .iter()
                .cloned()
                .map(|p| p.in_file(&file.path, Some(&file.id))),
        );
        files.push(file);
    }
    let whole = |check: &'static str, message: String| {
        Problem::new(Severity::Warning, check, Some(dir), message)
    };
    if !alpha_off_files.is_empty() {
        problems.push(whole(
            "alpha_off",
            format!(
                "alpha = -10 in {} (first {}): the benchmark reports no AOS",
                plural(alpha_off_files.len(), "file", "files"),
                alpha_off_files[0]
            ),
        ));
    }
    let small_why = "never matched by the devkit";
    if let Some(m) = small.message(
        &format!("2D height under {} px", min_height_px()),
        small_why,
    ) {
        problems.push(whole("small_box", m));
    }
    let outside_why = "the annotated boxes are clipped to the image; clip the detections too";
    if let Some(m) = outside.message("2D box more than 1 px outside the image", outside_why) {
        problems.push(whole("box_outside_image", m));
    }
    if !files.is_empty() {
        for (class, found) in DatasetProfile::kitti()
            .evaluated_classes()
            .iter()
            .zip(detected)
        {
            if !found {
                problems.push(whole(
                    "class_never_detected",
                    format!(
                        "no {} detection in any file: the devkit does not evaluate the class",
                        class.name()
                    ),
                ));
            }
        }
    }
    if let Some((lo, hi)) = score_range {
        if detections > 1 && lo == hi {
            problems.push(whole(
                "equal_scores",
                format!(
                    "all {detections} scores are {lo}: the precision-recall curve has one point"
                ),
            ));
        }
    }
    let notes = ignored
        .message(
            "classes the benchmark does not evaluate (DontCare, Van, ...)",
            "read and ignored, as the devkit ignores them",
        )
        .map(|m| format!("{}: {m}", dir.display()))
        .into_iter()
        .collect();
    Ok(ResultFolder {
        files,
        problems,
        detections,
        notes,
    })
}

/// The ids of a split file (one id per line), as the set a folder must hold.
pub fn expected_ids(file: &Path) -> anyhow::Result<BTreeSet<String>> {
    let text = std::fs::read_to_string(file)
        .with_context(|| format!("cannot read --split {}", file.display()))?;
    Ok(crate::kitti::dataset::split_ids(&text, file)?
        .into_iter()
        .collect())
}
