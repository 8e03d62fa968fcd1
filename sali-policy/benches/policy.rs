//! Full-size DUET (hidden 768, 9/2/4 layers) with seeded random weights: the three modes, batch 1.
//!
//! Run: `RAYON_NUM_THREADS=2 cargo bench -p sali-policy --bench policy`.

use candle_core::Device;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use sali_policy::duet::synthetic::{StepShape, synthetic_step};
use sali_policy::kernel::{Activation, PackedWeight};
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

/// The Linear kernel alone on BERT's FFN shape (768 -> 3072), with 40 distinct weights (377 MB, more
/// than the caches) so every call streams its weight from memory as a real forward pass does.
fn kernel(c: &mut Criterion) {
    let (in_dim, out_dim, layers) = (768, 3072, 40);
    let weights: Vec<PackedWeight> = (0..layers)
        .map(|l| {
            let w: Vec<f32> = (0..out_dim * in_dim).map(|i| ((i * 7 + l) % 13) as f32 * 0.01 - 0.06).collect();
            PackedWeight::pack(&w, out_dim, in_dim).expect("pack")
        })
        .collect();
    let bias = vec![0.1f32; out_dim];
    let x: Vec<f32> = (0..64 * in_dim).map(|i| (i % 5) as f32 - 2.0).collect();
    let mut g = c.benchmark_group("linear_kernel_768_to_3072_x40");
    g.sample_size(10);
    g.throughput(Throughput::Bytes((layers * out_dim * in_dim * 4) as u64));
    for rows in [1usize, 8, 20, 37] {
        g.bench_function(format!("rows_{rows}"), |b| {
            b.iter(|| {
                for w in &weights {
                    std::hint::black_box(
                        w.forward(&x[..rows * in_dim], rows, &bias, Activation::Identity).expect("forward"),
                    );
                }
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench, kernel);
criterion_main!(benches);
