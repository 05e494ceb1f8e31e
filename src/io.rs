//! Output helpers: every file kitti-prep writes goes through a temporary
//! file in the same folder and a rename, so readers never see half a file
//! and an interrupted run leaves the old file intact. Standard output is
//! written through [`write_stdout`], whose errors (a closed pipe, a full
//! disk) reach `main` as values instead of the panic of `println!`, and
//! messages go to standard error through [`errln!`](crate::errln), which
//! never fails.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Writes `text` to standard output and flushes it. A reader that closed
/// the pipe (`kitti-prep validate | head`) gives an error of kind
/// `BrokenPipe`, which `main` turns into a quiet exit.
pub fn write_stdout(text: &str) -> anyhow::Result<()> {
    use anyhow::Context as _;
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())
        .and_then(|()| out.flush())
        .context("cannot write to standard output")
}

/// `eprintln!` that never panics: a message that cannot be written to a
/// closed or full standard error is dropped, and the run goes on.
#[macro_export]
macro_rules! errln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr().lock(), $($arg)*);
    }};
}

/// Writes `bytes` to `path` atomically (temp file in the same folder, then
/// rename).
///
/// A file that already holds exactly `bytes` is left alone: a re-run that
/// changes nothing touches nothing, which also spares ext4 the flush it
/// forces when a rename replaces an existing file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    #[cfg(target_os = "linux")]
    if write_new_unnamed(path, bytes)? {
        return Ok(());
    }
    if std::fs::metadata(path).is_ok_and(|m| m.len() == bytes.len() as u64)
        && read_small(path).is_ok_and(|old| old == bytes)
    {
        return Ok(());
    }
    let tmp = temp_path(path);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.flush()?;
        drop(f);
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// The fast path of [`write_atomic`] for a file that does not exist yet:
/// the data goes into an unnamed file (`O_TMPFILE`) that is linked into
/// place whole, one directory update instead of a create and a rename.
/// Returns `Ok(false)` when the path exists or the file system has no
/// `O_TMPFILE`, and the caller falls back to temp file and rename.
#[cfg(target_os = "linux")]
fn write_new_unnamed(path: &Path, bytes: &[u8]) -> std::io::Result<bool> {
    use std::ffi::CString;
    use std::os::fd::FromRawFd;
    use std::os::unix::ffi::OsStrExt;
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let (Ok(c_dir), Ok(c_path)) = (
        CString::new(dir.as_os_str().as_bytes()),
        CString::new(path.as_os_str().as_bytes()),
    ) else {
        return Ok(false);
    };
    // SAFETY: plain syscalls on NUL-terminated paths; the descriptor is
    // owned by the File from here on.
    let fd = unsafe {
        libc::open(
            c_dir.as_ptr(),
            libc::O_TMPFILE | libc::O_WRONLY | libc::O_CLOEXEC,
            0o644,
        )
    };
    if fd < 0 {
        return Ok(false);
    }
    let mut file = unsafe { std::fs::File::from_raw_fd(fd) };
    file.write_all(bytes)?;
    let proc_path = CString::new(format!("/proc/self/fd/{fd}")).expect("no NUL");
    // SAFETY: as above; linkat gives the unnamed inode its name or fails
    // with EEXIST, leaving any existing file alone.
    let linked = unsafe {
        libc::linkat(
            libc::AT_FDCWD,
            proc_path.as_ptr(),
            libc::AT_FDCWD,
            c_path.as_ptr(),
            libc::AT_SYMLINK_FOLLOW,
        )
    };
    Ok(linked == 0)
}

/// `dir/.name.tmp.PID.N`: hidden, in the target folder so the rename never
/// crosses file systems, and unique per call (N counts calls) so that two
/// threads writing the same path (a frame listed twice in a split) never
/// share a temp file and rename it from under each other.
pub fn temp_path(path: &Path) -> PathBuf {
    static PID: std::sync::OnceLock<u32> = std::sync::OnceLock::new();
    static CALLS: AtomicUsize = AtomicUsize::new(0);
    let pid = *PID.get_or_init(std::process::id);
    let n = CALLS.fetch_add(1, Ordering::Relaxed);
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp.{pid}.{n}"))
}

/// Reads a whole (small) file: like `std::fs::read` without the `stat` for
/// a size hint, which matters when a command reads 15,000 files of 1 KB.
pub fn read_small(path: &Path) -> std::io::Result<Vec<u8>> {
    use std::io::Read;
    let mut buf = Vec::with_capacity(4096);
    std::fs::File::open(path)?.read_to_end(&mut buf)?;
    Ok(buf)
}

/// Whether two paths name the same existing folder.
pub fn same_dir(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_and_leaves_no_temp_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        // Same bytes again: the file is not replaced (same inode).
        use std::os::unix::fs::MetadataExt;
        let ino = std::fs::metadata(&p).unwrap().ino();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::metadata(&p).unwrap().ino(), ino);
        write_atomic(&p, b"three").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"three");
    }
}
