//! A minimal `.npy` reader for the arrays `kitti-prep targets` writes:
//! format 1.0 (2.0 accepted), C order, little endian, memory-mapped, read
//! one frame (leading-axis slab) at a time.

use std::fs::File;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context as _};
use memmap2::Mmap;

/// The element types are the writer's own, so reader and writer cannot
/// disagree on a dtype.
pub use kitti_prep::targets::npy::Dtype;

/// The parsed header: element type, shape, and where the data starts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    pub data_offset: usize,
}

/// Parses the header at the start of `bytes`. Errors name the field.
pub fn parse_header(bytes: &[u8]) -> anyhow::Result<Header> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        bail!("not an .npy file (magic \\x93NUMPY missing)");
    }
    let (len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => bail!("unsupported .npy format version {v}"),
    };
    let text = bytes
        .get(start..start + len)
        .context("header runs past the end of the file")?;
    let text = std::str::from_utf8(text).context("header is not text")?;
    let field = |key: &str| -> anyhow::Result<&str> {
        let pat = format!("'{key}':");
        let at = text
            .find(&pat)
            .with_context(|| format!("header: no '{key}'"))?;
        Ok(text[at + pat.len()..].trim_start())
    };
    let descr = field("descr")?;
    let descr = descr
        .strip_prefix('\'')
        .and_then(|d| d.split('\'').next())
        .context("header: 'descr' is not a string")?;
    let dtype = Dtype::from_descr(descr)
        .with_context(|| format!("header: 'descr' {descr} is not one of <f4 <i8 <i2 |u1"))?;
    if !field("fortran_order")?.starts_with("False") {
        bail!("header: 'fortran_order' is not False (only C order is read)");
    }
    let shape = field("shape")?;
    let inner = shape
        .strip_prefix('(')
        .and_then(|s| s.split(')').next())
        .context("header: 'shape' is not a tuple")?;
    let shape = inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<usize>()
                .with_context(|| format!("header: shape entry '{s}'"))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Header {
        dtype,
        shape,
        data_offset: start + len,
    })
}

/// A memory-mapped array.
pub struct NpyArray {
    pub path: PathBuf,
    pub header: Header,
    map: Mmap,
}

impl NpyArray {
    pub fn open(path: &Path) -> anyhow::Result<NpyArray> {
        let file = File::open(path).with_context(|| format!("{}: cannot open", path.display()))?;
        // SAFETY: the targets are read-only inputs; nothing in this process
        // writes or truncates them while the map lives.
        let map = unsafe { Mmap::map(&file) }
            .with_context(|| format!("{}: cannot map", path.display()))?;
        let header = parse_header(&map).with_context(|| path.display().to_string())?;
        let count: usize = header.shape.iter().product();
        let need = header.data_offset + count * header.dtype.size();
        if map.len() < need {
            bail!(
                "{}: {} bytes, the header's shape {:?} needs {need}",
                path.display(),
                map.len(),
                header.shape
            );
        }
        Ok(NpyArray {
            path: path.to_path_buf(),
            header,
            map,
        })
    }

    /// Number of frames (the leading axis).
    pub fn frames(&self) -> usize {
        self.header.shape.first().copied().unwrap_or(1)
    }

    /// Elements per frame.
    pub fn frame_len(&self) -> usize {
        self.header.shape.iter().skip(1).product()
    }

    fn frame_bytes(&self, i: usize) -> &[u8] {
        let n = self.frame_len() * self.header.dtype.size();
        let a = self.header.data_offset + i * n;
        &self.map[a..a + n]
    }

    /// Frame `i` as f32 (any dtype converts).
    pub fn frame_f32(&self, i: usize) -> Vec<f32> {
        let b = self.frame_bytes(i);
        match self.header.dtype {
            Dtype::F32 => b
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
            Dtype::I64 => self.frame_i64(i).into_iter().map(|v| v as f32).collect(),
            Dtype::I16 => b
                .chunks_exact(2)
                .map(|c| i16::from_le_bytes([c[0], c[1]]) as f32)
                .collect(),
            Dtype::U8 => b.iter().map(|v| *v as f32).collect(),
        }
    }

    /// Frame `i` as i64 (integer dtypes).
    pub fn frame_i64(&self, i: usize) -> Vec<i64> {
        let b = self.frame_bytes(i);
        match self.header.dtype {
            Dtype::I64 => b
                .chunks_exact(8)
                .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
                .collect(),
            Dtype::I16 => b
                .chunks_exact(2)
                .map(|c| i16::from_le_bytes([c[0], c[1]]) as i64)
                .collect(),
            Dtype::U8 => b.iter().map(|v| *v as i64).collect(),
            Dtype::F32 => self.frame_f32(i).into_iter().map(|v| v as i64).collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use kitti_prep::targets::npy::{npy_header, Dtype as WDtype, NpyWriter, PutLe};

    #[test]
    fn parses_the_headers_kitti_prep_writes_and_numpy_style_ones() {
        let h = parse_header(&npy_header(WDtype::F32, &[2, 3, 96, 320])).unwrap();
        assert_eq!(h.dtype, Dtype::F32);
        assert_eq!(h.shape, vec![2, 3, 96, 320]);
        assert_eq!(h.data_offset % 64, 0);
        let h = parse_header(&npy_header(WDtype::U8, &[7])).unwrap();
        assert_eq!((h.dtype, h.shape), (Dtype::U8, vec![7]));
        // A header as numpy writes a 0-d array, by hand.
        let dict = b"{'descr': '<i8', 'fortran_order': False, 'shape': (), }\n";
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(dict.len() as u16).to_le_bytes());
        bytes.extend_from_slice(dict);
        let h = parse_header(&bytes).unwrap();
        assert_eq!((h.dtype, h.shape.len()), (Dtype::I64, 0));
    }

    #[test]
    fn rejects_what_it_cannot_read() {
        let err = |bytes: &[u8]| format!("{:#}", parse_header(bytes).unwrap_err());
        assert!(err(b"PK\x03\x04 not numpy").contains("magic"));
        let dict = b"{'descr': '<f4', 'fortran_order': True, 'shape': (2,), }\n";
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(dict.len() as u16).to_le_bytes());
        bytes.extend_from_slice(dict);
        assert!(err(&bytes).contains("fortran_order"));
        let dict = b"{'descr': '>f8', 'fortran_order': False, 'shape': (2,), }\n";
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(dict.len() as u16).to_le_bytes());
        bytes.extend_from_slice(dict);
        assert!(err(&bytes).contains("descr"));
    }

    #[test]
    fn reads_frames_written_by_the_kitti_prep_writer() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.npy");
        let mut w = NpyWriter::create(&p, WDtype::F32, &[3, 2]).unwrap();
        for (i, slab) in w.slabs(0, 3).into_iter().enumerate() {
            [i as f32 + 0.5, -(i as f32)].put_le(slab);
        }
        w.finish().unwrap();
        let a = NpyArray::open(&p).unwrap();
        assert_eq!((a.frames(), a.frame_len()), (3, 2));
        assert_eq!(a.frame_f32(2), vec![2.5, -2.0]);
        let p = dir.path().join("b.npy");
        let mut w = NpyWriter::create(&p, WDtype::I64, &[2, 2]).unwrap();
        for (i, slab) in w.slabs(0, 2).into_iter().enumerate() {
            [i as i64 * 1000, -7].put_le(slab);
        }
        w.finish().unwrap();
        assert_eq!(NpyArray::open(&p).unwrap().frame_i64(1), vec![1000, -7]);
        // A truncated file is refused with its name.
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() - 3]).unwrap();
        let err = format!("{:#}", NpyArray::open(&p).err().unwrap());
        assert!(err.contains("b.npy"), "{err}");
    }
}
