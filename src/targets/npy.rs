//! `.npy` arrays (format version 1.0) written through memory maps, one
//! frame-slab at a time, so `numpy.load(path, mmap_mode="r")` reads a
//! frame without loading the file and the writer never holds an array whole.

use std::fs::OpenOptions;
use std::path::{Path, PathBuf};

use memmap2::{MmapMut, UncheckedAdvice};

/// Element types the targets use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dtype {
    F32,
    I64,
    I16,
    U8,
}

impl Dtype {
    pub fn size(&self) -> usize {
        match self {
            Dtype::F32 => 4,
            Dtype::I64 => 8,
            Dtype::I16 => 2,
            Dtype::U8 => 1,
        }
    }

    /// The type of a numpy `descr` string (`|u1` and `<u1` both name uint8).
    pub fn from_descr(descr: &str) -> Option<Dtype> {
        match descr {
            "<f4" => Some(Dtype::F32),
            "<i8" => Some(Dtype::I64),
            "<i2" => Some(Dtype::I16),
            "|u1" | "<u1" => Some(Dtype::U8),
            _ => None,
        }
    }

    /// numpy's `descr` string (little endian).
    pub fn descr(&self) -> &'static str {
        match self {
            Dtype::F32 => "<f4",
            Dtype::I64 => "<i8",
            Dtype::I16 => "<i2",
            Dtype::U8 => "|u1",
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            Dtype::F32 => "float32",
            Dtype::I64 => "int64",
            Dtype::I16 => "int16",
            Dtype::U8 => "uint8",
        }
    }
}

/// The `.npy` header for a C-ordered array, padded so the data starts on a
/// 64-byte boundary (numpy's own alignment).
pub fn npy_header(dtype: Dtype, shape: &[usize]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_txt = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut dict = format!(
        "{{'descr': '{}', 'fortran_order': False, 'shape': {}, }}",
        dtype.descr(),
        shape_txt
    );
    let unpadded = 10 + dict.len() + 1;
    dict.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    dict.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out
}

/// An `.npy` file being written: `frames` slabs of `frame_len` elements.
pub struct NpyWriter {
    pub path: PathBuf,
    tmp: PathBuf,
    map: MmapMut,
    header_len: usize,
    pub frame_bytes: usize,
    pub dtype: Dtype,
}

impl NpyWriter {
    /// Creates the (temporary) file at its final size, filled with zeros.
    pub fn create(path: &Path, dtype: Dtype, shape: &[usize]) -> std::io::Result<NpyWriter> {
        let header = npy_header(dtype, shape);
        let frame_len: usize = shape[1..].iter().product();
        let frame_bytes = frame_len * dtype.size();
        let total = header.len() + shape[0] * frame_bytes;
        let tmp = crate::io::temp_path(path);
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(&tmp)?;
        file.set_len(total as u64)?;
        // SAFETY: the file was created by us just now and nothing else maps
        // or truncates it while the map lives.
        let mut map = unsafe { MmapMut::map_mut(&file)? };
        map[..header.len()].copy_from_slice(&header);
        Ok(NpyWriter {
            path: path.to_path_buf(),
            tmp,
            map,
            header_len: header.len(),
            frame_bytes,
            dtype,
        })
    }

    /// Mutable byte slabs of frames `start..end`, one per frame, for
    /// parallel writers.
    pub fn slabs(&mut self, start: usize, end: usize) -> Vec<&mut [u8]> {
        let (a, b) = (
            self.header_len + start * self.frame_bytes,
            self.header_len + end * self.frame_bytes,
        );
        if self.frame_bytes == 0 {
            return (start..end).map(|_| &mut [][..]).collect();
        }
        self.map[a..b].chunks_mut(self.frame_bytes).collect()
    }

    /// Drops frames `start..end` from this process's resident memory: the
    /// dirty pages stay in the page cache and reach the file, but no longer
    /// count against the writer's RSS.
    pub fn release(&mut self, start: usize, end: usize) {
        let page = 4096;
        let a = (self.header_len + start * self.frame_bytes) / page * page;
        let b = self.header_len + end * self.frame_bytes;
        if b > a {
            // SAFETY: the range is inside the map and no slab borrowed from
            // it is alive (`slabs` borrows `self` mutably). For a shared file
            // mapping DONTNEED keeps the data: pages are re-read on access.
            let _ = unsafe {
                self.map
                    .unchecked_advise_range(UncheckedAdvice::DontNeed, a, b - a)
            };
        }
    }

    /// Flushes and renames the file into place.
    pub fn finish(self) -> std::io::Result<()> {
        self.map.flush_async()?;
        drop(self.map);
        std::fs::rename(&self.tmp, &self.path)
    }
}

/// Writes little-endian values into a byte slab.
pub trait PutLe {
    fn put_le(&self, out: &mut [u8]);

    /// Like `put_le` into a slab that is still all zeros (a fresh file),
    /// row by row, copying only the span between the first and the last
    /// non-zero value of each row of `row_len` values. Heatmaps and dense
    /// maps are mostly zeros, so most pages are never touched: they stay
    /// holes of the sparse file, cost no page fault and no write-back, and
    /// read back as zeros.
    fn put_le_sparse(&self, out: &mut [u8], row_len: usize);
}

macro_rules! put_le_impl {
    ($($t:ty => $bits:ty),*) => {$(
        impl PutLe for [$t] {
            fn put_le(&self, out: &mut [u8]) {
                const N: usize = std::mem::size_of::<$t>();
                for (v, o) in self.iter().zip(out.chunks_exact_mut(N)) {
                    o.copy_from_slice(&v.to_le_bytes());
                }
            }

            fn put_le_sparse(&self, out: &mut [u8], row_len: usize) {
                const N: usize = std::mem::size_of::<$t>();
                // The bit pattern, so that -0.0 counts as a value to write.
                let bits = |v: &$t| <$bits>::from_le_bytes(v.to_le_bytes());
                for (r, row) in self.chunks(row_len).enumerate() {
                    // Most rows are empty: an OR over the row (no early
                    // exit, so it vectorises) before looking for the span.
                    if row.iter().fold(0, |any, v| any | bits(v)) == 0 {
                        continue;
                    }
                    let first = row.iter().position(|v| bits(v) != 0).unwrap();
                    let last = row.iter().rposition(|v| bits(v) != 0).unwrap();
                    let base = r * row_len * N;
                    row[first..=last].put_le(&mut out[base + first * N..base + (last + 1) * N]);
                }
            }
        }
    )*};
}
put_le_impl!(f32 => u32, i64 => u64, i16 => u16, u8 => u8);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_aligned_and_parsable() {
        let h = npy_header(Dtype::F32, &[2, 3, 96, 320]);
        assert_eq!(h.len() % 64, 0);
        assert_eq!(&h[..8], b"\x93NUMPY\x01\x00");
        let text = std::str::from_utf8(&h[10..]).unwrap();
        assert!(text
            .starts_with("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3, 96, 320), }"));
        assert!(text.ends_with('\n'));
        assert!(std::str::from_utf8(&npy_header(Dtype::U8, &[7])[10..])
            .unwrap()
            .contains("'shape': (7,)"));
    }

    #[test]
    fn writes_frames_through_the_map() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.npy");
        let mut w = NpyWriter::create(&p, Dtype::I16, &[3, 2]).unwrap();
        for (i, slab) in w.slabs(0, 3).into_iter().enumerate() {
            [i as i16, -(i as i16)].put_le(slab);
        }
        w.release(0, 3);
        w.finish().unwrap();
        let mut sparse = vec![0u8; 24];
        [0.0f32, 2.5, 0.0, 0.0, 0.0, -0.0].put_le_sparse(&mut sparse, 3);
        assert_eq!(&sparse[4..8], &2.5f32.to_le_bytes());
        assert!(sparse[..4].iter().chain(&sparse[8..20]).all(|b| *b == 0));
        // A negative zero is a value (its sign bit), in a row of its own.
        assert_eq!(&sparse[20..], &(-0.0f32).to_le_bytes());
        let bytes = std::fs::read(&p).unwrap();
        let data = &bytes[npy_header(Dtype::I16, &[3, 2]).len()..];
        let vals: Vec<i16> = data
            .chunks(2)
            .map(|c| i16::from_le_bytes([c[0], c[1]]))
            .collect();
        assert_eq!(vals, vec![0, 0, 1, -1, 2, -2]);
    }
}
