//! Reading DUET-recorded tensor files (`step/episode/batch.safetensors`) into the model's input structs.

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};

use crate::error::{PolicyError, Result};
use crate::model::NavigationInputs;
use crate::panorama::PanoramaInputs;

/// A safetensors file of named tensors, as recorded from DUET's batch dicts.
#[derive(Debug)]
pub struct TensorFile {
    path: PathBuf,
    tensors: HashMap<String, Tensor>,
}

impl TensorFile {
    /// Load every tensor of a safetensors file onto the CPU.
    pub fn load(path: &Path) -> Result<Self> {
        if !path.is_file() {
            return Err(PolicyError::Io {
                path: path.to_path_buf(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
            });
        }
        let tensors = candle_core::safetensors::load(path, &Device::Cpu)
            .map_err(|e| PolicyError::Safetensors { path: path.to_path_buf(), message: e.to_string() })?;
        Ok(Self { path: path.to_path_buf(), tensors })
    }

    /// The file this was read from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A tensor that must be present.
    pub fn get(&self, name: &str) -> Result<&Tensor> {
        self.tensors
            .get(name)
            .ok_or_else(|| PolicyError::MissingTensor { path: self.path.clone(), name: name.to_string() })
    }

    /// A tensor that may be absent.
    pub fn opt(&self, name: &str) -> Option<&Tensor> {
        self.tensors.get(name)
    }

    /// Step prefixes present: `[""]` for a single step file, `["t0.", "t1.", ..]` for an episode.
    pub fn step_prefixes(&self) -> Vec<String> {
        let mut steps = BTreeSet::new();
        for name in self.tensors.keys() {
            if let Some(rest) = name.strip_prefix('t')
                && let Some((num, _)) = rest.split_once('.')
                && let Ok(n) = num.parse::<usize>()
            {
                steps.insert(n);
            }
        }
        if steps.is_empty() { vec![String::new()] } else { steps.into_iter().map(|n| format!("t{n}.")).collect() }
    }

    /// The inputs of mode `panorama` recorded under `prefix`.
    pub fn panorama_inputs(&self, prefix: &str) -> Result<PanoramaInputs> {
        let g = |n: &str| self.get(&format!("{prefix}{n}")).cloned();
        let o = |n: &str| self.opt(&format!("{prefix}{n}")).cloned();
        Ok(PanoramaInputs {
            view_img_fts: g("view_img_fts")?,
            obj_img_fts: o("obj_img_fts"),
            loc_fts: g("loc_fts")?,
            nav_types: g("nav_types")?,
            view_lens: g("view_lens")?,
            obj_lens: o("obj_lens"),
        })
    }

    /// The inputs of mode `navigation` recorded under `prefix`.
    pub fn navigation_inputs(&self, prefix: &str) -> Result<NavigationInputs> {
        let g = |n: &str| self.get(&format!("{prefix}{n}")).cloned();
        Ok(NavigationInputs {
            gmap_img_embeds: g("gmap_img_embeds")?,
            gmap_step_ids: g("gmap_step_ids")?,
            gmap_pos_fts: g("gmap_pos_fts")?,
            gmap_masks: g("gmap_masks")?,
            gmap_pair_dists: g("gmap_pair_dists")?,
            gmap_visited_masks: g("gmap_visited_masks")?,
            vp_img_embeds: g("vp_img_embeds")?,
            vp_pos_fts: g("vp_pos_fts")?,
            vp_masks: g("vp_masks")?,
            vp_nav_masks: g("vp_nav_masks")?,
            vp_obj_masks: self.opt(&format!("{prefix}vp_obj_masks")).cloned(),
            vp_cand_gmap_idx: g("vp_cand_gmap_idx")?,
        })
    }
}
