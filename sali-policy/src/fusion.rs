//! Host-side score fusion: DUET's dynamic global/local fusion and SALI's imagination-score fusion.
//!
//! Logits are a few dozen floats per step, and the scatter is data dependent, so this runs on the host
//! in f32 in the same order as DUET's Python loop (`GlocalTextPathNavCMT.forward_navigation_per_step`).

use candle_core::{DType, Tensor};

use crate::error::{Result, input_err};

/// The per-sample bookkeeping the fusion needs (one row of the batch).
#[derive(Debug, Clone, Copy)]
pub struct FusionMasks<'a> {
    /// `[Lg]` valid gmap slots (stop + nodes).
    pub gmap_masks: &'a [bool],
    /// `[Lg]` visited nodes.
    pub gmap_visited_masks: &'a [bool],
    /// `[Lv]` stop + navigable candidates.
    pub vp_nav_masks: &'a [bool],
    /// `[Nc]` gmap index of local slot j: -1 = the stop slot (j = 0), -2 = padding.
    pub vp_cand_gmap_idx: &'a [i64],
}

/// Logits of one sample after DUET's fusion.
#[derive(Debug, Clone, PartialEq)]
pub struct FusedLogits {
    /// `global_sap_head * w`, -inf at visited and padding slots.
    pub global_logits: Vec<f32>,
    /// `local_sap_head * (1 - w)`, -inf outside stop + candidates.
    pub local_logits: Vec<f32>,
    /// Action logits over the gmap: index 0 = stop.
    pub fused_logits: Vec<f32>,
}

/// DUET's dynamic fusion for one sample. `global_scores [Lg]` and `local_scores [Lv]` are the raw
/// head outputs, `w` the fusion weight.
pub fn duet_fusion(global_scores: &[f32], local_scores: &[f32], w: f32, m: FusionMasks<'_>) -> Result<FusedLogits> {
    let lg = global_scores.len();
    let lv = local_scores.len();
    if m.gmap_masks.len() != lg || m.gmap_visited_masks.len() != lg {
        return Err(input_err(
            "gmap_masks",
            format!("length {} / {} != Lg {lg}", m.gmap_masks.len(), m.gmap_visited_masks.len()),
        ));
    }
    if m.vp_nav_masks.len() != lv {
        return Err(input_err("vp_nav_masks", format!("length {} != Lv {lv}", m.vp_nav_masks.len())));
    }
    if m.vp_cand_gmap_idx.len() > lv {
        return Err(input_err("vp_cand_gmap_idx", format!("length {} > Lv {lv}", m.vp_cand_gmap_idx.len())));
    }
    let global_logits: Vec<f32> = (0..lg)
        .map(|k| if m.gmap_visited_masks[k] || !m.gmap_masks[k] { f32::NEG_INFINITY } else { global_scores[k] * w })
        .collect();
    let one_minus_w = 1.0 - w;
    let local_logits: Vec<f32> =
        (0..lv).map(|j| if m.vp_nav_masks[j] { local_scores[j] * one_minus_w } else { f32::NEG_INFINITY }).collect();
    let mut fused = global_logits.clone();
    if lg > 0 && lv > 0 {
        fused[0] += local_logits[0];
    }
    let cands = CandidateMap::of(&m, lg)?;
    let back_track: f32 = cands.back_track.iter().fold(0.0f32, |acc, &j| acc + local_logits[j]);
    for (k, f) in fused.iter_mut().enumerate().skip(1) {
        if m.gmap_masks[k] && !m.gmap_visited_masks[k] {
            *f += cands.by_node[k].map_or(back_track, |j| local_logits[j]);
        }
    }
    Ok(FusedLogits { global_logits, local_logits, fused_logits: fused })
}

/// DUET's candidate → node map of one sample: each unvisited node's candidate slot (as DUET's dict, a later
/// candidate of the same node replaces an earlier one), and the candidate slots that are visited nodes, which
/// pool into the back-track logit of every unvisited node without a candidate.
struct CandidateMap {
    by_node: Vec<Option<usize>>,
    back_track: Vec<usize>,
}

impl CandidateMap {
    fn of(m: &FusionMasks<'_>, lg: usize) -> Result<Self> {
        let mut map = Self { by_node: vec![None; lg], back_track: Vec::new() };
        for (j, &idx) in m.vp_cand_gmap_idx.iter().enumerate().skip(1) {
            if idx == -2 {
                continue;
            }
            if idx < 1 || idx as usize >= lg {
                return Err(input_err("vp_cand_gmap_idx", format!("slot {j}: gmap index {idx} outside 1..{lg}")));
            }
            let k = idx as usize;
            if m.gmap_visited_masks[k] {
                map.back_track.push(j);
            } else {
                map.by_node[k] = Some(j);
            }
        }
        Ok(map)
    }
}

/// The three logit tensors of [`duet_fusion_tensors`].
#[derive(Debug, Clone)]
pub struct FusedLogitTensors {
    /// `[B, Lg]` `global_scores * w`, -inf at visited and padding slots.
    pub global_logits: Tensor,
    /// `[B, Lv]` `local_scores * (1 - w)`, -inf outside stop + candidates.
    pub local_logits: Tensor,
    /// `[B, Lg]` action logits.
    pub fused_logits: Tensor,
}

/// [`duet_fusion`] on tensors, differentiable in the scores and `w [B, 1]`: the training form.
///
/// The data-dependent scatter becomes a 0/1 matrix `M [B, Lv, Lg]` built on the host
/// (`M[0][0]` stop; `M[j][k]` candidate j is unvisited node k; a visited candidate's column is every
/// unvisited node without its own candidate, DUET's back-track sum), so `fused = global + local·M` with the
/// masked local logits read as 0 — each fused logit is the same one term (or the same sum) DUET adds.
pub fn duet_fusion_tensors(
    global_scores: &Tensor,
    local_scores: &Tensor,
    w: &Tensor,
    masks: &[FusionMasks<'_>],
) -> Result<FusedLogitTensors> {
    let (b, lg) = global_scores.dims2()?;
    let (bl, lv) = local_scores.dims2()?;
    if bl != b || masks.len() != b || w.dims() != [b, 1] {
        return Err(input_err(
            "fusion",
            format!("global [{b}, {lg}], local [{bl}, {lv}], w {:?}, {} mask rows", w.dims(), masks.len()),
        ));
    }
    let (mut global_valid, mut local_valid) = (vec![0u8; b * lg], vec![0u8; b * lv]);
    let mut scatter = vec![0f32; b * lv * lg];
    for (i, m) in masks.iter().enumerate() {
        if m.gmap_masks.len() != lg || m.gmap_visited_masks.len() != lg || m.vp_nav_masks.len() != lv {
            return Err(input_err("gmap_masks", format!("sample {i}: mask lengths disagree with Lg {lg} / Lv {lv}")));
        }
        if m.vp_cand_gmap_idx.len() > lv {
            return Err(input_err("vp_cand_gmap_idx", format!("length {} > Lv {lv}", m.vp_cand_gmap_idx.len())));
        }
        let open = |k: usize| m.gmap_masks[k] && !m.gmap_visited_masks[k];
        for k in 0..lg {
            global_valid[i * lg + k] = u8::from(open(k));
        }
        for j in 0..lv {
            local_valid[i * lv + j] = u8::from(m.vp_nav_masks[j]);
        }
        let at = |j: usize, k: usize| (i * lv + j) * lg + k;
        if lg > 0 && lv > 0 {
            scatter[at(0, 0)] = 1.0;
        }
        let cands = CandidateMap::of(m, lg)?;
        for k in (1..lg).filter(|&k| open(k)) {
            match cands.by_node[k] {
                Some(j) => scatter[at(j, k)] = 1.0,
                None => cands.back_track.iter().for_each(|&j| scatter[at(j, k)] = 1.0),
            }
        }
    }
    let dev = global_scores.device();
    let global_valid = Tensor::from_vec(global_valid, (b, lg), dev)?;
    let local_valid = Tensor::from_vec(local_valid, (b, lv), dev)?;
    let scatter = Tensor::from_vec(scatter, (b, lv, lg), dev)?;
    let global = global_scores.broadcast_mul(w)?;
    // `1 - w` as one f32 rounding, like torch's `(1 - fuse_weights)`.
    let local = local_scores.broadcast_mul(&w.affine(-1.0, 1.0)?)?;
    let neg_inf = |shape: (usize, usize)| Tensor::full(f32::NEG_INFINITY, shape, dev);
    let global_logits = global_valid.where_cond(&global, &neg_inf((b, lg))?)?;
    let local_logits = local_valid.where_cond(&local, &neg_inf((b, lv))?)?;
    let local_read = local_valid.where_cond(&local, &local.zeros_like()?)?;
    let added = local_read.unsqueeze(1)?.matmul(&scatter)?.squeeze(1)?;
    let fused_logits = (&global_logits + added)?;
    debug_assert_eq!(fused_logits.dtype(), DType::F32);
    Ok(FusedLogitTensors { global_logits, local_logits, fused_logits })
}

/// SALI's `ŝ(n) = s^r(n) + Σ_{i→n} γ s^i(i)` for one sample, in place on the raw global scores.
///
/// `imag_scores [Li]` are the imagination nodes' scores, `nearest_gmap_idx [Li]` the gmap index of each
/// one's nearest navigable node (-1 = none left, -2 = padding), `imag_masks [Li]` the valid imagination slots. Terms are
/// added in imagination-node order, so the result is deterministic.
pub fn imagination_fusion(
    real_scores: &mut [f32],
    imag_scores: &[f32],
    nearest_gmap_idx: &[i64],
    imag_masks: &[bool],
    gamma: f32,
) -> Result<()> {
    let li = imag_scores.len();
    if nearest_gmap_idx.len() != li || imag_masks.len() != li {
        return Err(input_err(
            "imag_nearest_gmap_idx",
            format!("lengths {} / {} != Li {li}", nearest_gmap_idx.len(), imag_masks.len()),
        ));
    }
    for i in 0..li {
        if !imag_masks[i] {
            continue;
        }
        let n = nearest_gmap_idx[i];
        // -1: no navigable node is left to receive the score (sali-graph's value when `no_vp_left`); nothing to add.
        if n == -1 {
            continue;
        }
        if n < 1 || n as usize >= real_scores.len() {
            return Err(input_err(
                "imag_nearest_gmap_idx",
                format!("imagination node {i}: gmap index {n} outside 1..{}", real_scores.len()),
            ));
        }
        real_scores[n as usize] += gamma * imag_scores[i];
    }
    Ok(())
}

/// [`imagination_fusion`] on tensors, differentiable in both score tensors and `gamma [B]`: the training form.
///
/// The scatter of imagination scores onto their nearest navigable nodes becomes a host-built 0/1 matrix
/// `A [B, Li, Lg]`, so `ŝ = s^r + γ · (s^i A)`; padding slots and nodes with no navigable node left (-1) have
/// empty rows, so they add nothing, as on the host.
pub fn imagination_fusion_tensors(
    real_scores: &Tensor,
    imag_scores: &Tensor,
    gamma: &Tensor,
    nearest_gmap_idx: &[Vec<i64>],
    imag_masks: &[Vec<bool>],
) -> Result<Tensor> {
    let (b, lg) = real_scores.dims2()?;
    let (bi, li) = imag_scores.dims2()?;
    if bi != b || gamma.dims() != [b] || nearest_gmap_idx.len() != b || imag_masks.len() != b {
        return Err(input_err(
            "imagination fusion",
            format!(
                "real [{b}, {lg}], imagined [{bi}, {li}], gamma {:?}, {} index rows",
                gamma.dims(),
                nearest_gmap_idx.len()
            ),
        ));
    }
    let mut scatter = vec![0f32; b * li * lg];
    for i in 0..b {
        if nearest_gmap_idx[i].len() != li || imag_masks[i].len() != li {
            return Err(input_err("imag_nearest_gmap_idx", format!("sample {i}: row lengths != Li {li}")));
        }
        for m in (0..li).filter(|&m| imag_masks[i][m]) {
            let n = nearest_gmap_idx[i][m];
            if n == -1 {
                continue;
            }
            if n < 1 || n as usize >= lg {
                return Err(input_err(
                    "imag_nearest_gmap_idx",
                    format!("sample {i}, imagination node {m}: gmap index {n} outside 1..{lg}"),
                ));
            }
            scatter[(i * li + m) * lg + n as usize] = 1.0;
        }
    }
    let a = Tensor::from_vec(scatter, (b, li, lg), real_scores.device())?;
    let added = imag_scores.unsqueeze(1)?.matmul(&a)?.squeeze(1)?;
    Ok((real_scores + added.broadcast_mul(&gamma.unsqueeze(1)?)?)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    const NEG: f32 = f32::NEG_INFINITY;

    #[test]
    fn imagination_without_a_navigable_node_adds_nothing() {
        let mut s = vec![0.0, 1.0, 2.0];
        imagination_fusion(&mut s, &[5.0, 7.0], &[-1, 2], &[true, true], 0.5).unwrap();
        assert_eq!(s, vec![0.0, 1.0, 2.0 + 3.5]);
        assert!(imagination_fusion(&mut s, &[5.0], &[-3], &[true], 0.5).is_err());
    }

    #[test]
    fn duet_fusion_hand_case() {
        // gmap: [stop, A (visited), B, C, pad]; local: [stop, cand->A, cand->B, non-nav view].
        let g = [1.0, 2.0, 3.0, 4.0, 9.0];
        let l = [10.0, 20.0, 30.0, 40.0];
        let w = 0.25;
        let m = FusionMasks {
            gmap_masks: &[true, true, true, true, false],
            gmap_visited_masks: &[false, true, false, false, false],
            vp_nav_masks: &[true, true, true, false],
            vp_cand_gmap_idx: &[-1, 1, 2],
        };
        let out = duet_fusion(&g, &l, w, m).expect("valid");
        assert_eq!(out.global_logits, vec![0.25, NEG, 0.75, 1.0, NEG]);
        assert_eq!(out.local_logits, vec![7.5, 15.0, 22.5, NEG]);
        // stop: 0.25 + 7.5; B: its candidate 22.5; C (not adjacent): back-track through A = 15.
        assert_eq!(out.fused_logits, vec![7.75, NEG, 23.25, 16.0, NEG]);
    }

    #[test]
    fn tensor_fusion_gives_the_host_fusion() {
        use candle_core::{Device, Tensor};
        // Sample 0: the hand case (back-track through A for C). Sample 1: no visited candidate, so a
        // node without its own candidate gets + 0; a second candidate of node 2 replaces the first.
        let dev = Device::Cpu;
        let g = [[1.0f32, 2.0, 3.0, 4.0, 9.0], [0.5, -1.0, 2.0, 3.0, 4.0]];
        let l = [[10.0f32, 20.0, 30.0, 40.0], [1.0, 2.0, 3.0, -4.0]];
        let w = [0.25f32, 0.7];
        let m0 = FusionMasks {
            gmap_masks: &[true, true, true, true, false],
            gmap_visited_masks: &[false, true, false, false, false],
            vp_nav_masks: &[true, true, true, false],
            vp_cand_gmap_idx: &[-1, 1, 2],
        };
        let m1 = FusionMasks {
            gmap_masks: &[true, true, true, true, true],
            gmap_visited_masks: &[false, true, false, false, false],
            vp_nav_masks: &[true, true, true, true],
            vp_cand_gmap_idx: &[-1, 2, 2, 3],
        };
        let t = |rows: &[[f32; 5]; 2]| Tensor::from_vec(rows.concat(), (2, 5), &dev).unwrap();
        let lt = Tensor::from_vec(l.concat(), (2, 4), &dev).unwrap();
        let wt = Tensor::from_vec(w.to_vec(), (2, 1), &dev).unwrap();
        let out = duet_fusion_tensors(&t(&g), &lt, &wt, &[m0, m1]).expect("tensor fusion");
        for (i, m) in [m0, m1].into_iter().enumerate() {
            let host = duet_fusion(&g[i], &l[i], w[i], m).expect("host fusion");
            assert_eq!(out.global_logits.get(i).unwrap().to_vec1::<f32>().unwrap(), host.global_logits);
            assert_eq!(out.local_logits.get(i).unwrap().to_vec1::<f32>().unwrap(), host.local_logits);
            assert_eq!(out.fused_logits.get(i).unwrap().to_vec1::<f32>().unwrap(), host.fused_logits, "sample {i}");
        }
    }

    #[test]
    fn tensor_imagination_fusion_gives_the_host_fusion() {
        use candle_core::{Device, Tensor};
        let dev = Device::Cpu;
        let real = [[0.5f32, 1.0, 2.0, -1.0], [0.1, 0.2, 0.3, 0.4]];
        let imag = [[4.0f32, -2.0, 8.0, 100.0], [1.5, 2.5, -3.0, 9.0]];
        let nearest = vec![vec![2i64, 2, 3, -2], vec![1, -1, 3, 3]];
        let masks = vec![vec![true, true, true, false], vec![true, true, true, true]];
        let gamma = [0.5f32, 0.25];
        let out = imagination_fusion_tensors(
            &Tensor::from_vec(real.concat(), (2, 4), &dev).unwrap(),
            &Tensor::from_vec(imag.concat(), (2, 4), &dev).unwrap(),
            &Tensor::from_vec(gamma.to_vec(), 2, &dev).unwrap(),
            &nearest,
            &masks,
        )
        .expect("tensor fusion");
        for i in 0..2 {
            let mut host = real[i].to_vec();
            imagination_fusion(&mut host, &imag[i], &nearest[i], &masks[i], gamma[i]).expect("host");
            let got = out.get(i).unwrap().to_vec1::<f32>().unwrap();
            for (g, h) in got.iter().zip(&host) {
                assert!((g - h).abs() < 1e-6, "sample {i}: {got:?} vs {host:?}");
            }
        }
        let bad = vec![vec![0i64, 2, 3, -2], vec![1, -1, 3, 3]];
        let err = imagination_fusion_tensors(
            &Tensor::zeros((2, 4), DType::F32, &dev).unwrap(),
            &Tensor::zeros((2, 4), DType::F32, &dev).unwrap(),
            &Tensor::zeros(2, DType::F32, &dev).unwrap(),
            &bad,
            &masks,
        )
        .expect_err("stop is not a node");
        assert!(err.to_string().contains("imagination node 0"), "{err}");
    }

    #[test]
    fn duet_fusion_rejects_bad_index() {
        let m = FusionMasks {
            gmap_masks: &[true, true],
            gmap_visited_masks: &[false, false],
            vp_nav_masks: &[true, true],
            vp_cand_gmap_idx: &[-1, 7],
        };
        let err = duet_fusion(&[0.0, 0.0], &[0.0, 0.0], 0.5, m).expect_err("index 7 is outside");
        assert!(err.to_string().contains("vp_cand_gmap_idx"), "{err}");
    }

    #[test]
    fn imagination_fusion_hand_cases() {
        // Two imagination nodes near node 2, one near node 3, one padding slot.
        let mut s = vec![0.5, 1.0, 2.0, -1.0];
        imagination_fusion(&mut s, &[4.0, -2.0, 8.0, 100.0], &[2, 2, 3, -2], &[true, true, true, false], 0.5)
            .expect("valid");
        assert_eq!(s, vec![0.5, 1.0, 2.0 + 2.0 - 1.0, -1.0 + 4.0]);

        // gamma = 0 leaves the real scores unchanged.
        let mut s0 = vec![0.5, 1.0, 2.0];
        imagination_fusion(&mut s0, &[4.0], &[1], &[true], 0.0).expect("valid");
        assert_eq!(s0, vec![0.5, 1.0, 2.0]);

        // An imagination node cannot feed the stop token.
        let mut s1 = vec![0.5, 1.0];
        let err = imagination_fusion(&mut s1, &[4.0], &[0], &[true], 0.5).expect_err("stop is not a node");
        assert!(err.to_string().contains("imagination node 0"), "{err}");
    }
}
