//! Image size from a PNG's IHDR chunk, or a JPEG's frame header, without
//! decoding the image.

const SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];

/// Width and height from the first 24 bytes of a PNG file.
pub fn png_size(header: &[u8]) -> Result<(u32, u32), String> {
    if header.len() < 8 || header[..8] != SIGNATURE {
        return Err("not a PNG file (bad signature)".into());
    }
    if header.len() < 24 {
        return Err(format!(
            "PNG truncated: {} bytes, the header needs 24",
            header.len()
        ));
    }
    if &header[12..16] != b"IHDR" {
        return Err("PNG has no IHDR chunk first".into());
    }
    let w = u32::from_be_bytes(header[16..20].try_into().unwrap());
    let h = u32::from_be_bytes(header[20..24].try_into().unwrap());
    if w == 0 || h == 0 || w > i32::MAX as u32 || h > i32::MAX as u32 {
        return Err(format!("PNG header gives an invalid size {w}x{h}"));
    }
    Ok((w, h))
}

/// Reads just the header of the PNG at `path`.
pub fn read_png_size(path: &std::path::Path) -> Result<(u32, u32), String> {
    use std::io::Read;
    let mut f = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let mut buf = [0u8; 24];
    let mut n = 0;
    while n < buf.len() {
        match f.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) => return Err(e.to_string()),
        }
    }
    png_size(&buf[..n])
}

/// Whether a file extension names a JPEG (profiles whose images are
/// `.jpg`, as Rope3D's and DAIR-V2X's).
pub fn is_jpeg_ext(ext: &str) -> bool {
    ext.eq_ignore_ascii_case("jpg") || ext.eq_ignore_ascii_case("jpeg")
}

/// Reads the size of an image whose kind is not known from its name:
/// the decoder is chosen from the first bytes, not the extension (the
/// Rope3D toolkit's demo image is PNG data named `.jpg`). `true` with a
/// PNG.
pub fn read_image_size(path: &std::path::Path) -> Result<((u32, u32), bool), String> {
    let reader = image::ImageReader::open(path)
        .map_err(|e| e.to_string())?
        .with_guessed_format()
        .map_err(|e| e.to_string())?;
    let format = reader.format();
    if format == Some(image::ImageFormat::Png) {
        return read_png_size(path).map(|s| (s, true));
    }
    if format != Some(image::ImageFormat::Jpeg) {
        return Err("neither a PNG nor a JPEG file".into());
    }
    let (w, h) = reader
        .into_dimensions()
        .map_err(|e| format!("not a readable JPEG file: {e}"))?;
    if w == 0 || h == 0 {
        return Err(format!("JPEG header gives an invalid size {w}x{h}"));
    }
    Ok(((w, h), false))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(w: u32, h: u32) -> Vec<u8> {
        let mut v = SIGNATURE.to_vec();
        v.extend_from_slice(&13u32.to_be_bytes());
        v.extend_from_slice(b"IHDR");
        v.extend_from_slice(&w.to_be_bytes());
        v.extend_from_slice(&h.to_be_bytes());
        v
    }

    #[test]
    fn reads_kitti_sizes() {
        assert_eq!(png_size(&header(1242, 375)), Ok((1242, 375)));
        assert_eq!(png_size(&header(1224, 370)), Ok((1224, 370)));
    }

    #[test]
    fn rejects_non_png_and_truncated_headers() {
        assert!(png_size(b"GIF89a....").unwrap_err().contains("not a PNG"));
        assert!(png_size(&header(10, 10)[..20])
            .unwrap_err()
            .contains("truncated"));
        assert!(png_size(&header(0, 10))
            .unwrap_err()
            .contains("invalid size"));
        let mut bad = header(5, 5);
        bad[12..16].copy_from_slice(b"IDAT");
        assert!(png_size(&bad).unwrap_err().contains("IHDR"));
    }
}
