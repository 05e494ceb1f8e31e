//! Bounds on the counts a user gives, checked before any work starts, and
//! the form numbers take in messages.
//!
//! A count on the command line (`--augment`, `--bootstrap`, `--copies`,
//! `--top-k`, a resolution) sizes memory, disk or time. Each has a limit
//! here, far above any real use and below what a typo (`--augment
//! 4294967296`) would need; above it a command stops with one line naming
//! the flag and the limit. What a run writes is also estimated and
//! checked against the free space of its output folder ([`fits_on_disk`]).
//! [docs/reliability.md](../docs/reliability.md) lists the limits.

use std::path::Path;

/// Largest `targets --augment` (copies of every frame written).
pub const MAX_AUGMENT_COPIES: u64 = 1000;
/// Largest `check-aug --copies` (transforms checked per frame).
pub const MAX_CHECK_COPIES: u64 = 1000;
/// Largest `eval --bootstrap` (resamples of the split's frames).
pub const MAX_BOOTSTRAP: u64 = 100_000;
/// Largest `kitti-train predict --top-k` (detections kept per frame).
pub const MAX_TOP_K: u64 = 1000;
/// Largest `targets --max-objects` (regression slots per frame).
pub const MAX_OBJECT_SLOTS: u64 = 10_000;
/// Largest width or height of a network input (`targets --resolution`).
pub const MAX_RESOLUTION: u64 = 8192;

/// `value` of `flag` if it is at most `max`, an error naming both otherwise.
pub fn at_most(flag: &str, value: u64, max: u64) -> anyhow::Result<u64> {
    if value > max {
        anyhow::bail!("{flag} {value} is above the limit of {max}");
    }
    Ok(value)
}

/// Bytes as a reader takes them in (`1.5 GiB`).
pub fn bytes(n: u64) -> String {
    const UNITS: [&str; 6] = ["bytes", "KiB", "MiB", "GiB", "TiB", "PiB"];
    let mut v = n as f64;
    let mut unit = 0;
    while v >= 1024.0 && unit + 1 < UNITS.len() {
        v /= 1024.0;
        unit += 1;
    }
    if unit == 0 {
        format!("{n} bytes")
    } else {
        format!("{v:.1} {}", UNITS[unit])
    }
}

/// The free space of the file system holding `path` (its nearest existing
/// ancestor), `None` where it cannot be asked.
pub fn free_space(path: &Path) -> Option<u64> {
    use std::ffi::CString;
    use std::os::unix::ffi::OsStrExt;
    let existing = crate::io::resolve(path)
        .ancestors()
        .find(|p| p.exists())?
        .to_path_buf();
    let c = CString::new(existing.as_os_str().as_bytes()).ok()?;
    let mut stat: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: a plain syscall on a NUL-terminated path into a zeroed struct.
    if unsafe { libc::statvfs(c.as_ptr(), &mut stat) } != 0 {
        return None;
    }
    Some((stat.f_bavail as u64).saturating_mul(stat.f_frsize as u64))
}

/// Refuses a run whose output (`what`, about `needed` bytes) would not fit
/// in the free space where `out` lies.
pub fn fits_on_disk(out: &Path, needed: u64, what: &str) -> anyhow::Result<()> {
    if let Some(free) = free_space(out) {
        if needed > free {
            anyhow::bail!(
                "{what} would take {} ({needed} bytes) and {} has {} free: nothing written",
                bytes(needed),
                out.display(),
                bytes(free)
            );
        }
    }
    Ok(())
}

/// A number as messages print it: plain decimals in the usual range, the
/// exponent form beyond (`1e300`, not a 301-digit integer; `1e-12`).
pub fn num(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 || !v.is_finite() || (1e-4..1e15).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_in_messages_stay_short() {
        assert_eq!(num(1e300), "1e300");
        assert_eq!(num(-2.5e20), "-2.5e20");
        assert_eq!(num(1.5e-9), "1.5e-9");
        assert_eq!(num(0.93), "0.93");
        assert_eq!(num(-10.0), "-10");
        assert_eq!(num(0.0), "0");
        assert_eq!(num(f64::INFINITY), "inf");
        assert_eq!(num(123456.75), "123456.75");
    }

    #[test]
    fn counts_above_their_limit_and_outputs_beyond_the_disk_are_refused() {
        assert_eq!(
            at_most("--augment", 1000, MAX_AUGMENT_COPIES).unwrap(),
            1000
        );
        let e = at_most("--augment", 4294967296, MAX_AUGMENT_COPIES).unwrap_err();
        assert_eq!(
            e.to_string(),
            "--augment 4294967296 is above the limit of 1000"
        );
        let dir = tempfile::tempdir().unwrap();
        let free = free_space(&dir.path().join("not/yet")).unwrap();
        assert!(free > 0);
        fits_on_disk(dir.path(), 1, "one byte").unwrap();
        let e = fits_on_disk(&dir.path().join("x"), u64::MAX, "the arrays").unwrap_err();
        assert!(e.to_string().contains("PiB"), "{e}");
        assert_eq!(bytes(512), "512 bytes");
        assert_eq!(bytes(3 << 30), "3.0 GiB");
    }
}
