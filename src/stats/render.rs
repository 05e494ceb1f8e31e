//! Tables out: Markdown and JSON for the terminal, CSV and Parquet files
//! (written by polars into memory, then atomically to disk).

use anyhow::Context as _;
use std::path::Path;

use polars::prelude::*;
use serde_json::{Map, Value};

use crate::io::write_atomic;
use crate::tables::write_parquet;

/// How floats are printed in Markdown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FloatStyle {
    pub decimals: usize,
    /// Print integral floats without decimals (for mixed count/mean columns).
    pub integral_as_int: bool,
}

impl FloatStyle {
    pub const fn fixed(decimals: usize) -> Self {
        FloatStyle {
            decimals,
            integral_as_int: false,
        }
    }
}

fn cell(v: &AnyValue, style: FloatStyle) -> String {
    match v {
        AnyValue::Null => "-".into(),
        AnyValue::Float64(f) => float(*f, style),
        AnyValue::Float32(f) => float(*f as f64, style),
        AnyValue::String(s) => s.to_string(),
        AnyValue::StringOwned(s) => s.to_string(),
        AnyValue::Boolean(b) => b.to_string(),
        other => other.to_string(),
    }
}

fn float(f: f64, style: FloatStyle) -> String {
    if f.is_nan() {
        "-".into()
    } else if style.integral_as_int && f.fract() == 0.0 && f.abs() < 1e15 {
        format!("{f:.0}")
    } else {
        format!("{f:.*}", style.decimals)
    }
}

fn is_numeric(dtype: &DataType) -> bool {
    dtype.is_primitive_numeric()
}

/// A GitHub-flavoured Markdown table of `df`; numbers right-aligned.
pub fn markdown(df: &DataFrame, style: FloatStyle) -> String {
    let cols = df.columns();
    let mut s = String::new();
    s.push('|');
    for c in cols {
        s.push_str(&format!(" {} |", c.name()));
    }
    s.push_str("\n|");
    for c in cols {
        s.push_str(if is_numeric(c.dtype()) {
            "---:|"
        } else {
            "---|"
        });
    }
    s.push('\n');
    for i in 0..df.height() {
        s.push('|');
        for c in cols {
            let v = c.get(i).unwrap_or(AnyValue::Null);
            s.push_str(&format!(" {} |", cell(&v, style)));
        }
        s.push('\n');
    }
    s
}

fn json_value(v: &AnyValue) -> Value {
    match v {
        AnyValue::Null => Value::Null,
        AnyValue::Boolean(b) => Value::Bool(*b),
        AnyValue::String(s) => Value::String(s.to_string()),
        AnyValue::StringOwned(s) => Value::String(s.to_string()),
        AnyValue::Float64(f) => serde_json::Number::from_f64(*f).map_or(Value::Null, Value::Number),
        AnyValue::Float32(f) => {
            serde_json::Number::from_f64(*f as f64).map_or(Value::Null, Value::Number)
        }
        AnyValue::UInt8(x) => Value::from(*x),
        AnyValue::UInt16(x) => Value::from(*x),
        AnyValue::UInt32(x) => Value::from(*x),
        AnyValue::UInt64(x) => Value::from(*x),
        AnyValue::Int8(x) => Value::from(*x),
        AnyValue::Int16(x) => Value::from(*x),
        AnyValue::Int32(x) => Value::from(*x),
        AnyValue::Int64(x) => Value::from(*x),
        other => Value::String(other.to_string()),
    }
}

/// The rows of `df` as JSON objects (NaN becomes null).
pub fn json_rows(df: &DataFrame) -> Value {
    let cols = df.columns();
    Value::Array(
        (0..df.height())
            .map(|i| {
                let mut m = Map::new();
                for c in cols {
                    let v = c.get(i).unwrap_or(AnyValue::Null);
                    m.insert(c.name().to_string(), json_value(&v));
                }
                Value::Object(m)
            })
            .collect(),
    )
}

/// Writes `df` as `DIR/NAME.csv` and `DIR/NAME.parquet`.
pub fn write_table(df: &DataFrame, dir: &Path, name: &str) -> anyhow::Result<()> {
    write_csv(df, &dir.join(format!("{name}.csv")))?;
    write_parquet(df, &dir.join(format!("{name}.parquet")))
}

pub fn write_csv(df: &DataFrame, path: &Path) -> anyhow::Result<()> {
    let mut buf = Vec::new();
    CsvWriter::new(&mut buf)
        .include_header(true)
        .finish(&mut df.clone())
        .map_err(|e| anyhow::anyhow!("{}: cannot encode CSV: {e}", path.display()))?;
    write_atomic(path, &buf).with_context(|| format!("{}: cannot write", path.display()))
}
