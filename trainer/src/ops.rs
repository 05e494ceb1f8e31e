//! CPU kernels with their own backward passes, for the layers whose candle
//! backward is slow on CPU: im2col / col2im (convolution as a matrix
//! product: candle's conv backward goes through a naive transposed
//! convolution), batch normalisation and a per-channel affine map (candle
//! reduces broadcast gradients over strided dimensions element by element),
//! and 2x nearest upsampling. Each kernel is checked against candle's own
//! op or a finite difference in the tests below.
//!
//! Inputs are made contiguous by the wrappers; kernels run on f32 and f64.

use candle_core::{CpuStorage, CustomOp1, CustomOp3, Layout, Result, Shape, Tensor, WithDType};
use rayon::prelude::*;

fn slice<'a, T: WithDType>(s: &'a CpuStorage, l: &Layout) -> Result<&'a [T]> {
    let (a, b) = l
        .contiguous_offsets()
        .ok_or_else(|| candle_core::Error::Msg("kitti-train op: non-contiguous input".into()))?;
    Ok(&T::cpu_storage_as_slice(s)?[a..b])
}

/// Runs `f` on the storage's element type (f32 or f64).
macro_rules! dispatch {
    ($s:expr, $f:ident ( $($arg:expr),* )) => {
        match $s {
            CpuStorage::F32(_) => $f::<f32>($($arg),*),
            CpuStorage::F64(_) => $f::<f64>($($arg),*),
            other => Err(candle_core::Error::UnsupportedDTypeForOp(
                candle_core::backend::BackendStorage::dtype(other),
                "kitti-train op",
            )),
        }
    };
}

/// Convolution geometry: `[B, C, H, W]` input, square kernel `k`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvGeom {
    pub b: usize,
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub k: usize,
    pub stride: usize,
    pub pad: usize,
}

impl ConvGeom {
    pub fn out_h(&self) -> usize {
        (self.h + 2 * self.pad - self.k) / self.stride + 1
    }
    pub fn out_w(&self) -> usize {
        (self.w + 2 * self.pad - self.k) / self.stride + 1
    }
    /// Rows of the column matrix: `C * k * k`.
    pub fn rows(&self) -> usize {
        self.c * self.k * self.k
    }
    fn out_n(&self) -> usize {
        self.out_h() * self.out_w()
    }
    /// For kernel tap `(ky, kx)`: every output row `oy` that reads an input
    /// row, with that row `y`, and the output columns `ox0..ox1` that read
    /// inside the image (input column `ox * stride + kx - pad`).
    fn tap_rows(&self, ky: usize, kx: usize) -> (Vec<(usize, usize)>, usize, usize) {
        let (s, p) = (self.stride as isize, self.pad as isize);
        let rows = (0..self.out_h())
            .filter_map(|oy| {
                let y = oy as isize * s + ky as isize - p;
                (y >= 0 && (y as usize) < self.h).then_some((oy, y as usize))
            })
            .collect();
        let lo = (p - kx as isize).max(0);
        let ox0 = ((lo + s - 1) / s) as usize;
        let hi = self.w as isize - 1 + p - kx as isize;
        let ox1 = if hi < 0 {
            0
        } else {
            ((hi / s) as usize + 1).min(self.out_w())
        };
        (rows, ox0.min(ox1), ox1)
    }
}

fn im2col<T: WithDType>(g: &ConvGeom, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
    let x = slice::<T>(s, l)?;
    let (kk, n, hw) = (g.k * g.k, g.out_n(), g.h * g.w);
    let ow = g.out_w();
    let bn = g.b * n;
    let mut out = vec![T::zero(); g.rows() * bn];
    // Row (c, ky, kx) holds that tap for every output pixel of every image.
    out.par_chunks_mut(bn).enumerate().for_each(|(r, row)| {
        let (c, tap) = (r / kk, r % kk);
        let (ky, kx) = (tap / g.k, tap % g.k);
        let (rows, ox0, ox1) = g.tap_rows(ky, kx);
        if ox0 >= ox1 {
            // The tap reads no column of the image: the row stays zero.
            return;
        }
        for bi in 0..g.b {
            let src = &x[(bi * g.c + c) * hw..(bi * g.c + c + 1) * hw];
            let dst = &mut row[bi * n..(bi + 1) * n];
            // Input column of output column ox0; the tap then steps by the
            // stride (a plain copy at stride 1).
            let x0 = ox0 * g.stride + kx - g.pad;
            for &(oy, y) in &rows {
                let (d, s) = (
                    &mut dst[oy * ow + ox0..oy * ow + ox1],
                    &src[y * g.w + x0..(y + 1) * g.w],
                );
                if g.stride == 1 {
                    d.copy_from_slice(&s[..d.len()]);
                } else {
                    for (dv, sv) in d.iter_mut().zip(s.iter().step_by(g.stride)) {
                        *dv = *sv;
                    }
                }
            }
        }
    });
    Ok((T::to_cpu_storage_owned(out), Shape::from((g.rows(), bn))))
}

fn col2im<T: WithDType>(g: &ConvGeom, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
    let cols = slice::<T>(s, l)?;
    let (kk, n, hw) = (g.k * g.k, g.out_n(), g.h * g.w);
    let ow = g.out_w();
    let bn = g.b * n;
    let mut out = vec![T::zero(); g.b * g.c * hw];
    out.par_chunks_mut(hw).enumerate().for_each(|(bc, img)| {
        let (bi, c) = (bc / g.c, bc % g.c);
        for tap in 0..kk {
            let (ky, kx) = (tap / g.k, tap % g.k);
            let (rows, ox0, ox1) = g.tap_rows(ky, kx);
            if ox0 >= ox1 {
                continue;
            }
            let r = c * kk + tap;
            let col = &cols[r * bn + bi * n..r * bn + (bi + 1) * n];
            let x0 = ox0 * g.stride + kx - g.pad;
            for &(oy, y) in &rows {
                let (d, s) = (
                    &mut img[y * g.w + x0..(y + 1) * g.w],
                    &col[oy * ow + ox0..oy * ow + ox1],
                );
                for (dv, sv) in d.iter_mut().step_by(g.stride).zip(s) {
                    *dv += *sv;
                }
            }
        }
    });
    Ok((
        T::to_cpu_storage_owned(out),
        Shape::from((g.b, g.c, g.h, g.w)),
    ))
}

/// `[B, C, H, W]` to the column matrix `[C k k, B H_out W_out]` (images
/// side by side, so that one 2D matrix product does the whole batch).
pub struct Im2Col(pub ConvGeom);
/// The adjoint of [`Im2Col`]: sums columns back onto the image.
pub struct Col2Im(pub ConvGeom);

impl CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "kitti-train-im2col"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        dispatch!(s, im2col(&self.0, s, l))
    }
    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.apply_op1_no_bwd(&Col2Im(self.0))?))
    }
}

impl CustomOp1 for Col2Im {
    fn name(&self) -> &'static str {
        "kitti-train-col2im"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        dispatch!(s, col2im(&self.0, s, l))
    }
    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.apply_op1_no_bwd(&Im2Col(self.0))?))
    }
}

/// 2D convolution without bias as im2col and one matrix product.
/// `weight` is `[O, C, k, k]`, padding `k / 2`.
pub fn conv2d(x: &Tensor, weight: &Tensor, stride: usize) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    let (o, _, k, _) = weight.dims4()?;
    let g = ConvGeom {
        b,
        c,
        h,
        w,
        k,
        stride,
        pad: k / 2,
    };
    let cols = x.contiguous()?.apply_op1(Im2Col(g))?;
    let y = weight.reshape((o, g.rows()))?.matmul(&cols)?;
    y.reshape((o, b, g.out_h(), g.out_w()))?
        .transpose(0, 1)?
        .contiguous()
}

/// Per-channel sums over (B, H, W) of `[B, C, H*W]` data, of `f(ch, i)`
/// for the channel `ch` and the element index `i`: one value per channel.
/// Eight partial sums per channel, so the additions do not wait on each
/// other (a single running sum made these passes a seventh of a training
/// step).
fn channel_sums(b: usize, c: usize, hw: usize, f: impl Fn(usize, usize) -> f64 + Sync) -> Vec<f64> {
    const LANES: usize = 8;
    (0..c)
        .into_par_iter()
        .map(|ch| {
            let mut acc = [0.0f64; LANES];
            for bi in 0..b {
                let base = (bi * c + ch) * hw;
                let whole = base + hw / LANES * LANES;
                for i in (base..whole).step_by(LANES) {
                    for (k, a) in acc.iter_mut().enumerate() {
                        *a += f(ch, i + k);
                    }
                }
                for i in whole..base + hw {
                    acc[0] += f(ch, i);
                }
            }
            acc.iter().sum()
        })
        .collect()
}

fn dims_bchw(l: &Layout) -> Result<(usize, usize, usize)> {
    let (b, c, h, w) = l.shape().dims4()?;
    Ok((b, c, h * w))
}

/// Mean and biased variance per channel of `[B, C, H, W]`: `[2, C]`.
pub struct ChannelStats;

fn stats<T: WithDType>(s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
    let x = slice::<T>(s, l)?;
    let (b, c, hw) = dims_bchw(l)?;
    let n = (b * hw) as f64;
    let mean: Vec<f64> = channel_sums(b, c, hw, |_, i| x[i].to_f64())
        .iter()
        .map(|s| s / n)
        .collect();
    let var = channel_sums(b, c, hw, |ch, i| {
        let d = x[i].to_f64() - mean[ch];
        d * d
    });
    let out: Vec<T> = mean
        .iter()
        .copied()
        .chain(var.iter().map(|v| v / n))
        .map(T::from_f64)
        .collect();
    Ok((T::to_cpu_storage_owned(out), Shape::from((2, c))))
}

impl CustomOp1 for ChannelStats {
    fn name(&self) -> &'static str {
        "kitti-train-channel-stats"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        dispatch!(s, stats(s, l))
    }
}

/// Training-mode batch normalisation of `[B, C, H, W]` with `gamma`, `beta`
/// `[C]`, batch statistics, its exact backward.
pub struct BatchNormTrain {
    pub eps: f64,
}

fn bn_fwd<T: WithDType>(
    eps: f64,
    s1: &CpuStorage,
    l1: &Layout,
    s2: &CpuStorage,
    l2: &Layout,
    s3: &CpuStorage,
    l3: &Layout,
) -> Result<(CpuStorage, Shape)> {
    let x = slice::<T>(s1, l1)?;
    let gamma = slice::<T>(s2, l2)?;
    let beta = slice::<T>(s3, l3)?;
    let (b, c, hw) = dims_bchw(l1)?;
    let n = (b * hw) as f64;
    let mean: Vec<f64> = channel_sums(b, c, hw, |_, i| x[i].to_f64())
        .iter()
        .map(|s| s / n)
        .collect();
    let var = channel_sums(b, c, hw, |ch, i| {
        let d = x[i].to_f64() - mean[ch];
        d * d
    });
    let inv: Vec<f64> = var.iter().map(|v| 1.0 / (v / n + eps).sqrt()).collect();
    let mut out = vec![T::zero(); x.len()];
    out.par_chunks_mut(hw).enumerate().for_each(|(bc, o)| {
        let ch = bc % c;
        let (m, s, g, be) = (mean[ch], inv[ch], gamma[ch].to_f64(), beta[ch].to_f64());
        for (v, xi) in o.iter_mut().zip(&x[bc * hw..(bc + 1) * hw]) {
            *v = T::from_f64((xi.to_f64() - m) * s * g + be);
        }
    });
    Ok((T::to_cpu_storage_owned(out), l1.shape().clone()))
}

/// The gradients of [`BatchNormTrain`], packed as `[dx..., dgamma (C),
/// dbeta (C)]` so that one op returns all three.
struct BatchNormGrad {
    eps: f64,
}

fn bn_grad<T: WithDType>(
    eps: f64,
    s1: &CpuStorage,
    l1: &Layout,
    s2: &CpuStorage,
    l2: &Layout,
    s3: &CpuStorage,
    l3: &Layout,
) -> Result<(CpuStorage, Shape)> {
    let x = slice::<T>(s1, l1)?;
    let gamma = slice::<T>(s2, l2)?;
    let gy = slice::<T>(s3, l3)?;
    let (b, c, hw) = dims_bchw(l1)?;
    let n = (b * hw) as f64;
    let mean: Vec<f64> = channel_sums(b, c, hw, |_, i| x[i].to_f64())
        .iter()
        .map(|s| s / n)
        .collect();
    let var = channel_sums(b, c, hw, |ch, i| {
        let d = x[i].to_f64() - mean[ch];
        d * d
    });
    let inv: Vec<f64> = var.iter().map(|v| 1.0 / (v / n + eps).sqrt()).collect();
    let xhat = |ch: usize, i: usize| (x[i].to_f64() - mean[ch]) * inv[ch];
    let sum_g = channel_sums(b, c, hw, |_, i| gy[i].to_f64());
    let sum_gx = channel_sums(b, c, hw, |ch, i| gy[i].to_f64() * xhat(ch, i));
    let total = x.len();
    let mut out = vec![T::zero(); total + 2 * c];
    out[..total]
        .par_chunks_mut(hw)
        .enumerate()
        .for_each(|(bc, o)| {
            let ch = bc % c;
            let k = gamma[ch].to_f64() * inv[ch] / n;
            for (j, v) in o.iter_mut().enumerate() {
                let i = bc * hw + j;
                *v = T::from_f64(k * (n * gy[i].to_f64() - sum_g[ch] - xhat(ch, i) * sum_gx[ch]));
            }
        });
    for ch in 0..c {
        out[total + ch] = T::from_f64(sum_gx[ch]);
        out[total + c + ch] = T::from_f64(sum_g[ch]);
    }
    Ok((T::to_cpu_storage_owned(out), Shape::from(total + 2 * c)))
}

impl CustomOp3 for BatchNormTrain {
    fn name(&self) -> &'static str {
        "kitti-train-batch-norm"
    }
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        dispatch!(s1, bn_fwd(self.eps, s1, l1, s2, l2, s3, l3))
    }
    fn bwd(
        &self,
        x: &Tensor,
        gamma: &Tensor,
        _beta: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let packed =
            x.apply_op3_no_bwd(gamma, &grad.contiguous()?, &BatchNormGrad { eps: self.eps })?;
        unpack_grads(&packed, x, gamma.elem_count())
    }
}

impl CustomOp3 for BatchNormGrad {
    fn name(&self) -> &'static str {
        "kitti-train-batch-norm-grad"
    }
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        dispatch!(s1, bn_grad(self.eps, s1, l1, s2, l2, s3, l3))
    }
}

/// `y = x * scale[c] + shift[c]` on `[B, C, H, W]`, with its backward:
/// convolution bias (scale 1) and batch normalisation with running
/// statistics.
pub struct ChannelAffine;
struct ChannelAffineGrad;

fn affine_fwd<T: WithDType>(
    s1: &CpuStorage,
    l1: &Layout,
    s2: &CpuStorage,
    l2: &Layout,
    s3: &CpuStorage,
    l3: &Layout,
) -> Result<(CpuStorage, Shape)> {
    let x = slice::<T>(s1, l1)?;
    let scale = slice::<T>(s2, l2)?;
    let shift = slice::<T>(s3, l3)?;
    let (_, c, hw) = dims_bchw(l1)?;
    let mut out = vec![T::zero(); x.len()];
    out.par_chunks_mut(hw).enumerate().for_each(|(bc, o)| {
        let (a, s) = (scale[bc % c], shift[bc % c]);
        for (v, xi) in o.iter_mut().zip(&x[bc * hw..(bc + 1) * hw]) {
            *v = *xi * a + s;
        }
    });
    Ok((T::to_cpu_storage_owned(out), l1.shape().clone()))
}

/// Packed `[dx..., dscale (C), dshift (C)]`.
fn affine_grad<T: WithDType>(
    s1: &CpuStorage,
    l1: &Layout,
    s2: &CpuStorage,
    l2: &Layout,
    s3: &CpuStorage,
    l3: &Layout,
) -> Result<(CpuStorage, Shape)> {
    let x = slice::<T>(s1, l1)?;
    let scale = slice::<T>(s2, l2)?;
    let gy = slice::<T>(s3, l3)?;
    let (b, c, hw) = dims_bchw(l1)?;
    let total = x.len();
    let mut out = vec![T::zero(); total + 2 * c];
    out[..total]
        .par_chunks_mut(hw)
        .enumerate()
        .for_each(|(bc, o)| {
            let a = scale[bc % c];
            for (v, g) in o.iter_mut().zip(&gy[bc * hw..(bc + 1) * hw]) {
                *v = *g * a;
            }
        });
    let ds = channel_sums(b, c, hw, |_, i| gy[i].to_f64() * x[i].to_f64());
    let dt = channel_sums(b, c, hw, |_, i| gy[i].to_f64());
    for ch in 0..c {
        out[total + ch] = T::from_f64(ds[ch]);
        out[total + c + ch] = T::from_f64(dt[ch]);
    }
    Ok((T::to_cpu_storage_owned(out), Shape::from(total + 2 * c)))
}

impl CustomOp3 for ChannelAffine {
    fn name(&self) -> &'static str {
        "kitti-train-channel-affine"
    }
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        dispatch!(s1, affine_fwd(s1, l1, s2, l2, s3, l3))
    }
    fn bwd(
        &self,
        x: &Tensor,
        scale: &Tensor,
        _shift: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let packed = x.apply_op3_no_bwd(scale, &grad.contiguous()?, &ChannelAffineGrad)?;
        unpack_grads(&packed, x, scale.elem_count())
    }
}

/// The three gradients of a per-channel op whose backward packs them into
/// one flat tensor: `dx` (as many values as `x`, in `x`'s shape), then the
/// `channels` values of the first and of the second per-channel input.
type Grads3 = (Option<Tensor>, Option<Tensor>, Option<Tensor>);
fn unpack_grads(packed: &Tensor, x: &Tensor, channels: usize) -> Result<Grads3> {
    let total = x.elem_count();
    Ok((
        Some(packed.narrow(0, 0, total)?.reshape(x.shape())?),
        Some(packed.narrow(0, total, channels)?),
        Some(packed.narrow(0, total + channels, channels)?),
    ))
}

impl CustomOp3 for ChannelAffineGrad {
    fn name(&self) -> &'static str {
        "kitti-train-channel-affine-grad"
    }
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        dispatch!(s1, affine_grad(s1, l1, s2, l2, s3, l3))
    }
}

/// Nearest upsampling by 2 of `[B, C, H, W]`; backward sums 2x2 blocks.
pub struct Upsample2;
struct Downsum2;

fn up2<T: WithDType>(s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
    let x = slice::<T>(s, l)?;
    let (b, c, h, w) = l.shape().dims4()?;
    let mut out = vec![T::zero(); x.len() * 4];
    out.par_chunks_mut(4 * h * w)
        .enumerate()
        .for_each(|(bc, o)| {
            let src = &x[bc * h * w..(bc + 1) * h * w];
            for y in 0..2 * h {
                for xx in 0..2 * w {
                    o[y * 2 * w + xx] = src[(y / 2) * w + xx / 2];
                }
            }
        });
    Ok((
        T::to_cpu_storage_owned(out),
        Shape::from((b, c, 2 * h, 2 * w)),
    ))
}

fn down2<T: WithDType>(s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
    let x = slice::<T>(s, l)?;
    let (b, c, h2, w2) = l.shape().dims4()?;
    let (h, w) = (h2 / 2, w2 / 2);
    let mut out = vec![T::zero(); b * c * h * w];
    out.par_chunks_mut(h * w).enumerate().for_each(|(bc, o)| {
        let src = &x[bc * h2 * w2..(bc + 1) * h2 * w2];
        for y in 0..h2 {
            for xx in 0..w2 {
                o[(y / 2) * w + xx / 2] += src[y * w2 + xx];
            }
        }
    });
    Ok((T::to_cpu_storage_owned(out), Shape::from((b, c, h, w))))
}

impl CustomOp1 for Upsample2 {
    fn name(&self) -> &'static str {
        "kitti-train-upsample2"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        dispatch!(s, up2(s, l))
    }
    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.apply_op1_no_bwd(&Downsum2)?))
    }
}

impl CustomOp1 for Downsum2 {
    fn name(&self) -> &'static str {
        "kitti-train-downsum2"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        dispatch!(s, down2(s, l))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};
    use kitti_prep::rng::Rng;

    fn randn(shape: &[usize], seed: u64) -> Tensor {
        let mut r = Rng::new(seed);
        let n: usize = shape.iter().product();
        Tensor::from_vec(
            (0..n).map(|_| r.normal()).collect::<Vec<f64>>(),
            shape,
            &Device::Cpu,
        )
        .unwrap()
    }

    fn max_diff(a: &Tensor, b: &Tensor) -> f64 {
        (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .flatten_all()
            .unwrap()
            .max(0)
            .unwrap()
            .to_scalar::<f64>()
            .unwrap()
    }

    #[test]
    fn conv_and_its_gradients_match_candles_conv2d() {
        for (k, stride, h, w) in [(3, 1, 6, 8), (3, 2, 6, 8), (1, 1, 4, 5), (3, 2, 7, 5)] {
            let x = Var::from_tensor(&randn(&[2, 3, h, w], 1)).unwrap();
            let wt = Var::from_tensor(&randn(&[4, 3, k, k], 2)).unwrap();
            let ours = conv2d(x.as_tensor(), wt.as_tensor(), stride).unwrap();
            let theirs = x
                .as_tensor()
                .conv2d(wt.as_tensor(), k / 2, stride, 1, 1)
                .unwrap();
            assert_eq!(ours.dims(), theirs.dims());
            assert!(max_diff(&ours, &theirs) < 1e-10);
            let probe = randn(ours.dims(), 3);
            let g1 = ours
                .mul(&probe)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            let g2 = theirs
                .mul(&probe)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            assert!(
                max_diff(
                    g1.get(wt.as_tensor()).unwrap(),
                    g2.get(wt.as_tensor()).unwrap()
                ) < 1e-9
            );
            // The input gradient by finite differences, independently of
            // candle (whose conv backward sizes its output padding from the
            // height alone).
            let gx = g1
                .get(x.as_tensor())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f64>()
                .unwrap();
            let base: Vec<f64> = x.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
            let f = |v: Vec<f64>| -> f64 {
                let t = Tensor::from_vec(v, (2, 3, h, w), &Device::Cpu).unwrap();
                conv2d(&t, wt.as_tensor(), stride)
                    .unwrap()
                    .mul(&probe)
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .to_scalar()
                    .unwrap()
            };
            for i in [0, 5, base.len() / 2, base.len() - 1] {
                let (mut p, mut m) = (base.clone(), base.clone());
                p[i] += 1e-6;
                m[i] -= 1e-6;
                let fd = (f(p) - f(m)) / 2e-6;
                assert!(
                    (fd - gx[i]).abs() < 1e-6,
                    "k{k} s{stride}: {fd} vs {}",
                    gx[i]
                );
            }
        }
    }

    #[test]
    fn batch_norm_matches_the_formula_and_finite_differences() {
        let x = Var::from_tensor(&randn(&[2, 3, 4, 5], 4)).unwrap();
        let gamma = Var::from_tensor(&randn(&[3], 5)).unwrap();
        let beta = Var::from_tensor(&randn(&[3], 6)).unwrap();
        let eps = 1e-5;
        let y = x
            .as_tensor()
            .apply_op3(gamma.as_tensor(), beta.as_tensor(), BatchNormTrain { eps })
            .unwrap();
        // The same with candle's ops.
        let mean = x.as_tensor().mean_keepdim((0, 2, 3)).unwrap();
        let var = x
            .as_tensor()
            .broadcast_sub(&mean)
            .unwrap()
            .sqr()
            .unwrap()
            .mean_keepdim((0, 2, 3))
            .unwrap();
        let reference = x
            .as_tensor()
            .broadcast_sub(&mean)
            .unwrap()
            .broadcast_div(&(var + eps).unwrap().sqrt().unwrap())
            .unwrap()
            .broadcast_mul(&gamma.as_tensor().reshape((1, 3, 1, 1)).unwrap())
            .unwrap()
            .broadcast_add(&beta.as_tensor().reshape((1, 3, 1, 1)).unwrap())
            .unwrap();
        assert!(max_diff(&y, &reference) < 1e-10);
        let probe = randn(&[2, 3, 4, 5], 7);
        let g1 = y
            .mul(&probe)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let g2 = reference
            .mul(&probe)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        for v in [&x, &gamma, &beta] {
            let d = max_diff(
                g1.get(v.as_tensor()).unwrap(),
                g2.get(v.as_tensor()).unwrap(),
            );
            assert!(d < 1e-9, "{d}");
        }
        let st: Vec<Vec<f64>> = x
            .as_tensor()
            .apply_op1_no_bwd(&ChannelStats)
            .unwrap()
            .to_vec2()
            .unwrap();
        let m: Vec<f64> = mean.flatten_all().unwrap().to_vec1().unwrap();
        assert!((st[0][1] - m[1]).abs() < 1e-12);
    }

    #[test]
    fn channel_affine_and_upsampling_match_candle_ops() {
        let x = Var::from_tensor(&randn(&[2, 3, 2, 3], 8)).unwrap();
        let a = Var::from_tensor(&randn(&[3], 9)).unwrap();
        let s = Var::from_tensor(&randn(&[3], 10)).unwrap();
        let y = x
            .as_tensor()
            .apply_op3(a.as_tensor(), s.as_tensor(), ChannelAffine)
            .unwrap();
        let r = x
            .as_tensor()
            .broadcast_mul(&a.as_tensor().reshape((1, 3, 1, 1)).unwrap())
            .unwrap()
            .broadcast_add(&s.as_tensor().reshape((1, 3, 1, 1)).unwrap())
            .unwrap();
        assert!(max_diff(&y, &r) < 1e-12);
        let probe = randn(&[2, 3, 2, 3], 11);
        let g1 = y
            .mul(&probe)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let g2 = r
            .mul(&probe)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        for v in [&x, &a, &s] {
            assert!(
                max_diff(
                    g1.get(v.as_tensor()).unwrap(),
                    g2.get(v.as_tensor()).unwrap()
                ) < 1e-12
            );
        }
        let u = x.as_tensor().apply_op1(Upsample2).unwrap();
        let ru = x.as_tensor().upsample_nearest2d(4, 6).unwrap();
        assert!(max_diff(&u, &ru) < 1e-15);
        let probe = randn(&[2, 3, 4, 6], 12);
        let g1 = u
            .mul(&probe)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let g2 = ru
            .mul(&probe)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        assert!(
            max_diff(
                g1.get(x.as_tensor()).unwrap(),
                g2.get(x.as_tensor()).unwrap()
            ) < 1e-12
        );
    }
}
