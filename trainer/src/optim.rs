//! Adam with L2 weight decay added to the gradient (PyTorch's `Adam(...,
//! weight_decay=1e-5)`, which the paper and MonoDLE use; not AdamW's
//! decoupled decay), and the step learning-rate schedule.

use candle_core::{backprop::GradStore, Result, Tensor, Var};

pub struct Adam {
    vars: Vec<(Var, Tensor, Tensor)>,
    pub lr: f64,
    pub weight_decay: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
    step: i32,
}

impl Adam {
    pub fn new(vars: Vec<Var>, lr: f64, weight_decay: f64) -> Result<Adam> {
        let vars = vars
            .into_iter()
            .map(|v| {
                let m = v.as_tensor().zeros_like()?;
                let s = v.as_tensor().zeros_like()?;
                Ok((v, m, s))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Adam {
            vars,
            lr,
            weight_decay,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            step: 0,
        })
    }

    /// One update from the gradients of `loss`'s backward pass; parameters
    /// without a gradient are left alone.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step += 1;
        let c1 = 1.0 - self.beta1.powi(self.step);
        let c2 = 1.0 - self.beta2.powi(self.step);
        for (var, m, v) in self.vars.iter_mut() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let g = (g + (var.as_tensor() * self.weight_decay)?)?;
            *m = ((&*m * self.beta1)? + (&g * (1.0 - self.beta1))?)?;
            *v = ((&*v * self.beta2)? + (g.sqr()? * (1.0 - self.beta2))?)?;
            let denom = ((&*v / c2)?.sqrt()? + self.eps)?;
            let update = ((&*m / c1)?.div(&denom)? * self.lr)?;
            var.set(&(var.as_tensor() - update)?.detach())?;
        }
        Ok(())
    }
}

/// Learning rate of `epoch` (0-based): `base` times 0.1 for every step
/// epoch already reached (MonoDLE's and the paper's 90, 120).
pub fn step_lr(base: f64, steps: &[usize], epoch: usize) -> f64 {
    base * 0.1f64.powi(steps.iter().filter(|s| epoch >= **s).count() as i32)
}

/// The geometry module's weight at a fractional epoch: linear from 0 to 1
/// over `warmup` epochs (1 throughout when `warmup` is 0).
pub fn geo_warmup(epoch_progress: f64, warmup: f64) -> f64 {
    if warmup <= 0.0 {
        1.0
    } else {
        (epoch_progress / warmup).clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn adam_minimises_a_quadratic_and_its_first_step_is_lr() {
        let x = Var::new(&[3.0f64, -2.0], &Device::Cpu).unwrap();
        let mut opt = Adam::new(vec![x.clone()], 0.1, 0.0).unwrap();
        let loss = x.as_tensor().sqr().unwrap().sum_all().unwrap();
        opt.step(&loss.backward().unwrap()).unwrap();
        // Bias-corrected first step moves every coordinate by lr.
        let v: Vec<f64> = x.as_tensor().to_vec1().unwrap();
        assert!(
            (v[0] - 2.9).abs() < 1e-6 && (v[1] + 1.9).abs() < 1e-6,
            "{v:?}"
        );
        for _ in 0..500 {
            let loss = x.as_tensor().sqr().unwrap().sum_all().unwrap();
            opt.step(&loss.backward().unwrap()).unwrap();
        }
        let v: Vec<f64> = x.as_tensor().to_vec1().unwrap();
        assert!(v[0].abs() < 0.05 && v[1].abs() < 0.05, "{v:?}");
    }

    #[test]
    fn weight_decay_pulls_towards_zero_without_a_loss_gradient() {
        let x = Var::new(&[1.0f64], &Device::Cpu).unwrap();
        let y = Var::new(&[1.0f64], &Device::Cpu).unwrap();
        let mut opt = Adam::new(vec![x.clone(), y.clone()], 0.01, 1e-5).unwrap();
        // The loss depends on y only, with a zero gradient at y = 1: the
        // step is the decay's alone (Adam's first step has length lr). x
        // has no gradient and is left alone.
        let loss = (y.as_tensor() - 1.0)
            .unwrap()
            .sqr()
            .unwrap()
            .sum_all()
            .unwrap();
        opt.step(&loss.backward().unwrap()).unwrap();
        let yv: Vec<f64> = y.as_tensor().to_vec1().unwrap();
        // Length lr * g / (|g| + eps) with g = 1e-5, eps = 1e-8.
        assert!(
            (yv[0] - (1.0 - 0.01 * 1e-5 / (1e-5 + 1e-8))).abs() < 1e-9,
            "{yv:?}"
        );
        assert_eq!(x.as_tensor().to_vec1::<f64>().unwrap(), vec![1.0]);
    }

    #[test]
    fn schedules() {
        assert_eq!(step_lr(1.0, &[90, 120], 0), 1.0);
        assert!((step_lr(1.0, &[90, 120], 90) - 0.1).abs() < 1e-15);
        assert!((step_lr(1.0, &[90, 120], 139) - 0.01).abs() < 1e-15);
        assert_eq!(geo_warmup(2.5, 5.0), 0.5);
        assert_eq!(geo_warmup(7.0, 5.0), 1.0);
        assert_eq!(geo_warmup(0.0, 0.0), 1.0);
    }
}
