//! The PNG plots of `kitti-prep stats`, drawn with plotters into memory
//! (embedded font, see `crate::plot`) and written atomically.

use std::io::Cursor;
use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use polars::prelude::*;

use super::objects::class_rank;
use super::tables::{aggregate, non_null, Agg, VARIANTS};
use crate::io::write_atomic;
use crate::plot::{register_fonts, FONT_FAMILY};

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

const TITLE: u32 = 30;
const CAPTION: u32 = 24;
const AXIS_DESC: u32 = 22;
const TICKS: u32 = 18;

/// Draws into an RGB buffer of `size` and writes it as a PNG.
fn render_png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Area) -> Result<(), String>,
) -> Result<(), String> {
    register_fonts();
    let mut buf = vec![255u8; (size.0 * size.1 * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        draw(&root)?;
        root.present().map_err(|e| e.to_string())?;
    }
    let img = image::RgbImage::from_raw(size.0, size.1, buf).ok_or("bad plot buffer size")?;
    let mut png = Cursor::new(Vec::new());
    img.write_to(&mut png, image::ImageFormat::Png)
        .map_err(|e| format!("{}: cannot encode PNG: {e}", path.display()))?;
    write_atomic(path, png.get_ref()).map_err(|e| format!("{}: cannot write: {e}", path.display()))
}

fn class_colour(class: &str) -> RGBColor {
    match class {
        "Car" => RGBColor(31, 119, 180),
        "Pedestrian" => RGBColor(214, 39, 40),
        "Cyclist" => RGBColor(44, 160, 44),
        "Van" => RGBColor(255, 127, 14),
        "Truck" => RGBColor(148, 103, 189),
        "Person_sitting" => RGBColor(140, 86, 75),
        "Tram" => RGBColor(227, 119, 194),
        _ => RGBColor(90, 90, 90),
    }
}

fn variant_colour(k: usize) -> RGBColor {
    [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(214, 39, 40),
        RGBColor(0, 0, 0),
    ][k % 4]
}

/// A viridis-like ramp (five anchors of matplotlib's viridis, linearly
/// interpolated) for `t` in [0, 1].
pub fn ramp(t: f64) -> RGBColor {
    const ANCHORS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) } * 4.0;
    let i = (t.floor() as usize).min(3);
    let f = t - i as f64;
    let (a, b) = (ANCHORS[i], ANCHORS[i + 1]);
    let mix = |x: f64, y: f64| (x + (y - x) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

fn f64s(df: &DataFrame, col: &str) -> PolarsResult<Vec<Option<f64>>> {
    Ok(df
        .column(col)?
        .cast(&DataType::Float64)?
        .f64()?
        .iter()
        .collect())
}

fn strs(df: &DataFrame, col: &str) -> PolarsResult<Vec<String>> {
    Ok(df
        .column(col)?
        .str()?
        .iter()
        .map(|s| s.unwrap_or("").to_string())
        .collect())
}

fn pe(e: PolarsError) -> String {
    e.to_string()
}

fn de<E: std::fmt::Debug>(e: E) -> String {
    format!("plot: {e:?}")
}

/// The classes of `df` in KITTI's class order.
fn classes_in(df: &DataFrame) -> PolarsResult<Vec<String>> {
    let mut out: Vec<String> = Vec::new();
    for c in strs(df, "class")? {
        if !out.contains(&c) {
            out.push(c);
        }
    }
    out.sort_by_key(|c| class_rank(c));
    Ok(out)
}

/// Fewest objects a depth bin needs to be drawn as a point of a line.
const MIN_BIN_OBJECTS: f64 = 5.0;

fn int_label(v: &f64) -> String {
    format!("{v:.0}")
}

/// Depth histogram: one panel per class, bars per depth bin.
pub fn depth_histogram(path: &Path, bins: &DataFrame, bin_m: f64) -> Result<(), String> {
    let classes = classes_in(bins).map_err(pe)?;
    let panels = classes.len().max(1);
    let (cls, from, count) = (
        strs(bins, "class").map_err(pe)?,
        f64s(bins, "depth_from").map_err(pe)?,
        f64s(bins, "count").map_err(pe)?,
    );
    let x_max = from
        .iter()
        .flatten()
        .fold(0.0f64, |a, &b| a.max(b + bin_m))
        .max(bin_m);
    let x_min = from.iter().flatten().fold(0.0f64, |a, &b| a.min(b));
    render_png(path, (1200, 80 + 300 * panels as u32), |root| {
        let root = root
            .titled(
                "Depth distribution per class (labelled z)",
                (FONT_FAMILY, TITLE),
            )
            .map_err(de)?;
        for (area, class) in root.split_evenly((panels, 1)).iter().zip(&classes) {
            let rows: Vec<(f64, f64)> = (0..cls.len())
                .filter(|&i| &cls[i] == class)
                .filter_map(|i| Some((from[i]?, count[i]?)))
                .collect();
            let y_max = rows.iter().map(|r| r.1).fold(1.0f64, f64::max) * 1.1;
            let total: f64 = rows.iter().map(|r| r.1).sum();
            let mut chart = ChartBuilder::on(area)
                .caption(
                    format!("{class}: {total:.0} objects, {bin_m} m bins"),
                    (FONT_FAMILY, CAPTION),
                )
                .margin(12)
                .margin_right(30)
                .x_label_area_size(55)
                .y_label_area_size(90)
                .build_cartesian_2d(x_min..x_max, 0.0..y_max)
                .map_err(de)?;
            chart
                .configure_mesh()
                .x_desc("depth z (m)")
                .y_desc("objects")
                .axis_desc_style((FONT_FAMILY, AXIS_DESC))
                .label_style((FONT_FAMILY, TICKS))
                .x_labels(16)
                .x_label_formatter(&int_label)
                .y_label_formatter(&int_label)
                .draw()
                .map_err(de)?;
            let colour = class_colour(class);
            chart
                .draw_series(rows.iter().map(|&(x, n)| {
                    Rectangle::new([(x, 0.0), (x + bin_m * 0.92, n)], colour.filled())
                }))
                .map_err(de)?;
        }
        Ok(())
    })
}

/// Formula error against depth: per class, the mean absolute error of
/// each variant per depth bin, for unclipped and for clipped boxes.
pub fn formula_error_vs_depth(path: &Path, objects: &DataFrame, bin_m: f64) -> Result<(), String> {
    let classes = classes_in(objects).map_err(pe)?;
    let panels = classes.len().max(1);
    render_png(path, (1500, 130 + 340 * panels as u32), |root| {
        let root = root
            .titled(
                &format!(
                    "Depth formula error: mean |z_formula - z| per {bin_m} m bin (bins with >= {MIN_BIN_OBJECTS} objects)"
                ),
                (FONT_FAMILY, TITLE),
            )
            .map_err(de)?;
        let (legend, body) = root.split_vertically(50);
        // One legend for all panels, so no panel's lines are hidden by it.
        for (k, (name, _)) in VARIANTS.iter().enumerate() {
            let x = 300 + 240 * k as i32;
            let colour = variant_colour(k);
            legend
                .draw(&PathElement::new(
                    vec![(x, 25), (x + 50, 25)],
                    colour.stroke_width(4),
                ))
                .map_err(de)?;
            legend
                .draw(&Text::new(
                    name.to_string(),
                    (x + 60, 13),
                    (FONT_FAMILY, AXIS_DESC).into_font(),
                ))
                .map_err(de)?;
        }
        let areas = body.split_evenly((panels, 2));
        for (ci, class) in classes.iter().enumerate() {
            for (bi, (unclipped, what)) in [(true, "unclipped boxes"), (false, "clipped boxes")]
                .iter()
                .enumerate()
            {
                let mut lines: Vec<Vec<(f64, f64)>> = Vec::new();
                for (_, err) in VARIANTS {
                    let mut pts = Vec::new();
                    let df = non_null(objects, err).map_err(pe)?;
                    let mask = df
                        .column("class")
                        .and_then(|c| c.str().cloned())
                        .map_err(pe)?
                        .equal(class.as_str());
                    let df = df.filter(&mask).map_err(pe)?;
                    let u = df
                        .column("unclipped")
                        .and_then(|c| c.bool().cloned())
                        .map_err(pe)?;
                    let want = if *unclipped { u.clone() } else { !&u };
                    let df = df.filter(&want).map_err(pe)?;
                    if df.height() > 0 {
                        let g = aggregate(
                            &df,
                            &["depth_bin"],
                            &[("mean", Agg::Mean(err)), ("n", Agg::Count)],
                        )
                        .map_err(pe)?;
                        let (b, m, n) = (
                            f64s(&g, "depth_bin").map_err(pe)?,
                            f64s(&g, "mean").map_err(pe)?,
                            f64s(&g, "n").map_err(pe)?,
                        );
                        pts = (0..b.len())
                            .filter(|&i| n[i].unwrap_or(0.0) >= MIN_BIN_OBJECTS)
                            .filter_map(|i| Some((b[i]? + bin_m / 2.0, m[i]?)))
                            .collect();
                        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                    }
                    lines.push(pts);
                }
                let x_max = lines.iter().flatten().map(|p| p.0).fold(bin_m, f64::max) + bin_m / 2.0;
                let y_max = lines
                    .iter()
                    .flatten()
                    .map(|p| p.1)
                    .fold(0.0f64, f64::max)
                    .max(0.05)
                    * 1.1;
                let area = &areas[ci * 2 + bi];
                let mut chart = ChartBuilder::on(area)
                    .caption(format!("{class}, {what}"), (FONT_FAMILY, CAPTION))
                    .margin(12)
                    .margin_right(30)
                    .x_label_area_size(55)
                    .y_label_area_size(90)
                    .build_cartesian_2d(0.0..x_max, 0.0..y_max)
                    .map_err(de)?;
                chart
                    .configure_mesh()
                    .x_desc("depth z (m)")
                    .y_desc("mean |error| (m)")
                    .axis_desc_style((FONT_FAMILY, AXIS_DESC))
                    .label_style((FONT_FAMILY, TICKS))
                    .x_label_formatter(&int_label)
                    .y_label_formatter(&|v| format!("{v:.2}"))
                    .draw()
                    .map_err(de)?;
                for (k, pts) in lines.iter().enumerate() {
                    let colour = variant_colour(k);
                    chart
                        .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(3)))
                        .map_err(de)?;
                    chart
                        .draw_series(pts.iter().map(|&p| Circle::new(p, 4, colour.filled())))
                        .map_err(de)?;
                }
            }
        }
        Ok(())
    })
}

/// IoU of annotated and projected boxes against depth: every object as a
/// point, and each class's median per depth bin as a line.
pub fn iou_vs_depth(path: &Path, objects: &DataFrame, bin_m: f64) -> Result<(), String> {
    let df = non_null(objects, "iou").map_err(pe)?;
    let classes = classes_in(&df).map_err(pe)?;
    let (cls, z, iou) = (
        strs(&df, "class").map_err(pe)?,
        f64s(&df, "z").map_err(pe)?,
        f64s(&df, "iou").map_err(pe)?,
    );
    let x_max = z.iter().flatten().fold(10.0f64, |a, &b| a.max(b)) * 1.02;
    render_png(path, (1400, 800), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(
                "IoU of annotated and projected 2D boxes against depth",
                (FONT_FAMILY, TITLE),
            )
            .margin(16)
            .x_label_area_size(60)
            .y_label_area_size(80)
            .build_cartesian_2d(0.0..x_max, 0.0..1.02)
            .map_err(de)?;
        chart
            .configure_mesh()
            .x_desc("depth z (m)")
            .y_desc("IoU (annotated, projected)")
            .axis_desc_style((FONT_FAMILY, AXIS_DESC))
            .label_style((FONT_FAMILY, TICKS))
            .x_label_formatter(&int_label)
            .y_label_formatter(&|v| format!("{v:.1}"))
            .draw()
            .map_err(de)?;
        for class in &classes {
            let c = class_colour(class);
            chart
                .draw_series(
                    (0..cls.len())
                        .filter(|&i| &cls[i] == class)
                        .filter_map(|i| {
                            Some(Circle::new((z[i]?, iou[i]?), 2, c.mix(0.25).filled()))
                        }),
                )
                .map_err(de)?;
        }
        for class in &classes {
            let c = class_colour(class);
            let mask = df
                .column("class")
                .and_then(|x| x.str().cloned())
                .map_err(pe)?
                .equal(class.as_str());
            let sub = df.filter(&mask).map_err(pe)?;
            let g = aggregate(
                &sub,
                &["depth_bin"],
                &[("median", Agg::Quantile("iou", 0.5))],
            )
            .map_err(pe)?;
            let mut pts: Vec<(f64, f64)> = f64s(&g, "depth_bin")
                .map_err(pe)?
                .iter()
                .zip(f64s(&g, "median").map_err(pe)?)
                .filter_map(|(b, m)| Some((b.as_ref()? + bin_m / 2.0, m?)))
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            chart
                .draw_series(LineSeries::new(pts, c.stroke_width(4)))
                .map_err(de)?
                .label(format!("{class} (median per {bin_m} m)"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 30, y)], c.stroke_width(4))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .label_font((FONT_FAMILY, AXIS_DESC))
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .draw()
            .map_err(de)?;
        Ok(())
    })
}

/// 2D height against depth for one class, each object coloured by its 3D
/// height, with a colour bar.
pub fn h_vs_z(path: &Path, objects: &DataFrame, class: &str, h_desc: &str) -> Result<(), String> {
    let df = non_null(objects, "h_px").map_err(pe)?;
    let mask = df
        .column("class")
        .and_then(|x| x.str().cloned())
        .map_err(pe)?
        .equal(class);
    let df = df.filter(&mask).map_err(pe)?;
    let (z, h, big_h) = (
        f64s(&df, "z").map_err(pe)?,
        f64s(&df, "h_px").map_err(pe)?,
        f64s(&df, "H_m").map_err(pe)?,
    );
    let mut hs: Vec<f64> = big_h.iter().flatten().copied().collect();
    hs.sort_by(f64::total_cmp);
    let pick = |q: f64| hs.get(((hs.len() as f64 - 1.0) * q) as usize).copied();
    let (lo, hi) = (pick(0.02).unwrap_or(1.0), pick(0.98).unwrap_or(2.0));
    let hi = if hi > lo { hi } else { lo + 0.1 };
    let x_max = z.iter().flatten().fold(10.0f64, |a, &b| a.max(b)) * 1.02;
    let y_max = h.iter().flatten().fold(10.0f64, |a, &b| a.max(b)) * 1.05;
    render_png(path, (1400, 850), |root| {
        let (plot, bar) = root.split_horizontally(1200);
        let mut chart = ChartBuilder::on(&plot)
            .caption(
                format!("{class}: 2D height h against depth z, coloured by 3D height H"),
                (FONT_FAMILY, TITLE),
            )
            .margin(16)
            .x_label_area_size(60)
            .y_label_area_size(80)
            .build_cartesian_2d(0.0..x_max, 0.0..y_max)
            .map_err(de)?;
        chart
            .configure_mesh()
            .x_desc("depth z (m)")
            .y_desc(format!("h (px) = {h_desc}"))
            .axis_desc_style((FONT_FAMILY, AXIS_DESC))
            .label_style((FONT_FAMILY, TICKS))
            .x_label_formatter(&int_label)
            .y_label_formatter(&int_label)
            .draw()
            .map_err(de)?;
        chart
            .draw_series((0..z.len()).filter_map(|i| {
                let c = ramp((big_h[i]? - lo) / (hi - lo));
                Some(Circle::new((z[i]?, h[i]?), 2, c.mix(0.7).filled()))
            }))
            .map_err(de)?;
        let mut cb = ChartBuilder::on(&bar)
            .margin_top(62)
            .margin_bottom(76)
            .margin_right(10)
            .y_label_area_size(110)
            .build_cartesian_2d(0.0..1.0, lo..hi)
            .map_err(de)?;
        cb.configure_mesh()
            .disable_x_mesh()
            .disable_x_axis()
            .disable_y_mesh()
            .y_desc("3D height H (m)")
            .axis_desc_style((FONT_FAMILY, AXIS_DESC))
            .label_style((FONT_FAMILY, TICKS))
            .y_label_formatter(&|v| format!("{v:.2}"))
            .draw()
            .map_err(de)?;
        let steps = 100;
        cb.draw_series((0..steps).map(|k| {
            let a = lo + (hi - lo) * k as f64 / steps as f64;
            let b = lo + (hi - lo) * (k + 1) as f64 / steps as f64;
            Rectangle::new([(0.0, a), (1.0, b)], ramp(k as f64 / steps as f64).filled())
        }))
        .map_err(de)?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_runs_from_dark_purple_to_yellow() {
        assert_eq!(ramp(0.0), RGBColor(68, 1, 84));
        assert_eq!(ramp(1.0), RGBColor(253, 231, 37));
        assert_eq!(ramp(0.5), RGBColor(33, 145, 140));
        // Halfway between the first two anchors.
        assert_eq!(ramp(0.125), RGBColor(64, 42, 112));
        assert_eq!(ramp(-3.0), ramp(0.0));
        assert_eq!(ramp(f64::NAN), ramp(0.0));
    }
}
