//! AdamW with decoupled weight decay (Loshchilov & Hutter), global-norm gradient clipping and
//! the cosine schedule with linear warmup (SPEC §7). The optimiser's moments are plain named
//! tensors so a checkpoint holds them exactly; the schedule is a pure function of the step.

use std::collections::{BTreeMap, HashMap};

use candle_core::backprop::GradStore;
use candle_core::{DType, Tensor, Var};
use serde::{Deserialize, Serialize};

use crate::config::OptimConfig;
use crate::error::{Result, TrainError};

/// The learning-rate schedule of an epoch of `total` steps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Schedule {
    /// Peak learning rate.
    pub lr: f64,
    /// Steps in the epoch.
    pub total: u64,
    /// Warmup steps (`⌈warmup_frac·total⌉`, at least 1).
    pub warmup: u64,
    /// The floor as a fraction of `lr`.
    pub min_ratio: f64,
}

impl Schedule {
    /// The schedule of `cfg` over `total` steps.
    pub fn new(cfg: &OptimConfig, total: u64) -> Schedule {
        let warmup = ((cfg.warmup_frac * total as f64).ceil() as u64).clamp(1, total.max(1));
        Schedule {
            lr: cfg.lr,
            total: total.max(1),
            warmup,
            min_ratio: cfg.min_lr_ratio,
        }
    }

    /// The learning rate of step `s` (0-based): linear warmup to `lr` over the first `warmup`
    /// steps, then a cosine from `lr` down to `min_ratio·lr` at the last step.
    pub fn lr_at(&self, s: u64) -> f64 {
        if s < self.warmup {
            return self.lr * (s + 1) as f64 / self.warmup as f64;
        }
        let span = (self.total - self.warmup).max(1) as f64;
        let p = ((s - self.warmup) as f64 / span).min(1.0);
        let cos = 0.5 * (1.0 + (std::f64::consts::PI * p).cos());
        self.lr * (self.min_ratio + (1.0 - self.min_ratio) * cos)
    }
}

/// AdamW over named variables.
#[derive(Debug)]
pub struct AdamW {
    cfg: OptimConfig,
    /// Updates applied so far.
    pub t: u64,
    m: BTreeMap<String, Tensor>,
    v: BTreeMap<String, Tensor>,
}

impl AdamW {
    /// Zero moments for `vars`.
    pub fn new(cfg: &OptimConfig, vars: &BTreeMap<String, Var>) -> Result<AdamW> {
        let mut m = BTreeMap::new();
        let mut v = BTreeMap::new();
        for (k, x) in vars {
            m.insert(k.clone(), x.as_tensor().zeros_like()?);
            v.insert(k.clone(), x.as_tensor().zeros_like()?);
        }
        Ok(AdamW {
            cfg: cfg.clone(),
            t: 0,
            m,
            v,
        })
    }

    /// The global L2 norm of the gradients of `vars` (summed in f64 in name order).
    pub fn grad_norm(vars: &BTreeMap<String, Var>, grads: &GradStore) -> Result<f64> {
        let mut s = 0f64;
        for x in vars.values() {
            if let Some(g) = grads.get(x.as_tensor()) {
                s += f64::from(g.sqr()?.sum_all()?.to_scalar::<f32>()?);
            }
        }
        Ok(s.sqrt())
    }

    /// One update with learning rate `lr`, the gradients scaled by `clip` (the clipping factor).
    pub fn step(
        &mut self,
        vars: &BTreeMap<String, Var>,
        grads: &GradStore,
        lr: f64,
        clip: f64,
    ) -> Result<()> {
        self.t += 1;
        let c = &self.cfg;
        let bc1 = 1.0 - c.beta1.powi(self.t as i32);
        let bc2 = 1.0 - c.beta2.powi(self.t as i32);
        for (k, x) in vars {
            let Some(g) = grads.get(x.as_tensor()) else {
                continue;
            };
            let g = (g.detach() * clip)?;
            let m = self.m.get_mut(k).ok_or_else(|| missing(k))?;
            let v = self.v.get_mut(k).ok_or_else(|| missing(k))?;
            *m = ((&*m * c.beta1)? + (&g * (1.0 - c.beta1))?)?;
            *v = ((&*v * c.beta2)? + (g.sqr()? * (1.0 - c.beta2))?)?;
            let mhat = (&*m / bc1)?;
            let vhat = (&*v / bc2)?;
            let upd = (mhat / (vhat.sqrt()? + c.eps)?)?;
            let theta = x.as_tensor().detach();
            let decayed = if x.rank() >= 2 {
                (&theta * (1.0 - lr * c.weight_decay))?
            } else {
                theta
            };
            x.set(&(decayed - (upd * lr)?)?)?;
        }
        Ok(())
    }

    /// The moments as named tensors (`m.<name>`, `v.<name>`) for a checkpoint.
    pub fn state(&self) -> BTreeMap<String, Tensor> {
        let mut out = BTreeMap::new();
        for (k, t) in &self.m {
            out.insert(format!("m.{k}"), t.clone());
        }
        for (k, t) in &self.v {
            out.insert(format!("v.{k}"), t.clone());
        }
        out
    }

    /// Restores the moments written by [`state`](AdamW::state) and the update count.
    pub fn load(&mut self, state: &HashMap<String, Tensor>, t: u64, file: &str) -> Result<()> {
        for (prefix, map) in [("m", &mut self.m), ("v", &mut self.v)] {
            for (k, x) in map.iter_mut() {
                let name = format!("{prefix}.{k}");
                let s = state
                    .get(&name)
                    .ok_or_else(|| TrainError::new(file, format!("tensor {name} is missing")))?;
                if s.dims() != x.dims() {
                    return Err(TrainError::new(
                        file,
                        format!("tensor {name} has the wrong shape"),
                    ));
                }
                *x = s.to_dtype(DType::F32)?.to_device(x.device())?;
            }
        }
        self.t = t;
        Ok(())
    }
}

fn missing(k: &str) -> TrainError {
    TrainError::new("optimizer", format!("no moments for {k}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_warms_up_and_decays_to_the_floor() {
        let s = Schedule::new(&OptimConfig::default(), 100);
        assert_eq!(s.warmup, 5);
        assert!((s.lr_at(0) - 2e-5).abs() < 1e-12);
        assert!((s.lr_at(4) - 1e-4).abs() < 1e-12);
        assert!((s.lr_at(5) - 1e-4).abs() < 1e-12);
        assert!(
            (s.lr_at(99)
                - 1e-4 * (0.01 + 0.99 * 0.5 * (1.0 + (std::f64::consts::PI * 94.0 / 95.0).cos())))
            .abs()
                < 1e-12
        );
        assert!((s.lr_at(100) - 1e-6).abs() < 1e-12);
    }

    #[test]
    fn adamw_first_step_moves_by_lr() {
        let dev = candle_core::Device::Cpu;
        let x = Var::from_tensor(&Tensor::new(&[1.0f32, -2.0], &dev).unwrap()).unwrap();
        let mut vars = BTreeMap::new();
        vars.insert("x".to_string(), x.clone());
        let mut opt = AdamW::new(&OptimConfig::default(), &vars).unwrap();
        let loss = x.as_tensor().sqr().unwrap().sum_all().unwrap();
        let g = loss.backward().unwrap();
        assert!((AdamW::grad_norm(&vars, &g).unwrap() - 20f64.sqrt()).abs() < 1e-5);
        opt.step(&vars, &g, 0.1, 1.0).unwrap();
        // Bias-corrected first step: −lr·sign(g) (1-D: no decay).
        let v = x.as_tensor().to_vec1::<f32>().unwrap();
        assert!(
            (v[0] - 0.9).abs() < 1e-5 && (v[1] + 1.9).abs() < 1e-5,
            "{v:?}"
        );
    }
}
