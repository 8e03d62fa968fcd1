//! Prints the parameter count of each model at its default config and the time of one forward pass
//! (batch 1, the default 64 × 128 panorama). `cargo run --release -p sali-imagine --example model_sizes`.

use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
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

fn main() -> Result<()> {
    let dev = Device::Cpu;
    let zeros = |c: usize| Tensor::zeros((1, c, 64, 128), DType::F32, &dev);

    let (vm, cfg) = (VarMap::new(), InpaintConfig::default());
    let m = Inpainter::load(trainable_vb(&vm, 0, &dev), &cfg)?;
    let x = zeros(cfg.input_channels())?;
    println!("inpaint   {:>9} parameters, forward {:.1} ms", parameter_count(&vm), time(|| m.forward(&x))?);

    let (vm, cfg) = (VarMap::new(), RoomConfig::default());
    let m = RoomTypeModel::load(trainable_vb(&vm, 0, &dev), &cfg)?;
    let (s, d) = (zeros(cfg.classes)?, zeros(1)?);
    println!("room      {:>9} parameters, forward {:.1} ms", parameter_count(&vm), time(|| m.forward(&s, &d))?);

    let (vm, cfg) = (VarMap::new(), SpadeConfig::default());
    let g = SpadeGenerator::load(trainable_vb(&vm, 0, &dev), &cfg)?;
    let cond =
        Conditioning { structure: zeros(cfg.structure_channels())?, guide_rgb: zeros(3)?, guide_mask: zeros(1)? };
    println!("spade     {:>9} parameters, forward {:.1} ms", parameter_count(&vm), time(|| g.forward(&cond))?);

    let (vm, dcfg) = (VarMap::new(), DiscriminatorConfig::for_generator(&cfg));
    let d = Discriminator::load(trainable_vb(&vm, 0, &dev), &dcfg)?;
    let x = zeros(dcfg.in_channels)?;
    println!("discrim.  {:>9} parameters, forward {:.1} ms", parameter_count(&vm), time(|| d.forward(&x))?);

    let (vm, cfg) = (VarMap::new(), WaypointConfig::default());
    let m = WaypointModel::load(trainable_vb(&vm, 0, &dev), &cfg)?;
    let x = zeros(4)?;
    println!("waypoint  {:>9} parameters, forward {:.1} ms", parameter_count(&vm), time(|| m.forward(&x))?);
    Ok(())
}
