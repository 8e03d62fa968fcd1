//! Integration tests of sali-imagine: shapes and ranges, safetensors round trips, losses that fall over a few
//! AdamW steps, CWP's post-processing and targets against the spec's worked cases, and the quality metrics.

use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarMap};
use sali_imagine::*;

fn dev() -> Device {
    Device::Cpu
}

/// Runs `steps` AdamW steps on `loss` and returns the losses seen.
fn train(varmap: &VarMap, lr: f64, steps: usize, mut loss: impl FnMut() -> Result<Tensor>) -> Vec<f32> {
    let mut opt = AdamW::new(varmap.all_vars(), ParamsAdamW { lr, weight_decay: 0.0, ..Default::default() }).unwrap();
    let mut seen = Vec::new();
    for _ in 0..steps {
        let l = loss().unwrap();
        seen.push(l.to_scalar::<f32>().unwrap());
        opt.backward_step(&l).unwrap();
    }
    seen
}

fn assert_falls(losses: &[f32], factor: f32) {
    let (first, last) = (losses[0], *losses.last().unwrap());
    assert!(losses.iter().all(|l| l.is_finite()), "non-finite loss: {losses:?}");
    assert!(last < first * factor, "loss did not fall enough: {losses:?}");
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
    (a - b).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap()
}

fn range(t: &Tensor) -> (f32, f32) {
    (t.min_all().unwrap().to_scalar().unwrap(), t.max_all().unwrap().to_scalar().unwrap())
}

/// A tiny scene: class stripes by row, depth growing along the row.
fn scene(height: usize, classes: u8, shift: usize) -> Structure {
    let w = 2 * height;
    let mut sem = Vec::new();
    let mut depth = Vec::new();
    for r in 0..height {
        for c in 0..w {
            sem.push(1 + ((r * 3 / height + (c + shift) * 2 / w) % (classes as usize - 1)) as u8);
            depth.push(1.0 + 4.0 * ((c + shift) % w) as f32 / w as f32 + r as f32 * 0.1);
        }
    }
    Structure::ground_truth(height, sem, depth).unwrap()
}

fn save_and_reload(varmap: &VarMap) -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("w.safetensors");
    varmap.save(&path).unwrap();
    (dir, path)
}

mod inpaint {
    use super::*;

    fn batch(cfg: &InpaintConfig) -> (Vec<Structure>, Vec<Structure>) {
        let targets = vec![scene(cfg.height, cfg.classes as u8, 0), scene(cfg.height, cfg.classes as u8, 5)];
        let inputs = targets
            .iter()
            .enumerate()
            .map(|(i, t)| augment(t, t, &AugmentConfig { roll: false, ..Default::default() }, i as u64).unwrap().0)
            .collect();
        (inputs, targets)
    }

    #[test]
    fn shapes_and_ranges() {
        let cfg = InpaintConfig::tiny();
        let vm = VarMap::new();
        let m = Inpainter::load(trainable_vb(&vm, 1, &dev()), &cfg).unwrap();
        let (inputs, _) = batch(&cfg);
        let x = structure_input(&inputs, &cfg, 3, &dev()).unwrap();
        assert_eq!(x.dims(), &[2, cfg.classes + 3, cfg.height, 2 * cfg.height]);
        let out = m.forward(&x).unwrap();
        assert_eq!(out.logits.dims(), &[2, cfg.classes, cfg.height, 2 * cfg.height]);
        assert_eq!(out.depth.dims(), &[2, 1, cfg.height, 2 * cfg.height]);
        let (lo, hi) = range(&out.depth);
        assert!(lo > 0.0 && hi < 1.0, "depth out of (0,1): {lo} {hi}");
        let (lo, hi) = range(&out.gate);
        assert!(lo > 0.0 && hi < 1.0);
    }

    #[test]
    fn default_size_and_parameter_count() {
        let cfg = InpaintConfig::default();
        assert!(cfg.height >= 64);
        let vm = VarMap::new();
        let m = Inpainter::load(trainable_vb(&vm, 1, &dev()), &cfg).unwrap();
        let n = parameter_count(&vm);
        assert!((100_000..2_000_000).contains(&n), "{n}");
        let x = Tensor::zeros((1, cfg.input_channels(), 64, 128), DType::F32, &dev()).unwrap();
        assert_eq!(m.forward(&x).unwrap().logits.dims(), &[1, 42, 64, 128]);
    }

    #[test]
    fn same_seed_same_weights_and_safetensors_round_trip() {
        let cfg = InpaintConfig::tiny();
        let (vm, vm2, vm3) = (VarMap::new(), VarMap::new(), VarMap::new());
        let m = Inpainter::load(trainable_vb(&vm, 9, &dev()), &cfg).unwrap();
        let m2 = Inpainter::load(trainable_vb(&vm2, 9, &dev()), &cfg).unwrap();
        let m3 = Inpainter::load(trainable_vb(&vm3, 10, &dev()), &cfg).unwrap();
        let x = structure_input(&batch(&cfg).0, &cfg, 3, &dev()).unwrap();
        let a = m.forward(&x).unwrap().logits;
        assert_eq!(max_abs_diff(&a, &m2.forward(&x).unwrap().logits), 0.0);
        assert!(max_abs_diff(&a, &m3.forward(&x).unwrap().logits) > 1e-4);
        let (_dir, path) = save_and_reload(&vm);
        let loaded = Inpainter::load(safetensors_vb(&path, &dev()).unwrap(), &cfg).unwrap();
        let b = loaded.forward(&x).unwrap();
        assert_eq!(max_abs_diff(&a, &b.logits), 0.0);
    }

    #[test]
    fn missing_or_misshaped_weights_are_typed_errors() {
        let cfg = InpaintConfig::tiny();
        let vm = VarMap::new();
        Inpainter::load(trainable_vb(&vm, 1, &dev()), &cfg).unwrap();
        let (_dir, path) = save_and_reload(&vm);
        let bigger = InpaintConfig { base_channels: 8, ..cfg.clone() };
        let e = Inpainter::load(safetensors_vb(&path, &dev()).unwrap(), &bigger).unwrap_err();
        assert!(matches!(e, ImagineError::Weights { model: "inpaint", .. }), "{e}");
        let e = Inpainter::load(tensors_vb(Default::default(), &dev()), &cfg).unwrap_err();
        assert!(e.to_string().contains("stem.conv.weight"), "{e}");
    }

    #[test]
    fn loss_falls() {
        let cfg = InpaintConfig::tiny();
        let vm = VarMap::new();
        let m = Inpainter::load(trainable_vb(&vm, 2, &dev()), &cfg).unwrap();
        let (inputs, targets) = batch(&cfg);
        let x = structure_input(&inputs, &cfg, 4, &dev()).unwrap();
        let (ts, td) = structure_targets(&targets, cfg.height, &dev()).unwrap();
        let losses = train(&vm, 1e-2, 15, || Ok(inpaint_loss(&m.forward(&x)?, &ts, &td, 0.5)?.total));
        assert_falls(&losses, 0.7);
    }

    #[test]
    fn wrong_shapes_name_the_input() {
        let cfg = InpaintConfig::tiny();
        let vm = VarMap::new();
        let m = Inpainter::load(trainable_vb(&vm, 1, &dev()), &cfg).unwrap();
        let x = Tensor::zeros((1, cfg.input_channels() + 1, cfg.height, 2 * cfg.height), DType::F32, &dev()).unwrap();
        let e = m.forward(&x).unwrap_err();
        assert!(matches!(e, ImagineError::Shape { model: "inpaint", input: "structure", .. }), "{e}");
        let x = structure_input(&batch(&cfg).0, &cfg, 0, &dev()).unwrap();
        let out = m.forward(&x).unwrap();
        let bad = Tensor::zeros((2, cfg.height, cfg.height), DType::U32, &dev()).unwrap();
        let td = Tensor::zeros((2, 1, cfg.height, 2 * cfg.height), DType::F32, &dev()).unwrap();
        let e = inpaint_loss(&out, &bad, &td, 0.5).unwrap_err();
        assert!(matches!(e, ImagineError::Shape { input: "target_semantics", .. }), "{e}");
        let big = Tensor::full(99u32, (2, cfg.height, 2 * cfg.height), &dev()).unwrap();
        assert!(matches!(inpaint_loss(&out, &big, &td, 0.5), Err(ImagineError::UnknownId { id: 99, .. })));
        let n = cfg.height * 2 * cfg.height;
        let mut depth = vec![1.0; n];
        depth[3] = f32::NAN;
        let e = Structure::new(cfg.height, vec![0; n], depth, vec![true; n]).unwrap_err();
        assert!(matches!(e, ImagineError::BadValue { index: 3, .. }), "{e}");
        let other = scene(16, 6, 0);
        assert!(matches!(
            structure_input(&[other], &cfg, 0, &dev()),
            Err(ImagineError::Shape { input: "structure", .. })
        ));
    }

    #[test]
    fn augmentation_is_seeded_and_rolls_input_and_target_alike() {
        let t = scene(8, 6, 0);
        let cfg = AugmentConfig::default();
        let (a1, t1) = augment(&t, &t, &cfg, 5).unwrap();
        let (a2, t2) = augment(&t, &t, &cfg, 5).unwrap();
        assert_eq!((&a1, &t1), (&a2, &t2));
        let (a3, _) = augment(&t, &t, &cfg, 6).unwrap();
        assert_ne!(a1, a3);
        // Every pixel the augmentation kept equals the (equally rolled) target.
        for i in 0..t.semantics.len() {
            if a1.valid[i] {
                assert_eq!((a1.semantics[i], a1.depth_m[i]), (t1.semantics[i], t1.depth_m[i]));
            }
        }
        assert!(a1.valid.iter().filter(|v| **v).count() < t.valid.len());
        // A roll by one column moves column 0 to column 1.
        let r = t.roll_columns(1);
        assert_eq!(r.depth_m[1], t.depth_m[0]);
        assert_eq!(r.depth_m[0], t.depth_m[15]);
    }

    #[test]
    fn noise_channel_follows_the_seed() {
        let cfg = InpaintConfig::tiny();
        let s = [scene(cfg.height, 6, 0)];
        let a = structure_input(&s, &cfg, 1, &dev()).unwrap();
        let b = structure_input(&s, &cfg, 1, &dev()).unwrap();
        let c = structure_input(&s, &cfg, 2, &dev()).unwrap();
        assert_eq!(max_abs_diff(&a, &b), 0.0);
        let k = cfg.classes + 2;
        assert!(max_abs_diff(&a.narrow(1, k, 1).unwrap(), &c.narrow(1, k, 1).unwrap()) > 0.1);
        assert_eq!(max_abs_diff(&a.narrow(1, 0, k).unwrap(), &c.narrow(1, 0, k).unwrap()), 0.0);
    }
}

mod room {
    use super::*;

    fn inputs(cfg: &RoomConfig) -> (Tensor, Tensor, Vec<usize>) {
        let scenes: Vec<Structure> = (0..cfg.rooms).map(|r| scene(cfg.height, cfg.classes as u8, r * 3)).collect();
        let mut sem = Vec::new();
        for (r, s) in scenes.iter().enumerate() {
            // Room r is dominated by class 1 + r.
            let ids: Vec<u8> =
                s.semantics.iter().enumerate().map(|(i, &c)| if i % 2 == 0 { 1 + r as u8 } else { c }).collect();
            let n = ids.len();
            let mut oh = vec![0f32; cfg.classes * n];
            for (i, &c) in ids.iter().enumerate() {
                oh[c as usize * n + i] = 1.0;
            }
            sem.extend(oh);
        }
        let (h, w) = (cfg.height, 2 * cfg.height);
        let sem = Tensor::from_vec(sem, (cfg.rooms, cfg.classes, h, w), &dev()).unwrap();
        let depth = Tensor::ones((cfg.rooms, 1, h, w), DType::F32, &dev()).unwrap();
        (sem, depth, (0..cfg.rooms).collect())
    }

    #[test]
    fn shapes_round_trip_and_loss_falls() {
        let cfg = RoomConfig::tiny(3);
        let vm = VarMap::new();
        let m = RoomTypeModel::load(trainable_vb(&vm, 3, &dev()), &cfg).unwrap();
        let (sem, depth, labels) = inputs(&cfg);
        let logits = m.forward(&sem, &depth).unwrap();
        assert_eq!(logits.dims(), &[3, 3]);
        let (_dir, path) = save_and_reload(&vm);
        let loaded = RoomTypeModel::load(safetensors_vb(&path, &dev()).unwrap(), &cfg).unwrap();
        assert_eq!(max_abs_diff(&logits, &loaded.forward(&sem, &depth).unwrap()), 0.0);
        let losses = train(&vm, 3e-2, 20, || room_loss(&m.forward(&sem, &depth)?, &labels));
        assert_falls(&losses, 0.5);
        assert!(matches!(room_loss(&logits, &[0, 1, 7]), Err(ImagineError::UnknownId { id: 7, .. })));
        let inf = (&depth * f64::INFINITY).unwrap();
        let e = m.forward(&sem, &inf).unwrap_err();
        assert!(matches!(e, ImagineError::NonFinite { model: "room", input: "depth", index: 0, .. }), "{e}");
        let e = m.forward(&sem, &depth.narrow(0, 0, 2).unwrap()).unwrap_err();
        assert!(matches!(e, ImagineError::Shape { model: "room", input: "depth", .. }), "{e}");
    }

    #[test]
    fn default_parameter_count() {
        let vm = VarMap::new();
        RoomTypeModel::load(trainable_vb(&vm, 1, &dev()), &RoomConfig::default()).unwrap();
        let n = parameter_count(&vm);
        assert!((20_000..1_000_000).contains(&n), "{n}");
    }

    #[test]
    fn refine_by_hand() {
        // 2 rooms × 3 classes; a 1×2 panorama of probabilities.
        let w = ObjectWeights::new(2, 3, vec![0.0, 1.0, 0.0, 0.5, 0.0, 3.0]).unwrap();
        let e = Tensor::from_vec(vec![0.5f32, 0.2, 0.3, 0.4, 0.2, 0.4], (1, 3, 1, 2), &dev()).unwrap();
        // pixel 0: (0.5, 0.3, 0.2); pixel 1: (0.2, 0.4, 0.4).
        let close = |t: &Tensor, e: [f32; 6]| {
            let v = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            assert!(v.iter().zip(e).all(|(a, b)| (a - b).abs() < 1e-6), "{v:?} vs {e:?}");
        };
        let r0 = refine(&e, &[0], &w).unwrap();
        close(&r0, [0.5, 0.2, 0.6, 0.8, 0.2, 0.4]);
        assert_eq!(argmax_classes(&r0).unwrap(), vec![vec![1, 1]]);
        let r1 = refine(&e, &[1], &w).unwrap();
        close(&r1, [0.75, 0.3, 0.3, 0.4, 0.8, 1.6]);
        assert_eq!(argmax_classes(&r1).unwrap(), vec![vec![2, 2]]);
        assert!(matches!(refine(&e, &[2], &w), Err(ImagineError::UnknownId { id: 2, .. })));
        assert!(matches!(refine(&e, &[0, 1], &w), Err(ImagineError::LengthMismatch { .. })));
        assert!(matches!(ObjectWeights::new(1, 2, vec![0.0, -1.5]), Err(ImagineError::BadValue { index: 1, .. })));
        assert!(matches!(ObjectWeights::new(1, 2, vec![f32::NAN, 0.0]), Err(ImagineError::BadValue { index: 0, .. })));
        assert_eq!(w.get(1, 2), Some(3.0));
        assert_eq!(w.get(2, 0), None);
    }
}

mod spade {
    use super::*;

    fn conditioning(cfg: &SpadeConfig) -> (Conditioning, Tensor) {
        let scenes = [scene(cfg.height, cfg.classes as u8, 0), scene(cfg.height, cfg.classes as u8, 4)];
        let (h, w) = (cfg.height, 2 * cfg.height);
        let sem: Vec<Vec<u8>> = scenes.iter().map(|s| s.semantics.clone()).collect();
        let depth: Vec<f32> = scenes.iter().flat_map(|s| s.depth_m.iter().map(|d| d / 10.0)).collect();
        let depth = Tensor::from_vec(depth, (2, 1, h, w), &dev()).unwrap();
        // Target RGB: a colour per class.
        let mut rgb = vec![0f32; 2 * 3 * h * w];
        for (b, s) in sem.iter().enumerate() {
            for (i, &c) in s.iter().enumerate() {
                for ch in 0..3 {
                    rgb[(b * 3 + ch) * h * w + i] = ((c as usize * (ch + 1) * 37) % 100) as f32 / 100.0;
                }
            }
        }
        let real = Tensor::from_vec(rgb, (2, 3, h, w), &dev()).unwrap();
        let mask: Vec<f32> = (0..2 * h * w).map(|i| if (i / 3) % 2 == 0 { 1.0 } else { 0.0 }).collect();
        let mask = Tensor::from_vec(mask, (2, 1, h, w), &dev()).unwrap();
        let guide = real.broadcast_mul(&mask).unwrap();
        (Conditioning::from_semantics(&sem, &depth, guide, mask, cfg.classes).unwrap(), real)
    }

    #[test]
    fn generator_shapes_ranges_round_trip() {
        let cfg = SpadeConfig::tiny();
        let vm = VarMap::new();
        let g = SpadeGenerator::load(trainable_vb(&vm, 4, &dev()), &cfg).unwrap();
        let (cond, _) = conditioning(&cfg);
        let rgb = g.forward(&cond).unwrap();
        assert_eq!(rgb.dims(), &[2, 3, cfg.height, 2 * cfg.height]);
        let (lo, hi) = range(&rgb);
        assert!((0.0..=1.0).contains(&lo) && (0.0..=1.0).contains(&hi));
        let (_dir, path) = save_and_reload(&vm);
        let loaded = SpadeGenerator::load(safetensors_vb(&path, &dev()).unwrap(), &cfg).unwrap();
        assert_eq!(max_abs_diff(&rgb, &loaded.forward(&cond).unwrap()), 0.0);
        let bad = Conditioning { guide_mask: cond.guide_rgb.clone(), ..cond.clone() };
        let e = g.forward(&bad).unwrap_err();
        assert!(matches!(e, ImagineError::Shape { model: "spade", input: "guide_mask", .. }), "{e}");
    }

    #[test]
    fn default_parameter_count() {
        let vm = VarMap::new();
        let cfg = SpadeConfig::default();
        SpadeGenerator::load(trainable_vb(&vm, 1, &dev()), &cfg).unwrap();
        let n = parameter_count(&vm);
        assert!((200_000..5_000_000).contains(&n), "{n}");
    }

    #[test]
    fn discriminator_features_and_losses_fall() {
        let cfg = SpadeConfig::tiny();
        let (gvm, dvm) = (VarMap::new(), VarMap::new());
        let g = SpadeGenerator::load(trainable_vb(&gvm, 5, &dev()), &cfg).unwrap();
        let dcfg = DiscriminatorConfig { base_channels: 4, ..DiscriminatorConfig::for_generator(&cfg) };
        let d = Discriminator::load(trainable_vb(&dvm, 6, &dev()), &dcfg).unwrap();
        let (cond, real) = conditioning(&cfg);
        let d_in = |rgb: &Tensor| Tensor::cat(&[rgb, &cond.structure], 1);
        let feats = d.forward(&d_in(&real).unwrap()).unwrap();
        assert_eq!(feats.len(), 2);
        assert!(feats.iter().all(|f| f.len() == dcfg.layers + 1));
        assert_eq!(feats[0].last().unwrap().dim(1).unwrap(), 1);
        // The discriminator learns to tell the (fixed) generator's output from real.
        let fake = g.forward(&cond).unwrap().detach();
        let d_losses =
            train(&dvm, 2e-3, 12, || discriminator_loss(&d.forward(&d_in(&real)?)?, &d.forward(&d_in(&fake)?)?));
        assert_falls(&d_losses, 0.9);
        // The generator's loss (GAN + feature matching + L1) falls against the fixed discriminator.
        let weights = GeneratorLossWeights::default();
        let g_losses = train(&gvm, 1e-2, 12, || {
            let fake = g.forward(&cond)?;
            let (dr, df) = (d.forward(&d_in(&real)?)?, d.forward(&d_in(&fake)?)?);
            Ok(generator_loss(&fake, &real, &dr, &df, &weights, None)?.total)
        });
        assert_falls(&g_losses, 0.9);
    }

    /// A small fixed conv net standing in for the project's view encoder.
    struct Edges(Tensor);
    impl PerceptualFeatures for Edges {
        fn features(&self, rgb: &Tensor) -> Result<Vec<(f64, Tensor)>> {
            Ok(vec![(1.0, rgb.conv2d(&self.0, 1, 1, 1, 1)?), (0.5, rgb.mean_keepdim(1)?)])
        }
    }

    #[test]
    fn perceptual_hook_enters_the_loss() {
        let k = Tensor::from_vec([0f32, -1., 0., -1., 4., -1., 0., -1., 0.].repeat(3), (1, 3, 3, 3), &dev()).unwrap();
        let p = Edges(k);
        let cfg = SpadeConfig::tiny();
        let (_, real) = conditioning(&cfg);
        let fake = (&real * 0.5).unwrap();
        let none: Vec<Vec<Tensor>> = vec![];
        let w = GeneratorLossWeights::default();
        let with = generator_loss(&fake, &real, &none, &none, &w, Some(&p)).unwrap();
        let perc = with.perceptual.unwrap().to_scalar::<f32>().unwrap();
        assert!(perc > 0.0);
        let without = generator_loss(&fake, &real, &none, &none, &w, None).unwrap();
        assert!(without.perceptual.is_none());
        let diff = with.total.to_scalar::<f32>().unwrap() - without.total.to_scalar::<f32>().unwrap();
        assert!((diff - 10.0 * perc).abs() < 1e-4);
        let same = generator_loss(&real, &real, &none, &none, &w, Some(&p)).unwrap();
        assert_eq!(same.perceptual.unwrap().to_scalar::<f32>().unwrap(), 0.0);
    }
}

mod waypoint {
    use super::*;

    fn spec_logits() -> Vec<f32> {
        let mut l = vec![0f32; 1440];
        for (a, d, v) in
            [(0, 7, 6.0), (3, 8, 5.5), (30, 6, 5.2), (25, 6, 5.1), (80, 11, 4.0), (119, 2, 4.5), (60, 0, 3.0)]
        {
            l[a * 12 + d] = v;
        }
        l
    }

    #[test]
    fn nms_worked_example_true_division() {
        let wps = heatmap_to_waypoints(&spec_logits(), &NmsConfig::default()).unwrap();
        let bins: Vec<_> = wps.iter().map(|w| (w.angle_bin, w.dist_bin)).collect();
        assert_eq!(bins, vec![(0, 7), (25, 6), (30, 6), (80, 11)]);
        let deg: Vec<f64> = wps.iter().map(|w| w.heading_rad.to_degrees()).collect();
        for (d, e) in deg.iter().zip([0.0, 75.0, 90.0, 240.0]) {
            assert!((d - e).abs() < 1e-9);
        }
        let dist: Vec<f64> = wps.iter().map(|w| w.distance_m).collect();
        assert_eq!(dist, vec![2.0, 1.75, 1.75, 3.0]);
        // Probabilities are the softmax over all 1440 cells.
        // (f32 logits, so 5.2 etc. enter as their f32 values.)
        let z: f64 = 1433.0 + [6.0f32, 5.5, 5.2, 5.1, 4.0, 4.5, 3.0].iter().map(|&v| (v as f64).exp()).sum::<f64>();
        assert!((wps[0].prob - 6f64.exp() / z).abs() < 1e-12, "{}", wps[0].prob);
        // Position in the Matterport frame: heading 0 + 90° → +x.
        let p = wps[2].position([1.0, 2.0, 1.5], 0.0);
        assert!((p[0] - 2.75).abs() < 1e-12 && (p[1] - 2.0).abs() < 1e-12 && p[2] == 1.5);
    }

    #[test]
    fn nms_worked_example_integer_division() {
        let cfg = NmsConfig { division: RowDivision::Integer, ..Default::default() };
        let bins: Vec<_> =
            heatmap_to_waypoints(&spec_logits(), &cfg).unwrap().iter().map(|w| (w.angle_bin, w.dist_bin)).collect();
        assert_eq!(bins, vec![(0, 7), (30, 6), (60, 0), (80, 11)]);
    }

    #[test]
    fn nms_wrap_copy_uses_a_slot_and_suppression_window() {
        // A single peak at angle bin 119: picked at wrapped row 120 and again as the copy in row 0, so only
        // 3 of the 5 picks remain for the rest (distinct rows ≥ 6 apart).
        let mut l = vec![0f32; 1440];
        l[119 * 12 + 3] = 9.0;
        for (i, a) in [20usize, 40, 60, 80].iter().enumerate() {
            l[a * 12] = 8.0 - i as f32;
        }
        let bins: Vec<_> =
            heatmap_to_waypoints(&l, &NmsConfig::default()).unwrap().iter().map(|w| w.angle_bin).collect();
        assert_eq!(bins, vec![20, 40, 60, 119]);
        // Column 0 picks suppress rows a−5 … a+5; other columns a−4 … a+5 (fractional row).
        let mut p = vec![0.0f64; 1440];
        p[50 * 12 + 6] = 1.0;
        p[45 * 12 + 6] = 0.9; // 45 vs 50.5: outside the window, survives
        p[55 * 12 + 6] = 0.8; // inside, suppressed
        let kept = nms(&p, &NmsConfig { max_predictions: 2, ..Default::default() }).unwrap();
        assert_eq!(kept[45 * 12 + 6], 0.9);
        assert_eq!(kept[55 * 12 + 6], 0.0);
        let mut p = vec![0.0f64; 1440];
        p[50 * 12] = 1.0;
        p[45 * 12] = 0.9; // |45 − 50| = 5: suppressed when the pick is in column 0
        let kept = nms(&p, &NmsConfig { max_predictions: 2, ..Default::default() }).unwrap();
        assert_eq!(kept[45 * 12], 0.0);
        assert!(matches!(softmax_flat(&[0.0; 10]), Err(ImagineError::Shape { input: "heatmap", .. })));
        let mut bad = vec![0f32; 1440];
        bad[7] = f32::NAN;
        assert!(matches!(softmax_flat(&bad), Err(ImagineError::BadValue { index: 7, .. })));
    }

    #[test]
    fn gt_bins_as_the_spec() {
        let deg = |d: f64| d.to_radians();
        assert_eq!(gt_bins(0.0, 1.0), (0, 3));
        assert_eq!(gt_bins(deg(90.0), 1.0).0, 30);
        assert_eq!(gt_bins(deg(180.0), 2.0), (60, 7));
        assert_eq!(gt_bins(deg(270.0), 1.2).0, 90);
        let (h, d) = ((0.1f64).atan2(2.9), (0.1f64).hypot(2.9));
        assert_eq!(gt_bins(-h, d), (119, 10)); // 358.0°
        assert_eq!(gt_bins(0.0, 3.4).1, -2);
        assert_eq!(gt_bins(0.0, 0.1).1, -2);
        assert_eq!(gt_bins(deg(359.0), 1.0).0, 0); // ≥ 119.5 bins wraps to 0
        assert_eq!(gt_bins(deg(4.4), 1.0).0, 1);
        assert_eq!(gt_bins(deg(4.6), 1.0).0, 2);
    }

    #[test]
    fn gt_heatmap_values_from_the_spec() {
        let g = gt_heatmap(&[(0.0, 1.0)], None, OutOfRange::Column10).unwrap(); // bins (0, 3)
        let t = |a: usize, d: usize| g.target[a * 12 + d];
        assert!((t(0, 3) - 10.0).abs() < 1e-5);
        for (v, e) in [
            (t(0, 2), 8.825),
            (t(0, 4), 8.825),
            (t(1, 3), 6.065),
            (t(119, 3), 6.065),
            (t(2, 3), 1.353),
            (t(118, 3), 1.353),
        ] {
            assert!((v as f64 - e).abs() < 1e-3, "{v} vs {e}");
        }
        assert!(g.keep);
        // Out of range → column 10 (CWP's quirk), or dropped.
        let g = gt_heatmap(&[(0.0, 3.4)], None, OutOfRange::Column10).unwrap();
        assert!((g.target[10] - 10.0).abs() < 1e-5);
        assert!(matches!(gt_heatmap(&[(0.0, 3.4)], None, OutOfRange::Drop), Err(ImagineError::Empty { .. })));
        // The farther waypoint of one angle bin wins.
        let g = gt_heatmap(&[(0.0, 1.0), (0.01, 2.0)], None, OutOfRange::Column10).unwrap();
        assert!((g.target[7] - 10.0).abs() < 1e-5 && (g.target[3] - 1.353).abs() < 1e-3);
        // An obstacle 0.6 m ahead blocks distance bins ≥ 2 of angle bin 0 and drops the node.
        let mut free = vec![f64::INFINITY; 120];
        free[0] = 0.6;
        let g = gt_heatmap(&[(0.0, 1.0)], Some(&free), OutOfRange::Column10).unwrap();
        assert_eq!(&g.obstacle[..12], &[0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1]);
        assert_eq!(g.target[3], 0.0);
        assert!(!g.keep);
        assert!(matches!(gt_heatmap(&[(0.0, f64::NAN)], None, OutOfRange::Drop), Err(ImagineError::BadValue { .. })));
    }

    #[test]
    fn model_shapes_round_trip_and_loss_falls() {
        let cfg = WaypointConfig::tiny();
        let vm = VarMap::new();
        let m = WaypointModel::load(trainable_vb(&vm, 8, &dev()), &cfg).unwrap();
        let (h, w) = (cfg.height, 2 * cfg.height);
        let data: Vec<f32> = (0..2 * 4 * h * w).map(|i| ((i * 7919) % 97) as f32 / 97.0).collect();
        let x = Tensor::from_vec(data, (2, 4, h, w), &dev()).unwrap();
        let logits = m.forward(&x).unwrap();
        assert_eq!(logits.dims(), &[2, 120, 12]);
        let (_dir, path) = save_and_reload(&vm);
        let loaded = WaypointModel::load(safetensors_vb(&path, &dev()).unwrap(), &cfg).unwrap();
        assert_eq!(max_abs_diff(&logits, &loaded.forward(&x).unwrap()), 0.0);
        let t0 = gt_heatmap(&[(0.0, 1.0), (2.0, 2.0)], None, OutOfRange::Column10).unwrap().target;
        let t1 = gt_heatmap(&[(4.0, 1.5)], None, OutOfRange::Column10).unwrap().target;
        let target = Tensor::from_vec([t0, t1].concat(), (2, 120, 12), &dev()).unwrap();
        let losses = train(&vm, 1e-2, 15, || waypoint_loss(&m.forward(&x)?, &target));
        assert_falls(&losses, 0.5);
        let wps = heatmap_to_waypoints(
            &logits.get(0).unwrap().flatten_all().unwrap().to_vec1().unwrap(),
            &NmsConfig::default(),
        )
        .unwrap();
        assert!(!wps.is_empty() && wps.len() <= 5);
        let e = m.forward(&x.narrow(1, 0, 3).unwrap()).unwrap_err();
        assert!(matches!(e, ImagineError::Shape { model: "waypoint", input: "rgbd", .. }), "{e}");
        let mut v = x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        v[17] = f32::NAN;
        let nan = Tensor::from_vec(v, x.dims(), &dev()).unwrap();
        let e = m.forward(&nan).unwrap_err();
        assert!(matches!(e, ImagineError::NonFinite { model: "waypoint", input: "rgbd", index: 17, .. }), "{e}");
        let e = waypoint_loss(&logits, &target.narrow(1, 0, 60).unwrap()).unwrap_err();
        assert!(matches!(e, ImagineError::Shape { input: "target", .. }), "{e}");
    }

    #[test]
    fn sector_tokens_follow_the_heading() {
        // Rolling the panorama by 1/12 of its width (30°) rolls the heatmap by 10 angle bins exactly, since
        // sectors, attention mask and offset are all circular; this fails if the pooling or the roll is off.
        let cfg = WaypointConfig { height: 24, ..WaypointConfig::tiny() };
        let vm = VarMap::new();
        let m = WaypointModel::load(trainable_vb(&vm, 8, &dev()), &cfg).unwrap();
        let (h, w) = (cfg.height, 2 * cfg.height);
        let data: Vec<f32> = (0..4 * h * w).map(|i| ((i * 7919) % 97) as f32 / 97.0).collect();
        let x = Tensor::from_vec(data, (1, 4, h, w), &dev()).unwrap();
        let s = w / 12;
        let rolled = Tensor::cat(&[x.narrow(3, w - s, s).unwrap(), x.narrow(3, 0, w - s).unwrap()], 3).unwrap();
        let a = m.forward(&x).unwrap();
        let b = m.forward(&rolled).unwrap();
        let a_rolled = Tensor::cat(&[a.narrow(1, 110, 10).unwrap(), a.narrow(1, 0, 110).unwrap()], 1).unwrap();
        assert!(max_abs_diff(&a_rolled, &b) < 1e-4, "{}", max_abs_diff(&a_rolled, &b));
    }

    #[test]
    fn default_parameter_count() {
        let vm = VarMap::new();
        WaypointModel::load(trainable_vb(&vm, 1, &dev()), &WaypointConfig::default()).unwrap();
        let n = parameter_count(&vm);
        assert!((50_000..1_000_000).contains(&n), "{n}");
    }
}

mod quality {
    use super::*;
    use sali_imagine::quality::*;

    #[test]
    fn psnr_by_hand() {
        let (p, t) = ([0.0f32, 0.5, 1.0, 1.0], [0.0f32, 0.0, 1.0, 1.0]);
        // MSE 0.0625 → 10·log10(16) = 12.0412 dB.
        assert!((psnr(&p, &t, 1, 1.0, Region::All).unwrap() - 12.041199826559248).abs() < 1e-9);
        // Two channels per pixel: pixel 0 = (0, 0.5), pixel 1 = (1, 1).
        let m = [true, false];
        assert!((psnr(&p, &t, 2, 1.0, Region::Mask(&m)).unwrap() - 10.0 * 8f64.log10()).abs() < 1e-9);
        assert_eq!(psnr(&p, &t, 2, 1.0, Region::Mask(&[false, true])).unwrap(), f64::INFINITY);
        assert!(matches!(psnr(&p, &t, 1, 1.0, Region::Mask(&[false; 4])), Err(ImagineError::Empty { .. })));
        assert!(matches!(psnr(&p, &t[..3], 1, 1.0, Region::All), Err(ImagineError::LengthMismatch { .. })));
        assert!(matches!(psnr(&p, &t, 1, 1.0, Region::Mask(&[true])), Err(ImagineError::LengthMismatch { .. })));
        assert!(matches!(psnr(&[f32::NAN], &[0.0], 1, 1.0, Region::All), Err(ImagineError::BadValue { .. })));
    }

    #[test]
    fn pearson_by_hand() {
        let x = [1.0f32, 2.0, 3.0, 4.0];
        assert!((pearson(&x, &[2.0, 4.0, 6.0, 8.0], 1, Region::All).unwrap() - 1.0).abs() < 1e-12);
        assert!((pearson(&x, &[4.0, 3.0, 2.0, 1.0], 1, Region::All).unwrap() + 1.0).abs() < 1e-12);
        // [1,2,3] vs [1,3,2]: cov 0.5·2/3 … r = 0.5.
        assert!((pearson(&x[..3], &[1.0, 3.0, 2.0], 1, Region::All).unwrap() - 0.5).abs() < 1e-12);
        let e = pearson(&x, &[5.0; 4], 1, Region::All).unwrap_err();
        assert!(matches!(e, ImagineError::Undefined { what: "pearson", .. }));
        let e = pearson(&x, &[1.0, 2.0, 9.0, 9.0], 1, Region::Mask(&[false, false, true, true])).unwrap_err();
        assert!(matches!(e, ImagineError::Undefined { .. }));
        assert!(matches!(pearson(&x, &x, 1, Region::Mask(&[false; 4])), Err(ImagineError::Empty { .. })));
    }

    #[test]
    fn semantics_by_hand() {
        let (p, t) = ([1u8, 1, 2, 2], [1u8, 2, 2, 2]);
        assert_eq!(semantic_accuracy(&p, &t, Region::All).unwrap(), 0.75);
        assert_eq!(semantic_accuracy(&p, &t, Region::Mask(&[false, true, false, false])).unwrap(), 0.0);
        // class 1: 1 / 2; class 2: 2 / 3.
        assert!((mean_iou(&p, &t, Region::All, None).unwrap() - (0.5 + 2.0 / 3.0) / 2.0).abs() < 1e-12);
        // Ignoring void: target-void pixels are skipped, a void prediction counts against its target class.
        let (p, t) = ([0u8, 3, 3, 0], [0u8, 3, 4, 4]);
        // class 3: inter 1, union 2 (pred at pixel 2); class 4: inter 0, union 2.
        assert!((mean_iou(&p, &t, Region::All, Some(0)).unwrap() - 0.25).abs() < 1e-12);
        assert!(matches!(mean_iou(&p, &[0; 4], Region::All, Some(0)), Err(ImagineError::Empty { .. })));
        assert!(matches!(semantic_accuracy(&p, &t, Region::Mask(&[false; 4])), Err(ImagineError::Empty { .. })));
    }

    #[test]
    fn depth_mae_by_hand() {
        let (p, t) = ([1.0f32, 2.0, 3.0, 4.0], [1.5f32, 2.0, 0.0, 12.0]);
        // Only pixels 0 and 1 have a return.
        assert_eq!(depth_mae(&p, &t, Region::All).unwrap(), 0.25);
        assert_eq!(depth_mae(&p, &t, Region::Mask(&holes(&[true, false, false, false]))).unwrap(), 0.0);
        assert!(matches!(
            depth_mae(&p, &t, Region::Mask(&[false, false, true, true])),
            Err(ImagineError::Empty { .. })
        ));
    }

    #[test]
    fn hole_filling_takes_the_nearest_valid_pixel() {
        // 2 × 4 panorama, row-major; valid pixels 0 (row 0, col 0) and 6 (row 1, col 2).
        let valid = [true, false, false, false, false, false, true, false];
        let values: Vec<u8> = (0..8).map(|i| 10 * i as u8).collect();
        let filled = fill_holes_nearest(&values, &valid, 2, 1).unwrap();
        // (0, 2) is 1 from pixel 6 and 2 from pixel 0; (0, 3) wraps to col 0 (1 away); (1, 1) is 1 from pixel 6
        // and √2 from pixel 0; (1, 0) is 1 from pixel 0.
        assert_eq!(filled, vec![0, 0, 60, 0, 0, 60, 60, 60]);
        // Two channels per pixel follow their pixel.
        let rgb: Vec<u8> = (0..16).collect();
        let f2 = fill_holes_nearest(&rgb, &valid, 2, 2).unwrap();
        assert_eq!(&f2[2..4], &[0, 1]);
        assert_eq!(&f2[10..12], &[12, 13]);
        assert!(matches!(fill_holes_nearest(&values, &[false; 8], 2, 1), Err(ImagineError::Empty { .. })));
        assert!(matches!(fill_holes_nearest(&values, &valid[..4], 2, 1), Err(ImagineError::LengthMismatch { .. })));
    }

    #[test]
    fn waypoint_scores_by_hand() {
        use std::f64::consts::FRAC_PI_2;
        let s = waypoint_scores(&[(0.0, 1.0)], &[(0.0, 2.0), (FRAC_PI_2, 1.0)]).unwrap();
        assert_eq!(s.count_diff, -1.0);
        let r2 = 2f64.sqrt();
        assert!((s.chamfer_m - 0.5 * (1.0 + (1.0 + r2) / 2.0)).abs() < 1e-12);
        assert!((s.hausdorff_m - r2).abs() < 1e-12);
        let same = waypoint_scores(&[(1.0, 2.0)], &[(1.0, 2.0)]).unwrap();
        assert!(same.chamfer_m < 1e-12 && same.hausdorff_m < 1e-12 && same.count_diff == 0.0);
        assert!(matches!(waypoint_scores(&[], &[(0.0, 1.0)]), Err(ImagineError::Empty { over: "predictions", .. })));
        assert!(matches!(waypoint_scores(&[(0.0, 1.0)], &[]), Err(ImagineError::Empty { over: "ground truth", .. })));
    }
}

mod tree {
    use super::*;
    use nalgebra::Point3;
    use sali_projector::{BoxRoom, PanoFrame, PanoPose, PanoSize};

    const H: usize = 8;

    fn models(with_optional: bool) -> ImaginationModels {
        let vm = VarMap::new();
        let vb = trainable_vb(&vm, 21, &dev());
        let inpaint =
            Inpainter::load(vb.pp("inpaint"), &InpaintConfig { classes: 42, ..InpaintConfig::tiny() }).unwrap();
        let spade = SpadeGenerator::load(vb.pp("spade"), &SpadeConfig { classes: 42, ..SpadeConfig::tiny() }).unwrap();
        let room = with_optional.then(|| {
            let m = RoomTypeModel::load(vb.pp("room"), &RoomConfig { classes: 42, ..RoomConfig::tiny(3) }).unwrap();
            let w: Vec<f32> = (0..3 * 42).map(|i| (i % 5) as f32 * 0.25).collect();
            (m, ObjectWeights::new(3, 42, w).unwrap())
        });
        let waypoint = with_optional.then(|| {
            WaypointModel::load(vb.pp("waypoint"), &WaypointConfig { height: H, levels: 0, ..WaypointConfig::tiny() })
                .unwrap()
        });
        ImaginationModels { inpaint, room, spade, waypoint }
    }

    fn history() -> Vec<PanoFrame> {
        let room = BoxRoom::new(Point3::new(-3.0, -2.0, 0.0), Point3::new(3.0, 4.0, 2.8));
        let size = PanoSize::new(H).unwrap();
        [(0.0, 0.0), (0.0, 1.0)]
            .iter()
            .map(|&(x, y)| room.render(size, PanoPose::world_aligned(Point3::new(x, y, 1.5)).unwrap()).unwrap())
            .collect()
    }

    fn neighbours() -> Vec<Point3<f64>> {
        vec![Point3::new(0.0, 1.0, 1.5), Point3::new(1.5, 2.0, 1.5)]
    }

    #[test]
    fn full_tree_is_deterministic_and_well_formed() {
        let cfg = TreeConfig { per_step_cap: 3, seed: 4, ..Default::default() };
        let tree = ImaginationTree::new(models(true), cfg).unwrap();
        let nodes = tree.imagine(&history(), &neighbours()).unwrap();
        assert_eq!(nodes, tree.imagine(&history(), &neighbours()).unwrap());
        let step1: Vec<_> = nodes.iter().filter(|n| n.step == 1).collect();
        assert_eq!(step1.len(), 2);
        assert_eq!(step1.iter().map(|n| n.neighbour).collect::<Vec<_>>(), vec![Some(0), Some(1)]);
        let step2: Vec<_> = nodes.iter().filter(|n| n.step == 2).collect();
        assert!(!step2.is_empty() && step2.len() <= 3, "{}", step2.len());
        for n in &nodes {
            assert_eq!(n.panorama.rgb.len(), 3 * 2 * H * H);
            assert!(n.panorama.depth_m.iter().all(|d| *d > 0.0 && *d < 10.0));
            assert!(n.panorama.room.is_some_and(|r| r < 3));
            if let Some(p) = n.parent {
                assert_eq!(nodes[p].step + 1, n.step);
                let d = (n.position - nodes[p].position).norm();
                assert!((0.25..=3.0 + 1e-9).contains(&d), "{d}");
            }
        }
        // The neighbour at a history pose sees almost everything; holes appear elsewhere.
        let seen = nodes[0].panorama.guidance_valid.iter().filter(|v| **v).count();
        assert!(seen > H * 2 * H * 3 / 4, "{seen}");
    }

    #[test]
    fn switches_off_random_waypoints_and_seeds() {
        let random = WaypointSource::Random { count: 3, mean_distance_m: 2.0 };
        let cfg = TreeConfig {
            room: RoomRefinement::Off,
            waypoints: random,
            per_step_cap: 10,
            seed: 1,
            ..Default::default()
        };
        let tree = ImaginationTree::new(models(false), cfg).unwrap();
        let nodes = tree.imagine(&history(), &neighbours()).unwrap();
        let step2: Vec<_> = nodes.iter().filter(|n| n.step == 2).collect();
        assert_eq!(step2.len(), 6);
        for n in &step2 {
            let d = (n.position - nodes[n.parent.unwrap()].position).norm();
            assert!((d - 2.0).abs() < 1e-9);
            assert!(n.panorama.room.is_none());
        }
        let other = ImaginationTree::new(models(false), TreeConfig { seed: 2, ..cfg }).unwrap();
        let moved = other.imagine(&history(), &neighbours()).unwrap();
        assert_ne!(moved[2].position, nodes[2].position);
        // M = 0 is reality only.
        let none = ImaginationTree::new(models(false), TreeConfig { steps: 0, ..cfg }).unwrap();
        assert!(none.imagine(&history(), &neighbours()).unwrap().is_empty());
    }

    #[test]
    fn chain_follows_the_trees_recurrence() {
        // A one-neighbour tree with a cap of one: its step-2 node is the chain [neighbour, proposal].
        let cfg = TreeConfig { per_step_cap: 1, seed: 9, ..Default::default() };
        let tree = ImaginationTree::new(models(true), cfg).unwrap();
        let p = neighbours()[1];
        let nodes = tree.imagine(&history(), &[p]).unwrap();
        assert_eq!(nodes.len(), 2);
        let chain = tree.imagine_chain(&history(), &[p, nodes[1].position]).unwrap();
        assert_eq!(chain[0].panorama, nodes[0].panorama);
        assert_eq!(chain[1].panorama, nodes[1].panorama);
        assert_eq!((chain[0].parent, chain[0].step, chain[1].parent, chain[1].step), (None, 1, Some(0), 2));
        // The parent's imagined frame fills pixels the real frames leave empty.
        let alone = tree.imagine_chain(&history(), &[nodes[1].position]).unwrap();
        let seen = |n: &ImaginedNode| n.panorama.guidance_valid.iter().filter(|v| **v).count();
        assert!(seen(&chain[1]) >= seen(&alone[0]), "{} < {}", seen(&chain[1]), seen(&alone[0]));
        assert!(tree.imagine_chain(&history(), &[]).unwrap().is_empty());
        let e = tree.imagine_chain(&[], &[p]).unwrap_err();
        assert!(matches!(e, ImagineError::History { frame: 0, .. }), "{e}");
    }

    #[test]
    fn bad_setups_are_typed_errors() {
        let e = ImaginationTree::new(models(false), TreeConfig::default()).unwrap_err();
        assert!(matches!(e, ImagineError::Config { model: "tree", field: "room", .. }), "{e}");
        let random = WaypointSource::Random { count: 1, mean_distance_m: 1.0 };
        let cfg = TreeConfig { room: RoomRefinement::Off, waypoints: random, ..Default::default() };
        let tree = ImaginationTree::new(models(false), cfg).unwrap();
        let e = tree.imagine(&[], &neighbours()).unwrap_err();
        assert!(matches!(e, ImagineError::History { frame: 0, .. }), "{e}");
        let mut frames = history();
        let f = &frames[1];
        let mut depth = f.depth_m().to_vec();
        depth[5] = f32::NAN;
        frames[1] = PanoFrame::new(f.size(), *f.pose(), depth, f.semantic().to_vec()).unwrap();
        let e = tree.imagine(&frames, &neighbours()).unwrap_err();
        assert!(matches!(e, ImagineError::History { frame: 1, .. }), "{e}");
        assert!(e.to_string().contains("pixel 5"), "{e}");
    }
}
