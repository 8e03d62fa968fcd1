//! unproject + splat of K = 2 history frames into one target, at 256×512 and 512×1024, single-threaded and
//! rayon; plus the pieces, a memory-copy run that gives the bandwidth floor, and the single-threaded run again
//! in thread CPU time. The numpy peer on the same scene is `benches/numpy_peer.py`.

use std::hint::black_box;
use std::sync::Arc;
use std::time::Duration;

use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{BenchmarkGroup, BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use sali_projector::{FrameKind, Guidance, History, PanoFrame, PanoSize, PointCloud, Splatter, Threads};

mod scene;
use scene::{SOURCES, TARGET, frames, pose};

/// Buffers an agent keeps between steps: the history (of shared frames), the splatter and the
/// output bundle.
struct Workspace {
    history: History,
    splatter: Splatter,
    guidance: Guidance,
}

impl Workspace {
    fn new(size: PanoSize) -> Self {
        Self { history: History::new(SOURCES.len()), splatter: Splatter::new(size), guidance: Guidance::empty(size) }
    }

    /// One step: K new frames into the history (evicting the K old ones), unprojected and splatted into the target.
    fn reproject(&mut self, frames: &[Arc<PanoFrame>], threads: Threads) -> usize {
        for f in frames {
            self.history.push_frame(FrameKind::Real, Arc::clone(f)).expect("push");
        }
        self.history.render_into(&pose(TARGET), &mut self.splatter, threads, &mut self.guidance).expect("render");
        self.guidance.valid().iter().filter(|&&v| v).count()
    }
}

/// The two halves of a step on their own, single-threaded: unprojection into reused clouds, then the splat.
fn bench_pieces<M: Measurement>(
    group: &mut BenchmarkGroup<'_, M>,
    ws: &mut Workspace,
    frames: &[Arc<PanoFrame>],
    label: &str,
) {
    let mut clouds: Vec<PointCloud> = frames.iter().map(|f| f.unproject(Threads::Single)).collect();
    group.bench_with_input(BenchmarkId::new("unproject_only/single", label), frames, |b, f| {
        b.iter(|| {
            for (frame, cloud) in f.iter().zip(clouds.iter_mut()) {
                frame.unproject_into(Threads::Single, cloud);
            }
        })
    });
    let refs: Vec<&PointCloud> = clouds.iter().collect();
    let (splatter, guidance) = (&mut ws.splatter, &mut ws.guidance);
    group.bench_with_input(BenchmarkId::new("splat_only/single", label), &refs, |b, r| {
        b.iter(|| splatter.splat_into(black_box(r), &[], &pose(TARGET), Threads::Single, guidance))
    });
}

fn benches(c: &mut Criterion) {
    let mut group = c.benchmark_group("reproject_k2");
    group.sample_size(20).measurement_time(Duration::from_secs(6)).warm_up_time(Duration::from_secs(2));
    for height in [256usize, 512] {
        let size = PanoSize::new(height).expect("size");
        let frames = frames(size);
        let mut ws = Workspace::new(size);
        let label = format!("{height}x{}", 2 * height);
        // One element = one source pixel (K · H · W per iteration).
        group.throughput(Throughput::Elements((frames.len() * size.pixels()) as u64));
        eprintln!(
            "{label}: {} valid target pixels (single) / {} (rayon)",
            ws.reproject(&frames, Threads::Single),
            ws.reproject(&frames, Threads::Rayon)
        );
        for (name, threads) in [("single", Threads::Single), ("rayon", Threads::Rayon)] {
            group.bench_with_input(BenchmarkId::new(format!("unproject+splat/{name}"), &label), &frames, |b, f| {
                b.iter(|| ws.reproject(black_box(f), threads))
            });
        }
        bench_pieces(&mut group, &mut ws, &frames, &label);
    }
    group.finish();

    // Bandwidth probes: copy a 64 MiB buffer (DRAM) and an 8 MiB one (about the 256×512 working set, which stays
    // in the last-level cache); throughput counts read + write.
    let mut bw = c.benchmark_group("memory_floor");
    bw.sample_size(20).measurement_time(Duration::from_secs(4));
    for (name, words) in [("copy_64MiB", 8usize << 20), ("copy_8MiB", 1 << 20)] {
        let src = vec![1u64; words];
        let mut dst = vec![0u64; words];
        bw.throughput(Throughput::Bytes(2 * 8 * words as u64));
        bw.bench_function(name, |b| {
            b.iter(|| {
                dst.copy_from_slice(black_box(&src));
                black_box(dst[12345])
            })
        });
    }
    bw.finish();
}

/// On-CPU time of the benchmark thread (`/proc/thread-self/schedstat`, ns): on a shared box, wall time also
/// counts the time other tenants held the core. Compare with numpy's `time.process_time()`.
struct ThreadCpu {
    wall: WallTime,
}

fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(0)
}

impl Measurement for ThreadCpu {
    type Intermediate = u64;
    type Value = u64;
    fn start(&self) -> u64 {
        thread_cpu_ns()
    }
    fn end(&self, start: u64) -> u64 {
        thread_cpu_ns().saturating_sub(start)
    }
    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }
    fn zero(&self) -> u64 {
        0
    }
    fn to_f64(&self, value: &u64) -> f64 {
        *value as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        self.wall.formatter()
    }
}

fn cpu_benches(c: &mut Criterion<ThreadCpu>) {
    if thread_cpu_ns() == 0 {
        eprintln!("skipping thread-CPU benchmarks: /proc/thread-self/schedstat is not readable here");
        return;
    }
    let mut group = c.benchmark_group("reproject_k2_thread_cpu");
    group.sample_size(20).measurement_time(Duration::from_secs(6)).warm_up_time(Duration::from_secs(2));
    for height in [256usize, 512] {
        let size = PanoSize::new(height).expect("size");
        let frames = frames(size);
        let mut ws = Workspace::new(size);
        group.throughput(Throughput::Elements((frames.len() * size.pixels()) as u64));
        let label = format!("{height}x{}", 2 * height);
        group.bench_with_input(BenchmarkId::new("unproject+splat/single", &label), &frames, |b, f| {
            b.iter(|| ws.reproject(black_box(f), Threads::Single))
        });
        bench_pieces(&mut group, &mut ws, &frames, &label);
    }
    group.finish();
}

criterion_group!(reproject_benches, benches);
criterion_group! {
    name = thread_cpu_benches;
    config = Criterion::default().with_measurement(ThreadCpu { wall: WallTime });
    targets = cpu_benches
}
criterion_main!(reproject_benches, thread_cpu_benches);
