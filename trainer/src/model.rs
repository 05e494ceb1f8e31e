//! The network: a compact backbone to stride 4, the six heads of Sec. 3.2,
//! the geometry module of Sec. 3.3.2 and the depth head.

use candle_core::{DType, Device, Result, Tensor};
use serde::{Deserialize, Serialize};

use crate::geometry::{cell_depth, CellGeometry, Formula};
use crate::nn::{Builder, ConvBnRelu, Head, Init};

/// What the depth head sees besides the backbone features (`--geo`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum GeoMode {
    /// The geometry module with the paper's Eq. 1.
    Full,
    /// The geometry module with Eq. 3.
    V1,
    /// The geometry module with Eq. 2 (`fv H / h`).
    V2,
    /// No geometry module: the depth head sees the backbone features only.
    None,
    /// The paper's 3D-CAT ablation: the three blocks get the raw 2D size,
    /// 3D offset, 3D size and heading predictions instead of `[x, y, z]`.
    Cat3d,
    /// The "pointwise MLP" of the paper's module table: every head's raw
    /// prediction (heatmap logits, 2D offset and size, 3D offset and size,
    /// heading) through three 1x1 conv-BN-ReLU blocks, no formula.
    Pointwise,
}

impl GeoMode {
    pub fn formula(&self) -> Option<Formula> {
        match self {
            GeoMode::Full => Some(Formula::Full),
            GeoMode::V1 => Some(Formula::V1),
            GeoMode::V2 => Some(Formula::V2),
            GeoMode::None | GeoMode::Cat3d | GeoMode::Pointwise => None,
        }
    }
}

/// Everything that fixes the network's shape and its decoding; stored in
/// every checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Channels of the first backbone stage; the stride-4 features have
    /// `2 * width`.
    pub width: usize,
    pub geo: GeoMode,
    /// Heatmap channels in order.
    pub classes: Vec<String>,
    /// Class mean sizes (h, w, l), metres, in channel order: the 3D size
    /// head predicts residuals to them.
    pub mean_sizes: Vec<[f32; 3]>,
    /// Network input (W, H) and output stride.
    pub input: (u32, u32),
    pub stride: u32,
}

pub const HEADING_BINS: usize = 12;
/// Raw prediction channels fed to the blocks in `cat3d` mode: 2D size (2),
/// 3D offset (2), 3D size (3), heading (24).
const CAT3D_CHANNELS: usize = 2 + 2 + 3 + 2 * HEADING_BINS;
/// Raw prediction channels of `pointwise` mode besides the heatmap's: 2D
/// offset (2) and the `cat3d` ones.
const POINTWISE_CHANNELS: usize = 2 + CAT3D_CHANNELS;
/// Metres per unit of the `[x, y, z]` map fed to the blocks.
const XYZ_SCALE: f64 = 10.0;
/// Depth range the geometric depth is clamped to before the `[x, y, z]`
/// map (metres): early predictions give absurd depths.
const GEO_DEPTH_RANGE: (f64, f64) = (0.5, 120.0);
/// Smallest 2D box height (image pixels) the geometry divides by.
const MIN_BOX_H: f64 = 1.0;
const MIN_SIZE_3D: f64 = 0.05;

/// Per-image camera and resize values, `[B, 1, 1, 1]` each.
pub struct CameraBatch {
    pub fu: Tensor,
    pub fv: Tensor,
    pub cu: Tensor,
    pub cv: Tensor,
    /// `P2[2,3]`: the projection centre sits `tz` behind the label frame.
    pub tz: Tensor,
    /// Affine scale and translation, image pixel to input pixel.
    pub s: Tensor,
    pub tx: Tensor,
    pub ty: Tensor,
}

impl CameraBatch {
    /// From the row-major P2 (12 values) and affine (6 values) per image.
    pub fn new(
        p2: &[Vec<f32>],
        affine: &[Vec<f32>],
        device: &Device,
        dtype: DType,
    ) -> Result<CameraBatch> {
        let b = p2.len();
        let col = |f: &dyn Fn(usize) -> f32| -> Result<Tensor> {
            let v: Vec<f32> = (0..b).map(f).collect();
            Tensor::from_vec(v, (b, 1, 1, 1), device)?.to_dtype(dtype)
        };
        Ok(CameraBatch {
            fu: col(&|i| p2[i][0])?,
            fv: col(&|i| p2[i][5])?,
            cu: col(&|i| p2[i][2])?,
            cv: col(&|i| p2[i][6])?,
            tz: col(&|i| p2[i][11])?,
            s: col(&|i| affine[i][0])?,
            tx: col(&|i| affine[i][2])?,
            ty: col(&|i| affine[i][5])?,
        })
    }
}

/// The network's outputs at stride 4, `[B, K, H, W]` each.
pub struct Outputs {
    /// Heatmap logits, one channel per class.
    pub heatmap: Tensor,
    pub offset_2d: Tensor,
    pub size_2d: Tensor,
    pub offset_3d: Tensor,
    /// Residual to the class mean size (h, w, l).
    pub size_3d: Tensor,
    /// 12 bin logits, then 12 residuals.
    pub heading: Tensor,
    /// Depth in metres (`1 / sigmoid(x) - 1`, as MonoDLE decodes it).
    pub depth: Tensor,
    /// log sigma of the Laplacian depth likelihood.
    pub log_sigma: Tensor,
    /// The geometry module's depth map (label frame, metres), when used.
    pub geo_depth: Option<Tensor>,
}

pub struct Network {
    pub config: ModelConfig,
    stages: Vec<Vec<ConvBnRelu>>,
    lateral: Vec<ConvBnRelu>,
    fuse: Vec<ConvBnRelu>,
    heatmap: Head,
    offset_2d: Head,
    size_2d: Head,
    offset_3d: Head,
    size_3d: Head,
    heading: Head,
    geo_blocks: Vec<ConvBnRelu>,
    depth: Head,
}

impl Network {
    /// Channels of the stride-4 features.
    pub fn feature_channels(&self) -> usize {
        2 * self.config.width
    }

    pub fn new(b: &Builder, config: ModelConfig) -> Result<Network> {
        if config.stride != 4 {
            candle_core::bail!(
                "the network ends at stride 4, the targets have stride {}",
                config.stride
            );
        }
        let w = config.width.max(1);
        // Backbone: four stride-2 stages (1/2 .. 1/16), then nearest
        // upsampling with additive skips back to 1/4.
        let chans = [w, 2 * w, 4 * w, 8 * w];
        let mut stages = Vec::new();
        let mut cin = 3;
        for (i, &c) in chans.iter().enumerate() {
            let sb = b.sub(&format!("backbone.stage{i}"));
            stages.push(vec![
                ConvBnRelu::new(&sb.sub("down"), cin, c, 3, 2)?,
                ConvBnRelu::new(&sb.sub("conv"), c, c, 3, 1)?,
            ]);
            cin = c;
        }
        let lateral = vec![
            ConvBnRelu::new(&b.sub("backbone.up3.lateral"), chans[3], chans[2], 1, 1)?,
            ConvBnRelu::new(&b.sub("backbone.up2.lateral"), chans[2], chans[1], 1, 1)?,
        ];
        let fuse = vec![
            ConvBnRelu::new(&b.sub("backbone.up3.fuse"), chans[2], chans[2], 3, 1)?,
            ConvBnRelu::new(&b.sub("backbone.up2.fuse"), chans[1], chans[1], 3, 1)?,
        ];
        let f = chans[1];
        let classes = config.classes.len();
        let head = |name: &str, cin: usize, cout: usize, init: Init| {
            Head::new(&b.sub(name), cin, f, cout, init)
        };
        // CenterNet's heatmap bias: sigmoid(-2.19) = 0.1.
        let heatmap = head("heads.heatmap", f, classes, Init::Head { bias: -2.19 })?;
        let reg = Init::Head { bias: 0.0 };
        let offset_2d = head("heads.offset_2d", f, 2, reg)?;
        let size_2d = head("heads.size_2d", f, 2, reg)?;
        let offset_3d = head("heads.offset_3d", f, 2, reg)?;
        let size_3d = head("heads.size_3d", f, 3, reg)?;
        let heading = head("heads.heading", f, 2 * HEADING_BINS, reg)?;
        let (geo_in, geo_kernel) = match config.geo {
            GeoMode::None => (0, 3),
            GeoMode::Cat3d => (CAT3D_CHANNELS, 3),
            GeoMode::Pointwise => (classes + POINTWISE_CHANNELS, 1),
            _ => (3, 3),
        };
        let mut geo_blocks = Vec::new();
        if geo_in > 0 {
            let mut c = geo_in;
            for i in 0..3 {
                geo_blocks.push(ConvBnRelu::new(
                    &b.sub(&format!("geometry.block{i}")),
                    c,
                    f,
                    geo_kernel,
                    1,
                )?);
                c = f;
            }
        }
        let depth_in = if geo_in > 0 { 2 * f } else { f };
        // Depth bias 0: sigmoid 0.5 gives 1 m at the start, as MonoDLE.
        let depth = head("heads.depth", depth_in, 2, reg)?;
        Ok(Network {
            config,
            stages,
            lateral,
            fuse,
            heatmap,
            offset_2d,
            size_2d,
            offset_3d,
            size_3d,
            heading,
            geo_blocks,
            depth,
        })
    }

    fn backbone(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let mut feats = Vec::new();
        let mut y = x.clone();
        for stage in &self.stages {
            for block in stage {
                y = block.forward(&y, train)?;
            }
            feats.push(y.clone());
        }
        // 1/16 -> 1/8 -> 1/4.
        let mut up = y;
        for (k, skip) in [feats[2].clone(), feats[1].clone()].iter().enumerate() {
            let (_, _, h, w) = skip.dims4()?;
            let lat = self.lateral[k].forward(&up, train)?;
            up = self.fuse[k].forward(&(crate::nn::upsample(&lat, h, w)? + skip)?, train)?;
        }
        Ok(up)
    }

    /// The forward pass. `geo_weight` scales the geometry features before
    /// they join the backbone features (the paper's linear warm-up: 0 to 1
    /// over the first epochs).
    pub fn forward(
        &self,
        images: &Tensor,
        cams: &CameraBatch,
        geo_weight: f64,
        train: bool,
    ) -> Result<Outputs> {
        let feats = self.backbone(images, train)?;
        let heatmap = self.heatmap.forward(&feats)?;
        let offset_2d = self.offset_2d.forward(&feats)?;
        let size_2d = self.size_2d.forward(&feats)?;
        let offset_3d = self.offset_3d.forward(&feats)?;
        let size_3d = self.size_3d.forward(&feats)?;
        let heading = self.heading.forward(&feats)?;
        let (geo_depth, geo_input) = match self.config.geo {
            GeoMode::None => (None, None),
            GeoMode::Cat3d => (
                None,
                Some(Tensor::cat(&[&size_2d, &offset_3d, &size_3d, &heading], 1)?),
            ),
            GeoMode::Pointwise => (
                None,
                Some(Tensor::cat(
                    &[
                        &heatmap, &offset_2d, &size_2d, &offset_3d, &size_3d, &heading,
                    ],
                    1,
                )?),
            ),
            mode => {
                let (z, xyz) = self.geometry_maps(
                    &heatmap, &size_2d, &offset_3d, &size_3d, &heading, cams, mode,
                )?;
                (Some(z), Some(xyz))
            }
        };
        let depth_in = match geo_input {
            Some(g) => {
                let mut y = g;
                for block in &self.geo_blocks {
                    y = block.forward(&y, train)?;
                }
                Tensor::cat(&[&feats, &(y * geo_weight)?], 1)?
            }
            None => feats,
        };
        let d = self.depth.forward(&depth_in)?;
        let raw = d.narrow(1, 0, 1)?;
        let depth = (candle_nn::ops::sigmoid(&raw)?.recip()? - 1.0)?;
        let log_sigma = d.narrow(1, 1, 1)?;
        Ok(Outputs {
            heatmap,
            offset_2d,
            size_2d,
            offset_3d,
            size_3d,
            heading,
            depth,
            log_sigma,
            geo_depth,
        })
    }

    /// Per output cell: the geometric depth from the predicted 2D height,
    /// 3D size and heading, and the `[x, y, z]` map of the cell centre at
    /// that depth (see `docs/trainer.md`).
    #[allow(clippy::too_many_arguments)]
    fn geometry_maps(
        &self,
        heatmap: &Tensor,
        size_2d: &Tensor,
        offset_3d: &Tensor,
        size_3d: &Tensor,
        heading: &Tensor,
        cams: &CameraBatch,
        mode: GeoMode,
    ) -> Result<(Tensor, Tensor)> {
        let (b, _, h, w) = heatmap.dims4()?;
        let dev = heatmap.device();
        let dtype = heatmap.dtype();
        let stride = self.config.stride as f64;
        // The class of a cell is its strongest heatmap channel (no gradient
        // through the choice); its mean size anchors the size residuals.
        let cls = heatmap.argmax_keepdim(1)?;
        let mut mean = [None, None, None];
        for (k, slot) in mean.iter_mut().enumerate() {
            let mut acc = Tensor::zeros((b, 1, h, w), dtype, dev)?;
            for (c, m) in self.config.mean_sizes.iter().enumerate() {
                let is_c = cls.eq(c as u32)?.to_dtype(dtype)?;
                acc = (acc + (is_c * m[k] as f64)?)?;
            }
            *slot = Some(acc);
        }
        let [mh, mw, ml] = mean.map(|m| m.unwrap());
        let big_h = (size_3d.narrow(1, 0, 1)? + mh)?.maximum(MIN_SIZE_3D)?;
        let w3 = (size_3d.narrow(1, 1, 1)? + mw)?.maximum(MIN_SIZE_3D)?;
        let l3 = (size_3d.narrow(1, 2, 1)? + ml)?.maximum(MIN_SIZE_3D)?;
        // 2D box height: output cells -> input pixels -> image pixels.
        let box_h = (size_2d.narrow(1, 1, 1)? * stride)?
            .broadcast_div(&cams.s)?
            .maximum(MIN_BOX_H)?;
        // alpha from the strongest bin and its residual.
        let bins = heading.narrow(1, 0, HEADING_BINS)?;
        let residuals = heading.narrow(1, HEADING_BINS, HEADING_BINS)?;
        let bin = bins.argmax_keepdim(1)?;
        let alpha = (bin.to_dtype(dtype)? * (std::f64::consts::TAU / HEADING_BINS as f64))?
            .add(&residuals.contiguous()?.gather(&bin.contiguous()?, 1)?)?;
        // Cell grid, output cells.
        let cols = Tensor::arange(0u32, w as u32, dev)?
            .to_dtype(dtype)?
            .reshape((1, 1, 1, w))?;
        let rows = Tensor::arange(0u32, h as u32, dev)?
            .to_dtype(dtype)?
            .reshape((1, 1, h, 1))?;
        // Projected 3D centre in image pixels: (cell + offset) * stride,
        // back through the affine resize.
        let to_image = |cells: &Tensor, t: &Tensor| -> Result<Tensor> {
            (cells * stride)?.broadcast_sub(t)?.broadcast_div(&cams.s)
        };
        let u3 = to_image(&offset_3d.narrow(1, 0, 1)?.broadcast_add(&cols)?, &cams.tx)?;
        let v3 = to_image(&offset_3d.narrow(1, 1, 1)?.broadcast_add(&rows)?, &cams.ty)?;
        let du = u3.broadcast_sub(&cams.cu)?;
        let t_centre = v3.broadcast_sub(&cams.cv)?.broadcast_div(&cams.fv)?;
        let g = CellGeometry {
            fv: &cams.fv,
            fu: &cams.fu,
            h: &box_h,
            big_h: &big_h,
            w3: &w3,
            l3: &l3,
            alpha: &alpha,
            du: &du,
            t_centre: &t_centre,
        };
        let z = cell_depth(&g, mode.formula().expect("a formula mode"))?.broadcast_sub(&cams.tz)?;
        let z = z.clamp(GEO_DEPTH_RANGE.0, GEO_DEPTH_RANGE.1)?;
        // [x, y, z] of the cell centre at that depth (pinhole with fu, fv).
        let uc = to_image(&(cols + 0.5)?, &cams.tx)?;
        let vc = to_image(&(rows + 0.5)?, &cams.ty)?;
        let x = uc
            .broadcast_sub(&cams.cu)?
            .broadcast_div(&cams.fu)?
            .broadcast_mul(&z)?;
        let y = vc
            .broadcast_sub(&cams.cv)?
            .broadcast_div(&cams.fv)?
            .broadcast_mul(&z)?;
        let xyz = (Tensor::cat(&[&x, &y, &z], 1)? / XYZ_SCALE)?;
        Ok((z, xyz))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(geo: GeoMode) -> ModelConfig {
        ModelConfig {
            width: 2,
            geo,
            classes: vec!["Pedestrian".into(), "Car".into()],
            mean_sizes: vec![[1.76, 0.66, 0.84], [1.53, 1.63, 3.88]],
            input: (32, 16),
            stride: 4,
        }
    }

    #[test]
    fn every_depth_branch_builds_its_blocks_and_runs() {
        let dev = Device::Cpu;
        let images = Tensor::ones((1, 3, 16, 32), DType::F32, &dev).unwrap();
        let p2 = vec![vec![
            721.5, 0.0, 609.6, 44.9, 0.0, 721.5, 172.9, 0.2, 0.0, 0.0, 1.0, 0.003,
        ]];
        let affine = vec![vec![0.05, 0.0, 0.0, 0.0, 0.05, 0.0]];
        let cams = CameraBatch::new(&p2, &affine, &dev, DType::F32).unwrap();
        // Features at stride 4: F = 2 * width = 4 channels.
        let f = 4;
        for (geo, block0) in [
            (GeoMode::Full, Some([f, 3, 3, 3])),
            (GeoMode::V1, Some([f, 3, 3, 3])),
            (GeoMode::V2, Some([f, 3, 3, 3])),
            (GeoMode::None, None),
            (GeoMode::Cat3d, Some([f, 31, 3, 3])),
            // Heatmap (2 classes), 2D offset and size, 3D offset and size,
            // heading: 2 + 2 + 2 + 2 + 3 + 24 channels, 1x1 kernels.
            (GeoMode::Pointwise, Some([f, 35, 1, 1])),
        ] {
            let b = Builder::new(0, &dev, DType::F32);
            let net = Network::new(&b, config(geo)).unwrap();
            let store = b.store.borrow();
            let w = store.params.get("geometry.block0.conv.weight");
            assert_eq!(
                w.map(|v| v.dims().to_vec()),
                block0.map(|s| s.to_vec()),
                "{geo:?}"
            );
            let depth_in = store.params["heads.depth.conv.weight"].dims()[1];
            assert_eq!(
                depth_in,
                if block0.is_some() { 2 * f } else { f },
                "{geo:?}"
            );
            let out = net.forward(&images, &cams, 1.0, true).unwrap();
            assert_eq!(out.depth.dims(), &[1, 1, 4, 8]);
            assert_eq!(out.geo_depth.is_some(), geo.formula().is_some(), "{geo:?}");
            let sum: f32 = out.depth.sum_all().unwrap().to_scalar().unwrap();
            assert!(sum.is_finite(), "{geo:?}");
        }
    }
}
