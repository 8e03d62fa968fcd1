//! Renderer speed: one 256 × 512 panorama and the 36 views, on one core (a one-thread rayon pool) and on all cores.
//!
//! `CARGO_TARGET_DIR=target-env cargo bench -p sali-env --bench render`

use criterion::{Criterion, criterion_group, criterion_main};
use sali_env::{GraphConfig, House, HouseConfig, NavGraph, PanoramaConfig, Scene, ViewConfig};

fn render(c: &mut Criterion) {
    let house = House::generate("BenchScan01", 3, &HouseConfig::default()).expect("house");
    let graph = NavGraph::build(&house, 3, &GraphConfig::default()).expect("graph");
    let scene = Scene::new(&house);
    let camera = graph.viewpoints[graph.viewpoints.len() / 2].position;
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("pool");
    let pano = PanoramaConfig { height: 256 };
    c.bench_function("panorama 256x512, 1 core", |b| {
        b.iter(|| one.install(|| scene.render_panorama(camera, &pano).expect("render")))
    });
    c.bench_function("panorama 256x512, all cores", |b| {
        b.iter(|| scene.render_panorama(camera, &pano).expect("render"))
    });
    let views = ViewConfig::default();
    c.bench_function("36 views 160x120, 1 core", |b| {
        b.iter(|| one.install(|| scene.render_views(camera, &views).expect("render")))
    });
    c.bench_function("scene build", |b| b.iter(|| Scene::new(&house)));
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(4));
    targets = render
}
criterion_main!(benches);
