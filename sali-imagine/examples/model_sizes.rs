//! Prints the parameter count of each model at its default config, the time of one forward pass and of one
//! AdamW training step (batch 1, the default 64 × 128 panorama; best and median of N runs after two warm-ups),
//! and the time of one imagined node: the models chained as `ImaginationTree::imagine_at` chains them (structure
//! input, inpaint, softmax, room, refinement, one-hot conditioning, SPADE, waypoint), and the full
//! `ImaginationTree::imagine` per node with the projector's splatting. Ends with one `JSON {...}` line (ms) that
//! `benches/compare.py` pairs with `benches/torch_peer.py`'s, which times the same networks in PyTorch.
//! `cargo run --release -p sali-imagine --example model_sizes -- --runs 10`.

use std::collections::HashMap;
use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use nalgebra::Point3;
use sali_imagine::*;
use sali_projector::{BoxRoom, PanoPose, PanoSize};

const H: usize = 64;

/// Best and median of `runs` calls, ms, after two warm-up calls.
fn time<T>(runs: usize, f: impl Fn() -> Result<T>) -> Result<(f64, f64)> {
    f()?;
    f()?;
    let mut ts = Vec::with_capacity(runs);
    for _ in 0..runs {
        let t = Instant::now();
        f()?;
        ts.push(t.elapsed().as_secs_f64() * 1e3);
    }
    ts.sort_by(f64::total_cmp);
    let median = if runs % 2 == 1 { ts[runs / 2] } else { 0.5 * (ts[runs / 2 - 1] + ts[runs / 2]) };
    Ok((ts[0], median))
}

fn step_ms(runs: usize, vm: &VarMap, loss: impl Fn() -> Result<Tensor>) -> Result<(f64, f64)> {
    let opt = std::cell::RefCell::new(AdamW::new(vm.all_vars(), ParamsAdamW::default())?);
    time(runs, || Ok(opt.borrow_mut().backward_step(&loss()?)?))
}

/// The VarMap's values as plain tensors: inference models, as `safetensors_vb` loads them (no autograd
/// tracking), so forward timings compare with PyTorch's under `no_grad`.
fn frozen(vm: &VarMap) -> VarBuilder<'static> {
    let data = vm.data().lock().unwrap_or_else(|p| p.into_inner());
    let tensors: HashMap<String, Tensor> = data.iter().map(|(k, v)| (k.clone(), v.as_tensor().detach())).collect();
    tensors_vb(tensors, &Device::Cpu)
}

struct Row {
    name: &'static str,
    parameters: usize,
    forward: (f64, f64),
    step: (f64, f64),
}

fn json(t: (f64, f64)) -> String {
    format!("{{\"best\": {:.3}, \"median\": {:.3}}}", t.0, t.1)
}

fn main() -> Result<()> {
    let mut runs = 5;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match (a.as_str(), args.next().and_then(|v| v.parse::<usize>().ok())) {
            ("--runs", Some(n)) if n > 0 => runs = n,
            _ => {
                eprintln!("usage: model_sizes [--runs N]");
                std::process::exit(2);
            }
        }
    }
    let dev = Device::Cpu;
    let zeros = |c: usize| Tensor::zeros((1, c, H, 2 * H), DType::F32, &dev);
    let mut rows = Vec::new();

    let (ivm, icfg) = (VarMap::new(), InpaintConfig::default());
    let m = Inpainter::load(trainable_vb(&ivm, 0, &dev), &icfg)?;
    let x = zeros(icfg.input_channels())?;
    let (ts, td) = (Tensor::zeros((1, H, 2 * H), DType::U32, &dev)?, zeros(1)?);
    let step = step_ms(runs, &ivm, || Ok(inpaint_loss(&m.forward(&x)?, &ts, &td, 0.5)?.total))?;
    let inpaint = Inpainter::load(frozen(&ivm), &icfg)?;
    let forward = time(runs, || inpaint.forward(&x))?;
    rows.push(Row { name: "inpaint", parameters: parameter_count(&ivm), forward, step });

    let (rvm, rcfg) = (VarMap::new(), RoomConfig::default());
    let m = RoomTypeModel::load(trainable_vb(&rvm, 0, &dev), &rcfg)?;
    let (s, d) = (zeros(rcfg.classes)?, zeros(1)?);
    let step = step_ms(runs, &rvm, || room_loss(&m.forward(&s, &d)?, &[0]))?;
    let room = RoomTypeModel::load(frozen(&rvm), &rcfg)?;
    let forward = time(runs, || room.forward(&s, &d))?;
    rows.push(Row { name: "room", parameters: parameter_count(&rvm), forward, step });

    let (gvm, gcfg) = (VarMap::new(), SpadeConfig::default());
    let g = SpadeGenerator::load(trainable_vb(&gvm, 0, &dev), &gcfg)?;
    let cond =
        Conditioning { structure: zeros(gcfg.structure_channels())?, guide_rgb: zeros(3)?, guide_mask: zeros(1)? };
    let (dvm, dcfg) = (VarMap::new(), DiscriminatorConfig::for_generator(&gcfg));
    let d = Discriminator::load(trainable_vb(&dvm, 0, &dev), &dcfg)?;
    let real = zeros(3)?;
    let d_in = |rgb: &Tensor| Ok::<_, ImagineError>(Tensor::cat(&[rgb, &cond.structure], 1)?);
    let w = GeneratorLossWeights::default();
    let g_step = step_ms(runs, &gvm, || {
        let fake = g.forward(&cond)?;
        let (dr, df) = (d.forward(&d_in(&real)?)?, d.forward(&d_in(&fake)?)?);
        Ok(generator_loss(&fake, &real, &dr, &df, &w, None)?.total)
    })?;
    let fake = g.forward(&cond)?.detach();
    let d_step = step_ms(runs, &dvm, || discriminator_loss(&d.forward(&d_in(&real)?)?, &d.forward(&d_in(&fake)?)?))?;
    let spade = SpadeGenerator::load(frozen(&gvm), &gcfg)?;
    let forward = time(runs, || spade.forward(&cond))?;
    rows.push(Row { name: "spade", parameters: parameter_count(&gvm), forward, step: g_step });
    let disc = Discriminator::load(frozen(&dvm), &dcfg)?;
    let x = zeros(dcfg.in_channels)?;
    let forward = time(runs, || disc.forward(&x))?;
    rows.push(Row { name: "discriminator", parameters: parameter_count(&dvm), forward, step: d_step });

    let (wvm, wcfg) = (VarMap::new(), WaypointConfig::default());
    let m = WaypointModel::load(trainable_vb(&wvm, 0, &dev), &wcfg)?;
    let x = zeros(4)?;
    let t = Tensor::zeros((1, ANGLE_BINS, DIST_BINS), DType::F32, &dev)?;
    let step = step_ms(runs, &wvm, || waypoint_loss(&m.forward(&x)?, &t))?;
    let waypoint = WaypointModel::load(frozen(&wvm), &wcfg)?;
    let forward = time(runs, || waypoint.forward(&x))?;
    rows.push(Row { name: "waypoint", parameters: parameter_count(&wvm), forward, step });

    // One imagined node, the models as imagine_at chains them (the guidance is given, not splatted).
    let classes = icfg.classes;
    let object_weights: Vec<f32> = (0..rcfg.rooms * classes).map(|i| (i % 5) as f32 * 0.25).collect();
    let object_weights = ObjectWeights::new(rcfg.rooms, classes, object_weights)?;
    let n = H * 2 * H;
    let guidance = Structure::new(H, vec![1; n], vec![2.0; n], vec![true; n])?;
    let (guide_rgb, guide_mask) = ((zeros(3)? + 0.5)?, (zeros(1)? + 1.0)?);
    let node = time(runs, || {
        let out = inpaint.forward(&structure_input(std::slice::from_ref(&guidance), &icfg, 0, &dev)?)?;
        let probs = candle_nn::ops::softmax(&out.logits, 1)?;
        let r = room.forward(&probs, &out.depth)?.argmax(1)?.to_vec1::<u32>()?[0] as usize;
        let semantics = argmax_classes(&refine(&probs, &[r], &object_weights)?)?;
        let cond =
            Conditioning::from_semantics(&semantics, &out.depth, guide_rgb.clone(), guide_mask.clone(), classes)?;
        let rgbd = Tensor::cat(&[&spade.forward(&cond)?, &out.depth.clamp(0f32, 1f32)?], 1)?;
        Ok(waypoint.forward(&rgbd)?.flatten_all()?.to_vec1::<f32>()?)
    })?;

    // The full tree: K = 2 real frames of a box room, 2 neighbours, M = 2 with 2 nodes at step 2 (4 nodes,
    // each splatted from the history; the waypoint model runs on the 2 step-1 nodes).
    let models = ImaginationModels {
        inpaint: inpaint.clone(),
        room: Some((room.clone(), object_weights.clone())),
        spade: spade.clone(),
        waypoint: Some(waypoint.clone()),
    };
    let tree =
        ImaginationTree::new(models, TreeConfig { steps: 2, history: 2, per_step_cap: 2, ..Default::default() })?;
    let box_room = BoxRoom::new(Point3::new(-3.0, -2.0, 0.0), Point3::new(3.0, 4.0, 2.8));
    let size = PanoSize::new(H)?;
    let history = [(0.0, 0.0), (0.0, 1.0)]
        .iter()
        .map(|&(x, y)| box_room.render(size, PanoPose::world_aligned(Point3::new(x, y, 1.5))?))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let neighbours = [Point3::new(0.0, 1.0, 1.5), Point3::new(1.5, 2.0, 1.5)];
    let nodes = tree.imagine(&history, &neighbours)?.len();
    let (best, median) = time(runs, || tree.imagine(&history, &neighbours))?;
    let tree_node = (best / nodes as f64, median / nodes as f64);

    let profile = if cfg!(debug_assertions) { "dev" } else { "release" };
    println!("rust ({profile} profile), {runs} runs, ms best / median");
    println!("{:<14}{:>11}{:>18}{:>20}", "model", "parameters", "forward", "step");
    for r in &rows {
        println!(
            "{:<14}{:>11}{:>10.2} /{:>7.2}{:>11.2} /{:>8.2}",
            r.name, r.parameters, r.forward.0, r.forward.1, r.step.0, r.step.1
        );
    }
    println!("{:<14}{:>11}{:>10.2} /{:>7.2}", "imagined node", "", node.0, node.1);
    println!(
        "{:<14}{:>11}{:>10.2} /{:>7.2}  (per node of {nodes}, with splatting)",
        "tree node", "", tree_node.0, tree_node.1
    );
    let mut fields = vec![format!("\"peer\": \"rust\", \"profile\": \"{profile}\", \"runs\": {runs}")];
    for r in &rows {
        fields.push(format!("\"{}.parameters\": {}", r.name, r.parameters));
        fields.push(format!("\"{}.forward\": {}", r.name, json(r.forward)));
        fields.push(format!("\"{}.step\": {}", r.name, json(r.step)));
    }
    fields.push(format!("\"node\": {}", json(node)));
    fields.push(format!("\"tree_node\": {}", json(tree_node)));
    println!("JSON {{{}}}", fields.join(", "));
    Ok(())
}
