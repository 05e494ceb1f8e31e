//! The paper's geometric depth (Eq. 1 to 3 of the seed paper) and an exact,
//! case-aware solution of the same projection equations.
//!
//! Notation: `fv` the vertical focal length, `h` the height in pixels of
//! the *projected* 3D box, `big_h` the 3D height `H`, `dz` the box's
//! [`dz_max`], `t = tan(beta) = (v_o - cv) / fv` with `v_o`
//! the projected bottom centre. Depths are of the bottom centre, in the
//! frame of the projection centre (for KITTI's P2 that frame sits about
//! 5 mm behind the rectified camera frame; see `Calib::p2_offset`).

use super::box3d::{dz_max, Box3d};
use super::projection::Camera;

/// `tan(beta)`: the slope of the ray to the projected bottom centre.
pub fn tan_beta(v_bottom: f64, cv: f64, fv: f64) -> f64 {
    (v_bottom - cv) / fv
}

/// `b = fv / h * (2 t dz + H)`, the first term of Eq. 1 and all of Eq. 3.
fn b_term(fv: f64, h: f64, big_h: f64, dz: f64, t: f64) -> f64 {
    fv / h * (2.0 * t * dz + big_h)
}

/// Eq. 1, the holistic formula: `z = b/2 + sqrt(b^2 + 4(-H fv dz / h + dz^2)) / 2`.
/// `None` when `h <= 0` or the root is imaginary.
pub fn depth_full(fv: f64, h: f64, big_h: f64, dz: f64, t: f64) -> Option<f64> {
    if h <= 0.0 {
        return None;
    }
    let b = b_term(fv, h, big_h, dz, t);
    let disc = b * b + 4.0 * (-big_h * fv * dz / h + dz * dz);
    (disc >= 0.0).then(|| b / 2.0 + disc.sqrt() / 2.0)
}

/// Eq. 3 (the paper's "v1"): `z = fv / h * (2 t dz + H)`.
pub fn depth_v1(fv: f64, h: f64, big_h: f64, dz: f64, t: f64) -> Option<f64> {
    (h > 0.0).then(|| b_term(fv, h, big_h, dz, t))
}

/// Eq. 2 (the paper's "v2", the classic pinhole ratio): `z = fv H / h`.
pub fn depth_v2(fv: f64, h: f64, big_h: f64) -> Option<f64> {
    (h > 0.0).then(|| fv * big_h / h)
}

/// Which corners make the top and bottom of the projected box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum GeometricCase {
    /// Top face below the camera (most cars): the lowest image point is a
    /// near bottom corner, the highest a far top corner. Eq. 1 is exact.
    TopBelowCamera,
    /// Bottom below and top above the camera (pedestrians, vans, trucks):
    /// both extremes come from the nearest corners. Eq. 1 is biased.
    TopAboveCamera,
    /// Whole box above the camera (objects uphill): the lowest image point
    /// is a *far* bottom corner.
    BottomAboveCamera,
}

impl GeometricCase {
    /// The case of a labelled box from its bottom `y` and height `H`.
    pub fn of_box(y: f64, big_h: f64) -> Self {
        if y < 0.0 {
            GeometricCase::BottomAboveCamera
        } else if y - big_h < 0.0 {
            GeometricCase::TopAboveCamera
        } else {
            GeometricCase::TopBelowCamera
        }
    }

    /// The code of `targets`' `geo_case` array: 0, 1, 2 in declaration
    /// order.
    pub fn code(&self) -> u8 {
        match self {
            GeometricCase::TopBelowCamera => 0,
            GeometricCase::TopAboveCamera => 1,
            GeometricCase::BottomAboveCamera => 2,
        }
    }

    pub fn as_str(&self) -> &'static str {
        match self {
            GeometricCase::TopBelowCamera => "top_below_camera",
            GeometricCase::TopAboveCamera => "top_above_camera",
            GeometricCase::BottomAboveCamera => "bottom_above_camera",
        }
    }
}

/// Solves `h / fv = y / (z - sb dz) - (y - H) / (z + st dz)` with `y = z t`,
/// where `sb`, `st` are +1 or -1 by case, for the positive root.
fn solve_case(fv: f64, h: f64, big_h: f64, dz: f64, t: f64, case: GeometricCase) -> Option<f64> {
    let k = fv / h;
    match case {
        GeometricCase::TopBelowCamera => depth_full(fv, h, big_h, dz, t),
        // Both extremes at depth z - dz: h = fv H / (z - dz).
        GeometricCase::TopAboveCamera => Some(k * big_h + dz),
        // z^2 - k (H - 2 t dz) z - (k H dz + dz^2) = 0, roots of opposite sign.
        GeometricCase::BottomAboveCamera => {
            let b = k * (big_h - 2.0 * t * dz);
            let c = k * big_h * dz + dz * dz;
            Some((b + (b * b + 4.0 * c).sqrt()) / 2.0)
        }
    }
}

/// The exact depth for the pinhole model behind Eq. 1 in every case: picks
/// the case consistent with its own solution (the sign of `t` settles the
/// bottom, the solved `y - H = z t - H` the top). `None` when `h <= 0`.
pub fn depth_exact(fv: f64, h: f64, big_h: f64, dz: f64, t: f64) -> Option<(f64, GeometricCase)> {
    if h <= 0.0 {
        return None;
    }
    if t < 0.0 {
        let case = GeometricCase::BottomAboveCamera;
        return solve_case(fv, h, big_h, dz, t, case).map(|z| (z, case));
    }
    if let Some(z) = solve_case(fv, h, big_h, dz, t, GeometricCase::TopBelowCamera) {
        if z * t - big_h >= 0.0 {
            return Some((z, GeometricCase::TopBelowCamera));
        }
    }
    let case = GeometricCase::TopAboveCamera;
    solve_case(fv, h, big_h, dz, t, case).map(|z| (z, case))
}

/// The four depth estimates of one observed box (`None` where a formula
/// has no real solution or `h <= 0`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FormulaDepths {
    /// Eq. 1, the holistic formula.
    pub full: Option<f64>,
    /// Eq. 3.
    pub v1: Option<f64>,
    /// Eq. 2.
    pub v2: Option<f64>,
    /// [`depth_exact`] and the case it settled on.
    pub exact: Option<(f64, GeometricCase)>,
}

impl FormulaDepths {
    /// All four estimates from the same observation (see the module docs
    /// for the notation).
    pub fn compute(fv: f64, h: f64, big_h: f64, dz: f64, t: f64) -> Self {
        FormulaDepths {
            full: depth_full(fv, h, big_h, dz, t),
            v1: depth_v1(fv, h, big_h, dz, t),
            v2: depth_v2(fv, h, big_h),
            exact: depth_exact(fv, h, big_h, dz, t),
        }
    }

    /// The same estimates moved by `dz_frame` along the optical axis. The
    /// formulas give depths from the projection centre; KITTI's P2 is
    /// `K [I | t]`, so that centre sits at `-t` in the label frame and a
    /// label depth is the formula's depth plus `-t_z` (about -5 mm).
    pub fn shifted(self, dz_frame: f64) -> Self {
        FormulaDepths {
            full: self.full.map(|z| z + dz_frame),
            v1: self.v1.map(|z| z + dz_frame),
            v2: self.v2.map(|z| z + dz_frame),
            exact: self.exact.map(|(z, c)| (z + dz_frame, c)),
        }
    }
}

/// The paper's geometry of one labelled 3D box seen through a camera, with
/// the height `box_h` (pixels) of the 2D box taken as its observation.
/// `targets` and `stats` both compute it here, so the two agree on every
/// frame convention.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxGeometry {
    /// [`dz_max`] of the box, metres.
    pub dz_max: f64,
    /// `tan(beta)` of the projected bottom centre.
    pub tan_beta: f64,
    /// The observed 2D height `h`, pixels.
    pub box_h: f64,
    /// Every formula's depth of the bottom centre, in the *label* frame.
    pub depths: FormulaDepths,
    /// The true case, from the label's `y` and `H` in the frame of the
    /// projection centre (see [`GeometricCase::of_label`]).
    pub case: GeometricCase,
}

impl GeometricCase {
    /// The case of a labelled box in the frame of P2's projection centre,
    /// where the formulas live: the label's `y` plus `p2_offset[1]` (the `t`
    /// of `P2 = K [I | t]`, a fraction of a millimetre on KITTI).
    pub fn of_label(b: &Box3d, p2_offset: [f64; 3]) -> Self {
        GeometricCase::of_box(b.y + p2_offset[1], b.h)
    }
}

/// [`BoxGeometry`] of box `b` through `cam`, whose P2 has the translation
/// `p2_offset` (`Calib::p2_offset`), observed `box_h` pixels high. The
/// formulas give depths from the projection centre; they are moved back
/// into the label frame by `-p2_offset[2]`.
pub fn box_geometry(b: &Box3d, cam: &Camera, p2_offset: [f64; 3], box_h: f64) -> BoxGeometry {
    let fv = cam.fv();
    let dz = dz_max(b.l, b.w, b.ry);
    let t = tan_beta(cam.project(&b.bottom_centre())[1], cam.cv(), fv);
    BoxGeometry {
        dz_max: dz,
        tan_beta: t,
        box_h,
        // The formulas need an upright camera, `P = K [I | t]` with fv > 0:
        // a levelled roadside camera (P's third row not (0, 0, 1)) or a
        // y-up one has no geometric depth (docs/targets.md).
        depths: if cam.is_upright() {
            FormulaDepths::compute(fv, box_h, b.h, dz, t).shifted(-p2_offset[2])
        } else {
            FormulaDepths {
                full: None,
                v1: None,
                v2: None,
                exact: None,
            }
        },
        case: GeometricCase::of_label(b, p2_offset),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::box3d::{box_corners, dz_max, Box3d};
    use crate::geometry::projection::{project_box, Camera, ClipMode, Divisor};

    // P2 of KITTI frame 000000: `K [I | t]` with t = K^-1 P2[:, 3], whose
    // z component is P2[2, 3] = 4.981016e-03 m.
    use crate::geometry::projection::tests::P2_000000;

    #[test]
    fn exact_variant_recovers_the_label_depth_through_a_real_p2() {
        let cam = Camera::from_row_major(&P2_000000, Divisor::Homogeneous);
        let tz = P2_000000[11];
        let car = Box3d {
            h: 1.49,
            w: 1.62,
            l: 3.91,
            x: -4.2,
            y: 1.68,
            z: 23.4,
            ry: 1.1,
        };
        let pb = project_box(&car, &cam, 1224, 370, ClipMode::Hull, 0.1);
        let rect = pb.rect.unwrap();
        assert_eq!(pb.status.as_str(), "inside");
        let v_o = cam.project(&car.bottom_centre())[1];
        let t = tan_beta(v_o, cam.cv(), cam.fv());
        let dz = dz_max(car.l, car.w, car.ry);
        let raw = FormulaDepths::compute(cam.fv(), rect.height(), car.h, dz, t);
        let label = raw.shifted(-tz);
        let (z, case) = label.exact.unwrap();
        assert_eq!(case, GeometricCase::TopBelowCamera);
        assert!((z - car.z).abs() < 1e-9, "exact gave {z}");
        // Eq. 1 is the exact formula in this case, so it agrees too.
        assert!((label.full.unwrap() - car.z).abs() < 1e-9);
        // Without the frame shift the estimate is off by P2's t_z.
        let unshifted = raw.exact.unwrap().0;
        assert!((unshifted - car.z - tz).abs() < 1e-9);
        // v2 ignores the pose and is off by metres at this depth.
        assert!((label.v2.unwrap() - car.z).abs() > 0.5);
    }

    const FV: f64 = 721.5377;
    const CV: f64 = 172.854;

    /// h and tan(beta) of a box under a pure pinhole K (no P2 translation),
    /// computed from its corners, i.e. independently of the formulas.
    fn observe(b: &Box3d) -> (f64, f64) {
        let vs: Vec<f64> = box_corners(b).iter().map(|c| CV + FV * c.y / c.z).collect();
        let h = vs.iter().cloned().fold(f64::MIN, f64::max)
            - vs.iter().cloned().fold(f64::MAX, f64::min);
        (h, tan_beta(CV + FV * b.y / b.z, CV, FV))
    }

    #[test]
    fn eq1_recovers_z_exactly_for_a_car_whose_top_is_below_the_camera() {
        let car = Box3d {
            h: 1.52,
            w: 1.63,
            l: 3.88,
            x: 2.5,
            y: 1.75,
            z: 11.0,
            ry: 0.6,
        };
        assert_eq!(
            GeometricCase::of_box(car.y, car.h),
            GeometricCase::TopBelowCamera
        );
        let (h, t) = observe(&car);
        let dz = dz_max(car.l, car.w, car.ry);
        let z = depth_full(FV, h, car.h, dz, t).unwrap();
        assert!((z - car.z).abs() < 1e-9, "Eq. 1 gave {z}");
        // The simplified variants are off for such a near car.
        assert!((depth_v1(FV, h, car.h, dz, t).unwrap() - car.z).abs() > 0.1);
        assert!((depth_v2(FV, h, car.h).unwrap() - car.z).abs() > 0.5);
        let (ze, case) = depth_exact(FV, h, car.h, dz, t).unwrap();
        assert_eq!(case, GeometricCase::TopBelowCamera);
        assert!((ze - car.z).abs() < 1e-9);
    }

    #[test]
    fn exact_variant_handles_an_object_whose_top_is_above_the_camera() {
        let van = Box3d {
            h: 2.3,
            w: 1.9,
            l: 5.1,
            x: -3.0,
            y: 1.7,
            z: 9.0,
            ry: -0.9,
        };
        assert_eq!(
            GeometricCase::of_box(van.y, van.h),
            GeometricCase::TopAboveCamera
        );
        let (h, t) = observe(&van);
        let dz = dz_max(van.l, van.w, van.ry);
        let (z, case) = depth_exact(FV, h, van.h, dz, t).unwrap();
        assert_eq!(case, GeometricCase::TopAboveCamera);
        assert!((z - van.z).abs() < 1e-9, "exact gave {z}");
        // Eq. 1 assumes the far top corner and is biased here.
        assert!((depth_full(FV, h, van.h, dz, t).unwrap() - van.z).abs() > 0.05);
    }

    #[test]
    fn exact_variant_handles_a_box_above_the_camera() {
        let b = Box3d {
            h: 1.5,
            w: 1.6,
            l: 4.0,
            x: 1.0,
            y: -0.4,
            z: 14.0,
            ry: 2.2,
        };
        let (h, t) = observe(&b);
        let (z, case) = depth_exact(FV, h, b.h, dz_max(b.l, b.w, b.ry), t).unwrap();
        assert_eq!(case, GeometricCase::BottomAboveCamera);
        assert!((z - b.z).abs() < 1e-9);
    }

    #[test]
    fn all_variants_reduce_to_the_pinhole_ratio_when_dz_is_zero() {
        let (h, big_h, t) = (40.0, 1.5, 0.08);
        let v2 = depth_v2(FV, h, big_h).unwrap();
        assert!((depth_full(FV, h, big_h, 0.0, t).unwrap() - v2).abs() < 1e-12);
        assert!((depth_v1(FV, h, big_h, 0.0, t).unwrap() - v2).abs() < 1e-12);
        assert!((depth_exact(FV, h, big_h, 0.0, t).unwrap().0 - v2).abs() < 1e-12);
        assert!((v2 - FV * 1.5 / 40.0).abs() < 1e-12);
    }

    #[test]
    fn degenerate_heights_give_none() {
        assert!(depth_full(FV, 0.0, 1.5, 1.0, 0.1).is_none());
        assert!(depth_v2(FV, -1.0, 1.5).is_none());
        assert!(depth_exact(FV, 0.0, 1.5, 1.0, 0.1).is_none());
    }
}
