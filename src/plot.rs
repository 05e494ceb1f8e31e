//! Shared plotting setup: PNG charts with an embedded font, so no system
//! fonts are needed (DejaVu Sans, see `assets/fonts/LICENSE-DejaVu.txt`).

#[cfg(feature = "plots")]
use std::sync::Once;

/// DejaVu Sans, embedded in the binary.
pub const FONT_TTF: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");

/// The font family name charts use; registered by [`register_fonts`].
pub const FONT_FAMILY: &str = "sans-serif";

#[cfg(feature = "plots")]
static REGISTER: Once = Once::new();

/// Registers the embedded font with plotters (idempotent). Call before
/// drawing any text with plotters.
#[cfg(feature = "plots")]
pub fn register_fonts() {
    REGISTER.call_once(|| {
        for style in [
            plotters::style::FontStyle::Normal,
            plotters::style::FontStyle::Bold,
        ] {
            // The bytes are a valid TrueType font checked by the test below.
            let _ = plotters::style::register_font(FONT_FAMILY, style, FONT_TTF);
        }
    });
}

#[cfg(all(test, feature = "plots"))]
mod tests {
    use super::*;
    use plotters::prelude::*;

    #[test]
    fn draws_a_labelled_chart_into_a_png_buffer() {
        register_fonts();
        let (w, h) = (320u32, 200u32);
        let mut buf = vec![255u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            root.fill(&WHITE).unwrap();
            let mut chart = ChartBuilder::on(&root)
                .caption("test", (FONT_FAMILY, 20))
                .x_label_area_size(30)
                .y_label_area_size(30)
                .build_cartesian_2d(0f64..1f64, 0f64..1f64)
                .unwrap();
            chart
                .configure_mesh()
                .x_desc("x")
                .y_desc("y")
                .draw()
                .unwrap();
            chart
                .draw_series(LineSeries::new([(0.0, 0.0), (1.0, 1.0)], &RED))
                .unwrap();
            root.present().unwrap();
        }
        // Text and lines were drawn: some pixels are dark.
        assert!(
            buf.chunks(3)
                .filter(|p| p[0] < 100 && p[1] < 100 && p[2] < 100)
                .count()
                > 50
        );
    }
}
