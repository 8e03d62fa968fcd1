//! AdamW over named candle variables with global-norm clipping, in the two forms DUET uses: its own
//! `optim/adamw.AdamW` for pre-training (decay after the Adam step, no decay on biases and `LayerNorm`s) and
//! `torch.optim.AdamW` for fine-tuning (decay before the step, on every parameter).

use std::collections::BTreeMap;

use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};

use crate::error::Result;

/// When the decoupled weight decay is applied, relative to the Adam update.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum DecayOrder {
    /// HF/DUET `optim/adamw.AdamW`: `p ← p − step·m̂/(√v̂+ε)`, then `p ← p − lr·wd·p`.
    AfterStep,
    /// `torch.optim.AdamW`: `p ← p·(1 − lr·wd)`, then the Adam update.
    BeforeStep,
}

/// The optimiser's hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct AdamWConfig {
    pub betas: (f64, f64),
    pub eps: f64,
    pub weight_decay: f64,
    pub order: DecayOrder,
}

/// AdamW with bias correction; `decays(name)` says which parameters are decayed.
pub(crate) struct AdamW {
    params: Vec<(Var, bool)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    t: i32,
    cfg: AdamWConfig,
}

/// DUET's `no_decay = ['bias', 'LayerNorm.bias', 'LayerNorm.weight']`, matched as substrings.
pub(crate) fn duet_decays(name: &str) -> bool {
    !["bias", "LayerNorm.bias", "LayerNorm.weight"].iter().any(|n| name.contains(n))
}

impl AdamW {
    pub(crate) fn new(vars: &BTreeMap<String, Var>, cfg: AdamWConfig, decays: impl Fn(&str) -> bool) -> Result<Self> {
        let params: Vec<(Var, bool)> = vars.iter().map(|(k, v)| (v.clone(), decays(k))).collect();
        let zeros = |v: &Var| v.as_tensor().zeros_like();
        Ok(Self {
            m: params.iter().map(|(v, _)| zeros(v)).collect::<candle_core::Result<_>>()?,
            v: params.iter().map(|(v, _)| zeros(v)).collect::<candle_core::Result<_>>()?,
            params,
            t: 0,
            cfg,
        })
    }

    /// Clip the global norm to `clip` (torch's `clip_grad_norm_`), then one step; parameters without a gradient
    /// this step are left alone (their gradient is `None` in torch). Returns the norm before clipping.
    pub(crate) fn step(&mut self, grads: &GradStore, lr: f64, clip: f64) -> Result<f32> {
        let mut sq = 0f64;
        for (var, _) in &self.params {
            if let Some(g) = grads.get(var.as_tensor()) {
                sq += f64::from(g.sqr()?.sum_all()?.to_scalar::<f32>()?);
            }
        }
        let norm = sq.sqrt();
        let scale = if norm > clip { clip / (norm + 1e-6) } else { 1.0 };
        self.t += 1;
        let (b1, b2) = self.cfg.betas;
        let step_size = lr * (1.0 - b2.powi(self.t)).sqrt() / (1.0 - b1.powi(self.t));
        let wd = self.cfg.weight_decay;
        for (k, (var, decay)) in self.params.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else { continue };
            let g = g.affine(scale, 0.0)?;
            self.m[k] = ((&self.m[k] * b1)? + (&g * (1.0 - b1))?)?;
            self.v[k] = ((&self.v[k] * b2)? + (g.sqr()? * (1.0 - b2))?)?;
            let denom = (self.v[k].sqrt()? + self.cfg.eps)?;
            let decayed = *decay && wd > 0.0;
            let mut p = var.as_tensor().clone();
            if decayed && self.cfg.order == DecayOrder::BeforeStep {
                p = p.affine(1.0 - lr * wd, 0.0)?;
            }
            p = (&p - (self.m[k].div(&denom)? * step_size)?)?;
            if decayed && self.cfg.order == DecayOrder::AfterStep {
                p = (&p - (&p * (lr * wd))?)?;
            }
            var.set(&p)?;
        }
        Ok(norm as f32)
    }
}
