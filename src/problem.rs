//! Problems found in input files: what, where (file, line, field) and how bad.

use serde::Serialize;
use std::fmt;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Severity {
    Error,
    Warning,
}

impl Severity {
    pub fn as_str(&self) -> &'static str {
        match self {
            Severity::Error => "error",
            Severity::Warning => "warning",
        }
    }
}

/// A problem tied to a line of a file that is not known yet, as the pure
/// parsers report it; [`LineProblem::in_file`] places it.
#[derive(Debug, Clone, PartialEq)]
pub struct LineProblem {
    pub severity: Severity,
    /// A stable, machine-readable name of the check that failed.
    pub check: &'static str,
    /// 1-based line number, `None` for a whole-file problem.
    pub line: Option<usize>,
    /// The field's name as the KITTI format names it (`x1`, `P2`, ...).
    pub field: Option<String>,
    pub message: String,
}

impl LineProblem {
    pub fn error(
        check: &'static str,
        line: Option<usize>,
        field: Option<&str>,
        message: impl Into<String>,
    ) -> Self {
        LineProblem {
            severity: Severity::Error,
            check,
            line,
            field: field.map(str::to_owned),
            message: message.into(),
        }
    }

    pub fn warning(
        check: &'static str,
        line: Option<usize>,
        field: Option<&str>,
        message: impl Into<String>,
    ) -> Self {
        LineProblem {
            severity: Severity::Warning,
            check,
            line,
            field: field.map(str::to_owned),
            message: message.into(),
        }
    }

    pub fn in_file(self, file: &Path, frame: Option<&str>) -> Problem {
        Problem {
            severity: self.severity,
            check: self.check,
            file: Some(file.to_path_buf()),
            line: self.line,
            field: self.field,
            frame: frame.map(str::to_owned),
            message: self.message,
        }
    }
}

/// A located problem, as reports print it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Problem {
    pub severity: Severity,
    pub check: &'static str,
    pub file: Option<PathBuf>,
    pub line: Option<usize>,
    pub field: Option<String>,
    pub frame: Option<String>,
    pub message: String,
}

impl Problem {
    pub fn new(
        severity: Severity,
        check: &'static str,
        file: Option<&Path>,
        message: impl Into<String>,
    ) -> Self {
        Problem {
            severity,
            check,
            file: file.map(Path::to_path_buf),
            line: None,
            field: None,
            frame: None,
            message: message.into(),
        }
    }
}

/// `file:line: severity[check]: field: message`, the layout compilers use,
/// so editors can jump to the spot.
/// `text` with its control characters escaped (`\n`, `\t`, `\u{1b}`),
/// so that a problem stays on one line whatever a file is named.
pub fn one_line(text: &str) -> std::borrow::Cow<'_, str> {
    if !text.chars().any(char::is_control) {
        return text.into();
    }
    text.chars()
        .map(|c| {
            if c.is_control() {
                c.escape_default().to_string()
            } else {
                c.to_string()
            }
        })
        .collect::<String>()
        .into()
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(file) = &self.file {
            write!(f, "{}", one_line(&file.display().to_string()))?;
            if let Some(line) = self.line {
                write!(f, ":{line}")?;
            }
            write!(f, ": ")?;
        }
        write!(f, "{}[{}]: ", self.severity.as_str(), self.check)?;
        if let Some(field) = &self.field {
            write!(f, "field {field}: ")?;
        }
        write!(f, "{}", one_line(&self.message))
    }
}
