//! What a build without some of the library's Cargo features can still do,
//! and the errors of what it cannot (`tables`: polars, `plots`: plotters,
//! `submit`: zip; all on by default, off in the Python package).

/// The error of something that needs a feature this build left out: names
/// the feature, its crate and what to rebuild with.
pub fn missing(feature: &str, krate: &str, what: &str) -> anyhow::Error {
    anyhow::anyhow!(
        "{what} needs the `{feature}` feature ({krate}), which this build of kitti-prep leaves out; \
         rebuild with it (`cargo build --release`, whose defaults include it, or `--features {feature}`)"
    )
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
}
