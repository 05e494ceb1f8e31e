//! Turning continuous measurements into the integers and bins that tables
//! group by: pixel heights with an explicit rounding rule, fixed-width bins.

/// How a fractional pixel height becomes an integer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Rounding {
    /// Towards minus infinity (truncation for positive heights, what an
    /// `int()` cast in Python or C gives).
    #[default]
    Floor,
    /// To the nearest integer, halves away from zero.
    Nearest,
    /// Towards plus infinity.
    Ceil,
}

impl Rounding {
    pub fn apply(&self, v: f64) -> i64 {
        match self {
            Rounding::Floor => v.floor() as i64,
            Rounding::Nearest => v.round() as i64,
            Rounding::Ceil => v.ceil() as i64,
        }
    }
}

/// The integer height of a box spanning rows `y1..y2`: `y2 - y1`, plus one
/// when `count_rows` asks for the number of pixel rows the box covers (the
/// `y2 - y1 + 1` of MonoDLE and the devkit's MATLAB tools), then rounded.
pub fn box_height_px(y1: f64, y2: f64, rounding: Rounding, count_rows: bool) -> i64 {
    let extent = y2 - y1 + if count_rows { 1.0 } else { 0.0 };
    rounding.apply(extent)
}

/// The lower edge of the fixed-width bin holding `v`: bins are
/// `[k w, (k + 1) w)`, so a value on an edge belongs to the bin above it.
pub fn bin_start(v: f64, width: f64) -> f64 {
    (v / width).floor() * width
}

/// A height in metres as whole centimetres, the resolution KITTI labels are
/// written in (two decimals); grouping by it avoids comparing floats.
pub fn centimetres(metres: f64) -> i64 {
    (metres * 100.0).round() as i64
}

/// Parses a depth range `lo-hi` in metres (`0-15`, `2.5-40`): finite,
/// `0 <= lo < hi`. Shared by `eval --depth-ranges`, `depth-eval
/// --ranges` and `targets --depth-range`; each says which end the range
/// includes. The one range syntax of the command line.
pub fn parse_range(s: &str) -> Result<(f64, f64), String> {
    let (lo, hi) = s
        .trim()
        .split_once('-')
        .ok_or_else(|| format!("'{s}' is not a range lo-hi in metres (e.g. 0-30)"))?;
    let number = |t: &str| -> Result<f64, String> {
        t.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("'{s}': '{t}' is not a number of metres"))
    };
    let (lo, hi) = (number(lo)?, number(hi)?);
    if !(lo >= 0.0 && lo < hi) {
        return Err(format!("'{s}': need 0 <= lo < hi"));
    }
    Ok((lo, hi))
}

/// The key of a range in JSON and text: `lo-hi`, integers written without
/// a fraction (`0-15`, `2.5-40`).
pub fn range_key(lo: f64, hi: f64) -> String {
    let num = |v: f64| {
        if v.fract() == 0.0 && v.abs() < 1e15 {
            format!("{v:.0}")
        } else {
            format!("{v}")
        }
    };
    format!("{}-{}", num(lo), num(hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_parse_and_bad_ones_are_named() {
        assert_eq!(parse_range("0-15"), Ok((0.0, 15.0)));
        assert_eq!(parse_range(" 2.5-40 "), Ok((2.5, 40.0)));
        assert!(parse_range("15").unwrap_err().contains("lo-hi"));
        assert!(parse_range("30-15").unwrap_err().contains("lo < hi"));
        assert!(parse_range("-5-10").unwrap_err().contains("'-5-10'"));
        assert!(parse_range("0-x").unwrap_err().contains("'x'"));
    }

    #[test]
    fn rounding_rules_by_hand() {
        assert_eq!(Rounding::Floor.apply(30.99), 30);
        assert_eq!(Rounding::Nearest.apply(30.5), 31);
        assert_eq!(Rounding::Nearest.apply(30.49), 30);
        assert_eq!(Rounding::Ceil.apply(30.01), 31);
        assert_eq!(Rounding::Ceil.apply(30.0), 30);
        assert_eq!(Rounding::Floor.apply(-0.5), -1);
    }

    #[test]
    fn box_heights_of_a_real_annotation() {
        // KITTI 000000: Pedestrian, y1 = 199.00, y2 = 307.42.
        let (y1, y2) = (199.0, 307.42);
        assert_eq!(box_height_px(y1, y2, Rounding::Floor, false), 108);
        assert_eq!(box_height_px(y1, y2, Rounding::Nearest, false), 108);
        assert_eq!(box_height_px(y1, y2, Rounding::Ceil, false), 109);
        assert_eq!(box_height_px(y1, y2, Rounding::Floor, true), 109);
        // 2.58 px fractional part decides between floor and round.
        assert_eq!(box_height_px(10.0, 40.58, Rounding::Floor, false), 30);
        assert_eq!(box_height_px(10.0, 40.58, Rounding::Nearest, false), 31);
    }

    #[test]
    fn bins_are_closed_below_and_open_above() {
        assert_eq!(bin_start(0.0, 5.0), 0.0);
        assert_eq!(bin_start(4.999, 5.0), 0.0);
        assert_eq!(bin_start(5.0, 5.0), 5.0);
        assert_eq!(bin_start(43.2, 10.0), 40.0);
        assert_eq!(bin_start(-0.16, 5.0), -5.0);
    }

    #[test]
    fn centimetres_survive_binary_floats() {
        // 1.49 * 100 is 148.99999999999997 in binary floating point.
        assert_eq!(centimetres(1.49), 149);
        assert_eq!(centimetres(1.5), 150);
        assert_eq!(centimetres(0.57), 57);
    }
}
