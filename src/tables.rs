//! Typed tables on disk: a table written as CSV is saved as Parquet with
//! declared column types ([`ColumnType`]), never inferred from the text.
//! `targets`' object table, `eval --matches` and `depth-eval`'s object
//! table all go through [`write_csv_as_parquet`]; without the `tables`
//! feature (polars) it is an error naming the file.

use std::path::Path;

/// The type of a table column: the Parquet file is read from the CSV with
/// these types, so no value can change a column's type (a score of `1e20`
/// stays a float).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColumnType {
    /// 64-bit integers.
    Int,
    /// 64-bit floats; empty where undefined.
    Float,
    /// Text; empty for none.
    Text,
}

/// A table written as CSV (header first) saved as Parquet at `path` with
/// the given column types: a column keeps its type whatever its values,
/// empty fields become nulls and ids stay strings.
pub fn write_csv_as_parquet(
    csv_bytes: &[u8],
    columns: &[(&str, ColumnType)],
    path: &Path,
) -> anyhow::Result<()> {
    #[cfg(feature = "tables")]
    {
        use polars::prelude::*;
        use std::sync::Arc;
        let schema = Schema::from_iter(columns.iter().map(|&(name, kind)| {
            let dtype = match kind {
                ColumnType::Int => DataType::Int64,
                ColumnType::Float => DataType::Float64,
                ColumnType::Text => DataType::String,
            };
            Field::new(name.into(), dtype)
        }));
        let df = CsvReadOptions::default()
            .with_has_header(true)
            .with_schema(Some(Arc::new(schema)))
            .into_reader_with_file_handle(std::io::Cursor::new(csv_bytes.to_vec()))
            .finish()
            .map_err(|e| anyhow::anyhow!("{}: table: {e}", path.display()))?;
        write_parquet(&df, path)
    }
    #[cfg(not(feature = "tables"))]
    {
        let _ = (csv_bytes, columns);
        Err(crate::features::missing(
            "tables",
            "polars",
            &format!("{}: writing Parquet", path.display()),
        ))
    }
}

/// A data frame as Parquet, encoded in memory and written atomically.
#[cfg(feature = "tables")]
pub fn write_parquet(df: &polars::prelude::DataFrame, path: &Path) -> anyhow::Result<()> {
    use anyhow::Context as _;
    use polars::prelude::ParquetWriter;
    let mut buf = Vec::new();
    ParquetWriter::new(&mut buf)
        .finish(&mut df.clone())
        .map_err(|e| anyhow::anyhow!("{}: cannot encode Parquet: {e}", path.display()))?;
    crate::io::write_atomic(path, &buf).with_context(|| format!("{}: cannot write", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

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

    #[cfg(feature = "tables")]
    #[test]
    fn the_declared_types_are_kept_whatever_the_values() {
        use polars::prelude::*;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.parquet");
        let csv = b"id,score,n\n000001,1e20,3\n000002,,4\n";
        let columns = [
            ("id", ColumnType::Text),
            ("score", ColumnType::Float),
            ("n", ColumnType::Int),
        ];
        write_csv_as_parquet(csv, &columns, &path).unwrap();
        let df = ParquetReader::new(std::fs::File::open(&path).unwrap())
            .finish()
            .unwrap();
        assert_eq!(df.column("id").unwrap().dtype(), &DataType::String);
        assert_eq!(
            df.column("id").unwrap().str().unwrap().get(0),
            Some("000001")
        );
        assert_eq!(df.column("score").unwrap().dtype(), &DataType::Float64);
        assert_eq!(df.column("score").unwrap().null_count(), 1);
        assert_eq!(df.column("n").unwrap().dtype(), &DataType::Int64);
    }
}
