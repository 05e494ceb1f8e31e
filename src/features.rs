//! What a build without some of the library's Cargo features can still do,
//! and the errors of what it cannot (`tables`: polars, `plots`: plotters,
//! `submit`: zip; all on by default, off in the Python package).

use std::path::Path;

use crate::targets::objects::ColumnType;

/// The error of something that needs a feature this build left out: names
/// the feature, its crate and what to rebuild with.
pub fn missing(feature: &str, krate: &str, what: &str) -> anyhow::Error {
    anyhow::anyhow!(
        "{what} needs the `{feature}` feature ({krate}), which this build of kitti-prep leaves out; \
         rebuild with it (`cargo build --release`, whose defaults include it, or `--features {feature}`)"
    )
}

/// A table written as CSV (header first) saved as Parquet with the given
/// column types (see `stats::render::write_csv_as_parquet`); without the
/// `tables` feature, an error naming the file.
pub fn write_csv_as_parquet(
    csv_bytes: &[u8],
    columns: &[(&str, ColumnType)],
    path: &Path,
) -> anyhow::Result<()> {
    #[cfg(feature = "tables")]
    {
        crate::stats::render::write_csv_as_parquet(csv_bytes, columns, path)
    }
    #[cfg(not(feature = "tables"))]
    {
        let _ = (csv_bytes, columns);
        Err(missing(
            "tables",
            "polars",
            &format!("{}: writing Parquet", path.display()),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_feature_is_named_with_what_to_rebuild() {
        let e = missing("tables", "polars", "stats").to_string();
        assert!(
            e.starts_with("stats needs the `tables` feature (polars)"),
            "{e}"
        );
        assert!(e.contains("--features tables"), "{e}");
    }

    #[cfg(not(feature = "tables"))]
    #[test]
    fn parquet_without_tables_is_refused_with_the_file_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.parquet");
        let e = write_csv_as_parquet(b"a\n1\n", &[("a", ColumnType::Int)], &path)
            .unwrap_err()
            .to_string();
        assert!(e.contains("t.parquet") && e.contains("`tables`"), "{e}");
        assert!(!path.exists());
    }
}
