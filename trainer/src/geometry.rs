//! The geometry module's formulas on candle tensors (Sec. 3.3 of the seed
//! paper), differentiable in every input: Eq. 1 (full), Eq. 3 (v1), Eq. 2
//! (v2), and the per-cell geometric depth from the heads' predictions.
//!
//! All tensors broadcast against each other (per-image camera values as
//! `[B, 1, 1, 1]`, per-cell maps as `[B, 1, H, W]`), in any float dtype.

use candle_core::{Result, Tensor};

/// Which geometric depth the module computes.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum Formula {
    /// Eq. 1, the holistic formula.
    Full,
    /// Eq. 3: `fv / h (2 tan(beta) dz + H)`.
    V1,
    /// Eq. 2: `fv H / h`.
    V2,
}

/// Smallest discriminant Eq. 1 takes the root of: keeps `sqrt` and its
/// gradient finite where the predictions are inconsistent early in training.
const MIN_DISCRIMINANT: f64 = 1e-6;

/// Eq. 1: `z = b/2 + sqrt(b^2 + 4(-H fv dz / h + dz^2)) / 2` with
/// `b = fv / h (2 t dz + H)`.
pub fn depth_full(
    fv: &Tensor,
    h: &Tensor,
    big_h: &Tensor,
    dz: &Tensor,
    t: &Tensor,
) -> Result<Tensor> {
    let k = fv.broadcast_div(h)?;
    let b = depth_v1(fv, h, big_h, dz, t)?;
    let c = (dz.sqr()? - k.broadcast_mul(big_h)?.broadcast_mul(dz)?)?;
    let disc = (b.sqr()?.broadcast_add(&(c * 4.0)?))?.maximum(MIN_DISCRIMINANT)?;
    (b + disc.sqrt()?)? * 0.5
}

/// Eq. 3: `z = fv / h (2 t dz + H)`.
pub fn depth_v1(
    fv: &Tensor,
    h: &Tensor,
    big_h: &Tensor,
    dz: &Tensor,
    t: &Tensor,
) -> Result<Tensor> {
    let k = fv.broadcast_div(h)?;
    let inner = (t.broadcast_mul(dz)? * 2.0)?.broadcast_add(big_h)?;
    k.broadcast_mul(&inner)
}

/// Eq. 2: `z = fv H / h`.
pub fn depth_v2(fv: &Tensor, h: &Tensor, big_h: &Tensor) -> Result<Tensor> {
    fv.broadcast_mul(big_h)?.broadcast_div(h)
}

/// `dz_max = (l |sin ry| + w |cos ry|) / 2` from the sine and cosine of ry.
pub fn dz_max(l: &Tensor, w: &Tensor, sin_ry: &Tensor, cos_ry: &Tensor) -> Result<Tensor> {
    (l.broadcast_mul(&sin_ry.abs()?)? + w.broadcast_mul(&cos_ry.abs()?)?)? * 0.5
}

/// What the geometric depth of one cell is computed from, all broadcastable.
pub struct CellGeometry<'a> {
    /// Vertical and horizontal focal length (image pixels).
    pub fv: &'a Tensor,
    pub fu: &'a Tensor,
    /// Height of the predicted 2D box in image pixels (the h of Eq. 1).
    pub h: &'a Tensor,
    /// Predicted 3D height, width, length (metres).
    pub big_h: &'a Tensor,
    pub w3: &'a Tensor,
    pub l3: &'a Tensor,
    /// Predicted observation angle alpha (radians).
    pub alpha: &'a Tensor,
    /// `u - cu` of the predicted projected 3D centre (image pixels): the ray
    /// through the object's column, which turns alpha into rotation_y.
    pub du: &'a Tensor,
    /// `(v - cv) / fv` of the predicted projected 3D centre.
    pub t_centre: &'a Tensor,
}

/// The geometric depth of a cell from the predictions:
///
/// - rotation_y = alpha + theta, `theta = atan2(du, fu)` the ray through
///   the centre's column, expanded as `sin(alpha + theta)`,
///   `cos(alpha + theta)` with `sin theta = du / r`, `cos theta = fu / r`;
/// - dz_max from the predicted l, w and that rotation_y;
/// - tan(beta) of the bottom centre: the bottom centre sits `H/2` below the
///   3D centre at the same depth, so `tan(beta) = t_centre + H / (2 z)`.
///   It depends on z, so it is found by two fixed-point steps: first
///   `z ~ fv H / h` (then `H / (2 z) = h / (2 fv)`), then the formula's own z.
///
/// Returns the depth in the frame of the projection centre.
pub fn cell_depth(g: &CellGeometry, formula: Formula) -> Result<Tensor> {
    if formula == Formula::V2 {
        return depth_v2(g.fv, g.h, g.big_h);
    }
    let r = (g.du.sqr()?.broadcast_add(&g.fu.sqr()?))?.sqrt()?;
    let sin_t = g.du.broadcast_div(&r)?;
    let cos_t = g.fu.broadcast_div(&r)?;
    let (sin_a, cos_a) = (g.alpha.sin()?, g.alpha.cos()?);
    let sin_ry = (sin_a.broadcast_mul(&cos_t)? + cos_a.broadcast_mul(&sin_t)?)?;
    let cos_ry = (cos_a.broadcast_mul(&cos_t)? - sin_a.broadcast_mul(&sin_t)?)?;
    let dz = dz_max(g.l3, g.w3, &sin_ry, &cos_ry)?;
    let formula_z = |t: &Tensor| match formula {
        Formula::Full => depth_full(g.fv, g.h, g.big_h, &dz, t),
        _ => depth_v1(g.fv, g.h, g.big_h, &dz, t),
    };
    let t0 = g
        .t_centre
        .broadcast_add(&(g.h.broadcast_div(g.fv)? * 0.5)?)?;
    let z0 = formula_z(&t0)?;
    let t1 = g
        .t_centre
        .broadcast_add(&(g.big_h.broadcast_div(&z0)? * 0.5)?)?;
    formula_z(&t1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    fn t(v: &[f64]) -> Tensor {
        Tensor::from_slice(v, v.len(), &Device::Cpu).unwrap()
    }

    #[test]
    fn tensor_formulas_equal_the_library_ones() {
        use kitti_prep::geometry::depth as lib;
        let cases = [
            (721.5, 40.0, 1.5, 0.8, 0.09),
            (707.0, 120.0, 1.7, 2.1, 0.2),
            (721.5, 12.0, 1.4, 1.9, 0.02),
            (700.0, 80.0, 1.8, 0.3, -0.05),
        ];
        let col = |k: usize| {
            t(&cases
                .iter()
                .map(|c| [c.0, c.1, c.2, c.3, c.4][k])
                .collect::<Vec<_>>())
        };
        let (fv, h, bh, dz, tb) = (col(0), col(1), col(2), col(3), col(4));
        let full: Vec<f64> = depth_full(&fv, &h, &bh, &dz, &tb)
            .unwrap()
            .to_vec1()
            .unwrap();
        let v1: Vec<f64> = depth_v1(&fv, &h, &bh, &dz, &tb).unwrap().to_vec1().unwrap();
        let v2: Vec<f64> = depth_v2(&fv, &h, &bh).unwrap().to_vec1().unwrap();
        for (i, c) in cases.iter().enumerate() {
            let want = lib::depth_full(c.0, c.1, c.2, c.3, c.4).unwrap();
            assert!(
                (full[i] - want).abs() < 1e-9,
                "case {i}: {} vs {want}",
                full[i]
            );
            assert!((v1[i] - lib::depth_v1(c.0, c.1, c.2, c.3, c.4).unwrap()).abs() < 1e-9);
            assert!((v2[i] - lib::depth_v2(c.0, c.1, c.2).unwrap()).abs() < 1e-9);
        }
    }

    #[test]
    fn dz_max_equals_the_library_closed_form() {
        let ry = [0.0, 0.6, -2.2, 3.1];
        let s = t(&ry.map(f64::sin));
        let c = t(&ry.map(f64::cos));
        let got: Vec<f64> = dz_max(&t(&[4.0; 4]), &t(&[1.6; 4]), &s, &c)
            .unwrap()
            .to_vec1()
            .unwrap();
        for (i, r) in ry.iter().enumerate() {
            assert!((got[i] - kitti_prep::geometry::dz_max(4.0, 1.6, *r)).abs() < 1e-12);
        }
    }

    /// The cell depth computed in plain f64 from the library's functions,
    /// for the finite-difference and agreement checks.
    #[allow(clippy::too_many_arguments)]
    fn reference(
        fv: f64,
        fu: f64,
        h: f64,
        bh: f64,
        w: f64,
        l: f64,
        alpha: f64,
        du: f64,
        tc: f64,
    ) -> f64 {
        use kitti_prep::geometry::angles::ry_from_alpha_at_pixel;
        use kitti_prep::geometry::depth::depth_full as lib_full;
        let ry = ry_from_alpha_at_pixel(alpha, du, 0.0, fu);
        let dz = kitti_prep::geometry::dz_max(l, w, ry);
        let z0 = lib_full(fv, h, bh, dz, tc + h / (2.0 * fv)).unwrap();
        lib_full(fv, h, bh, dz, tc + bh / (2.0 * z0)).unwrap()
    }

    #[test]
    fn cell_depth_is_differentiable_in_h_big_h_and_heading_and_matches_eq1() {
        let (fv, fu) = (721.5377, 721.5377);
        // (h, H, w, l, alpha, du, t_centre): a near car, a far car, a car
        // seen at an angle, a pedestrian.
        let cases = [
            (103.0, 1.57, 1.73, 4.15, 1.55, 40.0, 0.05),
            (33.0, 1.41, 1.58, 4.36, -1.67, 60.0, 0.04),
            (31.0, 1.49, 1.76, 4.01, 1.96, -330.0, 0.045),
            (60.0, 1.87, 0.96, 0.65, 1.94, -280.0, 0.02),
        ];
        let dev = Device::Cpu;
        let n = cases.len();
        let pick = |k: usize| -> Vec<f64> {
            cases
                .iter()
                .map(|c| [c.0, c.1, c.2, c.3, c.4, c.5, c.6][k])
                .collect()
        };
        let h = Var::from_tensor(&t(&pick(0))).unwrap();
        let bh = Var::from_tensor(&t(&pick(1))).unwrap();
        let alpha = Var::from_tensor(&t(&pick(4))).unwrap();
        let (w, l, du, tc) = (t(&pick(2)), t(&pick(3)), t(&pick(5)), t(&pick(6)));
        let fv_t = Tensor::new(&[fv], &dev).unwrap();
        let fu_t = Tensor::new(&[fu], &dev).unwrap();
        let g = CellGeometry {
            fv: &fv_t,
            fu: &fu_t,
            h: h.as_tensor(),
            big_h: bh.as_tensor(),
            w3: &w,
            l3: &l,
            alpha: alpha.as_tensor(),
            du: &du,
            t_centre: &tc,
        };
        let z = cell_depth(&g, Formula::Full).unwrap();
        let zs: Vec<f64> = z.to_vec1().unwrap();
        let grads = z.sum_all().unwrap().backward().unwrap();
        let grad = |v: &Var| -> Vec<f64> { grads.get(v.as_tensor()).unwrap().to_vec1().unwrap() };
        let (gh, gbh, ga) = (grad(&h), grad(&bh), grad(&alpha));
        let eps = 1e-6;
        for i in 0..n {
            let c = cases[i];
            let f = |h: f64, bh: f64, a: f64| reference(fv, fu, h, bh, c.2, c.3, a, c.5, c.6);
            // Same value as Eq. 1 of the library on the same inputs.
            let want = f(c.0, c.1, c.4);
            assert!((zs[i] - want).abs() < 1e-9, "case {i}: {} vs {want}", zs[i]);
            let fd_h = (f(c.0 + eps, c.1, c.4) - f(c.0 - eps, c.1, c.4)) / (2.0 * eps);
            let fd_bh = (f(c.0, c.1 + eps, c.4) - f(c.0, c.1 - eps, c.4)) / (2.0 * eps);
            let fd_a = (f(c.0, c.1, c.4 + eps) - f(c.0, c.1, c.4 - eps)) / (2.0 * eps);
            for (name, fd, ag) in [
                ("h", fd_h, gh[i]),
                ("H", fd_bh, gbh[i]),
                ("alpha", fd_a, ga[i]),
            ] {
                assert!(fd.abs() > 1e-4, "case {i}: d z / d {name} vanishes");
                assert!(
                    (fd - ag).abs() < 1e-5 * (1.0 + fd.abs()),
                    "case {i}: d z / d {name}: finite difference {fd} vs autograd {ag}"
                );
            }
        }
        // The pinhole check: with dz = 0 (l = w = 0) every formula is fv H / h.
        let zero = t(&[0.0; 4]);
        let g0 = CellGeometry {
            w3: &zero,
            l3: &zero,
            ..g
        };
        let z0: Vec<f64> = cell_depth(&g0, Formula::Full).unwrap().to_vec1().unwrap();
        let z1: Vec<f64> = cell_depth(&g0, Formula::V1).unwrap().to_vec1().unwrap();
        for i in 0..n {
            let v2 = fv * cases[i].1 / cases[i].0;
            assert!((z0[i] - v2).abs() < 1e-9 && (z1[i] - v2).abs() < 1e-9);
        }
    }
}
