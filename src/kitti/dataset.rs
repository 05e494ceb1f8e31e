//! A KITTI object dataset on disk: its folders, its splits and where each
//! frame's image size comes from.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::Context as _;

use super::png::read_png_size;
use crate::kitti::profile::DatasetProfile;

pub use crate::kitti::profile::DEFAULT_IMAGE_SIZE;

/// The folders of one KITTI split directory (`training/` or `testing/`),
/// laid out as its profile says.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The dataset's conventions (layout, extensions, classes, ...).
    pub profile: &'static DatasetProfile,
    /// The folder holding `label_2/`, `calib/` and `image_2/`.
    pub data_dir: PathBuf,
    pub label_dir: PathBuf,
    pub calib_dir: PathBuf,
    pub image_dir: PathBuf,
    /// Where named splits (`ImageSets/NAME.txt`) are looked up, if found.
    pub imagesets_dir: Option<PathBuf>,
    /// Stems of the PNGs in `image_2/`, listed once: one directory read
    /// instead of a failed `stat` per frame when most images are absent.
    pub pngs: std::collections::HashSet<String>,
}

impl Dataset {
    /// Accepts a folder with `label_2/`, `calib/`, `image_2/` or one with a
    /// `training/` folder (and optionally `ImageSets/`), as the KITTI
    /// profile lays them out.
    pub fn open(root: &Path) -> anyhow::Result<Dataset> {
        Dataset::open_as(root, DatasetProfile::kitti())
    }

    /// [`Dataset::open`] with the folders and extensions of `profile`.
    pub fn open_as(root: &Path, profile: &'static DatasetProfile) -> anyhow::Result<Dataset> {
        if !root.is_dir() {
            anyhow::bail!("{}: not a directory", root.display());
        }
        let l = &profile.layout;
        let has_data = |d: &Path| d.join(&l.label_dir).is_dir() || d.join(&l.calib_dir).is_dir();
        let (data_dir, imagesets_candidates) = if has_data(root) {
            let mut c = vec![root.join(&l.imagesets_dir)];
            if let Some(parent) = root.parent() {
                c.push(parent.join(&l.imagesets_dir));
            }
            (root.to_path_buf(), c)
        } else if has_data(&root.join(&l.training_dir)) {
            (
                root.join(&l.training_dir),
                vec![
                    root.join(&l.imagesets_dir),
                    root.join(&l.training_dir).join(&l.imagesets_dir),
                ],
            )
        } else {
            let hint = crate::kitti::dialect::layout_guess(root, profile)
                .map(|p| {
                    format!(
                        "; its folders are those of profile {}: try --dataset {}",
                        p.name, p.name
                    )
                })
                .unwrap_or_default();
            anyhow::bail!(
                "{}: not a KITTI object dataset (expected {}/ and {}/, or {}/ holding them){hint}",
                root.display(),
                l.label_dir,
                l.calib_dir,
                l.training_dir
            );
        };
        let image_dir = data_dir.join(&l.image_dir);
        Ok(Dataset {
            profile,
            pngs: list_stems(&image_dir, &l.image_ext).into_iter().collect(),
            image_dir,
            label_dir: data_dir.join(&l.label_dir),
            calib_dir: data_dir.join(&l.calib_dir),
            imagesets_dir: imagesets_candidates.into_iter().find(|p| p.is_dir()),
            data_dir,
        })
    }

    /// Opens `root` under `profile` and resolves its split (`--split`),
    /// refusing a root whose label files follow another profile with one
    /// message that names it ([`crate::kitti::dialect`]): what every
    /// command that reads a root does first.
    pub fn open_split(
        root: &Path,
        profile: &'static DatasetProfile,
        split: Option<&str>,
    ) -> anyhow::Result<(Dataset, Split)> {
        let ds = Dataset::open_as(root, profile)?;
        if !ds.label_dir.is_dir() {
            // Another profile's folders (Waymo's label/): one hint, not a
            // missing file per frame.
            if let Some(p) = crate::kitti::dialect::layout_guess(&ds.data_dir, profile) {
                anyhow::bail!(
                    "{}: no {}/ folder; the folders are those of profile {}: try --dataset {}",
                    ds.data_dir.display(),
                    profile.layout.label_dir,
                    p.name,
                    p.name
                );
            }
        }
        let split = ds.split(split)?;
        if let Some(guess) = ds.dialect_guess(&split.ids) {
            anyhow::bail!("{}: {}", ds.label_dir.display(), guess.message(profile));
        }
        Ok((ds, split))
    }

    /// The profile the first label files of `ids` look like, when the
    /// dataset's own reads them badly ([`crate::kitti::dialect`]).
    pub fn dialect_guess(&self, ids: &[String]) -> Option<crate::kitti::dialect::DialectGuess> {
        let files: Vec<Vec<u8>> = ids
            .iter()
            .take(crate::kitti::dialect::SAMPLE_FILES)
            .filter_map(|id| crate::io::read_small(&self.label_path(id)).ok())
            .collect();
        crate::kitti::dialect::guess_from(&files, self.profile)
    }

    /// The frame's ground-plane file, under a profile with one.
    pub fn ground_path(&self, id: &str) -> Option<PathBuf> {
        self.profile.ground_dir.as_ref().map(|g| {
            self.data_dir
                .join(g)
                .join(format!("{id}.{}", self.profile.layout.text_ext))
        })
    }

    pub fn label_path(&self, id: &str) -> PathBuf {
        self.label_dir
            .join(format!("{id}.{}", self.profile.layout.text_ext))
    }
    pub fn calib_path(&self, id: &str) -> PathBuf {
        self.calib_dir
            .join(format!("{id}.{}", self.profile.layout.text_ext))
    }
    pub fn image_path(&self, id: &str) -> PathBuf {
        self.image_dir
            .join(format!("{id}.{}", self.profile.layout.image_ext))
    }

    /// Frame ids (file stems) of `*.txt` files in `label_2/`, or in `calib/`
    /// when there are no labels (a test split), sorted.
    pub fn frame_ids_on_disk(&self) -> Vec<String> {
        let dir = if self.label_dir.is_dir() {
            &self.label_dir
        } else {
            &self.calib_dir
        };
        list_stems(dir, &self.profile.layout.text_ext)
    }

    /// Resolves `--split`: `None` means every frame on disk; a name is looked
    /// up as `ImageSets/NAME.txt`; anything else is read as a split file.
    pub fn split(&self, spec: Option<&str>) -> anyhow::Result<Split> {
        let Some(spec) = spec else {
            return Ok(Split {
                name: "all".into(),
                file: None,
                ids: self.frame_ids_on_disk(),
            });
        };
        let as_path = PathBuf::from(spec);
        // Something that reads as a path is never looked up as a name.
        let looks_like_path = spec.contains(['/', '\\']) || spec.ends_with(".txt");
        let file = if as_path.is_file() {
            as_path
        } else if looks_like_path {
            anyhow::bail!("split file {spec}: no such file");
        } else if let Some(p) = self
            .imagesets_dir
            .as_ref()
            .map(|d| d.join(format!("{spec}.txt")))
            .filter(|p| p.is_file())
        {
            p
        } else {
            let known = self
                .imagesets_dir
                .as_ref()
                .map(|d| list_stems(d, "txt").join(", "))
                .filter(|s| !s.is_empty())
                .unwrap_or_else(|| "none found".into());
            anyhow::bail!(
                "split '{spec}': no such file and no ImageSets/{spec}.txt (named splits: {known})"
            );
        };
        let text = std::fs::read(&file)
            .with_context(|| format!("{}: cannot read the split file", file.display()))?;
        let Ok(text) = String::from_utf8(text) else {
            anyhow::bail!("{}: split file is not UTF-8 text", file.display());
        };
        let ids = split_ids(&text, &file)?;
        let name = file
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| spec.into());
        Ok(Split {
            name,
            file: Some(file),
            ids,
        })
    }
}

/// Why `id` cannot name a frame, if it cannot. A frame id becomes a file
/// name (`label_2/ID.txt`, `--out/ID.txt`), so it must be a plain file stem:
/// not empty, no path separator, not starting with `.` (no `..`, no hidden
/// names), no NUL, no control character. One rule for every split and for
/// the frames `show` is given.
pub fn check_frame_id(id: &str) -> Result<(), String> {
    let bad = id.is_empty()
        || id.starts_with('.')
        || id.contains(['/', '\\'])
        || id.chars().any(char::is_control);
    if bad {
        return Err(format!(
            "'{}' is not a frame id (a file stem such as 000042)",
            id.escape_debug()
        ));
    }
    for ext in [".png", ".txt"] {
        if let Some(stem) = id.strip_suffix(ext) {
            return Err(format!("'{id}' is not a frame id; did you mean '{stem}'?"));
        }
    }
    Ok(())
}

/// The ids of a split file, one or more per line (whitespace-separated),
/// each checked by [`check_frame_id`]; `Err` names the file and line. An
/// empty split is an error: a run over no frames has nothing to say.
pub fn split_ids(text: &str, file: &Path) -> anyhow::Result<Vec<String>> {
    if text.starts_with('\u{feff}') {
        // As for label and calib files: an editor's byte-order mark would
        // otherwise become part of the first id.
        anyhow::bail!(
            "{}:1: the file starts with a UTF-8 byte-order mark (BOM); save it without one",
            file.display()
        );
    }
    let mut ids = Vec::new();
    for (i, line) in text.lines().enumerate() {
        for id in line.split_whitespace() {
            if let Err(why) = check_frame_id(id) {
                anyhow::bail!("{}:{}: field frame: {why}", file.display(), i + 1);
            }
            ids.push(id.to_string());
        }
    }
    if ids.is_empty() {
        anyhow::bail!("{}: the split lists no frames", file.display());
    }
    Ok(ids)
}

/// Sorted stems of the files with extension `ext` directly in `dir`.
pub fn list_stems(dir: &Path, ext: &str) -> Vec<String> {
    let mut ids: Vec<String> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let p = e.path();
            (p.extension()? == ext).then(|| p.file_stem()?.to_str().map(str::to_owned))?
        })
        .collect();
    ids.sort();
    ids
}

/// A list of frame ids, in the order given.
#[derive(Debug, Clone)]
pub struct Split {
    pub name: String,
    pub file: Option<PathBuf>,
    pub ids: Vec<String>,
}

/// Where a frame's image size was taken from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ImageSizeSource {
    /// The frame's PNG header.
    Png,
    /// The frame's JPEG header (a profile whose images are `.jpg`).
    Jpeg,
    Table,
    Flag,
    Default,
}

impl ImageSizeSource {
    /// The size was read from the frame's own image file.
    pub fn is_image_file(&self) -> bool {
        matches!(self, ImageSizeSource::Png | ImageSizeSource::Jpeg)
    }

    pub fn as_str(&self) -> &'static str {
        match self {
            ImageSizeSource::Png => "png",
            ImageSizeSource::Jpeg => "jpeg",
            ImageSizeSource::Table => "table",
            ImageSizeSource::Flag => "flag",
            ImageSizeSource::Default => "default",
        }
    }
}

/// Image sizes for frames without a PNG: `--image-sizes FILE` rows, then a
/// blanket `--image-size WxH`, then [`DEFAULT_IMAGE_SIZE`].
#[derive(Debug, Clone, Default)]
pub struct ImageSizes {
    pub table: HashMap<String, (u32, u32)>,
    pub flag: Option<(u32, u32)>,
}

impl ImageSizes {
    /// The per-frame size table read from `table_file` (`--image-sizes`)
    /// and the blanket `size` (`--image-size`), as one lookup.
    pub fn load(size: Option<(u32, u32)>, table_file: Option<&Path>) -> anyhow::Result<ImageSizes> {
        let table = match table_file {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("{}: cannot read", path.display()))?;
                parse_size_table(&text, path).map_err(anyhow::Error::msg)?
            }
            None => Default::default(),
        };
        Ok(ImageSizes { table, flag: size })
    }

    /// The size of frame `id`: from its PNG header when the PNG exists, else
    /// the most specific fallback. A PNG that exists but cannot be read is
    /// an error, never silently replaced by a fallback.
    pub fn size_of(
        &self,
        dataset: &Dataset,
        id: &str,
    ) -> Result<((u32, u32), ImageSizeSource), String> {
        if dataset.pngs.contains(id) {
            let path = dataset.image_path(id);
            return if dataset.profile.layout.image_ext == "png" {
                read_png_size(&path).map(|s| (s, ImageSizeSource::Png))
            } else {
                super::png::read_image_size(&path).map(|(s, png)| {
                    let source = if png {
                        ImageSizeSource::Png
                    } else {
                        ImageSizeSource::Jpeg
                    };
                    (s, source)
                })
            };
        }
        Ok(self.fallback_or(id, dataset.profile.default_image_size))
    }

    /// The size of a frame without an image, KITTI's default last.
    pub fn fallback(&self, id: &str) -> ((u32, u32), ImageSizeSource) {
        self.fallback_or(id, DEFAULT_IMAGE_SIZE)
    }

    /// The size of a frame without an image, `default` (the profile's)
    /// last.
    pub fn fallback_or(&self, id: &str, default: (u32, u32)) -> ((u32, u32), ImageSizeSource) {
        if let Some(&s) = self.table.get(id) {
            (s, ImageSizeSource::Table)
        } else if let Some(s) = self.flag {
            (s, ImageSizeSource::Flag)
        } else {
            (default, ImageSizeSource::Default)
        }
    }
}

/// Parses `WxH`, as in `1242x375`.
pub fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("'{s}' is not WIDTHxHEIGHT"))?;
    let w: u32 = w
        .trim()
        .parse()
        .map_err(|_| format!("'{s}': width is not a positive integer"))?;
    let h: u32 = h
        .trim()
        .parse()
        .map_err(|_| format!("'{s}': height is not a positive integer"))?;
    if w == 0 || h == 0 {
        return Err(format!("'{s}': sizes must be positive"));
    }
    Ok((w, h))
}

/// Reads a size table: whitespace- or tab-separated rows whose columns are
/// named by a header line (`frame ... width height`, optionally behind `#`,
/// as in `image_sizes_derived.tsv`); without a header, `frame width height`.
/// Other `#` lines are comments.
pub fn parse_size_table(text: &str, file: &Path) -> Result<HashMap<String, (u32, u32)>, String> {
    let mut cols: Option<(usize, usize, usize)> = None;
    let mut table = HashMap::new();
    for (i, line) in text.lines().enumerate() {
        let body = line.trim_start_matches('#');
        let toks: Vec<&str> = body.split_whitespace().collect();
        if toks.is_empty() {
            continue;
        }
        let pos = |name: &str| toks.iter().position(|t| t.eq_ignore_ascii_case(name));
        if cols.is_none() {
            if let (Some(f), Some(w), Some(h)) =
                (pos("frame").or(pos("id")), pos("width"), pos("height"))
            {
                cols = Some((f, w, h));
                continue;
            }
        }
        if line.starts_with('#') {
            continue;
        }
        let (f, w, h) = cols.unwrap_or((0, 1, 2));
        let get = |k: usize, what: &str| -> Result<&str, String> {
            toks.get(k)
                .copied()
                .ok_or_else(|| format!("{}:{}: field {what}: missing", file.display(), i + 1))
        };
        let num = |k: usize, what: &str| -> Result<u32, String> {
            let t = get(k, what)?;
            t.parse::<u32>().ok().filter(|v| *v > 0).ok_or_else(|| {
                format!(
                    "{}:{}: field {what}: '{t}' is not a positive integer",
                    file.display(),
                    i + 1
                )
            })
        };
        table.insert(
            get(f, "frame")?.to_string(),
            (num(w, "width")?, num(h, "height")?),
        );
    }
    Ok(table)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn size_table_with_commented_header() {
        let text = "# frame\tdate\tdrive\traw_frame\twidth\theight\n# a comment\n000000\t2011_09_28\td\t48\t1224\t370\n000001\t2011_09_26\td\t1\t1242\t375\n";
        let t = parse_size_table(text, Path::new("sizes.tsv")).unwrap();
        assert_eq!(t["000000"], (1224, 370));
        assert_eq!(t["000001"], (1242, 375));
    }

    #[test]
    fn size_table_without_header_and_bad_rows() {
        let t = parse_size_table("000007 1241 376\n", Path::new("s")).unwrap();
        assert_eq!(t["000007"], (1241, 376));
        let e = parse_size_table("000007 12x1 376\n", Path::new("s")).unwrap_err();
        assert!(e.contains("s:1: field width"), "{e}");
    }

    #[test]
    fn frame_ids_are_plain_file_stems() {
        assert!(check_frame_id("000042").is_ok());
        assert!(check_frame_id("2011_09_26_0001").is_ok());
        for bad in [
            "",
            "../../X",
            "/etc/passwd",
            "a/b",
            "a\\b",
            ".hidden",
            "..",
            "x\u{0}y",
        ] {
            assert!(check_frame_id(bad).is_err(), "{bad:?}");
        }
        assert!(check_frame_id("000042.png")
            .unwrap_err()
            .contains("did you mean '000042'"));
    }

    #[test]
    fn split_files_name_the_line_of_a_bad_id_and_refuse_no_ids() {
        let f = Path::new("ImageSets/val.txt");
        assert_eq!(
            split_ids("000001\n000002 000003\n\n", f).unwrap(),
            ["000001", "000002", "000003"]
        );
        let e = split_ids("000001\n../../X\n", f).unwrap_err().to_string();
        assert!(
            e.starts_with("ImageSets/val.txt:2: field frame: '../../X' is not a frame id"),
            "{e}"
        );
        let e = split_ids(" \n\n", f).unwrap_err().to_string();
        assert!(e.contains("lists no frames"), "{e}");
    }

    #[test]
    fn parses_sizes() {
        assert_eq!(parse_size("1242x375"), Ok((1242, 375)));
        assert!(parse_size("1242").is_err());
        assert!(parse_size("0x375").is_err());
    }
}
