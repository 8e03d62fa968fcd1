//! Full-size DUET (hidden 768, 9/2/4 layers) with seeded random weights: the three modes, batch 1.
//!
//! Run: `RAYON_NUM_THREADS=2 cargo bench -p sali-policy --bench policy`.

use candle_core::Device;
use criterion::{Criterion, criterion_group, criterion_main};
use sali_policy::synthetic::{StepShape, synthetic_step};
use sali_policy::{Config, GlocalTextPathNavCMT, Weights};

fn bench(c: &mut Criterion) {
    let cfg = Config::default();
    let dev = Device::Cpu;
    let weights = Weights::random(2025, 0.02, &dev);
    let model = GlocalTextPathNavCMT::load(weights.root(), &cfg).expect("full-size model");
    let step = synthetic_step(&cfg, StepShape::default(), 7, &dev).expect("inputs");
    let text = model.forward_language(&step.txt_ids, &step.txt_masks).expect("language");

    let mut g = c.benchmark_group("duet_full_size");
    g.sample_size(20);
    g.bench_function("language_20_tokens_with_text_cache", |b| {
        b.iter(|| model.forward_language(&step.txt_ids, &step.txt_masks).expect("language"))
    });
    g.bench_function("panorama_36_views", |b| b.iter(|| model.forward_panorama(&step.panorama).expect("panorama")));
    g.bench_function("navigation_8_global_37_local", |b| {
        b.iter(|| model.forward_navigation(&text, &step.navigation).expect("navigation"))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
