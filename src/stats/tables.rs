//! The five tables of `kitti-prep stats`, computed from the object and
//! frame tables with polars group-bys.
//!
//! polars' eager `GroupBy` aggregations are used on purpose: the lazy
//! engine (0.55) always pulls in polars-stream, tokio and an HTTP/TLS stack
//! for cloud I/O this offline tool never does (see docs/stats.md, "Build
//! cost"). Their deprecation notes point to that lazy API, hence the
//! `allow(deprecated)` on [`aggregate`] only.

use polars::prelude::*;

/// One aggregation of [`aggregate`].
#[derive(Debug, Clone, Copy)]
pub enum Agg<'a> {
    /// Rows in the group.
    Count,
    Sum(&'a str),
    Mean(&'a str),
    Min(&'a str),
    Max(&'a str),
    /// Linear-interpolated quantile (numpy's default), nulls skipped.
    Quantile(&'a str, f64),
}

/// Groups `df` by `keys` (in order of first appearance) and computes each
/// named aggregation: the key columns, then one column per `(name, agg)`.
#[allow(deprecated)]
pub fn aggregate(df: &DataFrame, keys: &[&str], aggs: &[(&str, Agg)]) -> PolarsResult<DataFrame> {
    let gb = df.group_by_stable(keys.iter().copied())?;
    let mut cols = gb.keys();
    for &(name, agg) in aggs {
        let mut col = match agg {
            Agg::Count => gb.get_groups().group_count().into_column(),
            Agg::Sum(c) => last(gb.clone().select([c]).sum()?),
            Agg::Mean(c) => last(gb.clone().select([c]).mean()?),
            Agg::Min(c) => last(gb.clone().select([c]).min()?),
            Agg::Max(c) => last(gb.clone().select([c]).max()?),
            Agg::Quantile(c, q) => {
                last(gb.clone().select([c]).quantile(q, QuantileMethod::Linear)?)
            }
        };
        col.rename(name.into());
        cols.push(col);
    }
    DataFrame::new_infer_height(cols)
}

fn last(df: DataFrame) -> Column {
    df.columns().last().expect("aggregation result").clone()
}

fn sort(df: &DataFrame, by: &[&str]) -> PolarsResult<DataFrame> {
    df.sort(
        by.iter().copied(),
        SortMultipleOptions::default().with_maintain_order(true),
    )
}

/// Rows of `df` where `column` is not null.
pub fn non_null(df: &DataFrame, column: &str) -> PolarsResult<DataFrame> {
    df.filter(&df.column(column)?.is_not_null())
}

/// Rows of `df` whose boolean `column` is true.
pub fn where_true(df: &DataFrame, column: &str) -> PolarsResult<DataFrame> {
    let mask = df.column(column)?.bool()?.clone();
    df.filter(&mask)
}

/// A float column rounded to 1e-9, removing the binary noise of
/// differences such as 40.23 - 36.53 (= 3.6999999999999957).
fn cleaned(col: &Column) -> PolarsResult<Column> {
    let v: Vec<Option<f64>> = col
        .f64()?
        .iter()
        .map(|x| x.map(|x| (x * 1e9).round() / 1e9))
        .collect();
    Ok(Column::new(col.name().clone(), v))
}

/// A u32 0/1 column: whether string `column` equals `value`.
fn indicator(df: &DataFrame, column: &str, value: &str, name: &str) -> PolarsResult<Column> {
    let v: Vec<u32> = df
        .column(column)?
        .str()?
        .iter()
        .map(|s| u32::from(s == Some(value)))
        .collect();
    Ok(Column::new(name.into(), v))
}

/// A u32 0/1 column from a float predicate (nulls count as 0).
fn indicator_f64(
    df: &DataFrame,
    column: &str,
    name: &str,
    pred: impl Fn(f64) -> bool,
) -> PolarsResult<Column> {
    let v: Vec<u32> = df
        .column(column)?
        .f64()?
        .iter()
        .map(|x| u32::from(x.is_some_and(&pred)))
        .collect();
    Ok(Column::new(name.into(), v))
}

/// Table 1a: objects per class and devkit difficulty, plus an `all` row.
/// Columns `class, objects, easy, moderate, hard, unknown`.
pub fn class_difficulty(objects: &DataFrame) -> PolarsResult<DataFrame> {
    let levels = ["easy", "moderate", "hard", "unknown"];
    let mut df = objects.select(["class_rank", "class", "difficulty"])?;
    for l in levels {
        let c = indicator(&df, "difficulty", l, l)?;
        df.with_column(c)?;
    }
    let aggs: Vec<(&str, Agg)> = std::iter::once(("objects", Agg::Count))
        .chain(levels.iter().map(|l| (*l, Agg::Sum(l))))
        .collect();
    let by_class = sort(
        &aggregate(&df, &["class_rank", "class"], &aggs)?,
        &["class_rank"],
    )?;
    let mut all = df.clone();
    all.with_column(Column::new("class".into(), vec!["all"; df.height()]))?;
    all.with_column(Column::new(
        "class_rank".into(),
        vec![u32::MAX; df.height()],
    ))?;
    let total = aggregate(&all, &["class_rank", "class"], &aggs)?;
    let out = if df.height() > 0 {
        by_class.vstack(&total)?
    } else {
        by_class
    };
    out.drop("class_rank")
}

/// Table 1b: the frames, objects per frame and image sizes, as
/// `section, name, value` rows.
pub fn dataset_summary(
    frames: &DataFrame,
    objects: &DataFrame,
    frames_in_split: usize,
) -> PolarsResult<DataFrame> {
    let mut rows: Vec<(String, String, f64)> = Vec::new();
    let mut push = |s: &str, n: &str, v: f64| rows.push((s.into(), n.into(), v));
    push("frames", "in split", frames_in_split as f64);
    push("frames", "loaded", frames.height() as f64);
    push(
        "frames",
        "failed",
        (frames_in_split - frames.height().min(frames_in_split)) as f64,
    );
    push("objects", "objects (not DontCare)", objects.height() as f64);
    let per = frames.column("objects")?.u32()?;
    let dontcare = frames.column("dontcare")?.u32()?;
    push(
        "objects",
        "DontCare regions",
        dontcare.sum().unwrap_or(0) as f64,
    );
    push("objects per frame", "mean", per.mean().unwrap_or(f64::NAN));
    push(
        "objects per frame",
        "median",
        per.median().unwrap_or(f64::NAN),
    );
    push(
        "objects per frame",
        "min",
        per.min().map_or(f64::NAN, f64::from),
    );
    push(
        "objects per frame",
        "max",
        per.max().map_or(f64::NAN, f64::from),
    );
    push(
        "objects per frame",
        "frames without objects",
        per.iter().filter(|v| *v == Some(0)).count() as f64,
    );
    let sizes = sort(
        &aggregate(frames, &["image_w", "image_h"], &[("frames", Agg::Count)])?,
        &["image_w", "image_h"],
    )?;
    let (w, h, n) = (
        sizes.column("image_w")?.u32()?,
        sizes.column("image_h")?.u32()?,
        sizes.column("frames")?.idx()?,
    );
    for i in 0..sizes.height() {
        let name = format!("{}x{}", w.get(i).unwrap_or(0), h.get(i).unwrap_or(0));
        rows.push(("image size".into(), name, n.get(i).unwrap_or(0) as f64));
    }
    let sources = sort(
        &aggregate(frames, &["size_source"], &[("frames", Agg::Count)])?,
        &["size_source"],
    )?;
    let (s, n) = (
        sources.column("size_source")?.str()?,
        sources.column("frames")?.idx()?,
    );
    for i in 0..sources.height() {
        rows.push((
            "image size from".into(),
            s.get(i).unwrap_or("").into(),
            n.get(i).unwrap_or(0) as f64,
        ));
    }
    DataFrame::new(
        rows.len(),
        vec![
            Column::new(
                "section".into(),
                rows.iter().map(|r| r.0.clone()).collect::<Vec<_>>(),
            ),
            Column::new(
                "name".into(),
                rows.iter().map(|r| r.1.clone()).collect::<Vec<_>>(),
            ),
            Column::new("value".into(), rows.iter().map(|r| r.2).collect::<Vec<_>>()),
        ],
    )
}

/// Table 2a: objects per class and depth bin (`depth_from <= z <
/// depth_to`), with the share of the class. Columns `class, depth_from,
/// depth_to, count, share`.
pub fn depth_bins(selected: &DataFrame, bin_m: f64) -> PolarsResult<DataFrame> {
    let counts = sort(
        &aggregate(
            selected,
            &["class_rank", "class", "depth_bin"],
            &[("count", Agg::Count)],
        )?,
        &["class_rank", "depth_bin"],
    )?;
    let totals = aggregate(selected, &["class"], &[("n", Agg::Count)])?;
    let total_of = |class: &str| -> f64 {
        let (c, n) = (
            totals.column("class").unwrap().str().unwrap(),
            totals.column("n").unwrap().idx().unwrap(),
        );
        (0..totals.height())
            .find(|&i| c.get(i) == Some(class))
            .and_then(|i| n.get(i))
            .unwrap_or(0) as f64
    };
    let classes = counts.column("class")?.str()?;
    let starts = counts.column("depth_bin")?.f64()?;
    let n = counts.column("count")?.idx()?;
    let share: Vec<f64> = (0..counts.height())
        .map(|i| n.get(i).unwrap_or(0) as f64 / total_of(classes.get(i).unwrap_or("")))
        .collect();
    let to: Vec<Option<f64>> = starts.iter().map(|s| s.map(|s| s + bin_m)).collect();
    let mut out = counts.select(["class", "depth_bin", "count"])?;
    out.rename("depth_bin", "depth_from".into())?;
    out.with_column(Column::new("depth_to".into(), to))?;
    out.with_column(Column::new("share".into(), share))?;
    out.select(["class", "depth_from", "depth_to", "count", "share"])
}

/// Table 2b: depth percentiles per class, for all objects and for those
/// MonoDLE trains on. Columns `class, subset, count, mean, min, p05, p25,
/// median, p75, p95, max, within_40m, beyond_45m` (shares of `z <= 40`
/// and `z > 45`, the two the seed paper quotes).
pub fn depth_percentiles(selected: &DataFrame) -> PolarsResult<DataFrame> {
    let mut parts = Vec::new();
    for (subset, df) in [
        ("all", selected.clone()),
        ("monodle_kept", where_true(selected, "monodle_kept")?),
    ] {
        let mut df = df.select(["class_rank", "class", "z"])?;
        df.with_column(indicator_f64(&df, "z", "within_40m", |z| z <= 40.0)?)?;
        df.with_column(indicator_f64(&df, "z", "beyond_45m", |z| z > 45.0)?)?;
        let mut out = aggregate(
            &df,
            &["class_rank", "class"],
            &[
                ("count", Agg::Count),
                ("mean", Agg::Mean("z")),
                ("min", Agg::Min("z")),
                ("p05", Agg::Quantile("z", 0.05)),
                ("p25", Agg::Quantile("z", 0.25)),
                ("median", Agg::Quantile("z", 0.5)),
                ("p75", Agg::Quantile("z", 0.75)),
                ("p95", Agg::Quantile("z", 0.95)),
                ("max", Agg::Max("z")),
                ("within_40m", Agg::Mean("within_40m")),
                ("beyond_45m", Agg::Mean("beyond_45m")),
            ],
        )?;
        out.with_column(Column::new("subset".into(), vec![subset; out.height()]))?;
        out.with_column(Column::new(
            "subset_rank".into(),
            vec![u32::from(subset != "all"); out.height()],
        ))?;
        parts.push(out);
    }
    let mut all = parts[0].clone();
    all.vstack_mut(&parts[1])?;
    let all = sort(&all, &["class_rank", "subset_rank"])?;
    all.select([
        "class",
        "subset",
        "count",
        "mean",
        "min",
        "p05",
        "p25",
        "median",
        "p75",
        "p95",
        "max",
        "within_40m",
        "beyond_45m",
    ])
}

/// Table 3, the seed paper's "Depth values on the training set": for each
/// class, integer 2D height `h_px` and 3D height `H` (to the centimetre),
/// the depth range of its objects. Columns `class, h_px, H_m, count,
/// depth_min, depth_max, depth_diff`.
pub fn spread_same_h_big_h(selected: &DataFrame) -> PolarsResult<DataFrame> {
    let df = non_null(selected, "h_px")?;
    let g = sort(
        &aggregate(
            &df,
            &["class_rank", "class", "h_px", "H_cm"],
            &[
                ("count", Agg::Count),
                ("depth_min", Agg::Min("z")),
                ("depth_max", Agg::Max("z")),
            ],
        )?,
        &["class_rank", "h_px", "H_cm"],
    )?;
    let h_m: Vec<Option<f64>> = g
        .column("H_cm")?
        .i64()?
        .iter()
        .map(|c| c.map(|c| c as f64 / 100.0))
        .collect();
    let diff: Vec<Option<f64>> = g
        .column("depth_max")?
        .f64()?
        .iter()
        .zip(g.column("depth_min")?.f64()?.iter())
        .map(|(a, b)| Some(a? - b?))
        .collect();
    let mut out = g.select(["class", "h_px", "count", "depth_min", "depth_max"])?;
    out.with_column(Column::new("H_m".into(), h_m))?;
    out.with_column(cleaned(&Column::new("depth_diff".into(), diff))?)?;
    out.select([
        "class",
        "h_px",
        "H_m",
        "count",
        "depth_min",
        "depth_max",
        "depth_diff",
    ])
}

/// Mean 3D height of each class, to the centimetre (the paper's "avg."
/// column is the group at this height): `class, H_mean_m, H_avg_cm`.
pub fn class_mean_height(selected: &DataFrame) -> PolarsResult<DataFrame> {
    let mut g = aggregate(selected, &["class"], &[("H_mean_m", Agg::Mean("H_m"))])?;
    let cm: Vec<Option<i64>> = g
        .column("H_mean_m")?
        .f64()?
        .iter()
        .map(|m| m.map(crate::geometry::binning::centimetres))
        .collect();
    g.with_column(Column::new("H_avg_cm".into(), cm))?;
    Ok(g)
}

const EDGES: [&str; 4] = ["x1", "y1", "x2", "y2"];

/// Table 4: annotated against projected 2D boxes, by depth bin and by
/// truncation level. Columns `by, class, level, count, iou_mean,
/// iou_median, iou_p05`, then per edge `E_mean` (signed shift, projected
/// minus annotated, px) and `E_abs_median`.
pub fn misalignment(selected: &DataFrame) -> PolarsResult<DataFrame> {
    let df = non_null(selected, "iou")?;
    let mut names: Vec<String> = Vec::new();
    for e in EDGES {
        names.push(format!("{e}_mean"));
        names.push(format!("{e}_abs_median"));
    }
    let shift_cols: Vec<String> = EDGES.iter().map(|e| format!("shift_{e}")).collect();
    let abs_cols: Vec<String> = EDGES.iter().map(|e| format!("abs_shift_{e}")).collect();
    let mut aggs: Vec<(&str, Agg)> = vec![
        ("count", Agg::Count),
        ("iou_mean", Agg::Mean("iou")),
        ("iou_median", Agg::Quantile("iou", 0.5)),
        ("iou_p05", Agg::Quantile("iou", 0.05)),
    ];
    for k in 0..4 {
        aggs.push((&names[2 * k], Agg::Mean(&shift_cols[k])));
        aggs.push((&names[2 * k + 1], Agg::Quantile(&abs_cols[k], 0.5)));
    }
    let mut parts = Vec::new();
    for (by, order_col, label_col) in [
        ("depth", "coarse_bin", "coarse_label"),
        ("truncation", "truncation_level", "truncation_label"),
    ] {
        let g = sort(
            &aggregate(&df, &["class_rank", "class", order_col, label_col], &aggs)?,
            &["class_rank", order_col],
        )?;
        let mut g = g.drop(order_col)?.drop("class_rank")?;
        g.rename(label_col, "level".into())?;
        g.with_column(Column::new("by".into(), vec![by; g.height()]))?;
        let mut cols: Vec<&str> = vec!["by", "class", "level"];
        cols.extend(aggs.iter().map(|a| a.0));
        parts.push(g.select(cols)?);
    }
    let mut out = parts[0].clone();
    out.vstack_mut(&parts[1])?;
    Ok(out)
}

/// The formula variants of table 5: output name and error column.
pub const VARIANTS: [(&str, &str); 4] = [
    ("eq1_full", "err_eq1"),
    ("eq3_v1", "err_eq3"),
    ("eq2_v2", "err_eq2"),
    ("exact", "err_exact"),
];

/// Table 5a: absolute error of each depth formula against the labelled z,
/// by class, depth bin (plus an `all` bin) and whether the projected box is
/// the uncut projection (`unclipped`) or was cut by the image or the near
/// plane (`clipped`). Columns `class, depth, boxes, variant, count,
/// median, mean, p95`.
pub fn formula_error(selected: &DataFrame) -> PolarsResult<DataFrame> {
    let mut parts: Vec<DataFrame> = Vec::new();
    for (vi, (variant, err)) in VARIANTS.iter().enumerate() {
        let df = non_null(selected, err)?;
        let mut all_bins = df.clone();
        all_bins.with_column(Column::new(
            "coarse_bin".into(),
            vec![f64::INFINITY; df.height()],
        ))?;
        all_bins.with_column(Column::new("coarse_label".into(), vec!["all"; df.height()]))?;
        for d in [df, all_bins] {
            let mut g = aggregate(
                &d,
                &[
                    "class_rank",
                    "class",
                    "coarse_bin",
                    "coarse_label",
                    "unclipped",
                ],
                &[
                    ("count", Agg::Count),
                    ("median", Agg::Quantile(err, 0.5)),
                    ("mean", Agg::Mean(err)),
                    ("p95", Agg::Quantile(err, 0.95)),
                ],
            )?;
            g.with_column(Column::new("variant".into(), vec![*variant; g.height()]))?;
            g.with_column(Column::new(
                "variant_rank".into(),
                vec![vi as u32; g.height()],
            ))?;
            parts.push(g);
        }
    }
    let mut all = parts[0].clone();
    for p in &parts[1..] {
        all.vstack_mut(p)?;
    }
    let mut all = all.sort(
        ["class_rank", "coarse_bin", "unclipped", "variant_rank"],
        SortMultipleOptions::default()
            .with_order_descending_multi([false, false, true, false])
            .with_maintain_order(true),
    )?;
    let boxes: Vec<&str> = all
        .column("unclipped")?
        .bool()?
        .iter()
        .map(|u| {
            if u == Some(true) {
                "unclipped"
            } else {
                "clipped"
            }
        })
        .collect();
    all.with_column(Column::new("boxes".into(), boxes))?;
    all.rename("coarse_label", "depth".into())?;
    all.select([
        "class", "depth", "boxes", "variant", "count", "median", "mean", "p95",
    ])
}

/// Table 5b: objects per geometric case (of the labelled box, in P2's
/// frame), how many have all four estimates, how many of those are
/// unclipped, and each variant's median absolute error. Columns `class,
/// case, count, with_estimates, unclipped, eq1_full_median, eq3_v1_median,
/// eq2_v2_median, exact_median`.
pub fn formula_cases(selected: &DataFrame) -> PolarsResult<DataFrame> {
    let mut df = non_null(selected, "case")?;
    let has: Vec<u32> = df
        .column("err_exact")?
        .is_not_null()
        .iter()
        .map(|b| u32::from(b == Some(true)))
        .collect();
    let unclipped: Vec<u32> = df
        .column("unclipped")?
        .bool()?
        .iter()
        .zip(has.iter())
        .map(|(u, h)| u32::from(u == Some(true) && *h == 1))
        .collect();
    df.with_column(Column::new("has_estimates".into(), has))?;
    df.with_column(Column::new("is_unclipped".into(), unclipped))?;
    let medians: Vec<String> = VARIANTS
        .iter()
        .map(|(v, _)| format!("{v}_median"))
        .collect();
    let mut aggs: Vec<(&str, Agg)> = vec![
        ("count", Agg::Count),
        ("with_estimates", Agg::Sum("has_estimates")),
        ("unclipped", Agg::Sum("is_unclipped")),
    ];
    for (k, (_, err)) in VARIANTS.iter().enumerate() {
        aggs.push((&medians[k], Agg::Quantile(err, 0.5)));
    }
    let g = sort(
        &aggregate(&df, &["class_rank", "class", "case"], &aggs)?,
        &["class_rank", "case"],
    )?;
    g.drop("class_rank")
}
