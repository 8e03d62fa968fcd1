//! Prints the parameter count of each model at its default config, the time of one forward pass and of one
//! AdamW training step (batch 1, the default 64 × 128 panorama; best of 5 after a warm-up).
//! `cargo run --release -p sali-imagine --example model_sizes`.

use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarMap};
use sali_imagine::*;

fn time<T>(f: impl Fn() -> Result<T>) -> Result<f64> {
    f()?; // warm-up
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t = Instant::now();
        f()?;
        best = best.min(t.elapsed().as_secs_f64() * 1e3);
    }
    Ok(best)
}

fn step_ms(vm: &VarMap, loss: impl Fn() -> Result<Tensor>) -> Result<f64> {
    let opt = std::cell::RefCell::new(AdamW::new(vm.all_vars(), ParamsAdamW::default())?);
    time(|| Ok(opt.borrow_mut().backward_step(&loss()?)?))
}

fn main() -> Result<()> {
    let dev = Device::Cpu;
    let zeros = |c: usize| Tensor::zeros((1, c, 64, 128), DType::F32, &dev);

    let (vm, cfg) = (VarMap::new(), InpaintConfig::default());
    let m = Inpainter::load(trainable_vb(&vm, 0, &dev), &cfg)?;
    let x = zeros(cfg.input_channels())?;
    let (ts, td) = (Tensor::zeros((1, 64, 128), DType::U32, &dev)?, zeros(1)?);
    let train = step_ms(&vm, || Ok(inpaint_loss(&m.forward(&x)?, &ts, &td, 0.5)?.total))?;
    println!(
        "inpaint   {:>9} parameters, forward {:.1} ms, step {train:.1} ms",
        parameter_count(&vm),
        time(|| m.forward(&x))?
    );

    let (vm, cfg) = (VarMap::new(), RoomConfig::default());
    let m = RoomTypeModel::load(trainable_vb(&vm, 0, &dev), &cfg)?;
    let (s, d) = (zeros(cfg.classes)?, zeros(1)?);
    let train = step_ms(&vm, || room_loss(&m.forward(&s, &d)?, &[0]))?;
    println!(
        "room      {:>9} parameters, forward {:.1} ms, step {train:.1} ms",
        parameter_count(&vm),
        time(|| m.forward(&s, &d))?
    );

    let (vm, cfg) = (VarMap::new(), SpadeConfig::default());
    let g = SpadeGenerator::load(trainable_vb(&vm, 0, &dev), &cfg)?;
    let cond =
        Conditioning { structure: zeros(cfg.structure_channels())?, guide_rgb: zeros(3)?, guide_mask: zeros(1)? };
    println!("spade     {:>9} parameters, forward {:.1} ms", parameter_count(&vm), time(|| g.forward(&cond))?);

    let (dvm, dcfg) = (VarMap::new(), DiscriminatorConfig::for_generator(&cfg));
    let d = Discriminator::load(trainable_vb(&dvm, 0, &dev), &dcfg)?;
    let x = zeros(dcfg.in_channels)?;
    let real = zeros(3)?;
    let d_in = |rgb: &Tensor| Ok::<_, ImagineError>(Tensor::cat(&[rgb, &cond.structure], 1)?);
    let w = GeneratorLossWeights::default();
    let g_step = step_ms(&vm, || {
        let fake = g.forward(&cond)?;
        let (dr, df) = (d.forward(&d_in(&real)?)?, d.forward(&d_in(&fake)?)?);
        Ok(generator_loss(&fake, &real, &dr, &df, &w, None)?.total)
    })?;
    let fake = g.forward(&cond)?.detach();
    let d_step = step_ms(&dvm, || discriminator_loss(&d.forward(&d_in(&real)?)?, &d.forward(&d_in(&fake)?)?))?;
    println!("  spade generator step {g_step:.1} ms (G + D forwards, G backward)");
    println!(
        "discrim.  {:>9} parameters, forward {:.1} ms, step {d_step:.1} ms",
        parameter_count(&dvm),
        time(|| d.forward(&x))?
    );

    let (vm, cfg) = (VarMap::new(), WaypointConfig::default());
    let m = WaypointModel::load(trainable_vb(&vm, 0, &dev), &cfg)?;
    let x = zeros(4)?;
    let t = Tensor::zeros((1, 120, 12), DType::F32, &dev)?;
    let train = step_ms(&vm, || waypoint_loss(&m.forward(&x)?, &t))?;
    println!(
        "waypoint  {:>9} parameters, forward {:.1} ms, step {train:.1} ms",
        parameter_count(&vm),
        time(|| m.forward(&x))?
    );
    Ok(())
}
