//! The layers the network needs, on plain candle tensors: named parameters
//! with seeded initialisation, 2D convolution, batch normalisation with
//! running statistics, and the conv-BN-ReLU block.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::rc::Rc;

use candle_core::{DType, Device, Result, Tensor, Var, D};

use kitti_prep::rng::Rng;

/// Every tensor of a model by name: trainable parameters (optimised,
/// saved) and buffers (running statistics: saved, never optimised).
#[derive(Default)]
pub struct Store {
    pub params: BTreeMap<String, Var>,
    pub buffers: BTreeMap<String, Var>,
}

impl Store {
    /// Every saved tensor, parameters and buffers, by name.
    pub fn named_tensors(&self) -> Vec<(String, Tensor)> {
        self.params
            .iter()
            .chain(self.buffers.iter())
            .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
            .collect()
    }

    /// Overwrites every tensor from `tensors` (a checkpoint); every name
    /// must be present with its shape.
    pub fn load(&self, tensors: &std::collections::HashMap<String, Tensor>) -> anyhow::Result<()> {
        use anyhow::Context as _;
        for (name, var) in self.params.iter().chain(self.buffers.iter()) {
            let t = tensors
                .get(name)
                .with_context(|| format!("checkpoint has no tensor '{name}'"))?;
            if t.dims() != var.dims() {
                anyhow::bail!(
                    "checkpoint tensor '{name}' has shape {:?}, the model {:?}",
                    t.dims(),
                    var.dims()
                );
            }
            t.to_dtype(var.dtype())
                .and_then(|t| t.to_device(var.device()))
                .and_then(|t| var.set(&t))
                .with_context(|| format!("checkpoint tensor '{name}'"))?;
        }
        Ok(())
    }
}

/// Creates named parameters under a prefix, initialised from a seeded RNG.
#[derive(Clone)]
pub struct Builder {
    pub store: Rc<RefCell<Store>>,
    rng: Rc<RefCell<Rng>>,
    prefix: String,
    pub device: Device,
    pub dtype: DType,
}

impl Builder {
    pub fn new(seed: u64, device: &Device, dtype: DType) -> Builder {
        Builder {
            store: Rc::new(RefCell::new(Store::default())),
            rng: Rc::new(RefCell::new(Rng::new(seed))),
            prefix: String::new(),
            device: device.clone(),
            dtype,
        }
    }

    /// A builder whose names are `prefix.NAME`.
    pub fn sub(&self, name: &str) -> Builder {
        let mut b = self.clone();
        b.prefix = if self.prefix.is_empty() {
            name.to_string()
        } else {
            format!("{}.{name}", self.prefix)
        };
        b
    }

    fn name(&self, n: &str) -> String {
        if self.prefix.is_empty() {
            n.to_string()
        } else {
            format!("{}.{n}", self.prefix)
        }
    }

    fn var_from(&self, values: Vec<f64>, shape: &[usize]) -> Result<Var> {
        let t = Tensor::from_vec(values, shape, &self.device)?.to_dtype(self.dtype)?;
        Var::from_tensor(&t)
    }

    /// A parameter of `shape` drawn uniformly from `[-bound, bound]`.
    pub fn uniform(&self, n: &str, shape: &[usize], bound: f64) -> Result<Tensor> {
        let count: usize = shape.iter().product();
        let values: Vec<f64> = {
            let mut rng = self.rng.borrow_mut();
            (0..count)
                .map(|_| (2.0 * rng.uniform() - 1.0) * bound)
                .collect()
        };
        self.insert_param(n, self.var_from(values, shape)?)
    }

    /// A parameter of `shape` drawn from N(0, std^2).
    pub fn normal(&self, n: &str, shape: &[usize], std: f64) -> Result<Tensor> {
        let count: usize = shape.iter().product();
        let values: Vec<f64> = {
            let mut rng = self.rng.borrow_mut();
            (0..count).map(|_| rng.normal() * std).collect()
        };
        self.insert_param(n, self.var_from(values, shape)?)
    }

    /// A parameter filled with `value`.
    pub fn constant(&self, n: &str, shape: &[usize], value: f64) -> Result<Tensor> {
        let count: usize = shape.iter().product();
        self.insert_param(n, self.var_from(vec![value; count], shape)?)
    }

    /// A buffer (saved, not trained) filled with `value`.
    pub fn buffer(&self, n: &str, shape: &[usize], value: f64) -> Result<Var> {
        let count: usize = shape.iter().product();
        let var = self.var_from(vec![value; count], shape)?;
        self.store
            .borrow_mut()
            .buffers
            .insert(self.name(n), var.clone());
        Ok(var)
    }

    fn insert_param(&self, n: &str, var: Var) -> Result<Tensor> {
        let t = var.as_tensor().clone();
        self.store.borrow_mut().params.insert(self.name(n), var);
        Ok(t)
    }
}

/// How a convolution's weights start.
#[derive(Debug, Clone, Copy)]
pub enum Init {
    /// PyTorch's default: uniform in +-1/sqrt(fan_in) for weights and bias.
    Default,
    /// N(0, 0.001^2) weights and a constant bias (CenterNet's heads).
    Head { bias: f64 },
}

/// A 2D convolution, square kernel, zero padding `k / 2`, with or without
/// bias. On the CPU it runs as im2col and a matrix product with fast
/// backward kernels (`crate::ops`); elsewhere as candle's `conv2d`.
pub struct Conv2d {
    weight: Tensor,
    /// The bias and a constant scale of ones for the per-channel affine op.
    bias: Option<(Tensor, Tensor)>,
    stride: usize,
    padding: usize,
}

impl Conv2d {
    pub fn new(
        b: &Builder,
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        bias: bool,
        init: Init,
    ) -> Result<Conv2d> {
        let fan_in = (cin * k * k) as f64;
        let shape = [cout, cin, k, k];
        let (weight, bias_value) = match init {
            Init::Default => (
                b.uniform("weight", &shape, 1.0 / fan_in.sqrt())?,
                bias.then(|| b.uniform("bias", &[cout], 1.0 / fan_in.sqrt()))
                    .transpose()?,
            ),
            Init::Head { bias: value } => (
                b.normal("weight", &shape, 0.001)?,
                bias.then(|| b.constant("bias", &[cout], value))
                    .transpose()?,
            ),
        };
        let bias = match bias_value {
            Some(t) => Some((t, Tensor::ones(cout, b.dtype, &b.device)?)),
            None => None,
        };
        Ok(Conv2d {
            weight,
            bias,
            stride,
            padding: k / 2,
        })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        if x.device().is_cpu() {
            let y = crate::ops::conv2d(x, &self.weight, self.stride)?;
            return match &self.bias {
                Some((bias, ones)) => y.apply_op3(ones, bias, crate::ops::ChannelAffine),
                None => Ok(y),
            };
        }
        let y = x.conv2d(&self.weight, self.padding, self.stride, 1, 1)?;
        match &self.bias {
            Some((bias, _)) => y.broadcast_add(&bias.reshape((1, (), 1, 1))?),
            None => Ok(y),
        }
    }
}

/// Batch normalisation over (N, H, W) with PyTorch's defaults (eps 1e-5,
/// momentum 0.1, running variance unbiased).
pub struct BatchNorm2d {
    gamma: Tensor,
    beta: Tensor,
    running_mean: Var,
    running_var: Var,
}

impl BatchNorm2d {
    const EPS: f64 = 1e-5;
    const MOMENTUM: f64 = 0.1;

    pub fn new(b: &Builder, c: usize) -> Result<BatchNorm2d> {
        Ok(BatchNorm2d {
            gamma: b.constant("weight", &[c], 1.0)?,
            beta: b.constant("bias", &[c], 0.0)?,
            running_mean: b.buffer("running_mean", &[c], 0.0)?,
            running_var: b.buffer("running_var", &[c], 1.0)?,
        })
    }

    fn update_running(&self, mean: &Tensor, biased_var: &Tensor, count: usize) -> Result<()> {
        let count = count as f64;
        let unbiased = (biased_var.detach() * (count / (count - 1.0).max(1.0)))?;
        let m = Self::MOMENTUM;
        let new_mean =
            ((self.running_mean.as_tensor() * (1.0 - m))? + (mean.detach().flatten_all()? * m)?)?;
        let new_var =
            ((self.running_var.as_tensor() * (1.0 - m))? + (unbiased.flatten_all()? * m)?)?;
        self.running_mean.set(&new_mean)?;
        self.running_var.set(&new_var)
    }

    /// Batch statistics (and a running-statistics update) when `train`, the
    /// running statistics otherwise.
    pub fn forward(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let (n, _, h, w) = x.dims4()?;
        if x.device().is_cpu() {
            let x = x.contiguous()?;
            if train {
                let stats = x.detach().apply_op1_no_bwd(&crate::ops::ChannelStats)?;
                self.update_running(&stats.get(0)?, &stats.get(1)?, n * h * w)?;
                return x.apply_op3(
                    &self.gamma,
                    &self.beta,
                    crate::ops::BatchNormTrain { eps: Self::EPS },
                );
            }
            let scale = (&self.gamma / (self.running_var.as_tensor() + Self::EPS)?.sqrt()?)?;
            let shift = (&self.beta - (self.running_mean.as_tensor() * &scale)?)?;
            return x.apply_op3(&scale, &shift, crate::ops::ChannelAffine);
        }
        let (mean, var) = if train {
            let mean = x.mean_keepdim((0, 2, 3))?;
            let var = x.broadcast_sub(&mean)?.sqr()?.mean_keepdim((0, 2, 3))?;
            self.update_running(&mean, &var, n * h * w)?;
            (mean, var)
        } else {
            (
                self.running_mean.as_tensor().reshape((1, (), 1, 1))?,
                self.running_var.as_tensor().reshape((1, (), 1, 1))?,
            )
        };
        let inv = (var + Self::EPS)?.sqrt()?.recip()?;
        let y = x.broadcast_sub(&mean)?.broadcast_mul(&inv)?;
        y.broadcast_mul(&self.gamma.reshape((1, (), 1, 1))?)?
            .broadcast_add(&self.beta.reshape((1, (), 1, 1))?)
    }
}

/// Nearest upsampling to `(h, w)`; the fast 2x kernel on the CPU.
pub fn upsample(x: &Tensor, h: usize, w: usize) -> Result<Tensor> {
    let (_, _, xh, xw) = x.dims4()?;
    if x.device().is_cpu() && h == 2 * xh && w == 2 * xw {
        x.contiguous()?.apply_op1(crate::ops::Upsample2)
    } else {
        x.upsample_nearest2d(h, w)
    }
}

/// Convolution, batch normalisation, ReLU.
pub struct ConvBnRelu {
    conv: Conv2d,
    bn: BatchNorm2d,
}

impl ConvBnRelu {
    pub fn new(
        b: &Builder,
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
    ) -> Result<ConvBnRelu> {
        Ok(ConvBnRelu {
            // No bias: the batch normalisation's shift takes its place.
            conv: Conv2d::new(&b.sub("conv"), cin, cout, k, stride, false, Init::Default)?,
            bn: BatchNorm2d::new(&b.sub("bn"), cout)?,
        })
    }

    pub fn forward(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.bn.forward(&self.conv.forward(x)?, train)?.relu()
    }
}

/// A prediction head of Sec. 3.2: 3x3 convolution, ReLU, 1x1 convolution.
pub struct Head {
    conv: Conv2d,
    out: Conv2d,
}

impl Head {
    pub fn new(b: &Builder, cin: usize, mid: usize, cout: usize, init: Init) -> Result<Head> {
        Ok(Head {
            conv: Conv2d::new(&b.sub("conv"), cin, mid, 3, 1, true, Init::Default)?,
            out: Conv2d::new(&b.sub("out"), mid, cout, 1, 1, true, init)?,
        })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.out.forward(&self.conv.forward(x)?.relu()?)
    }
}

/// Log-softmax over the last dimension (numerically stable).
pub fn log_softmax_last(x: &Tensor) -> Result<Tensor> {
    let max = x.max_keepdim(D::Minus1)?.detach();
    let shifted = x.broadcast_sub(&max)?;
    let lse = shifted.exp()?.sum_keepdim(D::Minus1)?.log()?;
    shifted.broadcast_sub(&lse)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batch_norm_normalises_in_training_and_tracks_running_stats() {
        let dev = Device::Cpu;
        let b = Builder::new(0, &dev, DType::F64);
        let bn = BatchNorm2d::new(&b, 2).unwrap();
        // Channel 0 holds 1..=4, channel 1 holds 10 everywhere.
        let x = Tensor::from_vec(
            vec![1.0, 2.0, 3.0, 4.0, 10.0, 10.0, 10.0, 10.0],
            (1, 2, 2, 2),
            &dev,
        )
        .unwrap();
        let y: Vec<f64> = bn
            .forward(&x, true)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        // mean 2.5, biased var 1.25.
        let expect0 = (1.0 - 2.5) / (1.25f64 + 1e-5).sqrt();
        assert!((y[0] - expect0).abs() < 1e-9);
        assert!(y[4].abs() < 1e-9);
        let rm: Vec<f64> = bn.running_mean.as_tensor().to_vec1().unwrap();
        let rv: Vec<f64> = bn.running_var.as_tensor().to_vec1().unwrap();
        assert!((rm[0] - 0.25).abs() < 1e-12 && (rm[1] - 1.0).abs() < 1e-12);
        // unbiased var 5/3, momentum 0.1 from 1.
        assert!((rv[0] - (0.9 + 0.1 * 5.0 / 3.0)).abs() < 1e-12);
        // Evaluation uses the running statistics.
        let e: Vec<f64> = bn
            .forward(&x, false)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        assert!((e[0] - (1.0 - 0.25) / (rv[0] + 1e-5).sqrt()).abs() < 1e-9);
        assert_eq!(b.store.borrow().params.len(), 2);
        assert_eq!(b.store.borrow().buffers.len(), 2);
    }

    #[test]
    fn strided_convolution_gradient_matches_finite_differences() {
        // candle's conv2d backward for stride 2 on even sizes, the case the
        // backbone relies on.
        let dev = Device::Cpu;
        let b = Builder::new(3, &dev, DType::F64);
        let conv = Conv2d::new(&b, 2, 3, 3, 2, true, Init::Default).unwrap();
        let mut rng = Rng::new(5);
        let vals: Vec<f64> = (0..2 * 2 * 6 * 8).map(|_| rng.normal()).collect();
        let x =
            Var::from_tensor(&Tensor::from_vec(vals.clone(), (2, 2, 6, 8), &dev).unwrap()).unwrap();
        let weights = Tensor::from_vec(
            (0..2 * 3 * 3 * 4)
                .map(|i| (i as f64 * 0.37).sin())
                .collect::<Vec<_>>(),
            (2, 3, 3, 4),
            &dev,
        )
        .unwrap();
        let f = |x: &Tensor| {
            conv.forward(x)
                .unwrap()
                .mul(&weights)
                .unwrap()
                .sum_all()
                .unwrap()
        };
        let grads = f(x.as_tensor()).backward().unwrap();
        let g: Vec<f64> = grads
            .get(x.as_tensor())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        for i in [0, 7, 13, 50, 95, 191] {
            let eps = 1e-5;
            let mut p = vals.clone();
            p[i] += eps;
            let mut m = vals.clone();
            m[i] -= eps;
            let fp: f64 = f(&Tensor::from_vec(p, (2, 2, 6, 8), &dev).unwrap())
                .to_scalar()
                .unwrap();
            let fm: f64 = f(&Tensor::from_vec(m, (2, 2, 6, 8), &dev).unwrap())
                .to_scalar()
                .unwrap();
            let fd = (fp - fm) / (2.0 * eps);
            assert!(
                (fd - g[i]).abs() < 1e-6,
                "element {i}: fd {fd} vs autograd {}",
                g[i]
            );
        }
    }

    #[test]
    fn log_softmax_matches_the_closed_form() {
        let dev = Device::Cpu;
        let x = Tensor::from_vec(vec![1.0f64, 2.0, 3.0], (1, 3), &dev).unwrap();
        let y: Vec<f64> = log_softmax_last(&x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let lse = (1f64.exp() + 2f64.exp() + 3f64.exp()).ln();
        for (k, v) in y.iter().enumerate() {
            assert!((v - ((k + 1) as f64 - lse)).abs() < 1e-12);
        }
    }
}
