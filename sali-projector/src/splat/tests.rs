//! The batched SIMD paths against the plain scalar projector they replaced, bit for bit, on seeded random scenes
//! at both benchmark sizes, single-threaded, with rayon and on pulp's scalar fallback.
//!
//! The reference below is the crate's earlier one-point-at-a-time implementation: unprojection with per-row and
//! per-column tables, [`PixelLocator::locate`] per point, a z-buffer of ranges rounded to f32 (Pathdreamer's
//! precision), the winner key, and the same merge.

use nalgebra::Point3;

use super::*;
use crate::geometry::is_valid_range;
use crate::synthetic::{Block, BoxRoom};

/// SplitMix64: a tiny seeded generator, so the scenes are the same on every run.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
}

/// Clouds equal including the sign of zero in every coordinate.
fn assert_bit_identical(got: &PointCloud, expected: &PointCloud, what: &str) {
    assert_eq!(got, expected, "{what}");
    let bits =
        |c: &PointCloud| c.points_in_world().iter().flat_map(|p| [p.x, p.y, p.z].map(f64::to_bits)).collect::<Vec<_>>();
    assert!(bits(got) == bits(expected), "{what}: signed zeros differ");
}

/// The earlier scalar unprojection (same tables, same operation order).
fn reference_unproject(frame: &PanoFrame) -> PointCloud {
    let (size, pose) = (frame.size(), frame.pose());
    let (w, h) = (size.width(), size.height());
    let (cos_psi, sin_psi) = pose.heading_cos_sin();
    let columns: Vec<[f64; 2]> = (0..w)
        .map(|u| {
            let phi = size.column_phi(u);
            let (c, s) = (phi.cos(), phi.sin());
            [cos_psi * c + sin_psi * s, -sin_psi * c + cos_psi * s]
        })
        .collect();
    let t = pose.position;
    let (mut points, mut classes, mut pixels) = (Vec::new(), Vec::new(), Vec::new());
    for v in 0..h {
        let eps = size.row_polar(v);
        let (sin_eps, cos_eps) = (eps.sin(), eps.cos());
        for (u, column) in columns.iter().enumerate() {
            let i = v * w + u;
            let (r, class) = (f64::from(frame.depth_m()[i]), frame.semantic()[i]);
            if !is_valid_range(r) || class == 0 {
                continue;
            }
            let horizontal = r * sin_eps;
            points.push(Point3::new(t.x + horizontal * column[0], t.y + horizontal * column[1], t.z + r * cos_eps));
            classes.push(class);
            pixels.push(i as u32);
        }
    }
    let mut cloud = PointCloud::from_points(points, classes).expect("finite points");
    for ch in frame.channels() {
        let mut data = ch.data.zeros_like(0);
        data.extend_gather(&ch.data, &pixels, ch.components);
        cloud = cloud.with_channel(Channel::new(ch.name.clone(), ch.components, data)).expect("channel");
    }
    cloud
}

/// The key tail of a cloud's point: with exactly one channel of at most 24 bits, the point's value of it (bytes
/// little-endian); otherwise None (the inverted point index is used).
fn reference_value(cloud: &PointCloud, local: usize) -> Option<u64> {
    match cloud.channels() {
        [only] => match (&only.data, only.components) {
            (ChannelData::U8(d), c @ 1..=3) => Some((0..c).map(|k| u64::from(d[c * local + k]) << (8 * k)).sum()),
            (ChannelData::U16(d), 1) => Some(u64::from(d[local])),
            _ => None,
        },
        _ => None,
    }
}

/// One tier of the earlier scalar z-buffer: (zmin, key, winning point) per pixel, and the tier's cloud offsets.
fn reference_tier(
    clouds: &[&PointCloud],
    target: &PanoPose,
    locator: &PixelLocator,
    blocked: Option<&[u64]>,
) -> (Vec<f32>, Vec<u64>, Vec<usize>, Vec<usize>) {
    let (n, w) = (locator.size().pixels(), locator.size().width());
    let (cos_psi, sin_psi) = target.heading_cos_sin();
    let t = target.position;
    let mut hits = Vec::new();
    let mut tails = Vec::new();
    let mut offsets = Vec::new();
    for cloud in clouds {
        offsets.push(hits.len());
        for (local, (p, &class)) in cloud.points_in_world().iter().zip(cloud.semantic()).enumerate() {
            tails.push(reference_value(cloud, local).unwrap_or((MAX_POINTS_PER_TIER - 1 - hits.len()) as u64));
            let (dx, dy) = (p.x - t.x, p.y - t.y);
            let q = Point3::new(cos_psi * dx - sin_psi * dy, sin_psi * dx + cos_psi * dy, p.z - t.z);
            let hit = match locator.locate(&q) {
                Some(px) if class != 0 && px.range_m < DEPTH_SCALE_M + Z_TOLERANCE_M => {
                    let pixel = px.v * w + px.u;
                    (blocked.is_none_or(|b| b[pixel] == 0)).then_some((pixel, class, px.range_m as f32))
                }
                _ => None,
            };
            hits.push(hit);
        }
    }
    let mut zmin = vec![EMPTY_DEPTH_M; n];
    for &(pixel, _, r) in hits.iter().flatten() {
        zmin[pixel] = zmin[pixel].min(r);
    }
    let (mut keys, mut winners) = (vec![0u64; n], vec![0usize; n]);
    for (point, hit) in hits.iter().enumerate() {
        if let Some((pixel, class, r)) = *hit
            && r < zmin[pixel] + TOLERANCE_M
        {
            let key = winner_key(class, r, tails[point]);
            // The highest class, then the nearest range; the earliest point among equals (whatever the tail holds).
            if key >> TAIL_BITS > keys[pixel] >> TAIL_BITS {
                (keys[pixel], winners[pixel]) = (key, point);
            }
        }
    }
    (zmin, keys, winners, offsets)
}

/// The earlier scalar splat and merge.
fn reference_splat(
    real: &[&PointCloud],
    imagined: &[&PointCloud],
    target: &PanoPose,
    locator: &PixelLocator,
) -> Guidance {
    let size = locator.size();
    let n = size.pixels();
    let (real_z, real_keys, real_points, real_offsets) = reference_tier(real, target, locator, None);
    let (imagined_z, imagined_keys, imagined_points, imagined_offsets) =
        reference_tier(imagined, target, locator, Some(&real_keys));
    let mut out = Guidance::empty(size);
    let mut winners = vec![(u32::MAX, 0u32); n];
    for i in 0..n {
        let (zmin, key, point, offsets, slot_base, from_imagined) = if !real.is_empty() && real_keys[i] != 0 {
            (real_z[i], real_keys[i], real_points[i], &real_offsets, 0, false)
        } else if !imagined.is_empty() && imagined_keys[i] != 0 {
            (imagined_z[i], imagined_keys[i], imagined_points[i], &imagined_offsets, real.len(), true)
        } else {
            continue;
        };
        out.depth_m[i] = zmin;
        out.semantic[i] = key_class(key);
        out.valid[i] = true;
        out.imagined[i] = from_imagined;
        let cloud = offsets.partition_point(|&o| o <= point) - 1;
        winners[i] = ((slot_base + cloud) as u32, (point - offsets[cloud]) as u32);
    }
    let all: Vec<&PointCloud> = real.iter().chain(imagined).copied().collect();
    if let Some(first) = all.first() {
        for (c, ch) in first.channels().iter().enumerate() {
            // One element at a time with `extend_gather`, independently of the merge's `fill_winners`.
            let zeros = ch.data.zeros_like(ch.components);
            let mut data = ch.data.zeros_like(0);
            for &(slot, local) in &winners {
                match all.get(slot as usize) {
                    Some(cloud) => data.extend_gather(&cloud.channels()[c].data, &[local], ch.components),
                    None => data.extend_gather(&zeros, &[0], ch.components),
                }
            }
            out.channels.push(Channel::new(ch.name.clone(), ch.components, data));
        }
    }
    out
}

/// A random furnished room, camera poses inside it, and frames with some invalid depth and void pixels.
fn random_scene(rng: &mut Rng, size: PanoSize, frames: usize) -> (Vec<PanoFrame>, PanoPose) {
    let lo = Point3::new(rng.uniform(-4.0, -2.0), rng.uniform(-4.0, -2.0), 0.0);
    let hi = Point3::new(rng.uniform(2.0, 4.0), rng.uniform(2.0, 4.0), rng.uniform(2.4, 3.2));
    let mut room = BoxRoom::new(lo, hi);
    for class in 3..3 + rng.below(4) as u8 {
        let (x, y) = (rng.uniform(lo.x, hi.x - 0.5), rng.uniform(lo.y, hi.y - 0.5));
        let top = rng.uniform(0.3, hi.z);
        room.blocks.push(Block { min: Point3::new(x, y, 0.0), max: Point3::new(x + 0.5, y + 0.4, top), class });
    }
    let pose = |rng: &mut Rng| loop {
        let p = Point3::new(rng.uniform(lo.x, hi.x), rng.uniform(lo.y, hi.y), rng.uniform(0.2, hi.z - 0.2));
        if room.is_free(&p) {
            return PanoPose::new(p, rng.uniform(-4.0, 4.0)).expect("finite pose");
        }
    };
    let target = pose(rng);
    let frames = (0..frames)
        .map(|_| {
            let f = room.render(size, pose(rng)).expect("render");
            let (mut depth, mut semantic) = (f.depth_m().to_vec(), f.semantic().to_vec());
            // No-return and void pixels, and ranges right at the 10 m / 10.1 m limits, in the upper half only, so
            // that the rows of the lower half are complete (unprojection copies those whole).
            let specials = [0.0, -1.0, f32::NAN, f32::INFINITY, 10.0, 10.05, 9.999_999];
            for _ in 0..size.pixels() / 50 {
                let i = rng.below(depth.len() / 2);
                depth[i] = specials[rng.below(specials.len())];
                let j = rng.below(semantic.len() / 2);
                semantic[j] = 0;
            }
            let mut frame = PanoFrame::new(size, *f.pose(), depth, semantic).expect("frame");
            for ch in f.channels() {
                frame = frame.with_channel(ch.clone()).expect("channel");
            }
            frame
        })
        .collect();
    (frames, target)
}

/// Points exactly on the target's pixel borders, straight above and below it, at its centre and in its
/// column-0 wrap, where a guess is most often wrong or the fast path hands over to the scalar loops.
fn border_cloud(target: &PanoPose, size: PanoSize, channels: &[Channel]) -> PointCloud {
    let world_from_pano = target.world_from_pano();
    let (w, h) = (size.width(), size.height());
    let mut points = Vec::new();
    // On the borders and just beside them (within the f32 path's error and a little beyond), where a fast path
    // without a sufficient margin would pick the neighbouring pixel.
    let offsets = [0.0, 1e-12, -1e-12, 1e-9, -1e-9, 2e-7, -2e-7, 5e-7, -5e-7, 2e-6, -2e-6];
    for k in 0..=w {
        for d in offsets {
            let theta = 2.0 * std::f64::consts::PI * k as f64 / w as f64 - std::f64::consts::PI + d;
            for z in [-1.5, 0.0, 0.7] {
                points.push(world_from_pano * Point3::new(2.0 * theta.sin(), 2.0 * theta.cos(), z));
            }
        }
    }
    for k in 0..=h {
        for d in offsets {
            let eps = std::f64::consts::PI * k as f64 / h as f64 + d;
            let heading = 0.3 + k as f64;
            let horizontal = 3.0 * eps.sin();
            points.push(
                world_from_pano * Point3::new(horizontal * heading.sin(), horizontal * heading.cos(), 3.0 * eps.cos()),
            );
        }
    }
    for q in
        [[0.0, 0.0, 2.0], [0.0, 0.0, -2.0], [-0.0, -0.0, 1.0], [0.0, 0.0, 0.0], [0.0, -3.0, 0.0], [1e-300, -3.0, 0.0]]
    {
        points.push(world_from_pano * Point3::new(q[0], q[1], q[2]));
    }
    let classes = (0..points.len()).map(|i| (i % 40) as u8).collect();
    let mut cloud = PointCloud::from_points(points, classes).expect("finite");
    for ch in channels {
        let data = ch.data.zeros_like(cloud.len() * ch.components);
        cloud = cloud.with_channel(Channel::new(ch.name.clone(), ch.components, data)).expect("channel");
    }
    cloud
}

/// The frame with its RGB channel only.
fn rgb_only(frame: &PanoFrame) -> PanoFrame {
    let rgb = frame.channels().iter().find(|c| c.name == RGB).expect("rgb channel").clone();
    PanoFrame::new(frame.size(), *frame.pose(), frame.depth_m().to_vec(), frame.semantic().to_vec())
        .and_then(|f| f.with_channel(rgb))
        .expect("frame")
}

#[test]
fn fast_paths_equal_the_scalar_reference_bit_for_bit() {
    let mut rng = Rng(0x5A11_0003);
    for (height, scenes) in [(256usize, 4), (512, 2)] {
        let size = PanoSize::new(height).expect("size");
        let locator = PixelLocator::new(size);
        for scene in 0..scenes {
            let (frames, target) = random_scene(&mut rng, size, 3);
            // Odd scenes carry RGB only, which rides in the z-buffer key (KeyTail::Value); even ones RGB and
            // instance ids, gathered from the winners (KeyTail::Index).
            let frames = if scene % 2 == 1 { frames.iter().map(rgb_only).collect() } else { frames };
            let mut clouds = Vec::new();
            for frame in &frames {
                let reference = reference_unproject(frame);
                for threads in [Threads::Single, Threads::Rayon] {
                    let what = format!("unproject {height}, scene {scene}, {threads:?}");
                    assert_bit_identical(&frame.unproject(threads), &reference, &what);
                }
                let mut scalar = PointCloud::default();
                frame.unproject_with(Threads::Single, &mut scalar, pulp::Arch::Scalar);
                assert_bit_identical(&scalar, &reference, &format!("scalar-arch unproject {height}, scene {scene}"));
                clouds.push(reference);
            }
            clouds.push(border_cloud(&target, size, frames[0].channels()));
            // Real frames 0 and 3 (the border points), imagined frames 1 and 2 (scene 0: all real).
            let (real, imagined): (Vec<&PointCloud>, Vec<&PointCloud>) = if scene == 0 {
                (clouds.iter().collect(), Vec::new())
            } else {
                (vec![&clouds[0], &clouds[3]], vec![&clouds[1], &clouds[2]])
            };
            let expected = reference_splat(&real, &imagined, &target, &locator);
            let filled = expected.valid().iter().filter(|&&v| v).count();
            assert!(filled > size.pixels() / 10, "scene too empty: {filled} pixels");
            let mut splatter = Splatter::with_locator(locator.clone());
            for threads in [Threads::Single, Threads::Rayon] {
                let got = splatter.splat(&real, &imagined, &target, threads).expect("splat");
                assert!(got == expected, "splat {height}, scene {scene}, {threads:?}");
            }
            // The history keeps frames as pixels and unprojects them inside the splat: the same guidance.
            let mut history = History::new(4);
            let kinds = if scene == 0 {
                [FrameKind::Real; 3]
            } else {
                [FrameKind::Real, FrameKind::Imagined, FrameKind::Imagined]
            };
            for (frame, kind) in frames.iter().zip(kinds) {
                history.push_frame(kind, frame.clone()).expect("push frame");
            }
            history.push(FrameKind::Real, clouds[3].clone()).expect("push cloud");
            for threads in [Threads::Single, Threads::Rayon] {
                let got = history.render(&target, &mut splatter, threads).expect("render");
                assert!(got == expected, "history of frames {height}, scene {scene}, {threads:?}");
            }
            if scene == 1 {
                // Only imagined frames.
                let expected = reference_splat(&[], &imagined, &target, &locator);
                let got = splatter.splat(&[], &imagined, &target, Threads::Single).expect("splat");
                assert!(got == expected, "imagined-only splat {height}");
            }
            // pulp's baseline fallback runs the same code without AVX: the same bits.
            splatter.arch = pulp::Arch::Scalar;
            let got = splatter.splat(&real, &imagined, &target, Threads::Single).expect("splat");
            assert!(got == expected, "scalar-arch splat {height}, scene {scene}");
            let got = history.render(&target, &mut splatter, Threads::Single).expect("render");
            assert!(got == expected, "scalar-arch history of frames {height}, scene {scene}");
        }
    }
}

/// Points a tiny distance from a target at the origin (only there can world coordinates hold them), beside the
/// row borders: their squared horizontal distance is subnormal or zero in f32, where the f32 path would lose
/// its precision, so the scalar loops must place them.
#[test]
fn tiny_ranges_take_the_scalar_path() {
    let size = PanoSize::new(64).expect("size");
    let locator = PixelLocator::new(size);
    let target = PanoPose::new(Point3::origin(), 0.3).expect("pose");
    let world_from_pano = target.world_from_pano();
    let mut points = Vec::new();
    for scale in [1e-12, 1e-17, 1e-19, 1e-20, 1e-21, 1e-22, 1e-25, 1e-30, 1e-40, 1e-100] {
        for k in 1..size.height() {
            for d in [-3e-3, -1e-4, 1e-4, 3e-3] {
                let eps = std::f64::consts::PI * (k as f64 + d) / size.height() as f64;
                let heading = 0.1 + 0.37 * k as f64;
                let q = Point3::new(eps.sin() * heading.sin(), eps.sin() * heading.cos(), eps.cos()) * scale;
                points.push(world_from_pano * q);
            }
        }
    }
    // One point per class, so that a point landing in the wrong pixel shows in the semantics.
    let classes = (0..points.len()).map(|i| 1 + (i % 250) as u8).collect();
    let cloud = PointCloud::from_points(points, classes).expect("finite");
    let expected = reference_splat(&[&cloud], &[], &target, &locator);
    let mut splatter = Splatter::with_locator(locator.clone());
    for threads in [Threads::Single, Threads::Rayon] {
        let got = splatter.splat(&[&cloud], &[], &target, threads).expect("splat");
        let differ = (0..size.pixels()).filter(|&i| got.semantic()[i] != expected.semantic()[i]).count();
        assert!(got == expected, "{threads:?}: {differ} pixels differ");
    }
}

#[test]
fn ties_go_to_the_earliest_point_whatever_the_channels() {
    // Three points at the same position (same class, same range, one pixel) with different colours, the brightest
    // last: RGB alone (the value tail) and RGB with instance ids (the index tail) both keep the first point's RGB.
    let size = PanoSize::new(64).expect("size");
    let target = PanoPose::new(Point3::origin(), 0.0).expect("pose");
    let points = vec![Point3::new(1.0, 2.0, 0.5); 3];
    let rgb = vec![10, 20, 30, 200, 0, 0, 255, 255, 255];
    let rgb_only = PointCloud::from_points(points.clone(), vec![5; 3]).unwrap().with_channel(Channel::rgb(rgb.clone()));
    let with_ids = PointCloud::from_points(points, vec![5; 3])
        .unwrap()
        .with_channel(Channel::rgb(rgb))
        .and_then(|c| c.with_channel(Channel::instance(vec![7, 8, 9])));
    let (rgb_only, with_ids) = (rgb_only.expect("rgb"), with_ids.expect("rgb + ids"));
    let mut splatter = Splatter::new(size);
    for threads in [Threads::Single, Threads::Rayon] {
        for cloud in [&rgb_only, &with_ids] {
            let got = splatter.splat(&[cloud], &[], &target, threads).expect("splat");
            let pixel = (0..size.pixels()).find(|&i| got.valid()[i]).expect("one pixel hit");
            let rgb = got.rgb().expect("rgb");
            assert_eq!(
                &rgb[3 * pixel..3 * pixel + 3],
                &[10, 20, 30],
                "{threads:?}, {} channels",
                cloud.channels().len()
            );
            if let Some(ids) = got.channel(crate::INSTANCE) {
                let ChannelData::U32(ids) = &ids.data else { panic!("instance is u32") };
                assert_eq!(ids[pixel], 7);
            }
            assert!(got == reference_splat(&[cloud], &[], &target, &PixelLocator::new(size)));
        }
    }
}
