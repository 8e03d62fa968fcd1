//! Time the three modes at DUET's full size with the same method as `benches/torch_reference.py`
//! (2 warm-up calls, 20 timed, median and min), so the two can be run back to back in one sitting.
//!
//! Run: `RAYON_NUM_THREADS=2 cargo run --release -p sali-policy --example time_modes`.

use std::time::Instant;

use candle_core::Device;
use sali_policy::duet::synthetic::{StepShape, synthetic_step};
use sali_policy::{Config, GlocalTextPathNavCMT, Weights};

fn time<F: FnMut() -> sali_policy::Result<()>>(name: &str, mut f: F) -> sali_policy::Result<()> {
    f()?;
    f()?;
    let mut ms = Vec::with_capacity(20);
    for _ in 0..20 {
        let start = Instant::now();
        f()?;
        ms.push(start.elapsed().as_secs_f64() * 1e3);
    }
    ms.sort_by(f64::total_cmp);
    println!("{name:<18} median {:8.2} ms  min {:8.2} ms", (ms[9] + ms[10]) / 2.0, ms[0]);
    Ok(())
}

fn main() -> sali_policy::Result<()> {
    let cfg = Config::default();
    let dev = Device::Cpu;
    let weights = Weights::random(2025, 0.02, &dev);
    let model = GlocalTextPathNavCMT::load(weights.root(), &cfg)?;
    let step = synthetic_step(&cfg, StepShape::default(), 7, &dev)?;
    let text = model.forward_language(&step.txt_ids, &step.txt_masks)?;
    println!("candle threads {}", candle_core::utils::get_num_threads());
    time("language_20", || model.forward_language(&step.txt_ids, &step.txt_masks).map(drop))?;
    time("panorama_36", || model.forward_panorama(&step.panorama).map(drop))?;
    time("navigation_8_37", || model.forward_navigation(&text, &step.navigation).map(drop))
}
