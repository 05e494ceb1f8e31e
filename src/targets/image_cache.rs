//! The decoded-image cache: the 8-bit RGB pixels of a split's PNGs, decoded
//! once (`kitti-prep cache-images`) into one file that readers memory-map,
//! so training pays the PNG decode once instead of every epoch.
//!
//! Each frame records the size in bytes and the modification time (ns) of
//! the PNG it was decoded from; a reader hands [`ImageCache::rgb`] the PNG
//! it would otherwise decode, and a frame whose PNG differs (another size
//! or mtime, or gone) is refused, never served stale.
//!
//! Layout (integers little-endian; docs/formats.md):
//!
//! | bytes | what |
//! |---|---|
//! | 0..8 | magic `KPIMGC\0\x01` |
//! | 8..12 | format version, `u32` = 1 |
//! | 12..16 | frame count N, `u32` |
//! | 16..24 | manifest offset, `u64` (= 64 + 24 N) |
//! | 24..32 | manifest length, `u64` |
//! | 32..40 | pixel data offset, `u64` (a multiple of 4096) |
//! | 40..48 | file length, `u64` |
//! | 48..64 | zero |
//! | 64.. | frame table: N x (pixel offset `u64`, width `u32`, height `u32`, pixel length `u64` = 3 W H) |
//! | manifest offset.. | the manifest, JSON: `schema`, `root`, `split`, `frames: [{id, width, height, source, source_bytes, source_mtime_ns}]` |
//! | data offset.. | each frame's pixels at its offset (64-byte aligned, in table order): H rows of W x RGB `u8` |

use std::collections::HashMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::UNIX_EPOCH;

use anyhow::{bail, Context as _};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The first 8 bytes of a cache file.
pub const MAGIC: [u8; 8] = *b"KPIMGC\0\x01";
/// The layout version this code reads and writes.
pub const VERSION: u32 = 1;
/// The manifest's `schema`.
pub const SCHEMA: &str = "kitti-prep/image-cache/1";
const HEADER_BYTES: u64 = 64;
const ENTRY_BYTES: u64 = 24;
const DATA_ALIGN: u64 = 4096;
const FRAME_ALIGN: u64 = 64;
/// Bounds a file must respect to be read: frames, image side, manifest.
pub const MAX_FRAMES: usize = 1 << 20;
pub const MAX_SIDE: u32 = 1 << 15;
const MAX_MANIFEST_BYTES: u64 = 1 << 28;
/// Frames decoded at once while writing (bounds the memory in flight).
const WRITE_CHUNK: usize = 16;

/// The size and modification time of a source PNG, as recorded in the
/// cache and compared on every read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SourceStamp {
    pub bytes: u64,
    /// Nanoseconds since the Unix epoch.
    pub mtime_ns: i64,
}

impl SourceStamp {
    pub fn of(path: &Path) -> std::io::Result<SourceStamp> {
        let meta = std::fs::metadata(path)?;
        let mtime_ns = match meta.modified()?.duration_since(UNIX_EPOCH) {
            Ok(d) => d.as_nanos().min(i64::MAX as u128) as i64,
            Err(e) => -(e.duration().as_nanos().min(i64::MAX as u128) as i64),
        };
        Ok(SourceStamp {
            bytes: meta.len(),
            mtime_ns,
        })
    }
}

/// One frame of the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameRecord {
    pub id: String,
    pub width: u32,
    pub height: u32,
    /// The PNG it was decoded from, as given to the writer.
    pub source: String,
    pub source_bytes: u64,
    pub source_mtime_ns: i64,
}

/// The manifest stored in the file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CacheManifest {
    pub schema: String,
    /// The dataset root and split the frames came from (informative).
    pub root: String,
    pub split: String,
    pub frames: Vec<FrameRecord>,
}

/// What [`write_cache`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct WriteSummary {
    /// The split's name.
    pub split: String,
    pub frames: usize,
    pub pixel_bytes: u64,
    pub file_bytes: u64,
}

fn align(v: u64, to: u64) -> u64 {
    v.div_ceil(to) * to
}

/// Offsets of every frame's pixels, the data offset and the file length,
/// for frames of `sizes` after a manifest of `manifest_len` bytes.
fn layout(sizes: &[(u32, u32)], manifest_len: u64) -> (Vec<u64>, u64, u64) {
    let n = sizes.len() as u64;
    let data = align(HEADER_BYTES + ENTRY_BYTES * n + manifest_len, DATA_ALIGN);
    let mut at = data;
    let mut offsets = Vec::with_capacity(sizes.len());
    for &(w, h) in sizes {
        offsets.push(at);
        at = align(at + 3 * w as u64 * h as u64, FRAME_ALIGN);
    }
    (offsets, data, at)
}

/// Caches the images of `split` of the dataset at `root` (`None`: every
/// frame) into `out`: what `kitti-prep cache-images` and
/// `kitti_prep.cache_images` do. Refuses an `out` that is an input, a
/// folder, or an existing file without `force`, and a split with a frame
/// without its PNG; reads the written file back with the checks every
/// reader makes. `progress`: frames written so far.
pub fn cache_split(
    root: &Path,
    profile: &'static crate::kitti::profile::DatasetProfile,
    split: Option<&str>,
    out: &Path,
    force: bool,
    progress: &(dyn Fn(usize) + Sync),
) -> anyhow::Result<WriteSummary> {
    let (ds, split) = crate::kitti::Dataset::open_split(root, profile, split)?;
    crate::io::refuse_overlap("--out", out, &[&ds.image_dir])?;
    if out.is_dir() {
        bail!("--out {} is a folder; give a file name", out.display());
    }
    if out.exists() && !force {
        bail!(
            "--out {} exists; it is kept (pass --force to replace it)",
            out.display()
        );
    }
    if let Some(missing) = split.ids.iter().find(|id| !ds.pngs.contains(*id)) {
        bail!(
            "{}: no image for frame {missing} of split '{}' (every frame of a cached split needs its {})",
            ds.image_path(missing).display(),
            split.name,
            if ds.profile.layout.image_ext == "png" { "PNG" } else { "image" }
        );
    }
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("{}: cannot create", parent.display()))?;
    }
    let frames: Vec<(String, PathBuf)> = split
        .ids
        .iter()
        .map(|id| (id.clone(), ds.image_path(id)))
        .collect();
    let summary = write_cache(
        out,
        &frames,
        &root.display().to_string(),
        &split.name,
        progress,
    )?;
    ImageCache::open(out)?;
    Ok(summary)
}

/// Decodes the PNG of each `(id, path)` and writes the cache to `out`
/// atomically (a temporary file beside it, renamed when complete). The
/// stamps are taken before decoding and checked again after: a PNG that
/// changes while it is read fails the run. `progress` is called with the
/// number of frames written so far.
pub fn write_cache(
    out: &Path,
    frames: &[(String, PathBuf)],
    root: &str,
    split: &str,
    progress: &(dyn Fn(usize) + Sync),
) -> anyhow::Result<WriteSummary> {
    if frames.len() > MAX_FRAMES {
        bail!(
            "{} frames: an image cache holds at most {MAX_FRAMES}",
            frames.len()
        );
    }
    let records = frames
        .par_iter()
        .map(|(id, path)| {
            let stamp = SourceStamp::of(path)
                .with_context(|| format!("{}: cannot read", path.display()))?;
            let (w, h) = crate::kitti::png::read_image_size(path)
                .map(|(size, _)| size)
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            if w > MAX_SIDE || h > MAX_SIDE {
                bail!(
                    "{}: {w}x{h} pixels, an image cache takes sides up to {MAX_SIDE}",
                    path.display()
                );
            }
            Ok(FrameRecord {
                id: id.clone(),
                width: w,
                height: h,
                source: path.display().to_string(),
                source_bytes: stamp.bytes,
                source_mtime_ns: stamp.mtime_ns,
            })
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let manifest = CacheManifest {
        schema: SCHEMA.into(),
        root: root.into(),
        split: split.into(),
        frames: records,
    };
    let manifest_bytes = serde_json::to_vec_pretty(&manifest)?;
    let sizes: Vec<(u32, u32)> = manifest
        .frames
        .iter()
        .map(|f| (f.width, f.height))
        .collect();
    let (offsets, data, file_len) = layout(&sizes, manifest_bytes.len() as u64);

    let tmp = crate::io::temp_path(out);
    let result = (|| -> anyhow::Result<()> {
        let file = std::fs::File::create(&tmp)
            .with_context(|| format!("{}: cannot create", tmp.display()))?;
        let mut w = std::io::BufWriter::with_capacity(1 << 20, file);
        let mut head = Vec::with_capacity(data as usize);
        head.extend_from_slice(&MAGIC);
        head.extend_from_slice(&VERSION.to_le_bytes());
        head.extend_from_slice(&(frames.len() as u32).to_le_bytes());
        let manifest_at = HEADER_BYTES + ENTRY_BYTES * frames.len() as u64;
        for v in [
            manifest_at,
            manifest_bytes.len() as u64,
            data,
            file_len,
            0,
            0,
        ] {
            head.extend_from_slice(&v.to_le_bytes());
        }
        for (&(fw, fh), &off) in sizes.iter().zip(&offsets) {
            head.extend_from_slice(&off.to_le_bytes());
            head.extend_from_slice(&fw.to_le_bytes());
            head.extend_from_slice(&fh.to_le_bytes());
            head.extend_from_slice(&(3 * fw as u64 * fh as u64).to_le_bytes());
        }
        head.extend_from_slice(&manifest_bytes);
        head.resize(data as usize, 0);
        w.write_all(&head)?;
        let mut at = data;
        let mut done = 0;
        for (chunk, recs) in frames
            .chunks(WRITE_CHUNK)
            .zip(manifest.frames.chunks(WRITE_CHUNK))
        {
            let pixels = chunk
                .par_iter()
                .zip(recs)
                .map(|((_, path), rec)| {
                    let (pw, ph, rgb) = super::image::read_rgb(path)?;
                    if (pw, ph) != (rec.width, rec.height) {
                        bail!(
                            "{}: decoded {pw}x{ph}, its header says {}x{}",
                            path.display(),
                            rec.width,
                            rec.height
                        );
                    }
                    let now = SourceStamp::of(path)
                        .with_context(|| format!("{}: cannot read", path.display()))?;
                    if now.bytes != rec.source_bytes || now.mtime_ns != rec.source_mtime_ns {
                        bail!("{}: changed while it was being cached", path.display());
                    }
                    Ok(rgb)
                })
                .collect::<anyhow::Result<Vec<_>>>()?;
            for rgb in pixels {
                w.write_all(&rgb)?;
                let end = at + rgb.len() as u64;
                let next = align(end, FRAME_ALIGN);
                w.write_all(&vec![0u8; (next - end) as usize])?;
                at = next;
                done += 1;
            }
            progress(done);
        }
        debug_assert_eq!(at, file_len);
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        drop(file);
        std::fs::rename(&tmp, out)?;
        Ok(())
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(e.context(format!("{}: cannot write the image cache", out.display())));
    }
    Ok(WriteSummary {
        split: split.to_string(),
        frames: frames.len(),
        pixel_bytes: sizes.iter().map(|&(w, h)| 3 * w as u64 * h as u64).sum(),
        file_bytes: file_len,
    })
}

/// One frame of an open cache.
#[derive(Debug, Clone)]
struct Entry {
    offset: usize,
    len: usize,
}

/// An image cache file, memory-mapped and checked.
pub struct ImageCache {
    path: PathBuf,
    map: memmap2::Mmap,
    entries: Vec<Entry>,
    by_id: HashMap<String, usize>,
    pub manifest: CacheManifest,
}

impl std::fmt::Debug for ImageCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ImageCache")
            .field("path", &self.path)
            .field("frames", &self.entries.len())
            .finish()
    }
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

impl ImageCache {
    /// Opens and checks a cache file: magic, version, every count, offset
    /// and length within the file and the manifest agreeing with the frame
    /// table. Errors name the file and what is wrong.
    pub fn open(path: &Path) -> anyhow::Result<ImageCache> {
        let bad = |what: String| {
            anyhow::anyhow!(
                "{}: not a usable kitti-prep image cache: {what} (write it anew with kitti-prep cache-images)",
                path.display()
            )
        };
        let file = std::fs::File::open(path)
            .with_context(|| format!("{}: cannot open", path.display()))?;
        // SAFETY: the map is read-only; a file truncated or rewritten under
        // it by another process is outside what this reader guards against
        // (the writer replaces caches by rename, never in place).
        let map = unsafe { memmap2::Mmap::map(&file) }
            .with_context(|| format!("{}: cannot map", path.display()))?;
        let b: &[u8] = &map;
        if b.len() < HEADER_BYTES as usize {
            return Err(bad(format!(
                "{} bytes, shorter than the {HEADER_BYTES}-byte header",
                b.len()
            )));
        }
        if b[..8] != MAGIC {
            return Err(bad("wrong magic bytes".into()));
        }
        let version = u32_at(b, 8);
        if version != VERSION {
            return Err(bad(format!(
                "format version {version}, this build reads {VERSION}"
            )));
        }
        let n = u32_at(b, 12) as usize;
        if n > MAX_FRAMES {
            return Err(bad(format!("{n} frames, at most {MAX_FRAMES}")));
        }
        let (m_at, m_len, data, file_len) =
            (u64_at(b, 16), u64_at(b, 24), u64_at(b, 32), u64_at(b, 40));
        if file_len != b.len() as u64 {
            return Err(bad(format!(
                "the header says {file_len} bytes, the file has {} (cut short or grown)",
                b.len()
            )));
        }
        let table_end = HEADER_BYTES + ENTRY_BYTES * n as u64;
        if m_at != table_end || m_len > MAX_MANIFEST_BYTES || m_at + m_len > data || data > file_len
        {
            return Err(bad(format!(
                "inconsistent header (manifest at {m_at}, {m_len} bytes; data at {data})"
            )));
        }
        let manifest: CacheManifest =
            serde_json::from_slice(&b[m_at as usize..(m_at + m_len) as usize])
                .map_err(|e| bad(format!("manifest: {e}")))?;
        if manifest.schema != SCHEMA {
            return Err(bad(format!("manifest schema '{}'", manifest.schema)));
        }
        if manifest.frames.len() != n {
            return Err(bad(format!(
                "the manifest lists {} frames, the table {n}",
                manifest.frames.len()
            )));
        }
        let mut entries = Vec::with_capacity(n);
        let mut by_id = HashMap::with_capacity(n);
        let mut prev_end = data;
        for (k, rec) in manifest.frames.iter().enumerate() {
            let e = HEADER_BYTES as usize + k * ENTRY_BYTES as usize;
            let (off, w, h, len) = (
                u64_at(b, e),
                u32_at(b, e + 8),
                u32_at(b, e + 12),
                u64_at(b, e + 16),
            );
            if (w, h) != (rec.width, rec.height) || w == 0 || h == 0 || w > MAX_SIDE || h > MAX_SIDE
            {
                return Err(bad(format!(
                    "frame {}: table {w}x{h}, manifest {}x{}",
                    rec.id, rec.width, rec.height
                )));
            }
            if len != 3 * w as u64 * h as u64 || off < prev_end || off + len > file_len {
                return Err(bad(format!(
                    "frame {}: pixels at {off}, {len} bytes, outside the data or overlapping",
                    rec.id
                )));
            }
            prev_end = off + len;
            if by_id.insert(rec.id.clone(), k).is_some() {
                return Err(bad(format!("frame {} listed twice", rec.id)));
            }
            entries.push(Entry {
                offset: off as usize,
                len: len as usize,
            });
        }
        Ok(ImageCache {
            path: path.to_path_buf(),
            map,
            entries,
            by_id,
            manifest,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    pub fn contains(&self, id: &str) -> bool {
        self.by_id.contains_key(id)
    }

    /// Checks that `png` is the file frame `id` was decoded from (the same
    /// size in bytes and modification time): the frame's record, or an
    /// error naming both files.
    pub fn check(&self, id: &str, png: &Path) -> anyhow::Result<&FrameRecord> {
        let Some(&k) = self.by_id.get(id) else {
            bail!(
                "{}: frame {id} is not in the image cache (its split is '{}', {} frames)",
                self.path.display(),
                self.manifest.split,
                self.len()
            );
        };
        let rec = &self.manifest.frames[k];
        let now = SourceStamp::of(png).with_context(|| {
            format!(
                "{}: cannot check the source of cached frame {id} in {}",
                png.display(),
                self.path.display()
            )
        })?;
        if now.bytes != rec.source_bytes || now.mtime_ns != rec.source_mtime_ns {
            bail!(
                "{}: changed since {} cached it ({} bytes, mtime {} ns then; {} bytes, mtime {} ns now): \
                 refused rather than served stale; run kitti-prep cache-images again",
                png.display(),
                self.path.display(),
                rec.source_bytes,
                rec.source_mtime_ns,
                now.bytes,
                now.mtime_ns
            );
        }
        Ok(rec)
    }

    /// Frame `id`'s decoded pixels `(width, height, H x W x 3 RGB)`, after
    /// [`check`](Self::check)ing `png`, the PNG the reader would otherwise
    /// decode.
    pub fn rgb(&self, id: &str, png: &Path) -> anyhow::Result<(u32, u32, &[u8])> {
        let rec = self.check(id, png)?;
        let e = &self.entries[self.by_id[id]];
        Ok((rec.width, rec.height, &self.map[e.offset..e.offset + e.len]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixtures() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/kitti/training/image_2")
    }

    fn frames(dir: &Path, ids: &[&str]) -> Vec<(String, PathBuf)> {
        ids.iter()
            .map(|id| (id.to_string(), dir.join(format!("{id}.png"))))
            .collect()
    }

    #[test]
    fn the_layout_aligns_the_data_and_every_frame() {
        let (offs, data, end) = layout(&[(3, 1), (2, 2)], 10);
        assert_eq!(data, 4096);
        assert_eq!(offs, vec![4096, 4096 + 64]);
        assert_eq!(end, 4096 + 64 + 64);
    }

    #[test]
    fn cached_pixels_are_the_decoded_png_and_bad_files_are_refused() {
        let tmp = tempfile::tempdir().unwrap();
        let src = tmp.path().join("img");
        std::fs::create_dir(&src).unwrap();
        for id in ["000000", "000003"] {
            std::fs::copy(
                fixtures().join(format!("{id}.png")),
                src.join(format!("{id}.png")),
            )
            .unwrap();
        }
        let list = frames(&src, &["000000", "000003"]);
        let out = tmp.path().join("c.kpimg");
        let s = write_cache(&out, &list, "root", "two", &|_| {}).unwrap();
        assert_eq!(s.frames, 2);
        assert_eq!(s.file_bytes, std::fs::metadata(&out).unwrap().len());
        let c = ImageCache::open(&out).unwrap();
        for (id, path) in &list {
            let (w, h, rgb) = super::super::image::read_rgb(path).unwrap();
            let (cw, ch, px) = c.rgb(id, path).unwrap();
            assert_eq!((cw, ch), (w, h));
            assert!(px == rgb.as_slice(), "{id}");
        }
        assert!(format!(
            "{:#}",
            c.rgb("000001", &src.join("000001.png")).unwrap_err()
        )
        .contains("not in the image cache"));
        // A touched source (same bytes, a new mtime) and a changed one are
        // refused, as is a missing one.
        let touched = &list[0].1;
        let f = std::fs::File::options().write(true).open(touched).unwrap();
        f.set_modified(std::time::SystemTime::now() + std::time::Duration::from_secs(5))
            .unwrap();
        drop(f);
        let e = format!("{:#}", c.rgb("000000", touched).unwrap_err());
        assert!(
            e.contains("changed since") && e.contains("000000.png"),
            "{e}"
        );
        let changed = &list[1].1;
        std::fs::copy(fixtures().join("000001.png"), changed).unwrap();
        assert!(format!("{:#}", c.rgb("000003", changed).unwrap_err()).contains("changed since"));
        std::fs::remove_file(changed).unwrap();
        assert!(c.rgb("000003", changed).is_err());
        // Cut short, bad magic, a lying frame table.
        let bytes = std::fs::read(&out).unwrap();
        let bad = tmp.path().join("bad.kpimg");
        let err = |b: &[u8]| {
            std::fs::write(&bad, b).unwrap();
            format!("{:#}", ImageCache::open(&bad).unwrap_err())
        };
        assert!(err(&bytes[..bytes.len() - 1]).contains("cut short"));
        assert!(err(&bytes[..10]).contains("shorter than"));
        let mut m = bytes.clone();
        m[0] = b'X';
        assert!(err(&m).contains("magic"));
        let mut m = bytes.clone();
        m[64 + 8..64 + 12].copy_from_slice(&7u32.to_le_bytes());
        assert!(err(&m).contains("frame 000000: table 7x"));
        let mut m = bytes.clone();
        m[64..72].copy_from_slice(&(bytes.len() as u64).to_le_bytes());
        assert!(err(&m).contains("outside the data"));
        assert!(err(&m).contains("bad.kpimg"));
    }
}
