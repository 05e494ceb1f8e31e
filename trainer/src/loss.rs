//! The training losses of the paper's supplementary material, all weights
//! 1: focal loss on the heatmap, L1 on the 2D/3D offsets and the 2D/3D
//! sizes, MultiBin on the heading, the Laplacian aleatoric L1 on depth (or
//! plain L1, the enhanced-baseline table's row without uncertainty).

use candle_core::{Result, Tensor, D};

use crate::model::{Outputs, HEADING_BINS};
use crate::nn::log_softmax_last;

/// The targets of one batch, as tensors (M slots per image).
pub struct BatchTargets {
    /// `[B, C, H, W]` Gaussian heatmaps.
    pub heatmap: Tensor,
    /// `[B, M]` u32: `row * W + col` of each slot.
    pub indices: Tensor,
    /// `[B, M]` float: 1 where the slot holds an object.
    pub mask: Tensor,
    pub offset_2d: Tensor,
    pub size_2d: Tensor,
    pub offset_3d: Tensor,
    /// `[B, M, 3]` residual to the class mean size.
    pub size_3d: Tensor,
    /// `[B, M]` u32.
    pub heading_bin: Tensor,
    /// `[B, M]`.
    pub heading_res: Tensor,
    /// `[B, M]` metres.
    pub depth: Tensor,
}

/// Every loss term of one step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LossTerms {
    pub heatmap: f64,
    pub offset_2d: f64,
    pub size_2d: f64,
    pub offset_3d: f64,
    pub size_3d: f64,
    pub heading: f64,
    pub depth: f64,
}

impl LossTerms {
    pub const NAMES: [&'static str; 7] = [
        "heatmap",
        "offset_2d",
        "size_2d",
        "offset_3d",
        "size_3d",
        "heading",
        "depth",
    ];

    pub fn values(&self) -> [f64; 7] {
        [
            self.heatmap,
            self.offset_2d,
            self.size_2d,
            self.offset_3d,
            self.size_3d,
            self.heading,
            self.depth,
        ]
    }

    pub fn total(&self) -> f64 {
        self.values().iter().sum()
    }
}

/// CornerNet's penalty-reduced focal loss (alpha 2, beta 4) on the sigmoid
/// of the logits, normalised by the number of peaks.
pub fn focal_loss(logits: &Tensor, gt: &Tensor) -> Result<Tensor> {
    let p = candle_nn::ops::sigmoid(logits)?.clamp(1e-4, 1.0 - 1e-4)?;
    let pos = gt.ge(1.0 - 1e-6)?.to_dtype(p.dtype())?;
    let neg = (1.0 - &pos)?;
    let one_minus_p = (1.0 - &p)?;
    let pos_loss = (p.log()? * one_minus_p.sqr()?)?.mul(&pos)?.sum_all()?;
    let neg_weight = (1.0 - gt)?.powf(4.0)?;
    let neg_loss = (one_minus_p.log()? * p.sqr()?)?
        .mul(&neg_weight)?
        .mul(&neg)?
        .sum_all()?;
    let num_pos = pos
        .sum_all()?
        .to_dtype(candle_core::DType::F64)?
        .to_scalar::<f64>()?;
    (pos_loss + neg_loss)? * (-1.0 / num_pos.max(1.0))
}

/// `[B, K, H, W]` predictions at the slots' cells: `[B, M, K]`.
pub fn gather_slots(pred: &Tensor, indices: &Tensor) -> Result<Tensor> {
    let (b, k, h, w) = pred.dims4()?;
    let m = indices.dim(1)?;
    let flat = pred.reshape((b, k, h * w))?.transpose(1, 2)?.contiguous()?;
    let idx = indices
        .unsqueeze(2)?
        .broadcast_as((b, m, k))?
        .contiguous()?;
    flat.gather(&idx, 1)
}

/// Mean of `per_element` (`[B, M, K]` or `[B, M]`) over the slots that
/// hold an object (and their K components).
fn masked_mean(per_element: &Tensor, mask: &Tensor) -> Result<Tensor> {
    let (mask, k) = if per_element.rank() == 3 {
        let k = per_element.dim(2)?;
        (mask.unsqueeze(2)?, k)
    } else {
        (mask.clone(), 1)
    };
    let n = mask
        .sum_all()?
        .to_dtype(candle_core::DType::F64)?
        .to_scalar::<f64>()?;
    per_element.broadcast_mul(&mask)?.sum_all()? * (1.0 / (n * k as f64).max(1.0))
}

fn l1(pred: &Tensor, target: &Tensor, mask: &Tensor) -> Result<Tensor> {
    masked_mean(&(pred - target)?.abs()?, mask)
}

/// MultiBin: cross entropy over the 12 bins plus L1 on the residual of the
/// true bin.
fn multibin(pred: &Tensor, bin: &Tensor, res: &Tensor, mask: &Tensor) -> Result<Tensor> {
    let logits = pred.narrow(2, 0, HEADING_BINS)?;
    let residuals = pred.narrow(2, HEADING_BINS, HEADING_BINS)?.contiguous()?;
    let bin = bin.unsqueeze(2)?.contiguous()?;
    let log_p = log_softmax_last(&logits)?
        .contiguous()?
        .gather(&bin, D::Minus1)?
        .squeeze(2)?;
    let ce = masked_mean(&log_p.neg()?, mask)?;
    let r = residuals.gather(&bin, D::Minus1)?.squeeze(2)?;
    ce + l1(&r, res, mask)?
}

/// Laplacian aleatoric uncertainty L1: `sqrt(2) / sigma |d - d*| + log sigma`.
fn laplacian(depth: &Tensor, log_sigma: &Tensor, target: &Tensor, mask: &Tensor) -> Result<Tensor> {
    let per = ((depth - target)?.abs()?.mul(&log_sigma.neg()?.exp()?)? * std::f64::consts::SQRT_2)?
        .add(log_sigma)?;
    masked_mean(&per, mask)
}

/// The depth term (`--depth-loss`): the paper's Laplacian aleatoric
/// uncertainty L1, or the plain L1 of its "original baseline" row (the
/// log sigma channel then gets no gradient and is not used).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DepthLoss {
    /// `sqrt(2) / sigma |d - d*| + log sigma`.
    Laplacian,
    /// `|d - d*|`.
    L1,
}

/// Every term of the loss and their sum (the tensor to differentiate).
pub fn losses(o: &Outputs, t: &BatchTargets, depth_loss: DepthLoss) -> Result<(Tensor, LossTerms)> {
    let at = |p: &Tensor| gather_slots(p, &t.indices);
    let heat = focal_loss(&o.heatmap, &t.heatmap)?;
    let off2 = l1(&at(&o.offset_2d)?, &t.offset_2d, &t.mask)?;
    let size2 = l1(&at(&o.size_2d)?, &t.size_2d, &t.mask)?;
    let off3 = l1(&at(&o.offset_3d)?, &t.offset_3d, &t.mask)?;
    let size3 = l1(&at(&o.size_3d)?, &t.size_3d, &t.mask)?;
    let head = multibin(&at(&o.heading)?, &t.heading_bin, &t.heading_res, &t.mask)?;
    let depth_at_slots = at(&o.depth)?.squeeze(2)?;
    let depth = match depth_loss {
        DepthLoss::Laplacian => laplacian(
            &depth_at_slots,
            &at(&o.log_sigma)?.squeeze(2)?,
            &t.depth,
            &t.mask,
        )?,
        DepthLoss::L1 => l1(&depth_at_slots, &t.depth, &t.mask)?,
    };
    let parts = [&heat, &off2, &size2, &off3, &size3, &head, &depth];
    let mut total = heat.clone();
    for p in &parts[1..] {
        total = (total + *p)?;
    }
    let v = |x: &Tensor| -> Result<f64> { x.to_dtype(candle_core::DType::F64)?.to_scalar::<f64>() };
    let terms = LossTerms {
        heatmap: v(&heat)?,
        offset_2d: v(&off2)?,
        size_2d: v(&size2)?,
        offset_3d: v(&off3)?,
        size_3d: v(&size3)?,
        heading: v(&head)?,
        depth: v(&depth)?,
    };
    Ok((total, terms))
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    fn t(v: Vec<f64>, shape: &[usize]) -> Tensor {
        Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
    }

    #[test]
    fn focal_loss_by_hand() {
        // One peak (gt 1, logit 0: p = 0.5) and one negative with gt 0.5,
        // logit 0: pos -(0.5^2 log 0.5), neg -(0.5^4 * 0.5^2 log 0.5).
        let logits = t(vec![0.0, 0.0], &[1, 1, 1, 2]);
        let gt = t(vec![1.0, 0.5], &[1, 1, 1, 2]);
        let got: f64 = focal_loss(&logits, &gt).unwrap().to_scalar().unwrap();
        let l = 0.5f64.ln();
        let want = -(0.25 * l + 0.0625 * 0.25 * l);
        assert!((got - want).abs() < 1e-9, "{got} vs {want}");
    }

    #[test]
    fn gathers_the_slot_cells_and_masks_empty_slots() {
        // [1, 2, 2, 3] predictions; slot 0 at cell 4 (row 1, col 1), slot 1 empty.
        let pred = t((0..12).map(|v| v as f64).collect(), &[1, 2, 2, 3]);
        let idx = Tensor::from_vec(vec![4u32, 0], (1, 2), &Device::Cpu).unwrap();
        let g: Vec<Vec<f64>> = gather_slots(&pred, &idx)
            .unwrap()
            .squeeze(0)
            .unwrap()
            .to_vec2()
            .unwrap();
        assert_eq!(g, vec![vec![4.0, 10.0], vec![0.0, 6.0]]);
        let target = t(vec![5.0, 10.0, 100.0, 100.0], &[1, 2, 2]);
        let mask = t(vec![1.0, 0.0], &[1, 2]);
        let got: f64 = l1(&gather_slots(&pred, &idx).unwrap(), &target, &mask)
            .unwrap()
            .to_scalar()
            .unwrap();
        // |4 - 5| and |10 - 10| over 2 components of the one object.
        assert!((got - 0.5).abs() < 1e-12);
    }

    #[test]
    fn multibin_and_laplacian_by_hand() {
        // 12 equal logits: cross entropy log 12; residual of bin 3 is 0.3
        // against 0.1.
        let mut v = vec![0.0; 24];
        v[HEADING_BINS + 3] = 0.3;
        let pred = t(v, &[1, 1, 24]);
        let bin = Tensor::from_vec(vec![3u32], (1, 1), &Device::Cpu).unwrap();
        let res = t(vec![0.1], &[1, 1]);
        let mask = t(vec![1.0], &[1, 1]);
        let got: f64 = multibin(&pred, &bin, &res, &mask)
            .unwrap()
            .to_scalar()
            .unwrap();
        assert!((got - (12f64.ln() + 0.2)).abs() < 1e-9, "{got}");
        let got: f64 = laplacian(
            &t(vec![12.0], &[1, 1]),
            &t(vec![0.5], &[1, 1]),
            &t(vec![10.0], &[1, 1]),
            &mask,
        )
        .unwrap()
        .to_scalar()
        .unwrap();
        let want = std::f64::consts::SQRT_2 * 2.0 / 0.5f64.exp() + 0.5;
        assert!((got - want).abs() < 1e-9);
    }

    #[test]
    fn depth_loss_is_laplacian_or_plain_l1_and_leaves_the_other_terms_alone() {
        use crate::model::Outputs;
        let dev = Device::Cpu;
        // [1, K, 1, 2] maps; the one object sits at cell 1.
        let map = |k: usize, v: f64| t(vec![v; 2 * k], &[1, k, 1, 2]);
        let depth = t(vec![12.0, 7.0], &[1, 1, 1, 2]);
        let outputs = Outputs {
            heatmap: map(1, 0.0),
            offset_2d: map(2, 0.1),
            size_2d: map(2, 3.0),
            offset_3d: map(2, 0.2),
            size_3d: map(3, 0.0),
            heading: map(24, 0.0),
            depth,
            log_sigma: map(1, 0.5),
            geo_depth: None,
        };
        let u32s = |v: Vec<u32>| Tensor::from_vec(v, (1, 1), &dev).unwrap();
        let targets = BatchTargets {
            heatmap: t(vec![0.0, 1.0], &[1, 1, 1, 2]),
            indices: u32s(vec![1]),
            mask: t(vec![1.0], &[1, 1]),
            offset_2d: t(vec![0.0, 0.0], &[1, 1, 2]),
            size_2d: t(vec![3.0, 3.0], &[1, 1, 2]),
            offset_3d: t(vec![0.0, 0.0], &[1, 1, 2]),
            size_3d: t(vec![0.0; 3], &[1, 1, 3]),
            heading_bin: u32s(vec![0]),
            heading_res: t(vec![0.0], &[1, 1]),
            depth: t(vec![10.0], &[1, 1]),
        };
        let (_, lap) = losses(&outputs, &targets, DepthLoss::Laplacian).unwrap();
        let (total, plain) = losses(&outputs, &targets, DepthLoss::L1).unwrap();
        // Cell 1 predicts 7 m against 10 m, log sigma 0.5.
        let want_lap = std::f64::consts::SQRT_2 * 3.0 / 0.5f64.exp() + 0.5;
        assert!((lap.depth - want_lap).abs() < 1e-9, "{}", lap.depth);
        assert!((plain.depth - 3.0).abs() < 1e-12, "{}", plain.depth);
        assert_eq!(
            LossTerms { depth: 0.0, ..lap },
            LossTerms {
                depth: 0.0,
                ..plain
            }
        );
        let total: f64 = total.to_scalar().unwrap();
        assert!((total - plain.total()).abs() < 1e-9);
    }
}
