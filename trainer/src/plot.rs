//! The loss plot of a run: one panel per loss term and the total (and the
//! validation figures, when there are any), against the training step,
//! drawn with plotters and the embedded font.

use std::path::Path;

use anyhow::Context as _;
use plotters::prelude::*;

/// Draws `series` (name, values per step) as a grid of panels into a PNG.
pub fn loss_plot(path: &Path, series: &[(&str, Vec<f64>)]) -> anyhow::Result<()> {
    let png = draw(series).with_context(|| format!("{}: cannot draw the plot", path.display()))?;
    kitti_prep::io::write_atomic(path, &png)
        .with_context(|| format!("{}: cannot write", path.display()))
}

/// The plot as PNG bytes.
fn draw(series: &[(&str, Vec<f64>)]) -> anyhow::Result<Vec<u8>> {
    kitti_prep::plot::register_fonts();
    let font = kitti_prep::plot::FONT_FAMILY;
    let cols = 4usize;
    let rows = series.len().div_ceil(cols).max(1);
    let (w, h) = (1400u32, 330 * rows as u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        let panels = root.split_evenly((rows, cols));
        for ((name, values), area) in series.iter().zip(panels.iter()) {
            let finite: Vec<f64> = values.iter().cloned().filter(|v| v.is_finite()).collect();
            if finite.is_empty() {
                continue;
            }
            let lo = finite.iter().cloned().fold(f64::INFINITY, f64::min);
            let hi = finite.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let pad = ((hi - lo) * 0.05).max(1e-6);
            let steps = values.len().max(2) as f64;
            let mut chart = ChartBuilder::on(area)
                .caption(*name, (font, 20))
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(55)
                .build_cartesian_2d(0f64..steps, (lo - pad)..(hi + pad))?;
            chart
                .configure_mesh()
                .x_desc("step")
                .x_label_formatter(&|x| format!("{x:.0}"))
                .light_line_style(WHITE)
                .label_style((font, 12))
                .draw()?;
            chart.draw_series(LineSeries::new(
                values
                    .iter()
                    .enumerate()
                    .filter(|(_, v)| v.is_finite())
                    .map(|(i, v)| (i as f64, *v)),
                &BLUE,
            ))?;
            // A sparse series (validation figures, one per evaluation) gets
            // a marker per value, so a single evaluation still shows.
            if finite.len() < values.len() {
                chart.draw_series(
                    values
                        .iter()
                        .enumerate()
                        .filter(|(_, v)| v.is_finite())
                        .map(|(i, v)| Circle::new((i as f64, *v), 4, BLUE.filled())),
                )?;
            }
        }
        root.present()?;
    }
    let mut png = Vec::new();
    image::ImageEncoder::write_image(
        image::codecs::png::PngEncoder::new_with_quality(
            &mut png,
            image::codecs::png::CompressionType::Best,
            image::codecs::png::FilterType::Adaptive,
        ),
        &buf,
        w,
        h,
        image::ExtendedColorType::Rgb8,
    )?;
    Ok(png)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_one_panel_per_series_into_a_png() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("loss.png");
        let falling: Vec<f64> = (0..50).map(|i| 10.0 / (1.0 + i as f64)).collect();
        let negative: Vec<f64> = (0..50).map(|i| 1.0 - i as f64 * 0.05).collect();
        // One value among NaNs: a validation figure evaluated once.
        let mut sparse = vec![f64::NAN; 50];
        sparse[30] = 12.5;
        loss_plot(
            &path,
            &[
                ("total", falling),
                ("depth", negative),
                ("empty", vec![]),
                ("val", sparse),
            ],
        )
        .unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        assert_eq!((img.width(), img.height()), (1400, 330));
        // Blue curve pixels in the first two panels, none in the third.
        let blue = |x0: u32, x1: u32| {
            (x0..x1)
                .flat_map(|x| (0..330).map(move |y| (x, y)))
                .filter(|&(x, y)| {
                    let p = img.get_pixel(x, y);
                    p[2] > 200 && p[0] < 80 && p[1] < 80
                })
                .count()
        };
        assert!(blue(0, 350) > 50 && blue(350, 700) > 50);
        assert_eq!(blue(700, 1050), 0);
        // The single value's marker: a filled disc of radius 4.
        assert!(blue(1050, 1400) >= 25, "{}", blue(1050, 1400));
    }
}
