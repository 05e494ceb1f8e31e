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

/// Whether standard output was closed when the process started, as
/// [`record_stdout_at_start`] saw it.
static STDOUT_CLOSED_AT_START: std::sync::atomic::AtomicBool =
    std::sync::atomic::AtomicBool::new(false);

/// Records whether standard output is open. It must run before Rust's
/// runtime starts: that reopens a closed standard descriptor on
/// `/dev/null`, read-write, which cannot be told apart from a `/dev/null`
/// a caller gave on purpose (Python's `subprocess.DEVNULL` opens it
/// read-write too). The binaries run it from a constructor in
/// `.init_array` (`src/main.rs`), before `main`.
pub extern "C" fn record_stdout_at_start() {
    // SAFETY: F_GETFL only reads the descriptor's flags.
    let flags = unsafe { libc::fcntl(libc::STDOUT_FILENO, libc::F_GETFL) };
    let closed = flags == -1 && std::io::Error::last_os_error().raw_os_error() == Some(libc::EBADF);
    STDOUT_CLOSED_AT_START.store(closed, std::sync::atomic::Ordering::Relaxed);
}

/// Whether standard output was closed when the process started
/// (`kitti-prep validate R >&-`): every write would vanish. Known only where
/// the binary recorded it before `main` ([`record_stdout_at_start`]);
/// otherwise `false`.
pub fn stdout_closed() -> bool {
    STDOUT_CLOSED_AT_START.load(std::sync::atomic::Ordering::Relaxed)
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
    match std::fs::metadata(path) {
        // Only a regular file is replaced: a rename over a FIFO or a
        // device node (`/dev/full`) would put a file in its place.
        Ok(m) if !m.is_file() && !m.is_dir() => {
            return Err(std::io::Error::other(
                "not a regular file: kitti-prep replaces only regular files",
            ))
        }
        Ok(m)
            if m.len() == bytes.len() as u64 && read_small(path).is_ok_and(|old| old == bytes) =>
        {
            return Ok(());
        }
        _ => {}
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

/// `path` made absolute and resolved through symlinks as far as it exists,
/// the rest (not created yet) appended with `.` and `..` folded, so that a
/// path and any spelling of it through links compare equal.
pub fn resolve(path: &Path) -> PathBuf {
    use std::path::Component;
    let absolute = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir()
            .unwrap_or_else(|_| PathBuf::from("/"))
            .join(path)
    };
    let mut existing = absolute.as_path();
    let mut rest: Vec<Component> = Vec::new();
    let base = loop {
        if let Ok(c) = existing.canonicalize() {
            break c;
        }
        match (existing.parent(), existing.components().next_back()) {
            (Some(parent), Some(last)) => {
                rest.push(last);
                existing = parent;
            }
            _ => break PathBuf::from("/"),
        }
    };
    let mut out = base;
    for c in rest.into_iter().rev() {
        match c {
            Component::ParentDir => {
                out.pop();
            }
            Component::CurDir => {}
            other => out.push(other),
        }
    }
    out
}

/// The one guard of every output path: refuses `output` (given as `flag`)
/// when it is an input, lies inside an input folder, or contains an input
/// (folders and files alike, compared after [`resolve`]), so no flag can
/// make a command write over or into what it reads.
///
/// It also refuses an existing output that is neither a regular file nor
/// a folder (a FIFO, a device node such as `/dev/full`, a socket), followed
/// through symlinks: kitti-prep replaces only regular files, `--force`
/// included. [`check_output`] adds the check that an existing output is
/// of the kind written (a file or a folder).
pub fn refuse_overlap(flag: &str, output: &Path, inputs: &[&Path]) -> anyhow::Result<()> {
    if let Some(what) = special_file(output) {
        anyhow::bail!(
            "{flag} {} is {what}: kitti-prep replaces only regular files and writes only into folders",
            output.display()
        );
    }
    let out = resolve(output);
    for input in inputs {
        let inp = resolve(input);
        let how = if out == inp {
            "is the input"
        } else if out.starts_with(&inp) {
            "is inside the input"
        } else if inp.starts_with(&out) {
            "contains the input"
        } else {
            continue;
        };
        anyhow::bail!(
            "{flag} {} {how} {}: kitti-prep never writes into its inputs",
            output.display(),
            input.display()
        );
    }
    Ok(())
}

/// What an output flag names: a file written whole (a zip, a CSV) or a
/// folder written into (a run, a result folder).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputKind {
    File,
    Dir,
}

/// The guard of every output flag of every command of the workspace
/// (kitti-prep, kitti-train, the Python package): [`refuse_overlap`] with
/// the inputs the command reads, and, when `output` exists, that it is of
/// the `kind` written (a folder where files are written into, a regular
/// file where a file replaces it). Called before any work, so a wrong
/// `--out` fails in a second, not after the tables are printed.
pub fn check_output(
    flag: &str,
    output: &Path,
    kind: OutputKind,
    inputs: &[&Path],
) -> anyhow::Result<()> {
    refuse_overlap(flag, output, inputs)?;
    if let Ok(meta) = std::fs::metadata(output) {
        match kind {
            OutputKind::Dir if !meta.is_dir() => anyhow::bail!(
                "{flag} {} is a file, not a folder: give a folder (it is created if missing)",
                output.display()
            ),
            OutputKind::File if meta.is_dir() => anyhow::bail!(
                "{flag} {} is a folder, not a file: give the path of the file to write",
                output.display()
            ),
            _ => {}
        }
    }
    Ok(())
}

/// Whether a folder holds anything (a run folder kept unless `--force`).
pub fn non_empty_dir(dir: &Path) -> bool {
    std::fs::read_dir(dir).is_ok_and(|mut entries| entries.next().is_some())
}

/// What an existing path is when it is neither a regular file nor a
/// folder (through symlinks), `None` otherwise or when it does not exist.
fn special_file(path: &Path) -> Option<&'static str> {
    use std::os::unix::fs::FileTypeExt;
    let t = std::fs::metadata(path).ok()?.file_type();
    if t.is_file() || t.is_dir() {
        None
    } else if t.is_fifo() {
        Some("a FIFO (named pipe)")
    } else if t.is_char_device() || t.is_block_device() {
        Some("a device node")
    } else if t.is_socket() {
        Some("a socket")
    } else {
        Some("not a regular file")
    }
}

/// A folder built beside its final place and published whole: `targets`
/// writes a run into `PARENT/.NAME.tmp.PID`, then [`StagingDir::publish`]
/// swaps it with `PARENT/NAME` in one `renameat2(RENAME_EXCHANGE)` (a plain
/// rename when there was none), so a reader sees the previous run or the
/// new one, never a mix. Dropped unpublished (an error, a panic), it is
/// removed; one left by a killed run is removed by the next run.
#[derive(Debug)]
pub struct StagingDir {
    path: PathBuf,
    target: PathBuf,
    published: bool,
}

impl StagingDir {
    /// Creates the staging folder for `parent/name`, first removing the
    /// staging folders of earlier runs that are no longer running.
    pub fn new(parent: &Path, name: &str) -> anyhow::Result<StagingDir> {
        use anyhow::Context as _;
        let prefix = format!(".{name}.tmp.");
        for entry in std::fs::read_dir(parent)
            .with_context(|| format!("{}: cannot list", parent.display()))?
            .flatten()
        {
            let file_name = entry.file_name();
            let Some(pid) = file_name
                .to_str()
                .and_then(|n| n.strip_prefix(&prefix))
                .and_then(|p| p.parse::<u32>().ok())
            else {
                continue;
            };
            if !process_alive(pid) {
                std::fs::remove_dir_all(entry.path()).with_context(|| {
                    format!(
                        "{}: cannot remove a stale staging folder",
                        entry.path().display()
                    )
                })?;
            }
        }
        let path = parent.join(format!("{prefix}{}", std::process::id()));
        if path.exists() {
            std::fs::remove_dir_all(&path)
                .with_context(|| format!("{}: cannot remove", path.display()))?;
        }
        std::fs::create_dir(&path).with_context(|| format!("{}: cannot create", path.display()))?;
        Ok(StagingDir {
            path,
            target: parent.join(name),
            published: false,
        })
    }

    /// Where to write.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Where the folder goes.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Puts the staging folder in the target's place and removes what was
    /// there.
    pub fn publish(mut self) -> anyhow::Result<()> {
        use anyhow::Context as _;
        let context = || format!("{}: cannot publish the run", self.target.display());
        if self.target.symlink_metadata().is_ok() {
            if exchange(&self.path, &self.target).is_err() {
                // No RENAME_EXCHANGE on this file system: move the old run
                // aside first (a reader may briefly find no folder).
                let aside = self.path.with_extension("old");
                std::fs::rename(&self.target, &aside).with_context(context)?;
                std::fs::rename(&self.path, &self.target).with_context(context)?;
                self.published = true;
                return std::fs::remove_dir_all(&aside).with_context(context);
            }
            // The previous run now sits at the staging path.
            std::fs::remove_dir_all(&self.path).with_context(context)?;
        } else {
            std::fs::rename(&self.path, &self.target).with_context(context)?;
        }
        self.published = true;
        Ok(())
    }
}

impl Drop for StagingDir {
    fn drop(&mut self) {
        if !self.published {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// Swaps two existing paths atomically (Linux `renameat2`).
#[cfg(target_os = "linux")]
fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
    use std::ffi::CString;
    use std::os::unix::ffi::OsStrExt;
    let to_c = |p: &Path| {
        CString::new(p.as_os_str().as_bytes())
            .map_err(|_| std::io::Error::from(std::io::ErrorKind::InvalidInput))
    };
    let (ca, cb) = (to_c(a)?, to_c(b)?);
    // SAFETY: a plain syscall on two NUL-terminated paths.
    let rc = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            ca.as_ptr(),
            libc::AT_FDCWD,
            cb.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

#[cfg(not(target_os = "linux"))]
fn exchange(_: &Path, _: &Path) -> std::io::Result<()> {
    Err(std::io::Error::from(std::io::ErrorKind::Unsupported))
}

/// Whether a process with this id is running (a stale temporary file or
/// folder names the process that wrote it).
pub fn process_alive(pid: u32) -> bool {
    if pid == std::process::id() {
        return true;
    }
    // SAFETY: signal 0 only checks that the process exists.
    let rc = unsafe { libc::kill(pid as libc::pid_t, 0) };
    rc == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// Removes the temporary files that killed runs left in `dir`
/// (`.NAME.tmp.PID.N`, see [`temp_path`]) whose process is gone.
pub fn remove_stale_temp_files(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        if !name.starts_with('.') {
            continue;
        }
        let mut parts = name.rsplitn(3, '.');
        let (Some(_n), Some(pid), Some(rest)) = (parts.next(), parts.next(), parts.next()) else {
            continue;
        };
        let Ok(pid) = pid.parse::<u32>() else {
            continue;
        };
        if rest.ends_with(".tmp") && !process_alive(pid) {
            let _ = std::fs::remove_file(entry.path());
        }
    }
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
    fn outputs_on_inside_or_around_inputs_are_refused_through_symlinks() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("kitti");
        let labels = root.join("training/label_2");
        std::fs::create_dir_all(&labels).unwrap();
        let split = root.join("ImageSets/val.txt");
        std::fs::create_dir_all(split.parent().unwrap()).unwrap();
        std::fs::write(&split, "000000\n").unwrap();
        let link = dir.path().join("link");
        std::os::unix::fs::symlink(&labels, &link).unwrap();
        let inputs = [labels.as_path(), split.as_path()];
        let refused = |out: &Path| {
            refuse_overlap("--out", out, &inputs)
                .map_err(|e| e.to_string())
                .unwrap_err()
        };
        assert!(refused(&labels).contains("is the input"));
        assert!(refused(&link).contains("is the input"));
        assert!(refused(&link.join("new/deeper")).contains("is inside the input"));
        assert!(refused(&root.join("training")).contains("contains the input"));
        assert!(refused(&split).contains("is the input"));
        assert!(refused(&root.join("training/label_2/../label_2/x.csv")).contains("inside"));
        // Beside the inputs is fine, existing or not.
        for ok in [
            root.join("training/label_2_fixed"),
            dir.path().join("out/a"),
        ] {
            refuse_overlap("--out", &ok, &inputs).unwrap();
        }
    }

    #[test]
    fn a_staging_folder_replaces_the_old_run_whole_and_cleans_up() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("train");
        std::fs::create_dir(&target).unwrap();
        std::fs::write(target.join("old.npy"), b"old").unwrap();
        // A folder left by a run that no longer exists (an id above any
        // pid_max, 2^22 on Linux).
        let stale = dir.path().join(".train.tmp.4194999");
        std::fs::create_dir(&stale).unwrap();
        let staging = StagingDir::new(dir.path(), "train").unwrap();
        assert!(!stale.exists());
        std::fs::write(staging.path().join("new.npy"), b"new").unwrap();
        // Until published, readers see the old run only.
        assert!(target.join("old.npy").is_file());
        staging.publish().unwrap();
        assert!(target.join("new.npy").is_file() && !target.join("old.npy").exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        // Dropped without publishing: removed, the published run kept.
        let staging = StagingDir::new(dir.path(), "train").unwrap();
        let path = staging.path().to_path_buf();
        drop(staging);
        assert!(!path.exists() && target.join("new.npy").is_file());
    }

    #[test]
    fn stale_temp_files_of_dead_runs_are_removed_and_live_ones_kept() {
        let dir = tempfile::tempdir().unwrap();
        let dead = dir.path().join(".000001.txt.tmp.4194999.0");
        let live = temp_path(&dir.path().join("000002.txt"));
        let label = dir.path().join("000003.txt");
        for p in [&dead, &live, &label] {
            std::fs::write(p, b"x").unwrap();
        }
        remove_stale_temp_files(dir.path());
        assert!(!dead.exists() && live.exists() && label.exists());
    }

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
